//! Generation speed on the warehouse, in simulated seconds per wall second
//! (criterion's "elements/s" with one element per simulated second): a 60 s run of
//! the localization route, everything included (world expansion, tiles, physics,
//! sensors, MCAP writing).
//!
//! `cargo bench --bench generate`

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

criterion_group!(benches, generate);
criterion_main!(benches);
