//! Earth's field of a generated world: a centred dipole.
//!
//! At magnetic latitude λ a centred dipole with equatorial surface field B0 gives a
//! horizontal component H = B0 cos λ towards magnetic north and a vertical one
//! Z = 2 B0 sin λ, downward in the northern hemisphere; with declination D, in the
//! world's frame (x east, y north, z up, as worlds/warehouse.toml's field is):
//!
//! ```text
//! B = (H sin D, H cos D, −2 B0 sin λ),   |B| = B0 √(1 + 3 sin² λ),   tan I = 2 tan λ
//! ```
//!
//! λ = 0°: (0, 30, 0) µT; 45°: H 21, Z −42; 70°: H 10, Z −56. The real field departs
//! from a dipole by up to ~20 % (WMM/IGRF); for a suite of buildings the dipole's
//! span of horizontal and vertical parts is what matters.

/// Equatorial surface field of the dipole, µT (the IGRF dipole term is ~29.4 µT).
pub const B0_UT: f64 = 30.0;

/// The field (µT, x east, y north, z up) at a magnetic latitude and declination,
/// rounded to 0.01 µT as the file writes it.
pub fn dipole_earth_ut(latitude_deg: f64, declination_deg: f64) -> [f64; 3] {
    let (lat, dec) = (latitude_deg.to_radians(), declination_deg.to_radians());
    let h = B0_UT * lat.cos();
    [h * dec.sin(), h * dec.cos(), -2.0 * B0_UT * lat.sin()]
        .map(|v| (v * 100.0).round() / 100.0 + 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dipole_field_at_known_latitudes() {
        assert_eq!(dipole_earth_ut(0.0, 0.0), [0.0, 30.0, 0.0]);
        let b = dipole_earth_ut(45.0, 0.0);
        assert!(
            (b[1] - 21.21).abs() < 0.01 && (b[2] + 42.43).abs() < 0.01,
            "{b:?}"
        );
        let s = dipole_earth_ut(-70.0, 10.0);
        let h = s[0].hypot(s[1]);
        assert!(
            (h - 10.26).abs() < 0.01 && (s[2] - 56.38).abs() < 0.01,
            "{s:?}"
        );
        let total = (h * h + s[2] * s[2]).sqrt();
        let expected = B0_UT * (1.0 + 3.0 * 70f64.to_radians().sin().powi(2)).sqrt();
        assert!((total - expected).abs() < 0.02);
    }
}
