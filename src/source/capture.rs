//! What to ask a camera for ([`CaptureConfig`]): format, size, rate, buffers, controls.
//!
//! Generic over the camera stack: the V4L2 source reads it today, a libcamera source will
//! read the same settings, and a daemon's config file names them in RON. Compiled with or
//! without the `v4l2` feature. No I/O here: checking a config ([`CaptureConfig::validate`])
//! needs no device.

use super::SourceError;
use crate::frame::FourCc;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Fewest streaming buffers a capture may queue: with one, the driver has nowhere to write
/// while fovea copies a frame out.
pub const MIN_BUFFERS: u32 = 2;
/// Most streaming buffers a capture may queue (each holds a whole frame; 32 cover a second
/// of 30 fps video, far more than a capture thread that copies each frame out needs).
pub const MAX_BUFFERS: u32 = 32;
/// Largest width or height a capture may ask for, pixels (the decoders' limit,
/// [`crate::frame::decode::MAX_SIDE`]).
pub const MAX_SIDE: u32 = crate::frame::decode::MAX_SIDE;

/// What to ask the camera for (RON, in the daemon's config). Every field is optional.
/// Without a size or rate, the V4L2 source takes the largest size the device streams at
/// ≥ 25 fps in the cheapest-to-decode format it offers (else its fastest size), and says
/// what it chose and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// Stream name (recording topic stem).
    pub name: String,
    /// Pixel format, e.g. "YUYV", "MJPG".
    pub format: Option<FourCc>,
    /// Width, pixels (1..=[`MAX_SIDE`]).
    pub width: Option<u32>,
    /// Height, pixels (1..=[`MAX_SIDE`]).
    pub height: Option<u32>,
    /// Frames per second (≥ 1).
    pub fps: Option<u32>,
    /// Streaming buffers to queue ([`MIN_BUFFERS`]..=[`MAX_BUFFERS`]).
    pub buffers: u32,
    /// Controls by name (`exposure`, `auto_exposure`, `gain`, `white_balance`,
    /// `auto_white_balance`, or any driver control in v4l2-ctl's spelling, e.g.
    /// `exposure_time_absolute`) → value.
    pub controls: BTreeMap<String, i64>,
    /// No frame for this long while streaming means the camera is gone (≥ 1 ms).
    pub disconnect_after_ms: u64,
    /// Calibration file for this camera (recorded as metadata).
    pub calibration: Option<String>,
}

impl Default for CaptureConfig {
    fn default() -> CaptureConfig {
        CaptureConfig {
            name: "cam0".into(),
            format: None,
            width: None,
            height: None,
            fps: None,
            buffers: 4,
            controls: BTreeMap::new(),
            disconnect_after_ms: 2000,
            calibration: None,
        }
    }
}

impl CaptureConfig {
    /// Check every field against its documented range, before any device is touched;
    /// `device` names the camera in the error.
    pub fn validate(&self, device: &str) -> Result<(), SourceError> {
        let bad = |field: &'static str, value: String, expected: String| SourceError::Config {
            device: device.to_string(),
            field,
            value,
            expected,
        };
        if !(MIN_BUFFERS..=MAX_BUFFERS).contains(&self.buffers) {
            return Err(bad(
                "buffers",
                self.buffers.to_string(),
                format!("{MIN_BUFFERS}..={MAX_BUFFERS}"),
            ));
        }
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if let Some(v) = v.filter(|v| !(1..=MAX_SIDE).contains(v)) {
                return Err(bad(field, v.to_string(), format!("1..={MAX_SIDE} pixels")));
            }
        }
        if self.fps == Some(0) {
            return Err(bad("fps", "0".into(), "at least 1 frame per second".into()));
        }
        if self.disconnect_after_ms == 0 {
            return Err(bad(
                "disconnect_after_ms",
                "0".into(),
                "at least 1 ms (2000 is the default)".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field_and_its_range() {
        assert!(CaptureConfig::default().validate("/dev/video0").is_ok());
        let cases: [(CaptureConfig, &str); 6] = [
            (
                CaptureConfig {
                    buffers: 1,
                    ..CaptureConfig::default()
                },
                "buffers = 1: expected 2..=32",
            ),
            (
                CaptureConfig {
                    buffers: 33,
                    ..CaptureConfig::default()
                },
                "buffers = 33: expected 2..=32",
            ),
            (
                CaptureConfig {
                    width: Some(0),
                    ..CaptureConfig::default()
                },
                "width = 0",
            ),
            (
                CaptureConfig {
                    height: Some(100_000),
                    ..CaptureConfig::default()
                },
                "height = 100000",
            ),
            (
                CaptureConfig {
                    fps: Some(0),
                    ..CaptureConfig::default()
                },
                "fps = 0",
            ),
            (
                CaptureConfig {
                    disconnect_after_ms: 0,
                    ..CaptureConfig::default()
                },
                "disconnect_after_ms = 0",
            ),
        ];
        for (cfg, want) in cases {
            let e = cfg.validate("/dev/video0").unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
            assert!(e.starts_with("/dev/video0: "), "{e}");
        }
    }

    #[test]
    fn ron_without_v4l2_in_the_type_path() {
        let c: CaptureConfig = ron::from_str("(buffers: 8, fps: Some(30))").unwrap();
        assert_eq!((c.buffers, c.fps), (8, Some(30)));
        assert!(ron::from_str::<CaptureConfig>("(bufers: 8)").is_err());
    }
}
