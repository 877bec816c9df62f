//! The harnesses: one per parser, each a function over bytes that returns how the
//! input ended (loaded, or the kind of error), panicking only on a bug.
//!
//! Besides the parser, each harness runs what the program does next with a value
//! that loaded (a world's obstacles, dipoles and route follower; a map's
//! interpolation), and asserts the invariants that code relies on: a value that
//! passed validation must not make later code panic or return NaN.

mod calibration;
mod dataset_spec;
mod log;
mod map;
mod urdf;
mod world;

/// How an input ended: `Ok` or the error's kind (its message with numbers and
/// quoted names stripped). The engine keeps inputs that reach a new outcome.
pub type Outcome = String;

/// What the mutator knows of a format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Text, with tokens worth splicing in (keys, tags, numbers that break things).
    Text { dictionary: &'static [&'static str] },
    /// An MCAP file: records (opcode, u64 length, body) to mutate as units.
    Mcap { dictionary: &'static [&'static str] },
}

impl Format {
    pub fn dictionary(&self) -> &'static [&'static str] {
        match self {
            Format::Text { dictionary } | Format::Mcap { dictionary } => dictionary,
        }
    }
}

/// One parser under test.
#[derive(Clone, Copy, Debug)]
pub struct Harness {
    pub name: &'static str,
    /// What it parses, for the docs and `fuzz list`.
    pub parser: &'static str,
    pub format: Format,
    /// Run one input; a panic is a bug.
    pub run: fn(&[u8]) -> Outcome,
}

/// Every harness.
pub const HARNESSES: &[Harness] = &[
    Harness {
        name: "world",
        parser: "sim::world::World::from_str, then obstacles, steel, route follower",
        format: Format::Text {
            dictionary: world::DICTIONARY,
        },
        run: world::run,
    },
    Harness {
        name: "urdf",
        parser: "sim::robot::Robot::from_str, then physics_urdf",
        format: Format::Text {
            dictionary: urdf::DICTIONARY,
        },
        run: urdf::run,
    },
    Harness {
        name: "map",
        parser: "estimator::map::GridMap::from_bytes, then sample_at",
        format: Format::Mcap {
            dictionary: map::DICTIONARY,
        },
        run: map::run,
    },
    Harness {
        name: "log",
        parser: "estimator::log::read_robot_input_bytes and read_truth_bytes",
        format: Format::Mcap {
            dictionary: log::DICTIONARY,
        },
        run: log::run,
    },
    Harness {
        name: "calibration",
        parser: "magsim_msgs::calibration::from_str",
        format: Format::Text {
            dictionary: calibration::DICTIONARY,
        },
        run: calibration::run,
    },
    // dataset_spec: the dataset spec parser (moving into `lab`); add it here.
    Harness {
        name: "dataset_spec",
        parser: "lab::dataset::spec::Spec::from_str, then the run list",
        format: Format::Text {
            dictionary: dataset_spec::DICTIONARY,
        },
        run: dataset_spec::run,
    },
];

/// The harness called `name`.
pub fn harness(name: &str) -> Option<&'static Harness> {
    HARNESSES.iter().find(|h| h.name == name)
}

/// Numbers that break parsers and the arithmetic after them, for every text format.
pub const NUMBERS: &[&str] = &[
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "0",
    "-0",
    "-0.0",
    "0.0",
    "1",
    "-1",
    "2",
    "3",
    "4",
    "1e-9",
    "1e-300",
    "5e-324",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "65535",
    "65536",
    "4294967295",
    "4294967296",
    "2147483647",
    "-2147483648",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "1000000",
    "1e6",
    "1e9",
    "1e12",
    "0.5",
    "0.001",
    "100000000000000000000",
];

/// An error's kind: its text with digits and quoted parts dropped, so "segment 3" and
/// "segment 7" are one outcome.
pub fn kind_of(error: &dyn std::fmt::Display) -> Outcome {
    let text = error.to_string();
    let mut out = String::with_capacity(text.len().min(96));
    let mut quoted = false;
    for c in text.chars() {
        match c {
            '\'' | '"' | '`' => quoted = !quoted,
            _ if quoted => {}
            '0'..='9' | '.' | '-' | '+' | 'e' if out.ends_with('#') => {}
            '0'..='9' => out.push('#'),
            _ => out.push(c),
        }
        if out.len() >= 96 {
            break;
        }
    }
    out
}

/// Text harnesses take UTF-8; other bytes are refused before the parser, as
/// `read_to_string` refuses them.
fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}
