//! The libcamera worker's wire protocol (compiled with or without the `libcamera` feature,
//! so it is unit-tested on any host): what the proxy ([`super::worker::WorkerSource`]) and
//! the worker process ([`super::run_worker_if_requested`]) say to each other over the
//! worker's stdin (requests) and stdout (replies).
//!
//! A message is a 12-byte prefix — the magic `FvW1`, the header's length and the body's
//! length (both `u32`, little-endian) — then the header (JSON: a [`Request`] or a
//! [`Reply`]) and the body: raw bytes, only after a [`Reply::Frame`] (the frame itself,
//! which the proxy reads straight into its [`crate::frame::FramePool`] buffer). Every
//! length is bounded before anything is allocated; a stream that is cut short or garbled
//! is a [`WireError`] saying what and where, never a panic.
//!
//! The exchange is strictly one reply per request, in order; the worker writes nothing
//! else to its stdout (libcamera logs to stderr, which the worker inherits).

use super::{CameraRef, Negotiated};
use crate::frame::{FrameFormat, SourceStats, StreamInfo};
use crate::source::{CaptureConfig, SourceError};
use serde::{Deserialize, Serialize};
use std::io::{self, Read, Write};
use std::time::Duration;
use thiserror::Error;

/// Every message starts with these four bytes (and the protocol's version: `1`).
pub const MAGIC: [u8; 4] = *b"FvW1";
/// Magic, header length, body length.
pub const PREFIX_LEN: usize = 12;
/// The longest header either side accepts (an `Opened` reply is well under 4 KiB).
pub const MAX_HEADER: usize = 1 << 20;
/// The longest body accepted at all: a frame of [`crate::source::MAX_SIDE`]² pixels at 4
/// bytes each. The proxy also bounds it by the negotiated format.
pub const MAX_BODY: usize =
    (crate::source::MAX_SIDE as usize) * (crate::source::MAX_SIDE as usize) * 4;
/// The version [`Reply::Hello`] carries.
pub const PROTOCOL: u32 = 1;

/// Proxy → worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Request {
    /// Open (configure, acquire) the camera; answered by `Opened` or `Failed`.
    Open {
        /// Which camera.
        camera: CameraRef,
        /// Its capture settings.
        config: CaptureConfig,
    },
    /// Start streaming: `Done` or `Failed`.
    Start,
    /// Stop streaming: `Done` or `Failed`.
    Stop,
    /// The next frame within `timeout_us`: `Frame` (with its bytes) or `Failed`.
    Next {
        /// How long the worker may wait, µs.
        timeout_us: u64,
    },
    /// Stop, release the camera and exit: `Closed`.
    Close,
}

/// Worker → proxy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    /// The worker's first message, before any request.
    Hello {
        /// [`PROTOCOL`].
        protocol: u32,
        /// Its process id.
        pid: u32,
    },
    /// The camera is open.
    Opened {
        /// What it delivers.
        info: StreamInfo,
        /// libcamera's verdict and adjustments.
        negotiated: Negotiated,
    },
    /// A `Start` or `Stop` succeeded.
    Done {
        /// The source's counters now.
        stats: Stats,
    },
    /// A frame; its bytes are the body.
    Frame {
        /// Sequence number.
        sequence: u64,
        /// `CLOCK_MONOTONIC`, ns.
        timestamp_ns: u64,
        /// When the worker dequeued it, ns since the Unix epoch.
        arrival_unix_ns: u64,
        /// Layout of the body.
        format: FrameFormat,
        /// The source's counters now.
        stats: Stats,
    },
    /// The request failed.
    Failed {
        /// Why, by [`SourceError`] variant.
        error: ErrorMsg,
        /// The source's counters now (zero before it opened).
        stats: Stats,
    },
    /// The camera is released; the worker exits.
    Closed,
}

/// [`SourceStats`] on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stats {
    /// Frames delivered.
    pub frames: u64,
    /// Frames missing from the sequence.
    pub dropped: u64,
    /// Buffers flagged corrupt.
    pub corrupt: u64,
    /// Calls that timed out.
    pub timeouts: u64,
}

impl From<SourceStats> for Stats {
    fn from(s: SourceStats) -> Stats {
        Stats {
            frames: s.frames,
            dropped: s.dropped,
            corrupt: s.corrupt,
            timeouts: s.timeouts,
        }
    }
}

