//! Estimator settings read from TOML files (`magsim estimate --roslac-config`,
//! `--pf-config`, `--rbpf-config`): any of a settings struct's fields, the rest
//! keeping their defaults.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// The settings in `path`. An unreadable file, malformed TOML or an unknown key is
/// one error naming the file (and the line, where TOML gives one).
pub fn from_toml_file<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map(|s| format!(":{}", magsim_msgs::error::line_of(&text, s.start)))
            .unwrap_or_default();
        Error::Invalid {
            what: format!("{}{line}: {}", path.display(), e.message()),
        }
    })
}

/// The settings in `path`, then `check`ed: a refusal names the file too.
pub fn from_checked_toml_file<T: DeserializeOwned>(
    path: &Path,
    check: impl FnOnce(&T) -> Result<()>,
) -> Result<T> {
    let config: T = from_toml_file(path)?;
    check(&config).map_err(|e| Error::Invalid {
        what: format!("{}: {e}", path.display()),
    })?;
    Ok(config)
}

/// Refuse a setting that is not a finite number at least `min`, naming it.
pub(crate) fn require_at_least(name: &str, value: f64, min: f64) -> Result<()> {
    if value.is_finite() && value >= min {
        Ok(())
    } else {
        Err(Error::Invalid {
            what: format!("{name} must be a finite number ≥ {min}, got {value}"),
        })
    }
}

/// Refuse a setting that is not a finite, positive number, naming it.
pub(crate) fn require_positive(name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::Invalid {
            what: format!("{name} must be a finite number > 0, got {value}"),
        })
    }
}
