//! The MCAP writer, with exclusive writes: lock, write to a temporary name, rename.

use super::meta::stream_metadata;
use super::proto::{self, ImageFields};
use super::RecordError;
use crate::error::Chain;
use crate::frame::{Frame, PixelFormat, StreamInfo};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// None: cheapest on the CPU.
    None,
    /// LZ4: fast, modest ratio.
    Lz4,
    /// Zstandard: the MCAP default.
    #[default]
    Zstd,
}

/// How to write.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// Close a chunk once it holds this many (uncompressed) bytes.
    pub chunk_size_bytes: u64,
    /// Close the chunk and flush the file when this much frame time (arrival clock) has
    /// passed since the last flush: the most a crash can lose.
    pub flush_interval_ns: u64,
    /// `fdatasync` the file at every flush, so a power cut loses no more either.
    pub sync: bool,
}

impl Default for RecorderOptions {
    fn default() -> RecorderOptions {
        RecorderOptions {
            compression: Compression::Zstd,
            chunk_size_bytes: 4 << 20,
            flush_interval_ns: 1_000_000_000,
            sync: true,
        }
    }
}

/// A stream added to a [`Recorder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamId(usize);

/// What was written.
#[derive(Debug, Clone, Default)]
pub struct RecorderSummary {
    /// Frames written per stream, in order of `add_stream`.
    pub frames: Vec<u64>,
    /// File size, bytes.
    pub file_bytes: u64,
}

/// The file under the MCAP writer: buffered, and `flush` reaches the disk when asked to.
struct SyncFile {
    inner: BufWriter<File>,
    sync: bool,
}

impl Write for SyncFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()?;
        if self.sync {
            self.inner.get_ref().sync_data()?;
        }
        Ok(())
    }
}

impl Seek for SyncFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

struct Stream {
    channel: u16,
    info: StreamInfo,
    compressed: bool,
    encoding: &'static str,
    frames: u64,
}

/// A JSON channel of a [`Recorder`] (see [`Recorder::add_json_channel`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JsonChannelId(u16);

/// Writes frames to an MCAP file, exclusively: see [`Recorder::create`]. Dropping it
/// without [`Recorder::finish`] still writes the summary and renames the file into place
/// (best effort) when it holds frames; a killed process leaves its `.part` file, which the
/// reader opens like any other.
pub struct Recorder {
    path: PathBuf,
    /// The temporary file written until `finish` renames it onto `path`.
    part: PathBuf,
    lock: Option<Lock>,
    writer: Option<mcap::Writer<SyncFile>>,
    streams: Vec<Stream>,
    options: RecorderOptions,
    message: Vec<u8>,
    last_flush_ns: Option<u64>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("streams", &self.streams.len())
            .finish()
    }
}

/// An advisory lock (`flock`) on `.NAME.lock` beside the output; removed when released.
struct Lock {
    path: PathBuf,
    /// Held open: closing it releases the flock.
    _file: File,
}

