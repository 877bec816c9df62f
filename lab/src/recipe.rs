//! The experiment recipe every comparison, the demo and the closed-loop tests run:
//!
//! 1. a survey: the world's survey route with calibrated sensors (a mapping robot
//!    is calibrated beforehand), seed 11;
//! 2. its GP map (`estimator::gp`), 0.1 m grid, layers at 0.1, 0.2 and 0.3 m (or,
//!    with [`MapSource::Truth`], the world's true field on that grid, and no survey);
//! 3. per run seed s, a calibration drive (120 s of the localization route, seed
//!    1000 + s, the run's distortions) and its offline p-cal;
//! 4. the run itself (seed s): the localization route with raw, distorted sensors.
//!
//! A [`Scene`] is what the recipe runs in: a world (with its TOML text, which the
//! logs carry) and a robot.

use std::path::{Path, PathBuf};

use estimator::gp::model::MapModel;
use estimator::map::GridMap;
use magsim_msgs::Calibration;
use sim::run::{RunConfig, RunSummary};
use sim::sensors::DistortionSpec;

use crate::error::Result;

/// A world and a robot.
pub struct Scene {
    pub world: sim::world::World,
    /// The world file's text (attached to every log).
    pub world_text: String,
    pub robot: sim::robot::Robot,
}

impl Scene {
    /// A world file (or the embedded warehouse) and a URDF (or the embedded Scout Mini).
    pub fn load(world: Option<&Path>, robot: Option<&Path>) -> Result<Self> {
        let (world, world_text) = sim::world::World::load(world)?;
        let robot = match robot {
            Some(path) => sim::robot::Robot::from_file(path)?,
            None => sim::robot::Robot::scout_mini(),
        };
        Ok(Self {
            world,
            world_text,
            robot,
        })
    }

    /// The embedded warehouse with the embedded Scout Mini.
    pub fn warehouse() -> Self {
        Self {
            world: sim::world::World::warehouse(),
            world_text: sim::world::WAREHOUSE_TOML.to_string(),
            robot: sim::robot::Robot::scout_mini(),
        }
    }

    /// Generate one run into `out`.
    pub fn generate(&self, config: &RunConfig, out: &Path) -> Result<RunSummary> {
        Ok(sim::run::generate(
            &self.world,
            &self.world_text,
            &self.robot,
            config,
            out,
            &mut |_, _| {},
        )?)
    }
}

/// Where the map the runs are estimated on comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapSource {
    /// A GP regression of the survey with this field model (README "Maps").
    Survey(MapModel),
    /// The world's true field, as surveyed (without movers or later changes), at
    /// the map's nodes: what `magsim map --truth` writes. A perfect map is the
    /// reference that tells a map's share of an estimator's error from the
    /// estimator's own; no survey is driven for it.
    Truth,
}

impl MapSource {
    pub const NAMES: &'static str = "se-fixed, se, curl-free, truth";
    pub const DEFAULT: MapSource = MapSource::Survey(MapModel::DEFAULT);

    /// The line a comparison's tables start with on this source's maps, if any.
    pub fn tables_note(&self) -> Option<&'static str> {
        (*self == MapSource::Truth)
            .then_some("Maps: the world's true field (--map-model truth), not a survey's GP.\n\n")
    }
}

impl std::fmt::Display for MapSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MapSource::Survey(model) => model.fmt(f),
            MapSource::Truth => f.write_str("truth"),
        }
    }
}

impl std::str::FromStr for MapSource {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "truth" => Ok(MapSource::Truth),
            _ => s
                .parse()
                .map(MapSource::Survey)
                .map_err(|_| format!("unknown map model '{s}' (one of {})", Self::NAMES)),
        }
    }
}

/// How a map is built.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSettings {
    /// Grid spacing, m. Default 0.1 (the paper's).
    pub resolution_m: f64,
    /// Heights of the layers, m. Default 0.1, 0.2, 0.3: they bracket the sensors of
    /// a ground robot (the Scout Mini's at 0.20 m), so the map's vertical
    /// interpolation covers a lower or higher mounting.
    pub heights_m: Vec<f64>,
    /// Seed of the survey's LiDAR-like pose noise (and of the fit's window sample).
    pub pose_seed: u64,
    /// The survey's field model, or the true field (README "Maps").
    pub source: MapSource,
}

