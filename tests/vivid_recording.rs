//! `recordings/vivid-yuyv-640x480.mcap`: five frames the kernel's `vivid` driver produced
//! (captured by `fovea record` inside the VM of `tests/vm/`), replayed like any recording.
//! vivid's 75% colour bars with its on-screen text at the top.

mod common;
use common::*;

use fovea::frame::decode::decode_into;
use fovea::frame::PixelKind;
use fovea::frame::{FourCc, FramePool};
use fovea::source::replay::{ReplayOptions, ReplaySource};
use fovea::source::{FrameSource, SourceError};
use std::path::PathBuf;
use std::time::Duration;

fn recording() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/vivid-yuyv-640x480.mcap")
}

/// White, yellow, cyan, green, magenta, red, blue, black: which of R, G, B are on.
const BARS_75: [[bool; 3]; 8] = [
    [true, true, true],
    [true, true, false],
    [false, true, true],
    [false, true, false],
    [true, false, true],
    [true, false, false],
    [false, false, true],
    [false, false, false],
];

#[test]
fn vivid_recording_replays_as_the_driver_delivered_it() {
    let mut src = ReplaySource::open(&recording(), ReplayOptions::default()).unwrap();
    let info = src.stream().clone();
    assert_eq!(info.driver, "vivid");
    assert_eq!(info.bus, "platform:vivid-000");
    assert_eq!(info.format.fourcc, FourCc::YUYV);
    assert_eq!((info.format.width, info.format.height), (640, 480));
    assert_eq!(info.format.stride, 1280);
    // fovea asked for 30 fps; vivid's fastest rate at 640x480 is 25.
    assert_eq!(info.interval.map(|i| i.to_string()), Some("1/25".into()));
    let period = info.interval.and_then(|i| i.ns()).unwrap();
    let pool = FramePool::new(2);
    let mut frames = Vec::new();
    loop {
        match src.next_frame(&pool, Duration::from_secs(5)) {
            Ok(f) => frames.push(f),
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(frames.len(), 5);
    for w in frames.windows(2) {
        assert_eq!(w[1].sequence, w[0].sequence + 1);
        let dt = w[1].timestamp_ns - w[0].timestamp_ns;
        assert!(
            dt > period / 2 && dt < period * 3 / 2,
            "driver timestamps {dt} ns apart, period {period} ns"
        );
    }
    let mut rgb = vec![0u8; PixelKind::Rgb8.len(640, 480)];
    for f in &frames {
        assert_eq!(f.bytes().len(), 640 * 480 * 2);
        decode_into(&info.format, f.bytes(), PixelKind::Rgb8, &mut rgb).unwrap();
        for (i, want) in BARS_75.iter().enumerate() {
            let (x, y) = ((2 * i + 1) * 640 / 16, 480 * 3 / 4);
            let p = &rgb[(y * 640 + x) * 3..][..3];
            for k in 0..3 {
                let ok = if want[k] {
                    (176..=206).contains(&p[k])
                } else {
                    p[k] <= 15
                };
                assert!(ok, "frame {}: bar {i} is {p:?}", f.sequence);
            }
        }
    }
    // The on-screen frame counter changes from frame to frame; the bars below it do not.
    assert_ne!(frames[0].bytes(), frames[1].bytes());
    let row = 400 * 1280;
    assert_eq!(
        frames[0].bytes()[row..row + 1280],
        frames[4].bytes()[row..row + 1280]
    );
}

#[test]
fn vivid_recording_through_the_cli() {
    let path = recording();
    let v = fovea()
        .args(["recording", "info", "--json"])
        .arg(&path)
        .ok_json();
    assert_eq!(v["streams"][0]["frames"], 5);
    assert_eq!(v["streams"][0]["gaps"], 0);
    assert_eq!(v["streams"][0]["info"]["driver"], "vivid");
    assert_eq!(v["end"]["kind"], "complete");
    // The live pipeline takes it like a camera: every frame through the views.
    let stats = fovea()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", "--pace", "fast", "--json", "--source"])
        .arg(format!("replay:{}", path.display()))
        .ok_json();
    assert_eq!(stats["frames_in"], 5, "{stats}");
    assert_eq!(stats["frames_out"], 5, "{stats}");
    assert_eq!(stats["disconnects"], 0, "{stats}");
}
