//! Fuzzing magsim's parsers (issue 16): one harness per input format a user hands
//! magsim, each feeding arbitrary bytes to the parser and to what runs on its
//! result, so that every input either loads or is refused with an `Err`, never a
//! panic, a hang or an allocation without bound.
//!
//! Data flow of a campaign:
//!
//! ```text
//! seeds (fuzz/corpus/<harness>/ + seeds::generated) ─> mutate (per-format dictionary,
//! MCAP records) ─> engine (catch_unwind, 1 s hang limit, 2 GiB allocation limit)
//! ─> targets::<harness> ─> Outcome (kept when new) / Finding (saved)
//! ```
//!
//! The same harness functions run under AFL++ (`src/bin/fuzz-afl.rs`, coverage
//! guided) and under this crate's own engine (`src/main.rs`, `tests/smoke.rs`): see
//! `docs/fuzzing.md`.

pub mod alloc;
pub mod engine;
pub mod mutate;
pub mod seeds;
pub mod targets;

pub use engine::{Campaign, Finding, FindingKind, Stats};
pub use targets::{harness, Format, Harness, Outcome, HARNESSES};
