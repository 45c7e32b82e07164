//! Where frames come from: the [`FrameSource`] trait and its implementations — a V4L2
//! camera ([`v4l2`]), a recording ([`replay`]) and a synthetic test pattern
//! ([`pattern`]). Everything downstream (the pipeline,
//! the recorder, every test) sees only the trait, so it runs the same with or without a
//! camera.
//!
//! A source delivers frames exactly as the device (or file) produced them, copied into a
//! buffer from the caller's [`FramePool`]; it never decodes. It reports the format the
//! driver actually chose ([`FrameSource::stream`]), never the one asked for.
//!
//! # Errors and what the caller does with them
//! - [`SourceError::Timeout`]: no frame within the timeout; the source is still usable.
//!   Call again (the pipeline counts these).
//! - [`SourceError::Disconnected`]: the device is gone (unplugged, ENODEV, timeouts that
//!   persist). Drop the source and reopen it from its [`SourceSpec`] with backoff.
//! - [`SourceError::EndOfStream`]: a recording ended (and does not loop).
//! - anything else: configuration or I/O errors that retrying will not fix.
//!
//! # Example: record a test pattern, replay it, decode it
//! ```
//! use fovea::frame::{Decoder, FramePool, PixelKind};
//! use fovea::record::{Recorder, RecorderOptions};
//! use fovea::source::replay::{ReplayOptions, ReplaySource};
//! use fovea::source::{open, FrameSource, OpenOptions, SourceSpec};
//! use std::time::Duration;
//!
//! let path = std::env::temp_dir().join("fovea-doc-example.mcap");
//! let pool = FramePool::new(4);
//! let mut camera = open(&"pattern:YUYV:64x48@30".parse::<SourceSpec>()?, &OpenOptions::default())?;
//! let mut rec = Recorder::create(&path, RecorderOptions::default())?;
//! let stream = rec.add_stream(camera.stream())?;
//! for _ in 0..10 {
//!     rec.write_frame(stream, &camera.next_frame(&pool, Duration::from_millis(100))?)?;
//! }
//! rec.finish()?;
//!
//! let mut replay = ReplaySource::open(&path, ReplayOptions::default())?;
//! assert_eq!(replay.stream().format, camera.stream().format);
//! let frame = replay.next_frame(&pool, Duration::from_millis(100))?;
//! let mut rgb = vec![0u8; PixelKind::Rgb8.len(frame.format.width, frame.format.height)];
//! Decoder::new().decode_into(&frame.format, frame.bytes(), PixelKind::Rgb8, &mut rgb)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod capture;
mod feed;
pub mod libcamera;
pub mod pattern;
pub mod replay;
pub mod sim;
pub mod v4l2;

pub use capture::{CaptureConfig, MAX_BUFFERS, MAX_SIDE, MIN_BUFFERS};

use crate::frame::{Frame, FramePool};
/// Moved to [`crate::frame`] (the layer `source` and `record` share); re-exported so
/// `fovea::source::StreamInfo` keeps working.
pub use crate::frame::{FrameInterval, SourceStats, StreamInfo};
use crate::record::RecordError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use std::time::Duration;
use thiserror::Error;

