//! Negotiation, control handling and the dequeue loop against fakes that behave the way
//! drivers do (nearest supported size, substitute format, clamped frame rate, corrupt
//! buffers, ENODEV, silence).

use super::*;
use std::io;

struct Fake {
    formats: Vec<FourCc>,
    sizes: Vec<(u32, u32)>,
    /// Frame rates the driver can do; requests snap to the nearest.
    fps: Vec<u32>,
    /// Per size, the rates it can do instead of `fps` (vivid: the larger, the slower).
    rates: BTreeMap<(u32, u32), Vec<u32>>,
    /// Pad each row to a multiple of this many bytes.
    align: u32,
    /// Format the driver substitutes when asked for one it lacks (vivid does this).
    substitute: Option<FourCc>,
    current: FrameFormat,
    interval: FrameInterval,
    controls: Vec<ControlDesc>,
    values: BTreeMap<u32, i64>,
    /// Controls whose written value the driver clamps to this.
    clamp_to: BTreeMap<u32, i64>,
    capture: bool,
    unplugged: bool,
    set_log: Vec<(u32, i64)>,
}

fn ctrl(id: u32, name: &str, kind: ControlKind, min: i64, max: i64, step: u64) -> ControlDesc {
    ControlDesc {
        id,
        name: name.into(),
        kind,
        minimum: min,
        maximum: max,
        step,
        default: min,
        menu: if kind == ControlKind::Menu {
            vec![
                (1, "Manual Mode".into()),
                (3, "Aperture Priority Mode".into()),
            ]
        } else {
            Vec::new()
        },
        read_only: false,
        inactive: false,
    }
}

impl Fake {
    /// A UVC-like webcam: YUYV and MJPEG, three sizes, 15 / 30 fps.
    fn webcam() -> Fake {
        Fake {
            formats: vec![FourCc::MJPEG, FourCc::YUYV],
            sizes: vec![(640, 480), (1280, 720), (320, 240)],
            fps: vec![15, 30],
            rates: BTreeMap::new(),
            align: 1,
            substitute: None,
            current: FrameFormat::packed(FourCc::YUYV, 640, 480),
            interval: FrameInterval::from_fps(30),
            controls: vec![
                ctrl(0x009a0901, "Auto Exposure", ControlKind::Menu, 0, 3, 1),
                ctrl(
                    0x009a0902,
                    "Exposure Time, Absolute",
                    ControlKind::Integer,
                    3,
                    2047,
                    1,
                ),
                ctrl(0x00980913, "Gain", ControlKind::Integer, 0, 255, 1),
                ctrl(
                    0x0098091a,
                    "White Balance Temperature",
                    ControlKind::Integer,
                    2800,
                    6500,
                    10,
                ),
                ctrl(
                    0x0098090c,
                    "White Balance, Automatic",
                    ControlKind::Boolean,
                    0,
                    1,
                    1,
                ),
                ControlDesc {
                    read_only: true,
                    ..ctrl(0x1, "Pixel Rate", ControlKind::Integer, 0, 100, 1)
                },
            ],
            values: BTreeMap::new(),
            clamp_to: BTreeMap::new(),
            capture: true,
            unplugged: false,
            set_log: Vec::new(),
        }
    }

    /// The rates the driver offers at `(w, h)`.
    fn rates_at(&self, w: u32, h: u32) -> &[u32] {
        self.rates.get(&(w, h)).unwrap_or(&self.fps)
    }

    fn check(&self) -> io::Result<()> {
        if self.unplugged {
            Err(io::Error::from_raw_os_error(libc::ENODEV))
        } else {
            Ok(())
        }
    }
}

