//! Length checks on MCAP records before the mcap crate parses them.
//!
//! The mcap crate (through binrw) reserves a string's or a byte field's declared
//! length before it reads it, so a 60-byte record that declares a 4 GiB name asks
//! for 4 GiB, which is out-of-memory under any limit on address space. Every
//! record from a file therefore passes [`record`] first: each length-prefixed
//! field must fit in what is left of the record's body (layouts from the MCAP
//! specification). [`summary`] does the same for the summary section that
//! `mcap::Summary::read` walks.

use std::ops::Range;

/// A record's fields, as far as lengths go.
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    /// u32 length, then that many bytes (strings, schema data).
    Bytes32,
    /// u64 length, then that many bytes (attachment data).
    Bytes64,
    /// u32 byte length, then string → string pairs.
    StringMap,
    /// u32 byte length, then entries of this many bytes. The crate reads whole
    /// entries while it is short of the length, so a length that is not a multiple
    /// of the entry reads past it: refused.
    Array32(usize),
}

use Field::*;

fn layout(opcode: u8) -> &'static [Field] {
    match opcode {
        // Header: profile, library.
        0x01 => &[Bytes32, Bytes32],
        // Schema: id, name, encoding, data.
        0x03 => &[Fixed(2), Bytes32, Bytes32, Bytes32],
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => &[Fixed(4), Bytes32, Bytes32, StringMap],
        // Chunk: times, uncompressed size and CRC, compression, records.
        0x06 => &[Fixed(28), Bytes32, Bytes64],
        // Message index: channel id, (time, offset) pairs.
        0x07 => &[Fixed(2), Array32(16)],
        // Chunk index: times, offset, length, index offsets, index length,
        // compression, sizes.
        0x08 => &[Fixed(32), Array32(10), Fixed(8), Bytes32, Fixed(16)],
        // Attachment: times, name, media type, data, CRC.
        0x09 => &[Fixed(16), Bytes32, Bytes32, Bytes64, Fixed(4)],
        // Attachment index: offset, length, times, size, name, media type.
        0x0A => &[Fixed(40), Bytes32, Bytes32],
        // Statistics: counts and times, per-channel counts.
        0x0B => &[Fixed(42), Array32(10)],
        // Metadata: name, entries.
        0x0C => &[Bytes32, StringMap],
        // Metadata index: offset, length, name.
        0x0D => &[Fixed(16), Bytes32],
        // Footer, message, summary offset, data end, private records: no
        // length-prefixed fields the crate reserves for.
        _ => &[],
    }
}

/// Read a little-endian length at `at`, if the body holds it.
fn length(body: &[u8], at: usize, width: usize) -> Option<u64> {
    let bytes = body.get(at..at.checked_add(width)?)?;
    let mut buf = [0u8; 8];
    buf[..width].copy_from_slice(bytes);
    Some(u64::from_le_bytes(buf))
}

/// Skip a length-prefixed field at `at` within `within`: its end, if it fits.
fn prefixed(body: &[u8], at: usize, width: usize, within: &Range<usize>) -> Option<usize> {
    let n = usize::try_from(length(body, at, width)?).ok()?;
    let end = at.checked_add(width)?.checked_add(n)?;
    (end <= within.end).then_some(end)
}

/// Check that every length-prefixed field of a record's body fits in it.
pub fn record(opcode: u8, body: &[u8]) -> Result<(), String> {
    let all = 0..body.len();
    let mut at: usize = 0;
    for (i, field) in layout(opcode).iter().enumerate() {
        let end = match *field {
            Fixed(n) => at.checked_add(n).filter(|&e| e <= body.len()),
            Bytes32 => prefixed(body, at, 4, &all),
            Array32(entry) => {
                prefixed(body, at, 4, &all).filter(|&end| (end - at - 4) % entry == 0)
            }
            Bytes64 => prefixed(body, at, 8, &all),
            StringMap => prefixed(body, at, 4, &all).filter(|&end| {
                let entries = at + 4..end;
                let mut p = entries.start;
                while p < entries.end {
                    match prefixed(body, p, 4, &entries)
                        .and_then(|v| prefixed(body, v, 4, &entries))
                    {
                        Some(next) => p = next,
                        None => return false,
                    }
                }
                true
            }),
        };
        at = end.ok_or_else(|| {
            format!(
                "record 0x{opcode:02x} of {} bytes: field {i} does not fit",
                body.len()
            )
        })?;
    }
    Ok(())
}

