//! Frames as they come off a camera or out of a recording: [`Frame`], its [`FrameFormat`]
//! and [`FourCc`], the [`FramePool`] whose buffers frames live in, and the decoders to
//! Gray8 / Rgb8 ([`decode`]).
//!
//! This module does no I/O and starts no threads. What the decoders produce is a
//! [`PixelKind`], the remap module's type (re-exported here): `frame` depends on `remap`
//! (the maths layer, which depends on nothing), never the other way round, so that there is
//! one pixel-kind type for the decoders and the kernels. A frame's bytes are exactly what the
//! driver delivered (or what was recorded): decoding is the processing thread's job, never
//! the capture thread's.
//!
//! # Conventions
//! - `timestamp_ns`: the driver's timestamp, `CLOCK_MONOTONIC`, nanoseconds.
//! - `arrival_unix_ns`: wall-clock (UTC) time at which fovea dequeued the frame, ns since
//!   the Unix epoch; what recordings use as MCAP `log_time`.
//! - `stride`: bytes from the start of one row to the next (V4L2 `bytesperline`, Foxglove
//!   `step`); 0 for compressed formats.

pub mod decode;
pub mod encode;
mod pool;
mod stream;

pub use crate::remap::PixelKind;
pub use decode::{decode_into, DecodeError, Decoder};
pub use pool::{FramePool, PooledBuf};
pub use stream::{FrameInterval, SourceStats, StreamInfo};

use serde::{Deserialize, Serialize};
use std::fmt;

/// A V4L2 four-character code (`V4L2_PIX_FMT_*`), stored as its four ASCII bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// Packed YUV 4:2:2, `Y0 U Y1 V`.
    pub const YUYV: FourCc = FourCc(*b"YUYV");
    /// Packed YUV 4:2:2, `U Y0 V Y1`.
    pub const UYVY: FourCc = FourCc(*b"UYVY");
    /// 8-bit greyscale.
    pub const GREY: FourCc = FourCc(*b"GREY");
    /// 16-bit greyscale, little-endian.
    pub const Y16: FourCc = FourCc(*b"Y16 ");
    /// Y plane then interleaved U/V plane at half resolution (4:2:0).
    pub const NV12: FourCc = FourCc(*b"NV12");
    /// Packed 8-bit R, G, B.
    pub const RGB24: FourCc = FourCc(*b"RGB3");
    /// Packed 8-bit B, G, R.
    pub const BGR24: FourCc = FourCc(*b"BGR3");
    /// Motion JPEG: each frame one JPEG image (Huffman tables possibly omitted).
    pub const MJPEG: FourCc = FourCc(*b"MJPG");

    /// From the little-endian `u32` V4L2 uses.
    pub fn from_u32(code: u32) -> FourCc {
        FourCc(code.to_le_bytes())
    }

    /// The little-endian `u32` V4L2 uses.
    pub fn to_u32(self) -> u32 {
        u32::from_le_bytes(self.0)
    }

    /// Parse "YUYV", "MJPG", "Y16" (padded with spaces to four characters).
    pub fn parse(s: &str) -> Option<FourCc> {
        let b = s.trim_end_matches(' ').as_bytes();
        if b.is_empty() || b.len() > 4 || !b.iter().all(|c| c.is_ascii_graphic()) {
            return None;
        }
        let mut code = [b' '; 4];
        code[..b.len()].copy_from_slice(b);
        Some(FourCc(code))
    }

    /// The pixel format this code names, if fovea decodes it.
    pub fn pixel_format(self) -> Option<PixelFormat> {
        PixelFormat::ALL
            .iter()
            .copied()
            .find(|p| p.fourcc() == self)
    }
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for &c in &self.0 {
            let c = if c.is_ascii_graphic() || c == b' ' {
                c as char
            } else {
                '?'
            };
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FourCc({self})")
    }
}

impl Serialize for FourCc {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.to_string().trim_end())
    }
}

impl<'de> Deserialize<'de> for FourCc {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        FourCc::parse(&s).ok_or_else(|| serde::de::Error::custom(format!("'{s}' is not a FourCC")))
    }
}

/// The pixel formats fovea decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// `YUYV`: packed 4:2:2.
    Yuyv,
    /// `UYVY`: packed 4:2:2.
    Uyvy,
    /// `GREY`: 8-bit luma.
    Grey,
    /// `Y16 `: 16-bit little-endian luma.
    Y16,
    /// `NV12`: 4:2:0 semi-planar.
    Nv12,
    /// `RGB3`: packed RGB.
    Rgb24,
    /// `BGR3`: packed BGR.
    Bgr24,
    /// `MJPG`: one JPEG per frame.
    Mjpeg,
}

