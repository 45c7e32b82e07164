//! `fovea daemon`: the driver as an unattended service — one pipeline per camera from a
//! config file, supervised, reloadable, and speaking systemd's service protocol.
//!
//! ```text
//!  fovea.ron ─check─▶ CheckedConfig ─▶ Daemon ─┬─ camera "left":  Pipeline (+ RollingSink)
//!     ▲  (SIGHUP: check again;                  └─ camera "right": Pipeline (+ RollingSink)
//!     │   swap views or restart cameras)           │ status events, statistics
//!     │                                            ▼
//!  systemd ◀── READY / RELOADING / STOPPING / STATUS / WATCHDOG ── supervisor loop
//! ```
//!
//! - [`config`]: the RON file, its check (`--check`) and the resolved, loaded form.
//! - [`Daemon`]: starts every camera's pipeline; a camera that cannot start (unplugged at
//!   boot) is retried with backoff and never stops the others; a source lost mid-run is
//!   reopened by the pipeline itself. `READY=1` goes out once every camera has published a
//!   frame or failed its first start (the failure in the log and in `STATUS`).
//! - Watchdog: `WATCHDOG=1` at half of `WatchdogSec` while every camera is alive: frames
//!   come out of its processing thread, or its source is reconnecting, or its start is
//!   being retried. A camera that publishes nothing for `stall_timeout_s` otherwise is
//!   wedged: the pings stop and systemd restarts the service.
//! - SIGHUP: the config (and every calibration and view set it names) is checked again; a
//!   bad one is rejected with the reason logged and in `STATUS`, the running one goes on.
//!   A camera whose source, capture, kernel, output and recording are unchanged gets its
//!   new calibration and views swapped between two frames (its subscribers and its
//!   recording go on); any other change restarts that camera; cameras are added and
//!   removed. `RELOADING=1` before, `READY=1` after.
//! - SIGTERM / SIGINT: `STOPPING=1`; every pipeline drains and finishes its recording
//!   (complete, readable files) within `stop_timeout_s`.
//!
//! This module owns the supervision only: capture, views and recording are the
//! [`pipeline`](crate::pipeline)'s and [`record`](crate::record)'s. It touches no device
//! itself and no file but the config, the files it names and the recordings' directory.
//! Embedding: [`Daemon::on_camera_start`] hands over each camera's [`PipelineHandle`]
//! whenever its pipeline starts (subscribe to its views: the network publisher plugs in
//! here).

pub mod config;
pub mod notify;
pub mod sink;
pub mod source;

pub use config::{
    check, CameraConfig, CheckedCamera, CheckedConfig, DaemonConfig, DaemonConfigError,
    SourceOverride,
};
pub use notify::Notifier;
pub use sink::{RollingSink, SharedRollingState};

use crate::error::Chain;
use crate::pipeline::{
    Event, Pipeline, PipelineError, PipelineHandle, PngSink, Stats, Status, Subscription,
    ViewFilter, ViewSet,
};
use crate::record::rolling::RollingState;
use crate::source::replay::Pacing;
use crate::source::sim::SimPacing;
use crate::source::{OpenOptions, SourceSpec};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, PoisonError};
use std::time::{Duration, Instant};

/// The config file `fovea daemon` reads when none is given.
pub const DEFAULT_CONFIG: &str = "/etc/fovea/fovea.ron";

/// How often the supervisor looks at its cameras and signals.
const TICK: Duration = Duration::from_millis(20);

/// How often a camera's statistics are taken (progress for the watchdog, STATUS figures).
const STATS_EVERY: Duration = Duration::from_millis(100);

/// First and largest wait between two attempts to start a camera.
const START_BACKOFF: (Duration, Duration) = (Duration::from_millis(500), Duration::from_secs(30));

/// Why the daemon could not run or stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The signal handlers could not be installed.
    #[error("cannot install the SIGTERM/SIGINT/SIGHUP handlers")]
    Signals(#[source] std::io::Error),
    /// The Zenoh session of the `network` section did not open.
    #[cfg(feature = "zenoh")]
    #[error("network")]
    Network(#[source] crate::net::NetError),
    /// Cameras did not stop within `stop_timeout_s`.
    #[error(
        "camera(s) {} did not stop within {waited:?}: their recordings may lack their last \
         second; raise stop_timeout_s if the disk is slow",
        cameras.join(", ")
    )]
    StopTimeout {
        /// The cameras.
        cameras: Vec<String>,
        /// How long was waited.
        waited: Duration,
    },
}

