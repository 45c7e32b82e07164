//! V4L2 capture: open a device by path or index, negotiate format, size and frame rate
//! (with none configured: the largest size at ≥ [`DEFAULT_MIN_FPS`], see [`negotiate`]),
//! apply controls by name with the driver's ranges checked, and stream through mmap
//! buffers with a dequeue timeout.
//!
//! The device-facing calls sit behind the small [`Device`] trait; negotiation
//! ([`negotiate`]) and controls ([`apply_controls`]) are written against it and unit-tested
//! against a fake device, since no test machine has a camera. The real implementation
//! (feature `v4l2`, crate `v4l`) is in [`device`](self); `tests/v4l2_vivid.rs` runs it
//! against the kernel's `vivid` driver in a VM.
//!
//! Guarantees (what the pipeline relies on):
//! - `next_frame` never waits longer than its timeout (`poll` on the fd);
//! - ENODEV, or no frame for [`CaptureConfig::disconnect_after_ms`], is
//!   [`SourceError::Disconnected`];
//! - a buffer the driver flags `V4L2_BUF_FLAG_ERROR` is counted as corrupt and skipped;
//! - gaps in the driver's sequence numbers are counted as dropped frames;
//! - the `v4l` crate's stream panics in `Drop` if `VIDIOC_STREAMOFF` fails with anything
//!   but ENODEV; fovea stops the stream itself first and never lets that panic out.

#[cfg(feature = "v4l2")]
mod device;
#[cfg(feature = "v4l2")]
pub use device::{list_devices, V4l2Source};

pub use super::CaptureConfig;
use super::{FrameInterval, FrameSource, SourceError, SourceStats, StreamInfo};
use crate::frame::{
    monotonic_now_ns, unix_now_ns, FourCc, Frame, FrameFormat, FramePool, PixelFormat,
    SequenceTracker,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A device by path (`/dev/video0`) or index (`0` → `/dev/video0`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeviceRef {
    /// `/dev/videoN`.
    Index(u32),
    /// Any path (a udev symlink such as `/dev/v4l/by-id/…` is best: stable across replug).
    Path(PathBuf),
}

impl DeviceRef {
    /// The device node's path.
    pub fn path(&self) -> PathBuf {
        match self {
            DeviceRef::Index(i) => PathBuf::from(format!("/dev/video{i}")),
            DeviceRef::Path(p) => p.clone(),
        }
    }
}

impl fmt::Display for DeviceRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceRef::Index(i) => write!(f, "{i}"),
            DeviceRef::Path(p) => write!(f, "{}", p.display()),
        }
    }
}

/// A frame size a driver offers for a format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SizeRange {
    /// Exactly this size.
    Discrete {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// Any size in the range on the step grid.
    Stepwise {
        /// Min width.
        min_width: u32,
        /// Max width.
        max_width: u32,
        /// Width step.
        step_width: u32,
        /// Min height.
        min_height: u32,
        /// Max height.
        max_height: u32,
        /// Height step.
        step_height: u32,
    },
}

impl SizeRange {
    fn largest(&self) -> (u32, u32) {
        match *self {
            SizeRange::Discrete { width, height } => (width, height),
            SizeRange::Stepwise {
                max_width,
                max_height,
                ..
            } => (max_width, max_height),
        }
    }
}

impl fmt::Display for SizeRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SizeRange::Discrete { width, height } => write!(f, "{width}x{height}"),
            SizeRange::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => write!(
                f,
                "{min_width}-{max_width}/{step_width} x {min_height}-{max_height}/{step_height}"
            ),
        }
    }
}

/// Frame intervals a driver offers for a format and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum IntervalRange {
    /// Exactly this interval.
    Discrete(FrameInterval),
    /// Anything from `min` to `max`.
    Stepwise {
        /// Shortest interval (fastest rate).
        min: FrameInterval,
        /// Longest interval.
        max: FrameInterval,
    },
}

impl fmt::Display for IntervalRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IntervalRange::Discrete(i) => write!(f, "{:.3} fps", i.fps()),
            IntervalRange::Stepwise { min, max } => {
                write!(f, "{:.3}-{:.3} fps", max.fps(), min.fps())
            }
        }
    }
}

/// A pixel format a driver offers.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FormatDesc {
    /// Its code.
    pub fourcc: FourCc,
    /// The driver's description.
    pub description: String,
}

