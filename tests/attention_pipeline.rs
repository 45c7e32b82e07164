//! The attention stage as a stream of the pipeline: delivered to subscribers and sinks,
//! refused on a view set without its view (at start and on reconfigure), recorded as MCAP
//! messages and read back, printed by `fovea run --attention`, drawn on `--out-dir`
//! snapshots, checked by the daemon's configuration.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use common::{fovea, repo, Run};
use fovea::attention::AttentionConfig;
use fovea::calib::Calibration;
use fovea::pipeline::{
    Event, Pipeline, PipelineError, ReconfigureError, Sink, SinkError, SinkInput, SinkItem,
    SinkReport, Status, ViewFilter, ViewSetError, ATTENTION_STREAM,
};
use fovea::record::{scan, RecordingReader};
use fovea::source::{OpenOptions, SourceSpec};
use fovea::view::{ViewConfig, ViewKind, ViewSpec};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

const SCENE: &str = "tests/scenes/attention-lateral.ron";

/// The attention scene at 320×240 (the same lens at half the scale, one sample per pixel)
/// written to `dir`: the patch at θ 35°, φ 30° moving sideways, the camera still.
fn small_scene(dir: &Path, objects: bool) -> PathBuf {
    let mut text = std::fs::read_to_string(repo(SCENE))
        .unwrap()
        .replace("width: 640, height: 480", "width: 320, height: 240")
        .replace("rmax_px: 235.0", "rmax_px: 117.5")
        .replace("supersample: 2", "supersample: 1");
    if !objects {
        let a = text.find("objects:").unwrap();
        let b = text.rfind(")]").unwrap() + 2;
        text.replace_range(a..b, "objects: []");
    }
    let path = dir.join(if objects { "scene.ron" } else { "empty.ron" });
    std::fs::write(&path, text).unwrap();
    path
}

fn calibration() -> Calibration {
    Calibration::load(&repo("calib/example-waf.ron")).unwrap()
}

/// Counts what it is fed, by kind.
struct Counter {
    wants: SinkInput,
    attention: Arc<AtomicU64>,
    views: Arc<AtomicU64>,
}

impl Sink for Counter {
    fn name(&self) -> &str {
        "counter"
    }
    fn wants(&self) -> SinkInput {
        self.wants.clone()
    }
    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        match item {
            SinkItem::Attention(out) => {
                assert_eq!(&*out.view, "polar");
                self.attention.fetch_add(1, Ordering::Relaxed);
            }
            SinkItem::View(_) => {
                self.views.fetch_add(1, Ordering::Relaxed);
            }
            _ => {}
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: 0,
            summary: String::new(),
        })
    }
}

fn counter(wants: SinkInput) -> (Counter, Arc<AtomicU64>, Arc<AtomicU64>) {
    let (a, v) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    (
        Counter {
            wants,
            attention: a.clone(),
            views: v.clone(),
        },
        a,
        v,
    )
}

const FRAMES: u64 = 16;

#[test]
fn the_stage_delivers_events_to_a_subscriber_and_to_sinks_that_ask() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), true);
    let (with, with_count, _) = counter(SinkInput::views(ViewFilter::Nothing, 64).with_attention());
    let (without, without_count, _) = counter(SinkInput::views(ViewFilter::Nothing, 64));
    let builder = Pipeline::builder()
        .source(SourceSpec::Sim(scene), OpenOptions::default())
        .calibration(calibration())
        .views(ViewConfig::default())
        .attention(AttentionConfig::default(), "polar")
        .lossless(true)
        .max_frames(FRAMES)
        .sink(Box::new(with))
        .sink(Box::new(without));
    // By name, and as part of "everything"; one that asks for views only gets none.
    let by_name = builder.subscribe(Some(&[ATTENTION_STREAM]), 256);
    let all = builder.subscribe(None, 1024);
    let views_only = builder.subscribe(Some(&["polar"]), 256);
    let pipeline = builder.start().unwrap();
    assert!(pipeline.wait(Duration::from_secs(120)), "the run ends");
    let stats = pipeline.stop();
    stats.result().unwrap();
    let mut outputs = Vec::new();
    while let Some(e) = by_name.recv_timeout(Duration::from_millis(100)) {
        match e {
            Event::Attention(out) => outputs.push(out),
            Event::Frame(_) => panic!("a view frame for an attention-only subscriber"),
            Event::Status(Status::ViewsMissing { views }) => panic!("told missing: {views:?}"),
            Event::Status(_) => {}
        }
    }
    assert_eq!(outputs.len() as u64, FRAMES, "{}", stats.line());
    assert_eq!(stats.attention_out, FRAMES);
    assert!(stats.attention_ms_mean.is_some_and(|ms| ms > 0.0));
    // In frame order, with the frames' sequence and timestamps.
    assert!(outputs.windows(2).all(|w| w[0].sequence < w[1].sequence));
    assert!(outputs
        .windows(2)
        .all(|w| w[0].timestamp_ns < w[1].timestamp_ns));
    assert!(outputs[0].events.is_empty(), "the first frame only starts");
    // The patch (θ 35°, φ 30° and moving to larger φ) is found on most frames.
    let near = outputs
        .iter()
        .filter(|o| {
            o.attention.is_some_and(|p| {
                (p.theta.to_degrees() - 35.0).abs() < 6.0
                    && (20.0..60.0).contains(&p.phi.to_degrees())
            })
        })
        .count();
    assert!(near as u64 >= FRAMES - 4, "{near} of {FRAMES} frames");
    let mut from_all = 0;
    let mut frames_all = 0;
    while let Some(e) = all.recv_timeout(Duration::from_millis(100)) {
        match e {
            Event::Attention(_) => from_all += 1,
            Event::Frame(_) => frames_all += 1,
            Event::Status(_) => {}
        }
    }
    assert_eq!(from_all, FRAMES);
    assert_eq!(frames_all, 5 * FRAMES);
    while let Some(e) = views_only.recv_timeout(Duration::from_millis(50)) {
        assert!(!matches!(e, Event::Attention(_)), "asked for views only");
    }
    assert_eq!(with_count.load(Ordering::Relaxed), FRAMES);
    assert_eq!(without_count.load(Ordering::Relaxed), 0);
}

