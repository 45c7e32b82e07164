//! Decoder test vectors for every pixel format, including short, padded, truncated and
//! garbage frames (which must be typed errors, never panics).

#![allow(clippy::unwrap_used)] // helpers outside #[test] fns unwrap too

use fovea::frame::decode::yuv_to_rgb;
use fovea::frame::encode::{encode_rgb8, test_pattern};
use fovea::frame::{decode_into, DecodeError, FourCc, FrameFormat, PixelFormat, PixelKind};
use proptest::prelude::*;

fn decode(format: &FrameFormat, src: &[u8], out: PixelKind) -> Result<Vec<u8>, DecodeError> {
    let mut dst = vec![0u8; out.len(format.width, format.height)];
    decode_into(format, src, out, &mut dst).map(|()| dst)
}

fn max_diff(a: &[u8], b: &[u8]) -> u8 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| x.abs_diff(*y))
        .max()
        .unwrap_or(0)
}

#[test]
fn yuyv_and_uyvy_exact_vectors() {
    // White, black, and BT.601 limited-range red / blue macropixels.
    let yuyv = [
        235, 128, 235, 128, 16, 128, 16, 128, 81, 90, 81, 240, 41, 240, 41, 110,
    ];
    let f = FrameFormat::packed(FourCc::YUYV, 8, 1);
    assert_eq!(
        decode(&f, &yuyv, PixelKind::Gray8).unwrap(),
        [235, 235, 16, 16, 81, 81, 41, 41]
    );
    let rgb = decode(&f, &yuyv, PixelKind::Rgb8).unwrap();
    assert_eq!(&rgb[0..6], &[255; 6]);
    assert_eq!(&rgb[6..12], &[0; 6]);
    assert_eq!(&rgb[12..15], &yuv_to_rgb(81, 90, 240));
    let red = &rgb[12..15];
    assert!(red[0] > 250 && red[1] < 5 && red[2] < 5, "{red:?}");
    let blue = &rgb[18..21];
    assert!(blue[2] > 235 && blue[0] < 10 && blue[1] < 20, "{blue:?}");
    // The same pixels as UYVY.
    let mut uyvy = yuyv;
    for m in uyvy.chunks_exact_mut(4) {
        m.swap(0, 1);
        m.swap(2, 3);
    }
    let fu = FrameFormat::packed(FourCc::UYVY, 8, 1);
    assert_eq!(decode(&fu, &uyvy, PixelKind::Rgb8).unwrap(), rgb);
}

#[test]
fn grey_y16_rgb_bgr_exact_vectors() {
    let f = FrameFormat::packed(FourCc::GREY, 3, 1);
    assert_eq!(
        decode(&f, &[0, 100, 255], PixelKind::Gray8).unwrap(),
        [0, 100, 255]
    );
    assert_eq!(
        decode(&f, &[0, 100, 255], PixelKind::Rgb8).unwrap(),
        [0, 0, 0, 100, 100, 100, 255, 255, 255]
    );
    let f = FrameFormat::packed(FourCc::Y16, 2, 1);
    // Little-endian 0x12FF and 0xAB00: the high byte survives.
    assert_eq!(
        decode(&f, &[0xFF, 0x12, 0x00, 0xAB], PixelKind::Gray8).unwrap(),
        [0x12, 0xAB]
    );
    let f = FrameFormat::packed(FourCc::RGB24, 2, 1);
    let px = [255, 0, 0, 0, 0, 255];
    assert_eq!(decode(&f, &px, PixelKind::Rgb8).unwrap(), px);
    // 0.299 × 255 = 76.2, 0.114 × 255 = 29.1 (OpenCV gives 76 and 29).
    assert_eq!(decode(&f, &px, PixelKind::Gray8).unwrap(), [76, 29]);
    let f = FrameFormat::packed(FourCc::BGR24, 2, 1);
    assert_eq!(
        decode(&f, &px, PixelKind::Rgb8).unwrap(),
        [0, 0, 255, 255, 0, 0]
    );
    assert_eq!(decode(&f, &px, PixelKind::Gray8).unwrap(), [29, 76]);
}

