//! The MCAP reader: a walk over the file's records in file order that needs no summary,
//! index or footer (a file whose recorder was killed reads up to its last complete chunk),
//! uses them when they are there, and recovers everything a corrupt file still holds.
//!
//! # Recovery
//! - A record that cannot be framed (unknown opcode, a length shorter than its kind or past
//!   the end of the data) is skipped by resynchronising: jump to the next chunk the
//!   summary's ChunkIndex lists, or, without an index, scan forward for the next chunk
//!   whose length prefix, compression name and records length agree.
//! - A chunk whose length prefix is corrupt is framed by the index, or by its own records
//!   length when that fits the file.
//! - An uncompressed chunk whose CRC fails still yields every message whose framing is
//!   intact (inside the chunk the walk resynchronises on the next well-framed message),
//!   each flagged [`RecordedFrame::crc_failed`]. A compressed chunk that no longer
//!   decompresses, or whose CRC fails, is lost whole: past a corrupt byte a decompressor's
//!   output is noise that may still look like records.
//! - Every stretch skipped is listed in [`RecordingReader::damage`].
//!
//! # Limits
//! No allocation is sized by a header beyond the bytes actually present: a record is read
//! only when its length fits the file and [`MAX_RECORD_BYTES`]; a chunk decompresses into
//! a buffer that grows with its actual output (and at most [`MAX_RECORD_BYTES`]); raw frames
//! whose width, height and stride need more bytes than the message holds, or more pixels
//! than [`super::MAX_FRAME_PIXELS`], are skipped (counted in
//! [`RecordingReader::skipped_messages`]).

use super::meta::stream_from_metadata;
use super::parse::{self, op, ChunkBad, PREFIX};
use super::proto::{self, COMPRESSED_IMAGE, RAW_IMAGE};
use super::{check_frame, RecordError};
use crate::frame::{
    FourCc, Frame, FrameFormat, FramePool, PixelFormat, SequenceTracker, StreamInfo,
};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::ops::Range;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Largest record (and decompressed chunk) the reader will load: a corrupt length must
/// not allocate the moon. fovea closes chunks at 4 MiB, so only a single frame bigger
/// than 256 MiB (beyond 8K RGB) would exceed it.
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Bytes scanned per read while resynchronising.
const SCAN_WINDOW: usize = 1 << 20;
/// Bytes of a chunk's head needed to judge it (prefix, fixed fields, "zstd").
const CHUNK_HEAD: usize = 64;
/// Largest non-chunk record a resynchronising scan considers (stream descriptions and
/// schemas are a few KiB).
const SMALL_RECORD: u64 = 1 << 20;

/// How reading a recording ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReadEnd {
    /// The whole file, footer and closing magic included.
    Complete,
    /// The records stop cleanly at a record boundary with no footer: the recorder stopped
    /// between chunks.
    NoFooter {
        /// File offset where the records end.
        offset: u64,
    },
    /// The file is cut inside a record (the recorder died mid-write): everything before
    /// `offset` was read.
    Truncated {
        /// Offset of the incomplete record.
        offset: u64,
        /// Its opcode, if that byte is present.
        opcode: Option<u8>,
        /// Bytes the record needs.
        needed: u64,
        /// Bytes present.
        available: u64,
    },
    /// A record that cannot be framed (nonsense length): nothing after `offset` can be
    /// trusted.
    Corrupt {
        /// Offset of the bad record.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
}

impl std::fmt::Display for ReadEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadEnd::Complete => write!(f, "complete"),
            ReadEnd::NoFooter { offset } => {
                write!(
                    f,
                    "no footer: records end cleanly at byte {offset} (recorder stopped)"
                )
            }
            ReadEnd::Truncated {
                offset,
                opcode,
                needed,
                available,
            } => {
                let what = match opcode {
                    Some(op::CHUNK) => "chunk".to_string(),
                    Some(o) => format!("record 0x{o:02x}"),
                    None => "record".to_string(),
                };
                write!(
                    f,
                    "truncated: {what} at byte {offset} has {available} of {needed} bytes; \
                     read everything before it"
                )
            }
            ReadEnd::Corrupt { offset, reason } => {
                write!(
                    f,
                    "corrupt at byte {offset}: {reason}; read everything before it"
                )
            }
        }
    }
}

/// Where a frame lies in the file (what the damage figure of `fovea recording damage`
/// compares against).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FrameLocation {
    /// Byte range of the top-level record that holds the frame: its chunk, or the message
    /// itself when it is outside any chunk.
    pub record: Range<u64>,
    /// Byte range of the message record itself, when its bytes are in the file as is
    /// (uncompressed chunks and messages outside chunks).
    pub message: Option<Range<u64>>,
}

