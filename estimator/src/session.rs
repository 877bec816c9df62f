//! An estimation session: one method over one log with one map, as `magsim
//! estimate`, `compare`, the demo and the tests run it.
//!
//! The session gets what a real robot has — raw readings, wheel odometry, the
//! extrinsics, the map — and a start pose: the log's first ground-truth pose plus
//! noise of σ = 5 cm per axis and 1° in yaw ([`StartNoise`], seeded), as a robot
//! placed by hand at a surveyed spot. Nothing else of the truth is read. With a
//! pre-calibration the raw readings are corrected first, and the θ reported is
//! the composite of both (`C = C_e C_p`, `b = C_e b_p + b_e`).

use std::path::Path;

use magsim_msgs::Calibration;
use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};
use crate::localizer::{drive, Localizer, Planar, Run};
use crate::log::RobotInput;
use crate::map::GridMap;
use crate::particles::ParticleConfig;
use crate::rbpf::RbpfConfig;
use crate::roslac::RoslacConfig;

/// The estimators magsim has.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Method {
    /// RoSLAC (paper Section IV): joint localization and calibration.
    #[default]
    Roslac,
    /// Particle filter, pure localization (n = 3000).
    Pf,
    /// Rao-Blackwellised particle filter with joint calibration (n = 3000).
    Rbpf,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Roslac, Method::Pf, Method::Rbpf];

    /// The name on the command line, in logs and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::Roslac => "roslac",
            Method::Pf => "pf",
            Method::Rbpf => "rbpf",
        }
    }

    /// Whether the method estimates θ (PF keeps the calibration it is given, so it
    /// reports none and scores `null`).
    pub fn estimates_calibration(self) -> bool {
        !matches!(self, Method::Pf)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| Error::Invalid {
                what: format!("unknown method '{s}' (known: roslac, pf, rbpf)"),
            })
    }
}

/// Start-pose noise: a robot placed by hand at a surveyed spot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartNoise {
    /// Per axis, m. Default 0.05.
    pub sigma_m: f64,
    /// Yaw, rad. Default 0.0175 (1°).
    pub sigma_rad: f64,
    /// A deliberate error before the noise, in the true start pose's frame (x,
    /// y in m, yaw in rad): a wrong start, to test a method's recovery
    /// (`magsim estimate --start-offset`). Default none.
    pub offset: Planar,
}

impl Default for StartNoise {
    fn default() -> Self {
        Self {
            sigma_m: 0.05,
            sigma_rad: 0.0175,
            offset: Planar::default(),
        }
    }
}

/// How to run a session.
#[derive(Clone, Debug, Default)]
pub struct SessionConfig {
    pub method: Method,
    /// Seed of the start-pose noise and of the particle filters' randomness.
    pub seed: u64,
    pub roslac: RoslacConfig,
    /// PF's settings (`seed` is replaced by the session's).
    pub pf: ParticleConfig,
    /// RBPF's settings (its particle set's `seed` is replaced by the session's).
    pub rbpf: RbpfConfig,
    /// θ applied to the raw readings before the method sees them.
    pub precalibration: Option<Vec<Calibration>>,
    pub start_noise: StartNoise,
    /// How the log's readings are grouped into frames ([`estimate_files`]).
    pub read: crate::log::ReadOptions,
}

/// A method run over a log.
pub struct Outcome {
    pub method: Method,
    pub run: Run,
    /// What the method saw (pre-calibrated readings, if a pre-calibration was given).
    pub input: RobotInput,
    pub start: Planar,
    /// The base's height, kept from the start pose (the floor is flat).
    pub z0: f64,
    /// The seed and start-pose noise the session ran with.
    pub seed: u64,
    pub start_noise: StartNoise,
}

impl Outcome {
    /// The calibration the method reports at the end, by frame id (`None` for a
    /// method that does not estimate it).
    pub fn final_calibration(&self) -> Option<Vec<(String, Calibration)>> {
        if !self.method.estimates_calibration() {
            return None;
        }
        let last = self.run.estimates.last()?;
        Some(
            self.input
                .frame_ids()
                .into_iter()
                .zip(last.calibration.iter().copied())
                .collect(),
        )
    }
}

