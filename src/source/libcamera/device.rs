//! The libcamera camera itself (feature `libcamera`): one service thread per process owns
//! libcamera's `CameraManager` (libcamera aborts the process if a second one is created)
//! and every acquired camera; [`InProcessSource`]s talk to it over bounded channels.
//! [`super::LibcameraSource::open`] runs one of these in a worker process (see
//! [`super::worker`]); [`super::LibcameraSource::open_in_process`] uses it directly.
//!
//! Why a thread: the crate's `Camera` and `ActiveCamera` borrow the manager and are not
//! `Send`, while a [`FrameSource`] moves between threads. On the service thread they live
//! on its stack with their lifetimes checked by the compiler, no `unsafe` lifetime
//! extension. Requests (with their mapped buffers) are `Send`: libcamera's completion
//! callback hands a finished request to the source's bounded channel, the source copies the
//! frame out in its own thread and hands the request back to the service to queue again.
//! The thread exits when the last source (or listing) lets go of it, so reopening after a
//! disconnect enumerates cameras afresh; a new manager waits until the old one is gone.
//!
//! The crate unwraps in a few places on data from libcamera (non-UTF-8 camera ids, mmap
//! failures); those calls run under `catch_unwind`, so they are errors, not crashes.

use super::{
    check_controls, device_name, drm_name, drm_to_v4l2, select_camera, v4l2_to_drm, CameraRef,
    ConfigStatus, ControlInfo, ControlKind, Negotiated, FRAME_DURATION_LIMITS,
};
use crate::frame::{monotonic_now_ns, FourCc, Frame, FrameFormat, FramePool, PixelFormat};
use crate::source::v4l2::{capture_next, BufferQueue, CaptureState, Dequeued};
use crate::source::{
    CaptureConfig, FrameInterval, FrameSource, SourceError, SourceStats, StreamInfo,
};
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TryRecvError};
use libcamera::camera::{ActiveCamera, Camera, CameraConfigurationStatus};
use libcamera::camera_manager::CameraManager;
use libcamera::control::{ControlInfoMap, ControlList};
use libcamera::framebuffer::AsFrameBuffer;
use libcamera::framebuffer_allocator::{FrameBuffer, FrameBufferAllocator};
use libcamera::framebuffer_map::MemoryMappedFrameBuffer;
use libcamera::geometry::Size;
use libcamera::pixel_format::PixelFormat as LcPixelFormat;
use libcamera::properties;
use libcamera::request::{Request, RequestStatus, ReuseFlag};
use libcamera::stream::{Stream, StreamRole};
use serde::Serialize;
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::io;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex, Weak};
use std::time::{Duration, Instant};

type Buf = MemoryMappedFrameBuffer<FrameBuffer>;

/// How long a call to the service thread may take: opening includes libcamera's start
/// (enumerating media devices, loading IPA modules; seconds under an emulator).
const OPEN_TIMEOUT: Duration = Duration::from_secs(30);
/// Start, stop, close.
const CALL_TIMEOUT: Duration = Duration::from_secs(10);
/// A timestamp further than this from `CLOCK_MONOTONIC` on arrival is not on that clock.
const CLOCK_SLACK_NS: u64 = 10_000_000_000;

// src/source/libcamera/controls.cpp (compiled by build.rs).
#[repr(C)]
struct RawControl {
    id: u32,
    kind: u32,
    name: *const c_char,
    min: f64,
    max: f64,
    def: f64,
    is_array: u32,
    n_values: u32,
}

extern "C" {
    fn fovea_lc_controls(map: *const c_void, out: *mut RawControl, cap: usize) -> usize;
    fn fovea_lc_set(map: *const c_void, list: *mut c_void, id: u32, value: f64) -> c_int;
    fn fovea_lc_set_i64_pair(
        map: *const c_void,
        list: *mut c_void,
        id: u32,
        a: i64,
        b: i64,
    ) -> c_int;
}

fn info_map_ptr(map: &ControlInfoMap) -> *const c_void {
    // `ControlInfoMap` is `#[repr(transparent)]` over the C++ `libcamera::ControlInfoMap`.
    (map as *const ControlInfoMap).cast()
}

