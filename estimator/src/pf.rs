//! PF (paper V-B baseline): pure localization with a fixed calibration (identity,
//! or a pre-calibration applied to the readings beforehand). Each particle is
//! weighted by every sensor's calibrated reading against the map at the particle's
//! sensor pose, with σ² = `reading_sigma_ut`² + the map's σ² at the estimate,
//! one value per sensor shared by every particle (see [`crate::particles`] for
//! motion, scheduling and resampling). A per-particle σ puts the Gaussian's
//! normaliser in the weights and draws the set to where the map is sure: on the
//! suite's arctic plant, p-cal input, 0.83 m against 0.20 m shared (README, "RBPF
//! and the map's σ", which also says why RBPF keeps a constant σ).

use magsim_msgs::Calibration;
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::localizer::{Estimate, Localizer, Planar};
use crate::map::GridMap;
use crate::particles::{ParticleConfig, ParticleSet};
use crate::sensor_model::{field_only, Mounting};

pub struct ParticleFilter {
    set: ParticleSet,
    map: GridMap,
    extrinsics: Vec<Mounting>,
    z0: f64,
    /// The calibration applied to the readings (not estimated).
    calibration: Vec<Calibration>,
}

impl ParticleFilter {
    pub fn new(
        config: ParticleConfig,
        map: GridMap,
        extrinsics: Vec<Mounting>,
        start: Planar,
        z0: f64,
    ) -> Self {
        let n = extrinsics.len();
        Self {
            set: ParticleSet::new(config, start),
            map,
            extrinsics,
            z0,
            calibration: vec![Calibration::identity(); n],
        }
    }

    fn update(&mut self, readings: &[Option<Vector3<f64>>]) {
        let at = Placement {
            map: &self.map,
            extrinsics: &self.extrinsics,
            z0: self.z0,
        };
        let s2 = self.set.config.reading_sigma_ut.powi(2);
        let variances = shared_variances(&at, &self.set.estimate, readings, s2);
        let log_ls = shared_log_likelihoods(
            &self.set.poses,
            &at,
            &self.calibration,
            readings,
            &variances,
        );
        self.set.reweight(&log_ls);
    }
}

/// Where readings are predicted: the map, the sensors' mountings and the base's height.
pub struct Placement<'a> {
    pub map: &'a GridMap,
    pub extrinsics: &'a [Mounting],
    pub z0: f64,
}

/// Each present reading's variance for a whole particle set: `reading_var_ut2`
/// plus the map's σ² at the sensor's pose from `estimate`; `None` for a sensor
/// without a reading or off the map there (it weighs no particle).
pub fn shared_variances(
    at: &Placement,
    estimate: &Planar,
    readings: &[Option<Vector3<f64>>],
    reading_var_ut2: f64,
) -> Vec<Option<f64>> {
    readings
        .iter()
        .zip(at.extrinsics)
        .map(|(raw, mounting)| {
            raw.as_ref()?;
            let (_, map_sigma) = field_only(at.map, estimate, at.z0, mounting);
            (map_sigma < crate::map::OFF_MAP_SIGMA_UT)
                .then_some(reading_var_ut2 + map_sigma * map_sigma)
        })
        .collect()
}

/// Each pose's log-likelihood of one frame's readings with one variance per
/// sensor for every pose ([`shared_variances`]): the normaliser is common, so
/// it is left out.
pub fn shared_log_likelihoods(
    poses: &[Planar],
    at: &Placement,
    calibration: &[Calibration],
    readings: &[Option<Vector3<f64>>],
    variances: &[Option<f64>],
) -> Vec<f64> {
    poses
        .par_iter()
        .with_min_len(64)
        .map(|pose| {
            let mut log_l = 0.0;
            for (i, (var, raw)) in variances.iter().zip(readings).enumerate() {
                let (Some(var), Some(raw)) = (var, raw) else {
                    continue;
                };
                let (expected, _) = field_only(at.map, pose, at.z0, &at.extrinsics[i]);
                log_l -= 0.5 * (calibration[i].apply(raw) - expected).norm_squared() / var;
            }
            log_l
        })
        .collect()
}

