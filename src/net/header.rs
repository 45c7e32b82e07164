//! The header in front of every view sample on `fovea/<camera>/view/<name>`: 96 bytes,
//! little-endian, versioned, then the pixels. Written out byte for byte in the README
//! ("Publishing over Zenoh") so that a client in any language decodes it without fovea.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `FOVV` |
//! | 4 | 2 | version (u16) = 1 |
//! | 6 | 2 | header length in bytes (u16), where the pixels start; ≥ 96 |
//! | 8 | 8 | sequence: the source frame's number (u64) |
//! | 16 | 8 | capture timestamp, ns (u64), on the clock of offset 24 |
//! | 24 | 1 | clock: 0 unknown, 1 this host's CLOCK_MONOTONIC, 2 the recording's, 3 synthetic |
//! | 25 | 3 | zero |
//! | 28 | 4 | pixel format, a V4L2 fourcc: `GREY` (1 byte a pixel) or `RGB3` (R, G, B) |
//! | 32 | 8 | arrival, ns since the Unix epoch (u64) |
//! | 40 | 8 | published by the pipeline, ns since the Unix epoch (u64) |
//! | 48 | 8 | sent by the network sink, ns since the Unix epoch (u64) |
//! | 56 | 4 | width, pixels (u32) |
//! | 60 | 4 | height, pixels (u32) |
//! | 64 | 4 | stride, bytes a row (u32) |
//! | 68 | 4 | flags (u32), 0 |
//! | 72 | 8 | the view's parameters' hash (u64, see [`fnv1a64`]) |
//! | 80 | 8 | the calibration's hash (u64) |
//! | 88 | 8 | pixel bytes that follow (u64) = stride × height |
//!
//! Versioning: a change that only adds fields appends them and raises the header length,
//! keeping version 1, so a version-1 reader skips to the header length and reads the
//! pixels; any other change is a new version, which a version-1 reader refuses.

use crate::remap::PixelKind;

/// The first four bytes.
pub const MAGIC: [u8; 4] = *b"FOVV";
/// The layout this module writes and reads.
pub const VERSION: u16 = 1;
/// The length of a version-1 header, bytes.
pub const HEADER_LEN: usize = 96;

/// Which clock the capture timestamp is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// Not known.
    Unknown = 0,
    /// The daemon host's CLOCK_MONOTONIC (a V4L2 camera, a live simulation).
    Monotonic = 1,
    /// The clock of the recording being replayed (shifted forward at each loop).
    Recording = 2,
    /// A synthetic clock (test patterns, a simulated scene's own time).
    Synthetic = 3,
}

impl Clock {
    fn from_u8(v: u8) -> Clock {
        match v {
            1 => Clock::Monotonic,
            2 => Clock::Recording,
            3 => Clock::Synthetic,
            _ => Clock::Unknown,
        }
    }
}

/// The fourcc of a pixel layout.
pub fn fourcc(kind: PixelKind) -> [u8; 4] {
    match kind {
        PixelKind::Gray8 => *b"GREY",
        PixelKind::Rgb8 => *b"RGB3",
    }
}

/// The fourcc as text (`GREY`, `RGB3`).
pub fn fourcc_str(kind: PixelKind) -> &'static str {
    match kind {
        PixelKind::Gray8 => "GREY",
        PixelKind::Rgb8 => "RGB3",
    }
}

/// One view sample's header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewHeader {
    /// The source frame's sequence number.
    pub sequence: u64,
    /// The capture timestamp, ns, on [`ViewHeader::clock`].
    pub timestamp_ns: u64,
    /// The timestamp's clock.
    pub clock: Clock,
    /// Pixel layout.
    pub kind: PixelKind,
    /// When the frame arrived, ns since the Unix epoch.
    pub arrival_unix_ns: u64,
    /// When the pipeline published the view, ns since the Unix epoch.
    pub published_unix_ns: u64,
    /// When the network sink sent it, ns since the Unix epoch.
    pub sent_unix_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes a row.
    pub stride: u32,
    /// The view's parameters' hash ([`fnv1a64`] of their JSON, as in the `info` reply).
    pub view_hash: u64,
    /// The calibration's hash ([`fnv1a64`] of its RON text, as in the `info` reply).
    pub calibration_hash: u64,
}