/// The record at `offset` of a whole file, checked, as (opcode, body): what an
/// index points at. (`mcap::read::metadata` and `attachment` add the index's
/// offset and length unchecked, which panics on a damaged index.)
pub fn record_at(bytes: &[u8], offset: u64) -> Result<(u8, &[u8]), String> {
    let start = usize::try_from(offset).map_err(|_| "record offset out of range".to_string())?;
    let body = length(bytes, start.saturating_add(1), 8)
        .and_then(|n| usize::try_from(n).ok())
        .and_then(|n| {
            let from = start.checked_add(9)?;
            bytes.get(from..from.checked_add(n)?)
        })
        .ok_or_else(|| format!("the record at byte {offset} runs past the end of the file"))?;
    record(bytes[start], body)?;
    Ok((bytes[start], body))
}

/// Check every record of the summary section (from the footer's `summary_start` to
/// the footer), as `mcap::Summary::read` would parse them.
pub fn summary(bytes: &[u8]) -> Result<(), String> {
    // Footer: opcode, length, summary start, summary offset start, CRC; then magic.
    const FOOTER_AND_MAGIC: usize = 1 + 8 + 20 + 8;
    let Some(footer) = bytes.len().checked_sub(FOOTER_AND_MAGIC) else {
        return Ok(()); // too short to have a summary: mcap says so itself
    };
    let Some(start) = length(bytes, footer + 9, 8) else {
        return Ok(());
    };
    if start == 0 {
        return Ok(()); // no summary section
    }
    let mut at = usize::try_from(start)
        .ok()
        .filter(|&s| s <= footer)
        .ok_or_else(|| format!("the summary section starts at byte {start}, past the footer"))?;
    while at < footer {
        record_at(bytes, at as u64)?;
        let n = length(bytes, at + 1, 8).unwrap_or(0) as usize;
        at += 9 + n;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A metadata record whose name declares 4 GiB once made the mcap crate reserve
    /// 4 GiB for a 13-byte record (found by the fuzz `map` harness).
    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        let mut body = Vec::new();
        body.extend_from_slice(&0xffff_fff0u32.to_le_bytes());
        body.extend_from_slice(b"magsim_map");
        let e = record(0x0c, &body).unwrap_err();
        assert!(e.contains("field 0 does not fit"), "{e}");
        // The same record with honest lengths passes.
        let mut body = Vec::new();
        body.extend_from_slice(&4u32.to_le_bytes());
        body.extend_from_slice(b"name");
        body.extend_from_slice(&10u32.to_le_bytes());
        body.extend_from_slice(&1u32.to_le_bytes());
        body.push(b'k');
        body.extend_from_slice(&1u32.to_le_bytes());
        body.push(b'v');
        assert_eq!(record(0x0c, &body), Ok(()));
        // A map entry that overruns the map's own byte length.
        let n = body.len();
        body[n - 5..n - 1].copy_from_slice(&2u32.to_le_bytes());
        assert!(record(0x0c, &body).is_err());
    }

    /// A chunk index whose offsets map declared 1 byte: the crate reads a whole
    /// 10-byte entry, so the compression string it then read was not the one this
    /// check had looked at, and declared 4 GiB (found by AFL++ on the `map` harness).
    #[test]
    fn an_array_length_that_splits_an_entry_is_refused() {
        let mut body = vec![0u8; 32];
        body.extend_from_slice(&1u32.to_le_bytes());
        body.push(0x5e);
        body.extend_from_slice(&[0; 8]);
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(&[0; 16]);
        body.extend_from_slice(&[0xff; 16]);
        let e = record(0x08, &body).unwrap_err();
        assert!(e.contains("field 1 does not fit"), "{e}");
        let mut good = vec![0u8; 32];
        good.extend_from_slice(&10u32.to_le_bytes());
        good.extend_from_slice(&[0; 10 + 8 + 4 + 16]);
        assert_eq!(record(0x08, &good), Ok(()));
    }
}