#[test]
fn nv12_exact_vector() {
    // 2x2: one chroma sample for all four pixels.
    let f = FrameFormat::packed(FourCc::NV12, 2, 2);
    let src = [16, 235, 126, 81, 90, 240];
    assert_eq!(
        decode(&f, &src, PixelKind::Gray8).unwrap(),
        [16, 235, 126, 81]
    );
    let rgb = decode(&f, &src, PixelKind::Rgb8).unwrap();
    assert_eq!(&rgb[9..12], &yuv_to_rgb(81, 90, 240));
    assert_eq!(&rgb[0..3], &yuv_to_rgb(16, 90, 240));
}

#[test]
fn every_format_round_trips_the_test_pattern() {
    let (w, h) = (64, 48);
    let rgb = test_pattern(w, h, 5);
    let gray_ref = decode(
        &FrameFormat::packed(FourCc::RGB24, w, h),
        &rgb,
        PixelKind::Gray8,
    )
    .unwrap();
    for pixel in PixelFormat::ALL {
        let (format, bytes) = encode_rgb8(&rgb, w, h, pixel.fourcc()).unwrap();
        if let Some(len) = format.frame_len() {
            assert_eq!(bytes.len(), len, "{pixel}");
        }
        let got_rgb = decode(&format, &bytes, PixelKind::Rgb8).unwrap();
        let got_gray = decode(&format, &bytes, PixelKind::Gray8).unwrap();
        // Chroma subsampling and JPEG are lossy at colour edges; limited range rounds.
        let (tol_rgb, tol_gray) = match pixel {
            PixelFormat::Rgb24 | PixelFormat::Bgr24 => (0, 0),
            PixelFormat::Grey | PixelFormat::Y16 => (255, 0),
            PixelFormat::Mjpeg => (120, 40),
            _ => (120, 255),
        };
        if tol_rgb < 255 {
            assert!(max_diff(&got_rgb, &rgb) <= tol_rgb, "{pixel} rgb");
        }
        if tol_gray < 255 {
            assert!(max_diff(&got_gray, &gray_ref) <= tol_gray, "{pixel} gray");
        }
        // Mean error stays small for every format.
        let mean: f64 = got_rgb
            .iter()
            .zip(&rgb)
            .map(|(a, b)| f64::from(a.abs_diff(*b)))
            .sum::<f64>()
            / rgb.len() as f64;
        let mean_tol = if matches!(pixel, PixelFormat::Grey | PixelFormat::Y16) {
            80.0
        } else {
            6.0
        };
        assert!(mean < mean_tol, "{pixel}: mean error {mean}");
    }
}

#[test]
fn yuv_gray_is_the_luma_plane() {
    let rgb = test_pattern(32, 16, 1);
    for fourcc in [FourCc::YUYV, FourCc::UYVY, FourCc::NV12] {
        let (format, bytes) = encode_rgb8(&rgb, 32, 16, fourcc).unwrap();
        let gray = decode(&format, &bytes, PixelKind::Gray8).unwrap();
        let (nv, _) = encode_rgb8(&rgb, 32, 16, FourCc::NV12).unwrap();
        let (_, nv_bytes) = encode_rgb8(&rgb, 32, 16, FourCc::NV12).unwrap();
        assert_eq!(nv.width, 32);
        assert_eq!(gray, &nv_bytes[..32 * 16], "{fourcc}");
    }
}

#[test]
fn padded_stride_is_honoured() {
    let rgb = test_pattern(16, 4, 2);
    for pixel in PixelFormat::ALL.into_iter().filter(|p| !p.is_compressed()) {
        let (packed, bytes) = encode_rgb8(&rgb, 16, 4, pixel.fourcc()).unwrap();
        let expect = decode(&packed, &bytes, PixelKind::Rgb8).unwrap();
        let pad = 13;
        let stride = packed.stride as usize + pad;
        let rows = bytes.len() / packed.stride as usize;
        let mut padded = Vec::new();
        for r in 0..rows {
            let row = &bytes[r * packed.stride as usize..(r + 1) * packed.stride as usize];
            padded.extend_from_slice(row);
            padded.extend(std::iter::repeat_n(0xEE, pad));
        }
        let format = FrameFormat {
            stride: stride as u32,
            ..packed
        };
        assert_eq!(
            decode(&format, &padded, PixelKind::Rgb8).unwrap(),
            expect,
            "{pixel}"
        );
        // The last row's padding may be missing.
        padded.truncate(padded.len() - pad);
        assert_eq!(
            decode(&format, &padded, PixelKind::Rgb8).unwrap(),
            expect,
            "{pixel}"
        );
    }
}

