//! Command-line arguments (clap derive), validated into configs by each subcommand.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use lab::dataset::Shard;

use crate::dataset::{parse_jobs, parse_shard};

#[derive(Parser, Debug)]
#[command(
    name = "magsim",
    version,
    about = "Magnetometer-array datasets and closed-loop tests for magnetic localization and calibration"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Drive a route in a world and write the run as an MCAP log (ROS 2 encoding).
    Generate(GenerateArgs),
    /// Print the world's magnetic sources as JSON (Earth's field and every dipole).
    Sources(SourcesArgs),
    /// Build a magnetic grid map from a survey log (GP regression) or the true field.
    Map(MapArgs),
    /// Estimate pose and calibration from a log and a map; write an estimate log.
    Estimate(EstimateArgs),
    /// Score an estimate against the ground truth in the log.
    Score(ScoreArgs),
    /// Offline pre-calibration by batch least squares on known (LiDAR-like) poses.
    Calibrate(CalibrateArgs),
    /// Every method on raw and pre-calibrated readings: the paper's Tables I and II.
    Compare(CompareArgs),
    /// Pictures of what the array can observe: localizability over the floor,
    /// information along a route, the calibration directions it excites.
    Observability(ObservabilityArgs),
    /// The whole pipeline on the embedded warehouse in about two minutes: survey,
    /// map, run, every method, the comparison table, pictures and a Foxglove view.
    Demo(DemoArgs),
    /// Generate a dataset: one log per run of a spec, and a manifest.
    Dataset(DatasetArgs),
    /// Procedural worlds: generate one from a seed, its field statistics, its picture.
    World(WorldArgs),
    /// Field statistics of a log: its first magnetometer's raw readings along the route.
    Stats(StatsArgs),
    /// Write a log in magsim's contract from another format (CSV tables).
    Import(ImportArgs),
    /// Write a log's readings, poses, odometry and mounting in another format (CSV).
    Export(ExportArgs),
    /// What is in a log: topics, types, rates, stamp offsets, gaps, tf tree, and a
    /// suggested input profile (TOML on standard output).
    Inspect(InspectArgs),
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// A log with ground-truth poses (the calibration drive).
    #[arg(long)]
    pub log: PathBuf,
    /// Map (.mcap).
    #[arg(long)]
    pub map: PathBuf,
    /// Seed of the LiDAR-like pose noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output calibration (TOML, the `--distortion FILE` format).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// World file. Default: the embedded warehouse.
    #[arg(long, conflicts_with = "suite")]
    pub world: Option<PathBuf>,
    /// A world suite (worlds/suite.toml): every method on every world, default and
    /// random distortions, seeds 1 … --seeds; resumable in --work-dir, shardable by
    /// world.
    #[arg(long)]
    pub suite: Option<PathBuf>,
    /// With --suite: only the worlds with index % N == I − 1.
    #[arg(long, value_name = "I/N", value_parser = parse_shard, requires = "suite")]
    pub shard: Option<Shard>,
    /// Number of seeds (runs 1 … N).
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// With --suite: maps per world, made from its survey at pose-noise seeds
    /// 0 … N − 1 (`magsim map --seed`); every cell runs on each, and the summary
    /// is given per draw too. Draw 0 is the suite's usual map.
    #[arg(long = "map-draws", default_value_t = 1, requires = "suite")]
    pub map_draws: u64,
    /// Simulated seconds per run. Default: the localization route once.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Write the rows as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the rows as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Keep the logs and maps in this folder (default: a temporary one, removed).
    #[arg(long = "work-dir")]
    pub work_dir: Option<PathBuf>,
    /// A realism profile (worlds/profiles/*.toml) for the calibration drives and
    /// runs: sensor model, robot field, world, distortion; --world overrides its world.
    #[arg(long, conflicts_with = "suite")]
    pub profile: Option<PathBuf>,
    /// The survey maps' field model (as `magsim map --model`): se-fixed, se or
    /// curl-free; or truth, the world's true field (as `magsim map --truth`; no
    /// survey): a perfect map, to tell the map's share of each method's error.
    #[arg(long = "map-model", default_value_t = lab::recipe::MapSource::DEFAULT)]
    pub map_model: lab::recipe::MapSource,
}

