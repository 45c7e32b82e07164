//! Decoders from every camera format fovea reads to Gray8 or Rgb8, writing into a buffer the
//! caller owns.
//!
//! YUV → RGB uses ITU-R BT.601 limited range ("video" levels, Y 16…235) in the same 20-bit
//! fixed point as OpenCV's `cvtColor(…, COLOR_YUV2RGB_YUYV / _UYVY / _NV12)`, so results
//! match OpenCV's bit for bit; YUV → Gray is the Y channel, as in OpenCV. RGB → Gray is
//! OpenCV's `0.299 R + 0.587 G + 0.114 B` in 14-bit fixed point. Y16 → 8 bit keeps the high
//! byte. MJPEG frames may omit their Huffman tables (most UVC cameras do): the decoder then
//! uses the standard tables, as the MJPEG convention says.
//!
//! A short, corrupt or inconsistent frame is a [`DecodeError`]; no input panics.
//!
//! # Limits
//! A decoded image is at most [`MAX_SIDE`] pixels wide or high and [`MAX_PIXELS`] pixels
//! in all (an Rgb8 image of that size is 192 MiB). [`output_len`] checks a format against
//! them before the caller allocates the output, and every decode checks again before it
//! writes; an MJPEG frame's own header size is read and compared with the stream's before
//! the JPEG decoder allocates anything, so a frame that claims 65535×65535 costs nothing.

use super::{FourCc, FrameFormat, PixelFormat};
use crate::remap::PixelKind;
use std::panic::{catch_unwind, AssertUnwindSafe};
use thiserror::Error;
use zune_jpeg::zune_core::bytestream::ZCursor;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Largest width or height of a decoded image, pixels.
pub const MAX_SIDE: u32 = 16_384;
/// Largest pixel count of a decoded image: 2²⁶ (67 Mpx, 192 MiB as Rgb8).
pub const MAX_PIXELS: u64 = 1 << 26;

/// Bytes the decoded `kind` image of a `format` frame needs, after checking the format's
/// size against [`MAX_SIDE`] and [`MAX_PIXELS`]: call it before allocating the output.
pub fn output_len(format: &FrameFormat, kind: PixelKind) -> Result<usize, DecodeError> {
    let (w, h) = (format.width, format.height);
    if w == 0 || h == 0 {
        return Err(DecodeError::BadFormat {
            format: *format,
            reason: "zero width or height",
        });
    }
    if w > MAX_SIDE || h > MAX_SIDE || u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(DecodeError::TooLarge {
            width: w,
            height: h,
            max_side: MAX_SIDE,
            max_pixels: MAX_PIXELS,
        });
    }
    Ok(kind.len(w, h))
}

/// Why a frame could not be decoded. The frame is at fault (or the format the caller said
/// it had): count it and skip it.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DecodeError {
    /// fovea has no decoder for this pixel format.
    #[error("no decoder for pixel format {fourcc}")]
    Unsupported {
        /// The format's code.
        fourcc: FourCc,
    },
    /// The stream's format is impossible for its pixel format (zero or odd size, stride
    /// shorter than a row).
    #[error("invalid {format}: {reason}")]
    BadFormat {
        /// The format.
        format: FrameFormat,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The image would be larger than the decoders' limits ([`MAX_SIDE`], [`MAX_PIXELS`]).
    #[error(
        "a {width}x{height} image is over the decoding limit (sides ≤ {max_side}, at most \
         {max_pixels} pixels): not decoded"
    )]
    TooLarge {
        /// Width the frame claims.
        width: u32,
        /// Height the frame claims.
        height: u32,
        /// [`MAX_SIDE`].
        max_side: u32,
        /// [`MAX_PIXELS`].
        max_pixels: u64,
    },
    /// The frame holds fewer bytes than its format needs.
    #[error("short {fourcc} frame: {got} bytes, {expected} needed")]
    Short {
        /// Pixel format.
        fourcc: FourCc,
        /// Bytes needed.
        expected: usize,
        /// Bytes present.
        got: usize,
    },
    /// The caller's output buffer is too small.
    #[error("output buffer too small: {got} bytes, {expected} needed")]
    OutputTooSmall {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The JPEG data is corrupt or truncated.
    #[error("corrupt MJPEG frame: {reason}")]
    Jpeg {
        /// The JPEG decoder's message.
        reason: String,
    },
    /// The JPEG's header gives a different size than the stream's.
    #[error("MJPEG frame is {got_width}x{got_height}, the stream is {width}x{height}")]
    JpegSize {
        /// Stream width.
        width: u32,
        /// Stream height.
        height: u32,
        /// Decoded width.
        got_width: usize,
        /// Decoded height.
        got_height: usize,
    },
}

