//! libcamera capture in a worker process (compiled with or without the `libcamera` feature,
//! so the proxy and the worker loop are unit-tested on any host).
//!
//! Why a process: libcamera 0.3 *aborts the process* when a camera whose device has gone
//! (vimc unbound, any CSI/platform handler) is stopped, and a camera id registered twice in
//! one `CameraManager` is fatal too, so a camera unplugged in a process can never be
//! reopened in it. As camera HALs do, each opened camera runs in a child process: the
//! `fovea` binary (or the program `FOVEA_LIBCAMERA_WORKER` names) re-executed with the
//! argument [`WORKER_ARG`], which [`super::run_worker_if_requested`] recognises first thing
//! in `main`. [`WorkerSource`] is the [`FrameSource`] that talks to it.
//!
//! - When the worker reports the device gone (or dies: an abort, a segfault, killed), the
//!   proxy returns [`SourceError::Disconnected`] (with the worker's exit status when it
//!   died); the worker `_exit`s without stopping the camera (no destructors, so no abort),
//!   and the pipeline's reconnect opens a fresh worker with a fresh `CameraManager`.
//! - Everything is bounded: replies are awaited with `poll(2)` against the caller's
//!   deadline (`next_frame` never waits longer than its timeout; a reply that comes later
//!   is taken by the next call), opening within 30 s, start/stop/close within 10 s (the
//!   in-process source's bounds). A worker that does not answer within its bound is killed
//!   and the source is `Disconnected`.
//! - Drop asks the worker to close (it stops and releases the camera), kills it if it has
//!   not exited within the bound, and always reaps it. A worker whose parent died sees the
//!   end of its stdin (or a broken pipe on its stdout) and exits.
//!
//! The worker's stdout carries only the protocol ([`super::wire`]); libcamera's log goes to
//! its stderr, which it shares with the parent.

use super::wire::{self, ErrorMsg, Reply, Request, Stats, WireError, PREFIX_LEN};
use super::{device_name, CameraRef, Negotiated};
use crate::frame::{Frame, FramePool, PooledBuf};
use crate::source::{CaptureConfig, FrameSource, SourceError, SourceStats, StreamInfo};
use std::ffi::OsString;
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, AsRawFd, RawFd};
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The argument that makes a program that calls [`super::run_worker_if_requested`] a
/// worker. A dashed option, so a program that does not (a test harness, say) refuses it
/// at once instead of doing its own work.
pub const WORKER_ARG: &str = "--fovea-libcamera-worker";
/// The environment variable naming the worker program (default: the current executable).
pub const WORKER_ENV: &str = "FOVEA_LIBCAMERA_WORKER";

/// Starting the worker and opening the camera (libcamera enumerates media devices and loads
/// IPA modules: seconds under an emulator). The in-process source's bound.
pub const OPEN_TIMEOUT: Duration = Duration::from_secs(30);
/// Start, stop, close.
pub const CALL_TIMEOUT: Duration = Duration::from_secs(10);
/// How long an exiting worker gets before it is killed, and a killed one before it is left
/// to a reaper thread.
const EXIT_GRACE: Duration = Duration::from_secs(2);
/// The worker's wait for a frame is this much shorter than the caller's (at most), so its
/// "no frame" usually arrives within the caller's timeout.
const NEXT_MARGIN: Duration = Duration::from_millis(5);

/// The worker program: `$FOVEA_LIBCAMERA_WORKER` when set and not empty, else the current
/// executable.
pub fn worker_program() -> Result<PathBuf, SourceError> {
    match std::env::var_os(WORKER_ENV).filter(|v| !v.is_empty()) {
        Some(p) => Ok(PathBuf::from(p)),
        None => std::env::current_exe().map_err(|source| SourceError::Io {
            device: "libcamera".into(),
            op: format!(
                "find the current executable to run as the libcamera worker (set {WORKER_ENV})"
            ),
            source,
        }),
    }
}

/// `at + d`, or a year past `at` where that does not fit (a timeout of `Duration::MAX`).
fn after(at: Instant, d: Duration) -> Instant {
    at.checked_add(d)
        .or_else(|| at.checked_add(Duration::from_secs(365 * 86_400)))
        .unwrap_or(at)
}

/// The read side of a link to a worker: pollable.
pub trait Inbound: Read + Send {
    /// The descriptor `poll(2)` watches.
    fn raw_fd(&self) -> RawFd;
}

impl Inbound for std::process::ChildStdout {
    fn raw_fd(&self) -> RawFd {
        self.as_fd().as_raw_fd()
    }
}

impl Inbound for std::os::unix::net::UnixStream {
    fn raw_fd(&self) -> RawFd {
        self.as_fd().as_raw_fd()
    }
}

impl Inbound for io::PipeReader {
    fn raw_fd(&self) -> RawFd {
        self.as_fd().as_raw_fd()
    }
}

/// Wait until `fd` is readable (or hung up) or `deadline` passes: `false` on the deadline.
fn wait_readable(fd: RawFd, deadline: Instant) -> io::Result<bool> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        // Rounded up, so a sub-millisecond remainder is waited for, not spun on.
        let ms = i32::try_from(left.as_micros().div_ceil(1000)).unwrap_or(i32::MAX);
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid, initialised pollfd and a count of 1.
        let r = unsafe { libc::poll(&mut p, 1, ms) };
        if r < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        if r > 0 {
            // Readable, or hung up / in error: the read says which.
            return Ok(true);
        }
        if Instant::now() >= deadline {
            return Ok(false);
        }
    }
}

/// How a partial read ended.
enum Step {
    /// The buffer is full.
    Full,
    /// The deadline passed first.
    Deadline,
    /// The stream ended first.
    Eof,
}

/// Fill `buf[*have..]` from `rx`, polling against `deadline`.
fn fill(
    rx: &mut dyn Inbound,
    buf: &mut [u8],
    have: &mut usize,
    deadline: Instant,
) -> io::Result<Step> {
    while let Some(rest) = buf.get_mut(*have..).filter(|r| !r.is_empty()) {
        if !wait_readable(rx.raw_fd(), deadline)? {
            return Ok(Step::Deadline);
        }
        match rx.read(rest) {
            Ok(0) => return Ok(Step::Eof),
            Ok(n) => *have += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e),
        }
    }
    Ok(Step::Full)
}

/// A reply being read, across calls (a deadline may pass in the middle of one).
#[derive(Default)]
struct Incoming {
    prefix: [u8; PREFIX_LEN],
    have_prefix: usize,
    lens: Option<(usize, usize)>,
    header: Vec<u8>,
    have_header: usize,
    reply: Option<Reply>,
    body: Option<PooledBuf>,
    have_body: usize,
}

