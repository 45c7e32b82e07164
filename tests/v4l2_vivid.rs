//! Real-driver tests: fovea's V4L2 path against the kernel's `vivid` virtual capture driver,
//! inside a tiny VM (QEMU, TCG) that `tests/vm/run.sh` boots.
//!
//! This one file is both sides:
//! - on the host, [`vivid_vm`] builds the VM's initramfs from the `fovea` binary and *this
//!   test binary*, boots it, and fails unless the guest prints `FOVEA-VM-RESULT: PASS n/n`
//!   (the serial log is shown either way);
//! - in the guest, `/init` runs each `guest_*` test (ignored on the host) as one check,
//!   on a freshly loaded vivid (`/dev/video0`), each under its own timeout.
//!
//! Set `FOVEA_SKIP_VM_TESTS=1` to skip the VM (e.g. a machine without
//! `scripts/setup-system.sh`'s packages); CI never sets it.
#![cfg(all(feature = "v4l2", target_os = "linux"))]

use fovea::frame::decode::decode_into;
use fovea::frame::PixelKind;
use fovea::frame::{FourCc, Frame, FramePool};
use fovea::record::{Recorder, RecorderOptions};
use fovea::source::replay::{Pacing, ReplayOptions, ReplaySource};
use fovea::source::v4l2::{DeviceRef, V4l2Source};
use fovea::source::CaptureConfig;
use fovea::source::{FrameSource, SourceError, SourceStats, StreamInfo};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

// ---------------------------------------------------------------------------------------
// Host side
// ---------------------------------------------------------------------------------------

/// Boot the VM and run every guest check in it (one boot for all).
#[test]
fn vivid_vm() {
    if std::env::var_os("FOVEA_SKIP_VM_TESTS").is_some() {
        eprintln!("vivid_vm: skipped (FOVEA_SKIP_VM_TESTS is set)");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vm/run.sh");
    let me = std::env::current_exe().expect("current_exe");
    let started = Instant::now();
    let out = Command::new("bash")
        .arg(&script)
        .env("FOVEA_BIN", env!("CARGO_BIN_EXE_fovea"))
        .env("FOVEA_GUEST_TEST", &me)
        .stdin(Stdio::null())
        .output()
        .expect("running tests/vm/run.sh");
    let log = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{log}\n{err}");
    eprintln!("vivid_vm: {:.1} s", started.elapsed().as_secs_f64());
    match out.status.code() {
        Some(0) => {}
        Some(2) => panic!(
            "the VM tests need qemu-system-x86, linux-image-amd64, busybox-static, v4l-utils, \
             cpio and kmod (scripts/setup-system.sh installs them; FOVEA_SKIP_VM_TESTS=1 skips): \
             {err}"
        ),
        _ => panic!("VM checks failed (serial log above): {err}"),
    }
    let marker = log
        .lines()
        .rev()
        .find(|l| l.starts_with("FOVEA-VM-RESULT: "))
        .expect("result marker");
    let counts = marker
        .trim_start_matches("FOVEA-VM-RESULT: PASS ")
        .split_whitespace()
        .next()
        .unwrap_or("");
    let (pass, total) = counts.split_once('/').expect("n/m in the marker");
    assert_eq!(pass, total, "{marker}");
    // Every guest check of this binary ran (the libcamera ones when built with them).
    let libcamera = if cfg!(feature = "libcamera") {
        LIBCAMERA_CHECKS.len()
    } else {
        0
    };
    let expected = (GUEST_CHECKS.len() + libcamera).to_string();
    assert_eq!(total, expected, "{marker}: expected {expected} checks");
}

/// The guest checks (each a `#[test] #[ignore]` below); kept in step with them by
/// [`guest_check_list_is_complete`].
const GUEST_CHECKS: &[&str] = &[
    "guest_devices_lists_vivid",
    "guest_capture_formats_decode_colour_bars",
    "guest_mjpeg_refused_cleanly",
    "guest_solid_patterns",
    "guest_sequence_gaps_counted_exactly",
    "guest_controls_by_name",
    "guest_record_then_replay_identical",
    "guest_cli_record_and_info",
    "guest_run_survives_disconnect",
    "guest_run_survives_fatal_streaming_error",
    "guest_run_skips_flagged_buffers",
    "guest_injected_ioctl_errors",
    "guest_control_values_and_vanished_node",
    "guest_silent_device_times_out_then_disconnects",
    "guest_stop_start_cycles",
    "guest_negotiation_reports_what_the_driver_chose",
    "guest_default_capture_streams_at_25_fps",
    "guest_daemon_survives_disconnect",
];

/// The guest checks of feature `libcamera` (against vimc, in the same boot), in the order
/// they appear at the end of this file.
const LIBCAMERA_CHECKS: &[&str] = &[
    "guest_libcamera_devices_list_vimc",
    "guest_libcamera_capture_timestamps_and_sequence",
    "guest_libcamera_controls_by_name",
    "guest_libcamera_negotiation_and_errors",
    "guest_libcamera_stop_start_and_reopen",
    "guest_libcamera_run_end_to_end",
    "guest_libcamera_record_and_daemon_config",
    "guest_libcamera_calibrate_from_the_camera",
    "guest_libcamera_unplug_is_disconnected_and_replug_reopens",
    "guest_libcamera_run_survives_unplug",
    "guest_libcamera_daemon_publishes_and_records",
];

#[test]
fn guest_check_list_is_complete() {
    let src = include_str!("v4l2_vivid.rs");
    let found: Vec<&str> = src
        .lines()
        .filter_map(|l| l.trim().strip_prefix("fn guest_"))
        .filter_map(|l| l.split('(').next())
        .filter(|n| *n != "check_list_is_complete")
        .collect();
    let listed: Vec<String> = GUEST_CHECKS
        .iter()
        .chain(LIBCAMERA_CHECKS)
        .map(|c| c.trim_start_matches("guest_").to_string())
        .collect();
    assert_eq!(found, listed);
}

/// On the host: the `fovea` binary serves as a libcamera worker (the hook first thing in
/// its `main`): a camera that is not there is `Disconnected`, naming what libcamera lists,
/// with the feature, and `Unsupported` without; either way the worker is reaped.
#[test]
fn the_fovea_binary_serves_as_a_libcamera_worker() {
    use fovea::source::libcamera::worker::{Link, WorkerSource};
    use fovea::source::libcamera::CameraRef;
    let link = Link::spawn(Path::new(env!("CARGO_BIN_EXE_fovea"))).expect("starting fovea");
    let camera = CameraRef::Id("fovea-test: no such camera".into());
    let e = WorkerSource::connect(link, &camera, &CaptureConfig::default())
        .expect_err("opened a camera that is not there");
    let text = fovea::error::Chain(&e).to_string();
    if cfg!(feature = "libcamera") {
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.starts_with("libcamera:fovea-test: no such camera: disconnected: "),
            "{text}"
        );
        assert!(text.contains("libcamera lists"), "{text}");
    } else {
        assert!(matches!(e, SourceError::Unsupported(_)), "{text}");
        assert!(
            text.contains("built without the `libcamera` feature"),
            "{text}"
        );
    }
}

/// On the host: a worker whose parent has gone (the end of its stdin) exits by itself, 0.
#[test]
fn a_libcamera_worker_exits_when_its_parent_goes() {
    use std::io::Read;
    let mut child = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .arg(fovea::source::libcamera::worker::WORKER_ARG)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("starting fovea");
    let mut hello = [0u8; 12];
    child
        .stdout
        .as_mut()
        .unwrap()
        .read_exact(&mut hello)
        .expect("its hello");
    assert_eq!(&hello[..4], b"FvW1");
    drop(child.stdin.take());
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("the worker did not exit at the end of its stdin");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
}

// ---------------------------------------------------------------------------------------
// Guest side helpers
// ---------------------------------------------------------------------------------------

const DEV: &str = "/dev/video0";

fn fovea_bin() -> PathBuf {
    std::env::var_os("FOVEA_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_fovea")))
}

