//! The `estimator` crate's one error type.

use std::path::{Path, PathBuf};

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

/// The name errors give bytes read from memory ([`crate::map::GridMap::from_bytes`],
/// [`crate::log::read_robot_input_bytes`], …); the path readers replace it with the
/// file's path.
pub const IN_MEMORY: &str = "<input>";

impl Error {
    /// Name `file` in an error that came from reading bytes in memory.
    pub(crate) fn in_file(self, file: &Path) -> Self {
        let named = |path: PathBuf| {
            if path.as_os_str() == IN_MEMORY {
                file.to_path_buf()
            } else {
                path
            }
        };
        match self {
            Error::Io { path, source } => Error::Io {
                path: named(path),
                source,
            },
            Error::Log { path, message } => Error::Log {
                path: named(path),
                message,
            },
            Error::Missing { path, what } => Error::Missing {
                path: named(path),
                what,
            },
            Error::Map { path, what } => Error::Map {
                path: named(path),
                what,
            },
            other => other,
        }
    }
}
