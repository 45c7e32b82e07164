//! Bounded parsing of the MCAP records fovea reads, straight from the spec
//! (<https://mcap.dev/spec>): every length is checked against the bytes actually present
//! before anything is sliced or allocated, so a corrupt file can only make a parse fail,
//! never allocate more than the record it came in. No I/O; the reader feeds it bytes.

use std::collections::BTreeMap;
use std::io::Read;

/// A parse failure: what did not fit.
pub(super) type Bad = &'static str;

/// Opcodes (MCAP spec, "Records").
pub(super) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const METADATA: u8 = 0x0C;
    pub const DATA_END: u8 = 0x0F;
}

/// Bytes of a record's opcode and length prefix.
pub(super) const PREFIX: usize = 9;

/// Smallest body each record kind can have (fixed fields, empty strings and maps); a
/// shorter length is corruption, not a record.
pub(super) fn min_body(opcode: u8) -> Option<u64> {
    Some(match opcode {
        op::HEADER => 8,
        op::FOOTER => 20,
        op::SCHEMA => 2 + 4 + 4 + 4,
        op::CHANNEL => 2 + 2 + 4 + 4 + 4,
        op::MESSAGE => 2 + 4 + 8 + 8,
        op::CHUNK => CHUNK_FIXED as u64,
        0x07 => 2 + 4,
        op::CHUNK_INDEX => 8 + 8 + 8 + 8 + 4 + 8 + 4 + 8 + 8,
        0x09 => 8 + 8 + 4 + 4 + 8 + 4,
        0x0A => 8 + 8 + 8 + 8 + 8 + 4 + 4,
        0x0B => 8 + 2 + 4 + 4 + 4 + 8 + 8 + 4,
        op::METADATA => 4 + 4,
        0x0D => 8 + 8 + 4,
        0x0E => 1 + 8 + 8,
        op::DATA_END => 4,
        _ => return None,
    })
}

/// A chunk body's fixed fields with an empty compression string: start and end time,
/// uncompressed size, CRC, string length, records length.
pub(super) const CHUNK_FIXED: usize = 8 + 8 + 8 + 4 + 4 + 8;

pub(super) struct Cur<'a> {
    b: &'a [u8],
    p: usize,
}

impl<'a> Cur<'a> {
    pub(super) fn new(b: &'a [u8]) -> Cur<'a> {
        Cur { b, p: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], Bad> {
        let end = self
            .p
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or("field runs past the end of its record")?;
        let s = &self.b[self.p..end];
        self.p = end;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], Bad> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub(super) fn u8(&mut self) -> Result<u8, Bad> {
        Ok(self.arr::<1>()?[0])
    }
    pub(super) fn u16(&mut self) -> Result<u16, Bad> {
        Ok(u16::from_le_bytes(self.arr()?))
    }
    pub(super) fn u32(&mut self) -> Result<u32, Bad> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    pub(super) fn u64(&mut self) -> Result<u64, Bad> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    fn len32(&mut self) -> Result<usize, Bad> {
        usize::try_from(self.u32()?).map_err(|_| "length does not fit")
    }
    pub(super) fn bytes32(&mut self) -> Result<&'a [u8], Bad> {
        let n = self.len32()?;
        self.take(n)
    }
    pub(super) fn str(&mut self) -> Result<&'a str, Bad> {
        std::str::from_utf8(self.bytes32()?).map_err(|_| "string is not UTF-8")
    }
    /// A `Map<string, string>`: a byte length, then key/value strings.
    pub(super) fn map(&mut self) -> Result<BTreeMap<String, String>, Bad> {
        let bytes = self.bytes32()?;
        let mut c = Cur::new(bytes);
        let mut m = BTreeMap::new();
        while c.p < c.b.len() {
            let k = c.str()?;
            let v = c.str()?;
            m.insert(k.to_string(), v.to_string());
        }
        Ok(m)
    }
    pub(super) fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.p..];
        self.p = self.b.len();
        s
    }
    pub(super) fn pos(&self) -> usize {
        self.p
    }
}