impl Device for Fake {
    fn path(&self) -> String {
        "/dev/fake0".into()
    }
    fn caps(&self) -> io::Result<DeviceCaps> {
        self.check()?;
        Ok(DeviceCaps {
            driver: "fake".into(),
            card: "Fake Cam".into(),
            bus: "test".into(),
            capture: self.capture,
            streaming: true,
        })
    }
    fn formats(&self) -> io::Result<Vec<FormatDesc>> {
        self.check()?;
        Ok(self
            .formats
            .iter()
            .map(|f| FormatDesc {
                fourcc: *f,
                description: f.to_string(),
            })
            .collect())
    }
    fn sizes(&self, _: FourCc) -> io::Result<Vec<SizeRange>> {
        self.check()?;
        Ok(self
            .sizes
            .iter()
            .map(|&(width, height)| SizeRange::Discrete { width, height })
            .collect())
    }
    fn intervals(&self, _: FourCc, w: u32, h: u32) -> io::Result<Vec<IntervalRange>> {
        Ok(self
            .rates_at(w, h)
            .iter()
            .map(|&f| IntervalRange::Discrete(FrameInterval::from_fps(f)))
            .collect())
    }
    fn set_format(&mut self, want: FrameFormat) -> io::Result<FrameFormat> {
        self.check()?;
        let fourcc = if self.formats.contains(&want.fourcc) {
            want.fourcc
        } else {
            self.substitute.unwrap_or(self.formats[0])
        };
        // Nearest size by area, as drivers pick.
        let area = |(w, h): (u32, u32)| i64::from(w) * i64::from(h);
        let want_area = area((want.width, want.height));
        let &(width, height) = self
            .sizes
            .iter()
            .min_by_key(|s| (area(**s) - want_area).abs())
            .expect("sizes");
        let mut f = FrameFormat::packed(fourcc, width, height);
        if f.stride != 0 {
            f.stride = f.stride.div_ceil(self.align) * self.align;
        }
        self.current = f;
        Ok(f)
    }
    fn format(&self) -> io::Result<FrameFormat> {
        Ok(self.current)
    }
    fn set_interval(&mut self, want: FrameInterval) -> io::Result<FrameInterval> {
        self.check()?;
        let want_fps = want.fps();
        let &fps = self
            .rates_at(self.current.width, self.current.height)
            .iter()
            .min_by(|a, b| {
                (f64::from(**a) - want_fps)
                    .abs()
                    .total_cmp(&(f64::from(**b) - want_fps).abs())
            })
            .expect("fps");
        self.interval = FrameInterval::from_fps(fps);
        Ok(self.interval)
    }
    fn interval(&self) -> io::Result<Option<FrameInterval>> {
        Ok(Some(self.interval))
    }
    fn controls(&self) -> io::Result<Vec<ControlDesc>> {
        self.check()?;
        Ok(self.controls.clone())
    }
    fn control(&self, id: u32) -> io::Result<i64> {
        self.check()?;
        Ok(self.values.get(&id).copied().unwrap_or(0))
    }
    fn set_control(&mut self, id: u32, value: i64) -> io::Result<()> {
        self.check()?;
        self.set_log.push((id, value));
        let v = self.clamp_to.get(&id).copied().unwrap_or(value);
        self.values.insert(id, v);
        Ok(())
    }
}

fn cfg() -> CaptureConfig {
    CaptureConfig::default()
}

#[test]
fn default_request_takes_the_cheapest_format_at_the_largest_size() {
    let mut dev = Fake::webcam();
    let n = negotiate(&mut dev, &cfg()).unwrap();
    assert_eq!(n.format, FrameFormat::packed(FourCc::YUYV, 1280, 720));
    assert_eq!(n.interval, Some(FrameInterval::from_fps(30)));
    assert!(n.adjustments.is_empty(), "{:?}", n.adjustments);
}

/// A vivid-like webcam: the larger the size, the slower (vivid's webcam input offers
/// 3840x2160 at well under 25 fps).
fn slow_at_large_sizes() -> Fake {
    let mut dev = Fake::webcam();
    dev.sizes = vec![
        (320, 180),
        (640, 480),
        (1280, 720),
        (1920, 1080),
        (3840, 2160),
    ];
    dev.rates = BTreeMap::from([
        ((320, 180), vec![5, 30, 60]),
        ((640, 480), vec![5, 30, 60]),
        ((1280, 720), vec![5, 15, 25]),
        ((1920, 1080), vec![5, 10]),
        ((3840, 2160), vec![1, 2]),
    ]);
    dev
}

