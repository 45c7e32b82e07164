//! Making frames in any supported format from an RGB image: the sample recordings, the
//! decoders' test vectors and the simulator all use this, so one conversion serves them
//! all. [`encode_jpeg`] is the crate's one JPEG encoder (the MJPEG frames here and the
//! simulator's `Mjpeg` effect).
//!
//! RGB → YUV is BT.601 limited range (the inverse of the decoders' conversion, up to
//! rounding); 4:2:2 and 4:2:0 chroma is the mean of the pixels that share it.

use super::{FourCc, FrameFormat, PixelFormat};
use crate::remap::PixelKind;
use thiserror::Error;

/// Why a frame could not be made.
#[derive(Debug, Error)]
pub enum EncodeError {
    /// fovea cannot make this format.
    #[error("cannot encode pixel format {fourcc}")]
    Unsupported {
        /// The format's code.
        fourcc: FourCc,
    },
    /// The RGB image and its size disagree, or the size does not suit the format.
    #[error("cannot encode a {width}x{height} {fourcc} frame: {reason}")]
    BadSize {
        /// Format asked for.
        fourcc: FourCc,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Why not.
        reason: &'static str,
    },
    /// The JPEG encoder failed.
    #[error("JPEG encoding failed: {0}")]
    Jpeg(String),
    /// A JPEG quality outside 1..=100.
    #[error("JPEG quality {quality} is out of range: give 1..=100")]
    Quality {
        /// The quality asked for.
        quality: u8,
    },
}

/// Encode a tightly packed Gray8 or Rgb8 image (`width × height × channels` bytes) as one
/// baseline JPEG of `quality` (1..=100); Rgb8 with 4:2:2 chroma, as UVC cameras send.
pub fn encode_jpeg(
    pixels: &[u8],
    width: u32,
    height: u32,
    kind: PixelKind,
    quality: u8,
) -> Result<Vec<u8>, EncodeError> {
    let fourcc = FourCc::MJPEG;
    let bad = |reason| EncodeError::BadSize {
        fourcc,
        width,
        height,
        reason,
    };
    if !(1..=100).contains(&quality) {
        return Err(EncodeError::Quality { quality });
    }
    if width == 0 || height == 0 || pixels.len() != kind.len(width, height) {
        return Err(bad("pixel buffer is not width × height × channels bytes"));
    }
    let w16 = u16::try_from(width).map_err(|_| bad("JPEG is at most 65535 pixels wide"))?;
    let h16 = u16::try_from(height).map_err(|_| bad("JPEG is at most 65535 pixels high"))?;
    let mut out = Vec::new();
    let mut enc = jpeg_encoder::Encoder::new(&mut out, quality);
    let color = match kind {
        PixelKind::Gray8 => jpeg_encoder::ColorType::Luma,
        PixelKind::Rgb8 => {
            enc.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_2);
            jpeg_encoder::ColorType::Rgb
        }
    };
    enc.encode(pixels, w16, h16, color)
        .map_err(|e| EncodeError::Jpeg(e.to_string()))?;
    Ok(out)
}

