//! The shipped sample recordings replay and decode; `fovea record`, `recording info`,
//! `recording export` and `devices` work end to end.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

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

fn copy_sample(name: &str, to: &Path) {
    std::fs::copy(sample(name), to).unwrap();
}

#[test]
fn record_refuses_to_record_onto_its_own_input() {
    // Issue 16 item 1: this truncated X to an empty recording and exited 0.
    let dir = out_dir("own-input");
    let input = dir.join("in.mcap");
    copy_sample("sim-yuyv-320x240.mcap", &input);
    let before = std::fs::read(&input).unwrap();
    let link = dir.join("link.mcap");
    std::os::unix::fs::symlink(&input, &link).unwrap();
    let hard = dir.join("hard.mcap");
    std::fs::hard_link(&input, &hard).unwrap();
    for out in [&input, &link, &hard] {
        let output = fovea()
            .arg("record")
            .arg(format!("--source=replay:{}", input.display()))
            .args(["--frames", "5", "--out"])
            .arg(out)
            .output()
            .unwrap();
        assert!(!output.status.success(), "recorded onto {}", out.display());
        let err = String::from_utf8_lossy(&output.stderr);
        assert!(err.contains("is the recording being read"), "{err}");
        assert_eq!(
            std::fs::read(&input).unwrap(),
            before,
            "{} changed it",
            out.display()
        );
    }
}

#[test]
fn record_fails_at_once_when_another_recording_holds_the_path() {
    // Issue 16 item 2: two runs on one path both reported success; 0 readable frames.
    let dir = out_dir("busy");
    let path = dir.join("busy.mcap");
    let holder = fovea::record::Recorder::create(&path, Default::default()).unwrap();
    // The same command twice: while the path is held, then once it is free.
    let record = || {
        let mut cmd = fovea();
        cmd.args([
            "record",
            "--source",
            "pattern:GREY:16x8@30",
            "--frames",
            "5",
            "--out",
        ])
        .arg(&path);
        cmd
    };
    let output = record().output().unwrap();
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        err.contains(&path.display().to_string()) && err.contains("another recording"),
        "{err}"
    );
    drop(holder);
    // Free again: the same command now succeeds.
    record().assert().success();
}

