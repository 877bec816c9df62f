//! The dataset spec (TOML), as `magsim dataset --spec` reads it: parse, validate
//! (worlds, routes, seeds, distortions, noise, durations), expand the run list.
//! Relative world and distortion files resolve against an empty folder, so an
//! input naming one exercises the "cannot read" paths; "warehouse" is embedded.

use super::{kind_of, text, Outcome};

/// Inputs asking for more runs than this are not expanded by the harness: the
/// parser accepts up to a million (a legitimate, slow spec), which would read as a
/// hang; the limit's own check is exercised by larger counts.
const HARNESS_MAX_SEED_COUNT: u64 = 20_000;

pub const DICTIONARY: &[&str] = &[
    "name",
    "worlds",
    "routes",
    "seeds",
    "distortions",
    "noise_ut",
    "duration_s",
    "first",
    "count",
    "\"warehouse\"",
    "\"aisles\"",
    "\"survey\"",
    "\"default\"",
    "\"random\"",
    "\"identity\"",
    "\"d.toml\"",
    "{ first = 0, count = 3 }",
    "[0, 1, 2]",
    " = ",
    "\n",
    "nan",
    "inf",
    "-0.0",
    "1e308",
    "18446744073709551615",
    "86400.5",
];

pub fn run(data: &[u8]) -> Outcome {
    let Some(text) = text(data) else {
        return "not UTF-8".into();
    };
    if large_seed_count(text) {
        return "skipped: seed count above the harness's limit".into();
    }
    let dir = std::env::temp_dir().join("magsim-fuzz-dataset-spec");
    let path = dir.join("spec.toml");
    match lab::dataset::spec::Spec::from_str(text, &path, 8) {
        Ok(spec) => {
            let robot = sim::robot::Robot::scout_mini();
            for run in spec.runs() {
                // A profile's robot-field file is read at configuration (against
                // the run's robot), not by the spec's validation.
                let Ok(config) = run.config(&robot) else {
                    return "run config: the profile's robot field".into();
                };
                assert!(
                    config
                        .duration_s
                        .is_none_or(|d| d.is_finite() && d > 0.0 && d <= sim::run::MAX_RUN_S),
                    "{config:?}"
                );
                assert!(
                    config.noise_ut.is_finite() && config.noise_ut >= 0.0,
                    "{config:?}"
                );
                assert!(!run.file().is_empty());
            }
            "Ok".into()
        }
        Err(e) => kind_of(&e),
    }
}

/// A `count = N` with N above [`HARNESS_MAX_SEED_COUNT`] anywhere in the text.
fn large_seed_count(text: &str) -> bool {
    text.match_indices("count").any(|(i, _)| {
        let rest = text[i + 5..]
            .trim_start()
            .trim_start_matches('=')
            .trim_start();
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        !digits.is_empty()
            && digits
                .parse::<u64>()
                .map_or(true, |n| n > HARNESS_MAX_SEED_COUNT)
    })
}
