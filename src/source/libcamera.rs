//! libcamera capture (feature `libcamera`, crate `libcamera` 0.3 = the lit-robotics
//! libcamera-rs, against libcamera 0.3: Debian 12 with bookworm-backports). Cameras on CSI
//! buses (Raspberry Pi camera modules, many robot heads) are reached through libcamera's
//! pipeline handlers and image processing algorithms, not plain V4L2.
//!
//! What is here without the feature (and unit-tested on any host): the camera reference of
//! a `libcamera:<id>` spec ([`CameraRef`]), the mapping between libcamera's DRM pixel
//! formats and fovea's V4L2 codes ([`drm_to_v4l2`], [`v4l2_to_drm`]), the control table a
//! camera reports ([`ControlInfo`]) and the checks a configured control passes against it
//! ([`check_controls`]), and the message for a camera that is not there
//! ([`no_camera_error`]), the worker process's protocol ([`wire`]) and the proxy that
//! talks to it ([`worker`]). The camera itself is in `device` (feature `libcamera`):
//! `LibcameraSource` and `list_cameras`.
//!
//! # Each camera in a worker process
//! `LibcameraSource::open` (what a `libcamera:<id>` source opens) runs the camera in a
//! child process and is a proxy for it ([`worker`]): libcamera 0.3 aborts the whole process
//! when a camera whose device has gone (vimc unbound; CSI and other platform pipeline
//! handlers, which never hear of a removal) is stopped, and a camera id registered twice in
//! one `CameraManager` is fatal too, so in one process an unplugged camera could never be
//! used again. The worker reports the unplug as `Disconnected` and `_exit`s without
//! stopping the camera; the pipeline's reconnect opens a fresh worker (a fresh
//! `CameraManager`), which captures once the device is back. A libcamera abort or crash
//! costs that camera's worker, never the program (its exit status is in the
//! `Disconnected` reason). The worker is the program itself, re-executed with
//! [`worker::WORKER_ARG`]:
//!
//! **A program that opens libcamera sources calls [`run_worker_if_requested`] first thing
//! in `main`** (the `fovea` binary does), or sets `FOVEA_LIBCAMERA_WORKER` to a program that
//! does (the `fovea` binary; needed when the current executable is a test harness).
//! `LibcameraSource::open_in_process` keeps the camera in the calling process (the worker
//! uses it).
//!
//! `list_cameras` (`fovea devices`) stays in process: it acquires and streams nothing, so
//! it cannot reach the abort, and a worker would only add a process start to it.
//!
//! Guarantees (the same as the V4L2 source's, [`super::v4l2`]; the dequeue loop is the
//! same code, [`super::v4l2::capture_next`]):
//! - the format reported is the one libcamera configured, with its `Valid / Adjusted /
//!   Invalid` verdict and every adjustment ([`Negotiated`]);
//! - `next_frame` never waits longer than its timeout (through a worker too: its reply is
//!   awaited with `poll(2)` against the caller's deadline, and one that comes later is
//!   taken by the next call); every call to libcamera's thread, and to the worker (open
//!   30 s, start/stop/close 10 s), is bounded too: a worker that does not answer in time
//!   is killed, reaped and the source `Disconnected`;
//! - timestamps: libcamera's `FrameMetadata::timestamp`, which is the kernel buffer's
//!   timestamp (`CLOCK_MONOTONIC` for V4L2 drivers, vimc and the CSI receivers alike): the
//!   clock [`crate::frame::Frame`] documents. One that is not within 10 s of
//!   `CLOCK_MONOTONIC` when it arrives is replaced by the arrival time (warned once);
//! - sequence numbers are the buffer's (the sensor's frame counter); gaps are drops;
//! - controls are checked by name against the camera's own ranges before streaming;
//! - a camera that stops delivering for `disconnect_after_ms`, or a request libcamera
//!   refuses with ENODEV, or a camera whose device node has gone, is
//!   [`SourceError::Disconnected`]: the pipeline drops the source and reopens it from its
//!   spec (a fresh worker, so a fresh libcamera enumeration);
//! - libcamera's completion callback only hands the finished request to a bounded channel
//!   (capacity: the number of buffers, so it never fills); copying and re-queueing happen
//!   in the caller's thread.

