//! PF (paper V-B baseline): pure localization with a fixed calibration (identity,
//! or a pre-calibration applied to the readings beforehand). Each particle is
//! weighted by every sensor's calibrated reading against the map at the particle's
//! sensor pose, with σ² = `reading_sigma_ut`² + the map's σ² (see [`crate::particles`]
//! for motion, scheduling and resampling).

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
        let s2 = self.set.config.reading_sigma_ut.powi(2);
        let this = &*self;
        let log_ls: Vec<f64> = this
            .set
            .poses
            .par_iter()
            .with_min_len(64)
            .map(|pose| {
                let mut log_l = 0.0;
                for (i, raw) in readings.iter().enumerate() {
                    let Some(raw) = raw else { continue };
                    let (expected, map_sigma) =
                        field_only(&this.map, pose, this.z0, &this.extrinsics[i]);
                    let r = this.calibration[i].apply(raw) - expected;
                    log_l -= 0.5 * r.norm_squared() / (s2 + map_sigma * map_sigma);
                }
                log_l
            })
            .collect();
        self.set.reweight(&log_ls);
    }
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
        }
    }
}