/// Why bytes are not a view sample this module can read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    /// Fewer bytes than a header (or than the header length says).
    #[error("view sample: {len} bytes, shorter than its {need}-byte header")]
    TooShort {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// Not a fovea view sample.
    #[error("view sample: magic {found:02x?}, expected \"FOVV\"")]
    Magic {
        /// The first four bytes.
        found: [u8; 4],
    },
    /// Another layout.
    #[error("view sample: header version {found}; this reader knows version {VERSION}")]
    Version {
        /// The version written.
        found: u16,
    },
    /// A header length below version 1's.
    #[error("view sample: header length {found}, below version 1's {HEADER_LEN}")]
    HeaderLen {
        /// The length written.
        found: u16,
    },
    /// A pixel format this reader does not know.
    #[error("view sample: pixel format {found:?}, expected \"GREY\" or \"RGB3\"")]
    Format {
        /// The fourcc, as text where it is.
        found: String,
    },
    /// The size fields disagree with each other or with the bytes that follow.
    #[error(
        "view sample: {width}×{height} at stride {stride} needs {need} pixel bytes; the \
         header says {said} and {found} follow"
    )]
    Pixels {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Stride.
        stride: u32,
        /// Bytes the size needs.
        need: u64,
        /// Bytes the header says.
        said: u64,
        /// Bytes after the header.
        found: usize,
    },
}

/// FNV-1a, 64 bits: the hash of view parameters and calibrations in headers and `info`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn put(out: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(dst) = out.get_mut(at..at + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    let mut a = [0u8; 2];
    if let Some(s) = b.get(at..at + 2) {
        a.copy_from_slice(s);
    }
    u16::from_le_bytes(a)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    if let Some(s) = b.get(at..at + 4) {
        a.copy_from_slice(s);
    }
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    if let Some(s) = b.get(at..at + 8) {
        a.copy_from_slice(s);
    }
    u64::from_le_bytes(a)
}

impl ViewHeader {
    /// Pixel bytes that follow the header (stride × height).
    pub fn data_len(&self) -> u64 {
        u64::from(self.stride) * u64::from(self.height)
    }

    /// Write the header into the first [`HEADER_LEN`] bytes of `out` (shorter: nothing
    /// past its end is written; callers size it with [`HEADER_LEN`]).
    pub fn write(&self, out: &mut [u8]) {
        put(out, 0, &MAGIC);
        put(out, 4, &VERSION.to_le_bytes());
        put(out, 6, &(HEADER_LEN as u16).to_le_bytes());
        put(out, 8, &self.sequence.to_le_bytes());
        put(out, 16, &self.timestamp_ns.to_le_bytes());
        put(out, 24, &[self.clock as u8, 0, 0, 0]);
        put(out, 28, &fourcc(self.kind));
        put(out, 32, &self.arrival_unix_ns.to_le_bytes());
        put(out, 40, &self.published_unix_ns.to_le_bytes());
        put(out, 48, &self.sent_unix_ns.to_le_bytes());
        put(out, 56, &self.width.to_le_bytes());
        put(out, 60, &self.height.to_le_bytes());
        put(out, 64, &self.stride.to_le_bytes());
        put(out, 68, &0u32.to_le_bytes());
        put(out, 72, &self.view_hash.to_le_bytes());
        put(out, 80, &self.calibration_hash.to_le_bytes());
        put(out, 88, &self.data_len().to_le_bytes());
    }