#[cfg(feature = "libcamera")]
mod device;
#[cfg(feature = "libcamera")]
pub use device::list_cameras;
pub mod wire;
pub mod worker;

use super::v4l2::AppliedControl;
use super::SourceError;
use crate::frame::FourCc;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// A camera by libcamera id (`platform/vimc.0 Sensor B`, `/base/soc/i2c0mux/i2c@1/imx219@10`)
/// or by index in libcamera's list (`0`). Ids are stable across reboots; indices are not.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum CameraRef {
    /// Position in libcamera's camera list.
    Index(u32),
    /// libcamera's id (as `fovea devices` and `cam -l` print it).
    Id(String),
}

impl CameraRef {
    /// Parse what follows `libcamera:` (an id may contain `:`, spaces and `/`).
    pub fn parse(s: &str) -> CameraRef {
        match s.parse::<u32>() {
            Ok(i) => CameraRef::Index(i),
            Err(_) => CameraRef::Id(s.to_string()),
        }
    }
}

impl fmt::Display for CameraRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraRef::Index(i) => write!(f, "{i}"),
            CameraRef::Id(s) => write!(f, "{s}"),
        }
    }
}

/// The device name a libcamera camera goes by in messages and [`super::StreamInfo`].
pub fn device_name(camera: &CameraRef) -> String {
    format!("libcamera:{camera}")
}

/// DRM fourcc codes (libcamera's `PixelFormat`) and the V4L2 codes fovea uses for the
/// same memory layout. DRM names the bytes of a little-endian word from the top, V4L2 in
/// memory order: DRM `RGB888` (`RG24`) is B, G, R in memory = V4L2 `BGR3`.
const DRM_V4L2: [([u8; 4], FourCc); 8] = [
    (*b"YUYV", FourCc::YUYV),
    (*b"UYVY", FourCc::UYVY),
    (*b"R8  ", FourCc::GREY),
    (*b"R16 ", FourCc::Y16),
    (*b"NV12", FourCc::NV12),
    (*b"BG24", FourCc::RGB24),
    (*b"RG24", FourCc::BGR24),
    (*b"MJPG", FourCc::MJPEG),
];

/// The V4L2 code of a libcamera (DRM) pixel format with no modifier, if fovea decodes it.
pub fn drm_to_v4l2(drm_fourcc: u32, modifier: u64) -> Option<FourCc> {
    if modifier != 0 {
        return None;
    }
    let code = drm_fourcc.to_le_bytes();
    DRM_V4L2.iter().find(|(d, _)| *d == code).map(|(_, v)| *v)
}

/// The libcamera (DRM) fourcc for a V4L2 code fovea decodes.
pub fn v4l2_to_drm(fourcc: FourCc) -> Option<u32> {
    DRM_V4L2
        .iter()
        .find(|(_, v)| *v == fourcc)
        .map(|(d, _)| u32::from_le_bytes(*d))
}

/// A DRM fourcc as text (`RG24`), for messages about formats fovea does not decode.
pub fn drm_name(drm_fourcc: u32) -> String {
    FourCc(drm_fourcc.to_le_bytes())
        .to_string()
        .trim_end()
        .to_string()
}

/// What kind of value a control takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ControlKind {
    /// `true`/`false`, configured as 1/0.
    Bool,
    /// An integer in `min..=max`.
    Integer,
    /// A float in `min..=max` (configured values are integers: `CaptureConfig::controls`
    /// holds `i64`).
    Float,
    /// Arrays, rectangles, strings: not settable from the config.
    Other,
}

/// A control as a camera describes it (libcamera's `ControlInfoMap`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControlInfo {
    /// libcamera's numeric control id.
    pub id: u32,
    /// libcamera's name (`ExposureTime`, `Brightness`).
    pub name: String,
    /// Kind.
    pub kind: ControlKind,
    /// Minimum (the first element, for arrays).
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Default.
    pub default: f64,
    /// An array control (`FrameDurationLimits`).
    pub array: bool,
}