impl PixelFormat {
    /// Every format, in the order `fovea` prefers when it may choose (cheapest decode first
    /// among the common camera formats).
    pub const ALL: [PixelFormat; 8] = [
        PixelFormat::Yuyv,
        PixelFormat::Uyvy,
        PixelFormat::Grey,
        PixelFormat::Y16,
        PixelFormat::Nv12,
        PixelFormat::Rgb24,
        PixelFormat::Bgr24,
        PixelFormat::Mjpeg,
    ];

    /// Its V4L2 code.
    pub fn fourcc(self) -> FourCc {
        match self {
            PixelFormat::Yuyv => FourCc::YUYV,
            PixelFormat::Uyvy => FourCc::UYVY,
            PixelFormat::Grey => FourCc::GREY,
            PixelFormat::Y16 => FourCc::Y16,
            PixelFormat::Nv12 => FourCc::NV12,
            PixelFormat::Rgb24 => FourCc::RGB24,
            PixelFormat::Bgr24 => FourCc::BGR24,
            PixelFormat::Mjpeg => FourCc::MJPEG,
        }
    }

    /// Bytes per pixel of the first (or only) plane; `None` for MJPEG.
    pub fn bytes_per_pixel(self) -> Option<u32> {
        match self {
            PixelFormat::Yuyv | PixelFormat::Uyvy | PixelFormat::Y16 => Some(2),
            PixelFormat::Grey | PixelFormat::Nv12 => Some(1),
            PixelFormat::Rgb24 | PixelFormat::Bgr24 => Some(3),
            PixelFormat::Mjpeg => None,
        }
    }

    /// Whether the format is compressed (variable size per frame).
    pub fn is_compressed(self) -> bool {
        self == PixelFormat::Mjpeg
    }

    /// The smallest stride a `width`-pixel row can have.
    pub fn min_stride(self, width: u32) -> Option<u32> {
        width.checked_mul(self.bytes_per_pixel()?)
    }

    /// Bytes in a whole frame of `height` rows at `stride`; `None` for MJPEG or overflow.
    pub fn frame_len(self, stride: u32, height: u32) -> Option<usize> {
        let rows = match self {
            // Y plane, then a U/V plane of ceil(height / 2) rows at the same stride.
            PixelFormat::Nv12 => height.checked_add(height.div_ceil(2))?,
            PixelFormat::Mjpeg => return None,
            _ => height,
        };
        (stride as usize).checked_mul(rows as usize)
    }

    /// The Foxglove `RawImage.encoding` of this format; `None` for MJPEG (which is a
    /// `CompressedImage` of format "jpeg").
    pub fn foxglove_encoding(self) -> Option<&'static str> {
        Some(match self {
            PixelFormat::Yuyv => "yuyv",
            PixelFormat::Uyvy => "uyvy",
            PixelFormat::Grey => "mono8",
            PixelFormat::Y16 => "mono16",
            PixelFormat::Nv12 => "nv12",
            PixelFormat::Rgb24 => "rgb8",
            PixelFormat::Bgr24 => "bgr8",
            PixelFormat::Mjpeg => return None,
        })
    }

    /// The format a Foxglove `RawImage.encoding` names (for reading recordings fovea did not
    /// write).
    pub fn from_foxglove_encoding(encoding: &str) -> Option<PixelFormat> {
        Some(match encoding {
            "yuyv" | "yuv422_yuy2" => PixelFormat::Yuyv,
            "uyvy" | "yuv422" => PixelFormat::Uyvy,
            "mono8" | "8UC1" => PixelFormat::Grey,
            "mono16" | "16UC1" => PixelFormat::Y16,
            "nv12" => PixelFormat::Nv12,
            "rgb8" | "8UC3" => PixelFormat::Rgb24,
            "bgr8" => PixelFormat::Bgr24,
            _ => return None,
        })
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.fourcc())
    }
}

/// The layout of every frame of a stream: what the driver chose, not what was asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameFormat {
    /// Pixel format code.
    pub fourcc: FourCc,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row (`bytesperline`); 0 for compressed formats.
    pub stride: u32,
}

impl FrameFormat {
    /// A tightly packed format (stride = width × bytes per pixel; 0 for MJPEG).
    pub fn packed(fourcc: FourCc, width: u32, height: u32) -> FrameFormat {
        let stride = fourcc
            .pixel_format()
            .and_then(|p| p.min_stride(width))
            .unwrap_or(0);
        FrameFormat {
            fourcc,
            width,
            height,
            stride,
        }
    }

    /// Bytes in one uncompressed frame; `None` for compressed or unknown formats.
    pub fn frame_len(&self) -> Option<usize> {
        self.fourcc
            .pixel_format()?
            .frame_len(self.stride, self.height)
    }
}

impl fmt::Display for FrameFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}x{}",
            self.fourcc.to_string().trim_end(),
            self.width,
            self.height
        )?;
        if self.stride != 0 {
            write!(f, " stride {}", self.stride)?;
        }
        Ok(())
    }
}