/// Kinds of control fovea sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ControlKind {
    /// Integer in a range.
    Integer,
    /// 0 or 1.
    Boolean,
    /// One of the menu items' indices.
    Menu,
    /// Something fovea does not set (buttons, strings, compound).
    Other,
}

/// A control as the driver describes it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ControlDesc {
    /// V4L2 control id.
    pub id: u32,
    /// The driver's name ("Exposure Time, Absolute").
    pub name: String,
    /// Kind.
    pub kind: ControlKind,
    /// Minimum.
    pub minimum: i64,
    /// Maximum.
    pub maximum: i64,
    /// Step (≥ 1).
    pub step: u64,
    /// Default.
    pub default: i64,
    /// Menu items (index, label).
    pub menu: Vec<(i64, String)>,
    /// Read-only (`V4L2_CTRL_FLAG_READ_ONLY`).
    pub read_only: bool,
    /// Inactive now (`V4L2_CTRL_FLAG_INACTIVE`, e.g. exposure while auto-exposure is on).
    pub inactive: bool,
}

impl ControlDesc {
    /// v4l2-ctl's spelling of the name: lower case, non-alphanumerics → `_`
    /// ("Exposure Time, Absolute" → `exposure_time_absolute`).
    pub fn key(&self) -> String {
        control_key(&self.name)
    }
}

/// v4l2-ctl's spelling of a control name.
pub fn control_key(name: &str) -> String {
    let mut out = String::new();
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('_') && !out.is_empty() {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_string()
}

/// Friendly names and the driver keys they stand for, most common first (UVC names in
/// kernels before and after 5.x's renames).
const ALIASES: &[(&str, &[&str])] = &[
    (
        "exposure",
        &["exposure_time_absolute", "exposure_absolute", "exposure"],
    ),
    ("auto_exposure", &["auto_exposure", "exposure_auto"]),
    ("gain", &["gain", "analogue_gain"]),
    (
        "white_balance",
        &["white_balance_temperature", "white_balance"],
    ),
    (
        "auto_white_balance",
        &[
            "white_balance_automatic",
            "white_balance_temperature_auto",
            "auto_white_balance",
        ],
    ),
];

/// Identity and capabilities of a device.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct DeviceCaps {
    /// Driver (`uvcvideo`, `vivid`).
    pub driver: String,
    /// Card (camera name).
    pub card: String,
    /// Bus.
    pub bus: String,
    /// Supports video capture.
    pub capture: bool,
    /// Supports streaming I/O (mmap).
    pub streaming: bool,
}

/// What fovea needs from a V4L2 device, so negotiation and controls can be tested without
/// one. The real implementation wraps the `v4l` crate.
pub trait Device {
    /// Device path, for messages.
    fn path(&self) -> String;
    /// VIDIOC_QUERYCAP.
    fn caps(&self) -> std::io::Result<DeviceCaps>;
    /// VIDIOC_ENUM_FMT.
    fn formats(&self) -> std::io::Result<Vec<FormatDesc>>;
    /// VIDIOC_ENUM_FRAMESIZES.
    fn sizes(&self, fourcc: FourCc) -> std::io::Result<Vec<SizeRange>>;
    /// VIDIOC_ENUM_FRAMEINTERVALS.
    fn intervals(
        &self,
        fourcc: FourCc,
        width: u32,
        height: u32,
    ) -> std::io::Result<Vec<IntervalRange>>;
    /// VIDIOC_S_FMT: the driver adjusts the request and returns what it chose.
    fn set_format(&mut self, want: FrameFormat) -> std::io::Result<FrameFormat>;
    /// VIDIOC_G_FMT.
    fn format(&self) -> std::io::Result<FrameFormat>;
    /// VIDIOC_S_PARM: returns the interval the driver chose.
    fn set_interval(&mut self, want: FrameInterval) -> std::io::Result<FrameInterval>;
    /// VIDIOC_G_PARM (`None` if the driver does not report one).
    fn interval(&self) -> std::io::Result<Option<FrameInterval>>;
    /// VIDIOC_QUERY_EXT_CTRL over all controls.
    fn controls(&self) -> std::io::Result<Vec<ControlDesc>>;
    /// VIDIOC_G_CTRL.
    fn control(&self, id: u32) -> std::io::Result<i64>;
    /// VIDIOC_S_CTRL.
    fn set_control(&mut self, id: u32, value: i64) -> std::io::Result<()>;
}

