//! A seeded corruption fuzzer over everything that reads outside input: the recording
//! reader (byte flips, zeroed blocks, truncations and length-field edits of the bundled
//! recordings), the frame decoders (random bytes for every pixel format, mangled JPEGs),
//! and the RON parsers (calibration, scenes, view sets, mutated from the shipped files).
//!
//! Each case asserts: no panic; no single allocation above [`ALLOC_LIMIT`] (a counting
//! global allocator watches the thread running the case); termination within a budget
//! (the reader's position only moves forward and it yields no more frames than the file
//! has room for). No wall-clock assertion.
//!
//! Seeded with ChaCha8: `FOVEA_FUZZ_SEED` (default below) and `FOVEA_FUZZ_CASES` (cases
//! per target; the default keeps the whole binary well under a minute in the test
//! profile). A failure names the seed and the case; `scripts/fuzz-soak.sh` runs the same
//! harness longer.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

use fovea::frame::{Decoder, FrameFormat, FramePool, PixelFormat, PixelKind};
use fovea::record::RecordingReader;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

/// No single allocation while a case runs may exceed this: 64 MiB, sixteen times the
/// recorder's 4 MiB chunks and far above any bundled frame.
const ALLOC_LIMIT: usize = 64 << 20;

thread_local! {
    static WATCHING: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

fn note(size: usize) {
    // try_with: the allocator can be called while thread-locals are being torn down.
    let _ = WATCHING.try_with(|w| {
        if w.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
        }
    });
}

// SAFETY: forwards to the system allocator, only noting sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract is forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn env_u64(name: &str, default: u64) -> u64 {
    match std::env::var(name) {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("{name}={v}: expected an unsigned integer")),
        Err(_) => default,
    }
}

fn base_seed() -> u64 {
    env_u64("FOVEA_FUZZ_SEED", 0x00f0_7ea5_eed5)
}

fn cases(default: u64) -> u64 {
    env_u64("FOVEA_FUZZ_CASES", default)
}

/// Run `n` cases of `target`, each with its own seeded RNG, under the allocation watch;
/// a panic or an oversized allocation fails naming the seed and the case.
fn run_cases(target: &str, n: u64, mut case: impl FnMut(&mut ChaCha8Rng) -> String) {
    let seed = base_seed();
    let salt = target.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    for i in 0..n {
        let case_seed = seed ^ salt ^ i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let mut rng = ChaCha8Rng::seed_from_u64(case_seed);
        LARGEST.with(|l| l.set(0));
        WATCHING.with(|w| w.set(true));
        let result = catch_unwind(AssertUnwindSafe(|| case(&mut rng)));
        WATCHING.with(|w| w.set(false));
        let largest = LARGEST.with(Cell::get);
        let repro = format!(
            "{target} case {i} (FOVEA_FUZZ_SEED={seed} FOVEA_FUZZ_CASES={}; case seed {case_seed:#x})",
            i + 1
        );
        match result {
            Ok(what) => assert!(
                largest <= ALLOC_LIMIT,
                "{repro}: one allocation of {largest} bytes (limit {ALLOC_LIMIT}) on {what}"
            ),
            Err(e) => {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                panic!("{repro} panicked: {msg}");
            }
        }
    }
    eprintln!("{target}: {n} cases, seed {seed}");
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz_corruption");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("{}-{name}", std::process::id()))
}

/// Top-level record offsets of a well-formed MCAP file (prefix positions).
fn record_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= bytes.len() {
        out.push(i);
        let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap());
        let Some(next) = usize::try_from(len)
            .ok()
            .and_then(|l| (i + 9).checked_add(l))
        else {
            break;
        };
        if bytes[i] == 0x02 {
            break;
        }
        i = next;
    }
    out
}

const NASTY_LENGTHS: [u64; 10] = [
    0,
    1,
    8,
    21,
    4096,
    1 << 31,
    u32::MAX as u64,
    1 << 40,
    u64::MAX / 2,
    u64::MAX,
];

