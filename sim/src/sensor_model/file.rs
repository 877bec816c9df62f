//! The sensor-model file (`--sensor-model FILE`), TOML:
//!
//! ```toml
//! name = "my-rm3100"            # default: the file's stem
//! base = "rm3100"               # optional: start from a named model, override below
//! noise_rms_ut = 0.015          # σ per axis, µT: one value or [x, y, z] ...
//! # noise_density_ut_per_sqrt_hz = 0.0012   # ... or a density: σ = d · √(rate_hz / 2)
//! lsb_ut = 0.01333              # one count, µT (0: continuous)
//! range_ut = 800                # ±full scale, µT: one value or [x, y, z]
//! rate_hz = 147                 # output data rate (absent: every physics step)
//! sequential_axes = true        # x, y, z converted one after another
//!
//! [drift]
//! random_walk_ut_per_sqrt_s = 0.001   # one value or [x, y, z]
//! tempco_ut_per_c = 0.0005            # one value or [x, y, z]
//!
//! [temperature]                 # T(t) = start + ramp · t + amplitude · sin(2π t / period)
//! start_c = 25
//! reference_c = 25
//! ramp_c_per_h = 10
//! amplitude_c = 0
//! period_s = 3600
//! ```
//!
//! Errors name the file and the line: a TOML error where the parser stopped, a bad
//! value at its key.

use std::path::Path;

use serde::Deserialize;

use super::{builtin, SensorModel, TemperatureProfile};
use crate::error::{Error, Result};

/// A value for each axis, or one for all three.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(untagged)]
enum PerAxis {
    One(f64),
    Three([f64; 3]),
}

impl PerAxis {
    fn axes(self) -> [f64; 3] {
        match self {
            Self::One(v) => [v; 3],
            Self::Three(v) => v,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileModel {
    name: Option<String>,
    base: Option<String>,
    noise_rms_ut: Option<PerAxis>,
    noise_density_ut_per_sqrt_hz: Option<PerAxis>,
    lsb_ut: Option<f64>,
    range_ut: Option<PerAxis>,
    rate_hz: Option<f64>,
    sequential_axes: Option<bool>,
    drift: FileDrift,
    temperature: FileTemperature,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileDrift {
    random_walk_ut_per_sqrt_s: Option<PerAxis>,
    tempco_ut_per_c: Option<PerAxis>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileTemperature {
    start_c: Option<f64>,
    reference_c: Option<f64>,
    ramp_c_per_h: Option<f64>,
    amplitude_c: Option<f64>,
    period_s: Option<f64>,
}

/// Read a model file.
pub fn from_file(path: &Path) -> Result<SensorModel> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sensor".into());
    from_str(&text, &stem).map_err(|e| e.in_file(path))
}

/// Parse a model from TOML text; `default_name` names it when the text does not.
pub fn from_str(text: &str, default_name: &str) -> Result<SensorModel> {
    let parsed: FileModel = toml::from_str(text).map_err(|e| Error::Parse {
        path: None,
        line: e.span().map(|s| magsim_msgs::error::line_of(text, s.start)),
        message: e.message().to_string(),
    })?;
    let at_key = |key: &str, message: String| Error::Parse {
        path: None,
        line: line_of_key(text, key),
        message,
    };
    let mut model = match &parsed.base {
        Some(base) => builtin(base).ok_or_else(|| {
            at_key(
                "base",
                format!(
                    "unknown sensor model '{base}' (known: {})",
                    super::BUILTIN_NAMES.join(", ")
                ),
            )
        })?,
        None => SensorModel {
            name: String::new(),
            noise_rms_ut: [0.0; 3],
            lsb_ut: 0.0,
            range_ut: [f64::INFINITY; 3],
            rate_hz: None,
            sequential_axes: false,
            drift: Default::default(),
            temperature: TemperatureProfile::default(),
        },
    };
    model.name = parsed
        .name
        .clone()
        .unwrap_or_else(|| default_name.to_string());
    set(&mut model.lsb_ut, parsed.lsb_ut);
    set(&mut model.range_ut, parsed.range_ut.map(PerAxis::axes));
    if parsed.rate_hz.is_some() {
        model.rate_hz = parsed.rate_hz;
    }
    set(&mut model.sequential_axes, parsed.sequential_axes);
    let drift = &parsed.drift;
    set(
        &mut model.drift.random_walk_ut_per_sqrt_s,
        drift.random_walk_ut_per_sqrt_s.map(PerAxis::axes),
    );
    set(
        &mut model.drift.tempco_ut_per_c,
        drift.tempco_ut_per_c.map(PerAxis::axes),
    );
    let t = &parsed.temperature;
    let profile = &mut model.temperature;
    set(&mut profile.start_c, t.start_c);
    set(&mut profile.reference_c, t.reference_c);
    set(
        &mut profile.ramp_c_per_s,
        t.ramp_c_per_h.map(|r| r / 3600.0),
    );
    set(&mut profile.amplitude_c, t.amplitude_c);
    set(&mut profile.period_s, t.period_s);
    match (parsed.noise_rms_ut, parsed.noise_density_ut_per_sqrt_hz) {
        (Some(_), Some(_)) => {
            return Err(at_key(
                "noise_density_ut_per_sqrt_hz",
                "give noise_rms_ut or noise_density_ut_per_sqrt_hz, not both".into(),
            ))
        }
        (Some(rms), None) => model.noise_rms_ut = rms.axes(),
        // White noise of one-sided density d sampled at f_s has σ² = d² f_s / 2.
        (None, Some(d)) => {
            let rate = model.rate_hz.ok_or_else(|| {
                at_key(
                    "noise_density_ut_per_sqrt_hz",
                    "a noise density needs rate_hz (σ = d · √(rate_hz / 2))".into(),
                )
            })?;
            model.noise_rms_ut = d.axes().map(|d| d * (rate / 2.0).sqrt());
            if !d.axes().iter().all(|v| *v >= 0.0) {
                return Err(at_key(
                    "noise_density_ut_per_sqrt_hz",
                    format!(
                        "noise_density_ut_per_sqrt_hz must be ≥ 0, got {:?}",
                        d.axes()
                    ),
                ));
            }
        }
        (None, None) => {}
    }
    model
        .validate()
        .map_err(|(key, message)| at_key(key, message))?;
    Ok(model)
}

fn set<T>(slot: &mut T, value: Option<T>) {
    if let Some(v) = value {
        *slot = v;
    }
}

/// The 1-based line where `key = …` is set, for errors about its value.
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|line| {
            line.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}