#[derive(Args, Debug)]
pub struct MapArgs {
    /// Survey log to map from (GP regression over sliding windows).
    #[arg(long, conflicts_with = "truth")]
    pub survey: Option<PathBuf>,
    /// Sample the true field of --world instead.
    #[arg(long)]
    pub truth: bool,
    /// World file for --truth (default: the embedded warehouse).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Grid spacing, m.
    #[arg(long, default_value_t = 0.1)]
    pub resolution: f64,
    /// Seed of the survey's pose noise (LiDAR-like, see `magsim map --help`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output map (.mcap).
    #[arg(long)]
    pub out: PathBuf,
    /// Field model: se-fixed (today's SE, fixed settings), se (SE, fitted
    /// hyperparameters) or curl-free (scalar-potential GP, fitted); README "Maps".
    #[arg(long, default_value_t = estimator::gp::model::MapModel::DEFAULT)]
    pub model: estimator::gp::model::MapModel,
    /// Validate on every K-th survey line, held out of a first map (0: no validation).
    /// The written map is made from all kept lines.
    #[arg(long, default_value_t = 4)]
    pub holdout_lines: usize,
    /// Validate against this log instead (its calibrated readings at its true poses).
    #[arg(long)]
    pub validate: Option<PathBuf>,
    /// Thin the survey to every N-th parallel line (2: twice the pitch); the lines
    /// thinned away then validate the map (unless --validate is given).
    #[arg(long, default_value_t = 1)]
    pub survey_lines_every: usize,
    /// Pictures: a directory, or FILE.png (then FILE-sigma.png, FILE-residuals.png beside it).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// How the survey (and --validate) log is read: its stamps and its layout.
    #[command(flatten)]
    pub read: ReadArgs,
}

#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// Run log (.mcap): raw readings, odometry, extrinsics.
    #[arg(long)]
    pub log: PathBuf,
    /// Map (.mcap) from `magsim map`.
    #[arg(long)]
    pub map: PathBuf,
    /// Method: roslac, pf (pure localization, n = 3000) or rbpf (joint calibration, n = 3000).
    #[arg(long, default_value = "roslac", value_parser = method_names())]
    pub method: String,
    /// Pre-calibration (TOML from `magsim calibrate`), applied to the raw readings.
    #[arg(long)]
    pub precalibration: Option<PathBuf>,
    /// Seed of the start-pose noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Start this far off the true start, before the noise: DX,DY,DYAW_DEG (m,
    /// m, degrees, in the true start pose's frame), a wrong start to test a
    /// method's recovery, e.g. 1.2,1.6,30 (2 m and 30° off).
    #[arg(long = "start-offset", allow_hyphen_values = true)]
    pub start_offset: Option<String>,
    /// RoSLAC settings (TOML with any of `estimator::roslac::RoslacConfig`'s
    /// fields, e.g. `degenerate_gradient_ut_per_m = 0.0`); the rest keep their
    /// defaults.
    #[arg(long = "roslac-config")]
    pub roslac_config: Option<PathBuf>,
    /// PF settings (TOML with any of `estimator::particles::ParticleConfig`'s
    /// fields but `seed`, e.g. `reading_sigma_ut = 2.0`).
    #[arg(long = "pf-config")]
    pub pf_config: Option<PathBuf>,
    /// RBPF settings (TOML with any of `estimator::rbpf::RbpfConfig`'s fields, the
    /// particle set's in a `[particles]` table, e.g. `update_rad = 0.2` under it).
    #[arg(long = "rbpf-config")]
    pub rbpf_config: Option<PathBuf>,
    #[command(flatten)]
    pub read: ReadArgs,
    /// Output estimate log (.mcap).
    #[arg(long)]
    pub out: PathBuf,
}