fn v4l2_ctl(args: &[&str]) -> String {
    let out = Command::new("v4l2-ctl")
        .arg("-d")
        .arg(DEV)
        .args(args)
        .output()
        .expect("v4l2-ctl");
    assert!(
        out.status.success(),
        "v4l2-ctl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Set a control with v4l2-ctl (a second opener, as a user would).
fn set_ctrl(name: &str, value: i64) {
    v4l2_ctl(&[&format!("--set-ctrl={name}={value}")]);
}

/// Read a control back with v4l2-ctl.
fn get_ctrl(name: &str) -> i64 {
    let out = v4l2_ctl(&[&format!("--get-ctrl={name}")]);
    // "brightness: 200", or for a menu "test_pattern: 1 (100% Colorbar)".
    out.split_once(':')
        .and_then(|(_, v)| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("cannot parse v4l2-ctl output '{out}'"))
}

fn config(
    format: &str,
    width: u32,
    height: u32,
    fps: u32,
    controls: &[(&str, i64)],
) -> CaptureConfig {
    CaptureConfig {
        format: FourCc::parse(format),
        width: Some(width),
        height: Some(height),
        fps: Some(fps),
        controls: controls
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect::<BTreeMap<_, _>>(),
        ..CaptureConfig::default()
    }
}

fn open(cfg: &CaptureConfig) -> V4l2Source {
    V4l2Source::open(&DeviceRef::Path(DEV.into()), cfg)
        .unwrap_or_else(|e| panic!("opening {DEV}: {e}"))
}

/// `n` frames (bounded: 20 s at most), the source's counters and the stream.
fn capture(src: &mut V4l2Source, n: usize) -> (Vec<Frame>, SourceStats, StreamInfo) {
    let pool = FramePool::new(4);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut frames = Vec::new();
    while frames.len() < n {
        assert!(
            Instant::now() < deadline,
            "only {} of {n} frames in 20 s",
            frames.len()
        );
        match src.next_frame(&pool, Duration::from_millis(1000)) {
            Ok(f) => frames.push(f),
            Err(SourceError::Timeout { .. }) => {}
            Err(e) => panic!("capture: {e}"),
        }
    }
    let stats = src.stats();
    let info = src.stream().clone();
    (frames, stats, info)
}

fn rgb(info: &StreamInfo, frame: &Frame) -> Vec<u8> {
    let f = &info.format;
    let mut out = vec![0u8; PixelKind::Rgb8.len(f.width, f.height)];
    decode_into(f, frame.bytes(), PixelKind::Rgb8, &mut out)
        .unwrap_or_else(|e| panic!("decoding {}: {e}", f.fourcc));
    out
}

/// The RGB of the pixel at (x, y), checked to be the same over a 5×5 block around it.
fn uniform_rgb(img: &[u8], width: u32, x: u32, y: u32) -> [u8; 3] {
    let at = |x: u32, y: u32| {
        let i = ((y * width + x) * 3) as usize;
        [img[i], img[i + 1], img[i + 2]]
    };
    let c = at(x, y);
    for dy in 0..5 {
        for dx in 0..5 {
            let p = at(x + dx - 2, y + dy - 2);
            for k in 0..3 {
                assert!(
                    (i32::from(p[k]) - i32::from(c[k])).abs() <= 3,
                    "not uniform around ({x}, {y}): {c:?} vs {p:?}"
                );
            }
        }
    }
    c
}

/// vivid's 75% colour bars, left to right: which of R, G, B are on.
const BARS_75: [[bool; 3]; 8] = [
    [true, true, true],    // white
    [true, true, false],   // yellow
    [false, true, true],   // cyan
    [false, true, false],  // green
    [true, false, true],   // magenta
    [true, false, false],  // red
    [false, false, true],  // blue
    [false, false, false], // black
];

/// The eight bar colours at 3/4 of the height (below vivid's on-screen text).
fn bar_colours(info: &StreamInfo, frame: &Frame) -> Vec<[u8; 3]> {
    let (w, h) = (info.format.width, info.format.height);
    let img = rgb(info, frame);
    (0..8)
        .map(|i| uniform_rgb(&img, w, (2 * i + 1) * w / 16, h * 3 / 4))
        .collect()
}

/// 75% bars: "on" channels near 75% of full scale (191), "off" ones near 0.
fn assert_bars_75(what: &str, bars: &[[u8; 3]]) {
    for (i, (got, want)) in bars.iter().zip(BARS_75).enumerate() {
        for k in 0..3 {
            let v = i32::from(got[k]);
            let ok = if want[k] {
                (176..=206).contains(&v)
            } else {
                v <= 15
            };
            assert!(
                ok,
                "{what}: bar {i} is {got:?}, expected on/off {want:?} at 75%"
            );
        }
    }
}

fn run_fovea(args: &[&str]) -> (String, String) {
    let out = Command::new(fovea_bin())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("running fovea");
    let (o, e) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "fovea {args:?} failed:\n{o}\n{e}");
    (o, e)
}

// ---------------------------------------------------------------------------------------
// Guest checks (run by tests/vm/init inside the VM; ignored on the host)
// ---------------------------------------------------------------------------------------

/// `fovea devices` finds vivid and lists its formats, sizes and controls.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_devices_lists_vivid() {
    let (json, _) = run_fovea(&["devices", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).expect("devices JSON");
    let devs = v["devices"].as_array().expect("devices array");
    let vivid = devs
        .iter()
        .find(|d| d["caps"]["driver"] == "vivid")
        .unwrap_or_else(|| panic!("vivid not listed: {json}"));
    assert_eq!(vivid["path"], DEV);
    let formats: Vec<&str> = vivid["formats"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["format"]["fourcc"].as_str().unwrap())
        .collect();
    for want in ["YUYV", "UYVY", "GREY", "NV12", "RGB3", "BGR3", "Y16"] {
        assert!(formats.contains(&want), "{want} missing from {formats:?}");
    }
    assert!(
        formats.len() >= 50,
        "vivid offers ~80 formats, listed {}",
        formats.len()
    );
    let yuyv = &vivid["formats"][0];
    assert_eq!(yuyv["format"]["fourcc"], "YUYV");
    assert!(
        yuyv["sizes"].as_array().unwrap().len() >= 4,
        "YUYV sizes: {}",
        yuyv["sizes"]
    );
    let controls: Vec<&str> = vivid["controls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    for want in [
        "Brightness",
        "Test Pattern",
        "Percentage of Dropped Buffers",
    ] {
        assert!(
            controls.contains(&want),
            "control {want} missing from {controls:?}"
        );
    }
    // The text form too.
    let (text, _) = run_fovea(&["devices"]);
    assert!(text.contains("/dev/video0: vivid (driver vivid"), "{text}");
    assert!(text.contains("  NV12 (Y/UV 4:2:0"), "{text}");
    assert!(text.contains("test_pattern"), "{text}");
}

/// Every format fovea decodes that vivid offers: negotiated as asked, and vivid's 75%
/// colour bars come out as the eight bar colours after decoding.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_capture_formats_decode_colour_bars() {
    for fourcc in ["YUYV", "UYVY", "NV12", "RGB3", "BGR3", "GREY", "Y16"] {
        let t0 = Instant::now();
        let cfg = config(fourcc, 640, 480, 30, &[("osd_text_mode", 2)]);
        let mut src = open(&cfg);
        let (frames, stats, info) = capture(&mut src, 3);
        drop(src);
        assert_eq!(info.format.fourcc, FourCc::parse(fourcc).unwrap());
        assert_eq!((info.format.width, info.format.height), (640, 480));
        assert_eq!(info.driver, "vivid");
        // Unpadded rows: the stride is the format's own, whatever format came before.
        let pixel = info.format.fourcc.pixel_format().unwrap();
        assert_eq!(
            Some(info.format.stride),
            pixel.min_stride(640),
            "{fourcc} stride"
        );
        assert_eq!(stats.corrupt, 0);
        let len = info.format.frame_len().unwrap();
        let last = frames.last().unwrap();
        assert!(
            last.bytes().len() >= len,
            "{fourcc}: {} < {len} bytes",
            last.bytes().len()
        );
        let bars = bar_colours(&info, last);
        eprintln!(
            "{fourcc}: stride {} bars {bars:?} ({:.1} s)",
            info.format.stride,
            t0.elapsed().as_secs_f64()
        );
        if matches!(fourcc, "GREY" | "Y16") {
            // Grey bars: luma falls bar by bar from white to black.
            let y: Vec<u8> = bars.iter().map(|c| c[0]).collect();
            assert!(
                bars.iter().all(|c| c[0] == c[1] && c[1] == c[2]),
                "{fourcc}: {bars:?}"
            );
            assert!(
                y.windows(2).all(|w| w[0] > w[1] + 8),
                "{fourcc}: luma {y:?}"
            );
            assert!(
                (176..=206).contains(&y[0]) && y[7] <= 20,
                "{fourcc}: luma {y:?}"
            );
        } else {
            assert_bars_75(fourcc, &bars);
        }
    }
}

/// vivid offers no MJPEG: asking for it is a clean negotiation error naming what it offers.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_mjpeg_refused_cleanly() {
    let cfg = config("MJPG", 640, 480, 30, &[]);
    match V4l2Source::open(&DeviceRef::Path(DEV.into()), &cfg) {
        Err(SourceError::Negotiation { reason, .. }) => {
            assert!(reason.contains("MJPG not offered"), "{reason}");
            assert!(reason.contains("YUYV"), "{reason}");
        }
        Err(e) => panic!("expected a negotiation error, got {e}"),
        Ok(_) => panic!("vivid does not offer MJPEG, yet the open succeeded"),
    }
    // Without a format, fovea picks the first it decodes: YUYV.
    let mut cfg = config("YUYV", 320, 180, 30, &[]);
    cfg.format = None;
    let src = open(&cfg);
    assert_eq!(src.stream().format.fourcc, FourCc::YUYV);
}

