//! Errors of the shared file layer: writing logs and files, reading calibration files.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    #[error("writing the log {}: {message}", path.display())]
    Log { path: PathBuf, message: String },

    /// A file that does not parse, with the line where it applies.
    #[error("{}{}: {message}", path.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "<input>".into()), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        path: Option<PathBuf>,
        line: Option<usize>,
        message: String,
    },

    /// A value out of range, in a file (`path`) or given directly.
    #[error("{}{what}", path.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default())]
    Invalid { path: Option<PathBuf>, what: String },
}

impl Error {
    /// Name the file an error came from, where it does not say so yet.
    pub fn in_file(self, file: &std::path::Path) -> Self {
        match self {
            Error::Invalid { path: None, what } => Error::Invalid {
                path: Some(file.into()),
                what,
            },
            Error::Parse {
                path: None,
                line,
                message,
            } => Error::Parse {
                path: Some(file.into()),
                line,
                message,
            },
            other => other,
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The 1-based line of byte `offset` in `text` (for parse errors).
pub fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}