/// A camera's controls, from its `ControlInfoMap`.
fn camera_controls(cam: &Camera<'_>) -> Vec<ControlInfo> {
    let map = info_map_ptr(cam.controls());
    // SAFETY: `map` points at the camera's live ControlInfoMap; a null buffer only counts.
    let n = unsafe { fovea_lc_controls(map, std::ptr::null_mut(), 0) };
    let mut raw: Vec<RawControl> = (0..n)
        .map(|_| RawControl {
            id: 0,
            kind: 0,
            name: std::ptr::null(),
            min: 0.0,
            max: 0.0,
            def: 0.0,
            is_array: 0,
            n_values: 0,
        })
        .collect();
    // SAFETY: `raw` has room for `raw.len()` entries; the map is unchanged since counting.
    let filled = unsafe { fovea_lc_controls(map, raw.as_mut_ptr(), raw.len()) }.min(raw.len());
    let mut out: Vec<ControlInfo> = raw
        .iter()
        .take(filled)
        .map(|r| ControlInfo {
            id: r.id,
            name: if r.name.is_null() {
                format!("control {}", r.id)
            } else {
                // SAFETY: the shim's names are the static ControlIds' NUL-terminated names.
                unsafe { CStr::from_ptr(r.name) }
                    .to_string_lossy()
                    .into_owned()
            },
            kind: match r.kind {
                1 => ControlKind::Bool,
                2 => ControlKind::Integer,
                3 => ControlKind::Float,
                _ => ControlKind::Other,
            },
            min: r.min,
            max: r.max,
            default: r.def,
            array: r.is_array != 0,
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// Set control `id` (one of `cam`'s) in `list`.
fn set_control(cam: &Camera<'_>, list: &mut ControlList, id: u32, value: f64) -> c_int {
    let list = (list as *mut ControlList).cast::<c_void>();
    // SAFETY: both point at live libcamera objects (ControlList is repr(transparent) over
    // the C++ ControlList); the shim checks the id against the map.
    unsafe { fovea_lc_set(info_map_ptr(cam.controls()), list, id, value) }
}

fn set_pair(cam: &Camera<'_>, list: &mut ControlList, id: u32, a: i64, b: i64) -> c_int {
    let list = (list as *mut ControlList).cast::<c_void>();
    // SAFETY: as in `set_control`.
    unsafe { fovea_lc_set_i64_pair(info_map_ptr(cam.controls()), list, id, a, b) }
}

fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> io::Result<T> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|_| {
        io::Error::other(format!(
            "{what}: the libcamera crate panicked on libcamera's answer"
        ))
    })
}

fn os_err(ret: io::Error) -> io::Error {
    // The crate builds errors from libcamera's negative errno values.
    match ret.raw_os_error() {
        Some(e) if e < 0 => io::Error::from_raw_os_error(-e),
        _ => ret,
    }
}

fn lc_err(device: &str, op: &str, e: io::Error) -> SourceError {
    let e = os_err(e);
    if e.raw_os_error() == Some(libc::ENODEV) {
        SourceError::Disconnected {
            device: device.to_string(),
            reason: format!("{op}: {e}"),
        }
    } else {
        SourceError::Io {
            device: device.to_string(),
            op: op.to_string(),
            source: e,
        }
    }
}

/// One format a camera offers, for `fovea devices`.
#[derive(Debug, Clone, Serialize)]
pub struct FormatListing {
    /// libcamera's (DRM) name: `RG24`, `YUYV`.
    pub libcamera: String,
    /// The V4L2 code fovea records it as, if fovea decodes it.
    pub fourcc: Option<FourCc>,
    /// Discrete sizes (empty when the camera gives only a range).
    pub sizes: Vec<(u32, u32)>,
    /// Smallest and largest size and the steps between: (min w, min h, max w, max h,
    /// h step, v step).
    pub range: (u32, u32, u32, u32, u32, u32),
}

/// One camera, for `fovea devices`.
#[derive(Debug, Clone, Serialize)]
pub struct CameraListing {
    /// Its spec: `libcamera:<id>`.
    pub spec: String,
    /// libcamera's id.
    pub id: String,
    /// The `Model` property, or "".
    pub model: String,
    /// Formats of its video-recording stream.
    pub formats: Vec<FormatListing>,
    /// Controls and their ranges.
    pub controls: Vec<ControlInfo>,
}

enum Event {
    Done(Request),
    QueueFailed(io::Error),
}

struct Opened {
    slot: u64,
    /// The char devices the camera runs on (libcamera's `SystemDevices`).
    devices: Vec<u64>,
    info: StreamInfo,
    stream: Stream,
    requests: Vec<Request>,
    negotiated: Negotiated,
}

enum Cmd {
    List(Sender<Result<Vec<CameraListing>, SourceError>>),
    Open {
        camera: CameraRef,
        cfg: CaptureConfig,
        events: Sender<Event>,
        reply: Sender<Result<Opened, SourceError>>,
    },
    Start {
        slot: u64,
        requests: Vec<Request>,
        reply: Sender<Result<(), SourceError>>,
    },
    Queue {
        slot: u64,
        request: Request,
    },
    Stop {
        slot: u64,
        reply: Sender<Result<(), SourceError>>,
    },
    Close {
        slot: u64,
        requests: Vec<Request>,
        reply: Sender<()>,
    },
}

/// The service pinned for the rest of the process once a camera had to be left running
/// (see [`unplugged`]): its CameraManager must never be destroyed nor a second one made.
static PINNED: Mutex<Option<Arc<Service>>> = Mutex::new(None);

/// The device number of a `dev_t` as glibc encodes it: (major, minor).
fn major_minor(dev: u64) -> (u64, u64) {
    (
        ((dev >> 32) & 0xffff_f000) | ((dev >> 8) & 0xfff),
        ((dev >> 12) & 0xffff_ff00) | (dev & 0xff),
    )
}

/// Whether a device the camera runs on has gone: its `/sys/dev/char/MAJOR:MINOR` entry
/// is removed with the device (unplugged, driver unbound). False for a camera that gave
/// no `SystemDevices`.
///
/// Why it matters: libcamera 0.3 only learns of a removal from udev's monitor. When it
/// has not (no udev daemon: containers, minimal images; or before the event arrives),
/// `Camera::stop` on the vanished device fails STREAMOFF with ENODEV, keeps its queued
/// requests and then *aborts the process* (`FATAL … assertion
/// "data->queuedRequests_.empty()" failed in stop()`, seen with vimc unbound in the VM).
/// So a camera whose device is gone while libcamera still lists it is never stopped
/// ([`unannounced_unplug`]): it is left running (leaked) and the service pinned, and the
/// source reports `Disconnected`.
pub(crate) fn unplugged(devices: &[u64]) -> bool {
    devices.iter().any(|&d| {
        let (maj, min) = major_minor(d);
        !std::path::Path::new(&format!("/sys/dev/char/{maj}:{min}")).exists()
    })
}

/// Whether the slot's camera is gone without libcamera knowing: its device has vanished
/// ([`unplugged`]) but libcamera still lists it. Once udev has told libcamera of the
/// removal, libcamera drops the camera from its list and marks it disconnected, and then
/// `Camera::stop` only returns ENODEV: safe to stop and release as usual (and the manager
/// can go, so that a reopen enumerates the camera afresh when it is back).
fn unannounced_unplug(mgr: &CameraManager, s: &Slot<'_>) -> bool {
    if !unplugged(&s.devices) {
        return false;
    }
    guarded("CameraManager::cameras", || {
        let list = mgr.cameras();
        (0..list.len()).any(|i| list.get(i).is_some_and(|c| c.id() == s.id))
    })
    .unwrap_or(true)
}

fn system_devices(cam: &Camera<'_>) -> Vec<u64> {
    guarded("properties", || {
        cam.properties()
            .get::<properties::SystemDevices>()
            .map(|d| d.0.iter().map(|&v| v as u64).collect())
            .unwrap_or_default()
    })
    .unwrap_or_default()
}

/// Keep the service (and its CameraManager) for the rest of the process.
fn pin_service() {
    if let Some(s) = SERVICE.lock().unwrap_or_else(|e| e.into_inner()).upgrade() {
        *PINNED.lock().unwrap_or_else(|e| e.into_inner()) = Some(s);
    }
}

fn left_running(device: &str, id: &str) -> SourceError {
    SourceError::Disconnected {
        device: device.to_string(),
        reason: format!(
            "camera '{id}' was unplugged while streaming and libcamera was not told (no \
             udev event): libcamera 0.3 aborts the process when such a camera is stopped, \
             so it was left running and this process cannot open it again; restart the \
             process to use it again (`systemctl restart fovea` for the daemon)"
        ),
    }
}

/// The handle sources share; the thread ends when the last one is dropped.
struct Service {
    tx: Sender<Cmd>,
    /// Closed (sender dropped) by the service thread once its CameraManager is gone.
    finished: Receiver<()>,
}

/// How long the last handle waits for the service thread to destroy the CameraManager.
const TEARDOWN_TIMEOUT: Duration = Duration::from_secs(10);

impl Drop for Service {
    /// The last handle closes the command channel and waits (bounded) until the thread
    /// has destroyed its CameraManager: a process that exits right after closing its last
    /// source must not run libcamera's static destructors while the manager is still
    /// being torn down on the service thread (seen as a SIGSEGV at exit in a test that
    /// opened three managers in a row).
    fn drop(&mut self) {
        let (closed, _) = bounded(1);
        drop(std::mem::replace(&mut self.tx, closed));
        if self.finished.recv_timeout(TEARDOWN_TIMEOUT) == Err(RecvTimeoutError::Timeout) {
            tracing::warn!(
                "libcamera: the camera manager was not torn down within {TEARDOWN_TIMEOUT:?}"
            );
        }
    }
}

static SERVICE: Mutex<Weak<Service>> = Mutex::new(Weak::new());
/// Held by the service thread while its CameraManager exists.
static MANAGER: Mutex<()> = Mutex::new(());

fn service() -> Result<Arc<Service>, SourceError> {
    let mut current = SERVICE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(s) = current.upgrade() {
        return Ok(s);
    }
    // Every queued command gets a reply or is dropped with the thread; 64 covers many
    // sources' re-queues between two turns of the loop.
    let (tx, rx) = bounded::<Cmd>(64);
    let (done, finished) = bounded::<()>(1);
    std::thread::Builder::new()
        .name("fovea-libcamera".into())
        .spawn(move || {
            service_main(rx);
            drop(done);
        })
        .map_err(|source| SourceError::Io {
            device: "libcamera".into(),
            op: "start the libcamera service thread".into(),
            source,
        })?;
    let s = Arc::new(Service { tx, finished });
    *current = Arc::downgrade(&s);
    Ok(s)
}

impl Service {
    fn call<T>(
        &self,
        device: &str,
        what: &str,
        timeout: Duration,
        make: impl FnOnce(Sender<T>) -> Cmd,
    ) -> Result<T, SourceError> {
        let (reply, rx) = bounded(1);
        let gone = || SourceError::Disconnected {
            device: device.to_string(),
            reason: format!("{what}: the libcamera service thread has stopped"),
        };
        self.tx
            .send_timeout(make(reply), timeout)
            .map_err(|_| gone())?;
        match rx.recv_timeout(timeout) {
            Ok(r) => Ok(r),
            Err(RecvTimeoutError::Timeout) => Err(SourceError::Io {
                device: device.to_string(),
                op: what.to_string(),
                source: io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!("libcamera did not answer within {timeout:?}"),
                ),
            }),
            Err(RecvTimeoutError::Disconnected) => Err(gone()),
        }
    }
}