impl Lock {
    /// Take the lock for `out`, or fail at once if another recorder holds it.
    fn take(out: &Path) -> Result<Lock, RecordError> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::MetadataExt;
        let name = out.file_name().ok_or_else(|| RecordError::Usage {
            path: out.to_path_buf(),
            reason: "the output path names no file".into(),
        })?;
        let mut lock_name = std::ffi::OsString::from(".");
        lock_name.push(name);
        lock_name.push(".lock");
        let path = out.with_file_name(lock_name);
        let io = |op, source| RecordError::Io {
            path: path.clone(),
            op,
            source,
        };
        // Another recorder may remove the lock file between our open and our flock: then
        // the file we locked is no longer the one at `path`, so try again.
        for _ in 0..8 {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| io("create lock file", e))?;
            // SAFETY: flock on a file descriptor we own; no memory is involved.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::WouldBlock {
                    return Err(RecordError::Busy {
                        path: out.to_path_buf(),
                        lock: path,
                    });
                }
                return Err(io("flock", e));
            }
            let ours = file.metadata().map_err(|e| io("stat lock file", e))?;
            match std::fs::metadata(&path) {
                Ok(m) if m.dev() == ours.dev() && m.ino() == ours.ino() => {
                    return Ok(Lock { path, _file: file })
                }
                _ => continue,
            }
        }
        Err(RecordError::Busy {
            path: out.to_path_buf(),
            lock: path,
        })
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Remove while still holding it: whoever opens the path next makes a new file.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Create `NAME.PID.part` (or `NAME.PID-N.part`) beside `out` with `O_EXCL`.
fn create_part(out: &Path) -> Result<(PathBuf, File), RecordError> {
    let name = out.file_name().unwrap_or_default().to_os_string();
    let pid = std::process::id();
    let mut last = None;
    for n in 0..100 {
        let mut part = name.clone();
        part.push(if n == 0 {
            format!(".{pid}.part")
        } else {
            format!(".{pid}-{n}.part")
        });
        let part = out.with_file_name(part);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&part)
        {
            Ok(f) => return Ok((part, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((part, e)),
            Err(source) => {
                return Err(RecordError::Io {
                    path: part,
                    op: "create",
                    source,
                })
            }
        }
    }
    let (path, source) = last.unwrap_or_else(|| {
        (
            out.to_path_buf(),
            std::io::Error::from(std::io::ErrorKind::AlreadyExists),
        )
    });
    Err(RecordError::Io {
        path,
        op: "create (every temporary name is taken)",
        source,
    })
}

impl Recorder {
    /// Start a recording that [`Recorder::finish`] puts at `path` (replacing a file there).
    /// Exclusive: takes the lock `.NAME.lock` beside `path` (a second recorder on the same
    /// path fails at once with [`RecordError::Busy`]) and writes to `NAME.PID.part`, created
    /// with `O_EXCL`, until `finish` renames it onto `path`.
    pub fn create(path: &Path, options: RecorderOptions) -> Result<Recorder, RecordError> {
        let lock = Lock::take(path)?;
        let (part, file) = create_part(path)?;
        let compression = match options.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(options.chunk_size_bytes))
            .library(format!("fovea {}", env!("CARGO_PKG_VERSION")))
            .profile("")
            .create(SyncFile {
                inner: BufWriter::with_capacity(1 << 20, file),
                sync: options.sync,
            })
            .map_err(|source| RecordError::Mcap {
                path: part.clone(),
                source,
            })?;
        Ok(Recorder {
            path: path.to_path_buf(),
            part,
            lock: Some(lock),
            writer: Some(writer),
            streams: Vec::new(),
            options,
            message: Vec::new(),
            last_flush_ns: None,
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<SyncFile>, RecordError> {
        let path = self.path.clone();
        self.writer.as_mut().ok_or(RecordError::Usage {
            path,
            reason: "recorder already finished".into(),
        })
    }

    /// Write a metadata record (e.g. `fovea.ground_truth` of a simulated recording). The
    /// reader returns it from [`RecordingReader::metadata`](super::RecordingReader::metadata).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: std::collections::BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let w = self.writer()?;
        let result = w.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata,
        });
        result.map_err(|e| self.mcap_err(e))
    }

    /// Add a camera stream: one channel, topic `/{name}/image`.
    pub fn add_stream(&mut self, info: &StreamInfo) -> Result<StreamId, RecordError> {
        let pixel = info
            .format
            .fourcc
            .pixel_format()
            .ok_or(RecordError::Usage {
                path: self.path.clone(),
                reason: format!(
                    "stream '{}': pixel format {} cannot be recorded",
                    info.name, info.format.fourcc
                ),
            })?;
        if self.streams.iter().any(|s| s.info.name == info.name) {
            return Err(RecordError::Usage {
                path: self.path.clone(),
                reason: format!("stream '{}' added twice", info.name),
            });
        }
        let (schema, encoding) = match pixel.foxglove_encoding() {
            Some(enc) => (proto::RAW_IMAGE, enc),
            None => (proto::COMPRESSED_IMAGE, "jpeg"),
        };
        let metadata = stream_metadata(info);
        let topic = format!("/{}/image", info.name);
        let w = self.writer()?;
        let result = (|| {
            let schema_id = w.add_schema(schema, "protobuf", &proto::descriptor_set(schema))?;
            let channel = w.add_channel(schema_id, &topic, "protobuf", &metadata)?;
            let mut record = metadata.clone();
            record.insert("fovea.topic".into(), topic.clone());
            // Outside any chunk: lets a reader recover the channel if the chunk holding
            // its Channel record is corrupt.
            record.insert("fovea.channel_id".into(), channel.to_string());
            w.write_metadata(&mcap::records::Metadata {
                name: "fovea.stream".into(),
                metadata: record,
            })?;
            Ok(channel)
        })();
        let channel = result.map_err(|e| self.mcap_err(e))?;
        self.streams.push(Stream {
            channel,
            info: info.clone(),
            compressed: pixel == PixelFormat::Mjpeg,
            encoding,
            frames: 0,
        });
        Ok(StreamId(self.streams.len() - 1))
    }

    /// Add a channel of JSON messages (message encoding `json`, schema encoding
    /// `jsonschema` with `schema` as the schema text): the attention stream, say.
    pub fn add_json_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &str,
        metadata: &std::collections::BTreeMap<String, String>,
    ) -> Result<JsonChannelId, RecordError> {
        let w = self.writer()?;
        let result = (|| {
            let schema_id = w.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            w.add_channel(schema_id, topic, "json", metadata)
        })();
        result.map(JsonChannelId).map_err(|e| self.mcap_err(e))
    }

    /// Write one JSON message to `channel` (`log_time` Unix ns, `publish_time` the
    /// driver's clock, as for frames). Counts as written data for the drop-time rule
    /// (a recording holding only these is still finished and kept).
    pub fn write_json(
        &mut self,
        channel: JsonChannelId,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        json: &[u8],
    ) -> Result<(), RecordError> {
        let msg_header = mcap::records::MessageHeader {
            channel_id: channel.0,
            sequence,
            log_time,
            publish_time,
        };
        let Some(w) = self.writer.as_mut() else {
            return Err(RecordError::Usage {
                path: self.path.clone(),
                reason: "recorder already finished".into(),
            });
        };
        w.write_to_known_channel(&msg_header, json)
            .map_err(|source| RecordError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Write one frame to `stream`. Its pixel format and size must be the stream's (a
    /// changed format is a new stream); the stride is stored per frame.
    pub fn write_frame(&mut self, stream: StreamId, frame: &Frame) -> Result<(), RecordError> {
        // Nothing here allocates once warm: the message buffer is reused and error values
        // are only built on the error paths.
        let Some(s) = self.streams.get(stream.0) else {
            return Err(RecordError::Usage {
                path: self.path.clone(),
                reason: format!("no stream {}", stream.0),
            });
        };
        let f = &frame.format;
        let e = &s.info.format;
        if f.fourcc != e.fourcc || f.width != e.width || f.height != e.height {
            return Err(RecordError::FormatMismatch {
                path: self.path.clone(),
                stream: s.info.name.clone(),
                expected: e.to_string(),
                got: f.to_string(),
            });
        }
        let fields = ImageFields {
            timestamp_unix_ns: frame.arrival_unix_ns,
            frame_id: &s.info.name,
            width: f.width,
            height: f.height,
            encoding: s.encoding,
            step: f.stride,
        };
        if s.compressed {
            proto::encode_compressed_image(&mut self.message, &fields, frame.bytes());
        } else {
            proto::encode_raw_image(&mut self.message, &fields, frame.bytes());
        }
        let msg_header = mcap::records::MessageHeader {
            channel_id: s.channel,
            sequence: frame.sequence as u32,
            log_time: frame.arrival_unix_ns,
            publish_time: frame.timestamp_ns,
        };
        let Some(w) = self.writer.as_mut() else {
            return Err(RecordError::Usage {
                path: self.path.clone(),
                reason: "recorder already finished".into(),
            });
        };
        if let Err(source) = w.write_to_known_channel(&msg_header, &self.message) {
            return Err(RecordError::Mcap {
                path: self.path.clone(),
                source,
            });
        }
        self.streams[stream.0].frames += 1;
        let now = frame.arrival_unix_ns;
        match self.last_flush_ns {
            None => self.last_flush_ns = Some(now),
            // abs_diff: a wall clock stepped backwards must not postpone flushing.
            Some(last) if now.abs_diff(last) >= self.options.flush_interval_ns => {
                self.flush()?;
                self.last_flush_ns = Some(now);
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// Close the current chunk and flush (and sync) the file now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let r = self.writer()?.flush();
        r.map_err(|e| self.mcap_err(e))
    }

    /// The file being written until [`Recorder::finish`] renames it onto its path (what a
    /// killed process leaves behind).
    pub fn file_being_written(&self) -> &Path {
        &self.part
    }

    /// Frames written so far, per stream.
    pub fn frames(&self) -> Vec<u64> {
        self.streams.iter().map(|s| s.frames).collect()
    }

    /// Write the summary and footer, sync, and rename the file onto its path. If writing
    /// fails, the file is still renamed into place (it holds every chunk flushed before) and
    /// the error returned.
    pub fn finish(mut self) -> Result<RecorderSummary, RecordError> {
        let Some(w) = self.writer.take() else {
            return Err(RecordError::Usage {
                path: self.path.clone(),
                reason: "recorder already finished".into(),
            });
        };
        let written = self.close(w);
        let placed = self.place();
        written?;
        let file_bytes = placed?;
        Ok(RecorderSummary {
            frames: self.frames(),
            file_bytes,
        })
    }

    /// Finish the MCAP file and sync it.
    fn close(&self, mut w: mcap::Writer<SyncFile>) -> Result<(), RecordError> {
        w.finish().map_err(|e| self.mcap_err(e))?;
        let mut file = w.into_inner();
        file.sync = true;
        file.flush().map_err(|source| RecordError::Io {
            path: self.part.clone(),
            op: "flush",
            source,
        })
    }

    /// Rename the part file onto the path, sync the directory, release the lock; the
    /// file's size.
    fn place(&mut self) -> Result<u64, RecordError> {
        let io = |path: &Path, op, source| RecordError::Io {
            path: path.to_path_buf(),
            op,
            source,
        };
        let renamed = std::fs::rename(&self.part, &self.path)
            .map_err(|e| io(&self.path, "rename the finished recording onto", e));
        if renamed.is_ok() {
            let dir = match self.path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        self.lock = None;
        renamed?;
        std::fs::metadata(&self.path)
            .map(|m| m.len())
            .map_err(|e| io(&self.path, "stat", e))
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let Some(w) = self.writer.take() else {
            return;
        };
        if self.streams.iter().all(|s| s.frames == 0) {
            // Nothing recorded: leave whatever was at the path alone.
            drop(w);
            let _ = std::fs::remove_file(&self.part);
            return;
        }
        if let Err(e) = self.close(w) {
            tracing::warn!("{}", Chain(&e));
        }
        if let Err(e) = self.place() {
            tracing::warn!("{}", Chain(&e));
        }
    }
}
