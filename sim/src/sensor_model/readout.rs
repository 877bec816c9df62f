//! A sensor model at work over one run: the offsets' random walks, the previous
//! step's field (for the axes sampled before the stamp), the sample clock, and the
//! model's own RNG stream.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use super::SensorModel;
use crate::sensors::Calibration;

/// The RNG stream of the sensor models, apart from the run's stream 0 (Gaussian
/// noise, random distortions), so that a model never shifts the run's other draws.
const SENSOR_MODEL_STREAM: u64 = 1;

/// Quantise a raw reading (µT) to the sensor's counts and back: `round(v / lsb)`
/// counts, clamped to the last count inside ±`range_ut` (saturation). With `lsb_ut`
/// 0 the output is continuous and only clamped.
pub fn quantise(raw_ut: Vector3<f64>, lsb_ut: f64, range_ut: [f64; 3]) -> Vector3<f64> {
    Vector3::from_fn(|k, _| {
        let v = raw_ut[k];
        if lsb_ut > 0.0 {
            // A datasheet's range is a whole number of counts; the relative tolerance
            // keeps 800 µT / (1/75 µT) from rounding down to 59 999 in floating point.
            let full_scale_counts = (range_ut[k] / lsb_ut * (1.0 + 1e-12)).floor();
            (v / lsb_ut)
                .round()
                .clamp(-full_scale_counts, full_scale_counts)
                * lsb_ut
        } else {
            v.clamp(-range_ut[k], range_ut[k])
        }
    })
}

/// Per-sensor state.
#[derive(Clone, Debug)]
struct SensorState {
    /// The random-walk part of the offset, µT (raw units).
    walk_ut: Vector3<f64>,
    /// The ideal raw value at the previous physics step, µT.
    previous_ut: Option<Vector3<f64>>,
}

/// One run's readout of all sensors through one model.
#[derive(Clone, Debug)]
pub struct Readout {
    model: SensorModel,
    rng: rand_chacha::ChaCha8Rng,
    sensors: Vec<SensorState>,
    step_s: f64,
    /// The index of the last sample period a reading was published for.
    last_sample: Option<u64>,
    published: bool,
}

impl Readout {
    /// The readout of `n` sensors, physics steps of `step_s`, seeded by the run's seed.
    pub fn new(model: SensorModel, n: usize, seed: u64, step_s: f64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(SENSOR_MODEL_STREAM);
        Self {
            model,
            rng,
            sensors: vec![
                SensorState {
                    walk_ut: Vector3::zeros(),
                    previous_ut: None,
                };
                n
            ],
            step_s,
            last_sample: None,
            published: false,
        }
    }

    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    /// Start the physics step at `t_s`: advance the offsets' random walks by one
    /// step and say whether a new sample completed since the last step (readings
    /// are published only then).
    pub fn begin_step(&mut self, t_s: f64) -> bool {
        let walk = self.model.drift.random_walk_ut_per_sqrt_s;
        if walk.iter().any(|s| *s > 0.0) {
            let sqrt_dt = self.step_s.sqrt();
            for s in &mut self.sensors {
                for (k, sigma) in walk.iter().enumerate() {
                    let z: f64 = StandardNormal.sample(&mut self.rng);
                    s.walk_ut[k] += sigma * sqrt_dt * z;
                }
            }
        }
        self.published = match self.model.rate_hz {
            None => true,
            Some(rate) => {
                // Tolerance: a sample exactly at a step's time belongs to that step.
                let sample = (t_s * rate + 1e-9).floor() as u64;
                let new = self.last_sample != Some(sample);
                self.last_sample = Some(sample);
                new
            }
        };
        self.published
    }

    /// The offset of sensor `i` at `t_s` (raw units, µT): random walk plus
    /// temperature term.
    pub fn offset_ut(&self, i: usize, t_s: f64) -> Vector3<f64> {
        let dt_c = self.model.temperature.at(t_s) - self.model.temperature.reference_c;
        let tempco = Vector3::from(self.model.drift.tempco_ut_per_c);
        self.sensors[i].walk_ut + tempco * dt_c
    }

    /// θ of sensor `i` at `t_s`, given its fixed distortion: the offset moves b by
    /// `−C o(t)` (module docs).
    pub fn calibration_at(&self, i: usize, t_s: f64, distortion: &Calibration) -> Calibration {
        Calibration {
            c: distortion.c,
            b_ut: distortion.b_ut - distortion.c * self.offset_ut(i, t_s),
        }
    }

    /// Whether θ changes over the run (then `/truth/calibration` is written at 1 Hz).
    pub fn drifts(&self) -> bool {
        self.model.drift.is_active(&self.model.temperature)
    }

    /// Sensor `i`'s reading at `t_s` from its ideal raw value (µT), in step order.
    /// Called for every sensor at every step (the previous value feeds the axes
    /// sampled before the stamp); `None` when no new sample completed this step.
    pub fn read(&mut self, i: usize, t_s: f64, ideal_raw_ut: Vector3<f64>) -> Option<Vector3<f64>> {
        self.read_lagged(i, t_s, ideal_raw_ut, None)
    }

    /// [`Readout::read`] for a field with a part too fast to interpolate over a
    /// physics step (a 50/60 Hz mains field changes sign within 10 ms): `ideal_raw_ut`
    /// is the rest, interpolated to each axis's instant as in `read`, and
    /// `fast_raw_ut[k]` the fast part's axis k (raw units, µT) already taken at axis
    /// k's own instant, stamp minus [`SensorModel::axis_lag_s`].
    pub fn read_lagged(
        &mut self,
        i: usize,
        t_s: f64,
        ideal_raw_ut: Vector3<f64>,
        fast_raw_ut: Option<Vector3<f64>>,
    ) -> Option<Vector3<f64>> {
        let previous = self.sensors[i].previous_ut.replace(ideal_raw_ut);
        if !self.published {
            return None;
        }
        // Axis k was converted lag_k before the stamp: interpolate between the
        // previous step's value and this one's.
        let sampled = Vector3::from_fn(|k, _| {
            let lag = self.model.axis_lag_s(k).min(self.step_s);
            match previous {
                Some(p) if lag > 0.0 => {
                    let w = lag / self.step_s;
                    ideal_raw_ut[k] * (1.0 - w) + p[k] * w
                }
                _ => ideal_raw_ut[k],
            }
        });
        let noise = Vector3::from_fn(|k, _| {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            self.model.noise_rms_ut[k] * z
        });
        let sampled = match fast_raw_ut {
            Some(fast) => sampled + fast,
            None => sampled,
        };
        let raw = sampled + self.offset_ut(i, t_s) + noise;
        Some(quantise(raw, self.model.lsb_ut, self.model.range_ut))
    }
}
