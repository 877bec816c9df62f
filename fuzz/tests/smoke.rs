//! The CI smoke run of every harness: a fixed, seeded number of executions each
//! (the seeds first, then mutants), with zero panics, hangs (> 1 s) and
//! out-of-memory (the allocator aborts past 2 GiB). The campaigns behind
//! docs/fuzzing.md's table run the same engine for 10⁶ executions and more.

use std::time::Instant;

/// Executions per harness: the whole smoke stays well under a minute on two cores
/// in the test profile.
fn executions(harness: &str) -> u64 {
    match harness {
        // The world harness expands steel and steps a follower: the slowest.
        "world" => 10_000,
        "urdf" | "log" => 20_000,
        // A spec that parses loads its worlds (the embedded warehouse).
        "dataset_spec" => 3_000,
        _ => 30_000,
    }
}

#[test]
fn every_harness_runs_clean() {
    let start = Instant::now();
    let mut failures = Vec::new();
    for harness in fuzz::HARNESSES {
        let stats = fuzz::engine::run(&fuzz::Campaign::new(harness, 16, executions(harness.name)));
        println!("{stats}");
        for f in &stats.findings {
            failures.push(format!(
                "{}: {:?} on input {:?}",
                harness.name,
                f.kind,
                String::from_utf8_lossy(&f.input[..f.input.len().min(400)])
            ));
        }
    }
    println!(
        "smoke: all harnesses in {:.1} s",
        start.elapsed().as_secs_f64()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