impl ControlInfo {
    /// The name in fovea's config spelling: `ExposureTime` → `exposure_time`.
    pub fn key(&self) -> String {
        control_key(&self.name)
    }
}

/// snake_case of a libcamera (CamelCase) or v4l2-ctl-style name: `AeEnable` → `ae_enable`,
/// `exposure-time` → `exposure_time`.
pub fn control_key(name: &str) -> String {
    let mut out = String::new();
    let mut prev_lower = false;
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            if c.is_ascii_uppercase() && prev_lower && !out.ends_with('_') {
                out.push('_');
            }
            prev_lower = c.is_ascii_lowercase() || c.is_ascii_digit();
            out.push(c.to_ascii_lowercase());
        } else {
            prev_lower = false;
            if !out.is_empty() && !out.ends_with('_') {
                out.push('_');
            }
        }
    }
    out.trim_end_matches('_').to_string()
}

/// The friendly names of [`super::CaptureConfig::controls`] (the V4L2 source's) and the
/// libcamera controls they mean.
const ALIASES: &[(&str, &str)] = &[
    ("exposure", "exposure_time"),
    ("auto_exposure", "ae_enable"),
    ("gain", "analogue_gain"),
    ("white_balance", "colour_temperature"),
    ("auto_white_balance", "awb_enable"),
];

/// libcamera's frame-rate control (min and max frame duration, µs); `fps` sets it.
pub const FRAME_DURATION_LIMITS: &str = "FrameDurationLimits";

/// The camera control a configured name means (alias, libcamera name or its snake_case).
pub fn find_control<'a>(controls: &'a [ControlInfo], name: &str) -> Option<&'a ControlInfo> {
    let key = control_key(name);
    let key = ALIASES
        .iter()
        .find(|(alias, _)| *alias == key)
        .map_or(key.as_str(), |(_, real)| real)
        .to_string();
    controls.iter().find(|c| c.key() == key)
}

/// Check every configured control against the camera's description: an unknown name, a
/// control that is not a scalar, a bool other than 0/1, or a value outside `min..=max` is
/// an error naming the control and its range. Returns the controls to set, as
/// (libcamera id, value) with what the config asked for.
pub fn check_controls(
    device: &str,
    controls: &[ControlInfo],
    wanted: &BTreeMap<String, i64>,
) -> Result<Vec<(u32, f64, AppliedControl)>, SourceError> {
    let err = |name: &str, reason: String| SourceError::Control {
        device: device.to_string(),
        control: name.to_string(),
        reason,
    };
    let mut out = Vec::new();
    for (name, &value) in wanted {
        let Some(c) = find_control(controls, name) else {
            let mut known: Vec<String> = controls
                .iter()
                .filter(|c| c.kind != ControlKind::Other && !c.array)
                .map(ControlInfo::key)
                .collect();
            known.sort();
            return Err(err(
                name,
                format!(
                    "no such control (this camera has: {})",
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    }
                ),
            ));
        };
        let v = value as f64;
        match c.kind {
            _ if c.array => {
                return Err(err(
                    name,
                    format!("'{}' is an array control, not settable here", c.name),
                ))
            }
            ControlKind::Other => {
                return Err(err(
                    name,
                    format!("'{}' is not a bool, integer or float control", c.name),
                ))
            }
            ControlKind::Bool if value != 0 && value != 1 => {
                return Err(err(
                    name,
                    format!("{value} for '{}': expected 0 or 1", c.name),
                ))
            }
            _ if v < c.min || v > c.max => {
                return Err(err(
                    name,
                    format!(
                        "{value} is outside '{}' range {}..={}",
                        c.name,
                        fmt_num(c.min),
                        fmt_num(c.max)
                    ),
                ))
            }
            _ => {}
        }
        out.push((
            c.id,
            v,
            AppliedControl {
                name: name.clone(),
                driver_name: c.name.clone(),
                requested: value,
                // libcamera reports applied values per frame (if at all), not on set.
                actual: value,
            },
        ));
    }
    Ok(out)
}

/// A number as controls print it: integers without a fraction.
pub fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

/// libcamera's verdict on a configuration (`CameraConfiguration::validate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ConfigStatus {
    /// Taken as asked.
    Valid,
    /// Taken with changes (listed in [`Negotiated::adjustments`]).
    Adjusted,
    /// Refused (opening fails).
    Invalid,
}