#[test]
fn a_view_set_without_the_stages_view_is_refused_at_start_and_on_reconfigure() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), false);
    let start = |view: &str, views: ViewConfig| {
        Pipeline::builder()
            .source(SourceSpec::Sim(scene.clone()), OpenOptions::default())
            .calibration(calibration())
            .views(views)
            .attention(AttentionConfig::default(), view)
            .start()
    };
    let e = start("nope", ViewConfig::default()).err().unwrap();
    assert!(
        matches!(&e, PipelineError::Views(ViewSetError::AttentionView { view, .. }) if view == "nope"),
        "{e:?}"
    );
    let text = fovea::error::Chain(&e).to_string();
    assert!(
        text.contains("'nope'") && text.contains("polar"),
        "names the view and the views there are: {text}"
    );
    // A Cartesian view cannot feed it.
    let e = start("whole", ViewConfig::default()).err().unwrap();
    let text = fovea::error::Chain(&e).to_string();
    assert!(
        text.contains("view 'whole' cannot feed the attention stage"),
        "{text}"
    );
    // A view may not take the stream's name.
    let mut named = ViewConfig::default();
    named.views[0].name = Some(ATTENTION_STREAM.into());
    let e = start("polar", named).err().unwrap();
    assert!(
        matches!(e, PipelineError::Views(ViewSetError::AttentionName)),
        "{e:?}"
    );

    // Running: a set without "polar" is rejected, the old one (and the stage) go on.
    let pipeline = start("polar", ViewConfig::default()).unwrap();
    let sub = pipeline.subscribe(Some(&[ATTENTION_STREAM]), 64);
    let fovea_only = ViewConfig {
        views: vec![ViewSpec::new(ViewKind::Fovea { size: Some(48) })],
    };
    let e = pipeline
        .reconfigure(&calibration(), &fovea_only)
        .unwrap_err();
    assert!(
        matches!(
            &e,
            ReconfigureError::Invalid(ViewSetError::AttentionView { view, .. }) if view == "polar"
        ),
        "{e:?}"
    );
    let got = |sub: &fovea::pipeline::Subscription| {
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            assert!(std::time::Instant::now() < deadline, "no attention output");
            if let Some(Event::Attention(out)) = sub.recv_timeout(Duration::from_millis(200)) {
                return out;
            }
        }
    };
    got(&sub);
    // A set with it: the stage is rebuilt for the new view and goes on.
    let mut smaller = ViewConfig::default();
    for v in &mut smaller.views {
        if matches!(v.kind, ViewKind::Polar { .. }) {
            v.kind = ViewKind::Polar {
                rings: Some(128),
                sectors: Some(256),
            };
        }
    }
    pipeline.reconfigure(&calibration(), &smaller).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        assert!(
            std::time::Instant::now() < deadline,
            "no output of the new stage"
        );
        let out = got(&sub);
        if out.grid.width() == 256 {
            break;
        }
    }
    pipeline.stop().result().unwrap();
}