/// The signals the daemon acts on, as flags set by their handlers.
#[derive(Debug, Clone, Default)]
pub struct Signals {
    /// SIGTERM or SIGINT: stop.
    pub terminate: Arc<AtomicBool>,
    /// SIGHUP: reload.
    pub reload: Arc<AtomicBool>,
}

impl Signals {
    /// Flags set by SIGTERM, SIGINT (terminate) and SIGHUP (reload) from now on.
    pub fn install() -> Result<Signals, DaemonError> {
        let s = Signals::default();
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(sig, s.terminate.clone()).map_err(DaemonError::Signals)?;
        }
        signal_hook::flag::register(signal_hook::consts::SIGHUP, s.reload.clone())
            .map_err(DaemonError::Signals)?;
        Ok(s)
    }
}

enum CamState {
    Running {
        pipeline: Box<Pipeline>,
        status: Subscription,
    },
    Waiting {
        until: Instant,
        backoff: Duration,
    },
    Ended,
}

struct Camera {
    checked: CheckedCamera,
    state: CamState,
    recording: Option<SharedRollingState>,
    /// frames_out at the last look, and when it last grew.
    frames_out: u64,
    progress_at: Instant,
    /// The source is being reopened (why), between Disconnected and Reconnected.
    reconnecting: Option<String>,
    /// The first frame was published, or the first start failed: READY may go out.
    settled: bool,
    /// The last start error (every cause once).
    start_error: Option<String>,
    /// Logged as wedged (once per stall).
    stalled: bool,
    last_stats: Option<Stats>,
    /// When the statistics were last taken.
    stats_at: Option<Instant>,
    /// Its publishing over Zenoh (the daemon's `network` section), kept across restarts.
    #[cfg(feature = "zenoh")]
    net: Option<crate::net::NetCamera>,
    /// When its statistics were last published.
    #[cfg(feature = "zenoh")]
    stats_published_at: Option<Instant>,
}

impl Camera {
    /// A camera not started yet: its first start is due now. `settled`: READY need not
    /// wait for it (a camera added by a reload).
    fn new(checked: CheckedCamera, settled: bool) -> Camera {
        Camera {
            checked,
            state: CamState::Waiting {
                until: Instant::now(),
                backoff: START_BACKOFF.0,
            },
            recording: None,
            frames_out: 0,
            progress_at: Instant::now(),
            reconnecting: None,
            settled,
            start_error: None,
            stalled: false,
            last_stats: None,
            stats_at: None,
            #[cfg(feature = "zenoh")]
            net: None,
            #[cfg(feature = "zenoh")]
            stats_published_at: None,
        }
    }

    fn name(&self) -> &str {
        &self.checked.config.name
    }
}

/// The running service (see the module docs).
pub struct Daemon {
    config: CheckedConfig,
    overrides: Vec<SourceOverride>,
    cameras: Vec<Camera>,
    notifier: Notifier,
    ready: bool,
    last_reload_error: Option<String>,
    log_level: Option<Box<dyn Fn(tracing::Level) + Send>>,
    on_start: Option<StartHook>,
    /// The daemon's one Zenoh session (the `network` section), opened by `run`.
    #[cfg(feature = "zenoh")]
    session: Option<zenoh::Session>,
    /// The delivery threads' scheduler slice of the started session, µs
    /// (`network.scheduler_slice_us` at start, like the rest of the section).
    #[cfg(feature = "zenoh")]
    slice_us: u32,
}

/// What a camera's start needs of the daemon's network: its session and what to publish.
#[cfg(feature = "zenoh")]
struct NetCtx<'a> {
    session: &'a zenoh::Session,
    publish: &'a crate::net::PublishOptions,
    ros: Option<&'a crate::net::ros::RosConfig>,
    /// The delivery threads' scheduler slice, µs (`network.scheduler_slice_us`).
    slice_us: u32,
}

