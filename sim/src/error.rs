//! The `sim` crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong loading inputs or writing a run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    #[error("{}{}: {message}", path.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "<input>".into()), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        path: Option<PathBuf>,
        line: Option<usize>,
        message: String,
    },

    #[error("{}{what}", path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default())]
    InvalidIn { path: Option<PathBuf>, what: String },

    #[error("{what}")]
    Invalid { what: String },

    #[error("unknown route '{name}' (this world has: {})", available.join(", "))]
    UnknownRoute {
        name: String,
        available: Vec<String>,
    },

    /// Writing a log or a file, reading a calibration file (the shared file layer).
    #[error(transparent)]
    Files(#[from] magsim_msgs::Error),

    #[error("physics: {0}")]
    Physics(String),
}

impl Error {
    /// Attach the file an error came from, where it does not say so yet.
    pub fn in_file(self, file: &std::path::Path) -> Self {
        match self {
            Error::Parse {
                path: None,
                line,
                message,
            } => Error::Parse {
                path: Some(file.into()),
                line,
                message,
            },
            Error::Invalid { what } => Error::InvalidIn {
                path: Some(file.into()),
                what,
            },
            other => other,
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