/// Each pose's log-likelihood of one frame's readings (see [`residuals`] for
/// what each reading's σ² holds). The Gaussian's normaliser (−3/2 ln σ² per
/// reading) is kept: σ differs between particles (a GP map is surer near its
/// survey; off the map σ is huge), and without it a particle where the map knows
/// nothing would fit every reading best.
///
/// With `outlier_chi2`, each reading's Gaussian is mixed with an outlier density
/// ([`crate::particles::outlier_mixture`]).
pub fn log_likelihoods(
    poses: &[Planar],
    at: &Placement,
    calibration: &[Calibration],
    readings: &[Option<Vector3<f64>>],
    reading_sigma_ut: f64,
    heading_spread_rad: f64,
    outlier_chi2: Option<f64>,
) -> Vec<f64> {
    poses
        .par_iter()
        .with_min_len(64)
        .map(|pose| {
            residuals(
                pose,
                at,
                calibration,
                readings,
                reading_sigma_ut,
                heading_spread_rad,
            )
            .map(|(r2, var)| {
                crate::particles::reading_log_likelihood(r2 / var, outlier_chi2) - 1.5 * var.ln()
            })
            .sum()
        })
        .collect()
}

/// Each present reading of one frame at `pose`, calibrated by its sensor's θ,
/// against the map at its sensor's pose: the squared residual, µT², and its
/// expected variance σ² = `reading_sigma_ut`² + the map's σ² there +
/// (|B_map| · `heading_spread_rad`)², the field change that a heading error of
/// that size makes (for a particle set whose poses lie that far apart; 0 for none).
pub fn residuals<'a>(
    pose: &'a Planar,
    at: &'a Placement,
    calibration: &'a [Calibration],
    readings: &'a [Option<Vector3<f64>>],
    reading_sigma_ut: f64,
    heading_spread_rad: f64,
) -> impl Iterator<Item = (f64, f64)> + 'a {
    let (s2, h2) = (reading_sigma_ut.powi(2), heading_spread_rad.powi(2));
    readings.iter().enumerate().filter_map(move |(i, raw)| {
        let raw = raw.as_ref()?;
        let (expected, map_sigma) = field_only(at.map, pose, at.z0, &at.extrinsics[i]);
        let r = calibration[i].apply(raw) - expected;
        let var = s2 + map_sigma * map_sigma + expected.norm_squared() * h2;
        Some((r.norm_squared(), var))
    })
}