/// What negotiation settled on.
#[derive(Debug, Clone, PartialEq)]
pub struct Negotiated {
    /// The format the driver chose.
    pub format: FrameFormat,
    /// The frame interval it chose, if it reports one.
    pub interval: Option<FrameInterval>,
    /// Every way the result differs from the request (each also logged as a warning).
    pub adjustments: Vec<String>,
    /// With no size configured: what fovea chose and why (also logged).
    pub chosen: Option<String>,
}

fn io_err(device: &str, op: &str) -> impl FnOnce(std::io::Error) -> SourceError {
    let (device, op) = (device.to_string(), op.to_string());
    move |source| {
        if source.raw_os_error() == Some(libc::ENODEV) {
            SourceError::Disconnected {
                device,
                reason: format!("{op}: {source}"),
            }
        } else {
            SourceError::Io { device, op, source }
        }
    }
}

/// Choose and set format, size and frame rate; report what the driver actually chose and
/// warn (via `tracing`) wherever it differs from the request.
pub fn negotiate(dev: &mut dyn Device, cfg: &CaptureConfig) -> Result<Negotiated, SourceError> {
    let path = dev.path();
    let caps = dev.caps().map_err(io_err(&path, "VIDIOC_QUERYCAP"))?;
    if !caps.capture || !caps.streaming {
        return Err(SourceError::Negotiation {
            device: path,
            reason: format!(
                "'{}' ({}) is not a streaming capture device",
                caps.card, caps.driver
            ),
        });
    }
    let offered = dev.formats().map_err(io_err(&path, "VIDIOC_ENUM_FMT"))?;
    let list = || {
        offered
            .iter()
            .map(|f| f.fourcc.to_string().trim_end().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let fourcc = match cfg.format {
        Some(want) => {
            if !offered.iter().any(|f| f.fourcc == want) {
                return Err(SourceError::Negotiation {
                    device: path,
                    reason: format!(
                        "format {} not offered (the driver offers: {}); set `format` to one of \
                         those",
                        want.to_string().trim_end(),
                        list()
                    ),
                });
            }
            want
        }
        None => PixelFormat::ALL
            .iter()
            .map(|p| p.fourcc())
            .find(|c| offered.iter().any(|f| f.fourcc == *c))
            .ok_or_else(|| SourceError::Negotiation {
                device: path.clone(),
                reason: format!(
                    "no format fovea decodes is offered (the driver offers: {})",
                    list()
                ),
            })?,
    };
    let (width, height, default_mode) = match (cfg.width, cfg.height) {
        (Some(w), Some(h)) => (w, h, None),
        (w, h) => {
            let sizes = dev
                .sizes(fourcc)
                .map_err(io_err(&path, "VIDIOC_ENUM_FRAMESIZES"))?;
            let mode = default_mode(dev, fourcc, &sizes, w, h, cfg.fps);
            (mode.width, mode.height, Some(mode))
        }
    };
    let want = FrameFormat::packed(fourcc, width, height);
    let got = dev
        .set_format(want)
        .map_err(io_err(&path, "VIDIOC_S_FMT"))?;
    let mut adjustments = Vec::new();
    if got.fourcc != want.fourcc {
        adjustments.push(format!(
            "asked for format {}, driver chose {}",
            want.fourcc.to_string().trim_end(),
            got.fourcc.to_string().trim_end()
        ));
    }
    if (got.width, got.height) != (want.width, want.height) {
        adjustments.push(format!(
            "asked for {}x{}, driver chose {}x{}",
            want.width, want.height, got.width, got.height
        ));
    }
    let Some(pixel) = got.fourcc.pixel_format() else {
        return Err(SourceError::Negotiation {
            device: path,
            reason: format!(
                "driver chose format {} which fovea cannot decode",
                got.fourcc
            ),
        });
    };
    if let Some(min) = pixel.min_stride(got.width) {
        if got.stride < min {
            return Err(SourceError::Negotiation {
                device: path,
                reason: format!(
                    "driver reports stride {} for {}x{} {} (at least {min} needed)",
                    got.stride, got.width, got.height, got.fourcc
                ),
            });
        }
    }
    let interval = match cfg.fps {
        Some(fps) if fps > 0 => {
            let want_i = FrameInterval::from_fps(fps);
            let got_i = dev
                .set_interval(want_i)
                .map_err(io_err(&path, "VIDIOC_S_PARM"))?;
            if (got_i.fps() - f64::from(fps)).abs() > 0.01 * f64::from(fps) {
                adjustments.push(format!(
                    "asked for {fps} fps, driver chose {:.3} fps",
                    got_i.fps()
                ));
            }
            Some(got_i)
        }
        _ => match default_mode.as_ref().and_then(|m| m.interval) {
            Some(want_i) => {
                let got_i = dev
                    .set_interval(want_i)
                    .map_err(io_err(&path, "VIDIOC_S_PARM"))?;
                if (got_i.fps() - want_i.fps()).abs() > 0.01 * want_i.fps() {
                    adjustments.push(format!(
                        "asked for {:.3} fps, driver chose {:.3} fps",
                        want_i.fps(),
                        got_i.fps()
                    ));
                }
                Some(got_i)
            }
            None => dev.interval().map_err(io_err(&path, "VIDIOC_G_PARM"))?,
        },
    };
    let chosen = default_mode.map(|m| m.reason);
    if let Some(c) = &chosen {
        // Said at the level the CLI shows: a camera's default is a choice worth knowing.
        tracing::warn!("{path}: {c}");
    }
    for a in &adjustments {
        tracing::warn!("{path}: {a}");
    }
    Ok(Negotiated {
        format: got,
        interval,
        adjustments,
        chosen,
    })
}

/// Frame rate fovea wants from a camera when none is configured: the default size is the
/// largest that streams at least this fast.
pub const DEFAULT_MIN_FPS: u32 = 25;

/// Sizes worth trying inside a stepwise range (besides its largest and smallest).
const COMMON_SIZES: [(u32, u32); 12] = [
    (3840, 2160),
    (2592, 1944),
    (2048, 1536),
    (1920, 1080),
    (1600, 1200),
    (1280, 960),
    (1280, 720),
    (1024, 768),
    (800, 600),
    (640, 480),
    (640, 360),
    (320, 240),
];

/// The size (and rate) chosen when the config gives none, and why.
#[derive(Debug, Clone, PartialEq)]
struct DefaultMode {
    width: u32,
    height: u32,
    /// The rate to ask for (the fastest the size offers); `None` if the driver lists none.
    interval: Option<FrameInterval>,
    reason: String,
}

/// Candidate sizes of a driver's size list: every discrete size; a stepwise range's
/// largest and smallest sizes and the common sizes on its grid.
fn candidate_sizes(sizes: &[SizeRange]) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for s in sizes {
        match *s {
            SizeRange::Discrete { width, height } => out.push((width, height)),
            SizeRange::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => {
                out.push((max_width, max_height));
                out.push((min_width, min_height));
                let on_grid = |v: u32, min: u32, max: u32, step: u32| {
                    v >= min && v <= max && (v - min).is_multiple_of(step.max(1))
                };
                out.extend(COMMON_SIZES.iter().copied().filter(|&(w, h)| {
                    on_grid(w, min_width, max_width, step_width)
                        && on_grid(h, min_height, max_height, step_height)
                }));
            }
        }
    }
    out.retain(|&(w, h)| w > 0 && h > 0);
    out.sort_unstable();
    out.dedup();
    out
}

/// The fastest rate a driver lists, as an interval.
fn fastest(intervals: &[IntervalRange]) -> Option<FrameInterval> {
    intervals
        .iter()
        .map(|i| match *i {
            IntervalRange::Discrete(i) => i,
            IntervalRange::Stepwise { min, .. } => min,
        })
        .filter(|i| i.fps() > 0.0 && i.fps().is_finite())
        .max_by(|a, b| a.fps().total_cmp(&b.fps()))
}

/// Choose the size to ask for when the config gives no (or half a) size: the largest size
/// that streams at ≥ `fps` (the configured rate, else [`DEFAULT_MIN_FPS`]) in `fourcc`,
/// else the fastest size (the largest of the fastest); a configured width or height
/// restricts the candidates to sizes that have it. Without rate information, the largest
/// size at the driver's current rate (what V4L2 applications did before asking).
fn default_mode(
    dev: &dyn Device,
    fourcc: FourCc,
    sizes: &[SizeRange],
    want_width: Option<u32>,
    want_height: Option<u32>,
    fps: Option<u32>,
) -> DefaultMode {
    let fmt = fourcc.to_string().trim_end().to_string();
    let min_fps = f64::from(fps.unwrap_or(DEFAULT_MIN_FPS));
    let mut candidates = candidate_sizes(sizes);
    candidates
        .retain(|&(w, h)| want_width.is_none_or(|x| x == w) && want_height.is_none_or(|x| x == h));
    let area = |(w, h): (u32, u32)| u64::from(w) * u64::from(h);
    let rated: Vec<((u32, u32), FrameInterval)> = candidates
        .iter()
        .filter_map(|&(w, h)| {
            let i = dev.intervals(fourcc, w, h).ok()?;
            Some(((w, h), fastest(&i)?))
        })
        .collect();
    // 0.1 % slack: 1001-based rates (29.97) and rounding in the driver's fraction.
    let fast_enough = |i: &FrameInterval| i.fps() >= min_fps * 0.999;
    let largest_fast = rated
        .iter()
        .filter(|(_, i)| fast_enough(i))
        .max_by_key(|(s, _)| (area(*s), s.0));
    let largest = rated.iter().max_by_key(|(s, _)| (area(*s), s.0));
    if let (Some(&((w, h), i)), Some(&(big, big_i))) = (largest_fast, largest) {
        let why = if big == (w, h) {
            format!("the largest {fmt} size, at {:.3} fps", i.fps())
        } else {
            format!(
                "the largest {fmt} size that streams at ≥ {min_fps} fps ({}x{} runs at most \
                 {:.3} fps)",
                big.0,
                big.1,
                big_i.fps()
            )
        };
        return DefaultMode {
            width: w,
            height: h,
            interval: Some(i),
            reason: format!(
                "no size configured: chose {w}x{h} {fmt} at {:.3} fps, {why}; set width, \
                 height and fps to choose another",
                i.fps()
            ),
        };
    }
    if let Some(&((w, h), i)) = rated.iter().max_by(|a, b| {
        a.1.fps()
            .total_cmp(&b.1.fps())
            .then(area(a.0).cmp(&area(b.0)))
    }) {
        return DefaultMode {
            width: w,
            height: h,
            interval: Some(i),
            reason: format!(
                "no size configured: chose {w}x{h} {fmt} at {:.3} fps, the fastest size \
                 (no {fmt} size streams at ≥ {min_fps} fps); set width, height and fps to \
                 choose another",
                i.fps()
            ),
        };
    }
    let (lw, lh) = candidates
        .iter()
        .copied()
        .max_by_key(|s| (area(*s), s.0))
        .or_else(|| {
            sizes
                .iter()
                .map(SizeRange::largest)
                .max_by_key(|s| area(*s))
        })
        .unwrap_or((640, 480));
    let (w, h) = (want_width.unwrap_or(lw), want_height.unwrap_or(lh));
    DefaultMode {
        width: w,
        height: h,
        interval: None,
        reason: format!(
            "no size configured: chose {w}x{h} {fmt}, the largest size, at the driver's \
             current rate (it lists no frame rates); set width, height and fps to choose \
             another"
        ),
    }
}

/// A control as applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AppliedControl {
    /// Name as configured.
    pub name: String,
    /// The driver's control.
    pub driver_name: String,
    /// Value asked for.
    pub requested: i64,
    /// Value read back.
    pub actual: i64,
}

