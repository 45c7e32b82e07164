//! The real V4L2 device (crate `v4l` for queries and controls) and [`V4l2Source`], whose
//! mmap streaming fovea does itself: the crate's `mmap::Stream` re-queues a buffer that is
//! still queued after a dequeue timeout (wedging the stream with EINVAL) and panics in
//! `Drop` when `VIDIOC_STREAMOFF` fails. Calls into `v4l` that `unwrap` on driver data
//! (control types, non-UTF-8 names, menu steps) run under `catch_unwind`, so an odd driver
//! is an error, not a crash.
//!
//! Exercised against a real kernel driver, `vivid`, in a VM on every test run
//! (`tests/v4l2_vivid.rs`, `tests/vm/`).

use super::{
    describe, BufferQueue, Capture, CaptureConfig, ControlDesc, ControlKind, Dequeued, Device,
    DeviceCaps, DeviceListing, DeviceRef, FormatDesc, IntervalRange, SizeRange, StreamingDevice,
};
use crate::frame::{FourCc, Frame, FrameFormat, FramePool};
use crate::source::{FrameInterval, FrameSource, SourceError, SourceStats, StreamInfo};
use std::io;
use std::os::raw::c_void;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Duration;
use v4l::video::Capture as _;

/// Run a `v4l` call that may panic on unexpected driver data.
fn guarded<T>(what: &str, f: impl FnOnce() -> io::Result<T>) -> io::Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(_) => Err(io::Error::other(format!(
            "{what}: the v4l crate panicked on this driver's answer"
        ))),
    }
}

fn fraction(f: v4l::Fraction) -> FrameInterval {
    FrameInterval {
        numerator: f.numerator,
        denominator: f.denominator,
    }
}

/// The VIDIOC_S_FMT request for `want`, starting from the device's current format. Row
/// padding and buffer size are left to the driver (0): V4L2 lets an application ask for
/// a larger `bytesperline`, and drivers that honour it (vivid does) would otherwise keep
/// the previous format's stride, e.g. 1920 bytes per row for 640-pixel GREY after RGB24.
fn format_request(current: v4l::Format, want: &FrameFormat) -> v4l::Format {
    let mut f = current;
    f.width = want.width;
    f.height = want.height;
    f.fourcc = v4l::FourCC::new(&want.fourcc.0);
    f.stride = 0;
    f.size = 0;
    f
}

/// A `v4l::Device` behind fovea's [`Device`] trait.
pub(crate) struct V4l2Device {
    path: String,
    dev: v4l::Device,
}

impl V4l2Device {
    pub(crate) fn open(path: &Path) -> io::Result<V4l2Device> {
        let dev = guarded("open", || v4l::Device::with_path(path))?;
        Ok(V4l2Device {
            path: path.display().to_string(),
            dev,
        })
    }

    fn fd(&self) -> i32 {
        self.dev.handle().fd()
    }
}

impl Device for V4l2Device {
    fn path(&self) -> String {
        self.path.clone()
    }

    fn caps(&self) -> io::Result<DeviceCaps> {
        let c = guarded("VIDIOC_QUERYCAP", || self.dev.query_caps())?;
        use v4l::capability::Flags;
        Ok(DeviceCaps {
            driver: c.driver,
            card: c.card,
            bus: c.bus,
            capture: c.capabilities.contains(Flags::VIDEO_CAPTURE),
            streaming: c.capabilities.contains(Flags::STREAMING),
        })
    }

    fn formats(&self) -> io::Result<Vec<FormatDesc>> {
        let f = guarded("VIDIOC_ENUM_FMT", || self.dev.enum_formats())?;
        Ok(f.into_iter()
            .map(|d| FormatDesc {
                fourcc: FourCc(d.fourcc.repr),
                description: d.description,
            })
            .collect())
    }

    fn sizes(&self, fourcc: FourCc) -> io::Result<Vec<SizeRange>> {
        use v4l::framesize::FrameSizeEnum;
        let s = guarded("VIDIOC_ENUM_FRAMESIZES", || {
            self.dev.enum_framesizes(v4l::FourCC::new(&fourcc.0))
        })?;
        Ok(s.into_iter()
            .map(|s| match s.size {
                FrameSizeEnum::Discrete(d) => SizeRange::Discrete {
                    width: d.width,
                    height: d.height,
                },
                FrameSizeEnum::Stepwise(s) => SizeRange::Stepwise {
                    min_width: s.min_width,
                    max_width: s.max_width,
                    step_width: s.step_width,
                    min_height: s.min_height,
                    max_height: s.max_height,
                    step_height: s.step_height,
                },
            })
            .collect())
    }