/// Why reading a reply stopped.
enum ReadFail {
    /// The deadline passed (the partial reply is kept).
    Deadline,
    /// The stream ended (the worker closed its stdout or died): where it was.
    Eof(String),
    /// Garbage, or a read error.
    Wire(WireError),
}

impl Incoming {
    /// Where in a message the stream is, for a message about its end.
    fn position(&self) -> String {
        match (self.lens, &self.reply) {
            (None, _) if self.have_prefix == 0 => "between messages".into(),
            (None, _) => format!(
                "inside a message prefix ({} of {PREFIX_LEN} bytes)",
                self.have_prefix
            ),
            (Some((h, _)), None) => format!(
                "inside a message header ({} of {h} bytes)",
                self.have_header
            ),
            (Some((_, b)), Some(_)) => format!("inside a frame ({} of {b} bytes)", self.have_body),
        }
    }

    /// Read on until one whole reply is in (its body, if any, in a buffer from `pool`).
    fn read(
        &mut self,
        rx: &mut dyn Inbound,
        deadline: Instant,
        pool: &FramePool,
        max_body: usize,
    ) -> Result<(Reply, Option<PooledBuf>), ReadFail> {
        let io = |source| ReadFail::Wire(WireError::Io { op: "read", source });
        let step = |s: Step, me: &Incoming| match s {
            Step::Full => Ok(()),
            Step::Deadline => Err(ReadFail::Deadline),
            Step::Eof => Err(ReadFail::Eof(me.position())),
        };
        if self.lens.is_none() {
            let s = fill(rx, &mut self.prefix, &mut self.have_prefix, deadline).map_err(io)?;
            step(s, self)?;
            let lens = wire::parse_prefix(&self.prefix, max_body).map_err(ReadFail::Wire)?;
            self.header.clear();
            self.header.resize(lens.0, 0);
            self.have_header = 0;
            self.lens = Some(lens);
        }
        let (_, body_len) = self.lens.unwrap_or((0, 0));
        if self.reply.is_none() {
            let s = fill(rx, &mut self.header, &mut self.have_header, deadline).map_err(io)?;
            step(s, self)?;
            let reply: Reply = wire::parse_header(&self.header, "reply").map_err(ReadFail::Wire)?;
            if body_len > 0 && !matches!(reply, Reply::Frame { .. }) {
                return Err(ReadFail::Wire(WireError::UnexpectedBody {
                    len: body_len,
                    what: format!("{reply:?}"),
                }));
            }
            if body_len > 0 {
                let mut buf = pool.take(body_len);
                buf.vec_mut().resize(body_len, 0);
                self.body = Some(buf);
                self.have_body = 0;
            }
            self.reply = Some(reply);
        }
        if let Some(buf) = self.body.as_mut() {
            let s = fill(rx, buf.vec_mut(), &mut self.have_body, deadline).map_err(io)?;
            step(s, self)?;
        }
        let reply = self.reply.take();
        let body = self.body.take();
        *self = Incoming::default();
        match reply {
            Some(r) => Ok((r, body)),
            // Unreachable: `reply` was set above.
            None => Err(ReadFail::Wire(WireError::Truncated {
                part: "header",
                got: 0,
                want: 1,
            })),
        }
    }
}

/// The two ends of a link to a worker, and the worker process (none for a worker served
/// in a thread, in tests).
pub struct Link {
    rx: Box<dyn Inbound>,
    tx: Box<dyn Write + Send>,
    child: Option<Child>,
    /// What runs the worker (for messages).
    program: String,
}

impl Link {
    /// Start `program` as a worker: [`WORKER_ARG`] as its argument, its stdin and stdout
    /// piped to this process, its stderr shared with it.
    pub fn spawn(program: &std::path::Path) -> io::Result<Link> {
        let mut child = Command::new(program)
            .arg(WORKER_ARG)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()?;
        let (Some(tx), Some(rx)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(io::Error::other("the worker's pipes were not set up"));
        };
        set_pipe_size(&rx);
        Ok(Link {
            rx: Box::new(rx),
            tx: Box::new(tx),
            child: Some(child),
            program: program.display().to_string(),
        })
    }

    /// A link over a connected stream (a worker served in this process: tests).
    pub fn over(stream: std::os::unix::net::UnixStream, program: &str) -> io::Result<Link> {
        Ok(Link {
            tx: Box::new(stream.try_clone()?),
            rx: Box::new(stream),
            child: None,
            program: program.to_string(),
        })
    }

    /// A link over a pipe from a worker (`rx`) and one to it (`tx`): a worker served in
    /// this process, as a spawned one is (tests, measurements).
    pub fn over_pipes(rx: io::PipeReader, tx: io::PipeWriter, program: &str) -> Link {
        set_pipe_size(&rx);
        Link {
            rx: Box::new(rx),
            tx: Box::new(tx),
            child: None,
            program: program.to_string(),
        }
    }

    fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }
}

/// Frames are large: a 1 MiB pipe (the unprivileged maximum) takes one in fewer wake-ups
/// than the default 64 KiB. Best effort.
fn set_pipe_size(pipe: &impl AsFd) {
    // SAFETY: F_SETPIPE_SZ on a pipe this process owns; no memory is passed.
    let _ = unsafe { libc::fcntl(pipe.as_fd().as_raw_fd(), libc::F_SETPIPE_SZ, 1 << 20) };
}

/// An exit status as the reason names it: `exit status: 3`, `signal: 6 (SIGABRT) (core
/// dumped)`.
fn describe_status(s: &ExitStatus) -> String {
    match s.signal() {
        Some(sig) => {
            let name = match sig {
                libc::SIGABRT => " (SIGABRT)",
                libc::SIGSEGV => " (SIGSEGV)",
                libc::SIGKILL => " (SIGKILL)",
                libc::SIGTERM => " (SIGTERM)",
                libc::SIGBUS => " (SIGBUS)",
                libc::SIGPIPE => " (SIGPIPE)",
                _ => "",
            };
            let core = if s.core_dumped() {
                " (core dumped)"
            } else {
                ""
            };
            format!("signal: {sig}{name}{core}")
        }
        None => format!("exit status: {}", s.code().unwrap_or(-1)),
    }
}

/// Wait (bounded) for `child` to exit, killing it if it does not; its status, described.
/// A child that does not go even when killed (stuck in the kernel) is handed to a thread
/// that reaps it whenever it goes, so it never stays a zombie.
fn reap(mut child: Child, kill_now: bool) -> String {
    let wait = |child: &mut Child, within: Duration| -> Option<ExitStatus> {
        let until = Instant::now() + within;
        loop {
            match child.try_wait() {
                Ok(Some(s)) => return Some(s),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(5)),
                Ok(None) | Err(_) => return None,
            }
        }
    };
    let grace = if kill_now { Duration::ZERO } else { EXIT_GRACE };
    if let Some(s) = wait(&mut child, grace) {
        return describe_status(&s);
    }
    let _ = child.kill();
    match wait(&mut child, EXIT_GRACE) {
        Some(s) => format!("killed: {}", describe_status(&s)),
        None => {
            let pid = child.id();
            let _ = std::thread::Builder::new()
                .name("fovea-reap".into())
                .spawn(move || {
                    let _ = child.wait();
                });
            format!("killed, not yet exited (pid {pid} is reaped when it does)")
        }
    }
}