struct Slot<'c> {
    cam: ActiveCamera<'c>,
    id: String,
    devices: Vec<u64>,
    _alloc: FrameBufferAllocator,
    device: String,
    /// (id, value) to set in the first requests after each start.
    controls: Vec<(u32, f64)>,
    frame_duration: Option<(u32, i64)>,
    events: Sender<Event>,
}

impl Slot<'_> {
    fn control_list(&self, list: &mut ControlList) {
        for &(id, v) in &self.controls {
            let rc = set_control(&self.cam, list, id, v);
            if rc != 0 {
                tracing::warn!("{}: control {id}: libcamera refused it ({rc})", self.device);
            }
        }
        if let Some((id, us)) = self.frame_duration {
            let rc = set_pair(&self.cam, list, id, us, us);
            if rc != 0 {
                tracing::warn!("{}: {FRAME_DURATION_LIMITS}: refused ({rc})", self.device);
            }
        }
    }
}

fn service_main(rx: Receiver<Cmd>) {
    let _alive = MANAGER.lock().unwrap_or_else(|e| e.into_inner());
    let mgr = match guarded("CameraManager::new", CameraManager::new) {
        Ok(Ok(m)) => m,
        Ok(Err(e)) | Err(e) => {
            let why = os_err(e);
            // Answer every request with the reason until the last handle goes.
            for cmd in rx {
                let err = || SourceError::Io {
                    device: "libcamera".into(),
                    op: "start libcamera's camera manager".into(),
                    source: io::Error::new(why.kind(), why.to_string()),
                };
                match cmd {
                    Cmd::List(r) => drop(r.send(Err(err()))),
                    Cmd::Open { reply, .. } => drop(reply.send(Err(err()))),
                    Cmd::Start { reply, .. } | Cmd::Stop { reply, .. } => {
                        drop(reply.send(Err(err())))
                    }
                    Cmd::Close { reply, .. } => drop(reply.send(())),
                    Cmd::Queue { .. } => {}
                }
            }
            return;
        }
    };
    let list = mgr.cameras();
    let cams: Vec<Camera<'_>> = (0..list.len()).filter_map(|i| list.get(i)).collect();
    let ids: Vec<String> = cams
        .iter()
        .map(|c| guarded("Camera::id", || c.id().to_string()).unwrap_or_default())
        .collect();
    let mut slots: HashMap<u64, Slot<'_>> = HashMap::new();
    let mut next_slot = 0u64;
    // Cameras left running because their device vanished (see `unplugged`), by id.
    let mut abandoned: Vec<String> = Vec::new();
    for cmd in rx {
        match cmd {
            Cmd::List(reply) => {
                let out = cams
                    .iter()
                    .zip(&ids)
                    .map(|(c, id)| describe(c, id))
                    .collect();
                let _ = reply.send(Ok(out));
            }
            Cmd::Open {
                camera,
                cfg,
                events,
                reply,
            } => {
                let r = select_camera(&camera, &ids).and_then(|i| {
                    let (cam, id) = (cams.get(i), ids.get(i));
                    match (cam, id) {
                        (Some(_), Some(id)) if abandoned.contains(id) => {
                            Err(left_running(&device_name(&camera), id))
                        }
                        (Some(cam), Some(id)) => open_camera(cam, id, &camera, &cfg, events),
                        _ => Err(super::no_camera_error(&camera, &ids)),
                    }
                });
                let _ = reply.send(r.map(|(slot, mut opened)| {
                    next_slot += 1;
                    opened.slot = next_slot;
                    slots.insert(next_slot, slot);
                    opened
                }));
            }
            Cmd::Start {
                slot,
                requests,
                reply,
            } => {
                let r = match slots.get_mut(&slot) {
                    Some(s) => start(s, requests),
                    None => Err(closed(slot)),
                };
                let _ = reply.send(r);
            }
            Cmd::Queue { slot, request } => {
                if let Some(s) = slots.get_mut(&slot) {
                    if let Err(e) = s.cam.queue_request(request) {
                        let _ = s.events.try_send(Event::QueueFailed(os_err(e)));
                    }
                }
            }
            Cmd::Stop { slot, reply } => {
                let r = match slots.get_mut(&slot) {
                    // Never stopped once its device is gone (see `unplugged`).
                    Some(s) if unannounced_unplug(&mgr, s) => Err(left_running(&s.device, &s.id)),
                    Some(s) => s
                        .cam
                        .stop()
                        .map_err(|e| lc_err(&s.device, "Camera::stop", e)),
                    None => Err(closed(slot)),
                };
                let _ = reply.send(r);
            }
            Cmd::Close {
                slot,
                requests,
                reply,
            } => {
                match slots.remove(&slot) {
                    Some(s) if unannounced_unplug(&mgr, &s) => {
                        // Dropping it would stop it: left running, with what it uses, and
                        // the manager kept for the process (see `unplugged`).
                        tracing::warn!("{}", crate::error::Chain(&left_running(&s.device, &s.id)));
                        abandoned.push(s.id.clone());
                        std::mem::forget(requests);
                        std::mem::forget(s);
                        pin_service();
                    }
                    s => {
                        // The requests (and their buffers) go before the camera and its
                        // allocator.
                        drop(requests);
                        drop(s);
                    }
                }
                let _ = reply.send(());
            }
        }
    }
    // Cameras are released (and stopped) before the manager is destroyed.
    drop(slots);
    drop(cams);
    drop(list);
    drop(mgr);
}