#[test]
fn default_size_is_the_largest_that_streams_at_25_fps() {
    let mut dev = slow_at_large_sizes();
    let n = negotiate(&mut dev, &cfg()).unwrap();
    assert_eq!(n.format, FrameFormat::packed(FourCc::YUYV, 1280, 720));
    assert_eq!(n.interval, Some(FrameInterval::from_fps(25)));
    let why = n.chosen.expect("the choice is explained");
    assert!(why.contains("chose 1280x720 YUYV at 25.000 fps"), "{why}");
    assert!(why.contains("3840x2160 runs at most 2.000 fps"), "{why}");
    assert!(n.adjustments.is_empty(), "{:?}", n.adjustments);
    // A configured rate is the threshold instead.
    let mut dev = slow_at_large_sizes();
    let c = CaptureConfig {
        fps: Some(10),
        ..cfg()
    };
    let n = negotiate(&mut dev, &c).unwrap();
    assert_eq!((n.format.width, n.format.height), (1920, 1080));
    assert_eq!(n.interval, Some(FrameInterval::from_fps(10)));
    // A configured width restricts the candidates.
    let mut dev = slow_at_large_sizes();
    let c = CaptureConfig {
        width: Some(640),
        ..cfg()
    };
    let n = negotiate(&mut dev, &c).unwrap();
    assert_eq!((n.format.width, n.format.height), (640, 480));
    assert_eq!(n.interval, Some(FrameInterval::from_fps(60)));
    // A size in the config: no choice to explain.
    let mut dev = slow_at_large_sizes();
    let c = CaptureConfig {
        width: Some(3840),
        height: Some(2160),
        ..cfg()
    };
    assert_eq!(negotiate(&mut dev, &c).unwrap().chosen, None);
}

#[test]
fn default_size_without_any_fast_size_is_the_fastest() {
    let mut dev = slow_at_large_sizes();
    for r in dev.rates.values_mut() {
        r.retain(|&f| f <= 10);
    }
    let n = negotiate(&mut dev, &cfg()).unwrap();
    // Every size but 1920x1080 reaches 5 fps at most; it reaches 10.
    assert_eq!((n.format.width, n.format.height), (1920, 1080));
    assert_eq!(n.interval, Some(FrameInterval::from_fps(10)));
    let why = n.chosen.unwrap();
    assert!(why.contains("the fastest size"), "{why}");
    assert!(why.contains("no YUYV size streams at ≥ 25 fps"), "{why}");
}

#[test]
fn stepwise_sizes_offer_their_common_sizes() {
    let s = [SizeRange::Stepwise {
        min_width: 16,
        max_width: 4096,
        step_width: 16,
        min_height: 16,
        max_height: 2160,
        step_height: 8,
    }];
    let c = candidate_sizes(&s);
    for want in [
        (4096, 2160),
        (16, 16),
        (1920, 1080),
        (1280, 720),
        (640, 480),
    ] {
        assert!(c.contains(&want), "{want:?} missing from {c:?}");
    }
    // Every candidate lies on the range's grid.
    assert!(c.iter().all(|&(w, h)| w % 16 == 0 && h % 8 == 0), "{c:?}");
}

#[test]
fn exact_request_is_granted_without_warnings() {
    let mut dev = Fake::webcam();
    let c = CaptureConfig {
        format: Some(FourCc::MJPEG),
        width: Some(640),
        height: Some(480),
        fps: Some(15),
        ..cfg()
    };
    let n = negotiate(&mut dev, &c).unwrap();
    assert_eq!(n.format, FrameFormat::packed(FourCc::MJPEG, 640, 480));
    assert_eq!(n.format.stride, 0);
    assert_eq!(n.interval, Some(FrameInterval::from_fps(15)));
    assert!(n.adjustments.is_empty());
}