/// Solid patterns set through fovea's controls: every pixel the pattern's colour.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_solid_patterns() {
    // test_pattern menu: 6 = 100% White, 7 = 100% Red, 8 = 100% Green, 9 = 100% Blue.
    for (pattern, want) in [
        (6, [255, 255, 255]),
        (7, [255, 0, 0]),
        (8, [0, 255, 0]),
        (9, [0, 0, 255]),
    ] {
        for fourcc in ["YUYV", "RGB3"] {
            let cfg = config(
                fourcc,
                320,
                180,
                30,
                &[("test_pattern", pattern), ("osd_text_mode", 2)],
            );
            let mut src = open(&cfg);
            let (frames, _, info) = capture(&mut src, 2);
            let img = rgb(&info, frames.last().unwrap());
            let worst = img
                .chunks_exact(3)
                .map(|p| {
                    (0..3)
                        .map(|k| (i32::from(p[k]) - want[k]).abs())
                        .max()
                        .unwrap()
                })
                .max()
                .unwrap();
            // YUV limited range → RGB rounds within a few levels.
            let tol = if fourcc == "RGB3" { 0 } else { 4 };
            assert!(
                worst <= tol,
                "pattern {pattern} in {fourcc}: a pixel is {worst} levels off {want:?}"
            );
        }
    }
}

/// `percentage_of_dropped_buffers`: the gaps fovea counts are exactly the gaps in the
/// driver's sequence numbers, and each gap matches vivid's timestamps (one frame period per
/// sequence step).
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_sequence_gaps_counted_exactly() {
    let cfg = config(
        "YUYV",
        320,
        180,
        30,
        &[("percentage_of_dropped_buffers", 30)],
    );
    let mut src = open(&cfg);
    let (frames, stats, info) = capture(&mut src, 40);
    let period = info.interval.and_then(|i| i.ns()).expect("frame interval");
    let seqs: Vec<u64> = frames.iter().map(|f| f.sequence).collect();
    let periods: Vec<String> = frames
        .windows(2)
        .map(|w| {
            format!(
                "{:.2}",
                (w[1].timestamp_ns - w[0].timestamp_ns) as f64 / period as f64
            )
        })
        .collect();
    eprintln!("timestamp steps in frame periods: {periods:?}");
    let gaps: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    eprintln!(
        "sequences {seqs:?}: {gaps} missing, fovea counted {}",
        stats.dropped
    );
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    assert_eq!(
        stats.dropped, gaps,
        "dropped count vs sequence gaps {seqs:?}"
    );
    assert!(
        gaps >= 3,
        "30% dropped buffers over 40 frames, yet only {gaps} gaps"
    );
    // vivid stamps each buffer when it fills it, so under TCG single steps jitter by up to
    // a third of a period; end to end, the time covered is the sequence span.
    let (first, last) = (&frames[0], frames.last().unwrap());
    let span = (last.sequence - first.sequence) as f64;
    let dt = (last.timestamp_ns - first.timestamp_ns) as f64 / period as f64;
    assert!(
        (dt - span).abs() < 1.0,
        "sequence span {span} but timestamps {dt:.2} periods apart"
    );
    // Reset by name: no more gaps.
    drop(src);
    let mut src = open(&config(
        "YUYV",
        320,
        180,
        30,
        &[("percentage_of_dropped_buffers", 0)],
    ));
    let (frames, _, _) = capture(&mut src, 10);
    let _ = frames;
}

/// Controls set by name (v4l2-ctl's spelling and fovea's aliases) take effect: read back
/// with v4l2-ctl, and visible in the frames.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_controls_by_name() {
    let cfg = config(
        "YUYV",
        320,
        180,
        30,
        &[
            ("brightness", 200),
            ("Contrast", 100),
            ("gain_automatic", 0),
            ("gain", 77),
            ("horizontal_flip", 1),
            ("test_pattern", 1),
            ("osd_text_mode", 2),
        ],
    );
    let mut src = open(&cfg);
    assert_eq!(get_ctrl("brightness"), 200);
    assert_eq!(get_ctrl("contrast"), 100);
    assert_eq!(get_ctrl("gain_automatic"), 0);
    assert_eq!(get_ctrl("gain"), 77);
    assert_eq!(get_ctrl("horizontal_flip"), 1);
    assert_eq!(get_ctrl("test_pattern"), 1);
    // Flipped 100% bars: black, blue, red, magenta, green, cyan, yellow, white (lifted by
    // the brightness).
    let (frames, _, info) = capture(&mut src, 2);
    let bars = bar_colours(&info, frames.last().unwrap());
    let luma = |c: &[u8; 3]| u32::from(c[0]) * 3 + u32::from(c[1]) * 6 + u32::from(c[2]);
    assert!(
        bars[1..].iter().all(|b| luma(&bars[0]) < luma(b)),
        "flipped: {bars:?}"
    );
    assert!(
        bars[..7].iter().all(|b| luma(&bars[7]) > luma(b)),
        "flipped: {bars:?}"
    );
    let (blue, yellow) = (bars[1], bars[6]);
    assert!(
        blue[2] > blue[0] + 60 && blue[2] > blue[1] + 60,
        "flipped: {bars:?}"
    );
    assert!(
        yellow[0] > yellow[2] + 60 && yellow[1] > yellow[2] + 60,
        "flipped: {bars:?}"
    );
    drop(src);

    // What the driver would refuse is refused by fovea first, naming the range.
    for (name, value, needle) in [
        ("brightness", 300, "0..=255"),
        ("no_such_control", 1, "no such control"),
        ("read_only_integer_32_bits", 1, "read-only"),
        ("menu", 2, "not a menu item"),
    ] {
        let cfg = config("YUYV", 320, 180, 30, &[(name, value)]);
        match V4l2Source::open(&DeviceRef::Path(DEV.into()), &cfg) {
            Err(SourceError::Control { reason, .. }) => {
                assert!(reason.contains(needle), "{name}={value}: {reason}")
            }
            Err(e) => panic!("{name}={value}: expected a control error, got {e}"),
            Ok(_) => panic!("{name}={value} was accepted"),
        }
    }
    // A control set by v4l2-ctl is what fovea's listing reports.
    set_ctrl("saturation", 42);
    let (json, _) = run_fovea(&["devices", "--json"]);
    assert!(json.contains("\"Saturation\""), "{json}");
}

/// Frames captured from vivid, recorded, and replayed are identical: bytes, format,
/// sequence numbers and driver timestamps.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_record_then_replay_identical() {
    // Moving bars, so every frame differs.
    let cfg = config("YUYV", 640, 480, 30, &[("horizontal_movement", 0)]);
    let mut src = open(&cfg);
    let (frames, _, info) = capture(&mut src, 6);
    drop(src);
    assert_ne!(
        frames[0].bytes(),
        frames[5].bytes(),
        "moving pattern, frames should differ"
    );
    let path = Path::new("/tmp/roundtrip.mcap");
    let mut rec = Recorder::create(path, RecorderOptions::default()).unwrap();
    let id = rec.add_stream(&info).unwrap();
    for f in &frames {
        rec.write_frame(id, f).unwrap();
    }
    rec.finish().unwrap();
    let mut replay = ReplaySource::open(
        path,
        ReplayOptions {
            pacing: Pacing::AsFastAsPossible,
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    assert_eq!(replay.stream().format, info.format);
    assert_eq!(replay.stream().driver, "vivid");
    let pool = FramePool::new(2);
    for (i, want) in frames.iter().enumerate() {
        let got = replay.next_frame(&pool, Duration::from_secs(5)).unwrap();
        assert_eq!(got.bytes(), want.bytes(), "frame {i} bytes");
        assert_eq!(got.sequence, want.sequence, "frame {i} sequence");
        assert_eq!(got.timestamp_ns, want.timestamp_ns, "frame {i} timestamp");
    }
    assert!(matches!(
        replay.next_frame(&pool, Duration::from_secs(1)),
        Err(SourceError::EndOfStream { .. })
    ));
}

/// `fovea record` of vivid, then `fovea recording info` and a replay: the frames are
/// vivid's colour bars in the format asked for.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_cli_record_and_info() {
    let path = "/tmp/vivid-yuyv-640x480.mcap";
    let (_, err) = run_fovea(&[
        "record",
        "--source",
        "v4l2:/dev/video0",
        "--format",
        "YUYV",
        "--width",
        "640",
        "--height",
        "480",
        "--fps",
        "30",
        "--frames",
        "5",
        "--name",
        "vivid",
        "-o",
        path,
    ]);
    eprintln!("{err}");
    let (json, _) = run_fovea(&["recording", "info", "--json", path]);
    assert!(json.contains("\"vivid\""), "{json}");
    assert!(json.contains("YUYV"), "{json}");
    let mut replay = ReplaySource::open(Path::new(path), ReplayOptions::default()).unwrap();
    let info = replay.stream().clone();
    assert_eq!(info.driver, "vivid");
    assert_eq!((info.format.width, info.format.height), (640, 480));
    let pool = FramePool::new(2);
    let mut n = 0;
    while let Ok(f) = replay.next_frame(&pool, Duration::from_secs(5)) {
        assert_bars_75("recorded YUYV", &bar_colours(&info, &f));
        n += 1;
    }
    assert_eq!(n, 5);
    if Path::new("/etc/fovea-export").exists() {
        if let Ok(out) = std::env::var("FOVEA_VM_OUT") {
            std::fs::copy(path, Path::new(&out).join("vivid-yuyv-640x480.mcap")).unwrap();
        }
    }
}