/// Why a source could not deliver a frame.
#[derive(Debug, Error)]
pub enum SourceError {
    /// No frame arrived within the timeout; the source is still usable.
    #[error("{source_name}: no frame within {waited:?}")]
    Timeout {
        /// The source.
        source_name: String,
        /// How long it waited.
        waited: Duration,
    },
    /// The device is gone; reopen it (with backoff) from its spec.
    #[error("{device}: disconnected: {reason}")]
    Disconnected {
        /// Device path.
        device: String,
        /// What showed it.
        reason: String,
    },
    /// The recording has no more frames.
    #[error("{source_name}: end of stream")]
    EndOfStream {
        /// The source.
        source_name: String,
    },
    /// The device could not be opened or queried.
    #[error("{device}: {op}")]
    Io {
        /// Device path.
        device: String,
        /// What fovea was doing (`VIDIOC_S_FMT`, `open`, …).
        op: String,
        /// The OS error (the cause in the chain, not repeated in the message: print the
        /// error with [`crate::error::Chain`] or anyhow's `{:#}`).
        #[source]
        source: std::io::Error,
    },
    /// The device cannot deliver what was asked for.
    #[error("{device}: {reason}")]
    Negotiation {
        /// Device path.
        device: String,
        /// What it cannot do, and what it can.
        reason: String,
    },
    /// A capture setting outside its range (see [`CaptureConfig`]); no device was touched.
    #[error("{device}: capture setting {field} = {value}: expected {expected}")]
    Config {
        /// Device path (or source name) the setting was for.
        device: String,
        /// The setting (`buffers`, `width`, …).
        field: &'static str,
        /// The value given.
        value: String,
        /// Its valid range.
        expected: String,
    },
    /// A control from the configuration could not be applied.
    #[error("{device}: control '{control}': {reason}")]
    Control {
        /// Device path.
        device: String,
        /// Control name as configured.
        control: String,
        /// Why (unknown name, out of range, read-only, driver refused).
        reason: String,
    },
    /// A recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordError),
    /// This build or machine cannot open this kind of source.
    #[error("{0}")]
    Unsupported(String),
}

/// A supplier of frames: a camera, a recording or (later) a simulated scene.
///
/// Implementations must never block longer than the timeout they are given, never panic,
/// and report [`SourceError::Disconnected`] promptly when their device goes away. A source
/// is used from one thread at a time (the capture thread) but may be moved between threads.
pub trait FrameSource: Send {
    /// What is actually being delivered (after negotiation).
    fn stream(&self) -> &StreamInfo;

    /// Start streaming. Idempotent. `next_frame` starts a stopped source itself.
    fn start(&mut self) -> Result<(), SourceError>;

    /// Stop streaming (buffers stay allocated). Idempotent.
    fn stop(&mut self) -> Result<(), SourceError>;

    /// The next frame, copied into a buffer from `pool`; waits at most `timeout`.
    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError>;

    /// Counters so far.
    fn stats(&self) -> SourceStats;
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn stream(&self) -> &StreamInfo {
        (**self).stream()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        (**self).start()
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        (**self).stop()
    }
    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        (**self).next_frame(pool, timeout)
    }
    fn stats(&self) -> SourceStats {
        (**self).stats()
    }
}

/// Which source to open: `v4l2:/dev/video0`, `v4l2:0` (index), `libcamera:<id>` or
/// `libcamera:0` (index), `replay:FILE.mcap`, `sim:SCENE.ron`, `pattern:YUYV:320x240@30`. In config files (serde) a source is the
/// same string, e.g. `source: "v4l2:/dev/video0"` in RON.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// A V4L2 capture device.
    V4l2(v4l2::DeviceRef),
    /// A libcamera camera (feature `libcamera`): `libcamera:platform/vimc.0 Sensor B`.
    Libcamera(libcamera::CameraRef),
    /// A recording.
    Replay(PathBuf),
    /// A simulated scene (`sim:SCENE.ron`).
    Sim(PathBuf),
    /// A synthetic test pattern (`pattern:YUYV:320x240@30`).
    Pattern(pattern::PatternSpec),
}

impl SourceSpec {
    /// A live camera (V4L2 or libcamera): frames come at the camera's pace, and a slow
    /// consumer drops frames rather than stalling it (recordings and scenes may instead be
    /// processed losslessly).
    pub fn is_camera(&self) -> bool {
        matches!(self, SourceSpec::V4l2(_) | SourceSpec::Libcamera(_))
    }
}

impl std::str::FromStr for SourceSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<SourceSpec, String> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| {
            format!("source '{s}': expected v4l2:/dev/videoN, v4l2:N, libcamera:ID, replay:FILE.mcap or sim:SCENE.ron")
        })?;
        if rest.is_empty() {
            return Err(format!("source '{s}': nothing after '{kind}:'"));
        }
        match kind {
            "v4l2" => Ok(SourceSpec::V4l2(match rest.parse::<u32>() {
                Ok(i) => v4l2::DeviceRef::Index(i),
                Err(_) => v4l2::DeviceRef::Path(PathBuf::from(rest)),
            })),
            "libcamera" => Ok(SourceSpec::Libcamera(libcamera::CameraRef::parse(rest))),
            "replay" => Ok(SourceSpec::Replay(PathBuf::from(rest))),
            "sim" => Ok(SourceSpec::Sim(PathBuf::from(rest))),
            "pattern" => Ok(SourceSpec::Pattern(rest.parse()?)),
            _ => Err(format!(
                "source '{s}': unknown kind '{kind}' (expected v4l2, libcamera, replay, sim or pattern)"
            )),
        }
    }
}

