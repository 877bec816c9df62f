//! The `estimator` crate's one error type.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// The file is not a readable MCAP log at all (nothing could be recovered).
    #[error("{}: not a readable MCAP log: {message}", path.display())]
    Log { path: PathBuf, message: String },

    /// The log lacks what the estimator needs.
    #[error("{}: {what}", path.display())]
    Missing { path: PathBuf, what: String },

    #[error("{}: not a valid magsim map: {what}", path.display())]
    Map { path: PathBuf, what: String },

    #[error("{what}")]
    Invalid { what: String },

    /// Writing a log or a file, reading a calibration file (the shared file layer).
    #[error(transparent)]
    Files(#[from] magsim_msgs::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