/// What a libcamera camera was configured to, and how that differs from the request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Negotiated {
    /// libcamera's verdict.
    pub status: ConfigStatus,
    /// Every difference from what was asked (also logged as warnings).
    pub adjustments: Vec<String>,
    /// Controls set at each start.
    pub controls: Vec<(String, i64)>,
}

/// The error for a camera libcamera does not list: [`SourceError::Disconnected`] (so a
/// pipeline keeps retrying until it appears), naming what libcamera does list.
pub fn no_camera_error(camera: &CameraRef, available: &[String]) -> SourceError {
    let reason = if available.is_empty() {
        "libcamera lists no cameras (none connected, no pipeline handler for this \
         hardware, or its media devices not yet initialised by udev)"
            .to_string()
    } else {
        format!(
            "no such camera; libcamera lists: {} (`fovea devices` shows them)",
            available
                .iter()
                .enumerate()
                .map(|(i, id)| format!("{i}: '{id}'"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    SourceError::Disconnected {
        device: device_name(camera),
        reason,
    }
}

/// The camera `camera` names among libcamera's `ids` (in libcamera's order).
pub fn select_camera(camera: &CameraRef, ids: &[String]) -> Result<usize, SourceError> {
    let found = match camera {
        CameraRef::Index(i) => usize::try_from(*i).ok().filter(|i| *i < ids.len()),
        CameraRef::Id(id) => ids.iter().position(|x| x == id),
    };
    found.ok_or_else(|| no_camera_error(camera, ids))
}

/// A libcamera camera as a [`super::FrameSource`] (feature `libcamera`): in a worker process
/// ([`LibcameraSource::open`], what `libcamera:<id>` sources use) or in this one
/// ([`LibcameraSource::open_in_process`]). See the [module docs](self).
#[cfg(feature = "libcamera")]
pub struct LibcameraSource {
    inner: Inner,
}

#[cfg(feature = "libcamera")]
// One per open camera, made once: the size difference costs nothing.
#[allow(clippy::large_enum_variant)]
enum Inner {
    Worker(worker::WorkerSource),
    InProcess(device::InProcessSource),
}

#[cfg(feature = "libcamera")]
impl std::fmt::Debug for LibcameraSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.inner {
            Inner::Worker(w) => w.fmt(f),
            Inner::InProcess(p) => p.fmt(f),
        }
    }
}

#[cfg(feature = "libcamera")]
impl LibcameraSource {
    /// Open `camera` for `cfg` (checked first) in a new worker process: the program
    /// `$FOVEA_LIBCAMERA_WORKER` names, else the current executable, which must call
    /// [`run_worker_if_requested`] first thing in `main` (the `fovea` binary does). A camera
    /// unplugged, or libcamera aborting, then costs that worker, never this process, and
    /// the source reopens in a fresh worker. Streaming starts on [`super::FrameSource::start`] or
    /// the first `next_frame`.
    pub fn open(
        camera: &CameraRef,
        cfg: &super::CaptureConfig,
    ) -> Result<LibcameraSource, SourceError> {
        Ok(LibcameraSource {
            inner: Inner::Worker(worker::WorkerSource::open(camera, cfg)?),
        })
    }

    /// Open `camera` in this process (what the worker runs). libcamera 0.3 aborts a
    /// process that stops a camera whose device has gone, so such a camera is left running
    /// and this process cannot open it again (it says so): prefer [`LibcameraSource::open`].
    pub fn open_in_process(
        camera: &CameraRef,
        cfg: &super::CaptureConfig,
    ) -> Result<LibcameraSource, SourceError> {
        Ok(LibcameraSource {
            inner: Inner::InProcess(device::InProcessSource::open(camera, cfg)?),
        })
    }

    /// libcamera's verdict on the configuration, its adjustments and the controls set.
    pub fn negotiated(&self) -> &Negotiated {
        match &self.inner {
            Inner::Worker(w) => w.negotiated(),
            Inner::InProcess(p) => p.negotiated(),
        }
    }

    /// The worker's process id (`None` in process).
    pub fn worker_pid(&self) -> Option<u32> {
        match &self.inner {
            Inner::Worker(w) => w.pid(),
            Inner::InProcess(_) => None,
        }
    }

    fn source(&mut self) -> &mut dyn super::FrameSource {
        match &mut self.inner {
            Inner::Worker(w) => w,
            Inner::InProcess(p) => p,
        }
    }
}

#[cfg(feature = "libcamera")]
impl super::FrameSource for LibcameraSource {
    fn stream(&self) -> &super::StreamInfo {
        match &self.inner {
            Inner::Worker(w) => w.stream(),
            Inner::InProcess(p) => p.stream(),
        }
    }

    fn start(&mut self) -> Result<(), SourceError> {
        self.source().start()
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.source().stop()
    }

    fn next_frame(
        &mut self,
        pool: &crate::frame::FramePool,
        timeout: std::time::Duration,
    ) -> Result<crate::frame::Frame, SourceError> {
        self.source().next_frame(pool, timeout)
    }

    fn stats(&self) -> super::SourceStats {
        match &self.inner {
            Inner::Worker(w) => w.stats(),
            Inner::InProcess(p) => p.stats(),
        }
    }
}

/// Run as a libcamera worker if this process was started as one, and then exit; return at
/// once otherwise. Call it first thing in `main` of any program that opens libcamera
/// sources with `LibcameraSource::open` (or `source::open` on a `libcamera:` spec), before
/// parsing arguments or starting threads: that program is re-executed with the argument
/// [`worker::WORKER_ARG`] to run each camera. (Or set `FOVEA_LIBCAMERA_WORKER` to the
/// `fovea` binary, which calls it.)
///
/// The worker speaks [`wire`] on its stdin and stdout, logs warnings to stderr, and exits
/// with `_exit` (no destructors: libcamera 0.3 aborts when a camera whose device has gone
/// is stopped, so after reporting that it ends without stopping it; the kernel releases
/// the device). Without the `libcamera` feature it answers every open with
/// [`SourceError::Unsupported`].
pub fn run_worker_if_requested() {
    let args: Vec<std::ffi::OsString> = std::env::args_os().take(2).collect();
    if !worker::is_worker(&args) {
        return;
    }
    let code = run_worker();
    // SAFETY: `_exit` ends the process at once, without destructors or atexit handlers
    // (libcamera's static destructors must not run against a camera left running); every
    // reply has been written (the protocol's writes are unbuffered).
    unsafe { libc::_exit(code) }
}

fn run_worker() -> i32 {
    use std::os::fd::AsFd;
    // Ctrl-C in a terminal signals the whole process group: the parent, which handles it,
    // closes this worker in order (stop, release); its death ends it too (end of stdin).
    // SAFETY: setting a signal's disposition to "ignore", before any other thread exists.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
    }
    let _ = tracing::subscriber::set_global_default(WorkerLog {
        pid: std::process::id(),
    });
    // Unbuffered handles on the same descriptors (std's stdout is line-buffered).
    let (input, output) = match (
        std::io::stdin().as_fd().try_clone_to_owned(),
        std::io::stdout().as_fd().try_clone_to_owned(),
    ) {
        (Ok(i), Ok(o)) => (std::fs::File::from(i), std::fs::File::from(o)),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("fovea libcamera worker: cannot use stdin/stdout: {e}");
            return 70;
        }
    };
    let (mut input, mut output) = (input, output);
    match worker::serve(&mut input, &mut output, &mut open_here) {
        worker::Served::Finished => 0,
        worker::Served::DeviceGone(src) => {
            // Never stopped nor dropped (see above); `_exit` follows.
            std::mem::forget(src);
            0
        }
    }
}