/// A frame read from a recording, with the index of its stream.
#[derive(Debug)]
pub struct RecordedFrame {
    /// Index into [`RecordingReader::stream_info`].
    pub stream: usize,
    /// The frame as recorded.
    pub frame: Frame,
    /// The frame came from a chunk whose CRC failed: its framing is intact, its pixels may
    /// not be.
    pub crc_failed: bool,
    /// Where it was in the file.
    pub location: FrameLocation,
}

/// A stretch of a recording the reader could not use, or had to frame by other means.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// Offset of the bad record.
    pub offset: u64,
    /// Where reading went on; `None` when nothing readable followed.
    pub resumed_at: Option<u64>,
    /// What was wrong and what the reader did.
    pub reason: String,
}

struct Channel {
    stream: Option<usize>,
    /// A JSON channel (the attention stream): its index in `json`.
    json: Option<usize>,
}

/// A channel of JSON messages in a recording (fovea writes the attention stream as one:
/// topic `/{stream}/attention`, schema [`super::ATTENTION_SCHEMA`]).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct JsonChannel {
    /// Its topic.
    pub topic: String,
    /// Its schema's name.
    pub schema: String,
    /// Messages read so far.
    pub messages: u64,
}

/// One message of a JSON channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JsonMessage {
    /// Index of its channel in [`RecordingReader::json_channels`].
    pub channel: usize,
    /// The message's sequence number.
    pub sequence: u32,
    /// Its log time (fovea: the frame's arrival, Unix ns).
    pub log_time: u64,
    /// Its publish time (fovea: the frame's driver timestamp, monotonic ns).
    pub publish_time: u64,
    /// The JSON text.
    pub json: String,
}

struct Stream {
    info: StreamInfo,
    topic: String,
    compressed: bool,
    seq: SequenceTracker,
}

struct Pending {
    channel: u16,
    head: parse::MessageHead,
    /// The message data within `RecordingReader::recs`.
    data: Range<usize>,
    crc_failed: bool,
    location: FrameLocation,
}

/// Reads frames from an MCAP recording in file order.
pub struct RecordingReader {
    path: PathBuf,
    file: File,
    file_len: u64,
    pos: u64,
    /// Start of the summary (from a sound footer), else the file length.
    data_end: u64,
    /// Offset of a sound footer at the end of the file.
    footer_at: Option<u64>,
    /// Chunks the summary lists, sorted by offset.
    index: Vec<parse::ChunkIndex>,
    body: Vec<u8>,
    /// The records the pending messages point into.
    recs: Vec<u8>,
    unz: Vec<u8>,
    scan: Vec<u8>,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, Channel>,
    streams: Vec<Stream>,
    pending: VecDeque<Pending>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    json: Vec<JsonChannel>,
    /// Messages of JSON channels kept for [`RecordingReader::take_json`] (only when asked).
    keep_json: bool,
    json_kept: Vec<JsonMessage>,
    end: Option<ReadEnd>,
    after_data_end: bool,
    skipped_chunks: u64,
    crc_failed_chunks: u64,
    skipped_messages: u64,
    damage: Vec<Damage>,
}

impl std::fmt::Debug for RecordingReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingReader")
            .field("path", &self.path)
            .field("pos", &self.pos)
            .field("end", &self.end)
            .finish()
    }
}