/// Reusable decoder: holds the scratch buffer MJPEG frames without Huffman tables are
/// completed in, so a processing thread that keeps one per stream allocates nothing per
/// frame for raw formats, and for MJPEG nothing beyond what the JPEG decoder itself needs.
#[derive(Debug, Default)]
pub struct Decoder {
    jpeg_scratch: Vec<u8>,
}

impl Decoder {
    /// A decoder.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Decode one frame of `format` from `src` into `dst` (`out.len(width, height)` bytes at
    /// least; only that prefix is written).
    pub fn decode_into(
        &mut self,
        format: &FrameFormat,
        src: &[u8],
        out: PixelKind,
        dst: &mut [u8],
    ) -> Result<(), DecodeError> {
        decode_with(format, src, out, dst, &mut self.jpeg_scratch)
    }
}

/// Decode one frame of `format` from `src` into `dst`; see [`Decoder::decode_into`] (which
/// reuses its scratch space across frames).
pub fn decode_into(
    format: &FrameFormat,
    src: &[u8],
    out: PixelKind,
    dst: &mut [u8],
) -> Result<(), DecodeError> {
    Decoder::new().decode_into(format, src, out, dst)
}

/// The frame's bytes as `out` pixels, unconverted, when they already are `out` pixels in
/// tightly packed rows: GREY or NV12's luma plane as Gray8, RGB24 as Rgb8, with no row
/// padding. That is exactly what [`decode_into`] would copy, so a caller may render from
/// the frame's own buffer instead (the pipeline does: no copy per frame). `None` when the
/// frame must be decoded, or is too short for its format (decoding then says why).
pub fn as_packed<'a>(format: &FrameFormat, src: &'a [u8], out: PixelKind) -> Option<&'a [u8]> {
    let pixel = format.fourcc.pixel_format()?;
    let same = matches!(
        (pixel, out),
        (PixelFormat::Grey | PixelFormat::Nv12, PixelKind::Gray8)
            | (PixelFormat::Rgb24, PixelKind::Rgb8)
    );
    let row = (format.width as usize).checked_mul(out.channels())?;
    if !same || format.stride as usize != row {
        return None;
    }
    src.get(..row.checked_mul(format.height as usize)?)
}