/// The start pose from the first ground-truth pose: (x, y, yaw) moved by the
/// offset, with noise, and z.
pub fn start_pose(first: &Isometry3<f64>, noise: &StartNoise, seed: u64) -> Result<(Planar, f64)> {
    let normal = |s: f64| {
        Normal::new(0.0, s).map_err(|_| Error::Invalid {
            what: format!("start-pose noise σ must be finite and ≥ 0, got {s}"),
        })
    };
    let (n_xy, n_yaw) = (normal(noise.sigma_m)?, normal(noise.sigma_rad)?);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (_, _, yaw) = first.rotation.euler_angles();
    let t = first.translation.vector;
    let off = Planar::new(t.x, t.y, yaw).compose(&noise.offset);
    let start = Planar::new(
        off.x + n_xy.sample(&mut rng),
        off.y + n_xy.sample(&mut rng),
        off.yaw + n_yaw.sample(&mut rng),
    );
    Ok((start, t.z))
}

/// Run `config.method` over `input` with `map`, starting near `first_pose`.
pub fn estimate(
    mut input: RobotInput,
    map: GridMap,
    first_pose: &Isometry3<f64>,
    config: &SessionConfig,
) -> Result<Outcome> {
    match config.method {
        Method::Pf => config.pf.check()?,
        Method::Rbpf => config.rbpf.check()?,
        Method::Roslac => config.roslac.check()?,
    }
    if let Some(pre) = &config.precalibration {
        if pre.len() != input.sensors.len() {
            return Err(Error::Invalid {
                what: format!(
                    "the pre-calibration has {} sensors, the log {}",
                    pre.len(),
                    input.sensors.len()
                ),
            });
        }
        for frame in &mut input.frames {
            for (r, c) in frame.readings_ut.iter_mut().zip(pre) {
                *r = r.map(|b| c.apply(&b));
            }
        }
    }
    let (start, z0) = start_pose(first_pose, &config.start_noise, config.seed)?;
    let dead_reckoned_off = dead_reckoned_off_map(&input, &map, &start)?;
    let extent = map.extent();
    let extrinsics = input.extrinsics();
    let levers: Vec<Vector3<f64>> = extrinsics.iter().map(|(_, p)| *p).collect();
    let mut localizer: Box<dyn Localizer> = match config.method {
        Method::Roslac => Box::new(
            crate::roslac::Roslac::new(config.roslac.clone(), map, extrinsics, start, z0)
                .with_seed(config.seed),
        ),
        Method::Pf => Box::new(crate::pf::ParticleFilter::new(
            ParticleConfig {
                seed: config.seed,
                ..config.pf.clone()
            },
            map,
            extrinsics,
            start,
            z0,
        )),
        Method::Rbpf => Box::new(crate::rbpf::Rbpf::new(
            RbpfConfig {
                particles: ParticleConfig {
                    seed: config.seed,
                    ..config.rbpf.particles.clone()
                },
                ..config.rbpf.clone()
            },
            map,
            extrinsics,
            start,
            z0,
        )),
    };
    let mut run = drive(localizer.as_mut(), &input);
    run.off_map_sensors = run
        .estimates
        .iter()
        .map(|e| off_map_sensors(&extent, &e.pose, &levers))
        .collect();
    run.warnings.extend(odometry_gaps(&input));
    run.warnings
        .extend(coverage(&input, &extent, &start, dead_reckoned_off, &run));
    if let Some(pre) = &config.precalibration {
        for e in &mut run.estimates {
            for (c, p) in e.calibration.iter_mut().zip(pre) {
                *c = c.after(p);
            }
        }
    }
    Ok(Outcome {
        method: config.method,
        run,
        input,
        start,
        z0,
        seed: config.seed,
        start_noise: config.start_noise,
    })
}