/// Declare (once) and configure a camera's publishing before its pipeline starts.
#[cfg(feature = "zenoh")]
fn prepare_net(cam: &mut Camera, net: Option<&NetCtx<'_>>) {
    let Some(ctx) = net else { return };
    let clock = crate::net::sink::clock_of(&cam.checked.config.source);
    match &mut cam.net {
        Some(n) => {
            n.configure(&cam.checked.calibration, &cam.checked.views);
            n.set_clock(clock);
            n.set_ros(ctx.ros.cloned());
            set_slice(&cam.checked.config.name, n, ctx.slice_us);
        }
        None => match crate::net::NetCamera::declare(
            ctx.session,
            &cam.checked.config.name,
            &cam.checked.calibration,
            &cam.checked.views,
            clock,
            ctx.publish.clone(),
        ) {
            Ok(mut n) => {
                tracing::info!(
                    "camera {}: publishing on fovea/{}/… (info, view/*, stats, status){}",
                    cam.name(),
                    cam.name(),
                    if ctx.ros.is_some() {
                        ", and each view as a ROS 2 image"
                    } else {
                        ""
                    }
                );
                n.set_ros(ctx.ros.cloned());
                set_slice(cam.name(), &mut n, ctx.slice_us);
                cam.net = Some(n);
            }
            Err(e) => tracing::error!(
                "camera {}: not published over Zenoh: {}",
                cam.name(),
                Chain(&e)
            ),
        },
    }
}

/// The configured slice for a camera's delivery threads (validated with the section, so a
/// refusal here is only logged).
#[cfg(feature = "zenoh")]
fn set_slice(camera: &str, n: &mut crate::net::NetCamera, us: u32) {
    if let Err(e) = n.set_scheduler_slice(us) {
        tracing::warn!("camera {camera}: network.scheduler_slice_us: {e}");
    }
}

type StartHook = Box<dyn FnMut(&str, &PipelineHandle) + Send>;

/// The pipeline options of a camera: what a reload may not change without restarting it.
fn same_pipeline(a: &CameraConfig, b: &CameraConfig) -> bool {
    a.source == b.source
        && a.capture == b.capture
        && a.interp == b.interp
        && a.colour == b.colour
        && a.replay_loop == b.replay_loop
        && a.realtime == b.realtime
        && a.record == b.record
        && a.snapshots == b.snapshots
        && a.attention == b.attention
}

fn start_pipeline(
    cam: &CheckedCamera,
    #[cfg(feature = "zenoh")] net: Option<&crate::net::NetCamera>,
) -> Result<(Pipeline, Subscription, Option<SharedRollingState>), PipelineError> {
    let cfg = &cam.config;
    let mut options = OpenOptions {
        capture: cfg.capture.clone(),
        ..OpenOptions::default()
    };
    options.replay.looping = cfg.replay_loop;
    options.replay.pacing = if cfg.realtime {
        Pacing::RealTime
    } else {
        Pacing::AsFastAsPossible
    };
    options.sim.pacing = if cfg.realtime {
        SimPacing::RealTime
    } else {
        SimPacing::AsFastAsPossible
    };
    let mut builder = Pipeline::builder()
        .source_factory(
            &cfg.source.to_string(),
            source::factory(cfg.source.clone(), options),
        )
        .calibration(cam.calibration.clone())
        .views(cam.views.clone())
        .interp(cam.options.interp)
        .output(cam.options.output)
        .fill(cam.options.fill);
    if !cfg.realtime && !matches!(cfg.source, SourceSpec::V4l2(_) | SourceSpec::Libcamera(_)) {
        builder = builder.lossless(true);
    }
    let mut recording = None;
    if let Some(rec) = &cfg.record {
        let sink = RollingSink::new(rec.clone(), &cfg.name);
        recording = Some(sink.state());
        builder = builder.sink(Box::new(sink));
    }
    if let Some(spec) = &cfg.attention {
        builder = builder.attention(spec.config.clone(), &spec.view);
    }
    if let Some(snap) = &cfg.snapshots {
        let views = match &snap.views {
            Some(names) => ViewFilter::Only(names.clone()),
            None => ViewFilter::All,
        };
        builder = builder.sink(Box::new(PngSink::new(&snap.dir, snap.every).views(views)));
    }
    #[cfg(feature = "zenoh")]
    if let Some(net) = net {
        builder = builder.sink(Box::new(net.sink()));
    }
    // Status only: the supervisor follows the camera's state, not its pixels.
    let status = builder.subscribe(Some(&[]), 256);
    let pipeline = builder.start()?;
    Ok((pipeline, status, recording))
}