fn decode_with(
    format: &FrameFormat,
    src: &[u8],
    out: PixelKind,
    dst: &mut [u8],
    jpeg_scratch: &mut Vec<u8>,
) -> Result<(), DecodeError> {
    let pixel = format
        .fourcc
        .pixel_format()
        .ok_or(DecodeError::Unsupported {
            fourcc: format.fourcc,
        })?;
    let bad = |reason| DecodeError::BadFormat {
        format: *format,
        reason,
    };
    let (w, h) = (format.width as usize, format.height as usize);
    let need_out = output_len(format, out)?;
    if dst.len() < need_out {
        return Err(DecodeError::OutputTooSmall {
            expected: need_out,
            got: dst.len(),
        });
    }
    let dst = &mut dst[..need_out];
    if pixel == PixelFormat::Mjpeg {
        return decode_jpeg(format, src, out, dst, jpeg_scratch);
    }
    let row_bytes = pixel
        .min_stride(format.width)
        .ok_or(bad("size overflows"))? as usize;
    let stride = format.stride as usize;
    if stride < row_bytes {
        return Err(bad("stride shorter than a row"));
    }
    if matches!(
        pixel,
        PixelFormat::Yuyv | PixelFormat::Uyvy | PixelFormat::Nv12
    ) && w % 2 != 0
    {
        return Err(bad("chroma-subsampled format with odd width"));
    }
    if pixel == PixelFormat::Nv12 && h % 2 != 0 {
        return Err(bad("NV12 with odd height"));
    }
    // The last row need not be padded to the stride.
    let plane_need = |rows: usize| {
        stride
            .checked_mul(rows - 1)
            .and_then(|n| n.checked_add(row_bytes))
    };
    let need_src = match pixel {
        PixelFormat::Nv12 => stride
            .checked_mul(h)
            .and_then(|y| y.checked_add(plane_need(h / 2)?)),
        _ => plane_need(h),
    }
    .ok_or(bad("size overflows"))?;
    if src.len() < need_src {
        return Err(DecodeError::Short {
            fourcc: format.fourcc,
            expected: need_src,
            got: src.len(),
        });
    }
    let row = |y: usize| &src[y * stride..y * stride + row_bytes];
    let out_w = w * out.channels();
    for (y, dst_row) in dst.chunks_exact_mut(out_w).enumerate() {
        let s = row(y);
        match (pixel, out) {
            (PixelFormat::Yuyv, PixelKind::Gray8) => luma_422(s, 0, dst_row),
            (PixelFormat::Uyvy, PixelKind::Gray8) => luma_422(s, 1, dst_row),
            (PixelFormat::Yuyv, PixelKind::Rgb8) => rgb_422(s, [0, 1, 2, 3], dst_row),
            (PixelFormat::Uyvy, PixelKind::Rgb8) => rgb_422(s, [1, 0, 3, 2], dst_row),
            (PixelFormat::Grey | PixelFormat::Nv12, PixelKind::Gray8) => dst_row.copy_from_slice(s),
            (PixelFormat::Grey, PixelKind::Rgb8) => {
                for (d, &g) in dst_row.chunks_exact_mut(3).zip(s) {
                    d.fill(g);
                }
            }
            (PixelFormat::Y16, PixelKind::Gray8) => {
                for (d, p) in dst_row.iter_mut().zip(s.chunks_exact(2)) {
                    *d = p[1];
                }
            }
            (PixelFormat::Y16, PixelKind::Rgb8) => {
                for (d, p) in dst_row.chunks_exact_mut(3).zip(s.chunks_exact(2)) {
                    d.fill(p[1]);
                }
            }
            (PixelFormat::Nv12, PixelKind::Rgb8) => {
                let uv_start = stride * h + (y / 2) * stride;
                let uv = &src[uv_start..uv_start + row_bytes];
                for ((d, ys), c) in dst_row
                    .chunks_exact_mut(6)
                    .zip(s.chunks_exact(2))
                    .zip(uv.chunks_exact(2))
                {
                    yuv_pair(ys[0], ys[1], c[0], c[1], d);
                }
            }
            (PixelFormat::Rgb24, PixelKind::Gray8) => rgb_to_gray(s, [0, 1, 2], dst_row),
            (PixelFormat::Bgr24, PixelKind::Gray8) => rgb_to_gray(s, [2, 1, 0], dst_row),
            (PixelFormat::Rgb24, PixelKind::Rgb8) => dst_row.copy_from_slice(s),
            (PixelFormat::Bgr24, PixelKind::Rgb8) => {
                for (d, p) in dst_row.chunks_exact_mut(3).zip(s.chunks_exact(3)) {
                    d.copy_from_slice(&[p[2], p[1], p[0]]);
                }
            }
            // Decoded by decode_jpeg above; never reached.
            (PixelFormat::Mjpeg, _) => {}
        }
    }
    Ok(())
}

fn luma_422(s: &[u8], y_offset: usize, dst: &mut [u8]) {
    for (d, px) in dst.iter_mut().zip(s.iter().skip(y_offset).step_by(2)) {
        *d = *px;
    }
}

/// `order`: positions of Y0, U, Y1, V in a macropixel.
fn rgb_422(s: &[u8], order: [usize; 4], dst: &mut [u8]) {
    for (d, m) in dst.chunks_exact_mut(6).zip(s.chunks_exact(4)) {
        yuv_pair(m[order[0]], m[order[2]], m[order[1]], m[order[3]], d);
    }
}

// OpenCV's BT.601 limited-range coefficients, 20-bit fixed point (color_yuv.simd.hpp).
const SHIFT: i32 = 20;
const HALF: i32 = 1 << (SHIFT - 1);
const CY: i32 = 1_220_542;
const CUB: i32 = 2_116_026;
const CUG: i32 = -409_993;
const CVG: i32 = -852_492;
const CVR: i32 = 1_673_527;

#[inline]
fn sat(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// Two pixels sharing one U/V pair → six RGB bytes (`d` is exactly 6 long: every caller
/// passes a `chunks_exact_mut(6)` chunk).
#[inline(always)]
fn yuv_pair(y0: u8, y1: u8, u: u8, v: u8, d: &mut [u8]) {
    let (u, v) = (i32::from(u) - 128, i32::from(v) - 128);
    let ruv = HALF + CVR * v;
    let guv = HALF + CVG * v + CUG * u;
    let buv = HALF + CUB * u;
    let a = (i32::from(y0) - 16).max(0) * CY;
    let b = (i32::from(y1) - 16).max(0) * CY;
    if let [r0, g0, b0, r1, g1, b1] = d {
        *r0 = sat((a + ruv) >> SHIFT);
        *g0 = sat((a + guv) >> SHIFT);
        *b0 = sat((a + buv) >> SHIFT);
        *r1 = sat((b + ruv) >> SHIFT);
        *g1 = sat((b + guv) >> SHIFT);
        *b1 = sat((b + buv) >> SHIFT);
    }
}

/// One YUV (limited range) pixel → RGB, exactly as the decoders do it (for tests and
/// encoders).
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let mut d = [0u8; 6];
    yuv_pair(y, y, u, v, &mut d);
    [d[0], d[1], d[2]]
}