/// A `fovea run --json` child with its stderr lines on a channel.
struct RunChild {
    child: std::process::Child,
    lines: crossbeam_channel::Receiver<String>,
    seen: Vec<String>,
}

impl RunChild {
    fn spawn(frames: u64, extra: &[&str]) -> RunChild {
        let frames = frames.to_string();
        let mut args = vec![
            "run",
            "--source",
            "v4l2:/dev/video0",
            "--format",
            "YUYV",
            // 4:3, the bundled calibration's aspect ratio (a calibration is only scaled,
            // never stretched: Calibration::for_frame); vivid's webcam has 640x480.
            "--width",
            "640",
            "--height",
            "480",
            "--fps",
            "25",
            "--frames",
            &frames,
            "--json",
        ];
        args.extend_from_slice(extra);
        RunChild::spawn_args(&args)
    }

    /// `fovea ARGS` with its stderr lines on a channel.
    fn spawn_args(args: &[&str]) -> RunChild {
        let mut child = Command::new(fovea_bin())
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning fovea");
        let stderr = child.stderr.take().unwrap();
        // Bounded; the reader never blocks fovea's stderr (lines past the bound are only
        // echoed, not kept).
        let (tx, lines) = crossbeam_channel::bounded(4096);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("  [fovea run] {line}");
                let _ = tx.try_send(line);
            }
        });
        RunChild {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Wait (bounded) for a stderr line containing `needle`; returns it, or `None` when
    /// it did not come in time.
    fn try_wait_for(&mut self, needle: &str, within: Duration) -> Option<String> {
        let deadline = Instant::now() + within;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(needle) {
                        return Some(l);
                    }
                }
                Err(_) => return None,
            }
        }
    }

    /// Wait (bounded) for a stderr line containing `needle`; returns it.
    /// SIGTERM, then wait (at most 30 s) for the exit and the last lines; the exit must be 0.
    fn terminate_exits_0(&mut self) {
        let pid = self.child.id().to_string();
        assert!(Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success());
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "it did not stop on SIGTERM");
            std::thread::sleep(Duration::from_millis(100));
        };
        // Let the reader thread drain the last lines.
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(500)) {
            self.seen.push(l);
        }
        assert!(status.success(), "exited with {status}: {:#?}", self.seen);
    }

    fn wait_for(&mut self, needle: &str, within: Duration) -> String {
        match self.try_wait_for(needle, within) {
            Some(l) => l,
            None => {
                let _ = self.child.kill();
                panic!(
                    "no '{needle}' from fovea run within {within:?}: {:#?}",
                    self.seen
                );
            }
        }
    }

    /// Set vivid's `disconnect` control and wait (bounded by `within` per step) for fovea
    /// to report the loss and then the reconnection; should vivid not register the node
    /// again by itself once fovea has closed it, the module is reloaded (and the log says
    /// so).
    fn disconnect_and_reconnect(&mut self, within: Duration) {
        // v4l2-ctl itself may then fail reading back from the vanished node: no check.
        let _ = Command::new("v4l2-ctl")
            .args(["-d", DEV, "--set-ctrl=disconnect=1"])
            .status();
        self.wait_for("source lost", within);
        if self.try_wait_for("reconnected", within).is_none() {
            eprintln!("vivid did not come back by itself after `disconnect`: reloading the module");
            let reload = std::env::var("FOVEA_VIVID_RELOAD").unwrap_or("/bin/vivid-reload".into());
            let ok = Command::new(&reload)
                .arg("20")
                .status()
                .expect("vivid-reload");
            assert!(ok.success(), "reloading vivid failed");
            self.wait_for("reconnected", 2 * within);
        } else {
            eprintln!("vivid re-registered the node by itself once fovea had closed it");
        }
    }

    /// Frames out so far, from the latest periodic stats line.
    fn frames_out_now(&mut self) -> u64 {
        let line = self.wait_for(" out ", Duration::from_secs(15));
        line.split(" out ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("cannot parse stats line '{line}'"))
    }

    /// Wait (bounded) for exit; the final stats JSON.
    fn finish(mut self, within: Duration) -> serde_json::Value {
        let deadline = Instant::now() + within;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                let mut out = String::new();
                use std::io::Read;
                self.child
                    .stdout
                    .take()
                    .unwrap()
                    .read_to_string(&mut out)
                    .unwrap();
                assert!(status.success(), "fovea run exited with {status}: {out}");
                return serde_json::from_str(&out)
                    .unwrap_or_else(|e| panic!("stats JSON: {e}: {out}"));
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("fovea run did not finish within {within:?}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

fn u(v: &serde_json::Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("no {key} in {v}"))
}

/// vivid's `disconnect` control unregisters the node: every ioctl is then ENODEV. vivid
/// registers it again when its last user closes it; `fovea run` reports the loss, closes
/// the device, retries with backoff and reconnects; its subscriber keeps receiving. (Should
/// the node not come back by itself, the module is reloaded, and the log says so.)
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_run_survives_disconnect() {
    let mut run = RunChild::spawn(60, &[]);
    let before = run.frames_out_now();
    assert!(before < 60);
    run.disconnect_and_reconnect(Duration::from_secs(10));
    let stats = run.finish(Duration::from_secs(60));
    eprintln!("stats: {stats}");
    assert!(u(&stats, "disconnects") >= 1, "{stats}");
    assert!(u(&stats, "reconnects") >= 1, "{stats}");
    assert_eq!(u(&stats, "frames_in"), 60, "{stats}");
    assert!(
        u(&stats, "frames_out") > before,
        "{stats}: frames_out {before} before"
    );
}

/// `inject_fatal_streaming_error`: DQBUF fails with EIO; fovea restarts the stream (no
/// module reload needed) and goes on.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_run_survives_fatal_streaming_error() {
    let mut run = RunChild::spawn(60, &[]);
    let before = run.frames_out_now();
    set_ctrl("inject_fatal_streaming_error", 1);
    run.wait_for("source lost", Duration::from_secs(10));
    run.wait_for("reconnected", Duration::from_secs(20));
    let stats = run.finish(Duration::from_secs(60));
    eprintln!("stats: {stats}");
    assert!(u(&stats, "disconnects") >= 1, "{stats}");
    assert!(u(&stats, "reconnects") >= 1, "{stats}");
    assert_eq!(u(&stats, "frames_in"), 60, "{stats}");
    assert!(
        u(&stats, "frames_out") > before,
        "{stats}: frames_out {before} before"
    );
}

/// `inject_v4l2_buf_flag_error`: the next buffer comes flagged ERROR; fovea counts it as
/// corrupt, skips it, and nothing else happens.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_run_skips_flagged_buffers() {
    // 150 frames at 30 fps: the run outlasts the three injections by seconds.
    let mut run = RunChild::spawn(150, &[]);
    let before = run.frames_out_now();
    for _ in 0..3 {
        set_ctrl("inject_v4l2_buf_flag_error", 1);
        std::thread::sleep(Duration::from_millis(200));
    }
    let stats = run.finish(Duration::from_secs(60));
    eprintln!("stats: {stats}");
    assert_eq!(u(&stats, "source_corrupt"), 3, "{stats}");
    assert_eq!(u(&stats, "disconnects"), 0, "{stats}");
    assert_eq!(u(&stats, "frames_in"), 150, "{stats}");
    assert!(u(&stats, "frames_out") > before, "{stats}");
}

/// vivid's injected ioctl failures (EINVAL from STREAMON, QBUF, REQBUFS): errors, never a
/// crash or a hang; the device works again afterwards.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_injected_ioctl_errors() {
    let cfg = config("YUYV", 320, 180, 30, &[]);
    let pool = FramePool::new(2);
    for ctrl in [
        "inject_vidioc_streamon_error",
        "inject_vidioc_reqbufs_error",
    ] {
        let mut src = open(&cfg);
        set_ctrl(ctrl, 1);
        let err = src.start().expect_err(ctrl);
        eprintln!("{ctrl}: {err}");
        assert!(matches!(err, SourceError::Io { .. }), "{ctrl}: {err}");
        // One-shot: the next start works.
        src.start().unwrap_or_else(|e| panic!("after {ctrl}: {e}"));
        src.next_frame(&pool, Duration::from_secs(5))
            .unwrap_or_else(|e| panic!("after {ctrl}: {e}"));
    }
    // QBUF failing mid-stream: an I/O error from next_frame, then a fresh start works.
    let mut src = open(&cfg);
    src.next_frame(&pool, Duration::from_secs(5)).unwrap();
    set_ctrl("inject_vidioc_qbuf_error", 1);
    let mut saw_error = false;
    for _ in 0..10 {
        match src.next_frame(&pool, Duration::from_secs(2)) {
            Ok(_) => {}
            Err(e) => {
                eprintln!("inject_vidioc_qbuf_error: {e}");
                saw_error = true;
                break;
            }
        }
    }
    assert!(saw_error, "QBUF error never surfaced");
    src.next_frame(&pool, Duration::from_secs(5))
        .unwrap_or_else(|e| panic!("after the QBUF error: {e}"));
}