impl Daemon {
    /// A daemon for a checked configuration; nothing starts before [`run`](Self::run).
    /// `overrides` are kept for reloads (the command line's `--source`).
    pub fn new(config: CheckedConfig, overrides: Vec<SourceOverride>) -> Daemon {
        let cameras = config
            .cameras
            .iter()
            .map(|c| Camera::new(c.clone(), false))
            .collect();
        Daemon {
            config,
            overrides,
            cameras,
            notifier: Notifier::from_env(),
            ready: false,
            last_reload_error: None,
            log_level: None,
            on_start: None,
            #[cfg(feature = "zenoh")]
            session: None,
            #[cfg(feature = "zenoh")]
            slice_us: crate::net::PUBLISHER_SLICE_US,
        }
    }

    /// Called with the new log level when a reload changes it.
    pub fn on_log_level(&mut self, f: impl Fn(tracing::Level) + Send + 'static) {
        self.log_level = Some(Box::new(f));
    }

    /// The config file.
    pub fn config_path(&self) -> &Path {
        &self.config.path
    }

    /// Called with a camera's name and pipeline handle every time its pipeline starts (at
    /// start-up, after a restart, for a camera a reload adds), from the supervisor's
    /// thread: subscribe to its views there (the network publisher plugs in here). A
    /// subscription stays through view swaps; a restarted camera is a new pipeline.
    pub fn on_camera_start(&mut self, f: impl FnMut(&str, &PipelineHandle) + Send + 'static) {
        self.on_start = Some(Box::new(f));
    }

    /// Run until `signals.terminate` (or every camera's source has ended), then stop every
    /// camera; reload on `signals.reload`.
    pub fn run(mut self, signals: &Signals) -> Result<(), DaemonError> {
        // Held until `run` returns.
        let _cpu_latency = self.config.config.cpu_latency_us.and_then(|us| {
            match crate::cpu_latency::CpuLatencyRequest::hold(us) {
                Ok(r) => {
                    tracing::info!("cpu_latency_us: the host's cores wake within {us} µs");
                    Some(r)
                }
                Err(e) => {
                    tracing::error!("cpu_latency_us: {}; running without it", Chain(&e));
                    None
                }
            }
        });
        #[cfg(feature = "zenoh")]
        if let Some(net) = &self.config.config.network {
            let config = net.zenoh_config().map_err(|e| {
                DaemonError::Network(crate::net::NetError::Session(Chain(&e).to_string()))
            })?;
            let session = crate::net::open_session(config).map_err(DaemonError::Network)?;
            crate::net::slice::shorten_publisher_zenoh_threads(net.scheduler_slice_us);
            self.slice_us = net.scheduler_slice_us;
            tracing::info!(
                "network: Zenoh session {} listening on {}",
                session.zid(),
                net.listen.join(", ")
            );
            self.session = Some(session);
        }
        let mut next_ping = Instant::now();
        let mut next_stats = Instant::now() + self.config.stats_interval();
        tracing::info!(
            "fovea daemon: {} camera(s) from {}",
            self.cameras.len(),
            self.config.path.display()
        );
        loop {
            if signals.terminate.load(Ordering::SeqCst) {
                tracing::info!("stopping (signal)");
                break;
            }
            if signals.reload.swap(false, Ordering::SeqCst) {
                self.reload();
            }
            let now = Instant::now();
            let stall = self.config.stall_timeout();
            #[cfg(feature = "zenoh")]
            let net = self.session.as_ref().map(|session| NetCtx {
                session,
                publish: &self.config.config.publish,
                ros: self
                    .config
                    .config
                    .network
                    .as_ref()
                    .and_then(|n| n.ros.as_ref()),
                slice_us: self.slice_us,
            });
            for cam in &mut self.cameras {
                #[cfg(feature = "zenoh")]
                let started = poll_camera(cam, now, stall, net.as_ref());
                #[cfg(not(feature = "zenoh"))]
                let started = poll_camera(cam, now, stall);
                if started {
                    if let (Some(f), CamState::Running { pipeline, .. }) =
                        (self.on_start.as_mut(), &cam.state)
                    {
                        f(&cam.checked.config.name, &pipeline.handle());
                    }
                }
            }
            if !self.ready && self.cameras.iter().all(|c| c.settled) {
                self.ready = true;
                let status = self.status_line();
                tracing::info!("ready: {status}");
                self.notifier.ready(&status);
            }
            if let Some(wd) = self.notifier.watchdog() {
                if now >= next_ping {
                    if self.cameras.iter().all(|c| alive(c, now, stall)) {
                        self.notifier.watchdog_ping();
                    }
                    next_ping = now + wd / 2;
                }
            }
            if now >= next_stats {
                next_stats = now + self.config.stats_interval();
                let status = self.status_line();
                tracing::info!("{status}");
                self.notifier.status(&status);
            }
            if self
                .cameras
                .iter()
                .all(|c| matches!(c.state, CamState::Ended))
            {
                tracing::info!("every camera's source has ended; stopping");
                break;
            }
            std::thread::sleep(TICK);
        }
        self.shutdown()
    }