impl RecordingReader {
    /// Open `path` and check it is MCAP; reads the summary (chunk index, channels) when the
    /// file ends with a sound footer.
    pub fn open(path: &Path) -> Result<RecordingReader, RecordError> {
        let io = |op| {
            let path = path.to_path_buf();
            move |source| RecordError::Io { path, op, source }
        };
        let file = File::open(path).map_err(io("open"))?;
        let file_len = file.metadata().map_err(io("stat"))?.len();
        let mut r = RecordingReader {
            path: path.to_path_buf(),
            file,
            file_len,
            pos: 8,
            data_end: file_len,
            footer_at: None,
            index: Vec::new(),
            body: Vec::new(),
            recs: Vec::new(),
            unz: Vec::new(),
            scan: Vec::new(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            streams: Vec::new(),
            pending: VecDeque::new(),
            metadata: Vec::new(),
            end: None,
            after_data_end: false,
            skipped_chunks: 0,
            crc_failed_chunks: 0,
            skipped_messages: 0,
            json: Vec::new(),
            keep_json: false,
            json_kept: Vec::new(),
            damage: Vec::new(),
        };
        let mut magic = Vec::new();
        let got = r.read_into(0, 8, &mut magic)?;
        let mut tail = Vec::new();
        r.read_into(file_len.saturating_sub(8), 8, &mut tail)?;
        if got == 8 && magic[..] != *mcap::MAGIC && file_len >= 16 && tail[..] == *mcap::MAGIC {
            // The head is damaged but the file ends like MCAP: read what is left.
            r.damage.push(Damage {
                offset: 0,
                resumed_at: Some(8),
                reason: "wrong magic bytes at the start; the file ends with MCAP's".into(),
            });
        } else if got < 8 || magic[..] != *mcap::MAGIC {
            return Err(RecordError::NotMcap {
                path: path.to_path_buf(),
                reason: if got < 8 {
                    format!("{got} bytes, shorter than the MCAP magic")
                } else {
                    "wrong magic bytes".into()
                },
            });
        }
        r.read_summary()?;
        Ok(r)
    }

    /// Go back to the first record (for looping replays). Streams seen so far are kept,
    /// sequence extension restarts, and the damage list starts again.
    pub fn rewind(&mut self) -> Result<(), RecordError> {
        self.pos = 8;
        self.pending.clear();
        self.end = None;
        self.after_data_end = false;
        self.metadata.clear();
        self.damage.clear();
        for s in &mut self.streams {
            s.seq = SequenceTracker::new();
        }
        for j in &mut self.json {
            j.messages = 0;
        }
        self.json_kept.clear();
        Ok(())
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// File size, bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// Offset of the next record to read.
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// Streams seen so far (every stream, when the file has a summary).
    pub fn stream_count(&self) -> usize {
        self.streams.len()
    }

    /// Stream `i` (an index from [`RecordedFrame::stream`]) as recorded, and its topic.
    pub fn stream_info(&self, i: usize) -> Option<(&StreamInfo, &str)> {
        self.streams.get(i).map(|s| (&s.info, s.topic.as_str()))
    }

    /// Read until the first frame's stream is known (for sources that must report their
    /// format before delivering); returns the number of streams then known.
    pub fn prime(&mut self) -> Result<usize, RecordError> {
        while self.pending.is_empty() && self.end.is_none() {
            self.read_record()?;
        }
        Ok(self.streams.len())
    }

    /// How reading ended; `None` while there is more to read.
    pub fn end(&self) -> Option<&ReadEnd> {
        self.end.as_ref()
    }

    /// Chunks lost whole (failed decompression, unparseable header).
    pub fn skipped_chunks(&self) -> u64 {
        self.skipped_chunks
    }

    /// Chunks whose CRC failed but whose well-framed messages were kept (flagged).
    pub fn crc_failed_chunks(&self) -> u64 {
        self.crc_failed_chunks
    }

    /// Messages skipped (undecodable, inconsistent with their size, or on channels that
    /// are not camera images).
    pub fn skipped_messages(&self) -> u64 {
        self.skipped_messages
    }

    /// Every stretch of the file skipped or framed by other means so far.
    pub fn damage(&self) -> &[Damage] {
        &self.damage
    }

    /// Whether the file has a summary with a chunk index (used to relocate chunks).
    pub fn has_chunk_index(&self) -> bool {
        !self.index.is_empty()
    }

    /// Metadata records read so far.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// The next frame, or `None` at the end (see [`RecordingReader::end`]). Errors only for
    /// I/O failures; a cut or corrupt file ends the frames instead.
    pub fn next_frame(&mut self, pool: &FramePool) -> Result<Option<RecordedFrame>, RecordError> {
        loop {
            while let Some(p) = self.pending.pop_front() {
                if let Some(frame) = self.frame_from(p, pool) {
                    return Ok(Some(frame));
                }
            }
            if self.end.is_some() {
                return Ok(None);
            }
            self.read_record()?;
        }
    }

    /// The JSON channels seen so far (the attention stream, …) with their message counts;
    /// their messages are not frames and are not counted as skipped.
    pub fn json_channels(&self) -> &[JsonChannel] {
        &self.json
    }

    /// Keep the messages of JSON channels as they are read, for
    /// [`take_json`](Self::take_json) (off by default: a replay does not hoard them).
    pub fn keep_json(&mut self, keep: bool) {
        self.keep_json = keep;
    }

    /// The JSON messages read since the last call (with [`keep_json`](Self::keep_json)).
    pub fn take_json(&mut self) -> Vec<JsonMessage> {
        std::mem::take(&mut self.json_kept)
    }

    fn frame_from(&mut self, p: Pending, pool: &FramePool) -> Option<RecordedFrame> {
        if let Some(j) = self.channels.get(&p.channel).and_then(|c| c.json) {
            let text = self
                .recs
                .get(p.data.clone())
                .and_then(|d| std::str::from_utf8(d).ok());
            match (text, self.json.get_mut(j)) {
                (Some(text), Some(ch)) => {
                    ch.messages += 1;
                    if self.keep_json {
                        self.json_kept.push(JsonMessage {
                            channel: j,
                            sequence: p.head.sequence,
                            log_time: p.head.log_time,
                            publish_time: p.head.publish_time,
                            json: text.to_string(),
                        });
                    }
                }
                _ => self.skipped_messages += 1,
            }
            return None;
        }
        let Some(stream) = self.channels.get(&p.channel).and_then(|c| c.stream) else {
            self.skipped_messages += 1;
            return None;
        };
        let msg = self.recs.get(p.data.clone())?;
        let s = &mut self.streams[stream];
        let Ok((h, range)) = proto::decode_image(msg, s.compressed) else {
            self.skipped_messages += 1;
            return None;
        };
        let format = if s.compressed {
            s.info.format
        } else {
            // Recordings from other tools carry no fovea.fourcc: go by the encoding.
            let fourcc = if s.info.format.fourcc.pixel_format().is_some() {
                s.info.format.fourcc
            } else {
                match PixelFormat::from_foxglove_encoding(&h.encoding) {
                    Some(p) => p.fourcc(),
                    None => {
                        self.skipped_messages += 1;
                        return None;
                    }
                }
            };
            FrameFormat {
                fourcc,
                width: h.width,
                height: h.height,
                stride: h.step,
            }
        };
        let data = &msg[range];
        if let Err(e) = check_frame(&format, data.len()) {
            tracing::debug!("{}: skipping frame: {e}", self.path.display());
            self.skipped_messages += 1;
            return None;
        }
        let (sequence, _) = s.seq.observe(p.head.sequence);
        Some(RecordedFrame {
            stream,
            frame: Frame {
                sequence,
                timestamp_ns: p.head.publish_time,
                arrival_unix_ns: p.head.log_time,
                format,
                data: pool.copy_from(data),
            },
            crc_failed: p.crc_failed,
            location: p.location,
        })
    }

    fn finish_with(&mut self, end: ReadEnd) {
        if self.end.is_none() {
            self.end = Some(end);
        }
    }

    /// Read up to `len` bytes at `at` into `buf` (replacing its contents); how many arrived.
    /// Callers bound `len` by the file length first.
    fn read_into(&self, at: u64, len: usize, buf: &mut Vec<u8>) -> Result<usize, RecordError> {
        buf.clear();
        buf.resize(len, 0);
        let mut got = 0;
        while got < len {
            match self.file.read_at(&mut buf[got..], at + got as u64) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(RecordError::Io {
                        path: self.path.clone(),
                        op: "read",
                        source,
                    })
                }
            }
        }
        buf.truncate(got);
        Ok(got)
    }