impl From<Stats> for SourceStats {
    fn from(s: Stats) -> SourceStats {
        SourceStats {
            frames: s.frames,
            dropped: s.dropped,
            corrupt: s.corrupt,
            timeouts: s.timeouts,
        }
    }
}

/// A [`SourceError`] on the wire: the same variant with its fields, so the proxy's error
/// prints exactly as the worker's did (an I/O cause by its OS error code when it has one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ErrorMsg {
    /// [`SourceError::Timeout`].
    Timeout {
        /// The source.
        source_name: String,
        /// How long it waited, µs.
        waited_us: u64,
    },
    /// [`SourceError::Disconnected`].
    Disconnected {
        /// Device.
        device: String,
        /// What showed it.
        reason: String,
    },
    /// [`SourceError::EndOfStream`].
    EndOfStream {
        /// The source.
        source_name: String,
    },
    /// [`SourceError::Io`].
    Io {
        /// Device.
        device: String,
        /// What was being done.
        op: String,
        /// The cause's OS error code, if it is one.
        os_code: Option<i32>,
        /// The cause's kind (only `TimedOut` is kept apart; the rest are `Other`).
        timed_out: bool,
        /// The cause's text (used when there is no OS code).
        message: String,
    },
    /// [`SourceError::Negotiation`].
    Negotiation {
        /// Device.
        device: String,
        /// Why.
        reason: String,
    },
    /// [`SourceError::Config`].
    Config {
        /// Device.
        device: String,
        /// The setting.
        field: String,
        /// Its value.
        value: String,
        /// Its range.
        expected: String,
    },
    /// [`SourceError::Control`].
    Control {
        /// Device.
        device: String,
        /// The control as configured.
        control: String,
        /// Why.
        reason: String,
    },
    /// [`SourceError::Unsupported`] (and [`SourceError::Recording`], which a camera does
    /// not raise, by its text).
    Unsupported(String),
}

/// The capture settings [`SourceError::Config`] can name (its `field` is `&'static str`).
const CONFIG_FIELDS: [&str; 5] = ["buffers", "width", "height", "fps", "disconnect_after_ms"];

impl From<&SourceError> for ErrorMsg {
    fn from(e: &SourceError) -> ErrorMsg {
        match e {
            SourceError::Timeout {
                source_name,
                waited,
            } => ErrorMsg::Timeout {
                source_name: source_name.clone(),
                waited_us: u64::try_from(waited.as_micros()).unwrap_or(u64::MAX),
            },
            SourceError::Disconnected { device, reason } => ErrorMsg::Disconnected {
                device: device.clone(),
                reason: reason.clone(),
            },
            SourceError::EndOfStream { source_name } => ErrorMsg::EndOfStream {
                source_name: source_name.clone(),
            },
            SourceError::Io { device, op, source } => ErrorMsg::Io {
                device: device.clone(),
                op: op.clone(),
                os_code: source.raw_os_error(),
                timed_out: source.kind() == io::ErrorKind::TimedOut,
                message: source.to_string(),
            },
            SourceError::Negotiation { device, reason } => ErrorMsg::Negotiation {
                device: device.clone(),
                reason: reason.clone(),
            },
            SourceError::Config {
                device,
                field,
                value,
                expected,
            } => ErrorMsg::Config {
                device: device.clone(),
                field: field.to_string(),
                value: value.clone(),
                expected: expected.clone(),
            },
            SourceError::Control {
                device,
                control,
                reason,
            } => ErrorMsg::Control {
                device: device.clone(),
                control: control.clone(),
                reason: reason.clone(),
            },
            SourceError::Recording(r) => ErrorMsg::Unsupported(crate::error::Chain(r).to_string()),
            SourceError::Unsupported(s) => ErrorMsg::Unsupported(s.clone()),
        }
    }
}