/// A frame request in flight.
#[derive(Debug, Clone, Copy)]
struct PendingNext {
    sent: Instant,
    timeout: Duration,
    /// The caller stopped waiting for it (and was told `Timeout`).
    abandoned: bool,
}

/// A camera in a worker process, as a [`FrameSource`] (see the [module docs](self)).
pub struct WorkerSource {
    link: Option<Link>,
    /// Why the worker is gone, once it is.
    gone: Option<String>,
    incoming: Incoming,
    info: StreamInfo,
    negotiated: Negotiated,
    /// The worker's counters, from its latest reply.
    stats: SourceStats,
    /// Timeouts the caller saw that the worker did not count (it delivered late).
    extra_timeouts: u64,
    /// Frames the worker delivered that were discarded (in flight at a stop).
    discarded: u64,
    streaming: bool,
    next: Option<PendingNext>,
    /// For bodies read outside `next_frame` (a frame in flight at a stop), dropped at once.
    drain_pool: FramePool,
    max_body: usize,
    pid: Option<u32>,
    /// What runs the worker.
    program: String,
}

impl std::fmt::Debug for WorkerSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerSource")
            .field("stream", &self.info)
            .field("pid", &self.pid)
            .field("streaming", &self.streaming)
            .field("gone", &self.gone)
            .finish()
    }
}

/// The longest frame body a stream may send: its frame size, or for a compressed format 4
/// bytes per pixel.
fn body_bound(info: &StreamInfo) -> usize {
    let f = &info.format;
    f.frame_len()
        .unwrap_or_else(|| {
            (f.width as usize)
                .saturating_mul(f.height as usize)
                .saturating_mul(4)
        })
        .min(wire::MAX_BODY)
}

impl WorkerSource {
    /// Open `camera` in a new worker: [`worker_program`] started with [`WORKER_ARG`].
    pub fn open(camera: &CameraRef, cfg: &CaptureConfig) -> Result<WorkerSource, SourceError> {
        let device = device_name(camera);
        cfg.validate(&device)?;
        let program = worker_program()?;
        let link = Link::spawn(&program).map_err(|source| SourceError::Io {
            device: device.clone(),
            op: format!("start the libcamera worker {}", program.display()),
            source,
        })?;
        WorkerSource::connect(link, camera, cfg)
    }

    /// Open `camera` through a worker already started on `link`: its hello, then `Open`,
    /// within [`OPEN_TIMEOUT`].
    pub fn connect(
        link: Link,
        camera: &CameraRef,
        cfg: &CaptureConfig,
    ) -> Result<WorkerSource, SourceError> {
        let device = device_name(camera);
        cfg.validate(&device)?;
        let pid = link.pid();
        let program = link.program.clone();
        let mut src = WorkerSource {
            link: Some(link),
            gone: None,
            incoming: Incoming::default(),
            info: StreamInfo {
                device: device.clone(),
                driver: "libcamera".into(),
                ..StreamInfo::new(
                    &cfg.name,
                    crate::frame::FrameFormat {
                        fourcc: crate::frame::FourCc::BGR24,
                        width: 0,
                        height: 0,
                        stride: 0,
                    },
                )
            },
            negotiated: Negotiated {
                status: super::ConfigStatus::Invalid,
                adjustments: Vec::new(),
                controls: Vec::new(),
            },
            stats: SourceStats::default(),
            extra_timeouts: 0,
            discarded: 0,
            streaming: false,
            next: None,
            drain_pool: FramePool::new(1),
            max_body: 0,
            pid,
            program,
        };
        let deadline = Instant::now() + OPEN_TIMEOUT;
        match src.read_reply(deadline, None, "say hello") {
            Ok(Reply::Hello { protocol, .. }) if protocol == wire::PROTOCOL => {}
            Ok(other) => {
                return Err(src.fail(
                    format!(
                        "answered {other:?} instead of its hello (protocol {})",
                        wire::PROTOCOL
                    ),
                    true,
                ))
            }
            Err(e) => return Err(src.not_a_worker(e)),
        }
        let open = Request::Open {
            camera: camera.clone(),
            config: cfg.clone(),
        };
        match src.request(&open, "open", deadline)? {
            Reply::Opened { info, negotiated } => {
                src.max_body = body_bound(&info);
                src.info = info;
                // Its adjustments were logged by the worker (on the shared stderr).
                src.negotiated = negotiated;
                Ok(src)
            }
            other => Err(src.unexpected(&other, "open")),
        }
    }

    /// libcamera's verdict on the configuration, its adjustments and the controls set.
    pub fn negotiated(&self) -> &Negotiated {
        &self.negotiated
    }

    /// The worker's process id (none for a worker served in this process).
    pub fn pid(&self) -> Option<u32> {
        self.pid
    }

    fn who(&self) -> String {
        match self.pid {
            Some(pid) => format!("the libcamera worker (pid {pid})"),
            None => format!("the libcamera worker ({})", self.program),
        }
    }

    /// The worker is finished with: reap (killing it first when `kill`), remember why, and
    /// the `Disconnected` error that says so.
    fn fail(&mut self, what: String, kill: bool) -> SourceError {
        let who = self.who();
        let status = self.link.take().and_then(|mut l| {
            drop(l.tx);
            l.child.take().map(|c| reap(c, kill))
        });
        let reason = match status {
            Some(s) => format!("{who} {what} ({s})"),
            None => format!("{who} {what}"),
        };
        self.streaming = false;
        self.next = None;
        self.gone = Some(reason.clone());
        SourceError::Disconnected {
            device: self.info.device.clone(),
            reason,
        }
    }

    /// A first reply that is no hello: the program is probably not a worker.
    fn not_a_worker(&mut self, e: SourceError) -> SourceError {
        let SourceError::Disconnected { reason, .. } = &e else {
            return e;
        };
        let program = &self.program;
        SourceError::Disconnected {
            device: self.info.device.clone(),
            reason: format!(
                "{reason}; is {program} a fovea binary, or a program that calls \
                 fovea::source::libcamera::run_worker_if_requested() first thing? (set \
                 {WORKER_ENV} to the fovea binary otherwise)"
            ),
        }
    }

    fn unexpected(&mut self, reply: &Reply, what: &str) -> SourceError {
        self.fail(format!("answered `{what}` with {reply:?}"), true)
    }