    /// Read the footer and summary, if the file ends with a sound one: the chunk index,
    /// schemas and channels. A missing or corrupt summary is not an error (the walk needs
    /// none); it only means no index.
    fn read_summary(&mut self) -> Result<(), RecordError> {
        let footer_len = (PREFIX + 20) as u64;
        let Some(at) = self
            .file_len
            .checked_sub(footer_len + 8)
            .filter(|&a| a >= 8)
        else {
            return Ok(());
        };
        let mut tail = Vec::new();
        self.read_into(at, (footer_len + 8) as usize, &mut tail)?;
        if tail.len() as u64 != footer_len + 8
            || tail[footer_len as usize..] != *mcap::MAGIC
            || tail[0] != op::FOOTER
            || tail[1..PREFIX] != 20u64.to_le_bytes()
        {
            return Ok(());
        }
        let Ok((summary_start, _, crc)) = parse::footer(&tail[PREFIX..PREFIX + 20]) else {
            return Ok(());
        };
        self.footer_at = Some(at);
        self.data_end = at;
        if summary_start == 0 || summary_start < 8 || summary_start > at {
            return Ok(());
        }
        let len = at - summary_start;
        if len > MAX_RECORD_BYTES {
            return Ok(());
        }
        let mut summary = Vec::new();
        self.read_into(summary_start, len as usize, &mut summary)?;
        if crc != 0 {
            let mut h = crc32fast::Hasher::new();
            h.update(&summary);
            h.update(&tail[..PREFIX + 16]);
            if h.finalize() != crc {
                self.damage.push(Damage {
                    offset: summary_start,
                    resumed_at: Some(summary_start),
                    reason: "summary CRC fails: its chunk index is not used".into(),
                });
                return Ok(());
            }
        }
        self.data_end = summary_start;
        let mut i = 0;
        while let Some(r) = parse::frame_at(&summary, i) {
            i = r.at + PREFIX + r.body.len();
            match r.opcode {
                op::SCHEMA | op::CHANNEL => self.data_record(r.opcode, r.body, false),
                op::CHUNK_INDEX => {
                    if let Ok(ix) = parse::chunk_index(r.body) {
                        let fits = ix.at >= 8
                            && ix.len >= (PREFIX + parse::CHUNK_FIXED) as u64
                            && ix.len <= MAX_RECORD_BYTES
                            && ix.compressed_size <= ix.len
                            && ix
                                .at
                                .checked_add(ix.len)
                                .is_some_and(|e| e <= summary_start);
                        if fits {
                            self.index.push(ix);
                        }
                    }
                }
                _ => {}
            }
        }
        self.index.sort_unstable_by_key(|e| e.at);
        self.index.dedup_by_key(|e| e.at);
        Ok(())
    }