fn mutate_recording(rng: &mut ChaCha8Rng, clean: &[u8], offsets: &[usize]) -> (Vec<u8>, String) {
    let mut b = clean.to_vec();
    let mut what = Vec::new();
    for _ in 0..rng.random_range(1..=3) {
        match rng.random_range(0..5) {
            0 => {
                let n = rng.random_range(1..=16);
                for _ in 0..n {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= rng.random_range(1..=255u8);
                }
                what.push(format!("{n} byte flips"));
            }
            1 => {
                let at = rng.random_range(0..b.len()) & !4095;
                let end = (at + 4096).min(b.len());
                b[at..end].fill(0);
                what.push(format!("zero block at {at}"));
            }
            2 => {
                let cut = rng.random_range(0..b.len());
                b.truncate(cut.max(1));
                what.push(format!("truncate at {cut}"));
            }
            3 => {
                let at = offsets[rng.random_range(0..offsets.len())] + 1;
                let len = if rng.random_bool(0.5) {
                    NASTY_LENGTHS[rng.random_range(0..NASTY_LENGTHS.len())]
                } else {
                    let old = u64::from_le_bytes(clean[at..at + 8].try_into().unwrap());
                    old.wrapping_add(rng.random_range(0..64)).wrapping_sub(32)
                };
                if at + 8 <= b.len() {
                    b[at..at + 8].copy_from_slice(&len.to_le_bytes());
                }
                what.push(format!("record length at {at} set to {len}"));
            }
            _ => {
                // A nasty 4- or 8-byte value anywhere: inner lengths (strings, maps,
                // records inside uncompressed chunks, protobuf fields).
                let at = rng.random_range(0..b.len().saturating_sub(8).max(1));
                let v = NASTY_LENGTHS[rng.random_range(0..NASTY_LENGTHS.len())];
                let n = if rng.random_bool(0.5) { 4 } else { 8 };
                let end = (at + n).min(b.len());
                b[at..end].copy_from_slice(&v.to_le_bytes()[..end - at]);
                what.push(format!("{n}-byte value {v} at {at}"));
            }
        }
    }
    (b, what.join(", "))
}

/// Read every frame (and decode the small ones), checking the termination budget.
fn read_everything(path: &Path, decoder: &mut Decoder, pixels: &mut Vec<u8>) -> u64 {
    let Ok(mut reader) = RecordingReader::open(path) else {
        return 0;
    };
    let pool = FramePool::new(2);
    let len = reader.file_len();
    // A message needs at least its 9-byte prefix and 22 bytes of header.
    let budget = len / 31 + 1;
    let mut frames = 0u64;
    let mut last = reader.position();
    while let Ok(Some(rec)) = reader.next_frame(&pool) {
        frames += 1;
        assert!(frames <= budget, "{frames} frames from a {len}-byte file");
        let pos = reader.position();
        assert!(pos >= last, "the reader went back from {last} to {pos}");
        last = pos;
        let f = &rec.frame;
        if u64::from(f.format.width) * u64::from(f.format.height) <= 2 << 20 {
            pixels.resize(PixelKind::Rgb8.len(f.format.width, f.format.height), 0);
            let _ = decoder.decode_into(&f.format, f.bytes(), PixelKind::Rgb8, pixels);
        }
    }
    assert!(reader.end().is_some() || frames <= budget);
    frames
}