#[test]
fn driver_adjustments_are_reported_not_hidden() {
    let mut dev = Fake::webcam();
    dev.align = 64;
    let c = CaptureConfig {
        format: Some(FourCc::YUYV),
        width: Some(1000),
        height: Some(700),
        fps: Some(60),
        ..cfg()
    };
    let n = negotiate(&mut dev, &c).unwrap();
    // What the driver chose, stride padding included.
    assert_eq!((n.format.width, n.format.height), (1280, 720));
    assert_eq!(n.format.stride, 2560);
    assert_eq!(n.interval, Some(FrameInterval::from_fps(30)));
    assert_eq!(n.adjustments.len(), 2, "{:?}", n.adjustments);
    assert!(n.adjustments[0].contains("asked for 1000x700, driver chose 1280x720"));
    assert!(n.adjustments[1].contains("asked for 60 fps, driver chose 30.000 fps"));

    let mut dev = Fake::webcam();
    dev.align = 7; // 640 * 2 = 1280 → 1281: odd padding is still reported as chosen
    let n = negotiate(
        &mut dev,
        &CaptureConfig {
            width: Some(640),
            height: Some(480),
            ..cfg()
        },
    )
    .unwrap();
    assert_eq!(n.format.stride, 1281);
}

#[test]
fn a_substituted_format_is_reported() {
    let mut dev = Fake::webcam();
    dev.formats = vec![FourCc::YUYV, FourCc::GREY];
    dev.substitute = Some(FourCc::GREY);
    // Ask for YUYV, but the fake driver substitutes GREY anyway for this size.
    struct Sub(Fake);
    impl Device for Sub {
        fn path(&self) -> String {
            self.0.path()
        }
        fn caps(&self) -> io::Result<DeviceCaps> {
            self.0.caps()
        }
        fn formats(&self) -> io::Result<Vec<FormatDesc>> {
            self.0.formats()
        }
        fn sizes(&self, f: FourCc) -> io::Result<Vec<SizeRange>> {
            self.0.sizes(f)
        }
        fn intervals(&self, f: FourCc, w: u32, h: u32) -> io::Result<Vec<IntervalRange>> {
            self.0.intervals(f, w, h)
        }
        fn set_format(&mut self, want: FrameFormat) -> io::Result<FrameFormat> {
            self.0.set_format(FrameFormat {
                fourcc: FourCc::GREY,
                ..want
            })
        }
        fn format(&self) -> io::Result<FrameFormat> {
            self.0.format()
        }
        fn set_interval(&mut self, i: FrameInterval) -> io::Result<FrameInterval> {
            self.0.set_interval(i)
        }
        fn interval(&self) -> io::Result<Option<FrameInterval>> {
            self.0.interval()
        }
        fn controls(&self) -> io::Result<Vec<ControlDesc>> {
            self.0.controls()
        }
        fn control(&self, id: u32) -> io::Result<i64> {
            self.0.control(id)
        }
        fn set_control(&mut self, id: u32, v: i64) -> io::Result<()> {
            self.0.set_control(id, v)
        }
    }
    let mut dev = Sub(dev);
    let n = negotiate(
        &mut dev,
        &CaptureConfig {
            format: Some(FourCc::YUYV),
            ..cfg()
        },
    )
    .unwrap();
    assert_eq!(n.format.fourcc, FourCc::GREY);
    assert!(n.adjustments[0].contains("asked for format YUYV, driver chose GREY"));
}