/// A chunk's header fields and where its records lie in the body.
#[derive(Debug, Clone)]
pub(super) struct Chunk<'a> {
    pub uncompressed_size: u64,
    pub crc: u32,
    pub compression: &'a str,
    /// Offset of the records within the chunk body.
    pub records_at: usize,
    pub records: &'a [u8],
}

/// Why a chunk body does not parse.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum ChunkBad {
    /// A field is cut or nonsense.
    Field(Bad),
    /// The header is sound but its records length says the record is `true_len` bytes
    /// long, not what its length prefix says: the prefix is corrupt.
    Length { true_len: u64 },
}

/// Parse a chunk body. Its `records` length must account for the rest of the body exactly:
/// that is how a corrupt length prefix is told apart from a sound one.
pub(super) fn chunk(body: &[u8]) -> Result<Chunk<'_>, ChunkBad> {
    let f = ChunkBad::Field;
    let mut c = Cur::new(body);
    let _start = c.u64().map_err(f)?;
    let _end = c.u64().map_err(f)?;
    let uncompressed_size = c.u64().map_err(f)?;
    let crc = c.u32().map_err(f)?;
    let compression = c.str().map_err(f)?;
    if !matches!(compression, "" | "zstd" | "lz4") {
        return Err(f("unknown compression"));
    }
    let records_len = c.u64().map_err(f)?;
    let records_at = c.pos();
    let have = (body.len() - records_at) as u64;
    if records_len != have {
        let true_len = (records_at as u64).saturating_add(records_len);
        return Err(ChunkBad::Length { true_len });
    }
    if compression.is_empty() && uncompressed_size != records_len {
        return Err(f("uncompressed chunk whose sizes disagree"));
    }
    Ok(Chunk {
        uncompressed_size,
        crc,
        compression,
        records_at,
        records: c.rest(),
    })
}

/// Cheap test of a candidate chunk from its first bytes (prefix included): the length
/// prefix, the compression name and the records length agree. Used to resynchronise after
/// corruption before reading a candidate whole.
pub(super) fn plausible_chunk_head(head: &[u8], max_len: u64) -> bool {
    let mut c = Cur::new(head);
    let (Ok(op), Ok(len)) = (c.u8(), c.u64()) else {
        return false;
    };
    if op != op::CHUNK || len < CHUNK_FIXED as u64 || len > max_len {
        return false;
    }
    let (Ok(_), Ok(_), Ok(size), Ok(_)) = (c.u64(), c.u64(), c.u64(), c.u32()) else {
        return false;
    };
    let Ok(name) = c.str() else {
        return false;
    };
    if !matches!(name, "" | "zstd" | "lz4") {
        return false;
    }
    let Ok(records_len) = c.u64() else {
        return false;
    };
    let fixed = (CHUNK_FIXED + name.len()) as u64;
    records_len.checked_add(fixed) == Some(len) && (!name.is_empty() || size == records_len)
}

/// The body length a chunk's own fields imply, from its first bytes (prefix included):
/// the fixed fields, the compression name and the records length. `None` unless the name
/// is one MCAP defines. Frames a chunk whose length prefix is corrupt.
pub(super) fn chunk_len_from_head(head: &[u8]) -> Option<u64> {
    let mut c = Cur::new(head.get(PREFIX..)?);
    let (_, _, size, _) = (c.u64().ok()?, c.u64().ok()?, c.u64().ok()?, c.u32().ok()?);
    let name = c.str().ok()?;
    if !matches!(name, "" | "zstd" | "lz4") {
        return None;
    }
    let records_len = c.u64().ok()?;
    if name.is_empty() && size != records_len {
        return None;
    }
    records_len.checked_add((CHUNK_FIXED + name.len()) as u64)
}