/// Find the driver control a configured name means.
pub fn find_control<'a>(controls: &'a [ControlDesc], name: &str) -> Option<&'a ControlDesc> {
    let key = control_key(name);
    let by_key = |k: &str| controls.iter().find(|c| c.key() == k);
    if let Some((_, keys)) = ALIASES.iter().find(|(alias, _)| *alias == key) {
        if let Some(c) = keys.iter().find_map(|k| by_key(k)) {
            return Some(c);
        }
    }
    by_key(&key)
}

/// Set the configured controls, checking each against the driver's description first:
/// unknown name, read-only, out of range, off the step grid or not a menu item is an error
/// that names the control and its valid range. Automatic modes (`auto_*`) are set first so
/// a manual value set after them is not refused as inactive.
pub fn apply_controls(
    dev: &mut dyn Device,
    wanted: &BTreeMap<String, i64>,
) -> Result<Vec<AppliedControl>, SourceError> {
    if wanted.is_empty() {
        return Ok(Vec::new());
    }
    let path = dev.path();
    let controls = dev
        .controls()
        .map_err(io_err(&path, "VIDIOC_QUERY_EXT_CTRL"))?;
    let err = |name: &str, reason: String| SourceError::Control {
        device: path.clone(),
        control: name.to_string(),
        reason,
    };
    let mut order: Vec<(&String, &i64)> = wanted.iter().collect();
    order.sort_by_key(|(n, _)| !control_key(n).contains("auto"));
    let mut applied = Vec::new();
    for (name, &value) in order {
        let Some(c) = find_control(&controls, name) else {
            let known: Vec<String> = controls.iter().map(ControlDesc::key).collect();
            return Err(err(
                name,
                format!("no such control (this device has: {})", known.join(", ")),
            ));
        };
        if c.read_only {
            return Err(err(name, format!("'{}' is read-only", c.name)));
        }
        match c.kind {
            ControlKind::Other => {
                return Err(err(
                    name,
                    format!("'{}' is not an integer, boolean or menu control", c.name),
                ))
            }
            ControlKind::Menu => {
                if !c.menu.iter().any(|(i, _)| *i == value) {
                    let items: Vec<String> =
                        c.menu.iter().map(|(i, l)| format!("{i} = {l}")).collect();
                    return Err(err(
                        name,
                        format!(
                            "{value} is not a menu item of '{}' ({})",
                            c.name,
                            items.join(", ")
                        ),
                    ));
                }
            }
            ControlKind::Integer | ControlKind::Boolean => {
                let step = c.step.max(1) as i128;
                let off = i128::from(value) - i128::from(c.minimum);
                if value < c.minimum || value > c.maximum || off % step != 0 {
                    return Err(err(
                        name,
                        format!(
                            "{value} is outside '{}' range {}..={} step {}",
                            c.name, c.minimum, c.maximum, step
                        ),
                    ));
                }
            }
        }
        // An inactive control may still be re-activated by an auto control set earlier in
        // this loop; the driver has the last word.
        dev.set_control(c.id, value).map_err(|e| {
            if e.raw_os_error() == Some(libc::ENODEV) {
                SourceError::Disconnected {
                    device: path.clone(),
                    reason: format!("VIDIOC_S_CTRL: {e}"),
                }
            } else {
                err(
                    name,
                    format!("driver refused {value} for '{}': {e}", c.name),
                )
            }
        })?;
        let actual = dev.control(c.id).map_err(io_err(&path, "VIDIOC_G_CTRL"))?;
        if actual != value {
            tracing::warn!(
                "{path}: control '{name}' ('{}'): set {value}, driver reports {actual}",
                c.name
            );
        }
        applied.push(AppliedControl {
            name: name.clone(),
            driver_name: c.name.clone(),
            requested: value,
            actual,
        });
    }
    Ok(applied)
}