#[test]
fn unavailable_format_names_what_is_offered() {
    let mut dev = Fake::webcam();
    let err = negotiate(
        &mut dev,
        &CaptureConfig {
            format: Some(FourCc::NV12),
            ..cfg()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("format NV12 not offered"), "{err}");
    assert!(err.contains("MJPG, YUYV"), "{err}");
    let mut dev = Fake::webcam();
    dev.formats = vec![FourCc(*b"H264")];
    let err = negotiate(&mut dev, &cfg()).unwrap_err().to_string();
    assert!(err.contains("no format fovea decodes"), "{err}");
    let mut dev = Fake::webcam();
    dev.capture = false;
    assert!(matches!(
        negotiate(&mut dev, &cfg()),
        Err(SourceError::Negotiation { .. })
    ));
}

#[test]
fn unplugged_device_is_disconnected() {
    let mut dev = Fake::webcam();
    dev.unplugged = true;
    assert!(matches!(
        negotiate(&mut dev, &cfg()),
        Err(SourceError::Disconnected { .. })
    ));
    let wanted = BTreeMap::from([("gain".to_string(), 3)]);
    assert!(matches!(
        apply_controls(&mut dev, &wanted),
        Err(SourceError::Disconnected { .. })
    ));
}

#[test]
fn controls_by_friendly_and_driver_names() {
    let mut dev = Fake::webcam();
    let wanted = BTreeMap::from([
        ("exposure".to_string(), 250),
        ("auto_exposure".to_string(), 1),
        ("gain".to_string(), 10),
        ("white_balance".to_string(), 4000),
        ("White Balance, Automatic".to_string(), 0),
    ]);
    let applied = apply_controls(&mut dev, &wanted).unwrap();
    assert_eq!(applied.len(), 5);
    // Automatic modes first, so the manual values after them take.
    let first_two: Vec<u32> = dev.set_log.iter().take(2).map(|(id, _)| *id).collect();
    assert!(first_two.contains(&0x009a0901) && first_two.contains(&0x0098090c));
    assert_eq!(dev.values[&0x009a0902], 250);
    assert_eq!(dev.values[&0x0098091a], 4000);
    let exp = applied.iter().find(|a| a.name == "exposure").unwrap();
    assert_eq!(exp.driver_name, "Exposure Time, Absolute");
    let wanted = BTreeMap::from([("exposure_time_absolute".to_string(), 100)]);
    apply_controls(&mut dev, &wanted).unwrap();
    assert_eq!(dev.values[&0x009a0902], 100);
}

#[test]
fn control_ranges_are_checked_before_the_driver_sees_them() {
    let cases: &[(&str, i64, &str)] = &[
        ("gain", 256, "outside 'Gain' range 0..=255 step 1"),
        ("gain", -1, "outside"),
        ("white_balance", 4005, "step 10"),
        ("auto_exposure", 2, "not a menu item"),
        ("auto_white_balance", 2, "outside"),
        ("pixel_rate", 5, "read-only"),
        ("focus", 1, "no such control"),
    ];
    for &(name, value, expect) in cases {
        let mut dev = Fake::webcam();
        let wanted = BTreeMap::from([(name.to_string(), value)]);
        let err = apply_controls(&mut dev, &wanted).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, SourceError::Control { .. }), "{name}: {text}");
        assert!(text.contains(expect), "{name}={value}: {text}");
        assert!(text.contains(name), "{text}");
        assert!(dev.set_log.is_empty(), "{name}: driver was called");
    }
}

#[test]
fn a_value_the_driver_changes_is_reported() {
    let mut dev = Fake::webcam();
    dev.clamp_to.insert(0x00980913, 200);
    let wanted = BTreeMap::from([("gain".to_string(), 250)]);
    let applied = apply_controls(&mut dev, &wanted).unwrap();
    assert_eq!(applied[0].requested, 250);
    assert_eq!(applied[0].actual, 200);
}

#[test]
fn control_keys_match_v4l2_ctl() {
    assert_eq!(
        control_key("Exposure Time, Absolute"),
        "exposure_time_absolute"
    );
    assert_eq!(
        control_key("White Balance, Automatic"),
        "white_balance_automatic"
    );
    assert_eq!(control_key("  Gain "), "gain");
}

#[test]
fn listing_describes_everything() {
    let dev = Fake::webcam();
    let l = describe(&dev).unwrap();
    assert_eq!(l.caps.card, "Fake Cam");
    assert_eq!(l.formats.len(), 2);
    assert_eq!(l.formats[0].sizes.len(), 3);
    assert_eq!(l.formats[0].sizes[0].1.len(), 2);
    assert_eq!(l.controls.len(), 6);
}

