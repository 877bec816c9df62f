//! Closed-loop test of `--robot-field` on the warehouse: the sensors read the
//! building's field plus the robot's own, `/truth/robot_field/<i>` carries the
//! latter alone, and it follows the motor currents as the robot drives.

mod common;

use magsim_msgs as msgs;
use sim::robot::Robot;
use sim::robot_field::{truth_topic, RobotField};
use sim::run::RunConfig;

#[test]
fn the_sensors_read_the_robot_field_and_its_truth_carries_it_alone() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::scout_mini();
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/scout_mini.field.toml");
    let field = RobotField::from_file(std::path::Path::new(file), &robot).unwrap();
    let config = RunConfig {
        seed: 2,
        duration_s: Some(3.0),
        noise_ut: 0.0,
        distortion: sim::sensors::DistortionSpec::Identity,
        robot_field: Some(field.clone()),
        ..Default::default()
    };
    let (path, summary) = common::generate(dir.path(), "rf.mcap", &config);
    let log = common::read_log(&path);
    for (i, sensor) in robot.sensors.iter().enumerate() {
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
        let own = common::decode_all::<msgs::MagneticField>(&log, &truth_topic(i));
        assert_eq!(own.len() as u64, summary.frames);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for ((r, t), o) in raw.iter().zip(&truth).zip(&own) {
            assert_eq!((r.0, t.0), (o.0, o.0), "stamps pair");
            let (r, t, o) = (
                common::vec3(&r.1.magnetic_field),
                common::vec3(&t.1.magnetic_field),
                common::vec3(&o.1.magnetic_field),
            );
            // C = I, b = 0, σ = 0: the reading is the building's field plus the robot's.
            assert!((r - (t + o)).norm() < 1e-15, "sensor {i}");
            lo = lo.min(o.norm());
            hi = hi.max(o.norm());
        }
        // The static dipoles' field in closed form bounds it from below in size
        // order; driving, the currents (torque / k_t) move it by more than 1 nT.
        let p = sensor.base_from_sensor.translation.vector;
        let at_rest = field.field_in_base_t(p, &[]).norm();
        eprintln!("sensor {i}: |B_robot| {lo:.3e} … {hi:.3e} T, at rest {at_rest:.3e} T");
        assert!(lo > 0.1 * at_rest && hi < 10.0 * at_rest);
        assert!(hi - lo > 1e-9, "sensor {i}: {lo} … {hi} T");
    }
}