fn closed(slot: u64) -> SourceError {
    SourceError::Disconnected {
        device: "libcamera".into(),
        reason: format!("camera slot {slot} is not open"),
    }
}

fn start(s: &mut Slot<'_>, requests: Vec<Request>) -> Result<(), SourceError> {
    let mut list = ControlList::new();
    s.control_list(&mut list);
    s.cam
        .start(Some(&list))
        .map_err(|e| lc_err(&s.device, "Camera::start", e))?;
    // Pipelines differ in where they take controls from (vimc: only from requests), so
    // the first round of requests carries them too.
    for mut req in requests {
        s.control_list(req.controls_mut());
        if let Err(e) = s.cam.queue_request(req) {
            let _ = s.cam.stop();
            return Err(lc_err(&s.device, "Camera::queueRequest", e));
        }
    }
    Ok(())
}

fn model(cam: &Camera<'_>) -> String {
    guarded("properties", || {
        cam.properties()
            .get::<properties::Model>()
            .map(|m| m.to_string())
            .unwrap_or_default()
    })
    .unwrap_or_default()
}

fn describe(cam: &Camera<'_>, id: &str) -> CameraListing {
    let mut formats = Vec::new();
    if let Ok(Some(cfg)) = guarded("generate_configuration", || {
        cam.generate_configuration(&[StreamRole::VideoRecording])
    }) {
        if let Some(sc) = cfg.get(0) {
            let f = sc.formats();
            for pf in &*f.pixel_formats() {
                let r = f.range(pf);
                formats.push(FormatListing {
                    libcamera: drm_name(pf.fourcc()),
                    fourcc: drm_to_v4l2(pf.fourcc(), pf.modifier()),
                    sizes: f.sizes(pf).iter().map(|s| (s.width, s.height)).collect(),
                    range: (
                        r.min.width,
                        r.min.height,
                        r.max.width,
                        r.max.height,
                        r.h_step,
                        r.v_step,
                    ),
                });
            }
        }
    }
    CameraListing {
        spec: device_name(&CameraRef::Id(id.to_string())),
        id: id.to_string(),
        model: model(cam),
        formats,
        controls: camera_controls(cam),
    }
}