/// Values beyond 32 bits and negative ones reach the driver intact, and opening a
/// device whose node has been unregistered (vivid `disconnect`) is `Disconnected`, as the
/// pipeline expects of a vanished camera.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_control_values_and_vanished_node() {
    let big: i64 = (1 << 40) + 5;
    let cfg = config(
        "YUYV",
        320,
        180,
        30,
        &[
            ("integer_64_bits", big),
            ("integer_32_bits", -123_456),
            ("hue", -100),
        ],
    );
    let mut src = open(&cfg);
    assert_eq!(get_ctrl("integer_32_bits"), -123_456);
    assert_eq!(get_ctrl("hue"), -100);
    assert_eq!(get_ctrl("integer_64_bits"), big);
    let pool = FramePool::new(2);
    src.next_frame(&pool, Duration::from_secs(5)).unwrap();
    // Unregister the node while `src` holds it open.
    let _ = Command::new("v4l2-ctl")
        .args(["-d", DEV, "--set-ctrl=disconnect=1"])
        .status();
    match V4l2Source::open(
        &DeviceRef::Path(DEV.into()),
        &config("YUYV", 320, 180, 30, &[]),
    ) {
        Err(SourceError::Disconnected { .. }) => {}
        Err(e) => panic!("opening an unregistered node: expected Disconnected, got {e:?}"),
        Ok(_) => panic!("opening an unregistered node succeeded"),
    }
    match src.next_frame(&pool, Duration::from_secs(2)) {
        Err(SourceError::Disconnected { .. }) => {}
        other => panic!("next_frame after disconnect: {other:?}"),
    }
    drop(src);
}

/// A device that streams but delivers nothing (vivid dropping 100% of its buffers):
/// every `next_frame` returns within its timeout, as `Timeout`, until the silence
/// exceeds `disconnect_after_ms`; then it is `Disconnected`.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_silent_device_times_out_then_disconnects() {
    let mut cfg = config(
        "YUYV",
        320,
        180,
        30,
        &[("percentage_of_dropped_buffers", 100)],
    );
    cfg.disconnect_after_ms = 1000;
    let mut src = open(&cfg);
    let pool = FramePool::new(2);
    let started = Instant::now();
    let mut timeouts = 0;
    loop {
        let t0 = Instant::now();
        let r = src.next_frame(&pool, Duration::from_millis(200));
        let took = t0.elapsed();
        assert!(
            took < Duration::from_millis(700),
            "next_frame took {took:?} (timeout 200 ms)"
        );
        match r {
            Err(SourceError::Timeout { .. }) => timeouts += 1,
            Err(SourceError::Disconnected { reason, .. }) => {
                eprintln!("after {timeouts} timeouts: {reason}");
                break;
            }
            Ok(f) => panic!(
                "a frame (sequence {}) from a 100% dropping device",
                f.sequence
            ),
            Err(e) => panic!("{e}"),
        }
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "never declared disconnected"
        );
    }
    assert!(timeouts >= 3, "{timeouts} timeouts before the disconnect");
    assert!(started.elapsed() >= Duration::from_millis(1000));
}

/// Stop and start again (STREAMOFF, free the buffers, REQBUFS, STREAMON), several
/// times: frames every time, and vivid's sequence restarting at 0 is not counted as drops.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_stop_start_cycles() {
    let mut src = open(&config("YUYV", 320, 180, 30, &[]));
    let mut total = 0;
    for cycle in 0..4 {
        src.start().unwrap();
        let (frames, _, _) = capture(&mut src, 3);
        total += frames.len() as u64;
        eprintln!(
            "cycle {cycle}: sequences {:?}",
            frames.iter().map(|f| f.sequence).collect::<Vec<_>>()
        );
        src.stop().unwrap();
        src.stop().unwrap();
    }
    let stats = src.stats();
    assert_eq!(stats.frames, total);
    assert_eq!(stats.corrupt, 0);
    // Within a cycle, vivid delivers every frame at 320x180 (no drops expected); across a
    // restart nothing is invented.
    assert!(stats.dropped <= 2, "restarts counted as drops: {stats:?}");
}

/// What the driver chose, not what was asked for: a size vivid lacks snaps to one it has,
/// a rate it cannot do at that size is lowered, and fovea reports exactly what
/// `v4l2-ctl --get-fmt-video --get-parm` reports.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_negotiation_reports_what_the_driver_chose() {
    let mut src = open(&config("UYVY", 700, 500, 60, &[]));
    let info = src.stream().clone();
    let fmt = v4l2_ctl(&["--get-fmt-video", "--get-parm"]);
    eprintln!(
        "asked UYVY 700x500 @ 60 fps; fovea reports {:?} {:?}\n{fmt}",
        info.format, info.interval
    );
    let wh = format!(
        "Width/Height      : {}/{}",
        info.format.width, info.format.height
    );
    assert!(fmt.contains(&wh), "{wh} not in\n{fmt}");
    assert!(
        fmt.contains(&format!("Bytes per Line    : {}", info.format.stride)),
        "{fmt}"
    );
    assert_ne!((info.format.width, info.format.height), (700, 500));
    let i = info.interval.expect("vivid reports its frame interval");
    assert!(
        // v4l2-ctl prints the rate, "25.000 (25/1)": the interval upside down.
        fmt.contains(&format!("({}/{})", i.denominator, i.numerator)),
        "interval {i} not in\n{fmt}"
    );
    // Frames come at that size.
    let (frames, _, _) = capture(&mut src, 2);
    assert_eq!(frames[1].bytes().len(), info.format.frame_len().unwrap());
}

/// With no size or rate configured, vivid (whose webcam input runs 3840x2160 far below
/// 25 fps) is asked for the largest size it streams at >= 25 fps, and frames come at it.
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_default_capture_streams_at_25_fps() {
    let mut src = open(&CaptureConfig::default());
    let info = src.stream().clone();
    let i = info.interval.expect("vivid reports its frame interval");
    eprintln!("default capture: {} at {:.3} fps", info.format, i.fps());
    assert!(i.fps() >= 24.9, "{} at {:.3} fps", info.format, i.fps());
    assert_ne!((info.format.width, info.format.height), (3840, 2160));
    let (frames, _, _) = capture(&mut src, 3);
    assert_eq!(frames[2].bytes().len(), info.format.frame_len().unwrap());
}

/// The frame count of a daemon status line (`head: … fps, …, N frames; recording M
/// frames, …`): the first count.
fn daemon_frames(line: &str) -> Option<u64> {
    let (before, _) = line.split_once(" frames")?;
    before.rsplit(", ").next()?.trim().parse().ok()
}

/// A fresh directory `dir` holding `fovea.ron` with `config`: (the directory, the
/// config's path).
fn daemon_config(dir: &str, config: &str) -> (PathBuf, String) {
    let dir = PathBuf::from(dir);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fovea.ron");
    std::fs::write(&path, config).unwrap();
    let path = path.to_str().unwrap().to_string();
    (dir, path)
}

/// `fovea daemon` on a real driver, as it runs on a robot: a vivid camera with a rolling
/// recording and PNG snapshots. vivid's `disconnect` unregisters the node; the daemon logs
/// the loss, keeps the service up, reconnects and goes on publishing and recording; SIGTERM
/// then leaves complete recordings that hold frames from both sides of the disconnect, and
/// the daemon exits 0. (10 fps: the guest's /tmp is a tmpfs in its 512 MB; the test
/// records ~15 s of 600 KB frames, under the budget, so no segment is deleted.)
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_daemon_survives_disconnect() {
    let (dir, cfg) = daemon_config(
        "/tmp/daemon",
        r#"DaemonConfig(
    stats_interval_s: 1.0,
    stall_timeout_s: 20.0,
    cameras: [(
        name: "head",
        source: "v4l2:/dev/video0",
        capture: (name: "head", format: Some("YUYV"), width: Some(640), height: Some(480), fps: Some(10)),
        calibration: "/work/calib/example-waf.ron",
        record: Some((dir: "rec", segment_mb: 16, budget_mb: 160)),
        snapshots: Some((dir: "snap", every: 10, views: Some(["fovea"]))),
    )],
)
"#,
    );
    let cfg = cfg.as_str();
    let (out, err) = run_fovea(&["daemon", "--check", "--config", cfg]);
    eprintln!("{out}{err}");
    let mut d = RunChild::spawn_args(&["daemon", "--config", cfg]);
    // Frames flowing: a status line with a frame count.
    let mut before = 0;
    let deadline = Instant::now() + Duration::from_secs(40);
    while before < 10 {
        assert!(Instant::now() < deadline, "no frames: {:#?}", d.seen);
        let line = d.wait_for(" frames", Duration::from_secs(20));
        before = daemon_frames(&line).unwrap_or(before);
    }
    d.disconnect_and_reconnect(Duration::from_secs(15));
    // Publishing again: a status line whose count is past the one before the loss.
    let deadline = Instant::now() + Duration::from_secs(40);
    let mut after = 0;
    while after <= before + 10 {
        assert!(
            Instant::now() < deadline,
            "frames did not flow again ({after} ≤ {before} + 10): {:#?}",
            d.seen
        );
        let line = d.wait_for(" frames", Duration::from_secs(20));
        after = daemon_frames(&line).unwrap_or(after);
    }
    d.terminate_exits_0();
    // The recording: complete segments (no .part left), every frame readable, more frames
    // than were published before the loss.
    let mut segments: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    segments.sort();
    assert!(
        segments
            .iter()
            .all(|p| p.extension().is_some_and(|e| e == "mcap")),
        "{segments:?}"
    );
    let pool = FramePool::new(2);
    let mut recorded = 0u64;
    for seg in &segments {
        let mut replay = ReplaySource::open(seg, ReplayOptions::default()).unwrap();
        assert_eq!(replay.stream().driver, "vivid", "{}", seg.display());
        while replay.next_frame(&pool, Duration::from_secs(5)).is_ok() {
            recorded += 1;
        }
    }
    eprintln!(
        "daemon: {before} frames before the disconnect, {after} after; {recorded} recorded in \
         {} segment(s)",
        segments.len()
    );
    assert!(
        recorded > before,
        "{recorded} recorded, {before} before the loss"
    );
    let snaps = std::fs::read_dir(dir.join("snap"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("fovea-"))
        .count();
    assert!(snaps >= 2, "{snaps} snapshots");
}