/// A gap in odometry is longer than this many of the odometry's own median periods
/// (a recorder that drops a message or two is not a gap; odometry that stops for
/// seconds while readings go on is).
const ODOMETRY_GAP_PERIODS: f64 = 10.0;

/// Readings where odometry is missing: the estimate holds the last odometry pose
/// there (the robot seems to stand still), so the user is told how much of the run
/// that is.
fn odometry_gaps(input: &RobotInput) -> Option<String> {
    let odom = &input.odometry;
    let mut periods: Vec<u64> = odom.windows(2).map(|w| w[1].t_ns - w[0].t_ns).collect();
    let median = crate::log::stamps::median(&mut periods)? as f64;
    let gap_ns = (median * ODOMETRY_GAP_PERIODS).max(1.0);
    let far = |t: u64| {
        let i = odom.partition_point(|o| o.t_ns <= t);
        let before = i.checked_sub(1).map(|k| t - odom[k].t_ns);
        let after = odom.get(i).map(|o| o.t_ns - t);
        // Inside a gap: the samples either side are more than a gap apart.
        match (before, after) {
            (Some(b), Some(a)) => (a + b) as f64 > gap_ns,
            (Some(b), None) => b as f64 > gap_ns,
            (None, Some(a)) => a as f64 > gap_ns,
            (None, None) => true,
        }
    };
    let frames = input.frames.iter().filter(|f| far(f.t_ns)).count();
    (frames > 0).then(|| {
        format!(
            "{frames} of {} frames fall in gaps of the odometry (no /odom for more than {:.2} s): the estimate holds the last odometry pose there",
            input.frames.len(),
            gap_ns * 1e-9
        )
    })
}

/// Dead-reckoned odometry poses (from the start) off the map's extent.
fn dead_reckoned_off_map(input: &RobotInput, map: &GridMap, start: &Planar) -> Result<usize> {
    let Some(&o0) = input.odometry.first() else {
        return Err(Error::Invalid {
            what: "no wheel odometry: the estimators need it between readings".into(),
        });
    };
    let origin = Planar::new(o0.x, o0.y, o0.yaw);
    Ok(input
        .odometry
        .iter()
        .filter(|o| {
            let p = start.compose(&origin.between(&Planar::new(o.x, o.y, o.yaw)));
            !map.contains(p.x, p.y)
        })
        .count())
}

/// Sensors off the map's extent with the base at `pose` (their readings carry no
/// information there: [`crate::map::OFF_MAP_SIGMA_UT`]).
fn off_map_sensors(extent: &[[f64; 2]; 2], pose: &Planar, levers: &[Vector3<f64>]) -> u8 {
    let r = crate::localizer::rot_z(pose.yaw);
    levers
        .iter()
        .filter(|lever| {
            let p = r * *lever;
            !crate::map::within(extent, pose.x + p.x, pose.y + p.y)
        })
        .count()
        .min(usize::from(u8::MAX)) as u8
}

/// How much of the run lies off the map, as one warning (`None` if no estimate
/// does and the start is on it): the estimates with a sensor off the map (flagged
/// per frame in `/estimate/diagnostics`), and the dead-reckoned route from the
/// start for comparison. Not a refusal: off the
/// map the readings carry no information ([`crate::map::OFF_MAP_SIGMA_UT`]) and
/// the estimate follows odometry there.
fn coverage(
    input: &RobotInput,
    extent: &[[f64; 2]; 2],
    start: &Planar,
    dead_reckoned_off: usize,
    run: &Run,
) -> Option<String> {
    let estimates_off = run.off_map_sensors.iter().filter(|&&n| n > 0).count();
    let start_on = crate::map::within(extent, start.x, start.y);
    // Dead reckoning drifts off a map's edge where the estimate stays on it: only
    // estimates (or the start) off the map are worth a warning.
    (estimates_off > 0 || !start_on).then(|| {
        format!(
            "{dead_reckoned_off} of {} odometry poses (dead-reckoned from the start{}) and {estimates_off} of {} estimates (a sensor off it: off_map_sensors in /estimate/diagnostics) lie off the map's extent {:?}: readings there carry no information (map σ {} µT) and the estimate follows odometry",
            input.odometry.len(),
            if start_on { "" } else { ", which is itself off the map" },
            run.estimates.len(),
            extent,
            crate::map::OFF_MAP_SIGMA_UT
        )
    })
}