impl fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceSpec::V4l2(d) => write!(f, "v4l2:{d}"),
            SourceSpec::Libcamera(c) => write!(f, "libcamera:{c}"),
            SourceSpec::Replay(p) => write!(f, "replay:{}", p.display()),
            SourceSpec::Sim(p) => write!(f, "sim:{}", p.display()),
            SourceSpec::Pattern(p) => write!(f, "pattern:{p}"),
        }
    }
}

impl Serialize for SourceSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for SourceSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// How to open a source from a [`SourceSpec`] (the pipeline reopens with the same options
/// after a disconnect).
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// Camera capture settings (V4L2 today; any camera stack reads the same).
    pub capture: CaptureConfig,
    /// Replay settings.
    pub replay: replay::ReplayOptions,
    /// Simulated-scene settings.
    pub sim: sim::SimOptions,
}

/// Open the source `spec` names.
pub fn open(spec: &SourceSpec, options: &OpenOptions) -> Result<Box<dyn FrameSource>, SourceError> {
    match spec {
        SourceSpec::V4l2(dev) => v4l2::open(dev, &options.capture),
        #[cfg(feature = "libcamera")]
        SourceSpec::Libcamera(cam) => Ok(Box::new(libcamera::LibcameraSource::open(
            cam,
            &options.capture,
        )?)),
        #[cfg(not(feature = "libcamera"))]
        SourceSpec::Libcamera(cam) => Err(SourceError::Unsupported(format!(
            "{}: this fovea was built without the `libcamera` feature (rebuild with \
             `--features libcamera`; it needs libcamera >= 0.3, see the README)",
            libcamera::device_name(cam)
        ))),
        SourceSpec::Replay(path) => Ok(Box::new(replay::ReplaySource::open(
            path,
            options.replay.clone(),
        )?)),
        SourceSpec::Sim(path) => Ok(Box::new(sim::SimSource::open(path, options.sim.clone())?)),
        SourceSpec::Pattern(p) => Ok(Box::new(pattern::PatternSource::new(p.clone())?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_specs_in_config_files_are_their_command_line_strings() {
        #[derive(Debug, Deserialize, Serialize, PartialEq)]
        struct Config {
            sources: Vec<SourceSpec>,
        }
        let text = r#"(sources: ["v4l2:/dev/video2", "v4l2:0", "replay:a.mcap",
            "sim:scene.ron", "pattern:YUYV:64x48@30", "libcamera:platform/vimc.0 Sensor B",
            "libcamera:1"])"#;
        let c: Config = ron::from_str(text).unwrap();
        assert_eq!(
            c.sources[0],
            SourceSpec::V4l2(v4l2::DeviceRef::Path("/dev/video2".into()))
        );
        assert_eq!(c.sources[1], SourceSpec::V4l2(v4l2::DeviceRef::Index(0)));
        assert_eq!(c.sources[2], SourceSpec::Replay("a.mcap".into()));
        assert!(matches!(c.sources[4], SourceSpec::Pattern(_)));
        assert_eq!(
            c.sources[5],
            SourceSpec::Libcamera(libcamera::CameraRef::Id("platform/vimc.0 Sensor B".into()))
        );
        assert_eq!(
            c.sources[6],
            SourceSpec::Libcamera(libcamera::CameraRef::Index(1))
        );
        assert_eq!(
            c.sources[5].to_string(),
            "libcamera:platform/vimc.0 Sensor B"
        );
        let back: Config = ron::from_str(&ron::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let e = ron::from_str::<Config>(r#"(sources: ["usb:3"])"#).unwrap_err();
        assert!(e.to_string().contains("unknown kind 'usb'"), "{e}");
    }
}