    /// One line for `STATUS=` and the log.
    pub fn status_line(&self) -> String {
        let mut parts: Vec<String> = self.cameras.iter().map(camera_status).collect();
        if let Some(e) = &self.last_reload_error {
            parts.push(format!("last reload rejected: {e}"));
        }
        parts.join(" | ")
    }

    fn reload(&mut self) {
        self.notifier.reloading();
        tracing::info!("reloading {}", self.config.path.display());
        match self.try_reload() {
            Ok(summary) => {
                self.last_reload_error = None;
                tracing::info!("reloaded: {summary}");
            }
            Err(reason) => {
                tracing::error!("reload rejected, the running configuration goes on: {reason}");
                self.last_reload_error = Some(reason);
            }
        }
        let status = self.status_line();
        self.notifier.ready(&status);
    }

    fn try_reload(&mut self) -> Result<String, String> {
        let new =
            config::check(&self.config.path, &self.overrides).map_err(|e| Chain(&e).to_string())?;
        // Build every swappable camera's views first: one that fails rejects the whole
        // reload, before anything changes.
        let mut swaps: Vec<(usize, ViewSet, CheckedCamera)> = Vec::new();
        for (i, cam) in self.cameras.iter().enumerate() {
            let Some(next) = new.cameras.iter().find(|c| c.config.name == cam.name()) else {
                continue;
            };
            if !same_pipeline(&cam.checked.config, &next.config) {
                continue;
            }
            // Nothing of this camera changed: leave its views alone.
            if cam.checked.calibration == next.calibration && cam.checked.views == next.views {
                continue;
            }
            if let CamState::Running { pipeline, .. } = &cam.state {
                let f = &pipeline.stream().format;
                let set = ViewSet::build(
                    &next.calibration,
                    &next.views,
                    f.width,
                    f.height,
                    next.options,
                )
                .map_err(|e| {
                    format!(
                        "camera '{}': the new views do not work on its {}×{} frames: {}",
                        cam.name(),
                        f.width,
                        f.height,
                        Chain(&e)
                    )
                })?;
                swaps.push((i, set, next.clone()));
            }
        }
        let mut done = Vec::new();
        for (i, set, next) in swaps {
            let cam = &mut self.cameras[i];
            #[cfg(feature = "zenoh")]
            if let Some(net) = &cam.net {
                net.pending(&next.calibration, &next.views);
            }
            let _ = &next;
            if let CamState::Running { pipeline, .. } = &cam.state {
                match pipeline.handle().install(set) {
                    Ok(change) => done.push(format!("{}: views swapped ({change:?})", cam.name())),
                    Err(e) => {
                        tracing::error!(
                            "camera {}: views not swapped: {}; restarting it",
                            cam.name(),
                            Chain(&e)
                        );
                        stop_camera(cam);
                    }
                }
            }
        }
        // Removed cameras stop; changed ones restart; new ones start.
        let mut kept = Vec::new();
        for mut cam in std::mem::take(&mut self.cameras) {
            match new.cameras.iter().find(|c| c.config.name == cam.name()) {
                None => {
                    done.push(format!("{}: removed", cam.name()));
                    stop_camera(&mut cam);
                }
                Some(next) => {
                    if !same_pipeline(&cam.checked.config, &next.config) {
                        done.push(format!(
                            "{}: restarted (source or sinks changed)",
                            cam.name()
                        ));
                        stop_camera(&mut cam);
                    }
                    cam.checked = next.clone();
                    kept.push(cam);
                }
            }
        }
        for next in &new.cameras {
            if !kept.iter().any(|c| c.name() == next.config.name) {
                done.push(format!("{}: added", next.config.name));
                kept.push(Camera::new(next.clone(), true));
            }
        }
        // In the new config's order.
        kept.sort_by_key(|c| {
            new.cameras
                .iter()
                .position(|n| n.config.name == c.name())
                .unwrap_or(usize::MAX)
        });
        self.cameras = kept;
        #[cfg(feature = "zenoh")]
        if new.config.network != self.config.config.network
            || new.config.publish != self.config.config.publish
        {
            tracing::warn!(
                "the network and publish sections changed: they take effect at the daemon's \
                 next start"
            );
            done.push("network unchanged until restart".into());
        }
        if new.config.cpu_latency_us != self.config.config.cpu_latency_us {
            tracing::warn!("cpu_latency_us changed: it takes effect at the daemon's next start");
            done.push("cpu_latency_us unchanged until restart".into());
        }
        if new.config.log_level != self.config.config.log_level {
            if let Some(f) = &self.log_level {
                f(new.log_level());
                done.push(format!("log level {}", new.config.log_level));
            }
        }
        self.config = new;
        Ok(if done.is_empty() {
            "nothing changed".into()
        } else {
            done.join("; ")
        })
    }