    /// Read the next reply by `deadline` (a body into `pool`, or the drain pool); a
    /// deadline passing is `Ok(None)`.
    fn read_once(
        &mut self,
        deadline: Instant,
        pool: Option<&FramePool>,
    ) -> Result<Option<(Reply, Option<PooledBuf>)>, SourceError> {
        let Some(link) = self.link.as_mut() else {
            return Err(self.gone_error());
        };
        let pool = pool.unwrap_or(&self.drain_pool);
        match self
            .incoming
            .read(link.rx.as_mut(), deadline, pool, self.max_body)
        {
            Ok(r) => Ok(Some(r)),
            Err(ReadFail::Deadline) => Ok(None),
            Err(ReadFail::Eof(at)) => Err(self.fail(format!("ended {at}"), false)),
            Err(ReadFail::Wire(e)) => Err(self.fail(
                format!("sent a garbled message: {}", crate::error::Chain(&e)),
                true,
            )),
        }
    }

    /// Read one reply within `deadline`, or fail (`what` names the call in the error).
    fn read_reply(
        &mut self,
        deadline: Instant,
        pool: Option<&FramePool>,
        what: &str,
    ) -> Result<Reply, SourceError> {
        match self.read_once(deadline, pool)? {
            Some((reply, _)) => Ok(reply),
            None => Err(self.fail(format!("did not {what} in time"), true)),
        }
    }

    fn gone_error(&self) -> SourceError {
        SourceError::Disconnected {
            device: self.info.device.clone(),
            reason: self
                .gone
                .clone()
                .unwrap_or_else(|| "the libcamera worker has gone".into()),
        }
    }

    fn send(&mut self, req: &Request) -> Result<(), SourceError> {
        let Some(link) = self.link.as_mut() else {
            return Err(self.gone_error());
        };
        // Requests are small and at most two are in flight: the pipe never fills.
        match wire::write_message(link.tx.as_mut(), req, &[]) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.fail(
                format!("cannot be sent a request: {}", crate::error::Chain(&e)),
                false,
            )),
        }
    }

    /// The reply to a frame request (the outstanding one) taken as it is: its stats kept,
    /// the frame discarded; `Disconnected` if that was its answer.
    fn settle_next(&mut self, reply: Reply) -> Result<(), SourceError> {
        let pending = self.next.take();
        match reply {
            Reply::Frame { stats, .. } => {
                self.stats = stats.into();
                self.discarded += 1;
                Ok(())
            }
            Reply::Failed { error, stats } => {
                self.stats = stats.into();
                if matches!(error, ErrorMsg::Timeout { .. }) && pending.is_some_and(|p| p.abandoned)
                {
                    self.extra_timeouts = self.extra_timeouts.saturating_sub(1);
                }
                match SourceError::from(error) {
                    e @ SourceError::Disconnected { .. } => Err(self.worker_said(e)),
                    _ => Ok(()),
                }
            }
            other => Err(self.unexpected(&other, "next")),
        }
    }

    /// The worker reported its camera gone: it exits now; reap it.
    fn worker_said(&mut self, e: SourceError) -> SourceError {
        let who = self.who();
        if let Some(mut l) = self.link.take() {
            drop(l.tx);
            if let Some(c) = l.child.take() {
                let status = reap(c, false);
                tracing::debug!("{}: {who} exited: {status}", self.info.device);
            }
        }
        self.streaming = false;
        self.next = None;
        self.gone = Some(match &e {
            SourceError::Disconnected { reason, .. } => reason.clone(),
            other => crate::error::Chain(other).to_string(),
        });
        e
    }

    /// Send a control request and wait (until `deadline`) for its reply, first taking the
    /// reply to a frame request still in flight. A `Failed` reply is its error.
    fn request(
        &mut self,
        req: &Request,
        what: &str,
        deadline: Instant,
    ) -> Result<Reply, SourceError> {
        self.send(req)?;
        if self.next.is_some() {
            let reply = self.read_reply(deadline, None, &format!("answer before `{what}`"))?;
            self.settle_next(reply)?;
        }
        match self.read_reply(deadline, None, &format!("answer `{what}`"))? {
            Reply::Failed { error, stats } => {
                self.stats = stats.into();
                match SourceError::from(error) {
                    e @ SourceError::Disconnected { .. } => Err(self.worker_said(e)),
                    e => Err(e),
                }
            }
            Reply::Done { stats } => {
                self.stats = stats.into();
                Ok(Reply::Done { stats })
            }
            other => Ok(other),
        }
    }

    /// Close the worker (bounded): `Close`, its reply, its exit.
    fn close(&mut self) {
        if self.link.is_none() {
            return;
        }
        let pending = self.next.map_or(Duration::ZERO, |p| {
            after(p.sent, p.timeout).saturating_duration_since(Instant::now())
        });
        let deadline = after(Instant::now(), CALL_TIMEOUT.saturating_add(pending));
        let r = self.request(&Request::Close, "close", deadline);
        match r {
            Ok(Reply::Closed) => {
                if let Some(mut l) = self.link.take() {
                    drop(l.tx);
                    if let Some(c) = l.child.take() {
                        let status = reap(c, false);
                        tracing::debug!("{}: worker closed: {status}", self.info.device);
                    }
                }
            }
            Ok(other) => {
                let e = self.unexpected(&other, "close");
                tracing::warn!("{}", crate::error::Chain(&e));
            }
            Err(e) => tracing::debug!("close: {}", crate::error::Chain(&e)),
        }
        self.gone = Some("the libcamera worker was closed".into());
    }
}

