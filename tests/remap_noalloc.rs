//! Per frame nothing allocates: every kernel's `run`, and the whole live pipeline
//! (capture → decode → remap on the view workers → the attention stage → publish to a
//! subscriber and a sink), are
//! watched by a counting allocator.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::calib::Calibration;
use fovea::frame::{FourCc, Frame, FrameFormat, FramePool};
use fovea::pipeline::{
    Event, Pipeline, Sink, SinkError, SinkInput, SinkItem, SinkReport, Status, ViewFilter,
};
use fovea::remap::{Image, InputLayout, Interp, PixelKind};
use fovea::source::{FrameSource, SourceError, SourceStats, StreamInfo};
use fovea::view::{View, ViewConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The allocation counter is global: tests that read it take turns.
static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn no_kernel_allocates_per_frame() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron"))
        .unwrap()
        .for_frame(160, 120)
        .unwrap();
    let cam = calib.camera();
    let rgb = fovea::view::scene::render(&cam, PixelKind::Rgb8).unwrap();
    let mut cfg = ViewConfig::default();
    for v in &mut cfg.views {
        v.adwaf.rmax_px = 40.0;
    }
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let frame = rgb.to_kind(kind);
        let src = frame.as_ref();
        for spec in &cfg.views {
            let view = View::new(spec, &cam).unwrap();
            let lut = view.lut().unwrap();
            for interp in [
                Interp::Nearest,
                Interp::BilinearF32,
                Interp::FIXED5,
                Interp::FIXED,
                Interp::Area,
            ] {
                let plan = view
                    .remapper(&lut, interp, InputLayout::of(&src), [0; 3])
                    .unwrap();
                let mut out = Image::new(view.width(), view.height(), kind).unwrap();
                let mut dst = out.as_mut();
                let before = ALLOCS.load(Ordering::Relaxed);
                for _ in 0..3 {
                    plan.touch();
                    plan.run(&src, &mut dst).unwrap();
                }
                let after = ALLOCS.load(Ordering::Relaxed);
                assert_eq!(after, before, "{} {interp} {kind} allocated", view.name());
            }
        }
    }
}

/// An endless GREY source: one prepared frame, copied into the pipeline's pool each time
/// (as a driver's buffer is), paced a little so the consumers are sometimes behind.
struct Endless {
    stream: StreamInfo,
    bytes: Vec<u8>,
    next: u64,
    stats: SourceStats,
    made: Arc<AtomicU64>,
}

impl FrameSource for Endless {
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
        std::thread::sleep(Duration::from_micros(300));
        let n = self.next;
        self.next += 1;
        self.stats.frames += 1;
        self.made.fetch_add(1, Ordering::Relaxed);
        Ok(Frame {
            sequence: n,
            timestamp_ns: n * 33_333_333,
            arrival_unix_ns: n * 33_333_333,
            format: self.stream.format,
            data: pool.copy_from(&self.bytes),
        })
    }
    fn stats(&self) -> SourceStats {
        self.stats
    }
}

/// A sink of raw frames and views that only counts (what a sink does is its own business;
/// the pipeline's feeding of it must not allocate).
struct Counting2 {
    seen: Arc<AtomicU64>,
}

impl Sink for Counting2 {
    fn name(&self) -> &str {
        "count"
    }
    fn wants(&self) -> SinkInput {
        SinkInput {
            raw_frames: true,
            views: ViewFilter::All,
            attention: true,
            depth: 4,
        }
    }
    fn consume(&mut self, _item: SinkItem) -> Result<(), SinkError> {
        self.seen.fetch_add(1, Ordering::Relaxed);
        // Slower than the frames come: its channel stays full (see the reader below).
        std::thread::sleep(Duration::from_micros(200));
        Ok(())
    }
    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: 0,
            summary: String::new(),
        })
    }
}

