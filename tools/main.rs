//! `magsim`: generate magnetometer-array datasets, build maps, run and score
//! estimators. One small file per subcommand (validate the arguments, call the
//! libraries, print); `main` alone maps errors to exit codes.

/// `print!` to stdout that ends the program quietly where stdout is a pipe its
/// reader closed (`magsim score --json | head`) instead of panicking as
/// `print!` does; any other failure to print is an error message.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = write!(std::io::stdout(), $($arg)*) {
            crate::stdout_failed(e);
        }
    }};
}

/// [`out!`] with a newline, as `println!`.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            crate::stdout_failed(e);
        }
    }};
}

mod args;
mod calibrate;
mod compare;
mod dataset;
mod demo;
mod estimate;
mod export;
mod generate;
mod import;
mod inspect;
mod map;
mod observability;
mod progress;
mod score;
mod sources;
mod suite;
mod world;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = args::Cli::parse();
    // Ctrl-C: leave no temporary file behind (nothing is ever under the requested
    // name until it is complete).
    let _ = ctrlc::set_handler(|| {
        magsim_msgs::atomic::remove_partial_files();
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
        args::Command::World(a) => world::run(a),
        args::Command::Stats(a) => world::stats_log(a),
        args::Command::Import(a) => import::run(a),
        args::Command::Export(a) => export::run(a),
        args::Command::Inspect(a) => inspect::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if e.is::<score::GateFailed>() => {
            eprintln!("magsim: {e}");
            std::process::ExitCode::from(score::GATE_FAILED_EXIT_CODE)
        }
        Err(e) => {
            eprintln!("magsim: error: {}", lab::error::one_line(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Warn (once each) about what reading a log skipped or could not read.
pub fn warn_about_input(log: &std::path::Path, input: &estimator::log::RobotInput) {
    if let Some(damage) = &input.report.damage {
        eprintln!(
            "magsim: warning: {}: {damage}; using the {} messages before it",
            log.display(),
            input.report.messages
        );
    }
    if let Some(anomalies) = input.report.anomalies() {
        eprintln!("magsim: warning: {}: {anomalies}", log.display());
    }
    if input.non_finite > 0 || input.report.undecodable > 0 {
        eprintln!(
            "magsim: warning: {}: skipped {} non-finite and {} undecodable messages",
            log.display(),
            input.non_finite,
            input.report.undecodable
        );
    }
}

/// Printing to stdout failed: where its reader has gone (a closed pipe) the
/// program ends quietly, every file it wrote already complete (each is renamed
/// into place only once whole); otherwise one message and exit code 1.
fn stdout_failed(e: std::io::Error) -> ! {
    magsim_msgs::atomic::remove_partial_files();
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("magsim: cannot print to stdout: {e}");
    std::process::exit(1);
}
