//! The `lab` crate's one error type.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Sim(#[from] sim::Error),

    #[error(transparent)]
    Estimator(#[from] estimator::Error),

    #[error(transparent)]
    Files(#[from] magsim_msgs::Error),

    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// A spec, manifest or other input file that is wrong, with the line where it applies.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Input {
        path: PathBuf,
        line: Option<usize>,
        message: String,
    },

    #[error("drawing {}: {message}", path.display())]
    Picture { path: PathBuf, message: String },

    /// A file that cannot be read or written, saying what it is for: "cannot read
    /// spec spec.toml: …", "cannot write manifest DIR/manifest.json: …".
    #[error("cannot {what} {}: {source}", path.display())]
    File {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },

    /// One run of a dataset failed.
    #[error("run {id}: {source}")]
    Run { id: String, source: Box<Error> },

    /// A dataset stopped at its first failed run; the runs finished before it are in
    /// the manifest.
    #[error("{} ({} finished and kept in {})", one_line(first.as_ref()), crate::dataset::runs_text(*finished), manifest.display())]
    Stopped {
        first: Box<Error>,
        finished: usize,
        manifest: PathBuf,
    },

    #[error("cannot start the worker threads: {source}")]
    Threads { source: rayon::ThreadPoolBuildError },

    #[error("{what}")]
    Invalid { what: String },
}

impl Error {
    pub fn invalid(what: impl Into<String>) -> Self {
        Error::Invalid { what: what.into() }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Error::Io { path, source }
    }

    /// An I/O error on `path`, a file for `what` ("read spec", "write manifest").
    pub fn file(
        what: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Error::File { what, path, source }
    }
}

/// An error and its causes on one line, outermost first, without causes whose text
/// an outer message already contains (what the program prints after "magsim: error: ").
pub fn one_line(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut next = Some(e);
    while let Some(c) = next {
        let text = c.to_string();
        if !out.iter().any(|o| o.contains(text.as_str())) {
            out.push(text);
        }
        next = c.source();
    }
    out.join(": ")
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
