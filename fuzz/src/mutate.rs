//! A structure-aware mutator: byte-level havoc (bit flips, interesting bytes and
//! integers, chunk deletion, duplication and insertion, splicing two inputs) plus a
//! per-format layer: for text, tokens (runs of word characters) replaced by
//! dictionary entries or numbers that break arithmetic; for MCAP, records (opcode,
//! u64 length, body) deleted, duplicated, swapped and their lengths and fields
//! rewritten.

use crate::targets::{Format, NUMBERS};

/// Inputs are kept below this size (as AFL++'s default 1 MB, smaller: every
/// harness's interesting structure fits in a few tens of KB).
pub const MAX_INPUT: usize = 256 * 1024;

/// SplitMix64: small, fast, and the same sequence on every machine.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

const INTERESTING_U64: &[u64] = &[
    0,
    1,
    2,
    7,
    8,
    16,
    0x7f,
    0x80,
    0xff,
    0x100,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0x8000_0000_0000_0000,
    u64::MAX,
    u64::MAX - 1,
];

/// f64 bit patterns worth writing over a binary field.
const INTERESTING_F64: &[f64] = &[
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    -0.0,
    0.0,
    1e308,
    -1e308,
    5e-324,
    f64::MAX,
    1e-300,
];

/// Mutate `input` in place: one to eight stacked operations; `other` is a second
/// corpus input to splice with.
pub fn mutate(input: &mut Vec<u8>, other: &[u8], format: Format, rng: &mut Rng) {
    let rounds = 1 << rng.below(4);
    for _ in 0..rounds {
        match (format, rng.below(10)) {
            (Format::Text { .. }, 0..=3) => text_op(input, format.dictionary(), rng),
            (Format::Mcap { .. }, 0..=3) => mcap_op(input, rng),
            (_, 4) => splice(input, other, rng),
            (_, 5) => insert_token(input, format.dictionary(), rng),
            _ => byte_op(input, rng),
        }
    }
    input.truncate(MAX_INPUT);
}

fn byte_op(input: &mut Vec<u8>, rng: &mut Rng) {
    let len = input.len();
    match rng.below(8) {
        0 if len > 0 => {
            let i = rng.below(len);
            input[i] ^= 1 << rng.below(8);
        }
        1 if len > 0 => {
            let i = rng.below(len);
            input[i] = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, b'0', b'9', b'-', b'.', b'\n']);
        }
        2 if len > 0 => {
            let i = rng.below(len);
            input[i] = rng.next_u64() as u8;
        }
        3 if len > 0 => {
            // Delete a chunk.
            let (a, n) = chunk(len, rng);
            input.drain(a..a + n);
        }
        4 if len > 0 => {
            // Duplicate a chunk somewhere else.
            let (a, n) = chunk(len, rng);
            let piece = input[a..a + n].to_vec();
            let at = rng.below(len + 1);
            input.splice(at..at, piece);
        }
        5 if len >= 8 => {
            // An interesting integer, little-endian, of 1, 2, 4 or 8 bytes.
            let width = 1 << rng.below(4);
            let at = rng.below(len - width + 1);
            let v = *rng.pick(INTERESTING_U64);
            input[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
        }
        6 if len >= 8 => {
            let at = rng.below(len - 7);
            let v = *rng.pick(INTERESTING_F64);
            input[at..at + 8].copy_from_slice(&v.to_le_bytes());
        }
        _ => {
            let at = rng.below(len + 1);
            input.insert(at, rng.next_u64() as u8);
        }
    }
}

/// A random chunk (start, length) of an input of `len` > 0 bytes, mostly short.
fn chunk(len: usize, rng: &mut Rng) -> (usize, usize) {
    let a = rng.below(len);
    let max = if rng.chance(4) {
        len - a
    } else {
        (len - a).min(32)
    };
    (a, 1 + rng.below(max))
}

fn splice(input: &mut Vec<u8>, other: &[u8], rng: &mut Rng) {
    if input.is_empty() || other.is_empty() {
        return;
    }
    let cut = rng.below(input.len());
    let from = rng.below(other.len());
    input.truncate(cut);
    input.extend_from_slice(&other[from..]);
}

fn insert_token(input: &mut Vec<u8>, dictionary: &[&str], rng: &mut Rng) {
    let token = if dictionary.is_empty() || rng.chance(3) {
        *rng.pick(NUMBERS)
    } else {
        *rng.pick(dictionary)
    };
    let token = token.as_bytes();
    let at = rng.below(input.len() + 1);
    input.splice(at..at, token.iter().copied());
}