/// How a log's robot input is read (`estimate`, `map --survey`).
#[derive(Args, Debug)]
pub struct ReadArgs {
    /// Readings whose header stamps lie within this of a frame's first reading
    /// form one frame, ms (default: half the reading period, from the stamps).
    #[arg(long = "frame-tolerance-ms", conflicts_with = "own_stamps")]
    pub frame_tolerance_ms: Option<f64>,
    /// Use each reading at its own header stamp (frames of equal stamps only;
    /// drops counted from gaps in each sensor's stamps) instead of grouping.
    #[arg(long = "own-stamps")]
    pub own_stamps: bool,
    /// Input profile (TOML): topics, frames, units of a log not in magsim's contract
    /// (`magsim inspect` suggests one).
    #[arg(long)]
    pub profile: Option<PathBuf>,
}

impl ReadArgs {
    pub fn options(&self) -> anyhow::Result<estimator::log::ReadOptions> {
        Ok(estimator::log::ReadOptions {
            frame_tolerance_ns: self
                .frame_tolerance_ms
                .map(estimator::log::stamps::tolerance_ns_of_ms)
                .transpose()?,
            own_stamps: self.own_stamps,
            profile: self
                .profile
                .as_deref()
                .map(estimator::log::InputProfile::from_file)
                .transpose()?
                .map(std::sync::Arc::new),
        })
    }
}

#[derive(Args, Debug)]
pub struct ScoreArgs {
    /// The run log with its ground truth.
    #[arg(long)]
    pub log: PathBuf,
    /// The estimate: `magsim estimate`'s log, an MCAP with PoseStamped or Odometry
    /// poses (see --estimate-topic), or a TUM trajectory (any file that is not MCAP).
    #[arg(long)]
    pub estimate: PathBuf,
    /// Topic of an external MCAP estimate's poses (default: its only
    /// PoseStamped/Odometry topic).
    #[arg(long = "estimate-topic")]
    pub estimate_topic: Option<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write ground truth and estimate as TUM trajectories into this folder.
    #[arg(long = "tum-dir")]
    pub tum_dir: Option<PathBuf>,
    /// Also write the scored frames as CSV: time, true and estimated pose, error
    /// and the estimate's state (tracking, degraded, lost) with its consistency
    /// and reading scale, one row per frame.
    #[arg(long)]
    pub timeline: Option<PathBuf>,
    /// Gate: after the score, exit with code 3 if ATE (unaligned) exceeds this, m.
    #[arg(long = "max-ate-m")]
    pub max_ate_m: Option<f64>,
    /// Gate: exit with code 3 if the mean e_θ exceeds this, µT (an error for an
    /// estimate without calibration).
    #[arg(long = "max-calib-ut")]
    pub max_calib_ut: Option<f64>,
    /// Input profile (TOML) naming the log's ground-truth topic (`magsim inspect`
    /// suggests one).
    #[arg(long)]
    pub profile: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// World file (TOML), e.g. worlds/warehouse.toml. Default: the embedded warehouse.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Robot description (URDF). Default: the embedded Scout Mini (robots/scout_mini.urdf).
    #[arg(long)]
    pub robot: Option<PathBuf>,
    /// Route name. Default: the world's first localization route.
    #[arg(long)]
    pub route: Option<String>,
    /// Seed of the run's RNG (noise, random distortions).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated seconds. Default: drive the route once.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Sensor distortions: default, random, random:SEED (the sensors a random run of
    /// that seed has: the same robot in another log), identity, or a TOML file.
    /// [default: default]
    #[arg(long)]
    pub distortion: Option<String>,
    /// Reading noise σ per axis of the ideal sensor, µT. [default: 0.2]
    #[arg(long = "noise-ut", allow_negative_numbers = true)]
    pub noise_ut: Option<f64>,
    /// Magnetometer readout: ideal (Gaussian `--noise-ut`, no quantisation), rm3100,
    /// mmc5983ma, lis3mdl, bmm150, or a sensor-model TOML file (README "Sensor
    /// models"). [default: ideal]
    #[arg(long = "sensor-model")]
    pub sensor_model: Option<String>,
    /// A realism profile (worlds/profiles/*.toml) naming the sensor model, the robot
    /// field, the world; the flags here override it.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// The robot's own field: a side file of hub-motor dipoles (README "The robot's
    /// own field"). Default: a non-magnetic robot.
    #[arg(long = "robot-field")]
    pub robot_field: Option<PathBuf>,
    /// Output log (.mcap); written under a temporary name and renamed when complete.
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Message timing: ideal (log time = stamp, every message of a step at its
    /// instant), recorder (latency, per-sensor skew and jitter, drops, odometry at
    /// its own phase: sim::timing's documented defaults) or a TOML file of
    /// sim::timing::RecorderTiming fields.
    #[arg(long, default_value = "ideal")]
    pub timing: String,
}

#[derive(Args, Debug)]
pub struct SourcesArgs {
    /// World file (TOML). Default: the embedded warehouse.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Write to this file instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ObservabilityArgs {
    /// Map (.mcap) from `magsim map`.
    #[arg(long)]
    pub map: PathBuf,
    /// World file, to draw its racks, pillars and conveyors (default: none drawn).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// A run log: information along its route, and the calibration directions it excites.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Heading of the array for the floor map, degrees.
    #[arg(
        long = "heading-deg",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub heading_deg: f64,
    /// Cell of the floor map, m.
    #[arg(long = "step-m", default_value_t = lab::observability::Settings::DEFAULT_STEP_M, allow_negative_numbers = true)]
    pub step_m: f64,
    /// Degeneracy threshold on the weakest gradient, µT/m (RoSLAC's default).
    #[arg(long, default_value_t = lab::observability::Settings::DEFAULT_THRESHOLD_UT_PER_M)]
    pub threshold: f64,
    /// Sensor whose calibration excitation is drawn.
    #[arg(long, default_value_t = 0)]
    pub sensor: usize,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder: `logs/` and `report/` are written inside it.
    #[arg(long, default_value = "magsim-demo")]
    pub out: PathBuf,
    /// Seed of the run (the survey, calibration drive and map are fixed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated seconds of the run. Default: the localization route once.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// World file. Default: the embedded warehouse.
    #[arg(long)]
    pub world: Option<PathBuf>,
}

/// `magsim dataset --spec FILE --out DIR …`, or `magsim dataset merge …`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct DatasetArgs {
    #[command(subcommand)]
    pub command: Option<DatasetCommand>,
    #[command(flatten)]
    pub generate: GenerateDatasetArgs,
}