/// Configure and acquire `cam` for `cfg`: format, size and buffer count asked for,
/// libcamera's verdict and adjustments reported, controls checked against the camera's
/// ranges, buffers allocated and mapped, one request per buffer.
fn open_camera<'c>(
    cam: &'c Camera<'_>,
    id: &str,
    asked_as: &CameraRef,
    cfg: &CaptureConfig,
    events: Sender<Event>,
) -> Result<(Slot<'c>, Opened), SourceError> {
    let device = device_name(asked_as);
    let neg = |reason: String| SourceError::Negotiation {
        device: device.clone(),
        reason,
    };
    let controls = camera_controls(cam);
    let to_set = check_controls(&device, &controls, &cfg.controls)?;
    let mut active = cam.acquire().map_err(|e| {
        let e = os_err(e);
        if e.raw_os_error() == Some(libc::EBUSY) {
            neg(format!(
                "camera '{id}' is in use (another source or process has acquired it)"
            ))
        } else {
            lc_err(&device, "Camera::acquire", e)
        }
    })?;
    let mut config = active
        .generate_configuration(&[StreamRole::VideoRecording])
        .ok_or_else(|| neg("libcamera generated no configuration for a video stream".into()))?;
    let mut adjustments = Vec::new();
    let (want_fourcc, want_size, want_buffers) = {
        let mut sc = config
            .get_mut(0)
            .ok_or_else(|| neg("libcamera's configuration has no stream".into()))?;
        let offered: Vec<LcPixelFormat> = sc.formats().pixel_formats().into_iter().collect();
        let names = || {
            offered
                .iter()
                .map(|p| match drm_to_v4l2(p.fourcc(), p.modifier()) {
                    Some(v) => v.to_string().trim_end().to_string(),
                    None => format!("{} (not decoded by fovea)", drm_name(p.fourcc())),
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let fourcc = match cfg.format {
            Some(want) => {
                let drm = v4l2_to_drm(want).ok_or_else(|| {
                    neg(format!(
                        "format {} is not one fovea decodes",
                        want.to_string().trim_end()
                    ))
                })?;
                if !offered
                    .iter()
                    .any(|p| p.fourcc() == drm && p.modifier() == 0)
                {
                    return Err(neg(format!(
                        "format {} not offered (the camera offers: {}); set `format` to one \
                         of those",
                        want.to_string().trim_end(),
                        names()
                    )));
                }
                want
            }
            None => {
                let current = sc.get_pixel_format();
                match drm_to_v4l2(current.fourcc(), current.modifier()) {
                    // libcamera's default for the role, if fovea decodes it.
                    Some(v) => v,
                    None => PixelFormat::ALL
                        .iter()
                        .map(|p| p.fourcc())
                        .find(|c| {
                            offered
                                .iter()
                                .any(|p| drm_to_v4l2(p.fourcc(), p.modifier()) == Some(*c))
                        })
                        .ok_or_else(|| {
                            neg(format!(
                                "no format fovea decodes is offered (the camera offers: {})",
                                names()
                            ))
                        })?,
                }
            }
        };
        if let Some(drm) = v4l2_to_drm(fourcc) {
            sc.set_pixel_format(LcPixelFormat::new(drm, 0));
        }
        let default = sc.get_size();
        let size = Size {
            width: cfg.width.unwrap_or(default.width),
            height: cfg.height.unwrap_or(default.height),
        };
        sc.set_size(size);
        sc.set_buffer_count(cfg.buffers);
        (fourcc, size, cfg.buffers)
    };
    let status = match config.validate() {
        CameraConfigurationStatus::Valid => ConfigStatus::Valid,
        CameraConfigurationStatus::Adjusted => ConfigStatus::Adjusted,
        CameraConfigurationStatus::Invalid => {
            return Err(neg(format!(
                "libcamera found the configuration Invalid: {} {}x{}, {} buffers",
                want_fourcc.to_string().trim_end(),
                want_size.width,
                want_size.height,
                want_buffers
            )))
        }
    };
    let (got_pf, got_size, stride, buffers) = {
        let sc = config
            .get(0)
            .ok_or_else(|| neg("libcamera's configuration has no stream".into()))?;
        (
            sc.get_pixel_format(),
            sc.get_size(),
            sc.get_stride(),
            sc.get_buffer_count(),
        )
    };
    let got_fourcc = drm_to_v4l2(got_pf.fourcc(), got_pf.modifier()).ok_or_else(|| {
        neg(format!(
            "libcamera chose format {} which fovea cannot decode",
            drm_name(got_pf.fourcc())
        ))
    })?;
    if got_fourcc != want_fourcc {
        adjustments.push(format!(
            "asked for format {}, libcamera chose {}",
            want_fourcc.to_string().trim_end(),
            got_fourcc.to_string().trim_end()
        ));
    }
    if (got_size.width, got_size.height) != (want_size.width, want_size.height) {
        adjustments.push(format!(
            "asked for {}x{}, libcamera chose {}x{}",
            want_size.width, want_size.height, got_size.width, got_size.height
        ));
    }
    if buffers != want_buffers {
        adjustments.push(format!(
            "asked for {want_buffers} buffers, libcamera chose {buffers}"
        ));
    }
    let format = FrameFormat {
        fourcc: got_fourcc,
        width: got_size.width,
        height: got_size.height,
        stride,
    };
    if let Some(min) = got_fourcc
        .pixel_format()
        .and_then(|p| p.min_stride(format.width))
    {
        if stride < min {
            return Err(neg(format!(
                "libcamera reports stride {stride} for {format} (at least {min} needed)"
            )));
        }
    }
    let mut interval = None;
    let mut frame_duration = None;
    if let Some(fps) = cfg.fps {
        match controls.iter().find(|c| c.name == FRAME_DURATION_LIMITS) {
            Some(c) => {
                let us = 1_000_000 / i64::from(fps.max(1));
                if (us as f64) < c.min || (us as f64) > c.max {
                    return Err(SourceError::Control {
                        device: device.clone(),
                        control: "fps".into(),
                        reason: format!(
                            "{fps} fps = {us} µs per frame is outside {FRAME_DURATION_LIMITS} \
                             {}..={} µs",
                            super::fmt_num(c.min),
                            super::fmt_num(c.max)
                        ),
                    });
                }
                frame_duration = Some((c.id, us));
                interval = Some(FrameInterval::from_fps(fps));
            }
            None => adjustments.push(format!(
                "asked for {fps} fps; this camera has no {FRAME_DURATION_LIMITS} control, it \
                 runs at its own rate"
            )),
        }
    }
    if status == ConfigStatus::Adjusted && adjustments.is_empty() {
        adjustments.push("libcamera adjusted the configuration (no field fovea set)".into());
    }
    for a in &adjustments {
        tracing::warn!("{device}: {a}");
    }
    active
        .configure(&mut config)
        .map_err(|e| lc_err(&device, "Camera::configure", e))?;
    let stream = config
        .get(0)
        .and_then(|sc| sc.stream())
        .ok_or_else(|| neg("the configured stream has no handle".into()))?;
    let mut alloc = FrameBufferAllocator::new(&active);
    let fbs = alloc
        .alloc(&stream)
        .map_err(|e| lc_err(&device, "FrameBufferAllocator::allocate", e))?;
    let mut requests = Vec::with_capacity(fbs.len());
    for (i, fb) in fbs.into_iter().enumerate() {
        let mapped = guarded("mmap", || Buf::new(fb))
            .and_then(|r| r.map_err(|e| io::Error::other(e.to_string())))
            .map_err(|source| SourceError::Io {
                device: device.clone(),
                op: "map a frame buffer".into(),
                source,
            })?;
        let mut req = active
            .create_request(Some(i as u64))
            .ok_or_else(|| neg("libcamera could not create a request".into()))?;
        req.add_buffer(&stream, mapped)
            .map_err(|e| lc_err(&device, "Request::addBuffer", e))?;
        requests.push(req);
    }
    let cb_events = events.clone();
    active.on_request_completed(move |req| {
        // Only this: the channel holds every request there is, so it never fills; a
        // request that cannot be handed over (the source is gone) is dropped here.
        let _ = cb_events.try_send(Event::Done(req));
    });
    let info = StreamInfo {
        name: cfg.name.clone(),
        format,
        interval,
        device: device.clone(),
        driver: "libcamera".into(),
        card: model(cam),
        bus: id.to_string(),
        calibration: cfg.calibration.clone(),
    };
    let negotiated = Negotiated {
        status,
        adjustments,
        controls: to_set
            .iter()
            .map(|(_, _, a)| (a.driver_name.clone(), a.requested))
            .collect(),
    };
    let devices = system_devices(cam);
    let slot = Slot {
        cam: active,
        id: id.to_string(),
        devices: devices.clone(),
        _alloc: alloc,
        device,
        controls: to_set.iter().map(|(id, v, _)| (*id, *v)).collect(),
        frame_duration,
        events,
    };
    Ok((
        slot,
        Opened {
            slot: 0,
            devices,
            info,
            stream,
            requests,
            negotiated,
        },
    ))
}

/// Every camera libcamera lists, with formats and controls (`fovea devices`).
pub fn list_cameras() -> Result<Vec<CameraListing>, SourceError> {
    let s = service()?;
    s.call("libcamera", "list cameras", OPEN_TIMEOUT, Cmd::List)?
}

/// The request queue of one source, as [`capture_next`] sees it.
struct LcQueue {
    service: Arc<Service>,
    slot: u64,
    stream: Stream,
    events: Receiver<Event>,
    /// Requests handed out by `dequeue`, by cookie, until `queue` gives them back.
    held: Vec<Option<Request>>,
    /// Requests not queued (before start, after stop).
    idle: Vec<Request>,
    /// A multi-plane frame, made contiguous.
    scratch: Vec<u8>,
    multi: bool,
    /// Bytes of one frame (0: compressed, whatever the buffer says).
    frame_len: usize,
}

impl LcQueue {
    /// Move every finished request waiting in the channel to `idle`.
    fn drain(&mut self) {
        loop {
            match self.events.try_recv() {
                Ok(Event::Done(r)) => self.idle.push(r),
                Ok(Event::QueueFailed(_)) => {}
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
    }

    fn all_requests(&mut self) -> Vec<Request> {
        self.drain();
        let mut all: Vec<Request> = self.idle.drain(..).collect();
        all.extend(self.held.iter_mut().filter_map(Option::take));
        all
    }
}

fn timed_out() -> io::Error {
    io::Error::new(io::ErrorKind::TimedOut, "no frame")
}

impl BufferQueue for LcQueue {
    fn dequeue(&mut self, timeout: Duration) -> io::Result<Dequeued> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let req = match self.events.recv_timeout(left) {
                Ok(Event::Done(r)) => r,
                Ok(Event::QueueFailed(e)) => return Err(e),
                Err(RecvTimeoutError::Timeout) => return Err(timed_out()),
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(io::Error::from_raw_os_error(libc::ENODEV))
                }
            };
            let status = guarded("Request::status", || req.status()).ok();
            if status == Some(RequestStatus::Cancelled) {
                self.idle.push(req);
                continue;
            }
            let index = usize::try_from(req.cookie()).unwrap_or(usize::MAX);
            let meta = req.buffer::<Buf>(&self.stream).and_then(|b| {
                guarded("FrameBuffer::metadata", || {
                    b.metadata().map(|m| {
                        let used: Vec<usize> = m
                            .planes()
                            .into_iter()
                            .map(|p| p.bytes_used as usize)
                            .collect();
                        (m.status(), m.sequence(), m.timestamp(), used)
                    })
                })
                .ok()
                .flatten()
            });
            let Some(slot) = self.held.get_mut(index) else {
                // Not one of ours: give it back to the camera.
                self.idle.push(req);
                continue;
            };
            let (error, sequence, ts, used) = match meta {
                Some((st, seq, ts, used)) => (
                    st != libcamera::framebuffer::FrameMetadataStatus::Success
                        || status != Some(RequestStatus::Complete),
                    seq,
                    ts,
                    used,
                ),
                None => (true, 0, 0, Vec::new()),
            };
            let now = monotonic_now_ns();
            let timestamp_ns = (ts != 0 && ts.abs_diff(now) < CLOCK_SLACK_NS).then_some(ts);
            let mut bytesused: usize = used.iter().sum();
            if self.multi && !error {
                self.scratch.clear();
                if let Some(b) = req.buffer::<Buf>(&self.stream) {
                    for (plane, n) in b.data().iter().zip(&used) {
                        self.scratch
                            .extend_from_slice(plane.get(..*n).unwrap_or(plane));
                    }
                }
                bytesused = self.scratch.len();
            }
            if self.frame_len > 0 {
                bytesused = bytesused.min(self.frame_len);
            }
            *slot = Some(req);
            return Ok(Dequeued {
                index,
                bytesused,
                error,
                sequence,
                timestamp_ns,
            });
        }
    }

    fn bytes(&self, d: &Dequeued) -> &[u8] {
        if self.multi {
            return self.scratch.get(..d.bytesused).unwrap_or(&self.scratch);
        }
        self.held
            .get(d.index)
            .and_then(Option::as_ref)
            .and_then(|r| r.buffer::<Buf>(&self.stream))
            .and_then(|b| b.data().first().copied())
            .map(|p| p.get(..d.bytesused).unwrap_or(p))
            .unwrap_or(&[])
    }

    fn queue(&mut self, index: usize) -> io::Result<()> {
        let Some(mut req) = self.held.get_mut(index).and_then(Option::take) else {
            return Ok(());
        };
        req.reuse(ReuseFlag::REUSE_BUFFERS);
        self.service
            .tx
            .send_timeout(
                Cmd::Queue {
                    slot: self.slot,
                    request: req,
                },
                CALL_TIMEOUT,
            )
            .map_err(|_| io::Error::from_raw_os_error(libc::ENODEV))
    }
}

/// A libcamera camera in this process, as a [`FrameSource`] (see the [module docs](super)
/// for what it guarantees). What a worker process runs.
pub struct InProcessSource {
    queue: LcQueue,
    info: StreamInfo,
    cfg: CaptureConfig,
    state: CaptureState,
    negotiated: Negotiated,
    streaming: bool,
    /// The char devices the camera runs on: one gone is an unplug.
    devices: Vec<u64>,
}

impl std::fmt::Debug for InProcessSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessSource")
            .field("stream", &self.info)
            .field("streaming", &self.streaming)
            .finish()
    }
}