/// Whether a small top-level record other than a chunk parses exactly: every field in
/// place and nothing left over. A resynchronising scan accepts such a record as the next
/// sound one (fovea's stream Metadata records sit between chunks).
pub(super) fn exact_record(opcode: u8, body: &[u8]) -> bool {
    let mut c = Cur::new(body);
    let ok = match opcode {
        op::METADATA => c.str().is_ok() && c.map().is_ok(),
        op::SCHEMA => c.u16().is_ok() && c.str().is_ok() && c.str().is_ok() && c.bytes32().is_ok(),
        op::CHANNEL => {
            c.u16().is_ok()
                && c.u16().is_ok()
                && c.str().is_ok()
                && c.str().is_ok()
                && c.map().is_ok()
        }
        op::DATA_END => c.u32().is_ok(),
        _ => false,
    };
    ok && c.pos() == body.len()
}

/// Decompress a chunk's records into `out` (cleared first). The output grows with what
/// the data actually expands to, never with the header's claimed size, and stops one byte
/// past that claim.
pub(super) fn decompress(chunk: &Chunk<'_>, limit: u64, out: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    if chunk.uncompressed_size > limit {
        return Err(format!(
            "chunk claims {} uncompressed bytes, more than the {limit}-byte limit",
            chunk.uncompressed_size
        ));
    }
    let want = chunk.uncompressed_size;
    let result = match chunk.compression {
        "zstd" => zstd::stream::read::Decoder::with_buffer(chunk.records).and_then(|mut d| {
            // A corrupt frame header must not make the decoder reserve a huge window.
            d.window_log_max(WINDOW_LOG_MAX)?;
            d.take(want + 1).read_to_end(out)
        }),
        "lz4" => lz4::Decoder::new(chunk.records).and_then(|d| d.take(want + 1).read_to_end(out)),
        other => return Err(format!("unknown compression '{other}'")),
    };
    result.map_err(|e| format!("{} decompression failed: {e}", chunk.compression))?;
    if out.len() as u64 != want {
        return Err(format!(
            "chunk decompresses to {} bytes, its header says {want}",
            out.len()
        ));
    }
    Ok(())
}

/// Largest zstd window (2^24 = 16 MiB) the reader accepts: fovea closes chunks at 4 MiB,
/// and zstd never needs a window larger than the data it compresses.
const WINDOW_LOG_MAX: u32 = 24;

/// Whether `records` matches the chunk's CRC (0 means "not computed").
pub(super) fn crc_ok(crc: u32, records: &[u8]) -> bool {
    crc == 0 || crc32fast::hash(records) == crc
}

/// One record framed inside a buffer.
pub(super) struct Framed<'a> {
    pub opcode: u8,
    pub body: &'a [u8],
    /// Offset of the record (its opcode byte) within the buffer.
    pub at: usize,
}

/// Frame the record at `at` in `buf`: its opcode is known and its length fits the buffer
/// and the opcode's minimum.
pub(super) fn frame_at(buf: &[u8], at: usize) -> Option<Framed<'_>> {
    let head = buf.get(at..at.checked_add(PREFIX)?)?;
    let opcode = head[0];
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..]);
    let len = u64::from_le_bytes(len);
    if len < min_body(opcode)? {
        return None;
    }
    let start = at + PREFIX;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    let body = buf.get(start..end)?;
    Some(Framed { opcode, body, at })
}

/// A Message record's header.
#[derive(Debug, Clone, Copy)]
pub(super) struct MessageHead {
    pub channel: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
}

/// Bytes of a Message record's fixed fields.
pub(super) const MESSAGE_FIXED: usize = 2 + 4 + 8 + 8;

pub(super) fn message(body: &[u8]) -> Result<MessageHead, Bad> {
    let mut c = Cur::new(body);
    Ok(MessageHead {
        channel: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
    })
}

