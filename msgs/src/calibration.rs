//! A magnetometer's calibration θ, the one type the generator, the estimators and
//! scoring share, and the TOML file that carries it.
//!
//! Convention (paper Eq. 5): `B_env_in_sensor = C · B_raw + b`, with θ the twelve
//! numbers (rows of C, then b). The generator therefore writes
//! `B_raw = C⁻¹ (B_env_in_sensor − b) + n`. The model is linear in θ:
//! `C · B_raw + b = H(B_raw) θ` with the 3 × 12 regressor [`regressor`] (Eq. 7).
//!
//! The file (`magsim generate --distortion FILE`, `magsim calibrate --out FILE`,
//! `magsim estimate --precalibration FILE`):
//!
//! ```toml
//! [[sensor]]
//! frame_id = "mag_0"
//! c = [1.05, 0.02, 0.0,  -0.01, 0.97, 0.03,  0.0, 0.01, 1.02]   # row-major
//! b_ut = [4.0, -6.5, 2.0]
//! ```
//!
//! Every sensor of the robot appears once, by its frame id.

use std::path::Path;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{line_of, Error, Result};
use crate::MagnetometerCalibration;

/// 12 × 12 matrices and 12-vectors over θ.
pub type M12 = SMatrix<f64, 12, 12>;
pub type V12 = SVector<f64, 12>;

/// Largest condition number of C accepted: real soft iron changes scale by tens of
/// per cent, so a C a thousand times more sensitive along one axis than another is a
/// mistake in the input, not a sensor.
pub const MAX_CONDITION: f64 = 1e3;

/// One sensor's calibration θ: `B_env_in_sensor = C · B_raw + b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    pub c: Matrix3<f64>,
    /// b, µT.
    pub b_ut: Vector3<f64>,
}

impl Calibration {
    pub fn identity() -> Self {
        Self {
            c: Matrix3::identity(),
            b_ut: Vector3::zeros(),
        }
    }

    /// θ that a real sensor can have: finite, C invertible and well-conditioned.
    pub fn checked(c: Matrix3<f64>, b_ut: Vector3<f64>) -> Result<Self> {
        if !c.iter().chain(b_ut.iter()).all(|v| v.is_finite()) {
            return Err(Error::Invalid {
                path: None,
                what: "calibration θ must be finite (C and b_ut)".into(),
            });
        }
        let svd = c.svd(false, false);
        let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
        let well_conditioned = min > 0.0 && max / min < MAX_CONDITION;
        if !well_conditioned {
            return Err(Error::Invalid {
                path: None,
                what: format!("calibration matrix C is singular or ill-conditioned: {c}"),
            });
        }
        Ok(Self { c, b_ut })
    }

    /// The calibrated field for a raw reading (µT): `C · B_raw + b`.
    pub fn apply(&self, raw_ut: &Vector3<f64>) -> Vector3<f64> {
        self.c * raw_ut + self.b_ut
    }

    /// The noiseless raw reading for a true field in the sensor frame (µT):
    /// `C⁻¹ (B_env − b)`. Needs an invertible C ([`Calibration::checked`] makes
    /// sure); a singular one gives NaN readings, which every reader skips.
    pub fn distort(&self, b_env_ut: &Vector3<f64>) -> Vector3<f64> {
        match self.c.try_inverse() {
            Some(c_inv) => c_inv * (b_env_ut - self.b_ut),
            None => Vector3::repeat(f64::NAN),
        }
    }

    /// θ after a pre-calibration `first`: applying `first`, then `self`, is
    /// `C = C_self C_first`, `b = C_self b_first + b_self`.
    pub fn after(&self, first: &Calibration) -> Calibration {
        Calibration {
            c: self.c * first.c,
            b_ut: self.c * first.b_ut + self.b_ut,
        }
    }

    /// θ as the paper's twelve numbers (rows of C, then b in µT).
    pub fn theta(&self) -> [f64; 12] {
        let mut t = [0.0; 12];
        for r in 0..3 {
            for k in 0..3 {
                t[3 * r + k] = self.c[(r, k)];
            }
            t[9 + r] = self.b_ut[r];
        }
        t
    }

    pub fn from_theta(t: &[f64; 12]) -> Self {
        Self {
            c: Matrix3::from_row_slice(&t[..9]),
            b_ut: Vector3::new(t[9], t[10], t[11]),
        }
    }