    /// Read and handle one top-level record; sets `end` when there are no more.
    fn read_record(&mut self) -> Result<(), RecordError> {
        let at = self.pos;
        if self.footer_at.is_some() && at >= self.data_end {
            // The summary repeats the data section; the footer was checked on open.
            self.pos = self.file_len;
            self.finish_with(ReadEnd::Complete);
            return Ok(());
        }
        let mut head = std::mem::take(&mut self.body);
        let got = self.read_into(at, PREFIX, &mut head)?;
        let (mut opcode, len) = match head.get(..PREFIX) {
            Some(h) => {
                let mut l = [0u8; 8];
                l.copy_from_slice(&h[1..]);
                (h[0], u64::from_le_bytes(l))
            }
            None => (head.first().copied().unwrap_or(0), 0),
        };
        self.body = head;
        if got == 0 {
            self.finish_with(ReadEnd::NoFooter { offset: at });
            return Ok(());
        }
        if got < PREFIX {
            self.finish_with(ReadEnd::Truncated {
                offset: at,
                opcode: Some(opcode),
                needed: PREFIX as u64,
                available: got as u64,
            });
            return Ok(());
        }
        let mut len = len;
        let indexed = self
            .index
            .binary_search_by_key(&at, |e| e.at)
            .ok()
            .and_then(|i| self.index.get(i))
            .copied();
        if let Some(true_len) = indexed.map(|e| e.len - PREFIX as u64) {
            if opcode != op::CHUNK || len != true_len {
                self.damage.push(Damage {
                    offset: at,
                    resumed_at: Some(at),
                    reason: format!(
                        "chunk prefix corrupt (opcode 0x{opcode:02x}, length {len}); \
                         framed by the chunk index ({true_len} bytes)"
                    ),
                });
                opcode = op::CHUNK;
                len = true_len;
            }
        }
        let room = self.data_end.saturating_sub(at + PREFIX as u64);
        if opcode == op::CHUNK && indexed.is_none() && (len > room || len > MAX_RECORD_BYTES) {
            // A corrupt length prefix: the chunk's own records length may still frame it.
            let mut head = Vec::new();
            self.read_into(at, CHUNK_HEAD, &mut head)?;
            if let Some(true_len) = parse::chunk_len_from_head(&head)
                .filter(|&l| l <= room && l <= MAX_RECORD_BYTES && l != len)
            {
                self.damage.push(Damage {
                    offset: at,
                    resumed_at: Some(at),
                    reason: format!(
                        "chunk length prefix corrupt ({len}); framed by its records length \
                         ({true_len} bytes)"
                    ),
                });
                len = true_len;
            }
        }
        let bad = match parse::min_body(opcode) {
            None => Some(format!("unknown opcode 0x{opcode:02x}")),
            Some(min) if len < min => Some(format!(
                "length {len} is shorter than any 0x{opcode:02x} record"
            )),
            Some(_) => None,
        };
        if let Some(reason) = bad {
            return self.resync_after(at, reason, None);
        }
        if len > room {
            // A cut file, or a corrupt length: a sound record further on tells them apart.
            let truncated = ReadEnd::Truncated {
                offset: at,
                opcode: Some(opcode),
                needed: len.saturating_add(PREFIX as u64),
                available: room + PREFIX as u64,
            };
            let reason = format!("record length {len} runs past the end of the data ({room})");
            return self.resync_after(at, reason, Some(truncated));
        }
        if len > MAX_RECORD_BYTES {
            let reason = format!("record length {len} is above the {MAX_RECORD_BYTES}-byte limit");
            return self.resync_after(at, reason, None);
        }
        let mut body = std::mem::take(&mut self.body);
        let got = self.read_into(at + PREFIX as u64, len as usize, &mut body)?;
        self.body = body;
        if (got as u64) < len {
            // The file shrank under us.
            self.finish_with(ReadEnd::Truncated {
                offset: at,
                opcode: Some(opcode),
                needed: len + PREFIX as u64,
                available: got as u64 + PREFIX as u64,
            });
            return Ok(());
        }
        self.pos = at + PREFIX as u64 + len;
        match opcode {
            op::FOOTER => {
                let mut magic = Vec::new();
                let got = self.read_into(self.pos, 8, &mut magic)?;
                if got == 8 && magic[..] == *mcap::MAGIC {
                    self.pos += 8;
                    self.finish_with(ReadEnd::Complete);
                } else {
                    self.finish_with(ReadEnd::Truncated {
                        offset: self.pos,
                        opcode: None,
                        needed: 8,
                        available: got as u64,
                    });
                }
                Ok(())
            }
            // Summary section: everything in it repeats the data section.
            _ if self.after_data_end => Ok(()),
            op::CHUNK => self.chunk(at, room, indexed),
            op::DATA_END => {
                self.after_data_end = true;
                Ok(())
            }
            op::MESSAGE => {
                let body = std::mem::take(&mut self.body);
                self.body = std::mem::replace(&mut self.recs, body);
                let end = self.pos;
                self.message(0, at..end, Some(at..end), false);
                Ok(())
            }
            _ => {
                let body = std::mem::take(&mut self.body);
                self.data_record(opcode, &body, false);
                self.body = body;
                Ok(())
            }
        }
    }