impl Default for MapSettings {
    fn default() -> Self {
        Self {
            resolution_m: 0.1,
            heights_m: vec![0.1, 0.2, 0.3],
            pose_seed: 0,
            source: MapSource::DEFAULT,
        }
    }
}

impl MapSettings {
    /// The GP regression job that maps a survey with these settings; a truth map has
    /// none (`Recipe::map_survey` makes it from the world).
    pub fn survey_job(&self) -> Result<estimator::gp::pipeline::MapJob> {
        let MapSource::Survey(model) = self.source else {
            return Err(crate::error::Error::invalid(
                "a truth map is not made from a survey (Recipe::map_survey makes it)",
            ));
        };
        Ok(estimator::gp::pipeline::MapJob {
            model,
            resolution_m: self.resolution_m,
            heights_m: self.heights_m.clone(),
            seed: self.pose_seed,
            holdout_every: 0,
            lines_every: 1,
            validate: None,
            read: Default::default(),
        })
    }
}

/// The recipe's settings (defaults as in the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct Recipe {
    pub survey_seed: u64,
    pub map: MapSettings,
    /// Length of the calibration drive, s.
    pub calibration_drive_s: f64,
    /// The calibration drive of run seed s has seed `calibration_seed_offset + s`.
    pub calibration_seed_offset: u64,
    /// Distortions of the calibration drive and the run (one robot's sensors).
    pub distortion: DistortionSpec,
    /// The readout, the ideal readout's σ (µT) and the robot's own field of the
    /// calibration drive and the run (a realism profile's, `sim::profile`); the
    /// survey's robot is a calibrated mapping robot with the ideal readout.
    pub sensor_model: Option<sim::sensor_model::SensorModel>,
    pub noise_ut: f64,
    pub robot_field: Option<sim::robot_field::RobotField>,
}

impl Default for Recipe {
    fn default() -> Self {
        Self {
            survey_seed: 11,
            map: MapSettings::default(),
            calibration_drive_s: 120.0,
            calibration_seed_offset: 1000,
            distortion: DistortionSpec::Default,
            sensor_model: None,
            noise_ut: RunConfig::default().noise_ut,
            robot_field: None,
        }
    }
}

/// The survey and its map, shared by every run of a comparison.
pub struct Surveyed {
    /// The survey log; none for a truth map ([`MapSource::Truth`]).
    pub survey: Option<PathBuf>,
    pub map_path: PathBuf,
    pub map: GridMap,
}

/// One run seed's files: the calibration drive, its p-cal, the run.
pub struct SeedRun {
    pub seed: u64,
    pub calibration_log: PathBuf,
    pub pcal_path: PathBuf,
    /// The p-cal by frame id.
    pub pcal: Vec<(String, Calibration)>,
    /// Each sensor's reading noise σ per axis that p-cal read from the drive, µT
    /// (in `pcal`'s order).
    pub pcal_noise_ut: Vec<nalgebra::Vector3<f64>>,
    pub log: PathBuf,
}

impl Recipe {
    /// Drive the world's survey route with calibrated sensors into `out`, in the
    /// building as surveyed: without its movers, mains field and changes
    /// (`sim::changes::as_surveyed`).
    pub fn survey(&self, scene: &Scene, out: &Path) -> Result<RunSummary> {
        Ok(sim::run::generate(
            &sim::changes::as_surveyed(&scene.world),
            &scene.world_text,
            &scene.robot,
            &RunConfig {
                route: Some(scene.world.survey_route()?.name.clone()),
                seed: self.survey_seed,
                distortion: DistortionSpec::Identity,
                ..Default::default()
            },
            out,
            &mut |_, _| {},
        )?)
    }