#[test]
fn a_recording_whose_writes_fail_exits_nonzero_and_says_what_the_file_holds() {
    // Writes fail part way (file size limit: EFBIG, as a full disk gives ENOSPC).
    let dir = out_dir("partial");
    let path = dir.join("partial.mcap");
    let bin = assert_cmd::cargo::cargo_bin("fovea");
    let output = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 2048; exec '{}' record --source pattern:GREY:64x48@30 \
             --frames 3000 --compression none --json --out '{}'",
            bin.display(),
            path.display()
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "exit 0 on a failed recording: {err}"
    );
    assert!(
        err.contains("is partial") && err.contains("readable frame"),
        "{err}"
    );
    let run: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(run["status"]["kind"], "partial", "{run}");
    let readable = run["status"]["readable_frames"].as_u64().unwrap();
    assert!(readable > 0 && readable < 3000, "{run}");
    assert!(run["frames"].as_u64().unwrap() >= readable);
    // What it says the file holds is what the file holds.
    let info = fovea()
        .args(["recording", "info", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    let stats: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(stats["streams"][0]["frames"].as_u64(), Some(readable));
}

/// A recording with one GREY stream of this name and size, holding `data` as its frame.
fn lying_recording(path: &Path, name: &str, format: fovea::frame::FrameFormat, data: Vec<u8>) {
    let mut rec = fovea::record::Recorder::create(path, Default::default()).unwrap();
    let info = fovea::frame::StreamInfo::new(name, format);
    let id = rec.add_stream(&info).unwrap();
    let frame = fovea::frame::Frame {
        sequence: 0,
        timestamp_ns: 1,
        arrival_unix_ns: 1,
        format,
        data: fovea::frame::PooledBuf::unpooled(data),
    };
    rec.write_frame(id, &frame).unwrap();
    rec.finish().unwrap();
}

#[test]
fn export_keeps_stream_names_from_the_file_inside_out_dir() {
    // Issue 16 item 15: a stream named ../../escape wrote outside --out-dir.
    let dir = out_dir("escape");
    let out = dir.join("a/b/out");
    for (i, name) in ["../../escape", "/tmp/fovea-escape-test"]
        .iter()
        .enumerate()
    {
        let path = dir.join(format!("escape{i}.mcap"));
        let format = fovea::frame::FrameFormat::packed(fovea::frame::FourCc::GREY, 4, 2);
        lying_recording(&path, name, format, vec![7; 8]);
        fovea()
            .args(["recording", "export", "--out-dir"])
            .arg(&out)
            .arg(&path)
            .assert()
            .success();
    }
    let inside: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(inside.len(), 2, "{inside:?}");
    assert!(inside
        .iter()
        .all(|n| n.ends_with(".png") && !n.starts_with('.')));
    assert!(!dir.join("a/escape_00000000.png").exists());
    let escaped = std::fs::read_dir(dir.join("a"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name() != "b")
        .count();
    assert_eq!(escaped, 0);
    assert!(!Path::new("/tmp/fovea-escape-test_00000000.png").exists());
}

#[test]
fn export_of_an_unknown_stream_is_an_error_listing_the_streams() {
    let dir = out_dir("nope");
    let output = fovea()
        .args(["recording", "export", "--stream", "nope", "--out-dir"])
        .arg(&dir)
        .arg(sample("sim-yuyv-320x240.mcap"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("no stream 'nope'; the streams are: "), "{err}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
}

#[test]
fn export_never_sizes_a_buffer_from_a_header_the_data_contradicts() {
    // Issue 16 item 6: a RawImage width of 2^31 aborted export with a 1.5 TB allocation;
    // 40000x40000 took 4.7 GB before warning "short frame". Under a 2 GB address-space
    // limit either allocation fails (an abort) unless the header is checked first.
    let dir = out_dir("lying-header");
    let bin = assert_cmd::cargo::cargo_bin("fovea");
    let formats = [
        fovea::frame::FrameFormat::packed(fovea::frame::FourCc::GREY, 1 << 31, 3),
        fovea::frame::FrameFormat::packed(fovea::frame::FourCc::YUYV, 40000, 40000),
    ];
    for (i, format) in formats.into_iter().enumerate() {
        let path = dir.join(format!("lying{i}.mcap"));
        lying_recording(&path, "cam0", format, vec![1; 4096]);
        let output = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 2000000; exec '{}' recording export --out-dir '{}' '{}'",
                bin.display(),
                dir.join("png").display(),
                path.display()
            ))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success(),
            "{format}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        assert!(text.contains("wrote 0 PNG"), "{text}");
        let info = fovea()
            .args(["recording", "info"])
            .arg(&path)
            .output()
            .unwrap();
        let info = String::from_utf8_lossy(&info.stdout);
        assert!(info.contains("1 undecodable message"), "{info}");
    }
}

#[test]
fn recording_damage_prints_the_recovery_figure_and_leaves_the_file_alone() {
    let file = sample("sim-yuyv-320x240.mcap");
    let before = std::fs::read(&file).unwrap();
    let output = fovea()
        .args([
            "recording",
            "damage",
            "--blocks",
            "2",
            "--trials",
            "3",
            "--json",
        ])
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let trials: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let trials = trials.as_array().unwrap();
    assert_eq!(trials.len(), 3);
    for t in trials {
        let n = |k: &str| t[k].as_u64().unwrap();
        assert!(n("frames") > 0);
        assert_eq!(n("lost_untouched"), 0, "{t}");
        assert_eq!(
            n("recovered") + n("recovered_flagged") + n("lost_touched"),
            n("frames")
        );
        assert_eq!(t["blocks"].as_array().unwrap().len(), 2);
    }
    assert_eq!(std::fs::read(&file).unwrap(), before);
    let text = fovea()
        .args(["recording", "damage", "--trials", "2"])
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("untouched frame(s) lost"), "{text}");
}