    /// Queue the Message record whose body starts at `at` in `recs`.
    fn message(
        &mut self,
        at: usize,
        record: Range<u64>,
        message: Option<Range<u64>>,
        crc_failed: bool,
    ) -> bool {
        let Some(body) = self.recs.get(at..) else {
            return false;
        };
        let Ok(head) = parse::message(body) else {
            self.skipped_messages += 1;
            return false;
        };
        let end = match &message {
            Some(m) => at + (m.end - m.start) as usize - PREFIX,
            None => self.recs.len(),
        };
        self.pending.push_back(Pending {
            channel: head.channel,
            head,
            data: at + parse::MESSAGE_FIXED..end,
            crc_failed,
            location: FrameLocation { record, message },
        });
        true
    }

    /// Skip the bad record at `at`: go on at the next sound chunk, or end the walk.
    fn resync_after(
        &mut self,
        at: u64,
        reason: String,
        truncated: Option<ReadEnd>,
    ) -> Result<(), RecordError> {
        if let Some(next) = self.resync(at + 1)? {
            self.damage.push(Damage {
                offset: at,
                resumed_at: Some(next),
                reason,
            });
            self.pos = next;
            return Ok(());
        }
        if self.footer_at.is_some() {
            // The file is complete: what lies between here and the summary is lost.
            self.damage.push(Damage {
                offset: at,
                resumed_at: Some(self.data_end),
                reason,
            });
            self.pos = self.data_end;
            return Ok(());
        }
        self.damage.push(Damage {
            offset: at,
            resumed_at: None,
            reason: reason.clone(),
        });
        self.finish_with(truncated.unwrap_or(ReadEnd::Corrupt { offset: at, reason }));
        Ok(())
    }