#[cfg(feature = "libcamera")]
fn open_here(
    camera: &CameraRef,
    cfg: &super::CaptureConfig,
) -> Result<(Box<dyn super::FrameSource>, Negotiated), SourceError> {
    let src = device::InProcessSource::open(camera, cfg)?;
    let negotiated = src.negotiated().clone();
    Ok((Box::new(src), negotiated))
}

#[cfg(not(feature = "libcamera"))]
fn open_here(
    camera: &CameraRef,
    _cfg: &super::CaptureConfig,
) -> Result<(Box<dyn super::FrameSource>, Negotiated), SourceError> {
    Err(SourceError::Unsupported(format!(
        "{}: this libcamera worker was built without the `libcamera` feature",
        device_name(camera)
    )))
}

/// The worker's log: warnings and errors to stderr, one line each, naming the worker.
struct WorkerLog {
    pid: u32,
}

struct LogLine(String);

impl tracing::field::Visit for LogLine {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn fmt::Debug) {
        use std::fmt::Write;
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }
}

impl tracing::Subscriber for WorkerLog {
    fn enabled(&self, meta: &tracing::Metadata<'_>) -> bool {
        *meta.level() <= tracing::Level::WARN
    }
    fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }
    fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}
    fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}
    fn event(&self, event: &tracing::Event<'_>) {
        let mut line = LogLine(String::new());
        event.record(&mut line);
        eprintln!(
            "{} fovea libcamera worker {}: {}",
            event.metadata().level(),
            self.pid,
            line.0
        );
    }
    fn enter(&self, _: &tracing::span::Id) {}
    fn exit(&self, _: &tracing::span::Id) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctl(name: &str, kind: ControlKind, min: f64, max: f64) -> ControlInfo {
        ControlInfo {
            id: name.len() as u32,
            name: name.into(),
            kind,
            min,
            max,
            default: min,
            array: false,
        }
    }

    #[test]
    fn camera_refs_keep_colons_and_spaces() {
        assert_eq!(CameraRef::parse("0"), CameraRef::Index(0));
        let uvc = r"\_SB_.PCI0.XHC_.RHUB.HS05-5:1.0-0c45:6366";
        assert_eq!(CameraRef::parse(uvc), CameraRef::Id(uvc.into()));
        let vimc = CameraRef::parse("platform/vimc.0 Sensor B");
        assert_eq!(device_name(&vimc), "libcamera:platform/vimc.0 Sensor B");
    }

    #[test]
    fn drm_formats_map_to_the_v4l2_code_of_the_same_bytes() {
        // DRM_FORMAT_RGB888 = fourcc_code('R','G','2','4'): [B, G, R] in memory.
        let rgb888 = u32::from_le_bytes(*b"RG24");
        assert_eq!(drm_to_v4l2(rgb888, 0), Some(FourCc::BGR24));
        assert_eq!(
            drm_to_v4l2(u32::from_le_bytes(*b"BG24"), 0),
            Some(FourCc::RGB24)
        );
        assert_eq!(
            drm_to_v4l2(u32::from_le_bytes(*b"YUYV"), 0),
            Some(FourCc::YUYV)
        );
        // A tiled or compressed layout (non-zero modifier) is not the linear format.
        assert_eq!(drm_to_v4l2(rgb888, 1), None);
        // Bayer (raw sensor) formats are not decoded by fovea.
        assert_eq!(drm_to_v4l2(u32::from_le_bytes(*b"BA81"), 0), None);
        for p in crate::frame::PixelFormat::ALL {
            let drm = v4l2_to_drm(p.fourcc()).expect("every decodable format has a DRM code");
            assert_eq!(drm_to_v4l2(drm, 0), Some(p.fourcc()));
        }
        assert_eq!(drm_name(rgb888), "RG24");
    }

    #[test]
    fn control_names_in_config_spelling() {
        assert_eq!(control_key("ExposureTime"), "exposure_time");
        assert_eq!(control_key("AeEnable"), "ae_enable");
        assert_eq!(control_key("FrameDurationLimits"), "frame_duration_limits");
        assert_eq!(control_key("exposure_time"), "exposure_time");
        assert_eq!(control_key("Exposure Time"), "exposure_time");
        let controls = [
            ctl("ExposureTime", ControlKind::Integer, 10.0, 66_000.0),
            ctl("AeEnable", ControlKind::Bool, 0.0, 1.0),
            ctl("Brightness", ControlKind::Float, -1.0, 1.0),
        ];
        for (name, want) in [
            ("exposure", "ExposureTime"),
            ("ExposureTime", "ExposureTime"),
            ("auto_exposure", "AeEnable"),
            ("brightness", "Brightness"),
        ] {
            assert_eq!(
                find_control(&controls, name).map(|c| c.name.as_str()),
                Some(want)
            );
        }
        assert!(find_control(&controls, "gain").is_none());
    }

    #[test]
    fn controls_are_checked_against_the_cameras_ranges() {
        let mut fdl = ctl("FrameDurationLimits", ControlKind::Integer, 1.0, 1e6);
        fdl.array = true;
        let controls = [
            ctl("ExposureTime", ControlKind::Integer, 10.0, 66_000.0),
            ctl("AeEnable", ControlKind::Bool, 0.0, 1.0),
            ctl("Brightness", ControlKind::Float, -1.0, 1.0),
            fdl,
        ];
        let ok: BTreeMap<String, i64> = [
            ("exposure".into(), 5000),
            ("brightness".into(), -1),
            ("auto_exposure".into(), 0),
        ]
        .into();
        let set = check_controls("libcamera:x", &controls, &ok).unwrap();
        assert_eq!(set.len(), 3);
        assert!(set
            .iter()
            .any(|(_, v, a)| *v == -1.0 && a.driver_name == "Brightness"));
        let cases: [(&str, i64, &str); 5] = [
            ("brightness", 2, "2 is outside 'Brightness' range -1..=1"),
            (
                "exposure",
                5,
                "5 is outside 'ExposureTime' range 10..=66000",
            ),
            ("auto_exposure", 2, "2 for 'AeEnable': expected 0 or 1"),
            ("frame_duration_limits", 3, "array control"),
            (
                "focus",
                1,
                "no such control (this camera has: ae_enable, brightness, exposure_time)",
            ),
        ];
        for (name, value, want) in cases {
            let wanted: BTreeMap<String, i64> = [(name.to_string(), value)].into();
            let e = check_controls("libcamera:x", &controls, &wanted).unwrap_err();
            let text = e.to_string();
            assert!(text.contains(want), "{text}");
            assert!(
                text.starts_with(&format!("libcamera:x: control '{name}': ")),
                "{text}"
            );
        }
    }

    #[test]
    fn a_missing_camera_says_what_libcamera_lists() {
        let none = no_camera_error(&CameraRef::Index(0), &[]);
        assert!(matches!(none, SourceError::Disconnected { .. }));
        let text = none.to_string();
        assert!(
            text.starts_with("libcamera:0: disconnected: libcamera lists no cameras"),
            "{text}"
        );
        let ids = vec!["platform/vimc.0 Sensor B".to_string()];
        assert_eq!(select_camera(&CameraRef::Index(0), &ids).unwrap(), 0);
        assert_eq!(
            select_camera(&CameraRef::Id(ids[0].clone()), &ids).unwrap(),
            0
        );
        let text = select_camera(&CameraRef::Id("imx219".into()), &ids)
            .unwrap_err()
            .to_string();
        assert!(
            text.contains("no such camera; libcamera lists: 0: 'platform/vimc.0 Sensor B'"),
            "{text}"
        );
        assert!(select_camera(&CameraRef::Index(1), &ids).is_err());
    }

    /// Through libcamera itself, on any host: a camera that is not there is `Disconnected`
    /// (the pipeline retries), naming what libcamera lists; listing works with or without
    /// cameras, and twice in a row (the manager thread is started again).
    #[cfg(feature = "libcamera")]
    #[test]
    fn opening_a_camera_that_is_not_there_says_what_libcamera_lists() {
        let cam = CameraRef::Id("fovea-test: no such camera".into());
        let e = LibcameraSource::open_in_process(&cam, &super::super::CaptureConfig::default())
            .unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.starts_with("libcamera:fovea-test: no such camera: disconnected: "),
            "{text}"
        );
        assert!(text.contains("libcamera lists"), "{text}");
        let first = list_cameras().unwrap();
        let again = list_cameras().unwrap();
        assert_eq!(
            first.iter().map(|c| &c.id).collect::<Vec<_>>(),
            again.iter().map(|c| &c.id).collect::<Vec<_>>()
        );
    }
}