impl Localizer for ParticleFilter {
    fn name(&self) -> &'static str {
        "pf"
    }

    fn warnings(&self) -> Vec<String> {
        self.set.warnings()
    }

    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate {
        if let Some(increment) = self.set.advance(odom) {
            self.set.predict(&increment);
            self.update(readings_ut);
            self.set.finish_update(&increment);
        }
        Estimate {
            pose: self.set.estimate,
            calibration: self.calibration.clone(),
            residual_ut: 0.0,
            degeneracy: None,
            health: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// The heading spread widens each reading's σ² by (|B| · spread)²: with a
    /// uniform 50 µT field and a reading 1 µT off, σ_r 0.3 µT and a spread of
    /// 0.02 rad, the log-likelihood is that of σ² = 0.09 + 1.0 µT².
    #[test]
    fn the_heading_spread_widens_the_likelihood_by_the_field_it_turns() {
        let b = [30.0, 0.0, -40.0];
        let map = GridMap::sample([0.0, 0.0], 0.5, 5, 5, vec![0.1, 0.2], "uniform", |_| b);
        let extrinsics: Vec<Mounting> = vec![(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.1))];
        let at = Placement {
            map: &map,
            extrinsics: &extrinsics,
            z0: 0.0,
        };
        let pose = Planar::new(1.0, 1.0, 0.0);
        let reading = vec![Some(Vector3::new(31.0, 0.0, -40.0))];
        let calibration = vec![Calibration::identity()];
        let log_l = |spread: f64| {
            log_likelihoods(&[pose], &at, &calibration, &reading, 0.3, spread, None)[0]
        };
        let expect = |var: f64| -0.5 / var - 1.5 * f64::ln(var);
        assert!((log_l(0.0) - expect(0.09)).abs() < 1e-9, "{}", log_l(0.0));
        assert!(
            (log_l(0.02) - expect(0.09 + 1.0)).abs() < 1e-9,
            "{}",
            log_l(0.02)
        );
    }

    /// Every sensor's map field at `pose` (z = 0), as raw identity-calibrated readings.
    fn noiseless_readings(
        map: &GridMap,
        extrinsics: &[crate::sensor_model::Mounting],
        pose: &Planar,
    ) -> Vec<Option<Vector3<f64>>> {
        extrinsics
            .iter()
            .map(|m| Some(field_only(map, pose, 0.0, m).0))
            .collect()
    }

    /// The failure a per-particle σ has and the shared one does not: the true pose
    /// where the map is unsure (σ 3 µT) against a wrong one, three metres on (the
    /// field repeats every metre but for a 0.8 µT/m slope), where the map is sure
    /// (σ 0.1 µT) and misfits each reading by 2.4 µT. With each particle's own σ
    /// the normaliser (−3/2 ln σ² a reading: −3.45 for the truth against −2.87 in
    /// all for the wrong pose) outweighs that misfit and the wrong pose wins; with
    /// the σ at the estimate (the truth's here) shared by both, the better fit wins.
    #[test]
    fn a_shared_sigma_is_not_drawn_to_where_the_map_is_sure() {
        use std::f64::consts::TAU;
        let mut map = GridMap::sample([0.0, 0.0], 0.05, 200, 120, vec![0.1, 0.2], "test", |p| {
            [
                20.0 + 6.0 * (TAU * p[0]).sin(),
                4.0 * (TAU * p[1]).cos(),
                -40.0 + 0.8 * p[0],
            ]
        });
        let (nx, ny) = (map.nx, map.ny);
        map.sigma_ut = Some(
            (0..map.values_ut.len())
                .map(|k| if (k % (nx * ny)) % nx < 100 { 3.0 } else { 0.1 })
                .collect(),
        );
        let extrinsics = crate::sensor_model::ring_of_four();
        let at = Placement {
            map: &map,
            extrinsics: &extrinsics,
            z0: 0.0,
        };
        let (truth, wrong) = (Planar::new(3.5, 3.0, 0.0), Planar::new(6.5, 3.0, 0.0));
        let readings = noiseless_readings(&map, &extrinsics, &truth);
        let calibration = vec![Calibration::identity(); 4];
        let own = log_likelihoods(
            &[truth, wrong],
            &at,
            &calibration,
            &readings,
            1.0,
            0.0,
            None,
        );
        assert!(
            own[1] > own[0],
            "per-particle σ: the sure, wrong pose wins {own:?}"
        );
        let variances = shared_variances(&at, &truth, &readings, 1.0);
        assert_eq!(variances, vec![Some(10.0); 4]);
        let shared =
            shared_log_likelihoods(&[truth, wrong], &at, &calibration, &readings, &variances);
        assert!(shared[0] > shared[1], "shared σ: the truth wins {shared:?}");
        assert_eq!(shared[0], 0.0, "the truth fits exactly");
    }

    /// The search's outlier mixture: one sensor disturbed by 30 µT (an object the
    /// map lacks) draws a Gaussian likelihood to a wrong pose whose map field
    /// happens to be nearer the disturbed reading; with the mixture that reading
    /// costs both poses nearly the same and the other three sensors pick the truth.
    #[test]
    fn an_unexplained_reading_does_not_pick_the_pose_with_the_mixture() {
        use std::f64::consts::TAU;
        let map = GridMap::sample([0.0, 0.0], 0.05, 200, 120, vec![0.1, 0.2], "test", |p| {
            [
                20.0 + 6.0 * (TAU * p[0] / 3.0).sin(),
                4.0 * (TAU * p[1] / 2.0).cos(),
                -40.0,
            ]
        });
        let extrinsics = crate::sensor_model::ring_of_four();
        let at = Placement {
            map: &map,
            extrinsics: &extrinsics,
            z0: 0.0,
        };
        let (truth, wrong) = (Planar::new(3.5, 3.0, 0.0), Planar::new(4.0, 3.0, 0.0));
        let mut readings = noiseless_readings(&map, &extrinsics, &truth);
        // Sensor 0 reads the wrong pose's field there, plus 30 µT along it: the
        // wrong pose misfits it least.
        let at_wrong = field_only(&map, &wrong, 0.0, &extrinsics[0]).0;
        readings[0] = Some(at_wrong + (at_wrong - readings[0].unwrap()).normalize() * 30.0);
        let calibration = vec![Calibration::identity(); 4];
        let l = |outliers| {
            log_likelihoods(
                &[truth, wrong],
                &at,
                &calibration,
                &readings,
                1.0,
                0.0,
                outliers,
            )
        };
        let gaussian = l(None);
        assert!(gaussian[1] > gaussian[0], "Gaussian: {gaussian:?}");
        let mixture = l(Some(crate::particles::OUTLIER_CHI2));
        assert!(mixture[0] > mixture[1], "mixture: {mixture:?}");
    }
}