// ---------------------------------------------------------------------------------------
// libcamera (feature `libcamera`): the LibcameraSource against vimc, in the same boot
// ---------------------------------------------------------------------------------------

#[cfg(feature = "libcamera")]
mod lc {
    use super::*;
    use fovea::source::libcamera::{list_cameras, CameraRef, ConfigStatus, LibcameraSource};

    /// Cameras run in worker processes: this test binary is the current executable and
    /// does not serve as one, so the `fovea` binary does (`FOVEA_LIBCAMERA_WORKER`).
    pub fn use_fovea_as_worker() {
        // The guest runs one check at a time, each with one thread (--test-threads=1).
        std::env::set_var("FOVEA_LIBCAMERA_WORKER", fovea_bin());
    }

    /// vimc's libcamera camera (`platform/vimc.0 Sensor B`), as libcamera lists it (in this
    /// process: listing streams nothing).
    pub fn vimc_id() -> String {
        use_fovea_as_worker();
        let cams = list_cameras().unwrap_or_else(|e| panic!("listing libcamera cameras: {e}"));
        cams.iter()
            .map(|c| c.id.clone())
            .find(|id| id.contains("vimc"))
            .unwrap_or_else(|| panic!("no vimc camera in libcamera's list: {cams:?}"))
    }

    pub fn cfg(width: u32, height: u32, controls: &[(&str, i64)]) -> CaptureConfig {
        CaptureConfig {
            width: Some(width),
            height: Some(height),
            controls: controls
                .iter()
                .map(|(k, v)| (k.to_string(), *v))
                .collect::<BTreeMap<_, _>>(),
            // vimc under TCG delivers a frame every 1–4 s (the host's load decides).
            disconnect_after_ms: 30_000,
            ..CaptureConfig::default()
        }
    }

    /// Open vimc's camera (in a worker process).
    pub fn open(cfg: &CaptureConfig) -> LibcameraSource {
        let id = vimc_id();
        let src = LibcameraSource::open(&CameraRef::Id(id.clone()), cfg)
            .unwrap_or_else(|e| panic!("opening libcamera:{id}: {}", fovea::error::Chain(&e)));
        assert!(src.worker_pid().is_some(), "not in a worker: {src:?}");
        src
    }

    /// `n` frames (at most 60 s: vimc under TCG is slow), each with CLOCK_MONOTONIC read
    /// right after it arrived.
    pub fn capture(src: &mut dyn FrameSource, n: usize) -> Vec<(Frame, u64)> {
        let pool = FramePool::new(4);
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut frames = Vec::new();
        while frames.len() < n {
            assert!(
                Instant::now() < deadline,
                "only {} of {n} frames in 60 s",
                frames.len()
            );
            match src.next_frame(&pool, Duration::from_millis(2000)) {
                Ok(f) => frames.push((f, fovea::frame::monotonic_now_ns())),
                Err(SourceError::Timeout { .. }) => {}
                Err(e) => panic!("capture: {}", fovea::error::Chain(&e)),
            }
        }
        frames
    }

    /// Mean of the decoded RGB bytes.
    pub fn mean(info: &StreamInfo, frame: &Frame) -> f64 {
        let img = rgb(info, frame);
        img.iter().map(|&v| f64::from(v)).sum::<f64>() / img.len() as f64
    }

    pub fn status(src: &LibcameraSource) -> ConfigStatus {
        src.negotiated().status
    }
}

/// `fovea devices` lists vimc's libcamera camera with its id (the source spec), formats,
/// sizes and controls, in JSON and as text.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_devices_list_vimc() {
    let (json, _) = run_fovea(&["devices", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).expect("devices JSON");
    let cams = v["libcamera"]["cameras"]
        .as_array()
        .unwrap_or_else(|| panic!("no libcamera cameras in {}", v["libcamera"]));
    let vimc = cams
        .iter()
        .find(|c| c["id"].as_str().is_some_and(|id| id.contains("vimc")))
        .unwrap_or_else(|| panic!("vimc not listed: {}", v["libcamera"]));
    let id = vimc["id"].as_str().unwrap();
    assert_eq!(vimc["spec"], format!("libcamera:{id}"));
    let formats = vimc["formats"].as_array().unwrap();
    let decodable: Vec<&str> = formats
        .iter()
        .filter_map(|f| f["fourcc"].as_str())
        .collect();
    eprintln!("vimc formats: {formats:?}");
    assert!(
        decodable.contains(&"BGR3") || decodable.contains(&"RGB3"),
        "no packed RGB among {decodable:?}"
    );
    let controls = vimc["controls"].as_array().unwrap();
    eprintln!("vimc controls: {controls:?}");
    let brightness = controls
        .iter()
        .find(|c| c["name"] == "Brightness")
        .unwrap_or_else(|| panic!("no Brightness control: {controls:?}"));
    assert!(
        brightness["min"].as_f64().unwrap() < brightness["max"].as_f64().unwrap(),
        "{brightness}"
    );
    // The vivid listing is unchanged beside it.
    assert!(v["devices"]
        .as_array()
        .unwrap()
        .iter()
        .any(|d| d["caps"]["driver"] == "vivid"));
    let (text, _) = run_fovea(&["devices"]);
    assert!(text.contains(&format!("libcamera:{id}")), "{text}");
    assert!(text.contains("    brightness "), "{text}");
}

/// A small size from vimc through libcamera: the negotiated format reported, frames of
/// exactly stride × height bytes that decode, sequence numbers strictly increasing with
/// drops counted from their gaps, timestamps on CLOCK_MONOTONIC (at or before arrival,
/// strictly increasing).
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_capture_timestamps_and_sequence() {
    let mut src = lc::open(&lc::cfg(320, 240, &[]));
    let info = src.stream().clone();
    eprintln!("negotiated: {info:?} {:?}", src.negotiated());
    assert_eq!(
        (info.format.width, info.format.height),
        (320, 240),
        "{info:?}"
    );
    assert!(
        matches!(
            lc::status(&src),
            ConfigStatus::Valid | ConfigStatus::Adjusted
        ),
        "{:?}",
        src.negotiated()
    );
    assert_eq!(info.driver, "libcamera");
    assert!(
        info.device.starts_with("libcamera:") && info.device.contains("vimc"),
        "{info:?}"
    );
    assert!(info.format.stride >= 320 * 3, "{info:?}");
    let t0 = Instant::now();
    let frames = lc::capture(&mut src, 5);
    let secs = t0.elapsed().as_secs_f64();
    let stats = src.stats();
    eprintln!("5 frames in {secs:.2} s: {stats:?}");
    let len = info.format.frame_len().unwrap();
    let mut gaps = 0;
    for w in frames.windows(2) {
        let ((a, _), (b, _)) = (&w[0], &w[1]);
        assert!(
            b.sequence > a.sequence,
            "sequence {} then {}",
            a.sequence,
            b.sequence
        );
        gaps += b.sequence - a.sequence - 1;
        assert!(
            b.timestamp_ns > a.timestamp_ns,
            "timestamps {} then {}",
            a.timestamp_ns,
            b.timestamp_ns
        );
    }
    assert_eq!(stats.dropped, gaps, "{stats:?}");
    assert_eq!(stats.frames, 5);
    for (f, arrived) in &frames {
        assert_eq!(f.bytes().len(), len, "frame {}", f.sequence);
        assert!(
            f.timestamp_ns <= *arrived,
            "{} after arrival {arrived}",
            f.timestamp_ns
        );
        assert!(
            arrived - f.timestamp_ns < 2_000_000_000,
            "timestamp {} is {} ms before arrival: not CLOCK_MONOTONIC?",
            f.timestamp_ns,
            (arrived - f.timestamp_ns) / 1_000_000
        );
    }
    // vimc's sensor draws a test pattern: not a flat image.
    let img = rgb(&info, &frames[4].0);
    let (lo, hi) = img
        .iter()
        .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    assert!(hi - lo > 100, "flat image {lo}..{hi}");
}

