//! magsim's experiments: what the program's `compare`, `demo`, `dataset` and
//! `observability` commands and the closed-loop tests run, as a library.
//!
//! ```text
//! recipe::Scene (world + robot) ─> recipe::Recipe: survey ─> GP map ─> calibration
//!                                  drive ─> p-cal ─> run          (sim, estimator)
//!     compare::compare ─> every estimator::session::Method on raw and p-cal input
//!                        ─> estimator::score ─> rows, the paper's tables
//!     demo::run ─> the same on one run, with plot, observability pictures and view
//!     dataset::generate ─> one generated log per run of a spec, with a manifest;
//!     dataset::merge ─> shards' manifests into one
//! truth_map ─> a map of the world's true field
//! import::import_csv ─> a public dataset's CSV tables as a log; export::export_csv back
//! field_stats ─> |B| and gradient statistics of a world or a log; world.png
//! suite ─> generated worlds of worlds/suite.toml; compare over them
//! ```
//!
//! Settings are plain structs; the program (`tools/`) turns its arguments into them.

pub mod compare;
pub mod dataset;
pub mod demo;
pub mod error;
pub mod export;
pub mod field_stats;
pub mod import;
pub mod observability;
pub mod plot;
pub mod recipe;
pub mod suite;
pub mod truth_map;
pub mod view;

pub use error::{Error, Result};

/// Progress lines of a long experiment (the program prints them to standard
/// error); called from worker threads too.
pub type Progress<'a> = &'a (dyn Fn(&str) + Sync);
