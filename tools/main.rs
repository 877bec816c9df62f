//! `magsim`: generate magnetometer-array datasets, build maps, run and score
//! estimators. One file per subcommand; `main` alone maps errors to exit codes.

mod args;
mod calibrate;
mod compare;
mod dataset;
mod demo;
mod estimate;
mod generate;
mod map;
mod observability;
mod plot;
mod progress;
mod score;
mod sources;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = args::Cli::parse();
    // Ctrl-C: leave no temporary file behind (nothing is ever under the requested
    // name until a log is complete).
    let _ = ctrlc::set_handler(|| {
        sim::log::remove_partial_files();
        eprintln!("magsim: interrupted; no partial file left behind (finished files are kept)");
        std::process::exit(130);
    });
    let result = match cli.command {
        args::Command::Generate(a) => generate::run(a),
        args::Command::Sources(a) => sources::run(a),
        args::Command::Map(a) => map::run(a),
        args::Command::Estimate(a) => estimate::run(a),
        args::Command::Score(a) => score::run(a),
        args::Command::Calibrate(a) => calibrate::run(a),
        args::Command::Compare(a) => compare::run(a),
        args::Command::Observability(a) => observability::run(a),
        args::Command::Demo(a) => demo::run(a),
        args::Command::Dataset(a) => dataset::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, outermost first.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("magsim: error: {}", dedup_chain(&chain).join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Drop causes whose text the outer message already contains.
fn dedup_chain(chain: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in chain {
        if !out.iter().any(|o| o.contains(c.as_str())) {
            out.push(c.clone());
        }
    }
    out
}