/// Everything `fovea devices` shows about one device.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceListing {
    /// Device node.
    pub path: String,
    /// Identity.
    pub caps: DeviceCaps,
    /// Formats, each with its sizes and, per size, its frame intervals.
    pub formats: Vec<FormatListing>,
    /// Controls.
    pub controls: Vec<ControlDesc>,
}

/// One format of a [`DeviceListing`].
#[derive(Debug, Clone, Serialize)]
pub struct FormatListing {
    /// The format.
    pub format: FormatDesc,
    /// Sizes and their frame rates.
    pub sizes: Vec<(SizeRange, Vec<IntervalRange>)>,
}

/// Describe a device (for `fovea devices`). Enumeration failures of one part leave that
/// part empty rather than failing the listing.
pub fn describe(dev: &dyn Device) -> Result<DeviceListing, SourceError> {
    let path = dev.path();
    let caps = dev.caps().map_err(io_err(&path, "VIDIOC_QUERYCAP"))?;
    let mut formats = Vec::new();
    for f in dev.formats().unwrap_or_default() {
        let mut sizes = Vec::new();
        for s in dev.sizes(f.fourcc).unwrap_or_default() {
            let (w, h) = s.largest();
            sizes.push((s, dev.intervals(f.fourcc, w, h).unwrap_or_default()));
        }
        formats.push(FormatListing { format: f, sizes });
    }
    Ok(DeviceListing {
        path,
        caps,
        formats,
        controls: dev.controls().unwrap_or_default(),
    })
}