    /// θ as a vector, for least squares and Kalman filters.
    pub fn vector(&self) -> V12 {
        V12::from_column_slice(&self.theta())
    }

    pub fn from_vector(v: &V12) -> Self {
        Self::from_theta(&std::array::from_fn(|k| v[k]))
    }

    /// e_θ = ‖θ_self − θ_other‖₂ with b in µT (paper Eq. 27), and its C part
    /// (Frobenius, dimensionless) and b part (µT).
    pub fn error_to(&self, other: &Calibration) -> ThetaError {
        let dc = (self.c - other.c).norm_squared();
        let db = (self.b_ut - other.b_ut).norm_squared();
        ThetaError {
            total_ut: (dc + db).sqrt(),
            c: dc.sqrt(),
            b_ut: db.sqrt(),
        }
    }

    /// The log message (`/truth/calibration`, `/estimate/calibration`): b in tesla.
    pub fn to_msg(&self, frame_id: &str) -> MagnetometerCalibration {
        MagnetometerCalibration {
            frame_id: frame_id.into(),
            c: crate::FixedF64(std::array::from_fn(|k| self.c[(k / 3, k % 3)])),
            b: crate::FixedF64([self.b_ut.x * 1e-6, self.b_ut.y * 1e-6, self.b_ut.z * 1e-6]),
        }
    }

    pub fn from_msg(m: &MagnetometerCalibration) -> Self {
        Self {
            c: Matrix3::from_row_slice(&m.c.0),
            b_ut: Vector3::from(m.b.0.map(|v| v * 1e6)),
        }
    }
}

/// e_θ and its parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThetaError {
    pub total_ut: f64,
    pub c: f64,
    pub b_ut: f64,
}

/// The 3 × 12 regressor H(B_raw) of Eq. 7: `C · B_raw + b = H θ`.
pub fn regressor(raw: &Vector3<f64>) -> SMatrix<f64, 3, 12> {
    let mut h = SMatrix::<f64, 3, 12>::zeros();
    for r in 0..3 {
        for k in 0..3 {
            h[(r, 3 * r + k)] = raw[k];
        }
        h[(r, 9 + r)] = 1.0;
    }
    h
}

/// The file, as serde reads it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    sensor: Vec<SensorEntry>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorEntry {
    frame_id: String,
    c: [f64; 9],
    b_ut: [f64; 3],
}

/// Read a calibration file for a robot whose sensors are `frames` (in order): one θ
/// per frame, each named once.
pub fn read_file(path: &Path, frames: &[String]) -> Result<Vec<Calibration>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    from_str(&text, frames).map_err(|e| e.in_file(path))
}

/// [`read_file`] on text (errors name no file).
pub fn from_str(text: &str, frames: &[String]) -> Result<Vec<Calibration>> {
    let invalid = |what: String| Error::Invalid { path: None, what };
    let file: CalibrationFile = toml::from_str(text).map_err(|e| Error::Parse {
        path: None,
        line: e.span().map(|s| line_of(text, s.start)),
        message: e.message().to_string(),
    })?;
    let mut out = vec![None; frames.len()];
    for s in &file.sensor {
        let index = frames
            .iter()
            .position(|f| *f == s.frame_id)
            .ok_or_else(|| {
                invalid(format!(
                    "unknown sensor frame '{}' (the robot has {})",
                    s.frame_id,
                    frames.join(", ")
                ))
            })?;
        let theta = Calibration::checked(Matrix3::from_row_slice(&s.c), Vector3::from(s.b_ut))
            .map_err(|e| {
                // Name the sensor, and its line where the text shows it.
                let line = text
                    .find(&format!("\"{}\"", s.frame_id))
                    .map(|i| format!("line {}: ", line_of(text, i)))
                    .unwrap_or_default();
                invalid(format!("{line}sensor {}: {e}", s.frame_id))
            })?;
        if out[index].replace(theta).is_some() {
            return Err(invalid(format!("sensor '{}' appears twice", s.frame_id)));
        }
    }
    out.into_iter()
        .zip(frames)
        .map(|(theta, frame)| {
            theta.ok_or_else(|| invalid(format!("no calibration for sensor {frame}")))
        })
        .collect()
}