#[test]
fn config_is_strict_ron() {
    let c: CaptureConfig = ron::from_str(
        r#"(format: Some("MJPG"), width: Some(640), height: Some(480), fps: Some(30),
            controls: {"exposure": 250})"#,
    )
    .unwrap();
    assert_eq!(c.format, Some(FourCc::MJPEG));
    assert_eq!(c.buffers, 4);
    assert!(ron::from_str::<CaptureConfig>("(widht: Some(3))").is_err());
}

/// A scripted buffer queue: each dequeue pops the next outcome.
struct FakeQueue {
    script: std::collections::VecDeque<Result<Dequeued, i32>>,
    data: Vec<Vec<u8>>,
    queued: Vec<usize>,
    fail_queue: Option<i32>,
}

const TIMED_OUT: i32 = -1;

impl FakeQueue {
    fn new(script: Vec<Result<Dequeued, i32>>) -> FakeQueue {
        FakeQueue {
            script: script.into(),
            data: vec![vec![1, 2, 3, 4], vec![5, 6, 7, 8]],
            queued: Vec::new(),
            fail_queue: None,
        }
    }
}

impl BufferQueue for FakeQueue {
    fn dequeue(&mut self, _timeout: Duration) -> io::Result<Dequeued> {
        match self.script.pop_front() {
            Some(Ok(d)) => Ok(d),
            Some(Err(TIMED_OUT)) | None => Err(io::Error::from(io::ErrorKind::TimedOut)),
            Some(Err(errno)) => Err(io::Error::from_raw_os_error(errno)),
        }
    }
    fn bytes(&self, d: &Dequeued) -> &[u8] {
        &self.data[d.index][..d.bytesused]
    }
    fn queue(&mut self, index: usize) -> io::Result<()> {
        if let Some(e) = self.fail_queue {
            return Err(io::Error::from_raw_os_error(e));
        }
        self.queued.push(index);
        Ok(())
    }
}

fn buf(index: usize, sequence: u32, error: bool) -> Result<Dequeued, i32> {
    Ok(Dequeued {
        index,
        bytesused: 3,
        error,
        sequence,
        timestamp_ns: Some(1_000 + u64::from(sequence)),
    })
}

fn stream_info() -> StreamInfo {
    let mut s = StreamInfo::new("cam0", FrameFormat::packed(FourCc::GREY, 3, 1));
    s.device = "/dev/fake0".into();
    s
}

const LONG: Duration = Duration::from_secs(3600);

#[test]
fn capture_copies_requeues_and_counts_gaps_and_corrupt_buffers() {
    let mut q = FakeQueue::new(vec![
        buf(0, 7, false),
        buf(1, 8, true),   // corrupt: skipped, counted
        buf(0, 11, false), // 9 (corrupt) was seen; 9, 10 missing → 2 drops
    ]);
    let mut st = CaptureState::new();
    let info = stream_info();
    let pool = FramePool::new(2);
    let f = capture_next(&mut q, &mut st, &info, &pool, LONG, LONG).unwrap();
    assert_eq!(
        (f.sequence, f.timestamp_ns, f.bytes()),
        (7, 1007, &[1, 2, 3][..])
    );
    assert_eq!(f.format, info.format);
    let f = capture_next(&mut q, &mut st, &info, &pool, LONG, LONG).unwrap();
    assert_eq!(f.sequence, 11);
    assert_eq!(st.stats.frames, 2);
    assert_eq!(st.stats.corrupt, 1);
    assert_eq!(st.stats.dropped, 2);
    // Every buffer went straight back to the driver.
    assert_eq!(q.queued, vec![0, 1, 0]);
}