    /// The GP map of a survey log, and what the regression used.
    pub fn survey_map(&self, survey: &Path) -> Result<(GridMap, String)> {
        let job = self.map.survey_job()?;
        let outcome = estimator::gp::pipeline::build(survey, &job)?;
        Ok((outcome.map, outcome.report.join("; ")))
    }

    /// Survey into `dir/survey.mcap` (unless the map is the true field's) and map
    /// it into `dir/map.mcap`.
    pub fn survey_and_map(&self, scene: &Scene, dir: &Path) -> Result<Surveyed> {
        let survey = dir.join("survey.mcap");
        if self.needs_survey() {
            self.survey(scene, &survey)?;
        }
        self.map_survey(scene, survey, dir)
    }

    /// Whether the map is made from a survey (not [`MapSource::Truth`]).
    pub fn needs_survey(&self) -> bool {
        self.map.source != MapSource::Truth
    }

    /// What [`Recipe::survey_and_map`] does, for progress lines.
    pub fn map_step(&self) -> &'static str {
        match self.needs_survey() {
            true => "survey and map",
            false => "the true field's map",
        }
    }

    /// The map of `scene` into `dir/map.mcap`: the GP of the survey log `survey`,
    /// or with [`MapSource::Truth`] the building's true field, as `magsim map
    /// --truth` samples it (the survey is not read).
    pub fn map_survey(&self, scene: &Scene, survey: PathBuf, dir: &Path) -> Result<Surveyed> {
        let map_path = dir.join("map.mcap");
        if !self.needs_survey() {
            let map = crate::truth_map::truth_map(&scene.world, &self.map);
            map.write(
                &map_path,
                [("world".to_string(), scene.world.name.clone())].into(),
            )?;
            return Ok(Surveyed {
                survey: None,
                map_path,
                map,
            });
        }
        let (map, _) = self.survey_map(&survey)?;
        // The survey as the map's folder reaches it.
        let name = survey.file_name().unwrap_or_default().to_string_lossy();
        let from_map = match survey.parent() {
            Some(p) if p == dir => name.to_string(),
            Some(p) if Some(p) == dir.parent() => format!("../{name}"),
            _ => survey.display().to_string(),
        };
        map.write(&map_path, [("survey".to_string(), from_map)].into())?;
        Ok(Surveyed {
            survey: Some(survey),
            map_path,
            map,
        })
    }

    /// This recipe with a realism profile's sensor model, σ, distortion and robot
    /// field (the robot's wheels place its motors) where the profile names them.
    pub fn with_profile(
        self,
        profile: &sim::profile::Profile,
        robot: &sim::robot::Robot,
    ) -> Result<Self> {
        let mut config = self.run_config(0, None);
        profile.apply(&mut config, robot)?;
        Ok(Self {
            distortion: config.distortion,
            sensor_model: config.sensor_model,
            noise_ut: config.noise_ut,
            robot_field: config.robot_field,
            ..self
        })
    }

    /// The run config of run seed `seed` (`duration_s`: None drives the route once).
    pub fn run_config(&self, seed: u64, duration_s: Option<f64>) -> RunConfig {
        RunConfig {
            seed,
            duration_s,
            distortion: self.distortion.clone(),
            sensor_model: self.sensor_model.clone(),
            noise_ut: self.noise_ut,
            robot_field: self.robot_field.clone(),
            ..Default::default()
        }
    }

    /// Seed `seed`'s calibration drive and p-cal (`calibration<suffix>.mcap`,
    /// `pcal<suffix>.toml`) and its run (`run<suffix>.mcap`) in `dir`.
    pub fn seed_run(
        &self,
        scene: &Scene,
        surveyed: &Surveyed,
        seed: u64,
        duration_s: Option<f64>,
        (dir, suffix): (&Path, &str),
    ) -> Result<SeedRun> {
        let (calibration_log, log) = self.seed_logs(scene, seed, duration_s, (dir, suffix))?;
        let (pcal_path, pcal, pcal_noise_ut) =
            self.seed_pcal(&calibration_log, &surveyed.map, seed, (dir, suffix))?;
        Ok(SeedRun {
            seed,
            calibration_log,
            pcal_path,
            pcal,
            pcal_noise_ut,
            log,
        })
    }

    /// Seed `seed`'s calibration drive and run logs (`calibration<suffix>.mcap`,
    /// `run<suffix>.mcap`) in `dir`: they do not depend on the map, so maps of
    /// several draws share them.
    pub fn seed_logs(
        &self,
        scene: &Scene,
        seed: u64,
        duration_s: Option<f64>,
        (dir, suffix): (&Path, &str),
    ) -> Result<(PathBuf, PathBuf)> {
        let calibration_log = dir.join(format!("calibration{suffix}.mcap"));
        let mut calibration = self.run_config(
            self.calibration_seed_offset + seed,
            Some(self.calibration_drive_s),
        );
        // The drive calibrates the run's robot: random sensors are the run's, not
        // the drive seed's own draw (which gave every random p-cal other sensors).
        if calibration.distortion == DistortionSpec::Random {
            calibration.distortion = DistortionSpec::RandomOf(seed);
        }
        scene.generate(&calibration, &calibration_log)?;
        let log = dir.join(format!("run{suffix}.mcap"));
        scene.generate(&self.run_config(seed, duration_s), &log)?;
        Ok((calibration_log, log))
    }

    /// The p-cal of a calibration drive on `map` at seed `seed`, written to
    /// `dir/pcal<suffix>.toml`: its path, the calibrations and the readings' noise.
    #[allow(clippy::type_complexity)]
    pub fn seed_pcal(
        &self,
        calibration_log: &Path,
        map: &GridMap,
        seed: u64,
        (dir, suffix): (&Path, &str),
    ) -> Result<(
        PathBuf,
        Vec<(String, Calibration)>,
        Vec<nalgebra::Vector3<f64>>,
    )> {
        let estimator::calib::Precalibration {
            calibration: pcal,
            noise_ut: pcal_noise_ut,
            ..
        } = estimator::calib::precalibrate(calibration_log, map, seed)?;
        let pcal_path = dir.join(format!("pcal{suffix}.toml"));
        magsim_msgs::calibration::write_file(
            &pcal_path,
            pcal.iter().map(|(f, c)| (f.as_str(), c)),
        )?;
        Ok((pcal_path, pcal, pcal_noise_ut))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_sources_parse_as_they_print() {
        for name in ["se-fixed", "se", "curl-free", "truth"] {
            let source: MapSource = name.parse().unwrap();
            assert_eq!(source.to_string(), name);
        }
        assert_eq!(MapSource::DEFAULT, MapSource::Survey(MapModel::DEFAULT));
        let err = "exact".parse::<MapSource>().unwrap_err();
        assert!(
            err.contains("'exact'") && err.contains(MapSource::NAMES),
            "{err}"
        );
    }

    /// A truth-map recipe drives no survey and maps the world as surveyed, node for
    /// node the true field's map; a GP from a survey is refused, not made of nothing.
    #[test]
    fn a_truth_map_needs_no_survey_and_is_the_true_field() {
        let world = concat!(env!("CARGO_MANIFEST_DIR"), "/../worlds/suite/real-lab.toml");
        let scene = Scene::load(Some(Path::new(world)), None).unwrap();
        let recipe = Recipe {
            map: MapSettings {
                source: MapSource::Truth,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(!recipe.needs_survey());
        let dir = tempfile::tempdir().unwrap();
        let surveyed = recipe.survey_and_map(&scene, dir.path()).unwrap();
        assert!(!dir.path().join("survey.mcap").exists(), "no survey driven");
        assert!(surveyed.survey.is_none());
        let read = GridMap::read(&surveyed.map_path).unwrap();
        let truth = crate::truth_map::truth_map(&scene.world, &recipe.map);
        assert_eq!(read.values_ut, truth.values_ut);
        assert!(recipe.survey_map(&dir.path().join("survey.mcap")).is_err());
    }
}