/// A buffer the driver has filled, as dequeued.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dequeued {
    /// Buffer index (to queue it again).
    pub index: usize,
    /// Bytes of frame data in it.
    pub bytesused: usize,
    /// The driver flagged it `V4L2_BUF_FLAG_ERROR` (corrupt frame).
    pub error: bool,
    /// Driver sequence number.
    pub sequence: u32,
    /// Driver timestamp, ns, when the driver stamps with `CLOCK_MONOTONIC`
    /// (`V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`: UVC and most drivers); `None` otherwise.
    pub timestamp_ns: Option<u64>,
}

/// The streaming buffer queue (mmap buffers of a real device; a fake in tests).
pub trait BufferQueue {
    /// Wait at most `timeout` for a filled buffer (`ErrorKind::TimedOut` if none).
    fn dequeue(&mut self, timeout: Duration) -> std::io::Result<Dequeued>;
    /// The bytes of a dequeued buffer.
    fn bytes(&self, d: &Dequeued) -> &[u8];
    /// Give buffer `index` back to the driver.
    fn queue(&mut self, index: usize) -> std::io::Result<()>;
}

/// What a capture keeps between frames.
#[derive(Debug, Clone)]
pub struct CaptureState {
    /// Counters.
    pub stats: SourceStats,
    /// Sequence extension and gap counting.
    pub seq: SequenceTracker,
    /// When the last buffer (good or corrupt) arrived, or streaming started.
    pub last_frame: Instant,
    /// Warned already that the driver's timestamps are not monotonic.
    pub warned_clock: bool,
}

