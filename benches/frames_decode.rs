//! Decode and record throughput at 1280×720 (plain timing loop: `cargo bench --bench
//! frames_decode`). Prints ms per frame; asserts nothing.

use fovea::frame::encode::{encode_rgb8, test_pattern};
use fovea::frame::{Decoder, FramePool, PixelFormat, PixelKind};
use fovea::record::{Recorder, RecorderOptions};
use fovea::source::pattern::{PatternSource, PatternSpec};
use fovea::source::FrameSource;
use std::time::{Duration, Instant};

fn time<F: FnMut()>(mut f: F) -> f64 {
    // Warm up, then run for about half a second.
    f();
    let start = Instant::now();
    let mut n = 0u32;
    while start.elapsed() < Duration::from_millis(500) {
        f();
        n += 1;
    }
    start.elapsed().as_secs_f64() * 1e3 / f64::from(n)
}

fn main() {
    let (w, h) = (1280, 720);
    let rgb = test_pattern(w, h, 1);
    let mut decoder = Decoder::new();
    println!("decode {w}x{h}, ms/frame (Gray8, Rgb8):");
    for p in PixelFormat::ALL {
        let (format, bytes) = match encode_rgb8(&rgb, w, h, p.fourcc()) {
            Ok(x) => x,
            Err(e) => {
                println!("  {p}: cannot encode: {e}");
                continue;
            }
        };
        let mut out = vec![0u8; PixelKind::Rgb8.len(w, h)];
        let mut results = Vec::new();
        for o in [PixelKind::Gray8, PixelKind::Rgb8] {
            results.push(time(|| {
                let _ = decoder.decode_into(&format, &bytes, o, &mut out);
            }));
        }
        println!("  {p}: {:.3} {:.3}", results[0], results[1]);
    }
    let dir = std::env::temp_dir().join("fovea-bench");
    let _ = std::fs::create_dir_all(&dir);
    for fourcc in ["YUYV", "MJPG"] {
        let spec: PatternSpec = match format!("{fourcc}:{w}x{h}@30").parse() {
            Ok(s) => s,
            Err(e) => {
                println!("{e}");
                return;
            }
        };
        let Ok(mut src) = PatternSource::new(spec) else {
            return;
        };
        let pool = FramePool::new(4);
        let frames: Vec<_> = (0..30)
            .filter_map(|_| src.next_frame(&pool, Duration::ZERO).ok())
            .collect();
        let path = dir.join(format!("bench-{fourcc}.mcap"));
        let Ok(mut rec) = Recorder::create(&path, RecorderOptions::default()) else {
            return;
        };
        let Ok(id) = rec.add_stream(src.stream()) else {
            return;
        };
        let start = Instant::now();
        for f in &frames {
            let _ = rec.write_frame(id, f);
        }
        let _ = rec.finish();
        let ms = start.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;
        println!("record {fourcc} {w}x{h} (zstd, fdatasync each second): {ms:.3} ms/frame");
    }
}
