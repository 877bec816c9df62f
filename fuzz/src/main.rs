//! `fuzz`: campaigns with the stable engine, replays, and corpora for AFL++.
//!
//! ```text
//! cargo run --release -p fuzz -- list
//! cargo run --release -p fuzz -- run world --executions 1000000 --out fuzz/out/world
//! cargo run --release -p fuzz -- replay world fuzz/out/world/crash-*
//! cargo run --release -p fuzz -- seeds world /tmp/afl/world/in   # and a dictionary
//! ```

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(about = "Fuzz magsim's parsers (docs/fuzzing.md)")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The harnesses and what each parses.
    List,
    /// A campaign with the stable mutation engine.
    Run {
        /// Harness name (`fuzz list`), or `all`.
        harness: String,
        #[arg(long, default_value_t = 1_000_000)]
        executions: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds even if executions remain.
        #[arg(long)]
        seconds: Option<u64>,
        /// A run longer than this many milliseconds is a hang.
        #[arg(long, default_value_t = 1000)]
        timeout_ms: u64,
        /// Folder for findings (a subfolder per harness).
        #[arg(long, default_value = "fuzz/out")]
        out: PathBuf,
        /// Print every outcome reached (which errors the inputs ended in).
        #[arg(long)]
        outcomes: bool,
    },
    /// Run files through a harness and print each outcome and time.
    Replay {
        harness: String,
        files: Vec<PathBuf>,
    },
    /// Write a harness's seeds to a folder and its dictionary to `<folder>.dict`
    /// (AFL++'s `-i` and `-x`).
    Seeds { harness: String, dir: PathBuf },
}

fn harness(name: &str) -> anyhow::Result<&'static fuzz::Harness> {
    fuzz::harness(name).with_context(|| {
        let names: Vec<&str> = fuzz::HARNESSES.iter().map(|h| h.name).collect();
        format!("no harness '{name}' (there are: {})", names.join(", "))
    })
}

fn main() -> anyhow::Result<()> {
    match Args::parse().command {
        Command::List => {
            for h in fuzz::HARNESSES {
                println!("{:<12} {}", h.name, h.parser);
            }
        }
        Command::Run {
            harness: name,
            executions,
            seed,
            seconds,
            timeout_ms,
            out,
            outcomes,
        } => {
            let harnesses: Vec<&'static fuzz::Harness> = if name == "all" {
                fuzz::HARNESSES.iter().collect()
            } else {
                vec![harness(&name)?]
            };
            let mut found = 0;
            for h in harnesses {
                let mut campaign = fuzz::Campaign::new(h, seed, executions);
                campaign.time_limit = seconds.map(Duration::from_secs);
                campaign.timeout = Duration::from_millis(timeout_ms);
                campaign.out = Some(out.join(h.name));
                campaign.progress_every = 100_000;
                let stats = fuzz::engine::run(&campaign);
                println!("{stats}");
                if outcomes {
                    for o in &stats.outcomes {
                        println!("  {o}");
                    }
                }
                found += stats.findings.len();
            }
            if found > 0 {
                bail!("{found} findings");
            }
        }
        Command::Replay {
            harness: name,
            files,
        } => {
            let h = harness(&name)?;
            for file in files {
                let input =
                    std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
                let t0 = Instant::now();
                let result = fuzz::engine::run_one(h, &input);
                println!(
                    "{}: {:?} in {:.1} ms",
                    file.display(),
                    result,
                    t0.elapsed().as_secs_f64() * 1e3
                );
            }
        }
        Command::Seeds { harness: name, dir } => {
            let h = harness(&name)?;
            std::fs::create_dir_all(&dir)?;
            for (i, seed) in fuzz::seeds::seeds(h.name).iter().enumerate() {
                std::fs::write(dir.join(format!("seed-{i:03}")), seed)?;
            }
            // AFL++ dictionary syntax: one quoted token a line, bytes as \xNN.
            let mut dict = String::new();
            for token in h.format.dictionary().iter().chain(fuzz::targets::NUMBERS) {
                let escaped: String = token
                    .bytes()
                    .map(|b| match b {
                        b'"' | b'\\' => format!("\\x{b:02x}"),
                        0x20..=0x7e => (b as char).to_string(),
                        _ => format!("\\x{b:02x}"),
                    })
                    .collect();
                dict.push_str(&format!("\"{escaped}\"\n"));
            }
            std::fs::write(dir.with_extension("dict"), dict)?;
            println!(
                "{} seeds in {}",
                fuzz::seeds::seeds(h.name).len(),
                dir.display()
            );
        }
    }
    Ok(())
}