#[test]
fn short_frames_are_typed_errors() {
    let rgb = test_pattern(16, 8, 0);
    for pixel in PixelFormat::ALL.into_iter().filter(|p| !p.is_compressed()) {
        let (format, bytes) = encode_rgb8(&rgb, 16, 8, pixel.fourcc()).unwrap();
        for cut in [0, 1, bytes.len() / 2, bytes.len() - 1] {
            for out in [PixelKind::Gray8, PixelKind::Rgb8] {
                match decode(&format, &bytes[..cut], out) {
                    Err(DecodeError::Short { expected, got, .. }) => {
                        assert_eq!(expected, bytes.len());
                        assert_eq!(got, cut);
                    }
                    other => panic!("{pixel} cut at {cut}: {other:?}"),
                }
            }
        }
    }
}

#[test]
fn bad_formats_and_buffers_are_typed_errors() {
    let bytes = vec![0u8; 1000];
    let f = FrameFormat {
        fourcc: FourCc::YUYV,
        width: 4,
        height: 2,
        stride: 7,
    };
    assert!(matches!(
        decode(&f, &bytes, PixelKind::Rgb8),
        Err(DecodeError::BadFormat { .. })
    ));
    let f = FrameFormat::packed(FourCc::YUYV, 3, 2);
    assert!(matches!(
        decode(&f, &bytes, PixelKind::Rgb8),
        Err(DecodeError::BadFormat { .. })
    ));
    let f = FrameFormat::packed(FourCc::NV12, 4, 3);
    assert!(matches!(
        decode(&f, &bytes, PixelKind::Rgb8),
        Err(DecodeError::BadFormat { .. })
    ));
    let f = FrameFormat::packed(FourCc::GREY, 0, 2);
    assert!(matches!(
        decode(&f, &bytes, PixelKind::Rgb8),
        Err(DecodeError::BadFormat { .. })
    ));
    let f = FrameFormat::packed(FourCc(*b"H264"), 4, 2);
    assert!(matches!(
        decode(&f, &bytes, PixelKind::Rgb8),
        Err(DecodeError::Unsupported { .. })
    ));
    let f = FrameFormat::packed(FourCc::GREY, 4, 2);
    let mut small = [0u8; 7];
    assert_eq!(
        decode_into(&f, &bytes, PixelKind::Gray8, &mut small),
        Err(DecodeError::OutputTooSmall {
            expected: 8,
            got: 7
        })
    );
    // Sizes whose byte counts overflow: errors, not arithmetic panics.
    for fourcc in [FourCc::GREY, FourCc::NV12, FourCc::YUYV, FourCc::RGB24] {
        for (width, height) in [(u32::MAX - 1, u32::MAX - 1), (2, u32::MAX - 1)] {
            let f = FrameFormat {
                fourcc,
                width,
                height,
                stride: u32::MAX,
            };
            let mut out = vec![0u8; 64];
            assert!(decode_into(&f, &bytes, PixelKind::Gray8, &mut out).is_err());
        }
    }
    // Output big enough, input sizes overflow: only the input check can catch it.
    let f = FrameFormat {
        fourcc: FourCc::NV12,
        width: 2,
        height: 4,
        stride: u32::MAX,
    };
    let mut out = vec![0u8; 8];
    assert!(decode_into(&f, &bytes, PixelKind::Gray8, &mut out).is_err());
}

fn jpeg(w: u32, h: u32) -> (FrameFormat, Vec<u8>, Vec<u8>) {
    let rgb = test_pattern(w, h, 3);
    let (format, bytes) = encode_rgb8(&rgb, w, h, FourCc::MJPEG).unwrap();
    (format, bytes, rgb)
}

/// Remove every DHT segment, as most UVC cameras send MJPEG.
fn strip_dht(jpeg: &[u8]) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    let mut i = 2;
    while i + 4 <= jpeg.len() {
        assert_eq!(jpeg[i], 0xFF);
        let marker = jpeg[i + 1];
        if marker == 0xDA {
            out.extend_from_slice(&jpeg[i..]);
            return out;
        }
        let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
        if marker != 0xC4 {
            out.extend_from_slice(&jpeg[i..i + 2 + len]);
        }
        i += 2 + len;
    }
    panic!("no SOS");
}