#[test]
fn a_timeout_is_a_timeout_until_silence_persists() {
    let info = stream_info();
    let pool = FramePool::new(2);
    let mut q = FakeQueue::new(vec![Err(TIMED_OUT)]);
    let mut st = CaptureState::new();
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, Duration::ZERO, LONG),
        Err(SourceError::Timeout { .. })
    ));
    assert_eq!(st.stats.timeouts, 1);
    // With the silence threshold passed, the same timeout means the camera is gone.
    let mut q = FakeQueue::new(vec![Err(TIMED_OUT)]);
    let err = capture_next(
        &mut q,
        &mut st,
        &info,
        &pool,
        Duration::ZERO,
        Duration::ZERO,
    );
    match err {
        Err(SourceError::Disconnected { device, reason }) => {
            assert_eq!(device, "/dev/fake0");
            assert!(reason.contains("no frame for"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn enodev_anywhere_is_disconnected_and_other_errors_are_io() {
    let info = stream_info();
    let pool = FramePool::new(2);
    let mut st = CaptureState::new();
    let mut q = FakeQueue::new(vec![Err(libc::ENODEV)]);
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, LONG, LONG),
        Err(SourceError::Disconnected { .. })
    ));
    let mut q = FakeQueue::new(vec![buf(0, 1, false)]);
    q.fail_queue = Some(libc::ENODEV);
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, LONG, LONG),
        Err(SourceError::Disconnected { .. })
    ));
    let mut q = FakeQueue::new(vec![Err(libc::EIO)]);
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, LONG, LONG),
        Err(SourceError::Io { .. })
    ));
    // EAGAIN (non-blocking fd, spurious wakeup) past the deadline is a timeout.
    let mut q = FakeQueue::new(vec![Err(libc::EAGAIN)]);
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, Duration::ZERO, LONG),
        Err(SourceError::Timeout { .. })
    ));
    // EINTR is retried within the timeout.
    let mut q = FakeQueue::new(vec![Err(libc::EINTR), buf(1, 2, false)]);
    assert_eq!(
        capture_next(&mut q, &mut st, &info, &pool, LONG, LONG)
            .unwrap()
            .sequence,
        2
    );
}

#[test]
fn only_corrupt_buffers_until_the_deadline_is_a_timeout() {
    let info = stream_info();
    let pool = FramePool::new(2);
    let mut st = CaptureState::new();
    let mut q = FakeQueue::new(vec![buf(0, 1, true)]);
    assert!(matches!(
        capture_next(&mut q, &mut st, &info, &pool, Duration::ZERO, LONG),
        Err(SourceError::Timeout { .. })
    ));
    assert_eq!(st.stats.corrupt, 1);
    assert_eq!(q.queued, vec![0]);
}

#[test]
fn a_driver_clock_that_is_not_monotonic_is_replaced_by_ours() {
    let info = stream_info();
    let pool = FramePool::new(2);
    let mut st = CaptureState::new();
    let mut d = buf(0, 1, false).unwrap();
    d.timestamp_ns = None;
    let mut q = FakeQueue::new(vec![Ok(d)]);
    let before = crate::frame::monotonic_now_ns();
    let f = capture_next(&mut q, &mut st, &info, &pool, LONG, LONG).unwrap();
    assert!(f.timestamp_ns >= before);
    assert!(f.timestamp_ns <= crate::frame::monotonic_now_ns());
    assert!(st.warned_clock);
}

/// What happened to a fake device's file descriptor, in order: the calls a stream makes on
/// it and the moment it is closed.
type FdLog = std::sync::Arc<std::sync::Mutex<Vec<&'static str>>>;

fn log(l: &FdLog, what: &'static str) {
    if let Ok(mut v) = l.lock() {
        v.push(what);
    }
}

/// A streaming fake: the [`Fake`] driver's answers, a file descriptor that is closed when
/// the device is dropped, and streams that record their calls on it.
struct FakeStreaming {
    fake: Fake,
    fd: FdLog,
}

impl Drop for FakeStreaming {
    fn drop(&mut self) {
        log(&self.fd, "close");
    }
}

/// A fake's running stream: no frames (every dequeue times out), its stop recorded.
struct FakeStream {
    fd: FdLog,
}