/// One frame, exactly as the driver delivered it (or as it was recorded).
///
/// Its bytes live in a [`PooledBuf`] that goes back to its [`FramePool`] when the frame is
/// dropped, so steady-state capture allocates nothing. A frame is immutable once made; share
/// it across threads in an `Arc`.
#[derive(Debug)]
pub struct Frame {
    /// Driver sequence number, extended to 64 bits across `u32` wrap-around. Gaps are
    /// dropped frames.
    pub sequence: u64,
    /// Driver timestamp, `CLOCK_MONOTONIC`, ns.
    pub timestamp_ns: u64,
    /// Wall-clock time fovea dequeued it, ns since the Unix epoch.
    pub arrival_unix_ns: u64,
    /// Layout of the bytes.
    pub format: FrameFormat,
    /// The bytes (for MJPEG: one JPEG image, `bytesused` long).
    pub data: PooledBuf,
}

impl Frame {
    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        self.data.as_slice()
    }
}

/// Current `CLOCK_MONOTONIC`, ns (the clock V4L2 timestamps use).
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid pointer we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Current wall-clock time, ns since the Unix epoch (0 if the clock is before 1970).
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// Extends 32-bit driver sequence numbers to 64 bits and counts the frames missing from
/// the sequence. One piece of code for the V4L2 source and the recording reader.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    last: Option<u64>,
    dropped: u64,
}

impl SequenceTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> SequenceTracker {
        SequenceTracker::default()
    }

    /// Feed the next 32-bit sequence number; returns it extended to 64 bits and the number
    /// of frames missing just before it (0 when contiguous). A number that goes backwards by
    /// more than half the range is a wrap; one that goes backwards by less (a restarted
    /// stream) starts counting afresh without inventing drops.
    pub fn observe(&mut self, seq32: u32) -> (u64, u64) {
        let Some(last) = self.last else {
            self.last = Some(u64::from(seq32));
            return (u64::from(seq32), 0);
        };
        let high = last & !0xFFFF_FFFF;
        let last32 = last as u32;
        let mut full = high | u64::from(seq32);
        if seq32 < last32 && last32 - seq32 > u32::MAX / 2 {
            full = full.wrapping_add(1 << 32);
        }
        let gap = if full > last {
            full - last - 1
        } else {
            // Restarted or repeated: no drops to count.
            0
        };
        self.dropped += gap;
        self.last = Some(full);
        (full, gap)
    }

    /// Extend a full 64-bit sequence (a source that already counts in 64 bits).
    pub fn observe_u64(&mut self, seq: u64) -> u64 {
        let gap = match self.last {
            Some(last) if seq > last => seq - last - 1,
            _ => 0,
        };
        self.dropped += gap;
        self.last = Some(seq);
        gap
    }

    /// Frames missing so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourcc_round_trips() {
        assert_eq!(FourCc::parse("Y16"), Some(FourCc::Y16));
        assert_eq!(FourCc::parse("Y16 "), Some(FourCc::Y16));
        assert_eq!(FourCc::parse("MJPG"), Some(FourCc::MJPEG));
        assert_eq!(FourCc::parse(""), None);
        assert_eq!(FourCc::parse("TOOLONG"), None);
        assert_eq!(FourCc::from_u32(FourCc::YUYV.to_u32()), FourCc::YUYV);
        // V4L2_PIX_FMT_YUYV = v4l2_fourcc('Y','U','Y','V') = 0x56595559
        assert_eq!(FourCc::YUYV.to_u32(), 0x5659_5559);
        assert_eq!(FourCc(*b"\0abc").to_string(), "?abc");
        for p in PixelFormat::ALL {
            assert_eq!(p.fourcc().pixel_format(), Some(p));
            if let Some(enc) = p.foxglove_encoding() {
                assert_eq!(PixelFormat::from_foxglove_encoding(enc), Some(p));
            }
        }
    }

    #[test]
    fn frame_lengths() {
        let f = FrameFormat::packed(FourCc::NV12, 5, 3);
        assert_eq!(f.stride, 5);
        assert_eq!(f.frame_len(), Some(5 * 5));
        assert_eq!(FrameFormat::packed(FourCc::MJPEG, 5, 3).frame_len(), None);
        assert_eq!(
            FrameFormat::packed(FourCc::YUYV, 4, 2).frame_len(),
            Some(16)
        );
    }

    #[test]
    fn sequence_gaps_and_wrap() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(10), (10, 0));
        assert_eq!(t.observe(11), (11, 0));
        assert_eq!(t.observe(14), (14, 2));
        assert_eq!(t.dropped(), 2);
        let mut t = SequenceTracker::new();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), (u64::from(u32::MAX), 0));
        assert_eq!(t.observe(1), ((1u64 << 32) + 1, 1));
        assert_eq!(t.dropped(), 1);
        // A restart (backwards by a little) is not a drop.
        let mut t = SequenceTracker::new();
        t.observe(100);
        assert_eq!(t.observe(0).1, 0);
        assert_eq!(t.dropped(), 0);
    }
}
