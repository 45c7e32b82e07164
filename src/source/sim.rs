//! A simulated scene as a frame source: `--source sim:SCENE.ron`.
//!
//! Frames are rendered on demand by [`crate::sim::Simulator`] in the scene's sensor format
//! (`sensor.format`: GREY, YUYV, UYVY, NV12, RGB3, BGR3, MJPG; MJPG also when the scene
//! lists `Mjpeg`), stamped with the scene's own clock (frame
//! index / fps, offset to the monotonic clock at start) and numbered from 0.

use super::{FrameInterval, FrameSource, SourceError, SourceStats, StreamInfo};
use crate::frame::encode::encode_rgb8;
use crate::frame::{monotonic_now_ns, unix_now_ns, FourCc, Frame, FrameFormat, FramePool};
use crate::sim::scene::LensSource;
use crate::sim::{Scene, Simulator};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How fast a simulated source delivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimPacing {
    /// Every frame as soon as it is rendered.
    #[default]
    AsFastAsPossible,
    /// At the scene's frame rate.
    RealTime,
}

/// Which clock stamps a simulated frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimClock {
    /// Like a camera: the monotonic clock at start plus scene time; arrival is now.
    #[default]
    Live,
    /// The scene's own clock only (driver timestamp = frame number / fps, arrival the same
    /// from the Unix epoch): recordings made with it are byte-for-byte reproducible.
    Scene,
}

/// Options of a simulated source.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// Pacing.
    pub pacing: SimPacing,
    /// End after this many frames (default: never).
    pub frames: Option<u64>,
    /// Time stamps.
    pub clock: SimClock,
}

/// Frames of a simulated scene.
pub struct SimSource {
    sim: Simulator,
    stream: StreamInfo,
    options: SimOptions,
    next: u64,
    start: Option<(Instant, u64)>,
    stats: SourceStats,
}

impl SimSource {
    /// Load the scene file and prepare its renderer.
    pub fn open(path: &Path, options: SimOptions) -> Result<SimSource, SourceError> {
        let scene = Scene::load(path).map_err(|e| SourceError::Negotiation {
            device: format!("sim:{}", path.display()),
            reason: crate::error::Chain(&e).to_string(),
        })?;
        // A scene seen through a calibration file names it, as a recording does: what
        // `fovea run` remaps its frames with, and what `fovea record` stores.
        let calibration = match &scene.scene().lens {
            LensSource::Calibration(file) => {
                let full = path.parent().unwrap_or(Path::new("")).join(file);
                Some(
                    std::fs::canonicalize(&full)
                        .unwrap_or(full)
                        .display()
                        .to_string(),
                )
            }
            LensSource::Model { .. } => None,
        };
        let mut source =
            Self::from_simulator(Simulator::new(scene), &path.display().to_string(), options);
        source.stream.calibration = calibration;
        Ok(source)
    }

    /// A source over an already built simulator.
    pub fn from_simulator(sim: Simulator, name: &str, options: SimOptions) -> SimSource {
        let s = &sim.scene().scene().sensor;
        let fourcc = if sim.effects().contains(&"Mjpeg") {
            FourCc::MJPEG
        } else {
            // Validated by the scene loader.
            FourCc::parse(&s.format).unwrap_or(FourCc::GREY)
        };
        let mut stream = StreamInfo::new("sim", FrameFormat::packed(fourcc, s.width, s.height));
        // The rate as a fraction: fps to a millionth.
        stream.interval = Some(FrameInterval {
            numerator: 1_000_000,
            denominator: (s.fps * 1e6).round().clamp(1.0, u32::MAX as f64) as u32,
        });
        stream.device = format!("sim:{name}");
        stream.driver = "fovea-sim".into();
        stream.card = "simulated WAF camera".into();
        SimSource {
            sim,
            stream,
            options,
            next: 0,
            start: None,
            stats: SourceStats::default(),
        }
    }

    /// The simulator (ground truth of the frames).
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// Where the scene came from, as given.
    pub fn scene_path(&self) -> PathBuf {
        PathBuf::from(self.stream.device.trim_start_matches("sim:"))
    }
}

impl FrameSource for SimSource {
    fn stream(&self) -> &StreamInfo {
        &self.stream
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.start.is_none() {
            self.start = Some((Instant::now(), monotonic_now_ns()));
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        self.start()?;
        if self.options.frames.is_some_and(|n| self.next >= n) {
            return Err(SourceError::EndOfStream {
                source_name: self.stream.device.clone(),
            });
        }
        let (t0, mono0) = self.start.unwrap_or((Instant::now(), monotonic_now_ns()));
        let fps = self.sim.scene().scene().sensor.fps;
        if self.options.pacing == SimPacing::RealTime {
            // fps ≥ 1/3600 (validated), so this only fails after ~10¹⁵ frames; a due time
            // past what Instant holds is "not yet", never a panic.
            let due = Duration::try_from_secs_f64(self.next as f64 / fps)
                .ok()
                .and_then(|d| t0.checked_add(d));
            let now = Instant::now();
            let due = due.unwrap_or(now + timeout + Duration::from_secs(1));
            if due > now + timeout {
                std::thread::sleep(timeout);
                self.stats.timeouts += 1;
                return Err(SourceError::Timeout {
                    source_name: self.stream.device.clone(),
                    waited: timeout,
                });
            }
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        // A dropped frame is a frame number never delivered, so the scene time moves on.
        let index = self.sim.delivered(self.next);
        let frame = self.sim.render(index);
        let before = if self.next == 0 {
            0
        } else {
            self.sim.delivered(self.next - 1) + 1
        };
        self.stats.dropped += index - before;
        let fourcc = self.stream.format.fourcc;
        let data = match (&frame.jpeg, fourcc) {
            (Some(jpeg), _) => pool.copy_from(jpeg),
            (None, FourCc::GREY) => pool.copy_from(&frame.gray),
            (None, _) => {
                // The sensor's own format, from the grey radiance (no colour in scenes yet).
                let rgb: Vec<u8> = frame.gray.iter().flat_map(|&g| [g, g, g]).collect();
                let (_, bytes) =
                    encode_rgb8(&rgb, frame.width, frame.height, fourcc).map_err(|e| {
                        SourceError::Negotiation {
                            device: self.stream.device.clone(),
                            reason: format!("cannot deliver {fourcc}: {e}"),
                        }
                    })?;
                pool.copy_from(&bytes)
            }
        };
        self.next += 1;
        self.stats.frames += 1;
        let (timestamp_ns, arrival_unix_ns) = match self.options.clock {
            SimClock::Live => (mono0 + frame.timestamp_ns, unix_now_ns()),
            SimClock::Scene => (frame.timestamp_ns, frame.timestamp_ns),
        };
        Ok(Frame {
            sequence: frame.index,
            timestamp_ns,
            arrival_unix_ns,
            format: self.stream.format,
            data,
        })
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}