    fn shutdown(mut self) -> Result<(), DaemonError> {
        self.notifier.stopping("stopping: finishing recordings");
        let waited = self.config.stop_timeout();
        let deadline = Instant::now() + waited;
        let (tx, rx) = crossbeam_channel::bounded(self.cameras.len().max(1));
        let mut pending = Vec::new();
        for cam in &mut self.cameras {
            let state = std::mem::replace(&mut cam.state, CamState::Ended);
            if let CamState::Running { pipeline, .. } = state {
                let name = cam.name().to_string();
                pending.push(name.clone());
                let tx = tx.clone();
                // A thread each, so one camera's slow disk does not hold up the others and
                // the deadline holds.
                let spawned = std::thread::Builder::new()
                    .name(format!("fovea-stop-{name}"))
                    .spawn(move || {
                        let stats = pipeline.stop();
                        let _ = tx.send((name, stats));
                    });
                if let Err(e) = spawned {
                    tracing::error!("cannot start a thread to stop camera {}: {e}", cam.name());
                }
            }
        }
        drop(tx);
        while !pending.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok((name, stats)) => {
                    pending.retain(|n| *n != name);
                    tracing::info!("camera {name}: stopped. {}", stats.line());
                    for sink in &stats.sinks {
                        if let Some(r) = &sink.report {
                            tracing::info!("camera {name}: {}", r.summary);
                        }
                    }
                    if let Err(e) = stats.result() {
                        tracing::error!("camera {name}: {}", Chain(&e));
                    }
                }
                Err(_) => break,
            }
        }
        if !pending.is_empty() {
            return Err(DaemonError::StopTimeout {
                cameras: pending,
                waited,
            });
        }
        tracing::info!("stopped");
        Ok(())
    }
}

/// Stop a camera's pipeline (for a restart or its removal); it starts again at the next
/// poll if it is kept.
fn stop_camera(cam: &mut Camera) {
    let state = std::mem::replace(
        &mut cam.state,
        CamState::Waiting {
            until: Instant::now(),
            backoff: START_BACKOFF.0,
        },
    );
    if let CamState::Running { pipeline, .. } = state {
        let stats = pipeline.stop();
        tracing::info!("camera {}: stopped. {}", cam.name(), stats.line());
    }
    cam.recording = None;
    cam.reconnecting = None;
}