impl InProcessSource {
    /// Open `camera` and configure it for `cfg` (checked first); streaming starts on
    /// [`FrameSource::start`] or the first `next_frame`.
    pub fn open(camera: &CameraRef, cfg: &CaptureConfig) -> Result<InProcessSource, SourceError> {
        let device = device_name(camera);
        cfg.validate(&device)?;
        let service = service()?;
        // Room for every request this camera will have, plus a queue failure.
        let (events_tx, events) = bounded(super::super::MAX_BUFFERS as usize + 2);
        let cfg2 = cfg.clone();
        let cam2 = camera.clone();
        let opened = service.call(&device, "open", OPEN_TIMEOUT, move |reply| Cmd::Open {
            camera: cam2,
            cfg: cfg2,
            events: events_tx,
            reply,
        })??;
        let n = opened.requests.len();
        let multi = opened
            .requests
            .first()
            .and_then(|r| r.buffer::<Buf>(&opened.stream))
            .is_some_and(|b| b.data().len() > 1);
        let frame_len = opened.info.format.frame_len().unwrap_or(0);
        Ok(InProcessSource {
            queue: LcQueue {
                service,
                slot: opened.slot,
                stream: opened.stream,
                events,
                held: (0..n).map(|_| None).collect(),
                idle: opened.requests,
                scratch: Vec::new(),
                multi,
                frame_len,
            },
            info: opened.info,
            cfg: cfg.clone(),
            state: CaptureState::new(),
            negotiated: opened.negotiated,
            streaming: false,
            devices: opened.devices,
        })
    }