    /// The offset of the next sound record at or after `from`: the next chunk the index
    /// lists, or, without an index, the first chunk whose head is plausible or small
    /// Metadata / Schema / Channel / DataEnd record that parses exactly (found by
    /// scanning); `None` if there is none.
    fn resync(&mut self, from: u64) -> Result<Option<u64>, RecordError> {
        if !self.index.is_empty() {
            return Ok(self.index.iter().find(|e| e.at >= from).map(|e| e.at));
        }
        let end = self.data_end;
        let mut scan = std::mem::take(&mut self.scan);
        let mut head = Vec::new();
        let mut w = from;
        let mut found = None;
        'windows: while w < end {
            let n = self.read_into(w, SCAN_WINDOW.min((end - w) as usize), &mut scan)?;
            if n == 0 {
                break;
            }
            for (i, &b) in scan.iter().enumerate() {
                if !matches!(
                    b,
                    op::CHUNK | op::METADATA | op::SCHEMA | op::CHANNEL | op::DATA_END
                ) {
                    continue;
                }
                let c = w + i as u64;
                let room = end.saturating_sub(c + PREFIX as u64);
                let h = match scan.get(i..i + CHUNK_HEAD) {
                    Some(h) => h,
                    None => {
                        self.read_into(c, CHUNK_HEAD, &mut head)?;
                        &head[..]
                    }
                };
                if b == op::CHUNK {
                    if parse::plausible_chunk_head(h, MAX_RECORD_BYTES.min(room)) {
                        found = Some(c);
                        break 'windows;
                    }
                    continue;
                }
                let Some(len) = h
                    .get(1..PREFIX)
                    .map(|l| u64::from_le_bytes(l.try_into().unwrap_or([0xff; 8])))
                else {
                    continue;
                };
                if len > room || len > SMALL_RECORD || len < parse::min_body(b).unwrap_or(0) {
                    continue;
                }
                self.read_into(c + PREFIX as u64, len as usize, &mut head)?;
                if parse::exact_record(b, &head) {
                    found = Some(c);
                    break 'windows;
                }
            }
            w += n as u64;
        }
        self.scan = scan;
        Ok(found)
    }

    /// Handle the chunk whose body is in `self.body` (record at `at`; `room` bytes of data
    /// follow its prefix).
    fn chunk(
        &mut self,
        at: u64,
        room: u64,
        indexed: Option<parse::ChunkIndex>,
    ) -> Result<(), RecordError> {
        let mut body = std::mem::take(&mut self.body);
        let mut parsed = parse::chunk(&body).map(|c| c.records_at);
        if let Err(ChunkBad::Length { true_len }) = parsed {
            // The length prefix is corrupt but the records length is not: frame by that.
            if indexed.is_none() && true_len <= room && true_len <= MAX_RECORD_BYTES {
                self.read_into(at + PREFIX as u64, true_len as usize, &mut body)?;
                parsed = parse::chunk(&body).map(|c| c.records_at);
                if parsed.is_ok() {
                    self.pos = at + PREFIX as u64 + true_len;
                    self.damage.push(Damage {
                        offset: at,
                        resumed_at: Some(at),
                        reason: format!(
                            "chunk length prefix corrupt; framed by its records length \
                             ({true_len} bytes)"
                        ),
                    });
                }
            }
        }
        // An unreadable header, but the index says where the records are and how they are
        // stored: take them from there, unverified (the CRC was in the header).
        let located = match (&parsed, indexed) {
            (Err(_), Some(ix)) => usize::try_from(ix.compressed_size)
                .ok()
                .and_then(|n| body.len().checked_sub(n))
                .map(|records_at| parse::Chunk {
                    uncompressed_size: ix.uncompressed_size,
                    crc: 0,
                    compression: ix.compression,
                    records_at,
                    records: &body[records_at..],
                }),
            _ => None,
        };
        let unverified = located.is_some();
        let c = match (parsed, located) {
            (_, Some(c)) => c,
            (Ok(_), None) => match parse::chunk(&body) {
                Ok(c) => c,
                Err(_) => {
                    self.body = body;
                    return Ok(());
                }
            },
            (Err(e), None) => {
                self.body = body;
                self.skipped_chunks += 1;
                let reason = match e {
                    ChunkBad::Field(f) => format!("chunk header: {f}"),
                    ChunkBad::Length { true_len } => {
                        format!("chunk length prefix and records length ({true_len}) disagree")
                    }
                };
                return self.resync_after(at, reason, None);
            }
        };
        let records_at = c.records_at;
        let compressed = !c.compression.is_empty();
        let mut unz = std::mem::take(&mut self.unz);
        if compressed {
            if let Err(reason) = parse::decompress(&c, MAX_RECORD_BYTES, &mut unz) {
                // The chunk is framed soundly, so the next record follows it.
                self.skipped_chunks += 1;
                self.damage.push(Damage {
                    offset: at,
                    resumed_at: Some(self.pos),
                    reason: format!("chunk lost: {reason}"),
                });
                self.unz = unz;
                self.body = body;
                return Ok(());
            }
        }
        let crc_ok = !unverified && parse::crc_ok(c.crc, if compressed { &unz } else { c.records });
        if compressed && !crc_ok && !unverified {
            // Past a corrupt byte a decompressor's output is noise that may still look
            // like records: only an uncompressed chunk's framing can be trusted.
            self.skipped_chunks += 1;
            self.damage.push(Damage {
                offset: at,
                resumed_at: Some(self.pos),
                reason: "chunk lost: CRC fails after decompression".into(),
            });
            self.unz = unz;
            self.body = body;
            return Ok(());
        }
        // The pending messages point into `recs`: move the records there.
        let base = if compressed {
            self.unz = std::mem::replace(&mut self.recs, unz);
            self.body = body;
            0
        } else {
            self.unz = unz;
            self.body = std::mem::replace(&mut self.recs, body);
            records_at
        };
        let record = at..self.pos;
        let file_base = (!compressed).then_some(at + PREFIX as u64 + records_at as u64);
        let (kept, broken) = self.walk_chunk(base, record, file_base, !crc_ok);
        if !crc_ok {
            self.crc_failed_chunks += 1;
            self.damage.push(Damage {
                offset: at,
                resumed_at: Some(self.pos),
                reason: format!(
                    "{}: kept {kept} well-framed message(s), flagged crc_failed{}",
                    if unverified {
                        "chunk header unreadable; records located by the chunk index, unverified"
                    } else {
                        "chunk CRC fails"
                    },
                    if broken > 0 {
                        format!(", skipped {broken} bad stretch(es) inside")
                    } else {
                        String::new()
                    }
                ),
            });
        }
        Ok(())
    }

    /// Handle the records of the chunk in `recs[base..]`; returns (messages queued,
    /// framing breaks skipped). `file_base` is the file offset of `recs[base]` when the
    /// records are stored uncompressed.
    fn walk_chunk(
        &mut self,
        base: usize,
        record: Range<u64>,
        file_base: Option<u64>,
        crc_failed: bool,
    ) -> (u64, u64) {
        let (mut kept, mut broken) = (0, 0);
        let mut i = base;
        let n = self.recs.len();
        while i < n {
            let Some((opcode, body_len)) =
                parse::frame_at(&self.recs, i).map(|r| (r.opcode, r.body.len()))
            else {
                broken += 1;
                match self.next_message_in_chunk(i + 1) {
                    Some(next) => {
                        i = next;
                        continue;
                    }
                    None => break,
                }
            };
            let next = i + PREFIX + body_len;
            if opcode == op::MESSAGE {
                let message = file_base.map(|f| {
                    let s = f + (i - base) as u64;
                    s..s + (PREFIX + body_len) as u64
                });
                let msg_end = next;
                let at = i + PREFIX;
                if let Ok(head) = parse::message(&self.recs[at..msg_end]) {
                    self.pending.push_back(Pending {
                        channel: head.channel,
                        head,
                        data: at + parse::MESSAGE_FIXED..msg_end,
                        crc_failed,
                        location: FrameLocation {
                            record: record.clone(),
                            message,
                        },
                    });
                    kept += 1;
                }
            } else {
                let recs = std::mem::take(&mut self.recs);
                self.data_record(opcode, &recs[i + PREFIX..next], crc_failed);
                self.recs = recs;
            }
            i = next;
        }
        (kept, broken)
    }

    /// Inside a damaged chunk: the next offset from `from` holding a Message record on a
    /// known channel whose end is the chunk's end or another well-framed record.
    fn next_message_in_chunk(&self, from: usize) -> Option<usize> {
        let buf = &self.recs;
        (from..buf.len()).find(|&q| {
            if buf[q] != op::MESSAGE {
                return false;
            }
            let Some(r) = parse::frame_at(buf, q) else {
                return false;
            };
            let Ok(head) = parse::message(r.body) else {
                return false;
            };
            let end = q + PREFIX + r.body.len();
            self.channels.contains_key(&head.channel)
                && (end == buf.len() || parse::frame_at(buf, end).is_some())
        })
    }

    /// A Schema, Channel or Metadata record (others are ignored). From a chunk whose CRC
    /// failed, only what is not known yet is taken.
    fn data_record(&mut self, opcode: u8, body: &[u8], crc_failed: bool) {
        match opcode {
            op::SCHEMA => {
                if let Ok((id, name)) = parse::schema(body) {
                    if !crc_failed || !self.schemas.contains_key(&id) {
                        self.schemas.entry(id).or_insert_with(|| name.to_string());
                    }
                }
            }
            op::CHANNEL => {
                if let Ok(ch) = parse::channel(body) {
                    self.channel(&ch);
                }
            }
            op::METADATA => {
                if let Ok((name, m)) = parse::metadata(body) {
                    if !crc_failed {
                        self.recover_channel(&name, &m);
                        self.metadata.push((name, m));
                    }
                }
            }
            _ => {}
        }
    }

    fn channel(&mut self, ch: &parse::Channel<'_>) {
        if self
            .channels
            .get(&ch.id)
            .is_some_and(|c| c.stream.is_some())
        {
            return;
        }
        let schema = self.schemas.get(&ch.schema_id).cloned();
        let stream = match schema.as_deref() {
            Some(s @ (RAW_IMAGE | COMPRESSED_IMAGE)) if ch.message_encoding == "protobuf" => {
                let compressed = s == COMPRESSED_IMAGE;
                Some(self.stream_for(ch.topic, &ch.metadata, compressed))
            }
            _ => None,
        };
        let json = match schema {
            Some(name) if stream.is_none() && ch.message_encoding == "json" => {
                Some(match self.json.iter().position(|j| j.topic == ch.topic) {
                    Some(i) => i,
                    None => {
                        self.json.push(JsonChannel {
                            topic: ch.topic.to_string(),
                            schema: name,
                            messages: 0,
                        });
                        self.json.len() - 1
                    }
                })
            }
            _ => None,
        };
        self.channels.insert(ch.id, Channel { stream, json });
    }

    /// The stream of `topic`, added if new (a rewind, or the summary, shows the same
    /// channel again).
    fn stream_for(&mut self, topic: &str, m: &BTreeMap<String, String>, compressed: bool) -> usize {
        if let Some(i) = self.streams.iter().position(|s| s.topic == topic) {
            return i;
        }
        self.streams.push(Stream {
            info: stream_from_metadata(topic, m, compressed),
            topic: topic.to_string(),
            compressed,
            seq: SequenceTracker::new(),
        });
        self.streams.len() - 1
    }

    /// fovea writes each stream's description, channel id included, as a Metadata record
    /// outside any chunk; use it when the channel's own record was lost with a corrupt
    /// chunk.
    fn recover_channel(&mut self, name: &str, m: &BTreeMap<String, String>) {
        if name != "fovea.stream" {
            return;
        }
        let (Some(id), Some(topic)) = (
            m.get("fovea.channel_id")
                .and_then(|v| v.parse::<u16>().ok()),
            m.get("fovea.topic"),
        ) else {
            return;
        };
        if self.channels.get(&id).is_some_and(|c| c.stream.is_some()) {
            return;
        }
        let compressed = m.get("fovea.fourcc").and_then(|f| FourCc::parse(f))
            == Some(PixelFormat::Mjpeg.fourcc());
        let stream = self.stream_for(topic, m, compressed);
        self.channels.insert(
            id,
            Channel {
                stream: Some(stream),
                json: None,
            },
        );
    }
}