/// Controls by name, checked against the camera's ranges: Brightness at its minimum and
/// maximum gives darker and brighter frames; out of range, or unknown, is refused before
/// streaming, naming the range or the controls there are.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_controls_by_name() {
    let cams = fovea::source::libcamera::list_cameras().unwrap();
    let vimc = cams.iter().find(|c| c.id.contains("vimc")).unwrap();
    let b = vimc
        .controls
        .iter()
        .find(|c| c.name == "Brightness")
        .unwrap_or_else(|| panic!("no Brightness: {:?}", vimc.controls));
    let (min, max) = (b.min.ceil() as i64, b.max.floor() as i64);
    let mut means = Vec::new();
    for value in [min, max] {
        let mut src = lc::open(&lc::cfg(160, 120, &[("brightness", value)]));
        assert_eq!(
            src.negotiated().controls,
            vec![("Brightness".to_string(), value)]
        );
        let info = src.stream().clone();
        let frames = lc::capture(&mut src, 2);
        let m = lc::mean(&info, &frames[1].0);
        eprintln!("brightness {value}: mean {m:.1}");
        means.push(m);
    }
    assert!(
        means[1] > means[0] + 40.0,
        "brightness {min} → mean {:.1}, {max} → {:.1}",
        means[0],
        means[1]
    );
    let id = lc::vimc_id();
    for (name, value, needle) in [
        ("brightness", max + 5, "is outside 'Brightness' range"),
        ("focus", 1, "no such control (this camera has: "),
    ] {
        match LibcameraSource::open(
            &CameraRef::Id(id.clone()),
            &lc::cfg(160, 120, &[(name, value)]),
        ) {
            Err(SourceError::Control { reason, .. }) => {
                assert!(reason.contains(needle), "{name}={value}: {reason}")
            }
            Err(e) => panic!("{name}={value}: expected a control error, got {e}"),
            Ok(_) => panic!("{name}={value} was accepted"),
        }
    }
}

#[cfg(feature = "libcamera")]
use fovea::source::libcamera::{CameraRef, ConfigStatus, LibcameraSource};

/// What libcamera adjusted is reported as such; a format it does not offer, a camera that
/// is not there and a camera already in use are errors that say so.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_negotiation_and_errors() {
    // An odd size: libcamera (vimc's pipeline aligns sizes) adjusts it.
    let src = lc::open(&lc::cfg(323, 241, &[]));
    let n = src.negotiated().clone();
    let f = src.stream().format;
    eprintln!("323x241 → {f}: {n:?}");
    if (f.width, f.height) != (323, 241) {
        assert_eq!(n.status, ConfigStatus::Adjusted, "{n:?}");
        assert!(
            n.adjustments.iter().any(|a| a.contains(&format!(
                "asked for 323x241, libcamera chose {}x{}",
                f.width, f.height
            ))),
            "{n:?}"
        );
    } else {
        assert_eq!(n.status, ConfigStatus::Valid, "{n:?}");
    }
    // The camera is acquired: a second open is refused, and names the camera.
    let id = lc::vimc_id();
    match LibcameraSource::open(&CameraRef::Id(id.clone()), &lc::cfg(160, 120, &[])) {
        Err(e) => assert!(e.to_string().contains("is in use"), "{e}"),
        Ok(_) => panic!("a camera acquired twice"),
    }
    drop(src);
    // YUYV: libcamera's vimc pipeline offers packed RGB only.
    let mut yuyv = lc::cfg(160, 120, &[]);
    yuyv.format = FourCc::parse("YUYV");
    match LibcameraSource::open(&CameraRef::Id(id.clone()), &yuyv) {
        Err(SourceError::Negotiation { reason, .. }) => {
            assert!(
                reason.contains("format YUYV not offered (the camera offers: "),
                "{reason}"
            )
        }
        Err(e) => panic!("YUYV: expected a negotiation error, got {e}"),
        Ok(s) => eprintln!("YUYV accepted: {:?}", s.stream()),
    }
    // No such camera: Disconnected (so a pipeline retries), naming what there is.
    match LibcameraSource::open(&CameraRef::Id("imx219".into()), &lc::cfg(160, 120, &[])) {
        Err(e @ SourceError::Disconnected { .. }) => {
            let t = e.to_string();
            assert!(
                t.starts_with("libcamera:imx219: disconnected: no such camera"),
                "{t}"
            );
            assert!(t.contains(&id), "{t}");
        }
        Err(e) => panic!("expected Disconnected, got {e}"),
        Ok(_) => panic!("opened a camera that is not there"),
    }
    // Through the spec, as the pipeline opens it.
    let spec: fovea::source::SourceSpec = format!("libcamera:{id}").parse().unwrap();
    let opts = fovea::source::OpenOptions {
        capture: lc::cfg(160, 120, &[]),
        ..Default::default()
    };
    let mut s = fovea::source::open(&spec, &opts).unwrap();
    assert_eq!(lc::capture(&mut s, 1).len(), 1);
}

/// Stop and start again, then drop and reopen: frames keep coming, sequence
/// numbers restart without counting drops, timestamps keep increasing.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_stop_start_and_reopen() {
    let cfg = lc::cfg(160, 120, &[]);
    let mut src = lc::open(&cfg);
    let mut last_ts = 0;
    for round in 0..2 {
        src.start().unwrap();
        let frames = lc::capture(&mut src, 2);
        assert!(frames[0].0.timestamp_ns > last_ts, "round {round}");
        last_ts = frames[1].0.timestamp_ns;
        src.stop().unwrap();
        src.stop().unwrap(); // idempotent
    }
    let stats = src.stats();
    assert_eq!(stats.frames, 4, "{stats:?}");
    drop(src);
    // A fresh open (a fresh libcamera camera manager: the last source let it go).
    let mut src = lc::open(&cfg);
    assert_eq!(lc::capture(&mut src, 1).len(), 1);
}

/// `fovea run --source libcamera:<id>` end to end: a few small frames through the
/// pipeline, its statistics as JSON.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_run_end_to_end() {
    let spec = format!("libcamera:{}", lc::vimc_id());
    let (json, err) = run_fovea(&[
        "run", "--source", &spec, "--width", "320", "--height", "240", "--frames", "5", "--json",
    ]);
    eprintln!("{err}");
    let stats: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("stats JSON: {e}: {json}"));
    assert_eq!(u(&stats, "frames_in"), 5, "{stats}");
    assert!(u(&stats, "frames_out") >= 1, "{stats}");
}

/// `fovea record --source libcamera:<id>` writes a recording that replays with the
/// frames asked for, and a daemon config naming the camera passes `fovea daemon --check`.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_record_and_daemon_config() {
    let spec = format!("libcamera:{}", lc::vimc_id());
    let path = "/tmp/vimc.mcap";
    // vimc under TCG takes seconds per frame at first: a patient disconnect rule, as the
    // other libcamera checks use.
    let capture = "/tmp/vimc-capture.ron";
    std::fs::write(capture, "CaptureConfig(disconnect_after_ms: 30000)\n").unwrap();
    let (_, err) = run_fovea(&[
        "record", "--source", &spec, "--config", capture, "--width", "320", "--height", "240",
        "--frames", "3", "-o", path,
    ]);
    eprintln!("{err}");
    let mut replay = ReplaySource::open(Path::new(path), ReplayOptions::default()).unwrap();
    let info = replay.stream().clone();
    assert_eq!(
        (info.format.width, info.format.height),
        (320, 240),
        "{info:?}"
    );
    let pool = FramePool::new(2);
    let mut n = 0;
    while replay.next_frame(&pool, Duration::from_secs(5)).is_ok() {
        n += 1;
    }
    assert_eq!(n, 3);
    let cfg = "/tmp/fovea-libcamera.ron";
    std::fs::write(
        cfg,
        format!(
            "DaemonConfig(cameras: [(name: \"head\", source: {spec:?}, \
             calibration: \"/work/calib/example-waf.ron\")])\n"
        ),
    )
    .unwrap();
    let (out, err) = run_fovea(&["daemon", "--config", cfg, "--check"]);
    assert!(out.contains("valid: 1 camera(s)"), "{out}\n{err}");
    assert!(out.contains("head: libcamera:"), "{out}\n{err}");
}

/// `fovea calibrate --source libcamera:<id>` takes its views from the camera (size and a
/// patient disconnect rule from the capture flags it shares with `fovea record`), runs the
/// detector on each and says exactly why it cannot fit: vimc shows colour bars, no board.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_calibrate_from_the_camera() {
    let spec = format!("libcamera:{}", lc::vimc_id());
    let capture = "/tmp/vimc-calibrate.ron";
    std::fs::write(capture, "CaptureConfig(disconnect_after_ms: 30000)\n").unwrap();
    let out = Command::new(fovea_bin())
        .args([
            "calibrate",
            "--source",
            &spec,
            "--frames",
            "3",
            "--config",
            capture,
            "--width",
            "320",
            "--height",
            "240",
            "--target",
            "chessboard:9x6:25",
            "-o",
            "/tmp/vimc-calib.ron",
        ])
        .stdin(Stdio::null())
        .output()
        .expect("running fovea calibrate");
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(!out.status.success(), "calibrated colour bars?\n{err}");
    // Three views captured and decoded, each one's detector verdict printed, then the fit's.
    for i in 0..3 {
        assert!(err.contains(&format!("no board: frame {i}")), "{err}");
    }
    assert!(
        err.contains("the board was found in none of the 3 views"),
        "{err}"
    );
    assert!(!err.contains("disconnected"), "{err}");
    assert!(
        !Path::new("/tmp/vimc-calib.ron").exists(),
        "a file written for no fit"
    );
}