#[test]
fn corrupt_recordings_never_panic_allocate_wildly_or_hang() {
    let files: Vec<(String, Vec<u8>)> = std::fs::read_dir(repo("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    assert!(files.len() >= 5, "bundled recordings missing");
    let offsets: Vec<Vec<usize>> = files.iter().map(|(_, b)| record_offsets(b)).collect();
    let path = scratch("rec.mcap");
    let mut decoder = Decoder::new();
    let mut pixels = Vec::new();
    run_cases("recording", cases(160), |rng| {
        let k = rng.random_range(0..files.len());
        let (name, clean) = &files[k];
        let (bytes, what) = mutate_recording(rng, clean, &offsets[k]);
        std::fs::write(&path, &bytes).unwrap();
        read_everything(&path, &mut decoder, &mut pixels);
        // `recording info` reads through the same reader, plus its statistics.
        let _ = fovea::record::scan(&path, |_| {});
        format!("{name}: {what}")
    });
    let _ = std::fs::remove_file(&path);
}

/// A real JPEG frame to mangle: the first frame of the bundled MJPEG recording.
fn sample_jpeg() -> (FrameFormat, Vec<u8>) {
    let mut r = RecordingReader::open(&repo("recordings/sim-mjpg-320x240.mcap")).unwrap();
    let f = r.next_frame(&FramePool::new(1)).unwrap().unwrap().frame;
    (f.format, f.bytes().to_vec())
}

#[test]
fn random_frames_never_panic_or_allocate_wildly_in_any_decoder() {
    let (jpeg_format, jpeg) = sample_jpeg();
    let mut decoder = Decoder::new();
    let mut dst = Vec::new();
    run_cases("decode", cases(3000), |rng| {
        let pixel = PixelFormat::ALL[rng.random_range(0..PixelFormat::ALL.len())];
        let (format, data) = if pixel == PixelFormat::Mjpeg {
            let mut d = jpeg.clone();
            match rng.random_range(0..4) {
                0 => {
                    for _ in 0..rng.random_range(1..=8) {
                        let i = rng.random_range(0..d.len());
                        d[i] = rng.random();
                    }
                }
                1 => d.truncate(rng.random_range(0..d.len())),
                2 => {
                    // Header fields (dimensions, table lengths) live in the first bytes.
                    let i = rng.random_range(0..d.len().min(700));
                    let v: u16 = if rng.random_bool(0.5) {
                        u16::MAX
                    } else {
                        rng.random()
                    };
                    let end = (i + 2).min(d.len());
                    d[i..end].copy_from_slice(&v.to_be_bytes()[..end - i]);
                }
                _ => {
                    d = vec![0; rng.random_range(0..2048)];
                    rng.fill_bytes(&mut d);
                }
            }
            let mut format = jpeg_format;
            if rng.random_bool(0.2) {
                format.width = rng.random_range(1..=640);
                format.height = rng.random_range(1..=480);
            }
            (format, d)
        } else {
            let width = rng.random_range(1..=64u32);
            let height = rng.random_range(1..=48u32);
            let min = pixel.min_stride(width).unwrap();
            let stride = match rng.random_range(0..4) {
                0 => rng.random_range(0..=min),
                _ => min + rng.random_range(0..8),
            };
            let format = FrameFormat {
                fourcc: pixel.fourcc(),
                width,
                height,
                stride,
            };
            let full = pixel.frame_len(stride, height).unwrap_or(0);
            let len = match rng.random_range(0..3) {
                0 => rng.random_range(0..=full),
                _ => full + rng.random_range(0..16),
            };
            let mut d = vec![0; len];
            rng.fill_bytes(&mut d);
            (format, d)
        };
        let out = if rng.random_bool(0.5) {
            PixelKind::Gray8
        } else {
            PixelKind::Rgb8
        };
        dst.resize(out.len(format.width, format.height), 0);
        let _ = decoder.decode_into(&format, &data, out, &mut dst);
        format!("{format} ({} bytes) to {out:?}", data.len())
    });
}

const TOKENS: [&str; 24] = [
    "(",
    ")",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "Some(",
    "None",
    "1e308",
    "-1e308",
    "1e-320",
    "-1",
    "0",
    "0.0",
    "NaN",
    "inf",
    "-inf",
    "4294967296",
    "18446744073709551616",
    "true",
    "x",
    "//",
    "/*",
];

fn mutate_text(rng: &mut ChaCha8Rng, text: &str) -> String {
    let mut t: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..=4) {
        let i = rng.random_range(0..=t.len());
        match rng.random_range(0..5) {
            0 => {
                let end = (i + rng.random_range(1..16)).min(t.len());
                t.drain(i..end);
            }
            1 => {
                let tok = TOKENS[rng.random_range(0..TOKENS.len())];
                t.splice(i..i, tok.chars());
            }
            2 => {
                // Replace the number at or after i with an extreme one.
                if let Some(s) = (i..t.len()).find(|&j| t[j].is_ascii_digit()) {
                    let e = (s..t.len())
                        .find(|&j| !(t[j].is_ascii_digit() || t[j] == '.'))
                        .unwrap_or(t.len());
                    let tok = TOKENS[rng.random_range(9..19)];
                    t.splice(s..e, tok.chars());
                }
            }
            3 => {
                let end = (i + rng.random_range(1..32)).min(t.len());
                let copy: Vec<char> = t[i..end].to_vec();
                t.splice(i..i, copy);
            }
            _ => {
                if i < t.len() {
                    t[i] = char::from(rng.random_range(0x20..0x7f_u8));
                }
            }
        }
    }
    t.into_iter().collect()
}

#[test]
fn mutated_ron_files_never_panic_or_allocate_wildly() {
    let calib = std::fs::read_to_string(repo("calib/example-waf.ron")).unwrap();
    let scenes: Vec<(PathBuf, String)> = std::fs::read_dir(repo("tests/scenes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .map(|p| {
            let t = std::fs::read_to_string(&p).unwrap();
            (p, t)
        })
        .collect();
    assert!(!scenes.is_empty());
    let views = ron::ser::to_string_pretty(
        &fovea::view::ViewConfig::default(),
        ron::ser::PrettyConfig::default(),
    )
    .unwrap();
    fovea::view::parse_config(&views).expect("the default view set round-trips");
    run_cases("ron", cases(4000), |rng| match rng.random_range(0..3) {
        0 => {
            let t = mutate_text(rng, &calib);
            let _ = fovea::calib::Calibration::from_ron(&t, Path::new("fuzz-calib.ron"));
            format!("calibration {t:?}")
        }
        1 => {
            let (path, text) = &scenes[rng.random_range(0..scenes.len())];
            let t = mutate_text(rng, text);
            let _ = fovea::sim::Scene::parse(&t, path);
            format!("scene {} {t:?}", path.display())
        }
        _ => {
            let t = mutate_text(rng, &views);
            let _ = fovea::view::parse_config(&t);
            format!("view set {t:?}")
        }
    });
}

/// The daemon's config (`fovea::daemon::config::check`, what `fovea daemon --check` and a
/// SIGHUP reload run): the commented example of `systemd/`, pointed at the bundled
/// recording, a small view set and the bundled calibration, mutated.
#[cfg(feature = "daemon")]
#[test]
fn mutated_daemon_configs_never_panic_or_allocate_wildly() {
    let dir = scratch("daemon");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("views.ron"),
        "ViewConfig(views: [(kind: Fovea(size: Some(32))), (name: Some(\"small\"), kind: Fovea(size: Some(16)))])",
    )
    .unwrap();
    let example = std::fs::read_to_string(repo("systemd/fovea.ron")).unwrap();
    let base = example
        .replace(
            "source: \"v4l2:/dev/fovea-head\"",
            &format!(
                "source: \"replay:{}\"",
                repo("recordings/sim-waf-checkerboard-1280x960.mcap").display()
            ),
        )
        .replace(
            "calibration: \"example-waf.ron\"",
            &format!(
                "calibration: \"{}\"",
                repo("calib/example-waf.ron").display()
            ),
        )
        .replace("views: None", "views: Some(\"views.ron\")")
        .replace("\"/var/lib/fovea/recordings\"", "\"rec\"");
    let path = dir.join("fovea.ron");
    std::fs::write(&path, &base).unwrap();
    fovea::daemon::config::check(&path, &[]).expect("the example, pointed here, is valid");
    run_cases("daemon config", cases(600), |rng| {
        let t = mutate_text(rng, &base);
        std::fs::write(&path, &t).unwrap();
        let _ = fovea::daemon::config::check(&path, &[]);
        format!("daemon config {t:?}")
    });
}