#[test]
fn the_attention_stream_is_recorded_and_read_back_and_a_plain_recording_reads_as_before() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), true);
    let with = dir.path().join("with.mcap");
    let plain = dir.path().join("plain.mcap");
    for (path, attention) in [(&with, true), (&plain, false)] {
        let mut b = Pipeline::builder()
            .source(SourceSpec::Sim(scene.clone()), OpenOptions::default())
            .calibration(calibration())
            .views(ViewConfig::default())
            .lossless(true)
            .max_frames(8)
            .record(path.clone());
        if attention {
            b = b.attention(AttentionConfig::default(), "polar");
        }
        let p = b.start().unwrap();
        assert!(p.wait(Duration::from_secs(120)));
        let stats = p.stop();
        stats.result().unwrap();
        let report = stats.sinks[0].report.clone().unwrap();
        assert_eq!(report.kept, 8, "{}", report.summary);
        assert_eq!(
            report.summary.contains("8 attention messages"),
            attention,
            "{}",
            report.summary
        );
    }
    let stats = scan(&with, |_| {}).unwrap();
    assert_eq!(stats.streams.len(), 1);
    assert_eq!(stats.streams[0].frames, 8);
    assert_eq!(
        stats.skipped_messages, 0,
        "attention messages are not frames"
    );
    assert_eq!(stats.json_channels.len(), 1);
    let ch = &stats.json_channels[0];
    assert!(ch.topic.ends_with("/attention"), "{}", ch.topic);
    assert_eq!(ch.schema, fovea::record::ATTENTION_SCHEMA);
    assert_eq!(ch.messages, 8);
    // Every message, with the frame's times and the stage's output.
    let mut reader = RecordingReader::open(&with).unwrap();
    reader.keep_json(true);
    let pool = fovea::frame::FramePool::new(2);
    let mut stamps = Vec::new();
    while let Some(f) = reader.next_frame(&pool).unwrap() {
        stamps.push(f.frame.timestamp_ns);
    }
    let messages = reader.take_json();
    assert_eq!(messages.len(), 8);
    let mut found = 0;
    for m in &messages {
        assert!(stamps.contains(&m.publish_time), "the frame's driver time");
        let v: serde_json::Value = serde_json::from_str(&m.json).unwrap();
        assert_eq!(v["view"], "polar");
        assert!(v["ego"]["dphi"].is_number());
        if let Some(theta) = v["attention"]["theta"].as_f64() {
            assert!((theta.to_degrees() - 35.0).abs() < 6.0, "{v}");
            assert!(!v["events"].as_array().unwrap().is_empty());
            found += 1;
        }
    }
    assert!(found >= 5, "{found} of 8 messages point at the patch");
    // Replayed, the recording gives its frames as before.
    let plain_stats = scan(&plain, |_| {}).unwrap();
    assert!(plain_stats.json_channels.is_empty());
    assert_eq!(plain_stats.skipped_messages, 0);
    assert_eq!(plain_stats.streams[0].frames, 8);

    // The CLI: info names the channel, export writes its JSON lines.
    let out =
        String::from_utf8(fovea().args(["recording", "info"]).arg(&with).ok_stdout()).unwrap();
    assert!(
        out.contains("/attention: 8 message(s) of fovea.Attention"),
        "{out}"
    );
    let plain_out =
        String::from_utf8(fovea().args(["recording", "info"]).arg(&plain).ok_stdout()).unwrap();
    assert!(!plain_out.contains("attention"), "{plain_out}");
    let export = dir.path().join("export");
    let out = String::from_utf8(
        fovea()
            .args(["recording", "export", "--every", "4", "--out-dir"])
            .arg(&export)
            .arg(&with)
            .ok_stdout(),
    )
    .unwrap();
    assert!(out.contains("8 attention message(s)"), "{out}");
    let jsonl: Vec<PathBuf> = std::fs::read_dir(&export)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .collect();
    assert_eq!(jsonl.len(), 1, "{jsonl:?}");
    let lines = std::fs::read_to_string(&jsonl[0]).unwrap();
    assert_eq!(lines.lines().count(), 8);
    for l in lines.lines() {
        serde_json::from_str::<serde_json::Value>(l).unwrap();
    }
}