    fn intervals(&self, fourcc: FourCc, width: u32, height: u32) -> io::Result<Vec<IntervalRange>> {
        use v4l::frameinterval::FrameIntervalEnum;
        let i = guarded("VIDIOC_ENUM_FRAMEINTERVALS", || {
            self.dev
                .enum_frameintervals(v4l::FourCC::new(&fourcc.0), width, height)
        })?;
        Ok(i.into_iter()
            .map(|i| match i.interval {
                FrameIntervalEnum::Discrete(f) => IntervalRange::Discrete(fraction(f)),
                FrameIntervalEnum::Stepwise(s) => IntervalRange::Stepwise {
                    min: fraction(s.min),
                    max: fraction(s.max),
                },
            })
            .collect())
    }

    fn set_format(&mut self, want: FrameFormat) -> io::Result<FrameFormat> {
        let got = guarded("VIDIOC_S_FMT", || {
            let f = format_request(self.dev.format()?, &want);
            self.dev.set_format(&f)
        })?;
        Ok(FrameFormat {
            fourcc: FourCc(got.fourcc.repr),
            width: got.width,
            height: got.height,
            stride: got.stride,
        })
    }

    fn format(&self) -> io::Result<FrameFormat> {
        let f = guarded("VIDIOC_G_FMT", || self.dev.format())?;
        Ok(FrameFormat {
            fourcc: FourCc(f.fourcc.repr),
            width: f.width,
            height: f.height,
            stride: f.stride,
        })
    }

    fn set_interval(&mut self, want: FrameInterval) -> io::Result<FrameInterval> {
        let p = guarded("VIDIOC_S_PARM", || {
            self.dev
                .set_params(&v4l::video::capture::Parameters::new(v4l::Fraction::new(
                    want.numerator,
                    want.denominator,
                )))
        })?;
        Ok(fraction(p.interval))
    }

    fn interval(&self) -> io::Result<Option<FrameInterval>> {
        let p = guarded("VIDIOC_G_PARM", || self.dev.params())?;
        let i = fraction(p.interval);
        Ok((i.numerator != 0 && i.denominator != 0).then_some(i))
    }

    fn controls(&self) -> io::Result<Vec<ControlDesc>> {
        use v4l::control::{Flags, MenuItem, Type};
        let cs = guarded("VIDIOC_QUERY_EXT_CTRL", || self.dev.query_controls())?;
        Ok(cs
            .into_iter()
            .filter(|c| c.typ != Type::CtrlClass && !c.flags.contains(Flags::DISABLED))
            .map(|c| ControlDesc {
                id: c.id,
                name: c.name,
                kind: match c.typ {
                    Type::Integer | Type::Integer64 => ControlKind::Integer,
                    Type::Boolean => ControlKind::Boolean,
                    Type::Menu | Type::IntegerMenu => ControlKind::Menu,
                    _ => ControlKind::Other,
                },
                minimum: c.minimum,
                maximum: c.maximum,
                step: c.step,
                default: c.default,
                menu: c
                    .items
                    .unwrap_or_default()
                    .into_iter()
                    .map(|(i, item)| {
                        let label = match item {
                            MenuItem::Name(n) => n,
                            MenuItem::Value(v) => v.to_string(),
                        };
                        (i64::from(i), label)
                    })
                    .collect(),
                read_only: c.flags.contains(Flags::READ_ONLY),
                inactive: c.flags.contains(Flags::INACTIVE),
            })
            .collect())
    }

    fn control(&self, id: u32) -> io::Result<i64> {
        use v4l::control::Value;
        let c = guarded("VIDIOC_G_CTRL", || self.dev.control(id))?;
        Ok(match c.value {
            Value::Integer(i) => i,
            Value::Boolean(b) => i64::from(b),
            _ => 0,
        })
    }

    fn set_control(&mut self, id: u32, value: i64) -> io::Result<()> {
        guarded("VIDIOC_S_CTRL", || {
            self.dev.set_control(v4l::Control {
                id,
                value: v4l::control::Value::Integer(value),
            })
        })
    }
}

/// mmap streaming buffers, managed directly: queue all, STREAMON, poll + DQBUF with a
/// timeout, QBUF after copying. `Drop` stops the stream and unmaps, ignoring errors (a
/// vanished device cannot be stopped, and that is fine).
pub(crate) struct MmapStream {
    fd: i32,
    bufs: Vec<(*mut u8, usize)>,
    streaming: bool,
}

// SAFETY: the mapped buffers belong to this stream alone; it is used by one thread at a time.
unsafe impl Send for MmapStream {}

const BUF_TYPE: u32 = v4l::buffer::Type::VideoCapture as u32;
const MEMORY: u32 = v4l::memory::Memory::Mmap as u32;