/// A Schema record: id and name (its encoding and data are not needed).
pub(super) fn schema(body: &[u8]) -> Result<(u16, &str), Bad> {
    let mut c = Cur::new(body);
    let id = c.u16()?;
    let name = c.str()?;
    let _encoding = c.str()?;
    let _data = c.bytes32()?;
    Ok((id, name))
}

/// A Channel record.
pub(super) struct Channel<'a> {
    pub id: u16,
    pub schema_id: u16,
    pub topic: &'a str,
    pub message_encoding: &'a str,
    pub metadata: BTreeMap<String, String>,
}

pub(super) fn channel(body: &[u8]) -> Result<Channel<'_>, Bad> {
    let mut c = Cur::new(body);
    Ok(Channel {
        id: c.u16()?,
        schema_id: c.u16()?,
        topic: c.str()?,
        message_encoding: c.str()?,
        metadata: c.map()?,
    })
}

/// A Metadata record: name and map.
pub(super) fn metadata(body: &[u8]) -> Result<(String, BTreeMap<String, String>), Bad> {
    let mut c = Cur::new(body);
    let name = c.str()?.to_string();
    Ok((name, c.map()?))
}

/// A ChunkIndex record: where its chunk is and how its records are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct ChunkIndex {
    /// Offset of the chunk record.
    pub at: u64,
    /// Length of the whole chunk record, prefix included.
    pub len: u64,
    /// The chunk's compression: "", "zstd" or "lz4".
    pub compression: &'static str,
    /// Bytes of (compressed) records: the last bytes of the chunk record.
    pub compressed_size: u64,
    /// Bytes of records once decompressed.
    pub uncompressed_size: u64,
}

pub(super) fn chunk_index(body: &[u8]) -> Result<ChunkIndex, Bad> {
    let mut c = Cur::new(body);
    let _start = c.u64()?;
    let _end = c.u64()?;
    let at = c.u64()?;
    let len = c.u64()?;
    let _message_index_offsets = c.bytes32()?;
    let _message_index_length = c.u64()?;
    let compression = match c.str()? {
        "" => "",
        "zstd" => "zstd",
        "lz4" => "lz4",
        _ => return Err("unknown compression"),
    };
    Ok(ChunkIndex {
        at,
        len,
        compression,
        compressed_size: c.u64()?,
        uncompressed_size: c.u64()?,
    })
}

/// A Footer record: summary start, summary-offset start, summary CRC.
pub(super) fn footer(body: &[u8]) -> Result<(u64, u64, u32), Bad> {
    let mut c = Cur::new(body);
    Ok((c.u64()?, c.u64()?, c.u32()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk_body(records: &[u8], declared: u64) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&(records.len() as u64).to_le_bytes());
        b.extend_from_slice(&crc32fast::hash(records).to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&declared.to_le_bytes());
        b.extend_from_slice(records);
        b
    }

    #[test]
    fn a_chunk_whose_records_length_disagrees_reports_its_true_length() {
        let good = chunk_body(&[1, 2, 3], 3);
        assert_eq!(chunk(&good).unwrap().records, &[1, 2, 3]);
        let bad = chunk_body(&[1, 2, 3], 10);
        assert_eq!(
            chunk(&bad).unwrap_err(),
            ChunkBad::Length {
                true_len: CHUNK_FIXED as u64 + 10
            }
        );
        let mut rec = vec![op::CHUNK];
        rec.extend_from_slice(&(good.len() as u64).to_le_bytes());
        rec.extend_from_slice(&good);
        assert!(plausible_chunk_head(&rec, 1 << 20));
        rec[3] ^= 1;
        assert!(!plausible_chunk_head(&rec, 1 << 20));
    }

    #[test]
    fn maps_and_strings_never_read_past_their_record() {
        // A map whose byte length claims 4 GiB in a 12-byte record.
        let mut b = Vec::new();
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        assert!(metadata(&b).is_err());
        assert!(frame_at(&[op::MESSAGE, 255, 255, 255, 255, 255, 255, 255, 255], 0).is_none());
    }
}