impl CaptureState {
    /// Fresh state; the silence clock starts now.
    pub fn new() -> CaptureState {
        CaptureState {
            stats: SourceStats::default(),
            seq: SequenceTracker::new(),
            last_frame: Instant::now(),
            warned_clock: false,
        }
    }
}

impl Default for CaptureState {
    fn default() -> CaptureState {
        CaptureState::new()
    }
}

/// One `next_frame` of a V4L2 capture: dequeue within `timeout`, copy into a pooled buffer,
/// give the buffer straight back, stamp, count. Corrupt buffers are counted and skipped
/// (within the same timeout); sequence gaps are counted as drops; ENODEV, or no buffer at
/// all for `disconnect_after`, is [`SourceError::Disconnected`]; other timeouts are
/// [`SourceError::Timeout`]. Never waits past `timeout`.
pub fn capture_next(
    q: &mut dyn BufferQueue,
    state: &mut CaptureState,
    info: &StreamInfo,
    pool: &FramePool,
    timeout: Duration,
    disconnect_after: Duration,
) -> Result<Frame, SourceError> {
    let device = &info.device;
    let deadline = Instant::now() + timeout;
    loop {
        let remaining = deadline.saturating_duration_since(Instant::now());
        match q.dequeue(remaining) {
            Ok(d) => {
                state.last_frame = Instant::now();
                // Frame::timestamp_ns is CLOCK_MONOTONIC whatever the driver does: stamp
                // at dequeue if the driver's clock is another one.
                let timestamp_ns = d.timestamp_ns.unwrap_or_else(|| {
                    if !state.warned_clock {
                        state.warned_clock = true;
                        tracing::warn!(
                            "{device}: driver timestamps are not CLOCK_MONOTONIC; \
                             stamping frames at dequeue instead"
                        );
                    }
                    monotonic_now_ns()
                });
                let frame = (!d.error).then(|| Frame {
                    sequence: 0,
                    timestamp_ns,
                    arrival_unix_ns: unix_now_ns(),
                    format: info.format,
                    data: pool.copy_from(q.bytes(&d)),
                });
                let (sequence, _) = state.seq.observe(d.sequence);
                state.stats.dropped = state.seq.dropped();
                q.queue(d.index).map_err(io_err(device, "VIDIOC_QBUF"))?;
                match frame {
                    Some(mut f) => {
                        f.sequence = sequence;
                        state.stats.frames += 1;
                        return Ok(f);
                    }
                    None => {
                        state.stats.corrupt += 1;
                        if Instant::now() >= deadline {
                            state.stats.timeouts += 1;
                            return Err(SourceError::Timeout {
                                source_name: device.clone(),
                                waited: timeout,
                            });
                        }
                    }
                }
            }
            Err(e)
                if matches!(e.raw_os_error(), Some(libc::EINTR) | Some(libc::EAGAIN))
                    && Instant::now() < deadline => {}
            Err(e)
                if e.kind() == std::io::ErrorKind::TimedOut
                    || matches!(e.raw_os_error(), Some(libc::EINTR) | Some(libc::EAGAIN)) =>
            {
                state.stats.timeouts += 1;
                let silent = state.last_frame.elapsed();
                if silent >= disconnect_after {
                    return Err(SourceError::Disconnected {
                        device: device.clone(),
                        reason: format!("no frame for {} ms", silent.as_millis()),
                    });
                }
                return Err(SourceError::Timeout {
                    source_name: device.clone(),
                    waited: timeout,
                });
            }
            Err(e) => return Err(io_err(device, "VIDIOC_DQBUF")(e)),
        }
    }
}