/// `order`: positions of R, G, B.
fn rgb_to_gray(s: &[u8], order: [usize; 3], dst: &mut [u8]) {
    for (d, p) in dst.iter_mut().zip(s.chunks_exact(3)) {
        let v = u32::from(p[order[0]]) * 4899
            + u32::from(p[order[1]]) * 9617
            + u32::from(p[order[2]]) * 1868;
        *d = ((v + (1 << 13)) >> 14) as u8;
    }
}

fn decode_jpeg(
    format: &FrameFormat,
    src: &[u8],
    out: PixelKind,
    dst: &mut [u8],
    scratch: &mut Vec<u8>,
) -> Result<(), DecodeError> {
    let jpeg_err = |reason: String| DecodeError::Jpeg { reason };
    // A frame cut short loses its end-of-image marker; trailing zero padding after it is
    // common (buffers are fixed-size), so look past zeros.
    let end = src.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if end < 4 || src[..2] != [0xFF, 0xD8] {
        return Err(jpeg_err("no JPEG start-of-image marker".into()));
    }
    if src[end - 2..end] != [0xFF, 0xD9] {
        return Err(jpeg_err(
            "no end-of-image marker (frame truncated)".to_string(),
        ));
    }
    // The size the frame claims, checked before the JPEG decoder allocates for it.
    let (got_width, got_height) = jpeg_size(&src[..end])
        .ok_or_else(|| jpeg_err("no frame header (SOF) before the scan".into()))?;
    if (got_width, got_height) != (format.width as usize, format.height as usize) {
        return Err(DecodeError::JpegSize {
            width: format.width,
            height: format.height,
            got_width,
            got_height,
        });
    }
    let src = match sos_without_dht(&src[..end]) {
        Some(sos) => {
            scratch.clear();
            scratch.extend_from_slice(&src[..sos]);
            scratch.extend_from_slice(&DEFAULT_DHT);
            scratch.extend_from_slice(&src[sos..end]);
            &scratch[..]
        }
        None => &src[..end],
    };
    let colorspace = match out {
        PixelKind::Gray8 => ColorSpace::Luma,
        PixelKind::Rgb8 => ColorSpace::RGB,
    };
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(colorspace)
        .set_max_width(format.width as usize)
        .set_max_height(format.height as usize)
        .set_strict_mode(true);
    let result = catch_unwind(AssertUnwindSafe(|| {
        let mut decoder = JpegDecoder::new_with_options(ZCursor::new(src), options);
        decoder
            .decode_headers()
            .map_err(|e| jpeg_err(format!("{e:?}")))?;
        let (got_width, got_height) = decoder
            .dimensions()
            .ok_or_else(|| jpeg_err("no dimensions in headers".into()))?;
        if got_width != format.width as usize || got_height != format.height as usize {
            return Err(DecodeError::JpegSize {
                width: format.width,
                height: format.height,
                got_width,
                got_height,
            });
        }
        decoder
            .decode_into(dst)
            .map_err(|e| jpeg_err(format!("{e:?}")))
    }));
    match result {
        Ok(r) => r,
        // A JPEG decoder bug must not take the driver down: the frame is corrupt to us.
        Err(_) => Err(jpeg_err("JPEG decoder panicked on this frame".into())),
    }
}

/// The size in a JPEG's frame header (the first SOFn marker before the scan), `None` if
/// there is none or the headers are malformed.
pub fn jpeg_size(jpeg: &[u8]) -> Option<(usize, usize)> {
    if jpeg.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    jpeg_markers(jpeg)
        .find_map(|(marker, i)| match marker {
            0xDA | 0xD9 => Some(None),
            // SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC): length (2), precision
            // (1), height (2), width (2).
            m @ 0xC0..=0xCF if !matches!(m, 0xC4 | 0xC8 | 0xCC) => Some((|| {
                let h = u16::from_be_bytes([*jpeg.get(i + 5)?, *jpeg.get(i + 6)?]);
                let w = u16::from_be_bytes([*jpeg.get(i + 7)?, *jpeg.get(i + 8)?]);
                Some((usize::from(w), usize::from(h)))
            })()),
            _ => None,
        })
        .flatten()
}

