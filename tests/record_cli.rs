//! The shipped sample recordings replay and decode; `fovea record`, `recording info`,
//! `recording export` and `devices` work end to end.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use assert_cmd::Command;
use fovea::frame::{Decoder, FramePool, PixelKind};
use fovea::record::{ReadEnd, RecordingReader};
use fovea::source::replay::{ReplayOptions, ReplaySource};
use fovea::source::{FrameSource, SourceError};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings")
        .join(name)
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("record_cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fovea() -> Command {
    Command::cargo_bin("fovea").unwrap()
}

#[test]
fn every_sample_replays_and_decodes() {
    let cases = [
        ("sim-yuyv-320x240.mcap", 60, true),
        ("sim-mjpg-320x240.mcap", 60, true),
        ("sim-nv12-320x240.mcap", 60, true),
        ("sim-grey-160x120-cut.mcap", 61, false),
    ];
    for (name, frames, complete) in cases {
        let mut src = ReplaySource::open(&sample(name), ReplayOptions::default()).unwrap();
        let info = src.stream().clone();
        let pool = FramePool::new(2);
        let mut decoder = Decoder::new();
        let mut rgb = vec![0u8; PixelKind::Rgb8.len(info.format.width, info.format.height)];
        let mut n = 0;
        loop {
            match src.next_frame(&pool, Duration::from_secs(1)) {
                Ok(f) => {
                    decoder
                        .decode_into(&f.format, f.bytes(), PixelKind::Rgb8, &mut rgb)
                        .unwrap();
                    n += 1;
                }
                Err(SourceError::EndOfStream { .. }) => break,
                Err(e) => panic!("{name}: {e}"),
            }
        }
        assert_eq!(n, frames, "{name}");
        let ended_complete = src.read_end() == Some(&ReadEnd::Complete);
        assert_eq!(ended_complete, complete, "{name}: {:?}", src.read_end());
        if complete {
            assert_eq!(src.stats().dropped, 2, "{name}");
            assert_eq!(info.calibration.as_deref(), Some("calib/example-waf.ron"));
        }
    }
}

#[test]
fn record_from_a_replay_copies_frames_exactly() {
    let dir = out_dir("rerecord");
    let out = dir.join("copy.mcap");
    fovea()
        .args(["record", "--source"])
        .arg(format!(
            "replay:{}",
            sample("sim-yuyv-320x240.mcap").display()
        ))
        .args(["--frames", "20", "-o"])
        .arg(&out)
        .assert()
        .success();
    let pool = FramePool::new(4);
    let mut a = RecordingReader::open(&sample("sim-yuyv-320x240.mcap")).unwrap();
    let mut b = RecordingReader::open(&out).unwrap();
    for i in 0..20 {
        let fa = a.next_frame(&pool).unwrap().unwrap().frame;
        let fb = b.next_frame(&pool).unwrap().unwrap().frame;
        assert_eq!(
            (fa.sequence, fa.timestamp_ns, fa.arrival_unix_ns, fa.format),
            (fb.sequence, fb.timestamp_ns, fb.arrival_unix_ns, fb.format),
            "frame {i}"
        );
        assert!(fa.bytes() == fb.bytes(), "frame {i}");
    }
    assert!(b.next_frame(&pool).unwrap().is_none());
    assert_eq!(b.end(), Some(&ReadEnd::Complete));
}

#[test]
fn record_seconds_and_info_json() {
    let dir = out_dir("seconds");
    let out = dir.join("p.mcap");
    fovea()
        .args([
            "record",
            "--source",
            "pattern:MJPG:64x48@20",
            "--seconds",
            "2",
            "-o",
        ])
        .arg(&out)
        .assert()
        .success();
    let output = fovea()
        .args(["recording", "info", "--json"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success());
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    // 2 s at 20 fps: frames at t = 0 … 1.95 s.
    assert_eq!(v["streams"][0]["frames"], 40);
    assert_eq!(v["streams"][0]["info"]["format"]["fourcc"], "MJPG");
    assert_eq!(v["end"]["kind"], "complete");
    let text = fovea()
        .args(["recording", "info"])
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("/cam0/image"), "{text}");
    assert!(text.contains("complete"), "{text}");
}

#[test]
fn info_reports_where_a_cut_recording_stops() {
    let output = fovea()
        .args(["recording", "info"])
        .arg(sample("sim-grey-160x120-cut.mcap"))
        .output()
        .unwrap();
    assert!(output.status.success());
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(text.contains("truncated: chunk at byte"), "{text}");
    assert!(text.contains(" 61 "), "{text}");
}

#[test]
fn export_writes_every_nth_frame_as_png() {
    let dir = out_dir("export");
    fovea()
        .args(["recording", "export"])
        .arg(sample("sim-mjpg-320x240.mcap"))
        .arg("--out-dir")
        .arg(&dir)
        .args(["--every", "20"])
        .assert()
        .success();
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), 3, "{files:?}");
    let first = std::fs::read(dir.join(&files[0])).unwrap();
    assert_eq!(&first[1..4], b"PNG");
}

#[test]
fn devices_without_cameras_says_so_and_succeeds() {
    if std::fs::read_dir("/dev").unwrap().any(|e| {
        e.unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with("video")
    }) {
        eprintln!("SKIPPED: this machine has /dev/video* nodes");
        return;
    }
    let output = fovea().arg("devices").output().unwrap();
    assert!(output.status.success());
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(text.contains("no V4L2 capture devices found"), "{text}");
}

#[test]
fn bad_sources_and_files_are_clear_errors() {
    let dir = out_dir("bad");
    let out = fovea()
        .args([
            "record",
            "--source",
            "v4l2:/dev/video99",
            "--frames",
            "1",
            "-o",
        ])
        .arg(dir.join("x.mcap"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("/dev/video99"), "{err}");
    let out = fovea()
        .args([
            "record", "--source", "webcam", "--frames", "1", "-o", "x.mcap",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let garbage = dir.join("garbage.mcap");
    std::fs::write(&garbage, b"hello").unwrap();
    let out = fovea()
        .args(["recording", "info"])
        .arg(&garbage)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("not an MCAP file"), "{err}");
}