fn buffer_desc(index: u32) -> v4l::v4l_sys::v4l2_buffer {
    // SAFETY: v4l2_buffer is plain data; all-zero is a valid value.
    let mut b: v4l::v4l_sys::v4l2_buffer = unsafe { std::mem::zeroed() };
    b.type_ = BUF_TYPE;
    b.memory = MEMORY;
    b.index = index;
    b
}

fn ioctl<T>(fd: i32, request: v4l::v4l2::vidioc::_IOC_TYPE, arg: &mut T) -> io::Result<()> {
    // SAFETY: `arg` is the struct `request` expects, valid for the call's duration.
    unsafe { v4l::v4l2::ioctl(fd, request, arg as *mut T as *mut c_void) }
}

impl MmapStream {
    fn new(fd: i32, count: u32) -> io::Result<MmapStream> {
        use v4l::v4l2::vidioc::*;
        // SAFETY: plain data.
        let mut req: v4l::v4l_sys::v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.count = count;
        req.type_ = BUF_TYPE;
        req.memory = MEMORY;
        ioctl(fd, VIDIOC_REQBUFS, &mut req)?;
        let mut s = MmapStream {
            fd,
            bufs: Vec::new(),
            streaming: false,
        };
        for i in 0..req.count {
            let mut b = buffer_desc(i);
            ioctl(fd, VIDIOC_QUERYBUF, &mut b)?;
            // SAFETY: mapping the driver's buffer `i` at the offset it reported.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    b.length as usize,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    fd,
                    libc::off_t::from(b.m.offset),
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(io::Error::last_os_error());
            }
            s.bufs.push((ptr as *mut u8, b.length as usize));
        }
        if s.bufs.is_empty() {
            return Err(io::Error::other("driver granted no buffers"));
        }
        for i in 0..s.bufs.len() {
            BufferQueue::queue(&mut s, i)?;
        }
        let mut t = BUF_TYPE;
        ioctl(fd, VIDIOC_STREAMON, &mut t)?;
        s.streaming = true;
        Ok(s)
    }
}

impl BufferQueue for MmapStream {
    fn queue(&mut self, index: usize) -> io::Result<()> {
        let mut b = buffer_desc(index as u32);
        ioctl(self.fd, v4l::v4l2::vidioc::VIDIOC_QBUF, &mut b)
    }

    fn dequeue(&mut self, timeout: Duration) -> io::Result<Dequeued> {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
        // SAFETY: one valid pollfd.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        if n == 0 {
            return Err(io::Error::from(io::ErrorKind::TimedOut));
        }
        let mut b = buffer_desc(0);
        // After POLLERR / POLLHUP, DQBUF reports why (ENODEV when unplugged).
        ioctl(self.fd, v4l::v4l2::vidioc::VIDIOC_DQBUF, &mut b)?;
        let index = b.index as usize;
        let Some(&(_, len)) = self.bufs.get(index) else {
            return Err(io::Error::other(format!(
                "driver returned buffer index {index}"
            )));
        };
        let used = b.bytesused as usize;
        Ok(Dequeued {
            index,
            bytesused: if used == 0 || used > len { len } else { used },
            error: b.flags & v4l::v4l_sys::V4L2_BUF_FLAG_ERROR != 0,
            sequence: b.sequence,
            timestamp_ns: {
                use v4l::v4l_sys::{
                    V4L2_BUF_FLAG_TIMESTAMP_MASK, V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC,
                };
                let monotonic =
                    b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
                monotonic.then(|| {
                    (b.timestamp.tv_sec as u64)
                        .saturating_mul(1_000_000_000)
                        .saturating_add(b.timestamp.tv_usec as u64 * 1000)
                })
            },
        })
    }

    fn bytes(&self, d: &Dequeued) -> &[u8] {
        let (ptr, _) = self.bufs[d.index];
        // SAFETY: buffer `index` is dequeued (the driver is not writing it) and mapped for
        // `len >= bytesused` bytes until Drop.
        unsafe { std::slice::from_raw_parts(ptr, d.bytesused) }
    }
}

impl Drop for MmapStream {
    fn drop(&mut self) {
        use v4l::v4l2::vidioc::*;
        if self.streaming {
            let mut t = BUF_TYPE;
            let _ = ioctl(self.fd, VIDIOC_STREAMOFF, &mut t);
        }
        for &(ptr, len) in &self.bufs {
            // SAFETY: unmapping exactly what new() mapped.
            unsafe {
                libc::munmap(ptr as *mut c_void, len);
            }
        }
        // SAFETY: plain data.
        let mut req: v4l::v4l_sys::v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.type_ = BUF_TYPE;
        req.memory = MEMORY;
        let _ = ioctl(self.fd, VIDIOC_REQBUFS, &mut req);
    }
}