    /// libcamera's verdict on the configuration, its adjustments and the controls set.
    pub fn negotiated(&self) -> &Negotiated {
        &self.negotiated
    }
}

impl FrameSource for InProcessSource {
    fn stream(&self) -> &StreamInfo {
        &self.info
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.streaming {
            return Ok(());
        }
        let mut requests = self.queue.all_requests();
        for r in &mut requests {
            // Cancelled by the last stop (or never queued): libcamera takes a request
            // again only once it is reset.
            r.reuse(ReuseFlag::REUSE_BUFFERS);
        }
        let slot = self.queue.slot;
        self.queue
            .service
            .call(&self.info.device, "start", CALL_TIMEOUT, move |reply| {
                Cmd::Start {
                    slot,
                    requests,
                    reply,
                }
            })??;
        self.streaming = true;
        self.state.last_frame = Instant::now();
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        if !self.streaming {
            return Ok(());
        }
        self.streaming = false;
        let slot = self.queue.slot;
        self.queue
            .service
            .call(&self.info.device, "stop", CALL_TIMEOUT, move |reply| {
                Cmd::Stop { slot, reply }
            })??;
        // libcamera has cancelled (and handed back) every queued request by now.
        self.queue.drain();
        Ok(())
    }

    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        self.start()?;
        let disconnect_after = Duration::from_millis(self.cfg.disconnect_after_ms);
        match capture_next(
            &mut self.queue,
            &mut self.state,
            &self.info,
            pool,
            timeout,
            disconnect_after,
        ) {
            // A timeout on a camera whose device has gone is the unplug, now (not after
            // `disconnect_after_ms` of silence).
            Err(SourceError::Timeout { .. }) if unplugged(&self.devices) => {
                Err(SourceError::Disconnected {
                    device: self.info.device.clone(),
                    reason: "the camera's device is gone (unplugged or its driver unbound)".into(),
                })
            }
            r => r,
        }
    }

    fn stats(&self) -> SourceStats {
        self.state.stats
    }
}