#[test]
fn mjpeg_decodes_with_and_without_huffman_tables() {
    let (format, bytes, rgb) = jpeg(64, 32);
    let with = decode(&format, &bytes, PixelKind::Rgb8).unwrap();
    assert!(max_diff(&with, &rgb) < 120);
    let stripped = strip_dht(&bytes);
    assert!(stripped.len() < bytes.len());
    assert_eq!(decode(&format, &stripped, PixelKind::Rgb8).unwrap(), with);
    // Zero padding after the end-of-image marker (fixed-size buffers) is fine.
    let mut padded = bytes.clone();
    padded.extend_from_slice(&[0; 100]);
    assert_eq!(decode(&format, &padded, PixelKind::Rgb8).unwrap(), with);
    let gray = decode(&format, &bytes, PixelKind::Gray8).unwrap();
    assert_eq!(gray.len(), 64 * 32);
}

#[test]
fn truncated_mjpeg_is_an_error_at_every_length() {
    let (format, bytes, _) = jpeg(32, 16);
    for cut in 0..bytes.len() {
        for out in [PixelKind::Gray8, PixelKind::Rgb8] {
            assert!(
                matches!(
                    decode(&format, &bytes[..cut], out),
                    Err(DecodeError::Jpeg { .. })
                ),
                "cut at {cut} of {}",
                bytes.len()
            );
        }
    }
}

#[test]
fn mjpeg_of_the_wrong_size_is_an_error() {
    let (format, bytes, _) = jpeg(32, 16);
    let wrong = FrameFormat {
        width: 16,
        ..format
    };
    assert!(decode(&wrong, &bytes, PixelKind::Rgb8).is_err());
    let wrong = FrameFormat {
        width: 64,
        height: 32,
        ..format
    };
    assert!(matches!(
        decode(&wrong, &bytes, PixelKind::Rgb8),
        Err(DecodeError::JpegSize {
            got_width: 32,
            got_height: 16,
            ..
        })
    ));
}

#[test]
fn garbage_mjpeg_is_an_error() {
    let f = FrameFormat::packed(FourCc::MJPEG, 32, 16);
    let mut state = 0x1234_5678_u32;
    for len in [0usize, 1, 2, 3, 4, 10, 100, 1000, 5000] {
        let mut g: Vec<u8> = (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                state as u8
            })
            .collect();
        assert!(decode(&f, &g, PixelKind::Rgb8).is_err(), "{len}");
        // Garbage with valid start / end markers.
        if len >= 4 {
            g[..2].copy_from_slice(&[0xFF, 0xD8]);
            g[len - 2..].copy_from_slice(&[0xFF, 0xD9]);
            assert!(
                decode(&f, &g, PixelKind::Rgb8).is_err(),
                "{len} with markers"
            );
        }
    }
    // A real JPEG with its scan data scrambled.
    let (format, mut bytes, _) = jpeg(32, 16);
    let n = bytes.len();
    for b in &mut bytes[n / 2..n - 2] {
        *b = b.wrapping_mul(31).wrapping_add(7);
    }
    let _ = decode(&format, &bytes, PixelKind::Rgb8); // an error or noise, never a panic
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..600),
        which in 0usize..8,
        width in 0u32..40,
        height in 0u32..40,
        extra in 0u32..8,
        rgb in any::<bool>(),
    ) {
        let fourcc = PixelFormat::ALL[which].fourcc();
        let mut format = FrameFormat::packed(fourcc, width, height);
        format.stride += extra;
        let out = if rgb { PixelKind::Rgb8 } else { PixelKind::Gray8 };
        let mut dst = vec![0u8; out.len(width, height)];
        let _ = decode_into(&format, &bytes, out, &mut dst);
    }
}