impl From<ErrorMsg> for SourceError {
    fn from(e: ErrorMsg) -> SourceError {
        match e {
            ErrorMsg::Timeout {
                source_name,
                waited_us,
            } => SourceError::Timeout {
                source_name,
                waited: Duration::from_micros(waited_us),
            },
            ErrorMsg::Disconnected { device, reason } => {
                SourceError::Disconnected { device, reason }
            }
            ErrorMsg::EndOfStream { source_name } => SourceError::EndOfStream { source_name },
            ErrorMsg::Io {
                device,
                op,
                os_code,
                timed_out,
                message,
            } => SourceError::Io {
                device,
                op,
                source: match os_code {
                    Some(code) => io::Error::from_raw_os_error(code),
                    None if timed_out => io::Error::new(io::ErrorKind::TimedOut, message),
                    None => io::Error::other(message),
                },
            },
            ErrorMsg::Negotiation { device, reason } => SourceError::Negotiation { device, reason },
            ErrorMsg::Config {
                device,
                field,
                value,
                expected,
            } => SourceError::Config {
                device,
                field: CONFIG_FIELDS
                    .iter()
                    .find(|f| **f == field)
                    .copied()
                    .unwrap_or("setting"),
                value,
                expected,
            },
            ErrorMsg::Control {
                device,
                control,
                reason,
            } => SourceError::Control {
                device,
                control,
                reason,
            },
            ErrorMsg::Unsupported(s) => SourceError::Unsupported(s),
        }
    }
}