/// The file's text for `(frame_id, θ)` pairs.
pub fn file_text<'a>(entries: impl IntoIterator<Item = (&'a str, &'a Calibration)>) -> String {
    let file = CalibrationFile {
        sensor: entries
            .into_iter()
            .map(|(frame_id, d)| SensorEntry {
                frame_id: frame_id.into(),
                c: std::array::from_fn(|k| d.c[(k / 3, k % 3)]),
                b_ut: [d.b_ut.x, d.b_ut.y, d.b_ut.z],
            })
            .collect(),
    };
    toml::to_string(&file).expect("a calibration file serializes")
}

/// Write a calibration file (temporary name, then renamed). Refuses a θ that
/// [`read_file`] would refuse (singular or ill-conditioned C), naming the sensor.
pub fn write_file<'a>(
    path: &Path,
    entries: impl IntoIterator<Item = (&'a str, &'a Calibration)>,
) -> Result<()> {
    let entries: Vec<(&str, &Calibration)> = entries.into_iter().collect();
    for (frame, theta) in &entries {
        Calibration::checked(theta.c, theta.b_ut).map_err(|e| Error::Invalid {
            path: Some(path.into()),
            what: format!("sensor {frame}: {e}"),
        })?;
    }
    crate::atomic::write_atomic(path, file_text(entries).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Calibration {
        Calibration {
            c: Matrix3::new(1.1, 0.02, -0.03, 0.01, 0.9, 0.05, -0.02, 0.04, 1.05),
            b_ut: Vector3::new(3.0, -7.0, 12.0),
        }
    }

    #[test]
    fn regressor_reproduces_the_affine_model() {
        let c = example();
        let raw = Vector3::new(21.0, -4.0, -43.0);
        assert!((regressor(&raw) * c.vector() - c.apply(&raw)).norm() < 1e-12);
        assert_eq!(Calibration::from_vector(&c.vector()), c);
    }

    #[test]
    fn distort_inverts_apply_and_composition_is_sequential() {
        let c = example();
        let env = Vector3::new(20.0, 5.0, -44.0);
        assert!((c.apply(&c.distort(&env)) - env).norm() < 1e-12);
        let first = Calibration {
            c: Matrix3::new(0.97, 0.01, 0.0, 0.0, 1.02, -0.02, 0.03, 0.0, 0.99),
            b_ut: Vector3::new(-1.0, 2.0, 0.5),
        };
        let raw = Vector3::new(10.0, -30.0, 7.0);
        assert!((c.after(&first).apply(&raw) - c.apply(&first.apply(&raw))).norm() < 1e-12);
    }

    #[test]
    fn message_and_file_round_trip() {
        let c = example();
        let back = Calibration::from_msg(&c.to_msg("mag_3"));
        assert!((back.c - c.c).norm() < 1e-15 && (back.b_ut - c.b_ut).norm() < 1e-9);
        let frames = vec!["mag_0".to_string(), "mag_1".to_string()];
        let text = file_text([("mag_1", &c), ("mag_0", &Calibration::identity())]);
        let read = from_str(&text, &frames).unwrap();
        assert_eq!(read, vec![Calibration::identity(), c]);
        let e = from_str(&text, &frames[..1]).unwrap_err().to_string();
        assert!(e.contains("unknown sensor frame 'mag_1'"), "{e}");
        let e = from_str("[[sensor]]\nframe_id = \"mag_0\"\nc = [1]\n", &frames)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("<input>:"), "{e}");
    }

    #[test]
    fn singular_c_is_refused() {
        assert!(Calibration::checked(Matrix3::zeros(), Vector3::zeros()).is_err());
        assert!(
            Calibration::checked(Matrix3::identity(), Vector3::new(f64::NAN, 0.0, 0.0)).is_err()
        );
    }

    /// A `nan` in C was reported as "singular or ill-conditioned", naming no sensor
    /// or line (seen in the fuzz `calibration` harness's outcomes).
    #[test]
    fn a_non_finite_theta_names_its_sensor_and_line() {
        let frames = vec!["mag_0".to_string(), "mag_1".to_string()];
        let text = "[[sensor]]\nframe_id = \"mag_0\"\nc = [1, 0, 0, 0, 1, 0, 0, 0, 1]\nb_ut = [0, 0, 0]\n\
                    [[sensor]]\nframe_id = \"mag_1\"\nc = [nan, 0, 0, 0, 1, 0, 0, 0, 1]\nb_ut = [0, 0, 0]\n";
        let e = from_str(text, &frames).unwrap_err().to_string();
        assert_eq!(
            e,
            "line 6: sensor mag_1: calibration θ must be finite (C and b_ut)"
        );
    }
}