#[test]
fn oversized_images_are_refused_before_anything_is_allocated() {
    use fovea::frame::decode::{jpeg_size, output_len, MAX_PIXELS, MAX_SIDE};
    // The size check callers make before allocating the output.
    let grey = |width, height| FrameFormat::packed(FourCc::GREY, width, height);
    assert_eq!(
        output_len(&grey(640, 480), PixelKind::Rgb8),
        Ok(640 * 480 * 3)
    );
    assert_eq!(
        output_len(&grey(MAX_SIDE, 4096), PixelKind::Gray8),
        Ok(MAX_SIDE as usize * 4096)
    );
    for (w, h) in [
        (MAX_SIDE + 1, 1),
        (1, MAX_SIDE + 1),
        (1 << 31, 1),
        (40_000, 40_000),
    ] {
        let e = output_len(&grey(w, h), PixelKind::Rgb8).unwrap_err();
        assert!(matches!(e, DecodeError::TooLarge { .. }), "{w}x{h}: {e}");
        assert!(e.to_string().contains(&format!("{w}x{h}")), "{e}");
    }
    assert!(u64::from(MAX_SIDE) * u64::from(MAX_SIDE) > MAX_PIXELS);
    assert!(matches!(
        output_len(&grey(MAX_SIDE, MAX_SIDE), PixelKind::Gray8),
        Err(DecodeError::TooLarge { .. })
    ));
    // The decoders say "too large", not "your buffer is too small" (which would have the
    // caller allocate 4.8 GB for a 40000x40000 Rgb8 frame and try again).
    let mut small = [0u8; 16];
    for fourcc in [FourCc::GREY, FourCc::YUYV, FourCc::MJPEG] {
        let f = FrameFormat::packed(fourcc, 40_000, 40_000);
        assert!(
            matches!(
                decode_into(&f, &[0; 64], PixelKind::Rgb8, &mut small),
                Err(DecodeError::TooLarge { .. })
            ),
            "{fourcc}"
        );
    }
    // An MJPEG frame whose header claims another size is refused from its header, before
    // the JPEG decoder sizes anything from it.
    let (format, bytes, _) = jpeg(32, 16);
    assert_eq!(jpeg_size(&bytes), Some((32, 16)));
    let mut huge = bytes.clone();
    let sof = (2..huge.len() - 1)
        .find(|&i| huge[i] == 0xFF && huge[i + 1] == 0xC0)
        .unwrap();
    huge[sof + 5..sof + 9].copy_from_slice(&[0xFF, 0xFF, 0xFF, 0xFF]);
    assert_eq!(jpeg_size(&huge), Some((65535, 65535)));
    assert!(matches!(
        decode(&format, &huge, PixelKind::Rgb8),
        Err(DecodeError::JpegSize {
            got_width: 65535,
            got_height: 65535,
            ..
        })
    ));
    assert_eq!(jpeg_size(&[0xFF, 0xD8, 0xFF]), None);
    assert_eq!(jpeg_size(b"not a jpeg"), None);
}

/// `as_packed` hands out a frame's own bytes exactly when decoding would copy them
/// unchanged: same bytes as `decode_into`, and never for padded rows, a conversion, a
/// compressed frame or a short buffer.
#[test]
fn as_packed_is_decoding_without_the_copy() {
    use fovea::frame::decode::as_packed;
    let (w, h) = (16u32, 6u32);
    let rgb = test_pattern(w, h, 3);
    let mut identities = 0;
    for pixel in PixelFormat::ALL {
        let (format, bytes) = encode_rgb8(&rgb, w, h, pixel.fourcc()).unwrap();
        for out in [PixelKind::Gray8, PixelKind::Rgb8] {
            let decoded = decode(&format, &bytes, out).unwrap();
            match as_packed(&format, &bytes, out) {
                Some(view) => {
                    identities += 1;
                    assert_eq!(view, &decoded[..], "{pixel} as {out:?}");
                    // Padded rows must be decoded (the views read packed rows).
                    let padded = FrameFormat {
                        stride: format.stride + 4,
                        ..format
                    };
                    let long = vec![0u8; bytes.len() * 2];
                    assert!(as_packed(&padded, &long, out).is_none(), "{pixel} padded");
                    // A short buffer is left to decoding, which says why.
                    assert!(
                        as_packed(&format, &bytes[..bytes.len() / 2], out).is_none(),
                        "{pixel} short"
                    );
                }
                None => {
                    let same = matches!(
                        (pixel, out),
                        (PixelFormat::Grey | PixelFormat::Nv12, PixelKind::Gray8)
                            | (PixelFormat::Rgb24, PixelKind::Rgb8)
                    );
                    assert!(!same, "{pixel} as {out:?} should be passed through");
                }
            }
        }
    }
    assert_eq!(identities, 3, "GREY and NV12 as Gray8, RGB24 as Rgb8");
}