#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Join shard manifests into the full manifest (the bytes an unsharded run writes).
    Merge(MergeArgs),
}

#[derive(Args, Debug)]
pub struct GenerateDatasetArgs {
    /// Dataset spec (TOML); see docs/datasets.md.
    #[arg(long, required = true)]
    pub spec: Option<PathBuf>,
    /// Output folder (created if missing): one .mcap per run and the manifest.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Runs generated at once. Default: the available parallelism.
    #[arg(long, value_parser = parse_jobs)]
    pub jobs: Option<usize>,
    /// Only the runs with index % N == I − 1 (I is 1-based, 1 ≤ I ≤ N); the manifest
    /// is then manifest-shard-I-of-N.json.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Print the ids of the (shard's) runs, one a line, and write nothing.
    #[arg(long)]
    pub list: bool,
    /// No line per finished run.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The merged manifest to write, e.g. DIR/manifest.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Re-hash every run's file (beside --out, or else beside its shard manifest).
    #[arg(long)]
    pub check: bool,
    /// The shard manifests (manifest-shard-I-of-N.json), one per shard.
    #[arg(required = true, value_name = "SHARD_MANIFEST")]
    pub manifests: Vec<PathBuf>,
}

/// The estimators' names, from the library's list.
fn method_names() -> clap::builder::PossibleValuesParser {
    estimator::session::Method::ALL.map(|m| m.name()).into()
}

#[derive(Args, Debug)]
pub struct WorldArgs {
    #[command(subcommand)]
    pub command: WorldCommand,
}

#[derive(Subcommand, Debug)]
pub enum WorldCommand {
    /// Write a procedural world (TOML) drawn from a seed; see README "Procedural worlds".
    Generate(WorldGenerateArgs),
    /// |B| and gradient statistics of worlds at the sensor height (a table, or JSON).
    Stats(WorldStatsArgs),
    /// Picture of a world (PNG): |B| at the sensor height, obstacles, steel, routes.
    Plot(WorldPlotArgs),
}