/// A device that can stream: what [`Capture`] needs beyond the queries of [`Device`].
/// The real device maps its buffers; the tests' fake records the calls.
pub trait StreamingDevice: Device {
    /// The buffer queue of a running stream. Dropping it stops the stream and releases
    /// its buffers (`VIDIOC_STREAMOFF`, unmap, `VIDIOC_REQBUFS` 0) on the device's file
    /// descriptor, so it must be dropped while the device is still open.
    type Queue: BufferQueue;
    /// Request `buffers` buffers, queue them all and start streaming.
    fn start_streaming(&mut self, buffers: u32) -> std::io::Result<Self::Queue>;
}

/// A capture over any [`StreamingDevice`] as a [`FrameSource`]: open and negotiate, stream,
/// dequeue. [`V4l2Source`] is this over the real device.
///
/// The stream runs on the device's file descriptor, so it is stopped before the device is
/// closed: [`Drop`] stops it first, whatever the field order (which puts the stream first
/// too), so a source dropped while streaming, without [`FrameSource::stop`], never sends
/// `VIDIOC_STREAMOFF` / `VIDIOC_REQBUFS` to a closed descriptor, or to another file that
/// reused its number.
pub struct Capture<D: StreamingDevice> {
    stream: Option<D::Queue>,
    device: D,
    info: StreamInfo,
    cfg: CaptureConfig,
    state: CaptureState,
}

impl<D: StreamingDevice> Drop for Capture<D> {
    fn drop(&mut self) {
        // Stop the stream while `device` (its file descriptor) is still open.
        self.stream = None;
    }
}

impl<D: StreamingDevice> fmt::Debug for Capture<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Capture")
            .field("device", &self.info.device)
            .field("streaming", &self.stream.is_some())
            .field("stream", &self.info)
            .finish()
    }
}

impl<D: StreamingDevice> Capture<D> {
    /// Check the config, negotiate and apply controls on an open device. Streaming starts
    /// on [`FrameSource::start`] or the first `next_frame`.
    pub fn new(mut device: D, cfg: &CaptureConfig) -> Result<Capture<D>, SourceError> {
        let path = device.path();
        cfg.validate(&path)?;
        let caps = device.caps().map_err(io_err(&path, "VIDIOC_QUERYCAP"))?;
        let n = negotiate(&mut device, cfg)?;
        apply_controls(&mut device, &cfg.controls)?;
        let info = StreamInfo {
            name: cfg.name.clone(),
            format: n.format,
            interval: n.interval,
            device: path,
            driver: caps.driver,
            card: caps.card,
            bus: caps.bus,
            calibration: cfg.calibration.clone(),
        };
        Ok(Capture {
            stream: None,
            device,
            info,
            cfg: cfg.clone(),
            state: CaptureState::new(),
        })
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }
}

impl<D> FrameSource for Capture<D>
where
    D: StreamingDevice + Send,
    D::Queue: Send,
{
    fn stream(&self) -> &StreamInfo {
        &self.info
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.stream.is_none() {
            let s = self
                .device
                .start_streaming(self.cfg.buffers)
                .map_err(io_err(&self.info.device, "start streaming"))?;
            self.stream = Some(s);
            self.state.last_frame = Instant::now();
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.stream = None;
        Ok(())
    }

    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        self.start()?;
        let Some(stream) = self.stream.as_mut() else {
            return Err(SourceError::Disconnected {
                device: self.info.device.clone(),
                reason: "stream not started".into(),
            });
        };
        let disconnect_after = Duration::from_millis(self.cfg.disconnect_after_ms);
        let result = capture_next(
            stream,
            &mut self.state,
            &self.info,
            pool,
            timeout,
            disconnect_after,
        );
        if matches!(
            result,
            Err(SourceError::Disconnected { .. } | SourceError::Io { .. })
        ) {
            // Unmap and release the buffers now; start() maps fresh ones.
            self.stream = None;
        }
        result
    }

    fn stats(&self) -> SourceStats {
        self.state.stats
    }
}

/// Open a V4L2 source (feature `v4l2`).
pub fn open(dev: &DeviceRef, cfg: &CaptureConfig) -> Result<Box<dyn FrameSource>, SourceError> {
    #[cfg(feature = "v4l2")]
    {
        Ok(Box::new(V4l2Source::open(dev, cfg)?))
    }
    #[cfg(not(feature = "v4l2"))]
    {
        let _ = cfg;
        Err(SourceError::Unsupported(format!(
            "v4l2:{dev}: this fovea was built without the `v4l2` feature"
        )))
    }
}

#[cfg(test)]
mod tests;