impl BufferQueue for FakeStream {
    fn dequeue(&mut self, _timeout: Duration) -> io::Result<Dequeued> {
        Err(io::Error::from(io::ErrorKind::TimedOut))
    }
    fn bytes(&self, _d: &Dequeued) -> &[u8] {
        &[]
    }
    fn queue(&mut self, _index: usize) -> io::Result<()> {
        Ok(())
    }
}

impl Drop for FakeStream {
    fn drop(&mut self) {
        log(&self.fd, "VIDIOC_STREAMOFF");
        log(&self.fd, "VIDIOC_REQBUFS 0");
    }
}

macro_rules! forward_device {
    ($t:ty) => {
        impl Device for $t {
            fn path(&self) -> String {
                self.fake.path()
            }
            fn caps(&self) -> io::Result<DeviceCaps> {
                self.fake.caps()
            }
            fn formats(&self) -> io::Result<Vec<FormatDesc>> {
                self.fake.formats()
            }
            fn sizes(&self, f: FourCc) -> io::Result<Vec<SizeRange>> {
                self.fake.sizes(f)
            }
            fn intervals(&self, f: FourCc, w: u32, h: u32) -> io::Result<Vec<IntervalRange>> {
                self.fake.intervals(f, w, h)
            }
            fn set_format(&mut self, want: FrameFormat) -> io::Result<FrameFormat> {
                self.fake.set_format(want)
            }
            fn format(&self) -> io::Result<FrameFormat> {
                self.fake.format()
            }
            fn set_interval(&mut self, i: FrameInterval) -> io::Result<FrameInterval> {
                self.fake.set_interval(i)
            }
            fn interval(&self) -> io::Result<Option<FrameInterval>> {
                self.fake.interval()
            }
            fn controls(&self) -> io::Result<Vec<ControlDesc>> {
                self.fake.controls()
            }
            fn control(&self, id: u32) -> io::Result<i64> {
                self.fake.control(id)
            }
            fn set_control(&mut self, id: u32, v: i64) -> io::Result<()> {
                self.fake.set_control(id, v)
            }
        }
    };
}
forward_device!(FakeStreaming);

impl StreamingDevice for FakeStreaming {
    type Queue = FakeStream;
    fn start_streaming(&mut self, _buffers: u32) -> io::Result<FakeStream> {
        log(&self.fd, "VIDIOC_REQBUFS");
        log(&self.fd, "VIDIOC_STREAMON");
        Ok(FakeStream {
            fd: self.fd.clone(),
        })
    }
}

fn streaming_fake() -> (FakeStreaming, FdLog) {
    let fd = FdLog::default();
    (
        FakeStreaming {
            fake: Fake::webcam(),
            fd: fd.clone(),
        },
        fd,
    )
}

#[test]
fn a_capture_dropped_while_streaming_stops_the_stream_before_closing_the_device() {
    let (dev, fd) = streaming_fake();
    let mut cap = Capture::new(dev, &cfg()).unwrap();
    cap.start().unwrap();
    // Dropped without stop(), as `fovea record` does on its way out.
    drop(cap);
    let calls = fd.lock().unwrap().clone();
    assert_eq!(
        calls,
        [
            "VIDIOC_REQBUFS",
            "VIDIOC_STREAMON",
            "VIDIOC_STREAMOFF",
            "VIDIOC_REQBUFS 0",
            "close"
        ],
        "every stream call must reach the device's descriptor before it is closed"
    );
}

#[test]
fn buffers_outside_their_range_are_refused_before_the_device_is_touched() {
    for buffers in [0, 1, 33, 1000] {
        let (dev, fd) = streaming_fake();
        let c = CaptureConfig { buffers, ..cfg() };
        let e = Capture::new(dev, &c).unwrap_err();
        assert!(
            matches!(
                e,
                SourceError::Config {
                    field: "buffers",
                    ..
                }
            ),
            "{buffers}: {e}"
        );
        assert!(e.to_string().contains("expected 2..=32"), "{e}");
        assert_eq!(*fd.lock().unwrap(), ["close"]);
    }
}