/// [`estimate`] from files: the log (readings, odometry, extrinsics, and its first
/// ground-truth pose as the start), the map, and an optional pre-calibration file.
pub fn estimate_files(
    log: &Path,
    map_path: &Path,
    precalibration: Option<&Path>,
    mut config: SessionConfig,
) -> Result<Outcome> {
    let input = crate::log::read_robot_input_with(log, &config.read)?;
    let map = GridMap::read(map_path)?;
    if let Some(path) = precalibration {
        config.precalibration = Some(magsim_msgs::calibration::read_file(
            path,
            &input.frame_ids(),
        )?);
    }
    let (_, first) = crate::log::read_first_pose_with(log, config.read.profile.as_deref())?;
    estimate(input, map, &first, &config).map_err(|e| match e {
        Error::Invalid { what } => Error::Invalid {
            what: format!("{} with {}: {what}", log.display(), map_path.display()),
        },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::{Frame, OdomSample, ReadReport};

    /// An unknown method name once fell through to RoSLAC.
    #[test]
    fn an_unknown_method_is_refused() {
        let e = "ekf".parse::<Method>().unwrap_err().to_string();
        assert!(
            e.contains("unknown method 'ekf'") && e.contains("roslac"),
            "{e}"
        );
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
    }

    /// A start offset moves the start in the true start pose's frame.
    #[test]
    fn a_start_offset_is_in_the_true_start_frame() {
        let first = Isometry3::new(
            Vector3::new(3.0, 4.0, 0.2),
            Vector3::z() * std::f64::consts::FRAC_PI_2,
        );
        let exact = StartNoise {
            sigma_m: 0.0,
            sigma_rad: 0.0,
            offset: Planar::new(1.0, 0.5, 0.3),
        };
        let (start, z) = start_pose(&first, &exact, 1).unwrap();
        // Heading +y: 1 m ahead is +y, 0.5 m left is −x.
        assert!((start.x - 2.5).abs() < 1e-12 && (start.y - 5.0).abs() < 1e-12);
        assert!((start.yaw - (std::f64::consts::FRAC_PI_2 + 0.3)).abs() < 1e-12);
        assert_eq!(z, 0.2);
    }

    /// Readings with no odometry for minutes were used silently with a robot that
    /// seemed to stand still.
    #[test]
    fn readings_without_odometry_are_counted() {
        let odom = |t_s: f64| OdomSample {
            t_ns: (t_s * 1e9) as u64,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let input = |odometry: Vec<OdomSample>| RobotInput {
            sensors: Vec::new(),
            frames: (0..1000)
                .map(|k| Frame {
                    t_ns: k * 10_000_000,
                    readings_ut: Vec::new(),
                    skipped: 0,
                })
                .collect(),
            odometry,
            report: ReadReport::default(),
            non_finite: 0,
        };
        // 50 Hz odometry for the first 4 s of 10 s of readings: the gap is ten
        // periods (0.2 s) past the last sample at 3.98 s, so frames from 4.19 s on.
        let stops = input((0..200).map(|k| odom(k as f64 * 0.02)).collect());
        let w = odometry_gaps(&stops).expect("a warning");
        assert!(w.starts_with("581 of 1000 frames"), "{w}");
        // One dropped message is not a gap.
        let mut steady: Vec<OdomSample> = (0..500).map(|k| odom(k as f64 * 0.02)).collect();
        steady.remove(100);
        assert_eq!(odometry_gaps(&input(steady)), None);
    }
}