impl Drop for InProcessSource {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            tracing::debug!(
                "{}: stop on close: {}",
                self.info.device,
                crate::error::Chain(&e)
            );
        }
        let requests = self.queue.all_requests();
        let slot = self.queue.slot;
        let _ = self
            .queue
            .service
            .call(&self.info.device, "close", CALL_TIMEOUT, move |reply| {
                Cmd::Close {
                    slot,
                    requests,
                    reply,
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::{major_minor, unplugged};

    /// glibc's `makedev`, the inverse of `major_minor`.
    fn makedev(maj: u64, min: u64) -> u64 {
        ((maj & 0xffff_f000) << 32)
            | ((maj & 0xfff) << 8)
            | ((min & 0xffff_ff00) << 12)
            | (min & 0xff)
    }

    #[test]
    fn device_numbers_decode_as_glibc_encodes_them() {
        for (maj, min) in [(1, 3), (81, 0), (81, 257), (511, 70_000), (4095, 1 << 19)] {
            assert_eq!(major_minor(makedev(maj, min)), (maj, min));
        }
        assert_eq!(major_minor(0x103), (1, 3)); // /dev/null's st_rdev
    }

    #[test]
    fn a_device_is_unplugged_when_its_sys_dev_char_entry_is_gone() {
        // /dev/null (1:3) is on every Linux; major 4000 is not allocated to anything.
        assert!(!unplugged(&[makedev(1, 3)]));
        assert!(unplugged(&[makedev(1, 3), makedev(4000, 77)]));
        assert!(!unplugged(&[]), "no SystemDevices: never called unplugged");
    }
}