/// Follow one camera: start it when due, read its status events, note its progress.
/// Whether its pipeline started now.
fn poll_camera(
    cam: &mut Camera,
    now: Instant,
    stall: Duration,
    #[cfg(feature = "zenoh")] net: Option<&NetCtx<'_>>,
) -> bool {
    if let CamState::Waiting { until, backoff } = cam.state {
        if now < until {
            return false;
        }
        #[cfg(feature = "zenoh")]
        prepare_net(cam, net);
        #[cfg(feature = "zenoh")]
        let started = start_pipeline(&cam.checked, cam.net.as_ref());
        #[cfg(not(feature = "zenoh"))]
        let started = start_pipeline(&cam.checked);
        match started {
            Ok((pipeline, status, recording)) => {
                tracing::info!(
                    "camera {}: {}: {} ({})",
                    cam.name(),
                    cam.checked.config.source,
                    pipeline.stream().format,
                    pipeline.stream().card
                );
                cam.state = CamState::Running {
                    pipeline: Box::new(pipeline),
                    status,
                };
                cam.recording = recording;
                cam.frames_out = 0;
                cam.progress_at = now;
                cam.start_error = None;
                cam.stalled = false;
                cam.stats_at = None;
                return true;
            }
            Err(e) => {
                let reason = Chain(&e).to_string();
                if cam.start_error.as_ref() != Some(&reason) {
                    tracing::error!(
                        "camera {}: cannot start: {reason}; retrying every {:?} at most",
                        cam.name(),
                        START_BACKOFF.1
                    );
                } else {
                    tracing::debug!("camera {}: still cannot start: {reason}", cam.name());
                }
                cam.start_error = Some(reason);
                cam.settled = true;
                cam.state = CamState::Waiting {
                    until: now + backoff,
                    backoff: (backoff * 2).min(START_BACKOFF.1),
                };
            }
        }
        return false;
    }
    let CamState::Running { pipeline, status } = &cam.state else {
        return false;
    };
    let mut restart = false;
    let mut ended = false;
    while let Ok(event) = status.receiver().try_recv() {
        let Event::Status(s) = event else { continue };
        match s {
            Status::Disconnected { reason } => {
                tracing::warn!(
                    "camera {}: source lost ({reason}); reconnecting",
                    cam.name()
                );
                cam.reconnecting = Some(reason);
            }
            Status::Reconnected(info) => {
                tracing::info!("camera {}: reconnected: {}", cam.name(), info.format);
                cam.reconnecting = None;
                cam.progress_at = now;
            }
            Status::ViewsFailed { reason } => tracing::warn!("camera {}: {reason}", cam.name()),
            Status::ViewsChanged(change) => {
                tracing::info!("camera {}: new views in place: {change:?}", cam.name())
            }
            Status::SinkFailed { sink, reason } => {
                tracing::error!("camera {}: sink {sink} failed: {reason}", cam.name())
            }
            Status::ThreadPanicked { thread, message } => {
                tracing::error!(
                    "camera {}: the {thread} thread panicked ({message}); restarting the camera",
                    cam.name()
                );
                restart = true;
            }
            Status::EndOfStream => {
                tracing::info!("camera {}: the source ended", cam.name());
                ended = true;
            }
            Status::Stopped => ended = true,
            Status::Streaming(_) | Status::ViewsMissing { .. } => {}
        }
    }
    // Statistics (a lock and a sort of the latency window) at most every 100 ms; status
    // events every tick.
    if !ended
        && !restart
        && cam
            .stats_at
            .is_some_and(|t| now.duration_since(t) < STATS_EVERY)
    {
        return false;
    }
    cam.stats_at = Some(now);
    let stats = pipeline.stats();
    if stats.frames_out > cam.frames_out {
        cam.frames_out = stats.frames_out;
        cam.progress_at = now;
        cam.settled = true;
        if cam.stalled {
            tracing::info!("camera {}: frames flow again", cam.name());
            cam.stalled = false;
        }
    } else if !cam.stalled && cam.reconnecting.is_none() && now - cam.progress_at >= stall {
        tracing::error!(
            "camera {}: no frame published for {:?} and its source is not reconnecting: \
             wedged; the watchdog is no longer fed",
            cam.name(),
            now - cam.progress_at
        );
        cam.stalled = true;
    }
    #[cfg(feature = "zenoh")]
    if let (Some(n), Some(ctx)) = (&cam.net, net) {
        let every = Duration::from_secs_f64(ctx.publish.stats_interval_s);
        if cam
            .stats_published_at
            .is_none_or(|t| now.duration_since(t) >= every)
        {
            cam.stats_published_at = Some(now);
            n.publish_stats(&stats);
        }
    }
    cam.last_stats = Some(stats);
    if restart {
        stop_camera(cam);
    } else if ended && pipeline.is_finished() {
        let state = std::mem::replace(&mut cam.state, CamState::Ended);
        if let CamState::Running { pipeline, .. } = state {
            let stats = pipeline.stop();
            tracing::info!("camera {}: finished. {}", cam.name(), stats.line());
            cam.last_stats = Some(stats);
        }
        cam.settled = true;
    }
    false
}

