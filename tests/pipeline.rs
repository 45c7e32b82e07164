//! The live pipeline: end to end against `fovea views`, slow subscribers and sinks,
//! disconnects, corrupt frames, reconfiguration while running, failures that must fail the
//! run, and a prompt, clean stop.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

use fovea::calib::Calibration;
use fovea::frame::{FourCc, Frame, FrameFormat, FramePool, PooledBuf};
use fovea::pipeline::{
    Event, Pipeline, ReconfigureError, Sink, SinkError, SinkInput, SinkItem, SinkReport,
    SourceFactory, Status, ViewFilter, ViewSetError,
};
use fovea::record::{Recorder, RecorderOptions};
use fovea::source::replay::{Pacing, ReplayOptions};
use fovea::source::{FrameSource, OpenOptions, SourceError, SourceSpec, SourceStats, StreamInfo};
use fovea::view::{ViewConfig, ViewError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn calibration() -> Calibration {
    Calibration::load(&repo("calib/example-waf.ron")).unwrap()
}

/// A GREY source of `frames` frames of 160×120 (the calibration's aspect ratio); frame
/// number `short` (if any) is truncated; after the last frame it ends or disconnects.
struct FakeSource {
    stream: StreamInfo,
    next: u64,
    frames: u64,
    short: Option<u64>,
    disconnect_at_end: bool,
    delay: Duration,
    /// Panic when asked for this frame (a bug in a source must fail the run).
    panic_at: Option<u64>,
    stats: SourceStats,
}

impl FakeSource {
    fn new(frames: u64) -> Self {
        FakeSource {
            stream: StreamInfo::new("fake", FrameFormat::packed(FourCc::GREY, 160, 120)),
            next: 0,
            frames,
            short: None,
            disconnect_at_end: false,
            delay: Duration::ZERO,
            panic_at: None,
            stats: SourceStats::default(),
        }
    }
}

impl FrameSource for FakeSource {
    fn stream(&self) -> &StreamInfo {
        &self.stream
    }
    fn start(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
    fn next_frame(&mut self, pool: &FramePool, _timeout: Duration) -> Result<Frame, SourceError> {
        if self.next >= self.frames {
            return Err(if self.disconnect_at_end {
                SourceError::Disconnected {
                    device: "fake".into(),
                    reason: "unplugged".into(),
                }
            } else {
                SourceError::EndOfStream {
                    source_name: "fake".into(),
                }
            });
        }
        std::thread::sleep(self.delay);
        let n = self.next;
        if self.panic_at == Some(n) {
            panic!("fake source: a bug at frame {n}");
        }
        self.next += 1;
        self.stats.frames += 1;
        let len = if self.short == Some(n) {
            100
        } else {
            160 * 120
        };
        let bytes: Vec<u8> = (0..len).map(|i| ((i as u64 + n * 7) % 251) as u8).collect();
        Ok(Frame {
            sequence: n,
            timestamp_ns: n * 33_333_333,
            arrival_unix_ns: fovea::frame::unix_now_ns(),
            format: self.stream.format,
            data: pool.copy_from(&bytes),
        })
    }
    fn stats(&self) -> SourceStats {
        self.stats
    }
}

fn factory_of(
    make: impl FnMut() -> Result<Box<dyn FrameSource>, SourceError> + Send + 'static,
) -> SourceFactory {
    Box::new(make)
}

/// Collect events until `Stopped` (or a generous deadline: a hang fails, it does not wait
/// forever).
fn drain(sub: &fovea::pipeline::Subscription, slow: Duration) -> (u64, Vec<Status>) {
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut frames, mut statuses) = (0, Vec::new());
    while Instant::now() < deadline {
        match sub.recv_timeout(Duration::from_millis(200)) {
            Some(Event::Frame(_)) => {
                frames += 1;
                std::thread::sleep(slow);
            }
            Some(Event::Status(s)) => {
                let stop = s == Status::Stopped;
                statuses.push(s);
                if stop {
                    break;
                }
            }
            Some(Event::Attention(_)) => panic!("no attention stage in these pipelines"),
            None => {}
        }
    }
    (frames, statuses)
}

/// The default views (same names), on a small AdWAF image so the tests run fast.
fn small_views() -> ViewConfig {
    let mut cfg = ViewConfig::default();
    for v in &mut cfg.views {
        v.adwaf.rmax_px = 40.0;
    }
    cfg
}

/// A pipeline of `FakeSource::new(frames)` (adjusted by `adjust`, again at each reopen)
/// with the bundled calibration and the small views.
fn fake_pipeline(
    frames: u64,
    adjust: impl Fn(&mut FakeSource) + Send + 'static,
) -> fovea::pipeline::PipelineBuilder {
    Pipeline::builder()
        .source_factory(
            "fake",
            factory_of(move || {
                let mut s = FakeSource::new(frames);
                adjust(&mut s);
                Ok(Box::new(s))
            }),
        )
        .calibration(calibration())
        .views(small_views())
}

#[test]
fn a_slow_subscriber_does_not_slow_a_fast_one() {
    let n = 40;
    let builder = Pipeline::builder()
        .source_factory("fake", factory_of(move || Ok(Box::new(FakeSource::new(n)))))
        .calibration(calibration())
        .views(small_views())
        .lossless(true);
    // Subscribed before the start: both see the stream from its first frame.
    let fast = builder.subscribe(Some(&["fovea"]), 64);
    let slow = builder.subscribe(Some(&["fovea"]), 2);
    let pipeline = builder.start().unwrap();
    let (fast_id, slow_id) = (fast.id(), slow.id());
    let slow_thread = std::thread::spawn(move || {
        let r = drain(&slow, Duration::from_millis(30));
        // Handed back, not dropped: it must still be subscribed when the stats are taken.
        (r, slow)
    });
    let (fast_frames, statuses) = drain(&fast, Duration::ZERO);
    let ((slow_frames, _), slow) = slow_thread.join().unwrap();
    let slow_dropped = slow.dropped();
    let stats = pipeline.stop();
    assert_eq!(stats.frames_in, n);
    assert_eq!(stats.frames_out, n);
    assert_eq!(fast_frames, n, "the fast subscriber got every frame");
    assert!(
        slow_frames < n && slow_dropped > 0,
        "slow got {slow_frames}, dropped {slow_dropped}"
    );
    assert_eq!(
        slow_frames + slow_dropped,
        n,
        "every frame the slow one missed is counted"
    );
    assert!(statuses.contains(&Status::EndOfStream));
    let by_id = |id| stats.subscribers.iter().find(|s| s.id == id).unwrap();
    assert_eq!(
        by_id(slow_id).dropped,
        slow_dropped,
        "{:?}",
        stats.subscribers
    );
    assert_eq!(by_id(fast_id).dropped, 0, "{:?}", stats.subscribers);
    drop(slow);
}

#[test]
fn a_source_that_disconnects_and_comes_back_resumes_publishing() {
    let opens = Arc::new(AtomicU32::new(0));
    let o = opens.clone();
    let factory = factory_of(move || {
        // First open works (5 frames, then unplugged); the next two fail; then the device is
        // back with 5 more frames.
        let k = o.fetch_add(1, Ordering::SeqCst);
        match k {
            0 => {
                let mut s = FakeSource::new(5);
                s.disconnect_at_end = true;
                Ok(Box::new(s))
            }
            1 | 2 => Err(SourceError::Disconnected {
                device: "fake".into(),
                reason: "not there yet".into(),
            }),
            _ => Ok(Box::new(FakeSource::new(5))),
        }
    });
    let builder = Pipeline::builder()
        .source_factory("fake", factory)
        .calibration(calibration())
        .views(small_views())
        .lossless(true)
        .backoff(Duration::from_millis(5), Duration::from_millis(20));
    let sub = builder.subscribe(Some(&["polar"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, statuses) = drain(&sub, Duration::ZERO);
    let stats = pipeline.stop();
    assert_eq!(frames, 10, "{statuses:?}");
    assert_eq!(stats.disconnects, 1);
    assert_eq!(stats.reconnects, 1);
    assert_eq!(opens.load(Ordering::SeqCst), 4);
    let kinds: Vec<&str> = statuses
        .iter()
        .map(|s| match s {
            Status::Streaming(_) => "streaming",
            Status::Disconnected { .. } => "disconnected",
            Status::Reconnected(_) => "reconnected",
            Status::EndOfStream => "end",
            Status::Stopped => "stopped",
            _ => "other",
        })
        .collect();
    assert_eq!(
        kinds,
        ["streaming", "disconnected", "reconnected", "end", "stopped"]
    );
}

#[test]
fn a_corrupt_frame_is_skipped_and_counted() {
    let builder = fake_pipeline(12, |s| s.short = Some(5)).lossless(true);
    let sub = builder.subscribe(Some(&["whole"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, _) = drain(&sub, Duration::ZERO);
    let stats = pipeline.stop();
    assert_eq!(frames, 11);
    assert_eq!(stats.dropped_decode, 1);
    assert_eq!(stats.frames_in, 12);
    assert_eq!(stats.frames_out, 11);
}

fn fovea_threads() -> Vec<String> {
    std::fs::read_dir("/proc/self/task")
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
                .map(|c| c.trim().to_string())
                .filter(|c| c.starts_with("fovea-"))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn stop_in_the_middle_returns_promptly_and_joins_every_thread() {
    let builder = fake_pipeline(u64::MAX, |s| s.delay = Duration::from_millis(2))
        .record(std::env::temp_dir().join(format!("fovea-stop-{}.mcap", std::process::id())));
    // On the builder: it sees every view frame, so the count below is exact.
    let sub = builder.subscribe(None, 8);
    let pipeline = builder.start().unwrap();
    let mut seen = 0u64;
    while seen < 10 {
        if let Some(Event::Frame(_)) = sub.recv_timeout(Duration::from_secs(10)) {
            seen += 1;
        }
    }
    assert!(fovea_threads().iter().any(|t| t == "fovea-capture"));
    // A watchdog rather than a timing assertion: a stop that hangs fails the test.
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    std::thread::spawn(move || {
        let stats = pipeline.stop();
        let _ = tx.send(stats);
    });
    let stats = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("stop() returned");
    assert!(
        stats.frames_in >= 2,
        "10 view frames are 2 source frames of 5 views"
    );
    // Everything published before the stop is still in the subscriber's channel (or was
    // dropped from it, counted).
    let mut after = 0;
    while let Some(event) = sub.recv_timeout(Duration::from_millis(0)) {
        if let Event::Frame(_) = event {
            after += 1;
        }
    }
    assert_eq!(
        seen + after + sub.dropped(),
        stats.views_out,
        "seen {seen}, left {after}, dropped {}",
        sub.dropped()
    );
    stats.result().unwrap();
    let left = fovea_threads();
    assert!(left.is_empty(), "threads left running: {left:?}");
}

#[test]
fn replay_end_to_end_gives_exactly_what_fovea_views_gives() {
    let dir = std::env::temp_dir().join(format!("fovea-e2e-{}", std::process::id()));
    let rec = repo("recordings/sim-waf-checkerboard-640x480.mcap");
    let calib = repo("calib/example-waf.ron");
    let fovea = || fovea();
    fovea()
        .args([
            "run", "--pace", "fast", "--frames", "3", "--interp", "fixed", "--calib",
        ])
        .arg(&calib)
        .arg("--source")
        .arg(format!("replay:{}", rec.display()))
        .arg("--out-dir")
        .arg(dir.join("run"))
        .assert()
        .success();
    // Written under a temporary name and renamed: none is left behind.
    let names: Vec<String> = std::fs::read_dir(dir.join("run"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 15, "{names:?}");
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    fovea()
        .args(["recording", "export"])
        .arg(&rec)
        .arg("--out-dir")
        .arg(dir.join("frames"))
        .assert()
        .success();
    let mut exported: Vec<PathBuf> = std::fs::read_dir(dir.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    exported.sort();
    for (seq, frame) in exported.iter().take(3).enumerate() {
        let out = dir.join(format!("views-{seq}"));
        fovea()
            .args(["views", "--interp", "fixed", "--calib"])
            .arg(&calib)
            .arg("--input")
            .arg(frame)
            .arg("--out-dir")
            .arg(&out)
            .assert()
            .success();
        for view in ["whole", "fovea", "parafovea", "polar", "rf"] {
            let a = image::open(out.join(format!("{view}.png")))
                .unwrap()
                .to_luma8();
            let b = image::open(dir.join("run").join(format!("{view}-{seq:06}.png")))
                .unwrap()
                .to_luma8();
            assert_eq!(a.dimensions(), b.dimensions(), "{view} frame {seq}");
            assert!(
                a.as_raw() == b.as_raw(),
                "{view} frame {seq}: pipeline and `fovea views` differ"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_late_subscriber_is_told_the_stream_first() {
    let pipeline = fake_pipeline(u64::MAX, |s| s.delay = Duration::from_millis(5))
        .start()
        .unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let late = pipeline.subscribe(Some(&["fovea"]), 8);
    match late.recv_timeout(Duration::from_secs(10)) {
        Some(Event::Status(Status::Streaming(s))) => assert_eq!(s.format.width, 160),
        other => panic!("first event {other:?}"),
    }
    assert!(matches!(
        late.recv_timeout(Duration::from_secs(10)),
        Some(Event::Frame(_))
    ));
    pipeline.stop();
}

/// The same views without `rf`, and the fovea once more under another name.
fn other_views() -> ViewConfig {
    let mut cfg = small_views();
    cfg.views.retain(|v| v.name() != "rf");
    let mut extra = cfg
        .views
        .iter()
        .find(|v| v.name() == "fovea")
        .unwrap()
        .clone();
    extra.name = Some("fovea2".into());
    cfg.views.push(extra);
    cfg
}

#[test]
fn a_reload_loses_no_frame_and_tells_every_subscriber() {
    let n = 150u64;
    let builder = Pipeline::builder()
        .source_factory(
            "fake",
            factory_of(move || {
                let mut s = FakeSource::new(n);
                s.delay = Duration::from_millis(3);
                Ok(Box::new(s))
            }),
        )
        .calibration(calibration())
        .views(small_views())
        .lossless(true);
    // Deep enough never to drop: every view frame is counted.
    let all = builder.subscribe(None, 8192);
    let rf_only = builder.subscribe(Some(&["rf"]), 8192);
    let pipeline = builder.start().unwrap();
    let handle = pipeline.handle();
    let reloader = std::thread::spawn(move || {
        let mut done = 0;
        let (a, b) = (small_views(), other_views());
        for i in 0..6 {
            std::thread::sleep(Duration::from_millis(40));
            let cfg = if i % 2 == 0 { &b } else { &a };
            match handle.reconfigure(&calibration(), cfg) {
                Ok(_) => done += 1,
                Err(ReconfigureError::Stopped) => break,
                Err(e) => panic!("{e}"),
            }
        }
        done
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut changes = Vec::new();
    let mut frames_since_change = Vec::new();
    let mut since = 0u64;
    while Instant::now() < deadline {
        match all.recv_timeout(Duration::from_millis(200)) {
            Some(Event::Frame(v)) => {
                seqs.entry(v.view.to_string()).or_default().push(v.sequence);
                since += 1;
            }
            Some(Event::Status(Status::ViewsChanged(c))) => {
                frames_since_change.push(since);
                since = 0;
                changes.push(c);
            }
            Some(Event::Status(Status::Stopped)) => break,
            _ => {}
        }
    }
    let reloads = reloader.join().unwrap();
    let stats = pipeline.stop();
    assert!(
        reloads >= 2,
        "only {reloads} reloads happened during the run"
    );
    assert_eq!(stats.reconfigurations, reloads as u64);
    assert_eq!(changes.len(), reloads, "one ViewsChanged per reload");
    assert!(
        frames_since_change.iter().skip(1).all(|&f| f > 0),
        "reloads happened between frames: {frames_since_change:?}"
    );
    assert_eq!(changes[0].removed, ["rf"]);
    assert_eq!(changes[0].added, ["fovea2"]);
    assert_eq!(stats.frames_in, n);
    assert_eq!(stats.frames_out, n, "every frame published in full");
    assert_eq!(stats.dropped_queue + stats.dropped_remap, 0);
    // Views in both sets: every sequence number exactly once, in order.
    for view in ["whole", "fovea", "parafovea", "polar"] {
        let got = &seqs[view];
        assert_eq!(got, &(0..n).collect::<Vec<_>>(), "{view}");
    }
    // The subscriber to `rf` is told when it goes.
    let mut missing = 0;
    while let Some(e) = rf_only.recv_timeout(Duration::from_millis(0)) {
        if let Event::Status(Status::ViewsMissing { views }) = e {
            assert_eq!(views, ["rf"]);
            missing += 1;
        }
    }
    assert_eq!(
        missing,
        reloads.div_ceil(2),
        "told at every reload that removes rf"
    );
}

#[test]
fn an_invalid_reconfiguration_is_rejected_and_the_old_views_keep_running() {
    let builder = fake_pipeline(u64::MAX, |s| s.delay = Duration::from_millis(2));
    let sub = builder.subscribe(Some(&["polar"]), 64);
    let pipeline = builder.start().unwrap();
    let mut dup = small_views();
    dup.views.push(dup.views[0].clone());
    let mut bad_name = small_views();
    bad_name.views[1].name = Some("../../escape".into());
    let mut bad_lens = small_views();
    bad_lens.views[0].adwaf.rmax_px = -1.0;
    let cases: [(ViewConfig, &str); 4] = [
        (ViewConfig { views: vec![] }, "empty"),
        (dup, "duplicate"),
        (bad_name, "bad name"),
        (bad_lens, "bad lens"),
    ];
    for (cfg, what) in cases {
        match pipeline.reconfigure(&calibration(), &cfg) {
            Err(ReconfigureError::Invalid(e)) => {
                let ok = match what {
                    "empty" => matches!(e, ViewSetError::Empty),
                    "duplicate" => {
                        matches!(e, ViewSetError::View(ViewError::DuplicateName { .. }))
                    }
                    "bad name" => matches!(e, ViewSetError::View(ViewError::BadName { .. })),
                    _ => matches!(e, ViewSetError::View(_)),
                };
                assert!(ok, "{what}: {e}");
            }
            other => panic!("{what}: {other:?}"),
        }
    }
    // The old views are still published, and nobody was told of a change.
    let mut frames = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while frames < 5 && Instant::now() < deadline {
        match sub.recv_timeout(Duration::from_millis(200)) {
            Some(Event::Frame(v)) => {
                assert_eq!(&*v.view, "polar");
                frames += 1;
            }
            Some(Event::Status(s)) => {
                assert!(matches!(s, Status::Streaming(_)), "unexpected status {s:?}");
            }
            Some(Event::Attention(_)) => panic!("no attention stage here"),
            None => {}
        }
    }
    assert_eq!(frames, 5);
    let stats = pipeline.stop();
    assert_eq!(stats.reconfigurations, 0);
}

#[test]
fn a_subscriber_to_a_view_that_does_not_exist_is_told_so() {
    let builder = Pipeline::builder()
        .source_factory("fake", factory_of(|| Ok(Box::new(FakeSource::new(3)))))
        .calibration(calibration())
        .views(small_views());
    let early = builder.subscribe(Some(&["fovea", "nope"]), 64);
    let pipeline = builder.start().unwrap();
    let late = pipeline.subscribe(Some(&["typo"]), 64);
    let (_, statuses) = drain(&early, Duration::ZERO);
    assert!(
        statuses.contains(&Status::ViewsMissing {
            views: vec!["nope".into()]
        }),
        "{statuses:?}"
    );
    let (_, statuses) = drain(&late, Duration::ZERO);
    assert!(
        statuses.contains(&Status::ViewsMissing {
            views: vec!["typo".into()]
        }),
        "{statuses:?}"
    );
    pipeline.stop();
}

/// A sink that takes raw frames, sleeps per item, and fails with ENOSPC at item `fail_at`.
struct TestSink {
    name: &'static str,
    input: SinkInput,
    delay: Duration,
    fail_at: Option<u64>,
    panic_at: Option<u64>,
    seen: Arc<AtomicU64>,
}

impl TestSink {
    fn new(name: &'static str, input: SinkInput) -> (Self, Arc<AtomicU64>) {
        let seen = Arc::new(AtomicU64::new(0));
        (
            TestSink {
                name,
                input,
                delay: Duration::ZERO,
                fail_at: None,
                panic_at: None,
                seen: seen.clone(),
            },
            seen,
        )
    }
}

impl Sink for TestSink {
    fn name(&self) -> &str {
        self.name
    }
    fn wants(&self) -> SinkInput {
        self.input.clone()
    }
    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        if matches!(item, SinkItem::Status(_)) {
            return Ok(());
        }
        let n = self.seen.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(self.delay);
        if self.panic_at == Some(n) {
            panic!("test sink: a bug at item {n}");
        }
        if self.fail_at == Some(n) {
            return Err(SinkError::Io {
                path: "/fake/disk/out.bin".into(),
                op: "write",
                source: std::io::Error::from_raw_os_error(28),
            });
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: self.seen.load(Ordering::SeqCst),
            summary: format!("{} items", self.seen.load(Ordering::SeqCst)),
        })
    }
}

#[test]
fn a_failing_sink_is_reported_once_and_fails_the_run_but_not_the_others() {
    let n = 30;
    let (mut full_disk, _) = TestSink::new("disk", SinkInput::raw_frames(4));
    full_disk.fail_at = Some(3);
    let (slow, slow_seen) = TestSink::new("slow", SinkInput::views(ViewFilter::All, 2));
    let slow = TestSink {
        delay: Duration::from_millis(15),
        ..slow
    };
    let builder = Pipeline::builder()
        .source_factory("fake", factory_of(move || Ok(Box::new(FakeSource::new(n)))))
        .calibration(calibration())
        .views(small_views())
        .lossless(true)
        .sink(Box::new(full_disk))
        .sink(Box::new(slow));
    let fast = builder.subscribe(Some(&["fovea"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, statuses) = drain(&fast, Duration::ZERO);
    let stats = pipeline.stop();
    assert_eq!(frames, n, "neither sink slowed the subscriber");
    let failed: Vec<_> = statuses
        .iter()
        .filter(|s| matches!(s, Status::SinkFailed { .. }))
        .collect();
    assert_eq!(failed.len(), 1, "{statuses:?}");
    let disk = stats.sinks.iter().find(|s| s.name == "disk").unwrap();
    let error = disk.error.as_deref().unwrap();
    assert!(error.contains("No space left on device"), "{error}");
    assert_eq!(
        error.matches("No space left on device").count(),
        1,
        "cause said once: {error}"
    );
    assert_eq!(disk.consumed, 3, "three frames written before the failure");
    let slow = stats.sinks.iter().find(|s| s.name == "slow").unwrap();
    assert!(slow.error.is_none());
    assert!(slow.dropped > 0, "the slow sink lost frames: {slow:?}");
    assert_eq!(
        slow.consumed + slow.dropped,
        n * 5,
        "every view frame it missed is counted"
    );
    assert_eq!(slow_seen.load(Ordering::SeqCst), slow.consumed);
    assert_eq!(slow.report.as_ref().unwrap().kept, slow.consumed);
    let err = stats.result().unwrap_err().to_string();
    assert!(err.contains("sink 'disk' failed"), "{err}");
    assert_eq!(err.matches("No space left on device").count(), 1, "{err}");
}

/// A sink still draining when the source ends, and failing then: its `SinkFailed` comes
/// before `Stopped`, which is the last event a subscriber hears.
#[test]
fn a_sink_that_fails_while_draining_is_heard_of_before_stopped() {
    let n = 6;
    let (mut late, _) = TestSink::new("late", SinkInput::raw_frames(8));
    late.delay = Duration::from_millis(40);
    late.fail_at = Some(4);
    let builder = fake_pipeline(n, |_| {}).lossless(true).sink(Box::new(late));
    let sub = builder.subscribe(Some(&["fovea"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, statuses) = drain(&sub, Duration::ZERO);
    assert_eq!(frames, n);
    let failed = statuses
        .iter()
        .position(|s| matches!(s, Status::SinkFailed { .. }));
    assert!(failed.is_some(), "the failure before Stopped: {statuses:?}");
    assert_eq!(statuses.last(), Some(&Status::Stopped), "{statuses:?}");
    let stats = pipeline.stop();
    assert!(stats.result().is_err());
    let after: Vec<_> = sub.receiver().try_iter().collect();
    assert!(after.is_empty(), "nothing after Stopped: {after:?}");
}

#[test]
fn a_panicking_thread_fails_the_run() {
    // The capture thread (a source with a bug).
    let builder = fake_pipeline(u64::MAX, |s| s.panic_at = Some(4)).lossless(true);
    let sub = builder.subscribe(Some(&["whole"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, statuses) = drain(&sub, Duration::ZERO);
    let stats = pipeline.stop();
    assert_eq!(frames, 4);
    let at = statuses
        .iter()
        .position(|s| matches!(s, Status::ThreadPanicked { thread, .. } if thread == "capture"))
        .unwrap_or_else(|| panic!("{statuses:?}"));
    assert_eq!(statuses.last(), Some(&Status::Stopped));
    assert!(at < statuses.len() - 1);
    assert_eq!(stats.failures.len(), 1, "{:?}", stats.failures);
    let err = stats.result().unwrap_err().to_string();
    assert!(
        err.contains("capture thread panicked: fake source: a bug at frame 4"),
        "{err}"
    );

    // A sink's thread.
    let (mut buggy, _) = TestSink::new("buggy", SinkInput::raw_frames(64));
    buggy.panic_at = Some(2);
    let builder = fake_pipeline(10, |_| {})
        .lossless(true)
        .sink(Box::new(buggy));
    let sub = builder.subscribe(Some(&["whole"]), 64);
    let pipeline = builder.start().unwrap();
    let (frames, _) = drain(&sub, Duration::ZERO);
    let stats = pipeline.stop();
    assert_eq!(frames, 10, "the pipeline went on");
    let err = stats.result().unwrap_err().to_string();
    assert!(
        err.contains("sink 'buggy' failed: the sink panicked"),
        "{err}"
    );
}

/// A GREY recording whose driver timestamps are `stamps`.
fn recording_with_stamps(name: &str, stamps: &[u64]) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pipeline");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let format = FrameFormat::packed(FourCc::GREY, 160, 120);
    let id = rec.add_stream(&StreamInfo::new("cam", format)).unwrap();
    for (i, &ts) in stamps.iter().enumerate() {
        let frame = Frame {
            sequence: i as u64,
            timestamp_ns: ts,
            arrival_unix_ns: 1_700_000_000_000_000_000 + i as u64 * 33_333_333,
            format,
            data: PooledBuf::unpooled(vec![(i * 40) as u8; 160 * 120]),
        };
        rec.write_frame(id, &frame).unwrap();
    }
    rec.finish().unwrap();
    path
}

#[test]
fn a_replay_whose_timestamps_jump_is_not_waited_for() {
    let ms = 1_000_000u64;
    let hour = 3_600_000 * ms;
    let stamps = [
        0,
        33 * ms,
        hour,
        hour + 33 * ms,
        1 << 63,
        (1 << 63) + 33 * ms,
        u64::MAX - 1,
        5 * ms,
    ];
    let path = recording_with_stamps("jumps.mcap", &stamps);
    let options = OpenOptions {
        replay: ReplayOptions {
            pacing: Pacing::RealTime,
            ..ReplayOptions::default()
        },
        ..OpenOptions::default()
    };
    let builder = Pipeline::builder()
        .source(SourceSpec::Replay(path), options)
        .calibration(calibration())
        .views(small_views())
        .frame_timeout(Duration::from_millis(100))
        .lossless(true);
    let sub = builder.subscribe(Some(&["whole"]), 64);
    let pipeline = builder.start().unwrap();
    // A watchdog, not a timing: before the fix the third frame was due in an hour.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut frames = 0;
    while Instant::now() < deadline {
        match sub.recv_timeout(Duration::from_millis(100)) {
            Some(Event::Frame(_)) => frames += 1,
            Some(Event::Status(Status::Stopped)) => break,
            _ => {}
        }
    }
    let stats = pipeline.stop();
    assert_eq!(frames, stamps.len(), "{}", stats.line());
    stats.result().unwrap();
}

/// `fovea run --record` on a disk that fills mid-run. Without root there is no small
/// filesystem to fill, so the file-size limit stands in for it: past `RLIMIT_FSIZE` a write
/// fails (EFBIG, with SIGXFSZ ignored) exactly where a full disk fails with ENOSPC.
#[test]
fn run_record_on_a_disk_that_fills_fails_with_the_cause_said_once() {
    use std::os::unix::process::CommandExt;
    let rec = repo("recordings/sim-waf-checkerboard-640x480.mcap");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pipeline");
    std::fs::create_dir_all(&dir).unwrap();
    let out_path = dir.join("full-disk.mcap");
    let _ = std::fs::remove_file(&out_path);
    let mut cmd = std::process::Command::new(assert_cmd::cargo::cargo_bin("fovea"));
    cmd.args([
        "run", "--pace", "fast", "--frames", "60", "--loop", "--json",
    ])
    .arg("--record")
    .arg(&out_path)
    .arg("--calib")
    .arg(repo("calib/example-waf.ron"))
    .arg("--source")
    .arg(format!("replay:{}", rec.display()));
    // SAFETY: between fork and exec only async-signal-safe calls (setrlimit, signal).
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: 400 << 10,
                rlim_max: 400 << 10,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "exit status 0; stderr:\n{stderr}");
    assert_eq!(
        stderr.matches("File too large").count(),
        1,
        "the cause once; stderr:\n{stderr}"
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: stdout {:?}", String::from_utf8_lossy(&out.stdout)));
    let record = json["sinks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "record")
        .unwrap();
    assert!(
        record["error"].as_str().unwrap().contains("File too large"),
        "{record}"
    );
    // What the file holds, as the stats say, is what reading it back gives.
    let readable: u64 = fovea::record::scan(&out_path, |_| {})
        .unwrap()
        .streams
        .iter()
        .map(|s| s.frames)
        .sum();
    assert!(readable > 0 && readable < 60, "{readable}");
    assert_eq!(record["report"]["kept"], readable, "{record}");
    let summary = record["report"]["summary"].as_str().unwrap();
    assert!(
        summary.contains(&format!("the file holds {readable} readable frames")),
        "{summary}"
    );
}

#[test]
fn view_frames_share_their_name() {
    let builder = Pipeline::builder()
        .source_factory("fake", factory_of(|| Ok(Box::new(FakeSource::new(4)))))
        .calibration(calibration())
        .views(small_views())
        .lossless(true);
    let sub = builder.subscribe(Some(&["polar"]), 64);
    let pipeline = builder.start().unwrap();
    let mut names = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while names.len() < 4 && Instant::now() < deadline {
        if let Some(Event::Frame(v)) = sub.recv_timeout(Duration::from_millis(100)) {
            names.push(v.view.clone());
        }
    }
    pipeline.stop();
    assert_eq!(names.len(), 4);
    assert!(names.windows(2).all(|w| Arc::ptr_eq(&w[0], &w[1])));
}
