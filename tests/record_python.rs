//! Recordings open in an independent MCAP reader: the `mcap` package from PyPI, decoding
//! through the protobuf schema in the file (as Foxglove does), gives back the same frames,
//! and Pillow decodes the MJPEG frames to (within JPEG rounding) the same pixels.
//!
//! Needs the venv `scripts/setup-python.sh` builds (python3 with the PyPI packages pinned
//! in tests/python/requirements.txt, under `target/py-venv`; `scripts/test.sh` runs it
//! first), or `FOVEA_PYTHON` naming an interpreter that has them. Fails, naming the setup
//! command, when neither is there: a missing interpreter is not a pass.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use fovea::frame::{decode_into, FramePool, PixelFormat, PixelKind};
use fovea::record::{Recorder, RecorderOptions, RecordingReader};
use fovea::source::pattern::{PatternSource, PatternSpec};
use fovea::source::FrameSource;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn the_pypi_mcap_reader_decodes_our_recordings_to_the_same_frames() {
    let py = common::venv_python(
        "mcap, mcap_protobuf, PIL",
        "mcap, mcap-protobuf-support, Pillow",
    );
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("record_python");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("all-formats.mcap");
    // One stream per pixel format, interleaved, in one file.
    let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let pool = FramePool::new(4);
    let mut sources: Vec<(PatternSource, fovea::record::StreamId)> = Vec::new();
    for p in PixelFormat::ALL {
        let spec: PatternSpec = format!("{}:48x32@10:drop=4", p.fourcc().to_string().trim_end())
            .parse()
            .unwrap();
        let src = PatternSource::new(spec).unwrap();
        let mut info = src.stream().clone();
        info.name = format!("cam_{}", p.fourcc().to_string().trim_end().to_lowercase());
        info.calibration = Some("calib/example-waf.ron".into());
        let id = rec.add_stream(&info).unwrap();
        sources.push((src, id));
    }
    for _ in 0..15 {
        for (src, id) in &mut sources {
            rec.write_frame(*id, &src.next_frame(&pool, Duration::ZERO).unwrap())
                .unwrap();
        }
    }
    rec.finish().unwrap();

    let out_dir = dir.join("py-out");
    let output = Command::new(&py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/check_mcap.py"
        ))
        .arg(&path)
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "check_mcap.py failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let msgs = report["messages"].as_array().unwrap();
    assert_eq!(report["message_count"], 8 * 15);
    assert_eq!(report["channel_count"], 8);
    assert_eq!(msgs.len(), 8 * 15);
    let meta = report["metadata"].as_array().unwrap();
    assert_eq!(meta.len(), 8);
    assert_eq!(meta[0]["name"], "fovea.stream");
    assert_eq!(
        meta[0]["metadata"]["fovea.calibration"],
        "calib/example-waf.ron"
    );

    // Our own reader, frame by frame, in the same (file) order.
    let mut reader = RecordingReader::open(&path).unwrap();
    let mut n = 0;
    while let Some(r) = reader.next_frame(&pool).unwrap() {
        let m = &msgs[n];
        let f = &r.frame;
        let (info, topic) = reader.stream_info(r.stream).unwrap();
        assert_eq!(m["topic"], topic);
        assert_eq!(m["message_encoding"], "protobuf");
        assert_eq!(m["schema_encoding"], "protobuf");
        assert_eq!(m["sequence"], f.sequence);
        assert_eq!(m["log_time"], f.arrival_unix_ns);
        assert_eq!(m["publish_time"], f.timestamp_ns);
        assert_eq!(m["timestamp_ns"], f.arrival_unix_ns);
        assert_eq!(m["frame_id"], info.name.as_str());
        let data = std::fs::read(out_dir.join(format!("{n}.bin"))).unwrap();
        assert!(data == f.bytes(), "message {n} ({topic}): bytes differ");
        assert_eq!(m["width"], f.format.width);
        assert_eq!(m["height"], f.format.height);
        let pixel = f.format.fourcc.pixel_format().unwrap();
        match pixel.foxglove_encoding() {
            Some(enc) => {
                assert_eq!(m["schema"], "foxglove.RawImage");
                assert_eq!(m["encoding"], enc);
                assert_eq!(m["step"], f.format.stride);
            }
            None => {
                assert_eq!(m["schema"], "foxglove.CompressedImage");
                assert_eq!(m["format"], "jpeg");
                // Pillow (libjpeg) and zune-jpeg round differently by a little.
                let theirs = std::fs::read(out_dir.join(format!("{n}.rgb"))).unwrap();
                let mut ours = vec![0u8; PixelKind::Rgb8.len(f.format.width, f.format.height)];
                decode_into(&f.format, f.bytes(), PixelKind::Rgb8, &mut ours).unwrap();
                assert_eq!(theirs.len(), ours.len());
                let diffs: Vec<u8> = theirs
                    .iter()
                    .zip(&ours)
                    .map(|(a, b)| a.abs_diff(*b))
                    .collect();
                let mean = diffs.iter().map(|&d| f64::from(d)).sum::<f64>() / diffs.len() as f64;
                let max = diffs.iter().copied().max().unwrap_or(0);
                assert!(
                    mean < 1.5 && max <= 40,
                    "message {n}: mean {mean}, max {max}"
                );
            }
        }
        n += 1;
    }
    assert_eq!(n, msgs.len());
}