/// A V4L2 camera as a [`FrameSource`]: a [`Capture`] over the real device.
pub struct V4l2Source(Capture<V4l2Device>);

impl std::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("V4l2Source").field(&self.0).finish()
    }
}

impl V4l2Source {
    /// Open, negotiate and apply controls. Streaming starts on [`FrameSource::start`] or
    /// the first `next_frame`.
    pub fn open(dev: &DeviceRef, cfg: &CaptureConfig) -> Result<V4l2Source, SourceError> {
        let path = dev.path();
        let shown = path.display().to_string();
        cfg.validate(&shown)?;
        let device = V4l2Device::open(&path).map_err(|e| open_error(&shown, e))?;
        Ok(V4l2Source(Capture::new(device, cfg)?))
    }
}

impl StreamingDevice for V4l2Device {
    type Queue = MmapStream;

    fn start_streaming(&mut self, buffers: u32) -> io::Result<MmapStream> {
        MmapStream::new(self.fd(), buffers)
    }
}

/// Why opening a device node failed. No node (ENOENT) and a node whose device has gone
/// (ENODEV: the kernel unregistered it, as after an unplug, while someone still holds it
/// open; vivid's `disconnect` does the same) are both [`SourceError::Disconnected`], so the
/// pipeline keeps retrying; anything else (EACCES, EBUSY, …) is an I/O error.
fn open_error(device: &str, source: io::Error) -> SourceError {
    if source.kind() == io::ErrorKind::NotFound {
        return SourceError::Disconnected {
            device: device.to_string(),
            reason: "no such device node (unplugged? run `fovea devices`)".into(),
        };
    }
    if source.raw_os_error() == Some(libc::ENODEV) {
        return SourceError::Disconnected {
            device: device.to_string(),
            reason: format!("open: {source} (the device is gone; its node not yet removed)"),
        };
    }
    SourceError::Io {
        device: device.to_string(),
        op: "open".into(),
        source,
    }
}

impl FrameSource for V4l2Source {
    fn stream(&self) -> &StreamInfo {
        self.0.stream()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        self.0.start()
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.0.stop()
    }
    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        self.0.next_frame(pool, timeout)
    }
    fn stats(&self) -> SourceStats {
        self.0.stats()
    }
}

/// Every V4L2 capture device, described (`fovea devices`). Nodes that are not capture
/// devices (metadata nodes of UVC cameras, encoders) are left out; nodes that cannot be
/// opened are reported as errors beside the listing.
pub fn list_devices() -> (Vec<DeviceListing>, Vec<(PathBuf, String)>) {
    let mut nodes: Vec<(u32, PathBuf)> = std::fs::read_dir("/dev")
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let n = name.strip_prefix("video")?.parse::<u32>().ok()?;
                    Some((n, e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    nodes.sort();
    let mut found = Vec::new();
    let mut errors = Vec::new();
    for (_, path) in nodes {
        match V4l2Device::open(&path) {
            Ok(dev) => match describe(&dev) {
                Ok(l) if l.caps.capture => found.push(l),
                Ok(_) => {}
                Err(e) => errors.push((path, crate::error::Chain(&e).to_string())),
            },
            Err(e) => errors.push((path, crate::error::Chain(&e).to_string())),
        }
    }
    (found, errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_requests_leave_stride_and_size_to_the_driver() {
        // The device's current format: RGB24 640x480, 1920 bytes per row.
        let current = v4l::Format::new(640, 480, v4l::FourCC::new(b"RGB3"));
        let mut current = current;
        current.stride = 1920;
        current.size = 1920 * 480;
        let f = format_request(current, &FrameFormat::packed(FourCc::GREY, 320, 240));
        assert_eq!((f.width, f.height), (320, 240));
        assert_eq!(f.fourcc, v4l::FourCC::new(b"GREY"));
        assert_eq!((f.stride, f.size), (0, 0));
    }

    #[test]
    fn open_errors_for_vanished_devices_are_disconnects() {
        let e = |code| open_error("/dev/video0", io::Error::from_raw_os_error(code));
        assert!(matches!(e(libc::ENOENT), SourceError::Disconnected { .. }));
        // vivid after `disconnect`, or a camera unplugged while another process holds it.
        assert!(matches!(e(libc::ENODEV), SourceError::Disconnected { .. }));
        assert!(matches!(e(libc::EACCES), SourceError::Io { .. }));
        assert!(matches!(e(libc::EBUSY), SourceError::Io { .. }));
    }
}