/// What is wrong with a message stream.
#[derive(Debug, Error)]
pub enum WireError {
    /// A message did not start with [`MAGIC`] (the bytes shown as text, escaped).
    #[error("a message does not start with the magic `FvW1` (got \"{got}\")")]
    BadMagic {
        /// The prefix's first bytes.
        got: String,
    },
    /// A header longer than [`MAX_HEADER`].
    #[error("a message header of {len} bytes (at most {MAX_HEADER})")]
    HeaderTooLong {
        /// The length given.
        len: usize,
    },
    /// A body longer than allowed here.
    #[error("a message body of {len} bytes (at most {max} here)")]
    BodyTooLong {
        /// The length given.
        len: usize,
        /// The bound.
        max: usize,
    },
    /// A header that is not a message of the expected kind.
    #[error("a message header that is not a {expected}: {error} (header \"{header}\")")]
    Garbled {
        /// `request` or `reply`.
        expected: &'static str,
        /// serde_json's complaint.
        error: String,
        /// The header's first bytes, escaped.
        header: String,
    },
    /// A body after a message that has none.
    #[error("a {len}-byte body after a message that has none ({what})")]
    UnexpectedBody {
        /// Its length.
        len: usize,
        /// The message.
        what: String,
    },
    /// The stream ended inside a message.
    #[error("the stream ended inside a message: {part} {got} of {want} bytes")]
    Truncated {
        /// `prefix`, `header` or `body`.
        part: &'static str,
        /// Bytes read.
        got: usize,
        /// Bytes expected.
        want: usize,
    },
    /// Reading or writing failed.
    #[error("{op}")]
    Io {
        /// `read` or `write`.
        op: &'static str,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

/// Up to 40 bytes as text, non-printable ones escaped (for messages about garbage).
pub fn show_bytes(b: &[u8]) -> String {
    let head = b.get(..b.len().min(40)).unwrap_or(b);
    let mut s: String = head.escape_ascii().to_string();
    if b.len() > head.len() {
        s.push('…');
    }
    s
}

/// The prefix for a header and body of these lengths.
pub fn prefix(header_len: usize, body_len: usize) -> Result<[u8; PREFIX_LEN], WireError> {
    if header_len > MAX_HEADER {
        return Err(WireError::HeaderTooLong { len: header_len });
    }
    if body_len > MAX_BODY {
        return Err(WireError::BodyTooLong {
            len: body_len,
            max: MAX_BODY,
        });
    }
    let mut p = [0u8; PREFIX_LEN];
    let (magic, rest) = p.split_at_mut(4);
    let (h, b) = rest.split_at_mut(4);
    magic.copy_from_slice(&MAGIC);
    // Both fit: checked against bounds far below u32::MAX.
    h.copy_from_slice(&(header_len as u32).to_le_bytes());
    b.copy_from_slice(&(body_len as u32).to_le_bytes());
    Ok(p)
}

/// The header and body lengths a prefix gives, checked (the body against `max_body`).
pub fn parse_prefix(p: &[u8; PREFIX_LEN], max_body: usize) -> Result<(usize, usize), WireError> {
    let word = |i: usize| {
        let mut w = [0u8; 4];
        if let Some(src) = p.get(i..i + 4) {
            w.copy_from_slice(src);
        }
        u32::from_le_bytes(w) as usize
    };
    if p.get(..4) != Some(&MAGIC[..]) {
        return Err(WireError::BadMagic { got: show_bytes(p) });
    }
    let (header, body) = (word(4), word(8));
    if header > MAX_HEADER {
        return Err(WireError::HeaderTooLong { len: header });
    }
    let max = max_body.min(MAX_BODY);
    if body > max {
        return Err(WireError::BodyTooLong { len: body, max });
    }
    Ok((header, body))
}

/// A message's header parsed as `T` (`expected` names it in the error).
pub fn parse_header<T: for<'de> Deserialize<'de>>(
    header: &[u8],
    expected: &'static str,
) -> Result<T, WireError> {
    serde_json::from_slice(header).map_err(|e| WireError::Garbled {
        expected,
        error: e.to_string(),
        header: show_bytes(header),
    })
}

/// One message: prefix, header (`msg` as JSON) and `body`.
pub fn encode<T: Serialize>(msg: &T, body_len: usize) -> Result<Vec<u8>, WireError> {
    let header = serde_json::to_vec(msg).map_err(|e| WireError::Io {
        op: "encode a message",
        source: io::Error::other(e.to_string()),
    })?;
    let mut out = Vec::with_capacity(PREFIX_LEN + header.len());
    out.extend_from_slice(&prefix(header.len(), body_len)?);
    out.extend_from_slice(&header);
    Ok(out)
}

/// Write one message (and its body) and flush.
pub fn write_message<T: Serialize>(
    w: &mut dyn Write,
    msg: &T,
    body: &[u8],
) -> Result<(), WireError> {
    let head = encode(msg, body.len())?;
    let io = |source| WireError::Io {
        op: "write",
        source,
    };
    w.write_all(&head).map_err(io)?;
    if !body.is_empty() {
        w.write_all(body).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Fill `buf` from `r`; how many bytes came before the end of the stream.
fn fill(r: &mut dyn Read, buf: &mut [u8]) -> Result<usize, WireError> {
    let mut got = 0;
    while let Some(rest) = buf.get_mut(got..).filter(|b| !b.is_empty()) {
        match r.read(rest) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(source) => return Err(WireError::Io { op: "read", source }),
        }
    }
    Ok(got)
}

/// Read one message, blocking (the worker's side, and tests): `None` at a clean end of the
/// stream (between messages); bodies up to `max_body`.
pub fn read_message<T: for<'de> Deserialize<'de>>(
    r: &mut dyn Read,
    expected: &'static str,
    max_body: usize,
) -> Result<Option<(T, Vec<u8>)>, WireError> {
    let mut p = [0u8; PREFIX_LEN];
    match fill(r, &mut p)? {
        0 => return Ok(None),
        PREFIX_LEN => {}
        got => {
            return Err(WireError::Truncated {
                part: "prefix",
                got,
                want: PREFIX_LEN,
            })
        }
    }
    let (hlen, blen) = parse_prefix(&p, max_body)?;
    let mut header = vec![0u8; hlen];
    let got = fill(r, &mut header)?;
    if got < hlen {
        return Err(WireError::Truncated {
            part: "header",
            got,
            want: hlen,
        });
    }
    let msg = parse_header(&header, expected)?;
    let mut body = vec![0u8; blen];
    let got = fill(r, &mut body)?;
    if got < blen {
        return Err(WireError::Truncated {
            part: "body",
            got,
            want: blen,
        });
    }
    Ok(Some((msg, body)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FourCc;
    use crate::source::libcamera::ConfigStatus;
    use std::collections::BTreeMap;

    fn info() -> StreamInfo {
        StreamInfo {
            name: "cam0".into(),
            format: FrameFormat::packed(FourCc::BGR24, 160, 120),
            interval: Some(crate::frame::FrameInterval::from_fps(30)),
            device: "libcamera:platform/vimc.0 Sensor B".into(),
            driver: "libcamera".into(),
            card: "Sensor B".into(),
            bus: "platform/vimc.0 Sensor B".into(),
            calibration: Some("/etc/fovea/head.ron".into()),
        }
    }

    fn stats() -> Stats {
        Stats {
            frames: 7,
            dropped: 2,
            corrupt: 1,
            timeouts: 3,
        }
    }

    /// Every error variant a camera can raise, with distinctive fields.
    fn errors() -> Vec<SourceError> {
        vec![
            SourceError::Timeout {
                source_name: "libcamera:0".into(),
                waited: Duration::from_millis(1500),
            },
            SourceError::Disconnected {
                device: "libcamera:0".into(),
                reason: "the camera's device is gone".into(),
            },
            SourceError::EndOfStream {
                source_name: "libcamera:0".into(),
            },
            SourceError::Io {
                device: "libcamera:0".into(),
                op: "Camera::start".into(),
                source: io::Error::from_raw_os_error(libc::EBUSY),
            },
            SourceError::Io {
                device: "libcamera:0".into(),
                op: "stop".into(),
                source: io::Error::new(
                    io::ErrorKind::TimedOut,
                    "libcamera did not answer within 10s",
                ),
            },
            SourceError::Io {
                device: "libcamera:0".into(),
                op: "map a frame buffer".into(),
                source: io::Error::other("mmap: the crate panicked"),
            },
            SourceError::Negotiation {
                device: "libcamera:0".into(),
                reason: "format YUYV not offered".into(),
            },
            SourceError::Config {
                device: "libcamera:0".into(),
                field: "buffers",
                value: "1".into(),
                expected: "2..=32".into(),
            },
            SourceError::Control {
                device: "libcamera:0".into(),
                control: "gain".into(),
                reason: "no such control".into(),
            },
            SourceError::Unsupported("built without libcamera".into()),
        ]
    }

    fn chain(e: &SourceError) -> String {
        crate::error::Chain(e).to_string()
    }

    #[test]
    fn every_error_variant_round_trips_with_its_message() {
        for e in errors() {
            let wire = ErrorMsg::from(&e);
            let bytes = encode(
                &Reply::Failed {
                    error: wire,
                    stats: stats(),
                },
                0,
            )
            .unwrap();
            let (back, body): (Reply, _) =
                read_message(&mut &bytes[..], "reply", 0).unwrap().unwrap();
            assert!(body.is_empty());
            let Reply::Failed { error, stats: s } = back else {
                panic!("{back:?}")
            };
            assert_eq!(s, stats());
            let back = SourceError::from(error);
            assert_eq!(chain(&back), chain(&e));
            assert_eq!(
                std::mem::discriminant(&back),
                std::mem::discriminant(&e),
                "{e:?} came back as {back:?}"
            );
            if let (SourceError::Io { source: a, .. }, SourceError::Io { source: b, .. }) =
                (&back, &e)
            {
                assert_eq!(a.kind(), b.kind());
                assert_eq!(a.raw_os_error(), b.raw_os_error());
            }
        }
    }

    #[test]
    fn every_message_round_trips() {
        let config = CaptureConfig {
            format: Some(FourCc::BGR24),
            width: Some(160),
            height: Some(120),
            fps: Some(30),
            controls: BTreeMap::from([("brightness".to_string(), -1)]),
            disconnect_after_ms: 20_000,
            calibration: Some("c.ron".into()),
            ..CaptureConfig::default()
        };
        let requests = [
            Request::Open {
                camera: CameraRef::Id("platform/vimc.0 Sensor B".into()),
                config: config.clone(),
            },
            Request::Open {
                camera: CameraRef::Index(3),
                config,
            },
            Request::Start,
            Request::Stop,
            Request::Next {
                timeout_us: 250_000,
            },
            Request::Close,
        ];
        let mut stream = Vec::new();
        for r in &requests {
            write_message(&mut stream, r, &[]).unwrap();
        }
        let mut rd = &stream[..];
        for r in &requests {
            let (back, _): (Request, _) = read_message(&mut rd, "request", 0).unwrap().unwrap();
            assert_eq!(&back, r);
        }
        assert!(read_message::<Request>(&mut rd, "request", 0)
            .unwrap()
            .is_none());

        let body: Vec<u8> = (0..160 * 120 * 3).map(|i| (i % 251) as u8).collect();
        let replies = [
            (
                Reply::Hello {
                    protocol: PROTOCOL,
                    pid: 4242,
                },
                &[][..],
            ),
            (
                Reply::Opened {
                    info: info(),
                    negotiated: Negotiated {
                        status: ConfigStatus::Adjusted,
                        adjustments: vec!["asked for 323x241, libcamera chose 320x240".into()],
                        controls: vec![("Brightness".into(), -1)],
                    },
                },
                &[],
            ),
            (Reply::Done { stats: stats() }, &[]),
            (
                Reply::Frame {
                    sequence: 1 << 40,
                    timestamp_ns: u64::MAX - 1,
                    arrival_unix_ns: 1_800_000_000_000_000_000,
                    format: info().format,
                    stats: stats(),
                },
                &body[..],
            ),
            (
                Reply::Failed {
                    error: ErrorMsg::from(&errors()[1]),
                    stats: Stats::default(),
                },
                &[],
            ),
            (Reply::Closed, &[]),
        ];
        let mut stream = Vec::new();
        for (r, b) in &replies {
            write_message(&mut stream, r, b).unwrap();
        }
        let mut rd = &stream[..];
        for (r, b) in &replies {
            let (back, bytes): (Reply, _) =
                read_message(&mut rd, "reply", MAX_BODY).unwrap().unwrap();
            assert_eq!(&back, r);
            assert_eq!(&bytes[..], *b);
        }
        assert!(read_message::<Reply>(&mut rd, "reply", 0)
            .unwrap()
            .is_none());
    }

    #[test]
    fn truncated_and_garbled_streams_say_what() {
        let frame = Reply::Frame {
            sequence: 1,
            timestamp_ns: 2,
            arrival_unix_ns: 3,
            format: info().format,
            stats: stats(),
        };
        let mut whole = Vec::new();
        write_message(&mut whole, &frame, &[9u8; 1000]).unwrap();
        let header_len = whole.len() - PREFIX_LEN - 1000;
        // Cut anywhere: an error naming the part and how much of it came, never a panic.
        for cut in 1..whole.len() {
            let e = read_message::<Reply>(&mut &whole[..cut], "reply", MAX_BODY).unwrap_err();
            let text = e.to_string();
            let want = if cut < PREFIX_LEN {
                format!("prefix {cut} of {PREFIX_LEN} bytes")
            } else if cut < PREFIX_LEN + header_len {
                format!("header {} of {header_len} bytes", cut - PREFIX_LEN)
            } else {
                format!("body {} of 1000 bytes", cut - PREFIX_LEN - header_len)
            };
            assert!(text.contains(&want), "cut at {cut}: {text}");
        }
        // A body larger than the reader allows is refused before it is read.
        let e = read_message::<Reply>(&mut &whole[..], "reply", 999).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a message body of 1000 bytes (at most 999 here)"
        );
        // Text where a message should be (a program that does not speak the protocol).
        let e = read_message::<Reply>(&mut &b"running 12 tests\ntest a ... ok\n"[..], "reply", 0)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "a message does not start with the magic `FvW1` (got \"running 12 t\")"
        );
        // A header of absurd length is refused before anything is allocated.
        let mut p = prefix(10, 0).unwrap();
        p[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = read_message::<Reply>(&mut &p[..], "reply", 0).unwrap_err();
        assert!(e.to_string().contains("header of 4294967295 bytes"), "{e}");
        // A header that is not JSON, or not a reply.
        for (header, want) in [
            (&b"\x00\xffnot json"[..], "not a reply"),
            (&br#"{"Start":null}"#[..], "unknown variant `Start`"),
            (&br#"{"Done":{"stats":{"frames":-1}}}"#[..], "invalid value"),
        ] {
            let mut m = prefix(header.len(), 0).unwrap().to_vec();
            m.extend_from_slice(header);
            let e = read_message::<Reply>(&mut &m[..], "reply", 0).unwrap_err();
            let text = e.to_string();
            assert!(text.contains(want), "{text}");
            assert!(text.contains("(header \""), "{text}");
        }
        assert_eq!(show_bytes(b"\x00a\n"), "\\x00a\\n");
    }

    proptest::proptest! {
        /// Arbitrary bytes never panic the reader.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..200), magic in proptest::bool::ANY) {
            let mut b = bytes;
            if magic && b.len() >= 4 {
                b[..4].copy_from_slice(&MAGIC);
            }
            let mut rd = &b[..];
            for _ in 0..4 {
                match read_message::<Reply>(&mut rd, "reply", 1 << 16) {
                    Ok(Some(_)) => {}
                    Ok(None) | Err(_) => break,
                }
            }
        }
    }
}