impl FrameSource for WorkerSource {
    fn stream(&self) -> &StreamInfo {
        &self.info
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.streaming {
            return Ok(());
        }
        let deadline = Instant::now() + CALL_TIMEOUT;
        match self.request(&Request::Start, "start", deadline)? {
            Reply::Done { .. } => {
                self.streaming = true;
                Ok(())
            }
            other => Err(self.unexpected(&other, "start")),
        }
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        if !self.streaming || self.link.is_none() {
            return Ok(());
        }
        self.streaming = false;
        let pending = self.next.map_or(Duration::ZERO, |p| {
            after(p.sent, p.timeout).saturating_duration_since(Instant::now())
        });
        let deadline = after(Instant::now(), CALL_TIMEOUT.saturating_add(pending));
        match self.request(&Request::Stop, "stop", deadline)? {
            Reply::Done { .. } => Ok(()),
            other => Err(self.unexpected(&other, "stop")),
        }
    }

    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        let deadline = after(Instant::now(), timeout);
        if self.link.is_none() {
            return Err(self.gone_error());
        }
        self.start()?;
        let timed_out = |me: &mut WorkerSource| SourceError::Timeout {
            source_name: me.info.device.clone(),
            waited: timeout,
        };
        loop {
            if self.next.is_none() {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    self.extra_timeouts += 1;
                    return Err(timed_out(self));
                }
                let worker_wait = left.saturating_sub(NEXT_MARGIN.min(left / 10));
                self.send(&Request::Next {
                    timeout_us: u64::try_from(worker_wait.as_micros()).unwrap_or(u64::MAX),
                })?;
                self.next = Some(PendingNext {
                    sent: Instant::now(),
                    timeout: worker_wait,
                    abandoned: false,
                });
            }
            let Some((reply, body)) = self.read_once(deadline, Some(pool))? else {
                // The caller's time is up; the reply stays in flight for the next call,
                // unless the worker is long past its own bound: then it hangs.
                if let Some(p) = self.next.as_mut() {
                    if p.sent.elapsed() > p.timeout.saturating_add(CALL_TIMEOUT) {
                        let waited = p.sent.elapsed();
                        return Err(self.fail(
                            format!("did not answer a frame request within {waited:.1?}"),
                            true,
                        ));
                    }
                    // Counted here; should the worker's own "no frame" come later, it is
                    // not counted twice.
                    p.abandoned = true;
                    self.extra_timeouts += 1;
                }
                return Err(timed_out(self));
            };
            match reply {
                Reply::Frame {
                    sequence,
                    timestamp_ns,
                    arrival_unix_ns,
                    format,
                    stats,
                } => {
                    self.next = None;
                    self.stats = stats.into();
                    let data = body.unwrap_or_else(|| pool.take(0));
                    return Ok(Frame {
                        sequence,
                        timestamp_ns,
                        arrival_unix_ns,
                        format,
                        data,
                    });
                }
                Reply::Failed { error, stats } => {
                    let pending = self.next.take();
                    self.stats = stats.into();
                    let e = SourceError::from(error);
                    match e {
                        SourceError::Timeout { .. } => {
                            if pending.is_some_and(|p| p.abandoned) {
                                // A late answer to an earlier call, which counted it; ask
                                // again for what is left of this one.
                                self.extra_timeouts = self.extra_timeouts.saturating_sub(1);
                                continue;
                            }
                            return Err(timed_out(self));
                        }
                        e @ SourceError::Disconnected { .. } => return Err(self.worker_said(e)),
                        e => return Err(e),
                    }
                }
                other => return Err(self.unexpected(&other, "next")),
            }
        }
    }

    fn stats(&self) -> SourceStats {
        let mut s = self.stats;
        s.frames = s.frames.saturating_sub(self.discarded);
        s.timeouts = s.timeouts.saturating_add(self.extra_timeouts);
        s
    }
}

impl Drop for WorkerSource {
    fn drop(&mut self) {
        self.close();
    }
}

/// Opens the camera a worker serves: (the source, its negotiation).
pub type Opener<'a> = dyn FnMut(&CameraRef, &CaptureConfig) -> Result<(Box<dyn FrameSource>, Negotiated), SourceError>
    + 'a;

/// How a worker's loop ended.
pub enum Served {
    /// Closed by request, or its input ended (the parent has gone), or opening failed:
    /// the source (if any) has been stopped and dropped.
    Finished,
    /// The source reported its device gone (`Disconnected`, already sent): the caller must
    /// not stop or drop it (libcamera 0.3 aborts stopping such a camera): `_exit`.
    DeviceGone(Box<dyn FrameSource>),
}

/// The worker's loop: a hello, then one reply per request read from `input`, written to
/// `output`, until `Close`, the end of `input`, a broken `output` or the device gone.
pub fn serve(input: &mut dyn Read, output: &mut dyn Write, open: &mut Opener<'_>) -> Served {
    let hello = Reply::Hello {
        protocol: wire::PROTOCOL,
        pid: std::process::id(),
    };
    if wire::write_message(output, &hello, &[]).is_err() {
        return Served::Finished;
    }
    let pool = FramePool::new(2);
    let mut source: Option<Box<dyn FrameSource>> = None;
    loop {
        let req = match wire::read_message::<Request>(input, "request", 0) {
            Ok(Some((r, _))) => r,
            Ok(None) => return Served::Finished,
            Err(e) => {
                tracing::warn!("libcamera worker: {}; exiting", crate::error::Chain(&e));
                return Served::Finished;
            }
        };
        let stats = |s: &Option<Box<dyn FrameSource>>| -> Stats {
            s.as_ref().map(|s| s.stats()).unwrap_or_default().into()
        };
        let failed = |e: &SourceError, s: &Option<Box<dyn FrameSource>>| Reply::Failed {
            error: ErrorMsg::from(e),
            stats: stats(s),
        };
        let not_open =
            || SourceError::Unsupported("the libcamera worker has no camera open".into());
        let (reply, body, gone) = match (req, source.as_mut()) {
            (Request::Open { camera, config }, None) => match open(&camera, &config) {
                Ok((src, negotiated)) => {
                    let info = src.stream().clone();
                    source = Some(src);
                    (Reply::Opened { info, negotiated }, None, false)
                }
                Err(e) => {
                    let _ = wire::write_message(output, &failed(&e, &source), &[]);
                    return Served::Finished;
                }
            },
            (Request::Open { .. }, Some(_)) => (
                failed(
                    &SourceError::Unsupported(
                        "the libcamera worker has a camera open already".into(),
                    ),
                    &source,
                ),
                None,
                false,
            ),
            (Request::Close, _) => {
                drop(source.take());
                let _ = wire::write_message(output, &Reply::Closed, &[]);
                return Served::Finished;
            }
            (_, None) => (failed(&not_open(), &source), None, false),
            (req @ (Request::Start | Request::Stop), Some(src)) => {
                let r = if req == Request::Start {
                    src.start()
                } else {
                    src.stop()
                };
                match r {
                    Ok(()) => (
                        Reply::Done {
                            stats: src.stats().into(),
                        },
                        None,
                        false,
                    ),
                    Err(e) => {
                        let gone = matches!(e, SourceError::Disconnected { .. });
                        (failed(&e, &source), None, gone)
                    }
                }
            }
            (Request::Next { timeout_us }, Some(src)) => {
                // At most an hour: the in-process source adds it to the clock.
                let wait = Duration::from_micros(timeout_us.min(3_600_000_000));
                match src.next_frame(&pool, wait) {
                    Ok(f) => (
                        Reply::Frame {
                            sequence: f.sequence,
                            timestamp_ns: f.timestamp_ns,
                            arrival_unix_ns: f.arrival_unix_ns,
                            format: f.format,
                            stats: src.stats().into(),
                        },
                        Some(f),
                        false,
                    ),
                    Err(e) => {
                        let gone = matches!(e, SourceError::Disconnected { .. });
                        (failed(&e, &source), None, gone)
                    }
                }
            }
        };
        let bytes = body.as_ref().map_or(&[][..], Frame::bytes);
        let written = wire::write_message(output, &reply, bytes);
        drop(body);
        if gone {
            if let Some(src) = source.take() {
                return Served::DeviceGone(src);
            }
        }
        if written.is_err() {
            // The parent has gone: stop and release the camera, as on `Close`.
            drop(source.take());
            return Served::Finished;
        }
    }
}

