//! The harnesses under AFL++ (coverage guided): `cargo afl build --release -p fuzz
//! --features afl`, then `cargo afl fuzz -i IN -o OUT -- target/release/fuzz-afl
//! <harness>` (docs/fuzzing.md).

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    let Some(harness) = fuzz::harness(&name) else {
        let names: Vec<&str> = fuzz::HARNESSES.iter().map(|h| h.name).collect();
        eprintln!("usage: fuzz-afl <{}>", names.join("|"));
        std::process::exit(2);
    };
    afl::fuzz!(|data: &[u8]| {
        let _ = (harness.run)(data);
    });
}