/// The offset of the start-of-scan marker if no DHT segment precedes it (an MJPEG frame
/// relying on the standard tables); `None` if tables are present or the headers are too
/// malformed to tell (the JPEG decoder then reports the problem).
fn sos_without_dht(jpeg: &[u8]) -> Option<usize> {
    jpeg_markers(jpeg)
        .find_map(|(marker, i)| match marker {
            0xC4 => Some(None),
            0xDA => Some(Some(i)),
            _ => None,
        })
        .flatten()
}

/// The header markers of a JPEG after its SOI, as (marker, offset of its 0xFF), up to and
/// including SOS or EOI; ends early where the headers are malformed or cut. The one walk
/// over segment lengths that both header look-ups use.
fn jpeg_markers(jpeg: &[u8]) -> impl Iterator<Item = (u8, usize)> + '_ {
    let mut next = Some(2usize);
    std::iter::from_fn(move || loop {
        let at = next.take()?;
        if *jpeg.get(at)? != 0xFF {
            return None;
        }
        let marker = *jpeg.get(at + 1)?;
        match marker {
            0xFF => {
                // A fill byte.
                next = Some(at + 1);
                continue;
            }
            0xDA | 0xD9 => {}
            0x01 | 0xD0..=0xD7 => next = Some(at + 2),
            _ => {
                let len = u16::from_be_bytes([*jpeg.get(at + 2)?, *jpeg.get(at + 3)?]);
                next = Some(at + 2 + usize::from(len));
            }
        }
        return Some((marker, at));
    })
}

/// The standard Huffman tables of ITU-T T.81 Annex K.3 as one DHT segment: what MJPEG
/// frames without tables are defined to use.
const DEFAULT_DHT: [u8; 420] = {
    const DC_LUMA_BITS: [u8; 16] = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
    const DC_CHROMA_BITS: [u8; 16] = [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
    const DC_VALUES: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
    const AC_LUMA_BITS: [u8; 16] = [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d];
    const AC_LUMA_VALUES: [u8; 162] = [
        0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61,
        0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xa1, 0x08, 0x23, 0x42, 0xb1, 0xc1, 0x15, 0x52,
        0xd1, 0xf0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0a, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x25,
        0x26, 0x27, 0x28, 0x29, 0x2a, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45,
        0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64,
        0x65, 0x66, 0x67, 0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x83,
        0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99,
        0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6,
        0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3,
        0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe1, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8,
        0xe9, 0xea, 0xf1, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
    ];
    const AC_CHROMA_BITS: [u8; 16] = [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77];
    const AC_CHROMA_VALUES: [u8; 162] = [
        0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61,
        0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xa1, 0xb1, 0xc1, 0x09, 0x23, 0x33,
        0x52, 0xf0, 0x15, 0x62, 0x72, 0xd1, 0x0a, 0x16, 0x24, 0x34, 0xe1, 0x25, 0xf1, 0x17, 0x18,
        0x19, 0x1a, 0x26, 0x27, 0x28, 0x29, 0x2a, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44,
        0x45, 0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63,
        0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a,
        0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97,
        0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4,
        0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5, 0xc6, 0xc7, 0xc8, 0xc9, 0xca,
        0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7,
        0xe8, 0xe9, 0xea, 0xf2, 0xf3, 0xf4, 0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
    ];
    let tables: [(u8, &[u8; 16], &[u8]); 4] = [
        (0x00, &DC_LUMA_BITS, &DC_VALUES),
        (0x10, &AC_LUMA_BITS, &AC_LUMA_VALUES),
        (0x01, &DC_CHROMA_BITS, &DC_VALUES),
        (0x11, &AC_CHROMA_BITS, &AC_CHROMA_VALUES),
    ];
    // Marker, then the length 418: it counts itself but not the marker.
    let mut seg = [0u8; 420];
    seg[0] = 0xFF;
    seg[1] = 0xC4;
    seg[2] = 0x01;
    seg[3] = 0xA2;
    let mut i = 4;
    let mut t = 0;
    while t < tables.len() {
        let (class_id, bits, values) = tables[t];
        seg[i] = class_id;
        i += 1;
        let mut b = 0;
        while b < 16 {
            seg[i] = bits[b];
            i += 1;
            b += 1;
        }
        let mut v = 0;
        while v < values.len() {
            seg[i] = values[v];
            i += 1;
            v += 1;
        }
        t += 1;
    }
    seg
};