    /// The header as bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        self.write(&mut b);
        b
    }

    /// Read a sample: its header and its pixels (exactly stride × height bytes). A longer
    /// header of version 1 (fields added later) is skipped to its length.
    pub fn read(sample: &[u8]) -> Result<(ViewHeader, &[u8]), HeaderError> {
        if sample.len() < 8 {
            return Err(HeaderError::TooShort {
                len: sample.len(),
                need: HEADER_LEN,
            });
        }
        let mut magic = [0u8; 4];
        magic.copy_from_slice(&sample[..4]);
        if magic != MAGIC {
            return Err(HeaderError::Magic { found: magic });
        }
        let version = u16_at(sample, 4);
        if version != VERSION {
            return Err(HeaderError::Version { found: version });
        }
        let len = u16_at(sample, 6);
        if usize::from(len) < HEADER_LEN {
            return Err(HeaderError::HeaderLen { found: len });
        }
        let Some(data) = sample.get(usize::from(len)..) else {
            return Err(HeaderError::TooShort {
                len: sample.len(),
                need: usize::from(len),
            });
        };
        let kind = match sample.get(28..32) {
            Some(b"GREY") => PixelKind::Gray8,
            Some(b"RGB3") => PixelKind::Rgb8,
            other => {
                return Err(HeaderError::Format {
                    found: String::from_utf8_lossy(other.unwrap_or_default()).into_owned(),
                })
            }
        };
        let header = ViewHeader {
            sequence: u64_at(sample, 8),
            timestamp_ns: u64_at(sample, 16),
            clock: Clock::from_u8(sample.get(24).copied().unwrap_or(0)),
            kind,
            arrival_unix_ns: u64_at(sample, 32),
            published_unix_ns: u64_at(sample, 40),
            sent_unix_ns: u64_at(sample, 48),
            width: u32_at(sample, 56),
            height: u32_at(sample, 60),
            stride: u32_at(sample, 64),
            view_hash: u64_at(sample, 72),
            calibration_hash: u64_at(sample, 80),
        };
        let said = u64_at(sample, 88);
        let need = header.data_len();
        let row = u64::from(header.width) * kind.channels() as u64;
        if said != need || data.len() as u64 != need || u64::from(header.stride) < row {
            return Err(HeaderError::Pixels {
                width: header.width,
                height: header.height,
                stride: header.stride,
                need,
                said,
                found: data.len(),
            });
        }
        Ok((header, data))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> ViewHeader {
        ViewHeader {
            sequence: 7,
            timestamp_ns: 1_000_000_123,
            clock: Clock::Recording,
            kind: PixelKind::Rgb8,
            arrival_unix_ns: 1_765_000_000_000_000_001,
            published_unix_ns: 1_765_000_000_000_000_002,
            sent_unix_ns: 1_765_000_000_000_000_003,
            width: 3,
            height: 2,
            stride: 9,
            view_hash: 0x0102_0304_0506_0708,
            calibration_hash: u64::MAX - 1,
        }
    }

    #[test]
    fn a_header_reads_back_as_written_at_the_documented_offsets() {
        let h = header();
        let mut sample = h.to_bytes().to_vec();
        let pixels: Vec<u8> = (0..18).collect();
        sample.extend_from_slice(&pixels);
        let (back, data) = ViewHeader::read(&sample).unwrap();
        assert_eq!(back, h);
        assert_eq!(data, &pixels[..]);
        // The README's table, spot-checked on the bytes themselves.
        assert_eq!(&sample[0..4], b"FOVV");
        assert_eq!(sample[4..6], [1, 0]);
        assert_eq!(sample[6..8], [96, 0]);
        assert_eq!(sample[8], 7);
        assert_eq!(sample[24], 2);
        assert_eq!(&sample[28..32], b"RGB3");
        assert_eq!(sample[56..60], [3, 0, 0, 0]);
        assert_eq!(sample[64..68], [9, 0, 0, 0]);
        assert_eq!(sample[72], 8, "little-endian");
        assert_eq!(sample[88..96], 18u64.to_le_bytes());
    }

    #[test]
    fn a_longer_version_1_header_is_skipped_and_other_versions_are_refused() {
        let h = header();
        let mut longer = h.to_bytes().to_vec();
        longer[6..8].copy_from_slice(&104u16.to_le_bytes());
        longer.extend_from_slice(&[0xee; 8]); // a field added later
        longer.extend_from_slice(&[5u8; 18]);
        let (back, data) = ViewHeader::read(&longer).unwrap();
        assert_eq!(back, h);
        assert_eq!(data, &[5u8; 18][..]);

        let mut v2 = longer.clone();
        v2[4..6].copy_from_slice(&2u16.to_le_bytes());
        assert_eq!(
            ViewHeader::read(&v2).unwrap_err(),
            HeaderError::Version { found: 2 }
        );
        let mut bad = longer.clone();
        bad[0] = b'X';
        assert!(matches!(
            ViewHeader::read(&bad),
            Err(HeaderError::Magic { .. })
        ));
        let mut short_len = longer.clone();
        short_len[6..8].copy_from_slice(&64u16.to_le_bytes());
        assert_eq!(
            ViewHeader::read(&short_len).unwrap_err(),
            HeaderError::HeaderLen { found: 64 }
        );
        let mut fmt = longer.clone();
        fmt[28..32].copy_from_slice(b"YUYV");
        assert!(ViewHeader::read(&fmt)
            .unwrap_err()
            .to_string()
            .contains("YUYV"));
    }

    #[test]
    fn truncated_or_inconsistent_samples_are_errors_not_panics() {
        let h = header();
        let mut sample = h.to_bytes().to_vec();
        sample.extend_from_slice(&[0u8; 18]);
        for n in 0..sample.len() {
            assert!(ViewHeader::read(&sample[..n]).is_err(), "{n} bytes");
        }
        let mut narrow = sample.clone();
        narrow[64..68].copy_from_slice(&4u32.to_le_bytes()); // stride < 3 × 3
        assert!(matches!(
            ViewHeader::read(&narrow),
            Err(HeaderError::Pixels { .. })
        ));
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
