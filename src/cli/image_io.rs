//! PNG files to and from [`fovea::remap::Image`] for the commands that take or write
//! pictures (`fovea views`, `lens-image`, `run --out-dir`, the benchmarks). The library's
//! maths does no file I/O; this is the command line's.
//!
//! # Limits
//! An input image is at most [`MAX_IMAGE_SIDE`] pixels wide and high and holds at most
//! [`MAX_IMAGE_PIXELS`] pixels. The header's dimensions are checked against both before a
//! single pixel is decoded, so a crafted or mistaken 20000×15000 file costs a header read,
//! not gigabytes; the decoder itself runs under the same limits (image's `Limits`).

use anyhow::{bail, Context, Result};
use fovea::remap::{Image, PixelKind};
use image::{ImageReader, Limits};
use std::path::Path;

/// The widest and highest input image, pixels (a 16-megapixel 4:3 sensor is 4608 wide).
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The most pixels in an input image: 64 Mpx (192 MiB as Rgb8).
pub const MAX_IMAGE_PIXELS: u64 = 64 << 20;

/// The decoder's limits: the sides above, and an allocation budget of the largest
/// image as 16-bit RGBA (the widest intermediate `image` decodes to).
fn limits() -> Limits {
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_PIXELS * 8);
    limits
}

/// Refuse an image of `width × height` beyond the documented limits.
fn check_size(path: &Path, width: u32, height: u32) -> Result<()> {
    let pixels = u64::from(width) * u64::from(height);
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE || pixels > MAX_IMAGE_PIXELS {
        bail!(
            "image {} is {width}×{height} pixels; fovea reads images up to \
             {MAX_IMAGE_SIDE}×{MAX_IMAGE_SIDE} and {} megapixels: give a frame from the camera \
             (or scale it down)",
            path.display(),
            MAX_IMAGE_PIXELS >> 20
        );
    }
    Ok(())
}

/// `image`'s errors repeat their cause in their own message (`Format error decoding Png:
/// X`, with `X` again as `source()`): keep the message, drop the chain, so `{:#}` prints
/// the cause once.
fn image_error(action: &str, path: &Path, e: image::ImageError) -> anyhow::Error {
    anyhow::anyhow!("{action} {}: {e}", path.display())
}

fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>> {
    ImageReader::open(path)
        .and_then(ImageReader::with_guessed_format)
        .with_context(|| format!("reading image {}", path.display()))
}

/// Read a PNG as Gray8 (grey PNGs) or Rgb8 (anything else; alpha dropped).
pub fn load_png(path: &Path) -> Result<Image> {
    // The header alone first: its size decides whether the pixels are decoded at all.
    let (width, height) = reader(path)?
        .into_dimensions()
        .map_err(|e| image_error("reading image", path, e))?;
    check_size(path, width, height)?;
    let mut decoder = reader(path)?;
    decoder.limits(limits());
    let img = decoder
        .decode()
        .map_err(|e| image_error("reading image", path, e))?;
    // The file may have changed between the two opens: check what was decoded, too.
    check_size(path, img.width(), img.height())?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let out = match img.color() {
        image::ColorType::L8 | image::ColorType::L16 | image::ColorType::La8 => {
            Image::from_vec(img.into_luma8().into_raw(), w, h, PixelKind::Gray8)
        }
        _ => Image::from_vec(img.into_rgb8().into_raw(), w, h, PixelKind::Rgb8),
    };
    out.with_context(|| format!("image {} has an unusable size", path.display()))
}

/// Write an image as PNG, creating the parent directory (through a temporary file renamed
/// at the end: [`fovea::pipeline::save_png`]).
pub fn save_png(img: &Image, path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(fovea::pipeline::save_png(img, path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-32 (ISO-HDLC, as PNG uses), bitwise: test data only.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let crc = crc32(&out[start..]);
        out.extend_from_slice(&crc.to_be_bytes());
    }

    /// A PNG whose header says `width × height` 8-bit grey and whose pixel data is a few
    /// bytes of nothing: a decoder that trusts the header allocates the whole image.
    fn crafted_png(width: u32, height: u32) -> Vec<u8> {
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&width.to_be_bytes());
        ihdr.extend_from_slice(&height.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit, grey, deflate, filter 0, no interlace
        chunk(&mut png, b"IHDR", &ihdr);
        chunk(&mut png, b"IDAT", &[0x78, 0x9c, 0x03, 0x00]);
        chunk(&mut png, b"IEND", &[]);
        png
    }

    #[test]
    fn an_oversized_header_is_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        std::fs::write(&path, crafted_png(20000, 15000)).unwrap();
        let err = format!("{:#}", load_png(&path).unwrap_err());
        assert!(err.contains("is 20000×15000 pixels"), "{err}");
        assert!(err.contains("up to 16384×16384 and 64 megapixels"), "{err}");
    }

    #[test]
    fn too_many_pixels_within_the_side_limit_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wide.png");
        std::fs::write(&path, crafted_png(16384, 16384)).unwrap();
        let err = format!("{:#}", load_png(&path).unwrap_err());
        assert!(err.contains("is 16384×16384 pixels"), "{err}");
    }

    #[test]
    fn a_corrupt_image_names_its_cause_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corrupt.png");
        std::fs::write(&path, crafted_png(10, 10)).unwrap();
        let err = format!("{:#}", load_png(&path).unwrap_err());
        assert!(err.contains("reading image"), "{err}");
        assert_eq!(err.matches("Corrupt deflate stream").count(), 1, "{err}");
    }

    #[test]
    fn an_image_within_the_limits_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("small.png");
        let mut img = Image::new(5, 3, PixelKind::Gray8).unwrap();
        img.data
            .iter_mut()
            .enumerate()
            .for_each(|(i, p)| *p = i as u8);
        save_png(&img, &path).unwrap();
        let back = load_png(&path).unwrap();
        assert_eq!(
            (back.width, back.height, back.kind),
            (5, 3, PixelKind::Gray8)
        );
        assert_eq!(back.data, img.data);
    }
}