/// Whether a camera keeps the watchdog fed.
fn alive(cam: &Camera, now: Instant, stall: Duration) -> bool {
    feeds_watchdog(
        matches!(cam.state, CamState::Running { .. }),
        cam.reconnecting.is_some(),
        now.duration_since(cam.progress_at),
        stall,
    )
}

/// The watchdog rule: a camera not running (its start being retried, or its source ended)
/// or reconnecting is legitimately quiet; a running one must have published a frame within
/// `stall`.
fn feeds_watchdog(
    running: bool,
    reconnecting: bool,
    since_frame: Duration,
    stall: Duration,
) -> bool {
    !running || reconnecting || since_frame < stall
}

fn recording_status(state: &RollingState) -> String {
    let mib = state.bytes_on_disk as f64 / (1u64 << 20) as f64;
    match &state.stopped {
        Some(reason) => format!("recording STOPPED ({reason}), {mib:.1} MiB kept"),
        None => format!(
            "recording {} frames, {} segments closed, {mib:.1} MiB",
            state.frames_written, state.segments_closed
        ),
    }
}

fn camera_status(cam: &Camera) -> String {
    let name = cam.name();
    let rec = cam
        .recording
        .as_ref()
        .map(|r| recording_status(&r.lock().unwrap_or_else(PoisonError::into_inner)));
    let body = match &cam.state {
        CamState::Waiting { .. } => match &cam.start_error {
            Some(e) => format!("not started, retrying: {e}"),
            None => "starting".into(),
        },
        CamState::Ended => "source ended".into(),
        CamState::Running { .. } => {
            if let Some(reason) = &cam.reconnecting {
                format!("reconnecting ({reason})")
            } else if let Some(s) = &cam.last_stats {
                let ms = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1}"));
                let network = s
                    .sinks
                    .iter()
                    .find(|k| k.name == "zenoh")
                    .map(|k| format!(", network {} sent, {} dropped", k.consumed, k.dropped))
                    .unwrap_or_default();
                format!(
                    "{:.1} fps, latency p50 {} p99 {} ms, dropped {} (queue {}, source {}, \
                     decode {}), {} frames{network}{}",
                    s.fps_out,
                    ms(s.latency_ms_p50),
                    ms(s.latency_ms_p99),
                    s.dropped_queue + s.source_dropped + s.dropped_decode,
                    s.dropped_queue,
                    s.source_dropped,
                    s.dropped_decode,
                    s.frames_out,
                    if cam.stalled { ", WEDGED" } else { "" }
                )
            } else {
                "started".into()
            }
        }
    };
    match rec {
        Some(r) => format!("{name}: {body}; {r}"),
        None => format!("{name}: {body}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_running_camera_without_frames_starves_the_watchdog_unless_reconnecting() {
        let stall = Duration::from_secs(5);
        let (quiet, fresh) = (Duration::from_secs(6), Duration::from_millis(100));
        assert!(feeds_watchdog(true, false, fresh, stall));
        assert!(
            !feeds_watchdog(true, false, quiet, stall),
            "a wedged camera"
        );
        assert!(feeds_watchdog(true, true, quiet, stall), "reconnecting");
        assert!(
            feeds_watchdog(false, false, quiet, stall),
            "start retried or ended"
        );
    }

    #[test]
    fn a_reload_restarts_a_camera_only_for_pipeline_settings() {
        let a: CameraConfig =
            ron::from_str(r#"(name: "c", source: "pattern:GREY:64x48@30", calibration: "x.ron")"#)
                .unwrap();
        let mut b = a.clone();
        b.calibration = "y.ron".into();
        b.views = Some("v.ron".into());
        assert!(
            same_pipeline(&a, &b),
            "calibration and views are swapped in place"
        );
        b.interp = "nearest".into();
        assert!(!same_pipeline(&a, &b));
        let mut c = a.clone();
        c.record = Some(crate::record::rolling::RollingConfig::new("/r"));
        assert!(!same_pipeline(&a, &c));
    }
}
