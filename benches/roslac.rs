//! RoSLAC's time per frame for the eight-sensor Scout Mini (paper: 7.5 ms at
//! l = 0.5 m on a 2.3 GHz i7; the goal here is ≤ 0.25 ms on one core). A 60 s
//! warehouse run and a true-field map are made in-process; the benchmark steps
//! RoSLAC through every frame and criterion reports frames per second.
//!
//! `cargo bench --bench roslac`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use estimator::localizer::{odometry_at, Localizer, Planar};

fn roslac(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let world = sim::world::World::warehouse();
    let robot = sim::robot::Robot::scout_mini();
    let log = dir.path().join("run.mcap");
    let config = sim::run::RunConfig {
        duration_s: Some(60.0),
        seed: 1,
        ..Default::default()
    };
    sim::run::generate(
        &world,
        sim::world::WAREHOUSE_TOML,
        &robot,
        &config,
        &log,
        &mut |_, _| {},
    )
    .unwrap();
    let map = lab::truth_map::truth_map(&world, &lab::recipe::MapSettings::default());
    let input = estimator::log::read_robot_input(&log).unwrap();
    let (_, first) = estimator::log::read_first_pose(&log).unwrap();
    let start = Planar::new(
        first.translation.x,
        first.translation.y,
        first.rotation.euler_angles().2,
    );
    let extrinsics: Vec<_> = input.extrinsics();
    let odom: Vec<Planar> = input
        .frames
        .iter()
        .map(|f| odometry_at(&input.odometry, f.t_ns))
        .collect();

    let mut group = c.benchmark_group("roslac");
    group.sample_size(10);
    group.throughput(Throughput::Elements(input.frames.len() as u64));
    group.bench_function(
        format!("{} frames, 8 sensors, l = 0.5 m", input.frames.len()),
        |b| {
            b.iter(|| {
                let mut r = estimator::roslac::Roslac::new(
                    Default::default(),
                    map.clone(),
                    extrinsics.clone(),
                    start,
                    first.translation.z,
                );
                let mut last = Planar::default();
                for (frame, o) in input.frames.iter().zip(&odom) {
                    last = r.step(*o, &frame.readings_ut).pose;
                }
                last
            })
        },
    );
    group.finish();
}

criterion_group!(benches, roslac);
criterion_main!(benches);