/// Token spans: runs of characters a key or a number is made of.
fn tokens(input: &[u8]) -> Vec<(usize, usize)> {
    let word = |c: u8| c.is_ascii_alphanumeric() || b"_.+-".contains(&c);
    let mut out = Vec::new();
    let mut i = 0;
    while i < input.len() {
        if word(input[i]) {
            let start = i;
            while i < input.len() && word(input[i]) {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

fn text_op(input: &mut Vec<u8>, dictionary: &[&str], rng: &mut Rng) {
    let spans = tokens(input);
    if spans.is_empty() {
        return insert_token(input, dictionary, rng);
    }
    let (a, b) = *rng.pick(&spans);
    match rng.below(5) {
        // A number is the likeliest token to break something: most often replace
        // a token with one.
        0..=1 => {
            let n = rng.pick(NUMBERS);
            input.splice(a..b, n.bytes());
        }
        2 if !dictionary.is_empty() => {
            let t = rng.pick(dictionary);
            input.splice(a..b, t.bytes());
        }
        3 => {
            // Copy another token of the same input over this one.
            let (c, d) = *rng.pick(&spans);
            let t = input[c..d].to_vec();
            input.splice(a..b, t);
        }
        _ => {
            // Scale a number by a power of ten, or negate it.
            let t = String::from_utf8_lossy(&input[a..b]).into_owned();
            let replaced = match rng.below(3) {
                0 => format!("-{t}"),
                1 => format!("{t}e{}", rng.below(40)),
                _ => format!("{t}{}", "0".repeat(1 + rng.below(12))),
            };
            input.splice(a..b, replaced.into_bytes());
        }
    }
}

/// An MCAP record: opcode at `at`, u64 length after it, body after that.
#[derive(Clone, Copy, Debug)]
struct Record {
    at: usize,
    /// Whole record, opcode to the end of its body.
    len: usize,
}

/// The records after the 8-byte magic, as far as they parse.
fn records(input: &[u8]) -> Vec<Record> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= input.len() {
        let body = u64::from_le_bytes(input[at + 1..at + 9].try_into().unwrap_or([0; 8]));
        let Some(len) = usize::try_from(body)
            .ok()
            .and_then(|b| b.checked_add(9))
            .filter(|&l| at.checked_add(l).is_some_and(|end| end <= input.len()))
        else {
            break;
        };
        out.push(Record { at, len });
        at += len;
    }
    out
}

fn mcap_op(input: &mut Vec<u8>, rng: &mut Rng) {
    let recs = records(input);
    if recs.is_empty() {
        return byte_op(input, rng);
    }
    let r = *rng.pick(&recs);
    match rng.below(7) {
        0 => {
            input.drain(r.at..r.at + r.len);
        }
        1 => {
            // Duplicate a record (a second header, channel, message, chunk).
            let piece = input[r.at..r.at + r.len].to_vec();
            let to = rng.pick(&recs).at;
            input.splice(to..to, piece);
        }
        2 => {
            // Swap two records.
            let s = *rng.pick(&recs);
            let (first, second) = if r.at < s.at { (r, s) } else { (s, r) };
            if first.at + first.len <= second.at {
                let a = input[first.at..first.at + first.len].to_vec();
                let b = input[second.at..second.at + second.len].to_vec();
                input.splice(second.at..second.at + second.len, a);
                input.splice(first.at..first.at + first.len, b);
            }
        }
        3 => {
            // Rewrite the length: interesting, or off by a little.
            let old = (r.len - 9) as u64;
            let v = if rng.chance(2) {
                *rng.pick(INTERESTING_U64)
            } else {
                old.wrapping_add(rng.below(17) as u64).wrapping_sub(8)
            };
            input[r.at + 1..r.at + 9].copy_from_slice(&v.to_le_bytes());
        }
        4 => {
            // Another opcode.
            input[r.at] = rng.below(0x12) as u8;
        }
        _ => {
            // A u32 or u64 field inside the body (lengths, ids, counts, times).
            let body = r.len - 9;
            let width = if rng.chance(2) { 4 } else { 8 };
            if body >= width {
                let at = r.at + 9 + rng.below(body - width + 1);
                let v = *rng.pick(INTERESTING_U64);
                input[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_walk_a_real_mcap() {
        let bytes = crate::seeds::synthetic_log();
        let recs = records(&bytes);
        assert!(recs.len() > 10, "{} records", recs.len());
        // The header comes first.
        assert_eq!(bytes[recs[0].at], 0x01);
    }

    #[test]
    fn mutation_is_deterministic_and_bounded() {
        let seed = b"name = \"x\"\nsize_m = [1.0, 2.0]\n".to_vec();
        let run = || {
            let mut rng = Rng::new(5);
            let mut out = Vec::new();
            for _ in 0..200 {
                let mut input = seed.clone();
                mutate(
                    &mut input,
                    &seed,
                    crate::harness("world").unwrap().format,
                    &mut rng,
                );
                assert!(input.len() <= MAX_INPUT);
                out.push(input);
            }
            out
        };
        assert_eq!(run(), run());
    }
}