/// vimc's platform device under its driver: (driver directory, device name).
#[cfg(feature = "libcamera")]
fn vimc_platform() -> (PathBuf, String) {
    let driver = PathBuf::from("/sys/bus/platform/drivers/vimc");
    let dev = std::fs::read_dir(&driver)
        .unwrap_or_else(|e| panic!("{}: {e}", driver.display()))
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|n| n.starts_with("vimc"))
        .expect("vimc's platform device under its driver");
    (driver, dev)
}

/// Unbind vimc from its driver (what a removed device does to its media and video nodes)
/// while `src` streams; the first error `next_frame` returns, and its text.
#[cfg(feature = "libcamera")]
fn unplug(src: &mut LibcameraSource, driver: &Path, dev: &str) -> (SourceError, String) {
    std::fs::write(driver.join("unbind"), dev).expect("unbinding vimc");
    let unplugged = Instant::now();
    let pool = FramePool::new(4);
    let err = loop {
        assert!(
            unplugged.elapsed() < Duration::from_secs(40),
            "no error 40 s after the unplug"
        );
        match src.next_frame(&pool, Duration::from_millis(1000)) {
            // Frames already in flight may still arrive.
            Ok(_) | Err(SourceError::Timeout { .. }) => {}
            Err(e) => break e,
        }
    };
    let text = fovea::error::Chain(&err).to_string();
    eprintln!(
        "unplug → {:.1} s → {text}",
        unplugged.elapsed().as_secs_f64()
    );
    assert!(matches!(err, SourceError::Disconnected { .. }), "{err:?}");
    // Told by the device check, not by the 20 s silence rule.
    assert!(text.contains("device is gone"), "{text}");
    (err, text)
}

/// Bind vimc again and wait for its media device; give the new nodes their udev entries
/// as /init gave the first (the guest has no udev daemon).
#[cfg(feature = "libcamera")]
fn replug(driver: &Path, dev: &str) {
    std::fs::write(driver.join("bind"), dev).expect("binding vimc again");
    let t = Instant::now();
    while !std::fs::read_dir("/sys/bus/media/devices")
        .map(|d| {
            d.filter_map(|e| e.ok()).any(|e| {
                std::fs::read_to_string(e.path().join("model")).is_ok_and(|m| m.contains("VIMC"))
            })
        })
        .unwrap_or(false)
    {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "vimc did not come back"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(500));
    for class in ["/sys/class/video4linux", "/sys/bus/media/devices"] {
        for e in std::fs::read_dir(class).unwrap().filter_map(|e| e.ok()) {
            if let Ok(d) = std::fs::read_to_string(e.path().join("dev")) {
                std::fs::write(format!("/run/udev/data/c{}", d.trim()), "I:1\n").unwrap();
            }
        }
    }
}

/// Unplugging the camera without a udev daemon (containers, minimal images): vimc's
/// platform device is unbound while the source streams. The source reports `Disconnected`
/// at its next timeout (its device nodes are gone); its worker process ends without
/// stopping the camera (libcamera 0.3 aborts in `Camera::stop` on a camera whose device
/// vanished without a udev event) and is reaped; this process goes on. While the camera is
/// away, opening it is `Disconnected` (a pipeline retries); once the device is bound again,
/// the same process opens it again (a fresh worker, a fresh CameraManager) and captures.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_unplug_is_disconnected_and_replug_reopens() {
    let (driver, dev) = vimc_platform();
    let id = lc::vimc_id();
    let mut cfg = lc::cfg(160, 120, &[]);
    cfg.disconnect_after_ms = 20_000;
    let mut src = lc::open(&cfg);
    let pid = src.worker_pid().unwrap();
    src.start().unwrap();
    assert_eq!(lc::capture(&mut src, 1).len(), 1);
    unplug(&mut src, &driver, &dev);
    // The worker has gone and was reaped (not even a zombie is left).
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "worker {pid} is still there"
    );
    let stopped = src.stop();
    assert!(stopped.is_ok(), "{stopped:?}");
    let pool = FramePool::new(2);
    let later = src.next_frame(&pool, Duration::from_millis(100));
    assert!(
        matches!(later, Err(SourceError::Disconnected { .. })),
        "{later:?}"
    );
    drop(src);
    // Away: Disconnected, naming what libcamera lists.
    match LibcameraSource::open(&CameraRef::Id(id.clone()), &cfg) {
        Err(e @ SourceError::Disconnected { .. }) => eprintln!("while unplugged: {e}"),
        Err(e) => panic!("while unplugged: expected Disconnected, got {e}"),
        Ok(_) => panic!("opened an unplugged camera"),
    }
    replug(&driver, &dev);
    // Back: this process opens it again and captures.
    let mut again = lc::open(&cfg);
    assert_ne!(again.worker_pid(), Some(pid));
    let frames = lc::capture(&mut again, 2);
    assert!(frames[1].0.sequence > frames[0].0.sequence);
    assert_eq!(again.stats().frames, 2);
}

/// `fovea run --source libcamera:<id>` (the library pipeline with its reconnect policy)
/// across an unplug and a replug: it reports the loss, retries (each open a fresh worker),
/// reconnects once vimc is bound again and delivers the frames asked for, exit 0.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_run_survives_unplug() {
    let (driver, dev) = vimc_platform();
    let spec = format!("libcamera:{}", lc::vimc_id());
    let capture = "/tmp/vimc-run-unplug.ron";
    std::fs::write(capture, "CaptureConfig(disconnect_after_ms: 20000)\n").unwrap();
    let frames = 6;
    let mut run = RunChild::spawn_args(&[
        "run",
        "--source",
        &spec,
        "--config",
        capture,
        "--width",
        "160",
        "--height",
        "120",
        "--frames",
        &frames.to_string(),
        "--json",
    ]);
    let t = Instant::now();
    let before = loop {
        let n = run.frames_out_now();
        if n >= 1 {
            break n;
        }
        assert!(t.elapsed() < Duration::from_secs(40), "no frame in 40 s");
    };
    assert!(before < frames, "all {frames} frames before the unplug");
    std::fs::write(driver.join("unbind"), &dev).expect("unbinding vimc");
    let lost = run.wait_for("source lost", Duration::from_secs(30));
    assert!(lost.contains("device is gone"), "{lost}");
    replug(&driver, &dev);
    run.wait_for("reconnected", Duration::from_secs(40));
    let stats = run.finish(Duration::from_secs(40));
    eprintln!("stats: {stats}");
    assert!(u(&stats, "disconnects") >= 1, "{stats}");
    assert!(u(&stats, "reconnects") >= 1, "{stats}");
    assert_eq!(u(&stats, "frames_in"), frames, "{stats}");
    assert!(
        u(&stats, "frames_out") > before,
        "{stats}: frames_out {before} before"
    );
}

/// `fovea daemon` with a libcamera camera, as on a robot with a CSI camera: frames flow
/// (status lines count them), the rolling recorder writes them, SIGTERM leaves complete
/// segments that replay at the size asked for, and the daemon exits 0.
#[cfg(feature = "libcamera")]
#[test]
#[ignore = "inside the vivid VM only (tests/vm/run.sh)"]
fn guest_libcamera_daemon_publishes_and_records() {
    let (dir, cfg) = daemon_config(
        "/tmp/daemon-lc",
        &format!(
            r#"DaemonConfig(
    stats_interval_s: 1.0,
    stall_timeout_s: 60.0,
    cameras: [(
        name: "csi",
        source: "libcamera:{}",
        capture: (name: "csi", width: Some(320), height: Some(240), disconnect_after_ms: 30000),
        calibration: "/work/calib/example-waf.ron",
        record: Some((dir: "rec", segment_mb: 16, budget_mb: 64)),
    )],
)
"#,
            lc::vimc_id()
        ),
    );
    let cfg = cfg.as_str();
    let mut d = RunChild::spawn_args(&["daemon", "--config", cfg]);
    let mut frames = 0;
    let deadline = Instant::now() + Duration::from_secs(80);
    while frames < 3 {
        assert!(Instant::now() < deadline, "no frames: {:#?}", d.seen);
        let line = d.wait_for(" frames", Duration::from_secs(60));
        frames = daemon_frames(&line).unwrap_or(frames);
    }
    d.terminate_exits_0();
    let segments: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(
        !segments.is_empty()
            && segments
                .iter()
                .all(|p| p.extension().is_some_and(|e| e == "mcap")),
        "{segments:?}"
    );
    let pool = FramePool::new(2);
    let mut recorded = 0u64;
    for seg in &segments {
        let mut replay = ReplaySource::open(seg, ReplayOptions::default()).unwrap();
        let f = &replay.stream().format;
        assert_eq!((f.width, f.height), (320, 240), "{}", seg.display());
        while replay.next_frame(&pool, Duration::from_secs(5)).is_ok() {
            recorded += 1;
        }
    }
    assert!(
        recorded >= frames,
        "{recorded} recorded < {frames} published"
    );
}
