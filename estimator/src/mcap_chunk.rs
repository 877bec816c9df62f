//! A chunk record's records, unpacked with every length checked: the chunk's
//! fields ([`crate::mcap_check::record`]), its uncompressed size against a limit
//! before anything is allocated, its CRC, and each record inside against what is
//! left of the chunk.
//!
//! The mcap crate's linear reader does this itself, but its walk through an
//! uncompressed chunk subtracts a record's length from the chunk's remaining bytes
//! unchecked (an overflow panic in builds with overflow checks, a wrapped count
//! reading past the chunk without), and the records it yields skip the length
//! checks the readers here apply.

use std::borrow::Cow;
use std::io::Read;

/// The chunk's header fields that matter here, after the length checks.
struct Chunk<'a> {
    uncompressed_size: u64,
    uncompressed_crc: u32,
    compression: &'a [u8],
    records: &'a [u8],
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut buf = [0u8; 8];
    buf.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(buf)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut buf = [0u8; 4];
    buf.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(buf)
}

fn parse(body: &[u8]) -> Result<Chunk<'_>, String> {
    // Start and end times (16), uncompressed size (8) and CRC (4), compression
    // (u32 length + text), records (u64 length + bytes); lengths checked first.
    crate::mcap_check::record(mcap::records::op::CHUNK, body)?;
    let compression_len = u32_at(body, 28) as usize;
    let compression = &body[32..32 + compression_len];
    let at = 32 + compression_len;
    let records_len = u64_at(body, at) as usize;
    Ok(Chunk {
        uncompressed_size: u64_at(body, 16),
        uncompressed_crc: u32_at(body, 24),
        compression,
        records: &body[at + 8..at + 8 + records_len],
    })
}

/// Call `record(opcode, body)` for each record inside a chunk's `body`; `limit` is
/// the most bytes its records may unpack to. `Err` describes the damage.
pub fn records(
    body: &[u8],
    limit: usize,
    mut record: impl FnMut(u8, &[u8]) -> Result<(), String>,
) -> Result<(), String> {
    let chunk = parse(body)?;
    let size = usize::try_from(chunk.uncompressed_size)
        .ok()
        .filter(|&n| n <= limit)
        .ok_or_else(|| {
            format!(
                "a chunk declares {} uncompressed bytes, more than the {limit} this log may hold",
                chunk.uncompressed_size
            )
        })?;
    let data: Cow<[u8]> = match chunk.compression {
        b"" => Cow::Borrowed(chunk.records),
        b"zstd" => Cow::Owned(
            zstd::bulk::decompress(chunk.records, size)
                .map_err(|e| format!("a zstd chunk does not decompress: {e}"))?,
        ),
        b"lz4" => {
            let mut out = Vec::new();
            lz4::Decoder::new(chunk.records)
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| format!("an lz4 chunk does not decompress: {e}"))?;
            Cow::Owned(out)
        }
        other => {
            return Err(format!(
                "a chunk is compressed with '{}', which this reader does not know",
                String::from_utf8_lossy(other)
            ))
        }
    };
    if data.len() != size {
        return Err(format!(
            "a chunk unpacks to {} bytes but declares {size}",
            data.len()
        ));
    }
    if chunk.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&data);
        if calculated != chunk.uncompressed_crc {
            return Err(format!(
                "a chunk's CRC is {calculated:08x}, it saved {:08x}",
                chunk.uncompressed_crc
            ));
        }
    }
    let mut at = 0usize;
    while at < data.len() {
        let header = data
            .get(at..at + 9)
            .ok_or("a record is cut short inside its chunk")?;
        let len = usize::try_from(u64_at(header, 1)).unwrap_or(usize::MAX);
        let body = at
            .checked_add(9)
            .and_then(|start| data.get(start..start.checked_add(len)?))
            .ok_or_else(|| {
                format!(
                    "a record of {len} bytes runs past the end of its chunk ({} bytes left)",
                    data.len() - at - 9
                )
            })?;
        record(header[0], body)?;
        at += 9 + len;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(records: &[u8], declared: u64) -> Vec<u8> {
        let mut body = Vec::new();
        body.extend_from_slice(&[0u8; 16]);
        body.extend_from_slice(&declared.to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes()); // no compression
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(records);
        body
    }

    /// An uncompressed chunk holding a record longer than the chunk made the mcap
    /// crate's reader underflow ("attempt to subtract with overflow", fuzz `log`).
    #[test]
    fn a_record_longer_than_its_chunk_is_damage() {
        let mut inner = vec![0x0f];
        inner.extend_from_slice(&1000u64.to_le_bytes());
        inner.extend_from_slice(&[0; 4]);
        let e = records(&chunk(&inner, inner.len() as u64), 1 << 20, |_, _| Ok(())).unwrap_err();
        assert!(e.contains("runs past the end of its chunk"), "{e}");
        // The same record with its true length is delivered.
        inner[1..9].copy_from_slice(&4u64.to_le_bytes());
        let mut seen = Vec::new();
        records(&chunk(&inner, inner.len() as u64), 1 << 20, |op, b| {
            seen.push((op, b.len()));
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, vec![(0x0f, 4)]);
        // A declared size past the limit is refused before unpacking.
        let e = records(&chunk(&inner, 1 << 40), 1 << 20, |_, _| Ok(())).unwrap_err();
        assert!(e.contains("more than the"), "{e}");
    }
}