/// Whether this process was started as a libcamera worker ([`WORKER_ARG`] first).
pub fn is_worker(args: &[OsString]) -> bool {
    args.get(1).is_some_and(|a| a == WORKER_ARG)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FourCc;
    use crate::source::pattern::PatternSource;
    use std::os::unix::net::UnixStream;

    fn cfg() -> CaptureConfig {
        CaptureConfig {
            disconnect_after_ms: 5000,
            ..CaptureConfig::default()
        }
    }

    fn camera() -> CameraRef {
        CameraRef::Id("fake".into())
    }

    /// A worker served in a thread over a socket pair, its camera a test pattern.
    fn pattern_worker(spec: &str) -> (WorkerSource, std::thread::JoinHandle<bool>) {
        let (a, b) = UnixStream::pair().unwrap();
        let spec = spec.to_string();
        let t = std::thread::spawn(move || {
            let mut input = b.try_clone().unwrap();
            let mut output = b;
            let mut open = |_: &CameraRef, _: &CaptureConfig| {
                let p = PatternSource::new(spec.parse().map_err(SourceError::Unsupported)?)?;
                let n = Negotiated {
                    status: super::super::ConfigStatus::Valid,
                    adjustments: vec!["asked for nothing".into()],
                    controls: vec![],
                };
                Ok((Box::new(p) as Box<dyn FrameSource>, n))
            };
            matches!(
                serve(&mut input, &mut output, &mut open),
                Served::DeviceGone(_)
            )
        });
        let src =
            WorkerSource::connect(Link::over(a, "thread").unwrap(), &camera(), &cfg()).unwrap();
        (src, t)
    }

    #[test]
    fn frames_and_stats_come_through_a_worker_as_from_the_source_itself() {
        let spec = "YUYV:64x48@1000";
        let (mut src, t) = pattern_worker(spec);
        let mut direct = PatternSource::new(spec.parse().unwrap()).unwrap();
        assert_eq!(src.stream(), direct.stream());
        assert_eq!(src.negotiated().adjustments, ["asked for nothing"]);
        let pool = FramePool::new(4);
        for _ in 0..5 {
            let a = src.next_frame(&pool, Duration::from_secs(5)).unwrap();
            let b = direct.next_frame(&pool, Duration::from_secs(5)).unwrap();
            assert_eq!(a.bytes(), b.bytes());
            assert_eq!((a.sequence, a.format), (b.sequence, b.format));
        }
        // The bodies went straight into the caller's pool (reused once warm).
        let warm = pool.allocations();
        for _ in 0..5 {
            drop(src.next_frame(&pool, Duration::from_secs(5)).unwrap());
        }
        assert_eq!(pool.allocations(), warm);
        assert_eq!(src.stats().frames, 10);
        src.stop().unwrap();
        src.stop().unwrap();
        src.start().unwrap();
        assert!(src.next_frame(&pool, Duration::from_secs(5)).is_ok());
        // No timeout at all: no overflow of the clock, on either side.
        assert!(src.next_frame(&pool, Duration::MAX).is_ok());
        drop(src);
        assert!(!t.join().unwrap(), "closed, not abandoned");
    }

    /// A worker that sends a hello and then these bytes, then runs `tail` (shell).
    fn scripted(after_hello: &[u8], tail: &str) -> (Link, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = Vec::new();
        wire::write_message(
            &mut bytes,
            &Reply::Hello {
                protocol: wire::PROTOCOL,
                pid: 1,
            },
            &[],
        )
        .unwrap();
        bytes.extend_from_slice(after_hello);
        let data = dir.path().join("replies");
        std::fs::write(&data, &bytes).unwrap();
        let script = dir.path().join("worker");
        std::fs::write(
            &script,
            format!("#!/bin/sh\ncat '{}'\n{tail}\n", data.display()),
        )
        .unwrap();
        std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        (Link::spawn(&script).unwrap(), dir)
    }

    fn opened() -> Vec<u8> {
        let mut b = Vec::new();
        let info = StreamInfo {
            device: "libcamera:fake".into(),
            ..StreamInfo::new(
                "cam0",
                crate::frame::FrameFormat::packed(FourCc::BGR24, 16, 8),
            )
        };
        let negotiated = Negotiated {
            status: super::super::ConfigStatus::Valid,
            adjustments: vec![],
            controls: vec![],
        };
        wire::write_message(&mut b, &Reply::Opened { info, negotiated }, &[]).unwrap();
        wire::write_message(
            &mut b,
            &Reply::Done {
                stats: Stats::default(),
            },
            &[],
        )
        .unwrap();
        b
    }

    #[test]
    fn next_frame_honours_its_timeout_against_a_silent_worker() {
        let (link, _dir) = scripted(&opened(), "exec sleep 30");
        let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
        let pid = src.pid().unwrap();
        let pool = FramePool::new(2);
        for wait in [Duration::from_millis(50), Duration::from_millis(200)] {
            let t = Instant::now();
            let e = src.next_frame(&pool, wait).unwrap_err();
            let took = t.elapsed();
            assert!(matches!(e, SourceError::Timeout { .. }), "{e:?}");
            // Not a timing assertion on speed: it must not have waited for the worker's
            // 30 s, only about its own timeout.
            assert!(
                took >= wait && took < wait + Duration::from_secs(5),
                "{took:?}"
            );
        }
        assert_eq!(src.stats().timeouts, 2);
        // Still silent long past its own bound: it hangs; killed, reaped, Disconnected.
        let t = Instant::now();
        let e = loop {
            match src.next_frame(&pool, Duration::from_millis(500)) {
                Err(SourceError::Timeout { .. }) => {}
                Err(e) => break e,
                Ok(f) => panic!("a frame from a silent worker: {f:?}"),
            }
            assert!(
                t.elapsed() < CALL_TIMEOUT + Duration::from_secs(10),
                "not killed"
            );
        };
        let text = crate::error::Chain(&e).to_string();
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.contains("did not answer a frame request within"),
            "{text}"
        );
        assert!(text.contains("(killed: signal: 9 (SIGKILL))"), "{text}");
        // Reaped: no such process any more (not even a zombie).
        assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists());
        let t = Instant::now();
        drop(src);
        assert!(
            t.elapsed() < Duration::from_secs(1),
            "drop waited for a dead worker"
        );
    }

    /// A source that takes `delay` for each frame.
    struct Slow {
        inner: Fixed,
        delay: Duration,
    }

    impl FrameSource for Slow {
        fn stream(&self) -> &StreamInfo {
            self.inner.stream()
        }
        fn start(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn next_frame(&mut self, pool: &FramePool, t: Duration) -> Result<Frame, SourceError> {
            std::thread::sleep(self.delay);
            self.inner.next_frame(pool, t)
        }
        fn stats(&self) -> SourceStats {
            self.inner.stats()
        }
    }

    fn slow_worker(delay: Duration) -> (WorkerSource, std::thread::JoinHandle<()>) {
        let (a, b) = UnixStream::pair().unwrap();
        let t = std::thread::spawn(move || {
            let mut input = b.try_clone().unwrap();
            let mut output = b;
            let mut open = |_: &CameraRef, _: &CaptureConfig| {
                let n = Negotiated {
                    status: super::super::ConfigStatus::Valid,
                    adjustments: vec![],
                    controls: vec![],
                };
                let src = Slow {
                    inner: fixed(16, 8),
                    delay,
                };
                Ok((Box::new(src) as Box<dyn FrameSource>, n))
            };
            serve(&mut input, &mut output, &mut open);
        });
        let link = Link::over(a, "thread").unwrap();
        (WorkerSource::connect(link, &camera(), &cfg()).unwrap(), t)
    }

    /// A frame that comes after the caller gave up is not lost: the next call takes it
    /// (the caller saw one timeout, counted once), and frames stay in order.
    #[test]
    fn a_late_frame_is_taken_by_the_next_call() {
        let (mut src, t) = slow_worker(Duration::from_millis(300));
        let pool = FramePool::new(4);
        let e = src
            .next_frame(&pool, Duration::from_millis(20))
            .unwrap_err();
        assert!(matches!(e, SourceError::Timeout { .. }), "{e:?}");
        let f = src.next_frame(&pool, Duration::from_secs(10)).unwrap();
        assert_eq!(f.sequence, 1, "the frame asked for first");
        let g = src.next_frame(&pool, Duration::from_secs(10)).unwrap();
        assert_eq!(g.sequence, 2);
        let s = src.stats();
        assert_eq!((s.frames, s.timeouts), (2, 1), "{s:?}");
        drop(src);
        t.join().unwrap();
    }

    /// A frame still in flight when the source stops is discarded and not counted.
    #[test]
    fn a_frame_in_flight_at_a_stop_is_not_counted() {
        let (mut src, t) = slow_worker(Duration::from_millis(200));
        let pool = FramePool::new(4);
        assert!(src.next_frame(&pool, Duration::from_millis(10)).is_err());
        src.stop().unwrap();
        let s = src.stats();
        assert_eq!((s.frames, s.timeouts), (0, 1), "{s:?}");
        let f = src.next_frame(&pool, Duration::from_secs(10)).unwrap();
        assert_eq!(f.sequence, 2, "the discarded one was 1");
        assert_eq!(src.stats().frames, 1);
        drop(src);
        t.join().unwrap();
    }

    #[test]
    fn a_worker_that_exits_mid_frame_is_disconnected_with_its_status() {
        let mut b = opened();
        let frame = Reply::Frame {
            sequence: 0,
            timestamp_ns: 1,
            arrival_unix_ns: 2,
            format: crate::frame::FrameFormat::packed(FourCc::BGR24, 16, 8),
            stats: Stats::default(),
        };
        wire::write_message(&mut b, &frame, &[7u8; 16 * 8 * 3]).unwrap();
        b.truncate(b.len() - 100);
        let (link, _dir) = scripted(&b, "sleep 1; exit 3");
        let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
        let pool = FramePool::new(2);
        let e = src.next_frame(&pool, Duration::from_secs(10)).unwrap_err();
        let text = crate::error::Chain(&e).to_string();
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.contains("ended inside a frame (284 of 384 bytes)"),
            "{text}"
        );
        assert!(text.contains("(exit status: 3)"), "{text}");
        // Later calls say the same, without a worker to ask.
        let again = src.next_frame(&pool, Duration::from_secs(1)).unwrap_err();
        assert_eq!(crate::error::Chain(&again).to_string(), text);
        assert!(src.stop().is_ok());
    }

    /// The worker reports its device gone: that error, as it said it, now and later; the
    /// worker (which exits) is reaped.
    #[test]
    fn a_device_gone_is_said_once_and_the_worker_reaped() {
        let mut b = opened();
        let gone = SourceError::Disconnected {
            device: "libcamera:fake".into(),
            reason: "the camera's device is gone (unplugged or its driver unbound)".into(),
        };
        let reply = Reply::Failed {
            error: ErrorMsg::from(&gone),
            stats: Stats::default(),
        };
        wire::write_message(&mut b, &reply, &[]).unwrap();
        let (link, _dir) = scripted(&b, "sleep 1; exit 0");
        let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
        let pid = src.pid().unwrap();
        let pool = FramePool::new(2);
        let e = src.next_frame(&pool, Duration::from_secs(10)).unwrap_err();
        let want = "libcamera:fake: disconnected: the camera's device is gone (unplugged or \
                    its driver unbound)";
        assert_eq!(crate::error::Chain(&e).to_string(), want);
        assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists());
        let again = src.next_frame(&pool, Duration::from_secs(1)).unwrap_err();
        assert_eq!(crate::error::Chain(&again).to_string(), want);
        assert!(src.stop().is_ok());
    }

    #[test]
    fn a_worker_killed_by_a_signal_says_which() {
        let (link, _dir) = scripted(&opened(), "sleep 1; kill -SEGV $$");
        let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
        let e = src
            .next_frame(&FramePool::new(2), Duration::from_secs(10))
            .unwrap_err();
        let text = crate::error::Chain(&e).to_string();
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.contains("ended between messages (signal: 11 (SIGSEGV)"),
            "{text}"
        );
    }

    #[test]
    fn a_garbled_reply_kills_the_worker_and_says_what() {
        let mut b = opened();
        b.extend_from_slice(b"FvW1\x05\x00\x00\x00\x00\x00\x00\x00hello");
        let (link, _dir) = scripted(&b, "exec sleep 30");
        let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
        let e = src
            .next_frame(&FramePool::new(2), Duration::from_secs(10))
            .unwrap_err();
        let text = crate::error::Chain(&e).to_string();
        assert!(matches!(e, SourceError::Disconnected { .. }), "{text}");
        assert!(
            text.contains("sent a garbled message: a message header that is not a reply"),
            "{text}"
        );
        assert!(text.contains("(killed: signal: 9 (SIGKILL))"), "{text}");
    }

    #[test]
    fn a_program_that_is_no_worker_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let script = dir.path().join("not-a-worker");
        std::fs::write(&script, "#!/bin/sh\necho 'running 3 tests'\n").unwrap();
        std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        let link = Link::spawn(&script).unwrap();
        let e = WorkerSource::connect(link, &camera(), &cfg()).unwrap_err();
        let text = crate::error::Chain(&e).to_string();
        assert!(
            text.contains("does not start with the magic `FvW1` (got \"running 3 te\")"),
            "{text}"
        );
        assert!(text.contains("run_worker_if_requested()"), "{text}");
        assert!(text.contains(WORKER_ENV), "{text}");
    }

    #[test]
    fn errors_from_the_worker_keep_their_variant() {
        let mut b = Vec::new();
        let e = SourceError::Negotiation {
            device: "libcamera:fake".into(),
            reason: "format YUYV not offered (the camera offers: BGR3)".into(),
        };
        wire::write_message(
            &mut b,
            &Reply::Failed {
                error: ErrorMsg::from(&e),
                stats: Stats::default(),
            },
            &[],
        )
        .unwrap();
        let (link, _dir) = scripted(&b, "sleep 1; exit 0");
        let got = WorkerSource::connect(link, &camera(), &cfg()).unwrap_err();
        assert!(matches!(got, SourceError::Negotiation { .. }), "{got:?}");
        assert_eq!(got.to_string(), e.to_string());
    }

    #[test]
    fn the_worker_loop_ends_on_close_and_on_the_end_of_its_input() {
        // The end of its input (the parent died): finished, the source dropped.
        let mut out = Vec::new();
        let opened = std::cell::Cell::new(false);
        let mut open = |_: &CameraRef, _: &CaptureConfig| {
            opened.set(true);
            Err(SourceError::Unsupported("no".into()))
        };
        let r = serve(&mut &[][..], &mut out, &mut open);
        assert!(matches!(r, Served::Finished));
        let (hello, _): (Reply, _) = wire::read_message(&mut &out[..], "reply", 0)
            .unwrap()
            .unwrap();
        assert!(matches!(hello, Reply::Hello { .. }));
        assert!(!opened.get());
        // A request before `Open` is refused; garbage on its input ends it.
        let mut input = Vec::new();
        wire::write_message(&mut input, &Request::Start, &[]).unwrap();
        input.extend_from_slice(b"garbage!garbage!");
        let mut out = Vec::new();
        let r = serve(&mut &input[..], &mut out, &mut open);
        assert!(matches!(r, Served::Finished));
        let mut rd = &out[..];
        let _hello: (Reply, _) = wire::read_message(&mut rd, "reply", 0).unwrap().unwrap();
        let (no, _): (Reply, _) = wire::read_message(&mut rd, "reply", 0).unwrap().unwrap();
        assert!(
            matches!(
                no,
                Reply::Failed {
                    error: ErrorMsg::Unsupported(_),
                    ..
                }
            ),
            "{no:?}"
        );
    }

    /// A camera that hands out the same frame at once (the transport's cost alone).
    struct Fixed {
        info: StreamInfo,
        bytes: Vec<u8>,
        n: u64,
    }

    impl FrameSource for Fixed {
        fn stream(&self) -> &StreamInfo {
            &self.info
        }
        fn start(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn next_frame(&mut self, pool: &FramePool, _: Duration) -> Result<Frame, SourceError> {
            self.n += 1;
            Ok(Frame {
                sequence: self.n,
                timestamp_ns: self.n,
                arrival_unix_ns: self.n,
                format: self.info.format,
                data: pool.copy_from(&self.bytes),
            })
        }
        fn stats(&self) -> SourceStats {
            SourceStats {
                frames: self.n,
                ..SourceStats::default()
            }
        }
    }

    fn fixed(w: u32, h: u32) -> Fixed {
        let format = crate::frame::FrameFormat::packed(FourCc::BGR24, w, h);
        let len = format.frame_len().unwrap();
        Fixed {
            info: StreamInfo::new("cam0", format),
            bytes: (0..len).map(|i| (i % 253) as u8).collect(),
            n: 0,
        }
    }

    /// What a frame costs through a worker (pipes as a spawned worker's, 1 MiB; the worker
    /// in a thread) against the same source called directly; prints µs per frame. Run:
    /// `cargo nextest run --lib worker::tests::transport_cost --run-ignored only
    /// --no-capture`.
    #[test]
    #[ignore = "a measurement, not a check"]
    fn transport_cost() {
        for (w, h, n) in [(320, 240, 2000), (640, 480, 1000), (1920, 1080, 200)] {
            let pool = FramePool::new(4);
            let mut direct = fixed(w, h);
            let t = Instant::now();
            for _ in 0..n {
                drop(direct.next_frame(&pool, Duration::from_secs(1)).unwrap());
            }
            let direct_us = t.elapsed().as_secs_f64() * 1e6 / f64::from(n);
            let (from_worker, worker_out) = io::pipe().unwrap();
            let (mut worker_in, to_worker) = io::pipe().unwrap();
            let worker = std::thread::spawn(move || {
                let mut out = worker_out;
                set_pipe_size(&out);
                let mut open = |_: &CameraRef, _: &CaptureConfig| {
                    let n = Negotiated {
                        status: super::super::ConfigStatus::Valid,
                        adjustments: vec![],
                        controls: vec![],
                    };
                    Ok((Box::new(fixed(w, h)) as Box<dyn FrameSource>, n))
                };
                serve(&mut worker_in, &mut out, &mut open);
            });
            let link = Link::over_pipes(from_worker, to_worker, "thread");
            let mut src = WorkerSource::connect(link, &camera(), &cfg()).unwrap();
            src.start().unwrap();
            let t = Instant::now();
            for _ in 0..n {
                drop(src.next_frame(&pool, Duration::from_secs(5)).unwrap());
            }
            let proxied_us = t.elapsed().as_secs_f64() * 1e6 / f64::from(n);
            drop(src);
            worker.join().unwrap();
            let mb = (w * h * 3) as f64 / 1e6;
            eprintln!(
                "{w}x{h} BGR3 ({mb:.2} MB): direct {direct_us:.0} µs/frame, through a worker \
                 {proxied_us:.0} µs/frame ({:.1}x; {:.2} GB/s)",
                proxied_us / direct_us,
                mb / proxied_us * 1e3
            );
        }
    }

    #[test]
    fn the_worker_argument_is_recognised_only_first() {
        let a = |v: &[&str]| v.iter().map(OsString::from).collect::<Vec<_>>();
        assert!(is_worker(&a(&["fovea", WORKER_ARG])));
        assert!(!is_worker(&a(&["fovea", "run", WORKER_ARG])));
        assert!(!is_worker(&a(&["fovea"])));
    }
}
