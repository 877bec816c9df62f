//! Log writing lives in `magsim_msgs` (shared with the estimator); re-exported here
//! until the run module imports it from there directly.
pub use magsim_msgs::atomic::{remove_partial_files, temporary_path};
pub use magsim_msgs::writer::LogWriter;