#[derive(Args, Debug)]
pub struct WorldGenerateArgs {
    /// Seed: everything not given below is drawn from it.
    #[arg(long)]
    pub seed: u64,
    /// warehouse, hall, plant or parking. Default: drawn.
    #[arg(long)]
    pub kind: Option<String>,
    /// Magnetic latitude, degrees in [-90, 90], for Earth's field (dipole model).
    /// Default: drawn in [-70, 70].
    #[arg(long = "latitude-deg", allow_negative_numbers = true)]
    pub latitude_deg: Option<f64>,
    /// Target |B| std over the floor at the sensor height, µT (the steel density is
    /// scaled to it). Default: drawn log-uniform in [1, 15].
    #[arg(long = "anomaly-ut", allow_negative_numbers = true)]
    pub anomaly_ut: Option<f64>,
    /// Floor size X,Y in m (each 6–200). Default: drawn in 20–80.
    #[arg(long = "size-m", allow_negative_numbers = true)]
    pub size_m: Option<String>,
    /// Grain of the slab mesh's remanence, m (0.2–5): how fast the floor field varies.
    #[arg(long = "grain-m", allow_negative_numbers = true)]
    pub grain_m: Option<f64>,
    /// Output world file (TOML).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct WorldStatsArgs {
    /// World files (one row each). Default: the embedded warehouse.
    #[arg(long)]
    pub world: Vec<PathBuf>,
    /// Height of the statistics, m. Default: each world's magnetics.sensor_height_m.
    #[arg(long = "height-m", allow_negative_numbers = true)]
    pub height_m: Option<f64>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct WorldPlotArgs {
    /// World file. Default: the embedded warehouse.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Height of the |B| map, m. Default: the world's magnetics.sensor_height_m.
    #[arg(long = "height-m", allow_negative_numbers = true)]
    pub height_m: Option<f64>,
    /// Output picture (PNG).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct StatsArgs {
    /// Log (.mcap) with magnetometer readings and ground truth.
    #[arg(long)]
    pub log: PathBuf,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub command: ImportCommand,
}

#[derive(Subcommand, Debug)]
pub enum ImportCommand {
    /// CSV tables (README "Importing CSV data") as a log `estimate`, `score` and `map
    /// --survey` read like a generated one.
    Csv(ImportCsvArgs),
}

#[derive(Args, Debug)]
pub struct ImportCsvArgs {
    /// Readings: `t_s,sensor,bx_ut,by_ut,bz_ut` (sensor = index or frame_id).
    #[arg(long)]
    pub readings: PathBuf,
    /// True poses of base_link in map: `t_s,x_m,y_m,yaw_rad[,z_m,roll_rad,pitch_rad]`.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Wheel odometry of base_link in odom, same columns as --poses.
    #[arg(long, conflicts_with = "synthetic_odometry")]
    pub odometry: Option<PathBuf>,
    /// Odometry made from --poses: relative scale error, yaw random walk in rad/√m,
    /// seed (e.g. 0.01,0.005,7).
    #[arg(long = "synthetic-odometry", value_name = "SCALE,YAW_RW,SEED")]
    pub synthetic_odometry: Option<String>,
    /// Sensors: TOML `[[sensor]] frame_id, translation_m, rpy_rad, field_frame, calibrated`.
    #[arg(long)]
    pub sensors: PathBuf,
    /// Output log (.mcap), written only if the whole import succeeds.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    #[command(subcommand)]
    pub command: ExportCommand,
}

#[derive(Subcommand, Debug)]
pub enum ExportCommand {
    /// readings.csv, poses.csv, odometry.csv and sensors.toml: the tables `import csv` reads.
    Csv(ExportCsvArgs),
}

#[derive(Args, Debug)]
pub struct ExportCsvArgs {
    /// Log (.mcap).
    #[arg(long)]
    pub log: PathBuf,
    /// Folder to write the tables into (made if missing).
    #[arg(long = "out-dir")]
    pub out_dir: PathBuf,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Log (.mcap), magsim's or a recorder's.
    #[arg(long)]
    pub log: PathBuf,
    /// Print JSON (the summary and the suggested profile) instead.
    #[arg(long)]
    pub json: bool,
}