#[test]
fn fovea_run_attention_prints_the_events_live_and_draws_them_on_snapshots() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), true);
    let source = format!("sim:{}", scene.display());
    let snaps = dir.path().join("snaps");
    let out = String::from_utf8(
        fovea()
            .args(["run", "--pace", "fast", "--frames", "10", "--attention"])
            .args(["--source", &source, "--every", "5", "--out-dir"])
            .arg(&snaps)
            .ok_stdout(),
    )
    .unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert!(lines.len() >= 6, "a line per frame with events:\n{out}");
    for l in &lines {
        assert!(l.starts_with("frame ") && l.contains("(polar)"), "{l}");
    }
    assert!(
        lines.iter().any(|l| l.contains("look at θ 3")),
        "the patch at θ 35°:\n{out}"
    );
    // Snapshots: every view as before, and the polar view with the events drawn.
    let names: Vec<String> = std::fs::read_dir(&snaps)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.contains(&"polar-000005.png".to_string()), "{names:?}");
    let drawn = snaps.join("attention-polar-000005.png");
    assert!(drawn.exists(), "{names:?}");
    let img = image::open(&drawn).unwrap().to_rgb8();
    let red = img.pixels().filter(|p| p.0 == [255, 40, 40]).count();
    assert!(red > 10, "the events' extents are drawn ({red} red pixels)");

    // JSON lines: each frame's output, the statistics last.
    let out = String::from_utf8(
        fovea()
            .args([
                "run",
                "--pace",
                "fast",
                "--frames",
                "6",
                "--attention",
                "polar",
            ])
            .args(["--json", "--source", &source])
            .ok_stdout(),
    )
    .unwrap();
    let values: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(values.len() >= 3, "{out}");
    let (stats, frames) = values.split_last().unwrap();
    assert_eq!(stats["attention_out"], 6);
    for v in frames {
        assert!(!v["events"].as_array().unwrap().is_empty(), "{v}");
    }

    // A view that cannot feed it, or none of that name: a clear error.
    for (view, says) in [
        ("whole", "view 'whole' cannot feed the attention stage"),
        ("polr", "'polr', which is not in the view set"),
    ] {
        let e = fovea()
            .args([
                "run",
                "--pace",
                "fast",
                "--frames",
                "2",
                "--attention",
                view,
            ])
            .args(["--source", &source])
            .failed_stderr();
        assert!(e.contains(says), "{e}");
    }
}

#[test]
fn the_daemon_checks_its_attention_option_like_snapshots() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("fovea.ron");
    let write = |attention: &str| {
        std::fs::write(
            &cfg,
            format!(
                "DaemonConfig(cameras: [(name: \"cam\", source: \"replay:{}\", calibration: \
                 \"{}\", attention: {attention})])",
                repo("recordings/sim-waf-checkerboard-640x480.mcap").display(),
                repo("calib/example-waf.ron").display()
            ),
        )
        .unwrap();
    };
    write("Some((view: \"polr\"))");
    let e = fovea::daemon::check(&cfg, &[]).unwrap_err();
    let text = fovea::error::Chain(&e).to_string();
    assert!(
        text.contains("attention.view") && text.contains("\"polr\""),
        "{text}"
    );
    write("Some((view: \"polar\", config: (reduce: 9)))");
    let text = fovea::error::Chain(&fovea::daemon::check(&cfg, &[]).unwrap_err()).to_string();
    assert!(text.contains("reduce"), "{text}");
    write("Some((view: \"polar\", config: (threshold: 5.0)))");
    let checked = fovea::daemon::check(&cfg, &[]).unwrap();
    assert_eq!(
        checked.cameras[0]
            .config
            .attention
            .as_ref()
            .unwrap()
            .config
            .threshold,
        5.0
    );
    // --check says the same.
    write("Some((view: \"polr\"))");
    let e = fovea()
        .args(["daemon", "--check", "--config"])
        .arg(&cfg)
        .failed_stderr();
    assert!(e.contains("attention.view"), "{e}");
}

#[test]
fn the_daemon_publishes_the_attention_stream_of_a_camera_that_asks() {
    use fovea::daemon::{Daemon, Signals};
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path(), true);
    let cfg = dir.path().join("fovea.ron");
    std::fs::write(
        &cfg,
        format!(
            "DaemonConfig(cameras: [(name: \"cam\", source: \"sim:{}\", calibration: \"{}\", \
             realtime: false, attention: Some((view: \"polar\")))])",
            scene.display(),
            repo("calib/example-waf.ron").display()
        ),
    )
    .unwrap();
    let checked = fovea::daemon::check(&cfg, &[]).unwrap();
    let mut daemon = Daemon::new(checked, Vec::new());
    let (tx, rx) = crossbeam_channel::bounded(1);
    daemon.on_camera_start(move |_, handle| {
        let _ = tx.send(handle.subscribe(Some(&[ATTENTION_STREAM]), 64));
    });
    let signals = Signals::default();
    let flags = signals.clone();
    let running = std::thread::spawn(move || daemon.run(&flags));
    let sub = rx.recv_timeout(Duration::from_secs(60)).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let mut pointed = 0;
    while pointed < 3 {
        assert!(
            std::time::Instant::now() < deadline,
            "no attention from the daemon"
        );
        if let Some(Event::Attention(out)) = sub.recv_timeout(Duration::from_millis(200)) {
            assert_eq!(&*out.view, "polar");
            pointed += usize::from(out.attention.is_some());
        }
    }
    signals.terminate.store(true, Ordering::SeqCst);
    running.join().unwrap().unwrap();
}
