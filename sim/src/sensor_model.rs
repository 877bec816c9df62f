//! Real magnetometers: white noise per axis, a finite resolution and range, a
//! sampling rate with the axes measured one after another, and an offset that
//! drifts as a random walk and with temperature (`magsim generate --sensor-model`).
//!
//! One reading, for a sensor whose environment field in its frame gives the ideal
//! raw value `r = C⁻¹ (B_env − b)` ([`crate::sensors`]):
//!
//! ```text
//! r_k(t − τ_k)          axis k sampled τ_k before the stamp (sequential sampling)
//!   + o(t)              offset: random walk + tempco · (T(t) − T_ref)
//!   + n,  n_k ~ N(0, σ_k²)
//!   → counts = round(· / LSB), clamped to ±range/LSB   (quantisation, saturation)
//!   → counts · LSB      back to µT, then tesla in the log
//! ```
//!
//! Sequential axes see the field at their own instants: the field of the building,
//! the robot and the movers, which changes over centimetres of travel, is
//! interpolated between the physics steps around t − τ_k; a mains field, which
//! changes sign within a 10 ms step, is evaluated at t − τ_k itself
//! ([`Readout::read_lagged`]).
//!
//! The offset changes θ's b: `B_env = C (r − o) + b = C r + (b − C o)`, so the true
//! calibration at time t is `(C, b − C o(t))` ([`crate::sensor_model::Readout::calibration_at`]),
//! which the run writes to `/truth/calibration` at 1 Hz when the offset moves.
//!
//! `ideal` is no model at all: the run keeps its Gaussian σ (`--noise-ut`) and its
//! bytes. Every model draws from its own RNG stream, so adding one never shifts
//! the draws of the rest of the run.

use std::path::Path;

use crate::error::{Error, Result};

mod builtin;
mod file;
mod readout;
#[cfg(test)]
mod tests;

pub use builtin::{builtin, BUILTIN_NAMES};
pub use readout::{quantise, Readout};

/// A magnetometer's readout: what turns the ideal raw field into counts.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorModel {
    /// Shown in the log's metadata (`sensor_model`).
    pub name: String,
    /// White noise σ per axis at the sensor's output rate, µT.
    pub noise_rms_ut: [f64; 3],
    /// One count, µT; 0 for a continuous output.
    pub lsb_ut: f64,
    /// Full scale per axis, ±µT: readings beyond it saturate at the last count.
    pub range_ut: [f64; 3],
    /// Output data rate, Hz. A reading is published on each physics step that a new
    /// sample completed in; `None` samples at every step.
    pub rate_hz: Option<f64>,
    /// Axes converted one after another within a sample period (x, then y, then z
    /// at the stamp), each taking a third of it, as the RM3100 does.
    pub sequential_axes: bool,
    pub drift: Drift,
    pub temperature: TemperatureProfile,
}

/// How a sensor's offset moves (in raw units, per axis).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Drift {
    /// Random-walk intensity: the offset's standard deviation grows by this over
    /// one second, µT/√s.
    pub random_walk_ut_per_sqrt_s: [f64; 3],
    /// Offset change per °C away from [`TemperatureProfile::reference_c`], µT/°C.
    pub tempco_ut_per_c: [f64; 3],
}

/// The sensor's temperature over the run:
/// `T(t) = start_c + ramp_c_per_s · t + amplitude_c · sin(2π t / period_s)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TemperatureProfile {
    pub start_c: f64,
    /// Temperature at which the offset's temperature term is zero, °C.
    pub reference_c: f64,
    pub ramp_c_per_s: f64,
    pub amplitude_c: f64,
    pub period_s: f64,
}

impl Default for TemperatureProfile {
    /// Constant 25 °C, the datasheets' reference temperature: no temperature term.
    fn default() -> Self {
        Self {
            start_c: 25.0,
            reference_c: 25.0,
            ramp_c_per_s: 0.0,
            amplitude_c: 0.0,
            period_s: 3600.0,
        }
    }
}

impl TemperatureProfile {
    pub fn at(&self, t_s: f64) -> f64 {
        self.start_c
            + self.ramp_c_per_s * t_s
            + self.amplitude_c * (std::f64::consts::TAU * t_s / self.period_s).sin()
    }
}

