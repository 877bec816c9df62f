//! Generation speed on the warehouse, in simulated seconds per wall second
//! (criterion's "elements/s" with one element per simulated second): a 60 s run of
//! the localization route, everything included (world expansion, tiles, physics,
//! sensors, MCAP writing).
//!
//! `cargo bench --bench generate`; `physics alone` is the rapier stage by itself,
//! the bound on the pipeline.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn generate(c: &mut Criterion) {
    let world = sim::world::World::warehouse();
    let robot = sim::robot::Robot::scout_mini();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.mcap");
    let mut group = c.benchmark_group("generate warehouse");
    group.sample_size(10);
    for duration in [60.0, 300.0] {
        group.throughput(Throughput::Elements(duration as u64));
        group.bench_function(format!("{duration} s of the aisles route"), |b| {
            b.iter(|| {
                let config = sim::run::RunConfig {
                    duration_s: Some(duration),
                    ..Default::default()
                };
                sim::run::generate(
                    &world,
                    sim::world::WAREHOUSE_TOML,
                    &robot,
                    &config,
                    &out,
                    &mut |_, _| {},
                )
                .unwrap()
            })
        });
    }
    group.finish();
}

/// The same runs with every realism effect on (the `everything` profile: LIS3MDL
/// readout with drift, the robot's own field, the busy warehouse's movers and
/// mains field, and its changes since the survey). The issue asks for ≥ 200× real
/// time.
fn generate_realistic(c: &mut Criterion) {
    let root = env!("CARGO_MANIFEST_DIR");
    let path = |p: &str| std::path::PathBuf::from(format!("{root}/{p}"));
    let profile =
        sim::profile::Profile::from_file(&path("worlds/profiles/everything.toml")).unwrap();
    let (world, world_text) = sim::world::World::load(profile.world.as_deref()).unwrap();
    let robot = sim::robot::Robot::scout_mini();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.mcap");
    let mut group = c.benchmark_group("generate busy warehouse");
    group.sample_size(10);
    for duration in [60.0, 300.0] {
        let mut config = sim::run::RunConfig {
            duration_s: Some(duration),
            ..Default::default()
        };
        profile.apply(&mut config, &robot).unwrap();
        group.throughput(Throughput::Elements(duration as u64));
        group.bench_function(format!("{duration} s, every effect on"), |b| {
            b.iter(|| {
                sim::run::generate(&world, &world_text, &robot, &config, &out, &mut |_, _| {})
                    .unwrap()
            })
        });
    }
    group.finish();
}

/// The physics thread's work alone: the robot in rapier following 60 s of the
/// aisles route at the generator's 100 Hz steps, nothing else (no field, no sensors,
/// no log). A run's pipeline cannot be faster than this: it bounds the real-time
/// factor on any number of cores.
fn physics_alone(c: &mut Criterion) {
    use sim::drive::{wheel_speeds, Follower, FollowerConfig};
    use sim::physics::{Physics, PhysicsConfig};
    let world = sim::world::World::warehouse();
    let robot = sim::robot::Robot::scout_mini();
    let route = world.default_route().unwrap();
    let config = PhysicsConfig::default();
    let steps = (60.0 / config.dt).round() as usize;
    let mut group = c.benchmark_group("physics alone");
    group.sample_size(10);
    group.throughput(Throughput::Elements(60));
    group.bench_function("60 s of the aisles route", |b| {
        b.iter(|| {
            let mut follower = Follower::new(route, FollowerConfig::default(), true);
            let mut physics = Physics::new(&world, &robot, follower.start_pose(), config).unwrap();
            let max_rate = sim::world::ROUTE_MAX_SPEED_MPS / robot.wheel_radius_m;
            for _ in 0..steps {
                let pose = physics.map_from_base();
                let p = pose.translation.vector;
                let (_, _, yaw) = pose.rotation.euler_angles();
                let cmd = follower.command(p.x, p.y, yaw, config.dt);
                let (l, r) = wheel_speeds(cmd, robot.wheel_radius_m, robot.track_m, max_rate);
                physics.set_wheel_speeds(l, r);
                physics.step();
            }
            physics.map_from_base()
        })
    });
    group.finish();
}

criterion_group!(benches, generate, generate_realistic, physics_alone);
criterion_main!(benches);
