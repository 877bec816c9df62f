//! Reading a TUM trajectory (`t x y z qx qy qz qw`, whitespace separated, `#`
//! comments, t in seconds), the format [`super::write_tum`] writes and evo, ORB-SLAM
//! and most SLAM tools read and write: an external estimator's poses for
//! `magsim score --estimate FILE.tum`.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::error::{Error, Result};

/// Largest accepted | ‖q‖ − 1 |. A file written with d decimals has each of the four
/// components rounded by up to 0.5·10⁻ᵈ, so ‖q‖ is off by at most 10⁻ᵈ; 10⁻³
/// accepts files with 3 or more decimals (the TUM RGB-D benchmark's own ground truth
/// has 4) and still refuses what is not a quaternion at all (Euler angles, a column
/// shifted in, a zero row). Accepted quaternions are normalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The poses of a TUM file by stamp (ns). Every malformed line — wrong column
/// count, a value that is not a finite number, a time not after the line before,
/// a quaternion that is not unit within [`QUATERNION_NORM_TOLERANCE`] — is one
/// error naming `file:line`.
pub fn read_tum(path: &Path) -> Result<BTreeMap<u64, Isometry3<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let mut poses = BTreeMap::new();
    let mut last: Option<(u64, usize)> = None;
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let at = |what: String| Error::Invalid {
            what: format!("{}:{n}: {what}", path.display()),
        };
        let line = line.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(at(format!(
                "{} columns, a TUM pose has 8 (t x y z qx qy qz qw)",
                fields.len()
            )));
        }
        let t_ns = seconds_to_ns(fields[0])
            .ok_or_else(|| at(format!("time '{}' is not a time ≥ 0 in seconds", fields[0])))?;
        let mut v = [0.0; 7];
        for (k, (slot, field)) in v.iter_mut().zip(&fields[1..]).enumerate() {
            *slot = field
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    let name = ["x", "y", "z", "qx", "qy", "qz", "qw"][k];
                    at(format!("{name} '{field}' is not a finite number"))
                })?;
        }
        if let Some((before, line_before)) = last {
            if t_ns <= before {
                return Err(at(format!(
                    "time {} s is not after line {line_before}'s (times must increase)",
                    fields[0]
                )));
            }
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(at(format!(
                "quaternion (qx qy qz qw) has norm {:.6}, not 1 within {QUATERNION_NORM_TOLERANCE}",
                q.norm()
            )));
        }
        let pose = Isometry3::from_parts(
            Translation3::new(v[0], v[1], v[2]),
            UnitQuaternion::from_quaternion(q),
        );
        poses.insert(t_ns, pose);
        last = Some((t_ns, n));
    }
    if poses.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no poses (an empty TUM trajectory)".into(),
        });
    }
    Ok(poses)
}

/// Seconds as written (`12.345678901`) to ns, exactly for plain decimals — an
/// epoch stamp (1.7·10⁹ s) has more digits than an f64 holds to the ns — and by
/// f64 for exponent notation. `None`: not a number, negative or out of range.
fn seconds_to_ns(field: &str) -> Option<u64> {
    let (whole, fraction) = field.split_once('.').unwrap_or((field, ""));
    let digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if !whole.is_empty() && digits(whole) && digits(fraction) {
        let mut ns: String = fraction.chars().take(9).collect();
        while ns.len() < 9 {
            ns.push('0');
        }
        // Digits past the ns are rounded, not cut.
        let round_up = fraction.as_bytes().get(9).is_some_and(|&b| b >= b'5');
        let s: u64 = whole.parse().ok()?;
        let ns: u64 = ns.parse().ok()?;
        return s
            .checked_mul(1_000_000_000)?
            .checked_add(ns + u64::from(round_up));
    }
    let s: f64 = field.parse().ok()?;
    (s.is_finite() && s >= 0.0 && s < u64::MAX as f64 * 1e-9).then(|| (s * 1e9).round() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_are_read_to_the_nanosecond() {
        assert_eq!(seconds_to_ns("12.345678901"), Some(12_345_678_901));
        assert_eq!(
            seconds_to_ns("1765780000.000000001"),
            Some(1_765_780_000_000_000_001)
        );
        assert_eq!(seconds_to_ns("3"), Some(3_000_000_000));
        assert_eq!(seconds_to_ns("0.5"), Some(500_000_000));
        assert_eq!(seconds_to_ns("0.0000000015"), Some(2));
        assert_eq!(seconds_to_ns("1.5e-3"), Some(1_500_000));
        assert_eq!(seconds_to_ns("-1.0"), None);
        assert_eq!(seconds_to_ns("abc"), None);
        assert_eq!(seconds_to_ns("nan"), None);
    }

    #[test]
    fn what_write_tum_writes_reads_back() {
        let path = std::env::temp_dir().join(format!("magsim-tum-test-{}.tum", std::process::id()));
        let poses: BTreeMap<u64, Isometry3<f64>> = (0..5u64)
            .map(|k| {
                let p = Isometry3::new(
                    nalgebra::Vector3::new(k as f64 * 0.1, 2.0, 0.1),
                    nalgebra::Vector3::new(0.0, 0.0, k as f64 * 0.7),
                );
                (1_000_000_000 + k * 10_000_001, p)
            })
            .collect();
        super::super::write_tum(&path, poses.iter().map(|(t, p)| (*t, p))).unwrap();
        let back = read_tum(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(
            back.keys().collect::<Vec<_>>(),
            poses.keys().collect::<Vec<_>>()
        );
        for (a, b) in back.values().zip(poses.values()) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-8);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-8);
        }
    }
}