impl Drift {
    /// Whether the offset moves at all (then θ's truth changes over the run).
    pub fn is_active(&self, temperature: &TemperatureProfile) -> bool {
        let varies = temperature.ramp_c_per_s != 0.0 || temperature.amplitude_c != 0.0;
        let off_reference = temperature.start_c != temperature.reference_c;
        self.random_walk_ut_per_sqrt_s.iter().any(|&s| s > 0.0)
            || (self.tempco_ut_per_c.iter().any(|&k| k != 0.0) && (varies || off_reference))
    }
}

impl SensorModel {
    /// The variance each axis's published reading has about the ideal one, T²:
    /// the white noise plus a uniform quantisation error (LSB² / 12).
    pub fn variance_t2(&self) -> [f64; 3] {
        self.noise_rms_ut
            .map(|s| (s * s + self.lsb_ut * self.lsb_ut / 12.0) * 1e-12)
    }

    /// Check the values a file or a builtin gives: every one finite, noise, drift
    /// and LSB ≥ 0, range and rate > 0, and at least one count per range.
    pub fn validate(&self) -> std::result::Result<(), (&'static str, String)> {
        let finite_nonneg = |key: &'static str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                Ok(())
            } else {
                Err((key, format!("{key} must be finite and ≥ 0, got {v:?}")))
            }
        };
        finite_nonneg("noise_rms_ut", &self.noise_rms_ut)?;
        finite_nonneg("lsb_ut", &[self.lsb_ut])?;
        finite_nonneg(
            "random_walk_ut_per_sqrt_s",
            &self.drift.random_walk_ut_per_sqrt_s,
        )?;
        if !self.range_ut.iter().all(|r| *r > 0.0 && *r > self.lsb_ut) {
            return Err((
                "range_ut",
                format!(
                    "range_ut must be > 0 and above one LSB ({} µT), got {:?}",
                    self.lsb_ut, self.range_ut
                ),
            ));
        }
        if let Some(r) = self.rate_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(("rate_hz", format!("rate_hz must be > 0, got {r}")));
            }
        }
        if self.sequential_axes && self.rate_hz.is_none() {
            return Err((
                "sequential_axes",
                "sequential_axes needs rate_hz (each axis takes a third of a sample period)".into(),
            ));
        }
        let t = &self.temperature;
        let temps = [
            t.start_c,
            t.reference_c,
            t.ramp_c_per_s,
            t.amplitude_c,
            self.drift.tempco_ut_per_c[0],
            self.drift.tempco_ut_per_c[1],
            self.drift.tempco_ut_per_c[2],
        ];
        if !temps.iter().all(|v| v.is_finite()) {
            return Err(("temperature", "temperature values must be finite".into()));
        }
        if !(t.period_s.is_finite() && t.period_s > 0.0) {
            return Err((
                "period_s",
                format!("period_s must be > 0, got {}", t.period_s),
            ));
        }
        Ok(())
    }

    /// The readout of a named model or of a TOML file (`--sensor-model`).
    /// `Ok(None)` is `ideal`: no model, today's Gaussian noise.
    pub fn resolve(spec: &str) -> Result<Option<Self>> {
        if spec == "ideal" {
            return Ok(None);
        }
        if let Some(model) = builtin(spec) {
            return Ok(Some(model));
        }
        let path = Path::new(spec);
        if !path.exists() && !spec.ends_with(".toml") {
            return Err(Error::Invalid {
                what: format!(
                    "unknown sensor model '{spec}' (known: ideal, {}; or a TOML file)",
                    BUILTIN_NAMES.join(", ")
                ),
            });
        }
        file::from_file(path).map(Some)
    }

    /// The delay of axis k's sample before the reading's stamp, s: with sequential
    /// sampling x is converted first and z last, a third of a period each.
    pub fn axis_lag_s(&self, axis: usize) -> f64 {
        match (self.sequential_axes, self.rate_hz) {
            (true, Some(r)) => (2 - axis.min(2)) as f64 / (3.0 * r),
            _ => 0.0,
        }
    }
}

pub use file::{from_str, line_of_key};