fn rgb_to_yuv(p: &[u8]) -> (i32, i32, i32) {
    let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
    let y = ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16;
    let u = ((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128;
    let v = ((112 * r - 94 * g - 18 * b + 128) >> 8) + 128;
    (y, u, v)
}

/// Encode a tightly packed RGB image (`width × height × 3` bytes) as one frame of `fourcc`,
/// tightly packed (stride = row bytes). MJPEG uses JPEG quality `90` with 4:2:2 chroma,
/// as UVC cameras send.
pub fn encode_rgb8(
    rgb: &[u8],
    width: u32,
    height: u32,
    fourcc: FourCc,
) -> Result<(FrameFormat, Vec<u8>), EncodeError> {
    let bad = |reason| EncodeError::BadSize {
        fourcc,
        width,
        height,
        reason,
    };
    let pixel = fourcc
        .pixel_format()
        .ok_or(EncodeError::Unsupported { fourcc })?;
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || rgb.len() != w * h * 3 {
        return Err(bad("RGB buffer is not width × height × 3 bytes"));
    }
    let subsampled = matches!(
        pixel,
        PixelFormat::Yuyv | PixelFormat::Uyvy | PixelFormat::Nv12
    );
    if subsampled && (w % 2 != 0 || (pixel == PixelFormat::Nv12 && h % 2 != 0)) {
        return Err(bad("chroma-subsampled formats need even sizes"));
    }
    let format = FrameFormat::packed(fourcc, width, height);
    let px = |x: usize, y: usize| &rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
    let mut out = Vec::with_capacity(format.frame_len().unwrap_or(w * h));
    match pixel {
        PixelFormat::Yuyv | PixelFormat::Uyvy => {
            for y in 0..h {
                for x in (0..w).step_by(2) {
                    let (y0, u0, v0) = rgb_to_yuv(px(x, y));
                    let (y1, u1, v1) = rgb_to_yuv(px(x + 1, y));
                    let (u, v) = (((u0 + u1 + 1) / 2) as u8, ((v0 + v1 + 1) / 2) as u8);
                    if pixel == PixelFormat::Yuyv {
                        out.extend_from_slice(&[y0 as u8, u, y1 as u8, v]);
                    } else {
                        out.extend_from_slice(&[u, y0 as u8, v, y1 as u8]);
                    }
                }
            }
        }
        PixelFormat::Grey | PixelFormat::Y16 => {
            for p in rgb.chunks_exact(3) {
                let g = ((u32::from(p[0]) * 4899
                    + u32::from(p[1]) * 9617
                    + u32::from(p[2]) * 1868
                    + (1 << 13))
                    >> 14) as u8;
                if pixel == PixelFormat::Grey {
                    out.push(g);
                } else {
                    // Spread 8 bits over 16 so the low byte is not constant.
                    out.extend_from_slice(&(u16::from(g) * 257).to_le_bytes());
                }
            }
        }
        PixelFormat::Nv12 => {
            for y in 0..h {
                for x in 0..w {
                    out.push(rgb_to_yuv(px(x, y)).0 as u8);
                }
            }
            for y in (0..h).step_by(2) {
                for x in (0..w).step_by(2) {
                    let (mut su, mut sv) = (0, 0);
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (_, u, v) = rgb_to_yuv(px(x + dx, y + dy));
                        su += u;
                        sv += v;
                    }
                    out.push(((su + 2) / 4) as u8);
                    out.push(((sv + 2) / 4) as u8);
                }
            }
        }
        PixelFormat::Rgb24 => out.extend_from_slice(rgb),
        PixelFormat::Bgr24 => {
            for p in rgb.chunks_exact(3) {
                out.extend_from_slice(&[p[2], p[1], p[0]]);
            }
        }
        PixelFormat::Mjpeg => out = encode_jpeg(rgb, width, height, PixelKind::Rgb8, 90)?,
    }
    Ok((format, out))
}

/// A test pattern, tightly packed RGB: colour ramps, a checkerboard, and a bar whose
/// position and a binary counter strip show `index`, so every frame of a recording differs
/// and a reordered or repeated frame is visible.
pub fn test_pattern(width: u32, height: u32, index: u64) -> Vec<u8> {
    let (w, h) = (width as usize, height as usize);
    let mut rgb = vec![0u8; w * h * 3];
    let bar_x = if w == 0 { 0 } else { (index as usize * 7) % w };
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * 3;
            let checker = ((x / 16 + y / 16) % 2) as u8 * 40;
            let mut p = [
                ((x * 255) / w.max(1)) as u8,
                ((y * 255) / h.max(1)) as u8,
                128u8.wrapping_add(checker),
            ];
            if x.abs_diff(bar_x) < 4 {
                p = [255, 255, 255];
            }
            // Counter strip: 32 cells along the top, 8 rows high.
            if y < 8 && w >= 32 {
                let bit = x * 32 / w;
                p = if (index >> bit) & 1 == 1 {
                    [255, 255, 0]
                } else {
                    [0, 0, 64]
                };
            }
            rgb[i..i + 3].copy_from_slice(&p);
        }
    }
    rgb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_input() {
        assert!(encode_rgb8(&[0; 9], 3, 1, FourCc::YUYV).is_err());
        assert!(encode_rgb8(&[0; 8], 3, 1, FourCc::RGB24).is_err());
        assert!(encode_rgb8(&[0; 12], 2, 2, FourCc(*b"ABCD")).is_err());
        assert!(encode_rgb8(&[], 0, 0, FourCc::GREY).is_err());
        assert!(encode_jpeg(&[0; 4], 2, 2, PixelKind::Gray8, 0).is_err());
        assert!(encode_jpeg(&[0; 4], 2, 2, PixelKind::Rgb8, 90).is_err());
    }

    #[test]
    fn jpeg_of_either_kind_decodes_to_its_size() {
        for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
            let px = vec![128u8; kind.len(16, 8)];
            let jpeg = encode_jpeg(&px, 16, 8, kind, 75).unwrap();
            let format = FrameFormat::packed(FourCc::MJPEG, 16, 8);
            let mut out = vec![0u8; kind.len(16, 8)];
            crate::frame::decode_into(&format, &jpeg, kind, &mut out).unwrap();
            assert!(out.iter().all(|&v| v.abs_diff(128) <= 2), "{kind}: {out:?}");
        }
    }
}
