//! Field synthesis throughput, in dipole-sensor evaluations per second (criterion
//! reports "elements/s"): the exact SoA kernel on one core and on all cores, and the
//! tiled field the generator uses (counted as if it summed every dipole, i.e. the
//! exact-sum throughput it stands in for).
//!
//! `cargo bench --bench field`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};

fn points(n: usize) -> Vec<[f64; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| {
            [
                rng.random_range(1.0..44.0),
                rng.random_range(1.0..39.0),
                rng.random_range(0.1..0.4),
            ]
        })
        .collect()
}

fn field(c: &mut Criterion) {
    let world = sim::world::World::warehouse();
    let dipoles = sim::steel::world_dipoles(&world);
    let exact = sim::field::FieldModel::new(world.earth_field_t(), &dipoles);
    let mut group = c.benchmark_group(format!(
        "field ({} kernel, {} dipoles)",
        sim::field::kernel_name(),
        dipoles.len()
    ));
    let pts = points(256);
    group.throughput(Throughput::Elements((pts.len() * dipoles.len()) as u64));
    group.sample_size(20);
    group.bench_function("exact, one core", |b| {
        b.iter(|| pts.iter().map(|&p| exact.field(p)[0]).sum::<f64>())
    });
    group.bench_function(
        format!("exact, {} threads", rayon::current_num_threads()),
        |b| {
            b.iter(|| {
                exact
                    .dipoles
                    .field_many(&pts)
                    .iter()
                    .map(|b| b[0])
                    .sum::<f64>()
            })
        },
    );
    let tiled = sim::field::TiledField::new(
        exact.clone(),
        [[0.0, 45.0], [0.0, 40.0]],
        Default::default(),
    );
    let many = points(20_000);
    for p in &many {
        tiled.field(*p); // build every tile the points visit
    }
    group.throughput(Throughput::Elements((many.len() * dipoles.len()) as u64));
    group.bench_function("tiled (exact-sum equivalent), one core", |b| {
        b.iter(|| many.iter().map(|&p| tiled.field(p)[0]).sum::<f64>())
    });
    group.finish();
}

criterion_group!(benches, field);
criterion_main!(benches);