#[test]
fn the_processing_loop_allocates_nothing_per_frame_once_warm() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron")).unwrap();
    let (w, h) = (160u32, 120u32);
    let cam = calib.for_frame(w, h).unwrap().camera();
    let frame = fovea::view::scene::render(&cam, PixelKind::Gray8).unwrap();
    let mut views = ViewConfig::default();
    for v in &mut views.views {
        v.adwaf.rmax_px = 40.0;
    }
    let made = Arc::new(AtomicU64::new(0));
    let source = Endless {
        stream: StreamInfo::new("endless", FrameFormat::packed(FourCc::GREY, w, h)),
        bytes: frame.data.to_vec(),
        next: 0,
        stats: SourceStats::default(),
        made: made.clone(),
    };
    let mut source = Some(source);
    let sink_seen = Arc::new(AtomicU64::new(0));
    let builder = Pipeline::builder()
        .source_factory(
            "endless",
            Box::new(move || match source.take() {
                Some(s) => Ok(Box::new(s) as Box<dyn FrameSource>),
                None => Err(SourceError::Unsupported("opened once only".into())),
            }),
        )
        .calibration(calib)
        .views(views)
        // The attention stage too: its output is recycled like the views'.
        .attention(fovea::attention::AttentionConfig::default(), "polar")
        .parallel_views(true)
        .sink(Box::new(Counting2 {
            seen: sink_seen.clone(),
        }));
    let sub = builder.subscribe(None, 4);
    let pipeline = builder.start().unwrap();
    // The subscriber and the sink read slower than the views come, so their channels stay
    // full (each drops its oldest): the number of view frames held — the channels, the one
    // each reader holds, the one being rendered — is at its largest all the time, and each
    // view's ring reaches that size during the warm-up. (A ring grows only when readers
    // hold more of a view than they ever did.)
    let got = Arc::new(AtomicU64::new(0));
    let quit = Arc::new(AtomicBool::new(false));
    let reader = {
        let (got, quit) = (got.clone(), quit.clone());
        std::thread::spawn(move || {
            while !quit.load(Ordering::Relaxed) {
                match sub.recv_timeout(Duration::from_millis(50)) {
                    Some(Event::Frame(v)) => {
                        std::thread::sleep(Duration::from_micros(200));
                        got.fetch_add(1, Ordering::Relaxed);
                        drop(v);
                    }
                    Some(Event::Status(Status::Stopped)) => break,
                    _ => {}
                }
            }
            sub
        })
    };
    let wait_for = |n: u64| {
        let deadline = Instant::now() + Duration::from_secs(60);
        while got.load(Ordering::Relaxed) < n {
            assert!(Instant::now() < deadline, "the pipeline stalled");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    wait_for(1500);
    let before = ALLOCS.load(Ordering::Relaxed);
    let frames_before = made.load(Ordering::Relaxed);
    wait_for(1500 + 2500);
    let after = ALLOCS.load(Ordering::Relaxed);
    let frames_after = made.load(Ordering::Relaxed);
    quit.store(true, Ordering::Relaxed);
    let stats = pipeline.stop();
    let sub = reader.join().unwrap();
    let frames = frames_after - frames_before;
    assert!(sink_seen.load(Ordering::Relaxed) > 0, "the sink was fed");
    assert!(
        stats.attention_out == stats.frames_out && stats.attention_failed == 0,
        "the attention stage ran on every frame: {}",
        stats.line()
    );
    // Nothing per frame. The one exception, bounded by a constant: a view's ring makes a
    // slot (the Arc and its image: 2 allocations) when readers happen to hold more frames
    // of that view than ever before, at most 32 slots per view for the whole run. Under a
    // loaded machine such a new peak can come after the warm-up.
    // (The attention stage's ring: the same, the Arc and its event list per slot.)
    let bound = 5 * 32 * 2 + 32 * 2;
    assert!(
        after - before <= bound && ((after - before) as u64) < frames,
        "{} allocations over {frames} frames (2500 view frames read) through capture, \
         decode, remap and publish (allowed: {bound}, ring growth only); {}",
        after - before,
        stats.line()
    );
    drop(sub);
}
