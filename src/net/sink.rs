//! The Zenoh side of one camera: [`NetCamera`] (its `info` queryable, its statistics, the
//! state both share with its sinks) and [`ZenohSink`], the pipeline sink that publishes
//! its views, status and attention output.
//!
//! Keys, for camera `C`:
//!
//! | key | what | congestion control |
//! |---|---|---|
//! | `fovea/C/view/NAME` | [header](super::header) + pixels, every frame | Drop; express unless the sink lends shared memory |
//! | `fovea/C/attention` | the attention stage's output (JSON) | Drop, express |
//! | `fovea/C/stats` | the pipeline's statistics (JSON), periodic | Drop |
//! | `fovea/C/status` | status changes (JSON) | Block |
//! | `fovea/C/info` | queryable: stream, calibration, views (JSON) | replies |
//!
//! Views, attention and statistics lose samples to a slow subscriber rather than wait
//! for it (the next one replaces them); status changes are rare, small and not repeated,
//! so they are the only samples that wait for room (Block). The sink consumes from its
//! own bounded channel: a stalled network fills that channel, whose oldest items are then
//! dropped and counted in the sink's [`SinkStats`](crate::pipeline::SinkStats); capture
//! never waits. The sink's thread stamps each view's header. A view rendered into a
//! buffer the sink lent the pipeline (`super::shm`) goes out as that buffer, its header
//! written in place, put by the sink's thread itself, and so does a view too small for
//! shared memory (copied in microseconds): the views of a frame are queued back to back
//! and share the transport's batches, one write and one wake-up per subscriber rather than
//! one per view. A view that must be copied into the pool (or into the transport) goes to
//! its lane, a thread of its own, so large copies run side by side (see `Lane`).

use super::header::{fnv1a64, fourcc_str, Clock, ViewHeader, HEADER_LEN};
use super::shm::ShmLender;
use crate::calib::Calibration;
use crate::pipeline::{
    AttentionOutput, Sink, SinkError, SinkInput, SinkItem, SinkReport, Stats, Status, ViewFilter,
    ViewFrame,
};
use crate::remap::PixelAllocator;
use crate::source::{SourceSpec, StreamInfo};
use crate::view::{ViewConfig, ViewSpec};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Queryable;
use zenoh::sample::SampleKind;
use zenoh::session::{TransportEventsListener, ZenohId};
use zenoh::shm::{GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder};
use zenoh::{Session, Wait};

/// Samples at least this large go through shared memory when it is on.
pub const SHM_MIN_BYTES: usize = 16 * 1024;

/// What a camera publishes (the daemon's `publish` section, one for every camera).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PublishOptions {
    /// Only these views; `None`: every view.
    pub views: Option<Vec<String>>,
    /// Items the sink's channel holds before its oldest is dropped (1..=64).
    pub depth: usize,
    /// Also the attention stage's output, when the camera runs it.
    pub attention: bool,
    /// Shared memory for samples of at least 16 KiB, in a pool of this many MiB per
    /// camera (0: off, every sample is copied into the transport).
    pub shared_memory_mb: u32,
    /// Seconds between two `stats` samples (0.1..=3600).
    pub stats_interval_s: f64,
}

impl Default for PublishOptions {
    fn default() -> Self {
        PublishOptions {
            views: None,
            depth: 4,
            attention: true,
            shared_memory_mb: 32,
            stats_interval_s: 1.0,
        }
    }
}

impl PublishOptions {
    /// What is wrong with these options, as (field, problem).
    pub fn problem(&self) -> Option<(&'static str, String)> {
        if !(1..=64).contains(&self.depth) {
            return Some((
                "depth",
                format!("{} is out of range: expected 1 to 64", self.depth),
            ));
        }
        if self.shared_memory_mb > 4096 {
            return Some((
                "shared_memory_mb",
                format!(
                    "{} is out of range: expected 0 to 4096",
                    self.shared_memory_mb
                ),
            ));
        }
        let s = self.stats_interval_s;
        if !(s.is_finite() && (0.1..=3600.0).contains(&s)) {
            return Some((
                "stats_interval_s",
                format!("{s} is out of range: expected 0.1 to 3600 seconds"),
            ));
        }
        None
    }
}

/// Why a camera's publishing could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The Zenoh session did not open.
    #[error("cannot open the Zenoh session: {0}")]
    Session(String),
    /// A key could not be declared.
    #[error("cannot declare {what} on '{key}': {message}")]
    Declare {
        /// Publisher, queryable.
        what: &'static str,
        /// The key expression.
        key: String,
        /// Zenoh's message.
        message: String,
    },
    /// The shared-memory pool could not be made.
    #[error("cannot make the {mb} MiB shared-memory pool: {message}")]
    Shm {
        /// Its size.
        mb: u32,
        /// Zenoh's message.
        message: String,
    },
}

/// How long a view waits for room in a peer's queue before it is dropped, µs: Zenoh's
/// `wait_before_drop` (1 ms by default), what a view that fits one batch gets (a view sent
/// from shared memory, a view under 64 KiB). A view cut into fragments (every copied view
/// above 64 KiB) gets [`FRAGMENTS_WAIT_US`] more, in all.
///
/// Once a view is dropped for a peer, the peer's queue is marked congested and the next
/// views for it are dropped at once until it frees a batch, so a peer that reads nothing
/// costs one such wait, not one per view; a peer that reads a little at a time can hold a
/// put (and the peers after it) this long each time it frees a batch. Measured at 30 fps to
/// 4 subscribers over TCP, Rgb8 (`fovea bench net --transports tcp --outputs rgb8`,
/// alternated, benches/results/net-2026-12-24-budget.txt), where every loss was Zenoh's
/// deadline for one peer (then the rest of that frame's views to it): beside two processes
/// burning 4 ms of every 10 ms, Zenoh's 1 ms and the 3 ms more for fragments we had lost
/// 175 views in 12 cases, 2 + 6 ms 36 in 16, 3 + 10 ms 15 in 16; with nothing beside it,
/// 50 in 16, 3 + 10 ms 2 in 24. `whole`'s p50 moved 2.21 → 2.46 ms under the hogs, 1.65 →
/// 1.68 without. Beside a fifth subscriber taking 20 ms a sample (`--slow-subscriber-ms
/// 20`, 640×480 Rgb8, 6 cases each), the other four lost nothing over TCP (35 views with
/// 1 + 3 ms) and their `whole` p99 rose from 4.9–8.2 ms to 4.4–17: the slow peer's waits
/// delay about one view in a hundred for the others by up to the budget.
pub const DROP_WAIT_US: u32 = 3000;

/// The further wait of a view cut into fragments, µs, beyond [`DROP_WAIT_US`]: Zenoh's
/// `max_wait_before_drop_fragments`, its default 50 ms. Zenoh doubles the wait from one
/// fragment to the next until this is used up, so a fragmented view is dropped at most
/// 13 ms after its first fragment was queued (with the rest of its fragments), within a
/// 30 fps frame interval: a peer that reads nothing cannot hold the sink or another peer
/// longer than that (`tests/net_zenoh.rs`: the other subscriber reads on).
pub const FRAGMENTS_WAIT_US: u32 = 10_000;

/// Batches (of 64 KiB) in each peer's queue for the Data priority, the views' (Zenoh's
/// default is 2, its maximum 16).
///
/// A view above 64 KiB is cut into fragments, one batch each, and a message (a
/// fragment; a copied view, express, one batch each too; a frame's lent views share one) that
/// finds no free batch in time ([`DROP_WAIT_US`], and [`FRAGMENTS_WAIT_US`] more for a
/// fragmented view) is dropped, with the rest of its view. With
/// 2 batches a frame's views can only be queued as fast as Zenoh's single transmit thread
/// writes the batches before them, peer after peer, and any delay of that thread drops
/// views. 16 batches (1 MiB a peer, allocated only when used) take a frame's views for
/// every peer at once: measured at 30 fps to 4 subscribers (`fovea bench net`,
/// benches/results/net-2026-12-18.txt), losses through shared memory went from 400 to 0
/// in 8 runs and over TCP from 489 to 150 (only Rgb8, whose frames are larger than 1 MiB).
/// A peer that really does not keep up still loses views, and holds the sink only for
/// the bounded waits of [`DROP_WAIT_US`] and [`FRAGMENTS_WAIT_US`].
pub const DATA_QUEUE_BATCHES: u32 = 16;

/// Views copied into the transport at least this large, header included, go at Zenoh's
/// DataLow priority, the others at Data ([`view_priority`]).
pub const LOW_PRIORITY_BYTES: usize = 512 * 1024;

/// The priority of a view's samples of `bytes` (header included): DataLow when they are
/// copied into the transport for some peer (`lends` false: the camera lends no shared
/// memory, or a peer cannot map it) and at least [`LOW_PRIORITY_BYTES`], else Data.
///
/// Zenoh queues at most [`DATA_QUEUE_BATCHES`] batches of 64 KiB (1 MiB) for a peer and a
/// priority, and an Rgb8 frame's default views are 1.1 MB (`whole` 768 KiB, the other four
/// 320 KiB). All at Data, the last views of a frame found the queue full and waited for
/// Zenoh's transmit thread, which a loaded host could hold past [`DROP_WAIT_US`]: over TCP
/// beside two processes burning 4 ms of every 10 ms, 42 views (all of them small ones,
/// queued behind `whole`) were lost in 24 cases. With the views of half a queue or more at
/// DataLow, each priority's queue takes a frame's views at once: none lost in 24,
/// alternated, and the other views' p50 lower in 23 of the 24 pairs, as they no longer
/// wait behind `whole` (`benches/results/net-2026-12-24-priority.txt`). A camera that
/// lends shared memory keeps every view at Data while every peer maps it: its samples are a
/// few bytes on the wire to a peer on the same host, and one priority lets a frame's views
/// share one batch (with `whole` at DataLow its p50 median was 0.05 ms higher). While a
/// peer that cannot map it is connected (a remote one, or one with shared memory off),
/// Zenoh copies the lent views for that peer into its queue, so they are spread as copied
/// ones are ([`NetCamera::copying_peers`]; over TCP beside two CPU hogs, 11 views were
/// lost in 32 cases with them all at Data, none in 32 spread,
/// `benches/results/net-2026-12-24-peers.txt`). With `shared_memory_mb: 0` a camera's views are
/// copied for every peer (README, "Publishing over Zenoh").
pub fn view_priority(bytes: usize, lends: bool) -> Priority {
    if lends || bytes < LOW_PRIORITY_BYTES {
        Priority::Data
    } else {
        Priority::DataLow
    }
}

/// The publisher's transmit settings [`open_session`] puts into a configuration:
/// [`DROP_WAIT_US`] and [`FRAGMENTS_WAIT_US`] before a view is dropped,
/// [`DATA_QUEUE_BATCHES`] for the Data and DataLow priorities.
pub fn tune_publisher(config: &mut zenoh::Config) -> Result<(), NetError> {
    let queue = "transport/link/tx/queue";
    let drop = format!("{queue}/congestion_control/drop");
    for (key, value) in [
        (format!("{drop}/wait_before_drop"), DROP_WAIT_US.to_string()),
        (
            format!("{drop}/max_wait_before_drop_fragments"),
            FRAGMENTS_WAIT_US.to_string(),
        ),
        (format!("{queue}/size/data"), DATA_QUEUE_BATCHES.to_string()),
        (
            format!("{queue}/size/data_low"),
            DATA_QUEUE_BATCHES.to_string(),
        ),
    ] {
        config
            .insert_json5(&key, &value)
            .map_err(|e| NetError::Session(format!("{key}: {e}")))?;
    }
    Ok(())
}

/// Open the daemon's Zenoh session (synchronously) from `config` (made by
/// [`NetConfig::zenoh_config`](super::config::NetConfig::zenoh_config), whose security
/// settings it keeps), with the transmit settings of [`tune_publisher`].
pub fn open_session(mut config: zenoh::Config) -> Result<Session, NetError> {
    check_runtime_env()?;
    tune_publisher(&mut config)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| NetError::Session(e.to_string()))
}

/// A subscriber's configuration on the daemon's host: peer mode, connected to
/// `endpoint` only, listening nowhere, no scouting; shared memory on or off. (What the
/// benchmark, the tests and any local Rust client use; a remote one adds its TLS.) Such
/// a client gets its samples sooner with [`LOCAL_SUBSCRIBER_RUNTIME`] in its environment.
/// Fails on a `ZENOH_RUNTIME` setting Zenoh would panic on.
pub fn subscriber_config(endpoint: &str, shm: bool) -> Result<zenoh::Config, NetError> {
    check_runtime_env()?;
    let mut c = zenoh::Config::default();
    let connect = format!("[\"{endpoint}\"]");
    for (key, value) in [
        ("mode", "\"peer\""),
        ("connect/endpoints", connect.as_str()),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
        (
            "transport/shared_memory/enabled",
            if shm { "true" } else { "false" },
        ),
    ] {
        c.insert_json5(key, value)
            .map_err(|e| NetError::Session(format!("{key}: {e}")))?;
    }
    Ok(c)
}

/// The Zenoh runtime a subscriber on the daemon's host should run with, as the value of
/// [`ZENOH_RUNTIME`](RUNTIME_ENV) in its environment (Zenoh reads it once per process,
/// when its first session opens): its receive tasks handed over to the thread that reads
/// the sockets.
///
/// With Zenoh's defaults a sample crosses three threads in the subscriber before its
/// callback runs: the `net` runtime's thread sees the socket ready and wakes a task of
/// the `rx` runtime, whose worker wakes its sibling. On two cores that are rendering the
/// frame's other views, every such wake waits for a core. Measured at 30 fps, the default
/// views through shared memory to 4 subscribers, Rgb8 (`fovea bench net --transports shm
/// --outputs rgb8`, alternated runs, 36 cases each, benches/results/idle-2026-12-24.txt):
/// the 512×512 view's p50 median 0.37 → 0.33 ms, cases above 0.5 ms 7 → 3.
pub const LOCAL_SUBSCRIBER_RUNTIME: &str = "(rx: (handover: net))";

/// The environment variable Zenoh reads its runtime's threads from.
pub const RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// Zenoh's runtime parameters as `ZENOH_RUNTIME` spells them (zenoh-runtime 1.10's
/// `RuntimeParam` per runtime, parsed with the same RON version), to refuse a bad value
/// with an error: Zenoh itself panics on one when the first session opens.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RuntimeParams {
    app: Option<RuntimeParam>,
    acc: Option<RuntimeParam>,
    tx: Option<RuntimeParam>,
    rx: Option<RuntimeParam>,
    net: Option<RuntimeParam>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // Read by Zenoh; parsed here only to check them.
struct RuntimeParam {
    worker_threads: Option<usize>,
    max_blocking_threads: Option<usize>,
    handover: Option<ZRuntime>,
}

/// Zenoh's name of a runtime (and RON's in an error: "… in enum `ZRuntime`").
#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum ZRuntime {
    App,
    Acc,
    Tx,
    Rx,
    Net,
}

/// What is wrong with `value` as a `ZENOH_RUNTIME` setting, if anything.
pub fn runtime_problem(value: &str) -> Option<String> {
    // Zenoh's own options: `Some` implied, as in `(rx: (handover: net))`.
    let options =
        ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    let params: RuntimeParams = match options.from_str(value) {
        Ok(p) => p,
        Err(e) => return Some(e.to_string()),
    };
    let all = [params.app, params.acc, params.tx, params.rx, params.net];
    for p in all.iter().flatten() {
        if p.worker_threads == Some(0) || p.max_blocking_threads == Some(0) {
            return Some("a runtime needs at least one thread".into());
        }
    }
    None
}

/// Refuse a `ZENOH_RUNTIME` in this process's environment that Zenoh would panic on.
fn check_runtime_env() -> Result<(), NetError> {
    match std::env::var(RUNTIME_ENV) {
        Ok(v) => match runtime_problem(&v) {
            Some(p) => Err(NetError::Session(format!(
                "environment variable {RUNTIME_ENV}={v:?}: {p} (expected e.g. \
                 {LOCAL_SUBSCRIBER_RUNTIME:?})"
            ))),
            None => Ok(()),
        },
        Err(std::env::VarError::NotPresent) => Ok(()),
        Err(e) => Err(NetError::Session(format!(
            "environment variable {RUNTIME_ENV}: {e}"
        ))),
    }
}

/// The `tcp/127.0.0.1:PORT` locator a session listens on (the port Zenoh chose for a
/// `tcp/127.0.0.1:0` endpoint), if any.
pub fn loopback_locator(session: &Session) -> Option<String> {
    session
        .info()
        .locators()
        .wait()
        .into_iter()
        .map(|l| l.to_string())
        .find(|l| l.starts_with("tcp/127.0.0.1:"))
}

/// The clock a source's timestamps are on.
pub fn clock_of(source: &SourceSpec) -> Clock {
    match source {
        // libcamera stamps frames with the kernel buffer's CLOCK_MONOTONIC too.
        SourceSpec::V4l2(_) | SourceSpec::Libcamera(_) => Clock::Monotonic,
        SourceSpec::Replay(_) => Clock::Recording,
        SourceSpec::Sim(_) | SourceSpec::Pattern(_) => Clock::Synthetic,
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A view's parameters' hash: [`fnv1a64`] of their JSON (as `info` lists them).
pub fn view_hash(spec: &ViewSpec) -> u64 {
    serde_json::to_vec(spec).map_or(0, |b| fnv1a64(&b))
}

/// A calibration's identity: its RON text and that text's [`fnv1a64`].
fn calibration_identity(calibration: &Calibration) -> (String, u64) {
    let ron = calibration.to_ron();
    let hash = fnv1a64(ron.as_bytes());
    (ron, hash)
}

/// A view as last published.
#[derive(Debug, Clone)]
struct SeenView {
    width: u32,
    height: u32,
    stride: u32,
    format: &'static str,
    last_sequence: u64,
}

#[derive(Debug, Clone)]
struct Configured {
    calibration_ron: String,
    calibration_hash: u64,
    views: Vec<ViewSpec>,
}

impl Configured {
    fn new(calibration: &Calibration, views: &ViewConfig) -> Configured {
        let (calibration_ron, calibration_hash) = calibration_identity(calibration);
        Configured {
            calibration_ron,
            calibration_hash,
            views: views.views.clone(),
        }
    }
}

/// What the `info` queryable answers and the sinks stamp: shared by a camera's
/// [`NetCamera`] and its sinks.
#[derive(Debug)]
struct CameraState {
    camera: String,
    clock: Clock,
    current: Configured,
    /// A view set being swapped in; current from the sink's next `ViewsChanged`.
    pending: Option<Configured>,
    stream: Option<StreamInfo>,
    seen: BTreeMap<String, SeenView>,
}

impl CameraState {
    fn info(&self) -> serde_json::Value {
        let c = &self.current;
        let views: Vec<serde_json::Value> = c
            .views
            .iter()
            .map(|spec| {
                let name = spec.name();
                let seen = self.seen.get(name);
                serde_json::json!({
                    "name": name,
                    "key": format!("fovea/{}/view/{name}", self.camera),
                    "spec": spec,
                    "params_hash": format!("{:016x}", view_hash(spec)),
                    "width": seen.map(|s| s.width),
                    "height": seen.map(|s| s.height),
                    "stride": seen.map(|s| s.stride),
                    "format": seen.map(|s| s.format),
                    "last_sequence": seen.map(|s| s.last_sequence),
                })
            })
            .collect();
        serde_json::json!({
            "camera": self.camera,
            "header_version": super::header::VERSION,
            "header_len": HEADER_LEN,
            "clock": self.clock,
            "keys": {
                "views": format!("fovea/{}/view/*", self.camera),
                "stats": format!("fovea/{}/stats", self.camera),
                "status": format!("fovea/{}/status", self.camera),
                "attention": format!("fovea/{}/attention", self.camera),
            },
            "stream": self.stream,
            "calibration": {
                "hash": format!("{:016x}", c.calibration_hash),
                "ron": c.calibration_ron,
            },
            "views": views,
        })
    }
}

type Shared = Arc<Mutex<CameraState>>;

/// One camera's publishing: the `info` queryable and the statistics publisher, which
/// outlive the camera's pipeline restarts, and the [`ZenohSink`] each pipeline start gets
/// from [`NetCamera::sink`].
pub struct NetCamera {
    session: Session,
    camera: String,
    options: PublishOptions,
    state: Shared,
    shm: Option<Arc<ShmProvider<PosixShmProviderBackend>>>,
    stats: Publisher<'static>,
    _info: Queryable<()>,
    /// The connected peers that do not map shared memory, kept by `_transports`.
    copying: Arc<CopyingPeers>,
    _transports: Option<TransportEventsListener<()>>,
    /// Also publish each view as a ROS 2 image ([`super::ros`]).
    ros: Option<super::ros::RosConfig>,
    /// The scheduler slice of the sink's delivery threads, µs ([`super::slice`]).
    slice_us: u32,
}

/// A publisher on `key`. Samples that wait for room (Block: status changes) go at
/// InteractiveHigh, ahead of any view; the others at `priority` (see [`view_priority`]).
fn declare_publisher(
    session: &Session,
    key: String,
    congestion: CongestionControl,
    express: bool,
    priority: Priority,
    encoding: Encoding,
) -> Result<Publisher<'static>, NetError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(congestion)
        .express(express)
        .priority(if congestion == CongestionControl::Block {
            Priority::InteractiveHigh
        } else {
            priority
        })
        .encoding(encoding)
        .wait()
        .map_err(|e| NetError::Declare {
            what: "a publisher",
            key,
            message: e.to_string(),
        })
}

impl NetCamera {
    /// Declare camera `camera`'s `info` queryable and `stats` publisher on `session`, and
    /// its shared-memory pool when `options` asks for one.
    pub fn declare(
        session: &Session,
        camera: &str,
        calibration: &Calibration,
        views: &ViewConfig,
        clock: Clock,
        options: PublishOptions,
    ) -> Result<NetCamera, NetError> {
        let state = Arc::new(Mutex::new(CameraState {
            camera: camera.to_string(),
            clock,
            current: Configured::new(calibration, views),
            pending: None,
            stream: None,
            seen: BTreeMap::new(),
        }));
        let key = format!("fovea/{camera}/info");
        let shared = state.clone();
        let info = session
            .declare_queryable(key.clone())
            .callback(move |query| {
                let body = lock(&shared).info().to_string();
                if let Err(e) = query
                    .reply(query.key_expr().clone(), body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
                {
                    tracing::debug!("info reply: {e}");
                }
            })
            .wait()
            .map_err(|e| NetError::Declare {
                what: "the info queryable",
                key,
                message: e.to_string(),
            })?;
        let stats = declare_publisher(
            session,
            format!("fovea/{camera}/stats"),
            CongestionControl::Drop,
            false,
            Priority::Data,
            Encoding::APPLICATION_JSON,
        )?;
        let shm = match options.shared_memory_mb {
            0 => None,
            mb => Some(Arc::new(
                ShmProviderBuilder::default_backend(mb as usize * (1 << 20))
                    .wait()
                    .map_err(|e| NetError::Shm {
                        mb,
                        message: e.to_string(),
                    })?,
            )),
        };
        let copying = Arc::new(CopyingPeers::default());
        // Only a camera that lends shared memory has views whose priority depends on it.
        let transports = shm
            .as_ref()
            .map(|_| copying.watch(session, camera))
            .transpose()?;
        Ok(NetCamera {
            session: session.clone(),
            camera: camera.to_string(),
            options,
            state,
            shm,
            stats,
            _info: info,
            copying,
            _transports: transports,
            ros: None,
            slice_us: super::slice::PUBLISHER_SLICE_US,
        })
    }

    /// Also publish every view as a ROS 2 `sensor_msgs/msg/Image` in rmw_zenoh's scheme
    /// (the `ros` part of the network section), from the next pipeline on.
    pub fn set_ros(&mut self, ros: Option<super::ros::RosConfig>) {
        self.ros = ros;
    }

    /// The scheduler slice, µs, of the threads that deliver this camera's samples — the
    /// sink's thread, each view's lane and (process-wide) Zenoh's runtime threads — from
    /// the next pipeline on ([`super::slice`]; the `network` section's
    /// `scheduler_slice_us`). Default [`PUBLISHER_SLICE_US`](super::PUBLISHER_SLICE_US);
    /// 0 leaves their scheduling alone. Fails (and keeps the slice it had) outside 100 to
    /// 100000 µs.
    pub fn set_scheduler_slice(&mut self, us: u32) -> std::io::Result<()> {
        super::slice::check(us)?;
        self.slice_us = us;
        Ok(())
    }

    /// A sink for the camera's next pipeline.
    pub fn sink(&self) -> ZenohSink {
        ZenohSink {
            session: self.session.clone(),
            camera: self.camera.clone(),
            options: self.options.clone(),
            state: self.state.clone(),
            shm: self.shm.clone(),
            // Half the pool lent to the pipeline (views rendered in place), half for the
            // copies of the others.
            lender: self.shm.as_ref().map(|p| {
                let pool = self.options.shared_memory_mb as usize * (1 << 20);
                Arc::new(ShmLender::new(p.clone(), pool / 2))
            }),
            views: HashMap::new(),
            status: None,
            attention: None,
            calibration_hash: lock(&self.state).current.calibration_hash,
            counts: Arc::new(Counts::default()),
            copying: self.copying.clone(),
            ros: self.ros.clone(),
            slice_us: self.slice_us,
            sliced: false,
        }
    }

    /// A new calibration and view set for a restarted pipeline (in place at once).
    pub fn configure(&self, calibration: &Calibration, views: &ViewConfig) {
        let mut s = lock(&self.state);
        s.current = Configured::new(calibration, views);
        s.pending = None;
        s.seen.clear();
    }

    /// A calibration and view set about to be swapped into the running pipeline: in place
    /// from the sink's `ViewsChanged` on, so frames keep the identity they were made with.
    pub fn pending(&self, calibration: &Calibration, views: &ViewConfig) {
        lock(&self.state).pending = Some(Configured::new(calibration, views));
    }

    /// The source's clock changed (a restart with another source).
    pub fn set_clock(&self, clock: Clock) {
        lock(&self.state).clock = clock;
    }

    /// Publish the camera's statistics on `fovea/<camera>/stats`.
    pub fn publish_stats(&self, stats: &Stats) {
        let body = serde_json::json!({ "camera": self.camera, "stats": stats });
        if let Err(e) = self.stats.put(body.to_string()).wait() {
            tracing::debug!("camera {}: stats not published: {e}", self.camera);
        }
    }

    /// What the `info` queryable answers now (JSON).
    pub fn info(&self) -> serde_json::Value {
        lock(&self.state).info()
    }

    /// Its publishing options.
    pub fn options(&self) -> &PublishOptions {
        &self.options
    }

    /// How many connected peers cannot map the camera's shared memory (0 when it has
    /// none: then every view is copied anyway). While there is one, Zenoh copies the lent
    /// views for it and the large ones go at DataLow ([`view_priority`]).
    pub fn copying_peers(&self) -> usize {
        self.copying.count()
    }
}

/// The session's peers whose transport does not map shared memory, by Zenoh id, kept
/// from Zenoh's transport events.
#[derive(Default)]
struct CopyingPeers {
    ids: Mutex<HashSet<ZenohId>>,
    /// `ids.len()`, read by the sink once per view.
    count: AtomicUsize,
}

impl CopyingPeers {
    fn count(&self) -> usize {
        self.count.load(Ordering::Relaxed)
    }

    /// Follow `session`'s transports (those already open included) from now on.
    fn watch(
        self: &Arc<Self>,
        session: &Session,
        camera: &str,
    ) -> Result<TransportEventsListener<()>, NetError> {
        let peers = self.clone();
        let name = camera.to_string();
        session
            .info()
            .transport_events_listener()
            .history(true)
            .callback(move |event| {
                let t = event.transport();
                let mut ids = lock(&peers.ids);
                let changed = match event.kind() {
                    SampleKind::Put => !t.is_shm() && ids.insert(*t.zid()),
                    SampleKind::Delete => ids.remove(t.zid()),
                };
                peers.count.store(ids.len(), Ordering::Relaxed);
                if !changed {
                    return;
                }
                let n = ids.len();
                if event.kind() == SampleKind::Put {
                    tracing::info!(
                        "camera {name}: peer {} cannot map shared memory ({n} such peer(s)): \
                         Zenoh copies the views for it, the large ones at DataLow",
                        t.zid()
                    );
                } else {
                    tracing::info!(
                        "camera {name}: peer {} gone ({n} peer(s) left that cannot map shared \
                         memory)",
                        t.zid()
                    );
                }
            })
            .wait()
            .map_err(|e| NetError::Declare {
                what: "a transport listener",
                key: format!("the session's transports (camera {camera})"),
                message: e.to_string(),
            })
    }
}

/// What a camera's sink and its lanes counted (shared: each lane publishes on its own
/// thread).
#[derive(Debug, Default)]
struct Counts {
    views: AtomicU64,
    via_shm: AtomicU64,
    /// Of those, samples sent from the very buffer the view was rendered into.
    in_place: AtomicU64,
    shm_fallbacks: AtomicU64,
    put_errors: AtomicU64,
    status: AtomicU64,
    attention: AtomicU64,
}

impl Counts {
    fn put_error(&self, camera: &str, key: &str, e: &dyn std::fmt::Display) {
        if self.put_errors.fetch_add(1, Ordering::Relaxed) == 0 {
            tracing::warn!("camera {camera}: cannot publish on {key}: {e}");
        } else {
            tracing::debug!("camera {camera}: cannot publish on {key}: {e}");
        }
    }
}

/// A view's publishers and what its samples are stamped with (the sink's thread keeps
/// the stamp; the lane publishes).
struct ViewPub {
    spec: Arc<ViewSpec>,
    hash: u64,
    /// The priorities it was declared with ([`ZenohSink::class`]).
    class: (Priority, Priority),
    lane: Lane,
}

/// What publishes one view's samples: its Zenoh publisher, its ROS 2 topic when the
/// network section asks for one, the camera's shared-memory pool.
struct Publishing {
    camera: String,
    publisher: Publisher<'static>,
    ros: Option<super::ros::RosPublisher>,
    shm: Option<Arc<ShmProvider<PosixShmProviderBackend>>>,
    /// The identity of the sink's lender, whose buffers are published as they are.
    lender: Option<u64>,
    counts: Arc<Counts>,
}

/// One view's sample, stamped, for its lane.
struct LaneJob {
    frame: Arc<ViewFrame>,
    header: ViewHeader,
}

/// The views of a frame come out of the pipeline's workers at nearly the same instant;
/// copied and published one after another from the sink's thread, the last waited for the
/// others' shared-memory copies and puts (about 0.1 ms each for an Rgb8 view, measured on
/// 24 Dec). So each view has a lane: a thread of its own, fed by a channel of one job, that
/// copies and puts its samples while the other views' lanes do theirs. Views that need no
/// copy (rendered in the pool, or a few KiB) skip the lane: the hand-off to another thread
/// costs a wake-up, more than their put (see `ZenohSink::view`). A lane that is still busy
/// with its last sample (a peer's full queue holds a put up to [`DROP_WAIT_US`]) makes the
/// sink's thread wait, so what cannot be sent in time is dropped where it always was: at
/// the oldest end of the sink's own channel, counted in its statistics. A lane whose thread
/// cannot be started publishes on the sink's thread instead.
struct Lane {
    /// The view's publishers, shared with the lane's thread.
    publishing: Arc<Publishing>,
    /// Samples handed to the lane's thread and not yet put.
    pending: Arc<AtomicUsize>,
    /// The lane's thread and its channel; `None` when it could not be started.
    tx: Option<crossbeam_channel::Sender<LaneJob>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Lane {
    fn start(view: &str, publishing: Publishing) -> Lane {
        let publishing = Arc::new(publishing);
        // One job waits while the lane publishes the one before: a frame's sample, then the
        // next frame's.
        let (tx, rx) = crossbeam_channel::bounded::<LaneJob>(1);
        let p = publishing.clone();
        let pending = Arc::new(AtomicUsize::new(0));
        let done = pending.clone();
        let spawned = std::thread::Builder::new()
            .name(format!("fovea-zv-{view}").chars().take(15).collect())
            .spawn(move || {
                for job in rx.iter() {
                    p.publish(&job);
                    done.fetch_sub(1, Ordering::AcqRel);
                }
            });
        match spawned {
            Ok(thread) => Lane {
                publishing,
                pending,
                tx: Some(tx),
                thread: Some(thread),
            },
            Err(e) => {
                tracing::warn!(
                    "camera {}: view {view}: no thread of its own ({e}); publishing it from \
                     the sink's",
                    publishing.camera
                );
                Lane {
                    publishing,
                    pending,
                    tx: None,
                    thread: None,
                }
            }
        }
    }

    /// Whether every sample handed to the lane is out.
    fn idle(&self) -> bool {
        self.pending.load(Ordering::Acquire) == 0
    }

    /// Publish `job` (on the lane's thread once the one before it is out).
    fn send(&self, job: LaneJob) {
        let Some(tx) = &self.tx else {
            return self.publishing.publish(&job);
        };
        self.pending.fetch_add(1, Ordering::AcqRel);
        // Fails only if the lane's thread is gone (it panicked): nothing publishes.
        if tx.send(job).is_err() {
            self.pending.fetch_sub(1, Ordering::AcqRel);
            let p = &self.publishing;
            let key = p.publisher.key_expr().to_string();
            p.counts
                .put_error(&p.camera, &key, &"its publishing thread has ended");
        }
    }

    /// Let the lane publish what it holds, end its thread, and hand over its ROS 2 topic.
    fn into_ros(mut self) -> Option<super::ros::RosPublisher> {
        self.close();
        Arc::get_mut(&mut self.publishing).and_then(|p| p.ros.take())
    }

    /// Let the lane publish what it holds, then end its thread.
    fn close(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::warn!("a view's publishing thread panicked");
            }
        }
    }
}

impl Drop for Lane {
    fn drop(&mut self) {
        self.close();
    }
}

impl Publishing {
    /// The sample: header and pixels in one payload, in shared memory when the pool has
    /// room (else copied), put on the view's key (and its ROS 2 topic).
    fn publish(&self, job: &LaneJob) {
        let (frame, header) = (&job.frame, &job.header);
        let n = header.stride as usize * header.height as usize;
        let Some(pixels) = frame.image.data.get(..n) else {
            return;
        };
        // A view `quick_payload` does not take is at least SHM_MIN_BYTES: into the pool.
        let payload = self
            .quick_payload(job)
            .or_else(|| self.pool_copy(header, pixels))
            .unwrap_or_else(|| copied(header, pixels));
        let ros = self.ros.as_ref().map(|r| r.put(frame));
        self.put(frame, payload, ros);
    }

    /// Header and pixels copied into a buffer of the pool; `None` without a pool or when
    /// it has no room (counted, the first time logged).
    fn pool_copy(&self, header: &ViewHeader, pixels: &[u8]) -> Option<ZBytes> {
        let shm = self.shm.as_ref()?;
        let total = HEADER_LEN + pixels.len();
        match shm.alloc(total).with_policy::<GarbageCollect>().wait() {
            Ok(mut buf) if buf.len() == total => {
                let (head, rest) = buf.split_at_mut(HEADER_LEN);
                header.write(head);
                rest.copy_from_slice(pixels);
                self.counts.via_shm.fetch_add(1, Ordering::Relaxed);
                Some(ZBytes::from(buf))
            }
            Ok(_) => {
                self.counts.shm_fallbacks.fetch_add(1, Ordering::Relaxed);
                None
            }
            Err(e) => {
                if self.counts.shm_fallbacks.fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(
                        "camera {}: shared memory full ({e:?}); copying this view",
                        self.camera
                    );
                }
                None
            }
        }
    }

    /// The sample of a view the sink's thread puts itself, without a lane: one rendered
    /// into a buffer of the sink's lender, or one too small for shared memory (copied,
    /// a few KiB); `None` for the others.
    fn quick_payload(&self, job: &LaneJob) -> Option<ZBytes> {
        if let Some(lent) = self.lent_payload(job) {
            return Some(lent);
        }
        let h = &job.header;
        let pixels = job
            .frame
            .image
            .data
            .get(..h.stride as usize * h.height as usize)?;
        (HEADER_LEN + pixels.len() < SHM_MIN_BYTES).then(|| copied(h, pixels))
    }

    /// The sample of a view rendered into a buffer of the sink's lender: that buffer, its
    /// header written in front of the pixels (counted as sent in place); `None` for any
    /// other view.
    fn lent_payload(&self, job: &LaneJob) -> Option<ZBytes> {
        let payload = super::shm::lent_payload(&job.frame.image.data, self.lender?, &job.header)?;
        self.counts.via_shm.fetch_add(1, Ordering::Relaxed);
        self.counts.in_place.fetch_add(1, Ordering::Relaxed);
        Some(payload)
    }

    /// Put `payload` on the view's key; `ros` is what its ROS 2 topic's put returned.
    fn put(
        &self,
        frame: &ViewFrame,
        payload: ZBytes,
        ros: Option<Result<(), super::ros::RosError>>,
    ) {
        match self.publisher.put(payload).wait() {
            Ok(()) => {
                self.counts.views.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                let key = self.publisher.key_expr().to_string();
                self.counts.put_error(&self.camera, &key, &e);
            }
        }
        if let Some(Err(e)) = ros {
            let key = format!("ROS 2 topic of view {}", frame.view);
            self.counts
                .put_error(&self.camera, &key, &crate::error::Chain(&e));
        }
    }
}

/// The bytes of `frame`'s sample: header and pixels.
fn sample_bytes(frame: &ViewFrame) -> usize {
    let img = &frame.image;
    HEADER_LEN + img.width * img.height * img.kind.channels()
}

/// A sample copied out of the view: header, then pixels.
fn copied(header: &ViewHeader, pixels: &[u8]) -> ZBytes {
    let mut v = Vec::with_capacity(HEADER_LEN + pixels.len());
    v.extend_from_slice(&header.to_bytes());
    v.extend_from_slice(pixels);
    ZBytes::from(v)
}

/// What a [`ZenohSink`] has published so far ([`SinkFiguresHandle::read`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct SinkFigures {
    /// View samples put.
    pub views: u64,
    /// Of those, through shared memory.
    pub via_shm: u64,
    /// Of those, sent from the very buffer the view was rendered into (no copy).
    pub in_place: u64,
    /// Buffers of the shared-memory pool lent to the pipeline so far.
    pub lent_buffers: u64,
    /// Views that would have gone through shared memory but found the pool full (copied).
    pub shm_fallbacks: u64,
    /// Status samples put.
    pub status: u64,
    /// Attention samples put.
    pub attention: u64,
    /// Puts that failed.
    pub put_errors: u64,
}

/// Reads a [`ZenohSink`]'s figures while the pipeline owns the sink.
#[derive(Clone)]
pub struct SinkFiguresHandle {
    counts: Arc<Counts>,
    lender: Option<Arc<ShmLender>>,
}

impl SinkFiguresHandle {
    /// The figures now.
    pub fn read(&self) -> SinkFigures {
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let c = &self.counts;
        SinkFigures {
            views: n(&c.views),
            via_shm: n(&c.via_shm),
            in_place: n(&c.in_place),
            lent_buffers: self.lender.as_ref().map_or(0, |l| l.made()),
            shm_fallbacks: n(&c.shm_fallbacks),
            status: n(&c.status),
            attention: n(&c.attention),
            put_errors: n(&c.put_errors),
        }
    }
}

impl ZenohSink {
    /// A handle on its figures, to read after the pipeline has taken the sink.
    pub fn figures(&self) -> SinkFiguresHandle {
        SinkFiguresHandle {
            counts: self.counts.clone(),
            lender: self.lender.clone(),
        }
    }
}

/// Publishes a camera's views, status and attention output (see the module docs). Made
/// by [`NetCamera::sink`]; one per pipeline.
pub struct ZenohSink {
    session: Session,
    camera: String,
    options: PublishOptions,
    state: Shared,
    shm: Option<Arc<ShmProvider<PosixShmProviderBackend>>>,
    /// Lends the pipeline shared-memory buffers to render the views into.
    lender: Option<Arc<ShmLender>>,
    views: HashMap<Arc<str>, ViewPub>,
    status: Option<Publisher<'static>>,
    attention: Option<Publisher<'static>>,
    calibration_hash: u64,
    counts: Arc<Counts>,
    /// The camera's peers that cannot map its shared memory.
    copying: Arc<CopyingPeers>,
    ros: Option<super::ros::RosConfig>,
    /// The delivery threads' scheduler slice, µs, and whether this sink's thread has it.
    slice_us: u32,
    sliced: bool,
}

/// A status change as JSON (`{"status": "streaming", …}`).
pub fn status_json(status: &Status) -> serde_json::Value {
    use serde_json::json;
    match status {
        Status::Streaming(info) => json!({"status": "streaming", "stream": info}),
        Status::Disconnected { reason } => json!({"status": "disconnected", "reason": reason}),
        Status::Reconnected(info) => json!({"status": "reconnected", "stream": info}),
        Status::EndOfStream => json!({"status": "end_of_stream"}),
        Status::ViewsFailed { reason } => json!({"status": "views_failed", "reason": reason}),
        Status::ViewsChanged(c) => json!({
            "status": "views_changed", "added": c.added, "removed": c.removed, "kept": c.kept
        }),
        Status::ViewsMissing { views } => json!({"status": "views_missing", "views": views}),
        Status::SinkFailed { sink, reason } => {
            json!({"status": "sink_failed", "sink": sink, "reason": reason})
        }
        Status::ThreadPanicked { thread, message } => {
            json!({"status": "thread_panicked", "thread": thread, "message": message})
        }
        Status::Stopped => json!({"status": "stopped"}),
    }
}

impl ZenohSink {
    fn put_error(&self, key: &str, e: &dyn std::fmt::Display) {
        self.counts.put_error(&self.camera, key, e);
    }

    /// The priorities of a view's samples of `bytes` (header included) now: on its key,
    /// and on its ROS 2 topic (always copies).
    fn class(&self, bytes: usize) -> (Priority, Priority) {
        let lends = self.lender.is_some() && self.copying.count() == 0;
        (view_priority(bytes, lends), view_priority(bytes, false))
    }

    /// A view seen for the first time, or with samples of another `class`: its publishers
    /// (`ros`, its ROS 2 topic, kept when its priority is the same), and its lane.
    fn declare_view(
        &self,
        frame: &ViewFrame,
        class: (Priority, Priority),
        ros: Option<super::ros::RosPublisher>,
    ) -> Result<ViewPub, SinkError> {
        let (priority, ros_priority) = class;
        let key = format!("fovea/{}/view/{}", self.camera, frame.view);
        // Views rendered in shared memory are put one after another from this thread and
        // share the transport's batches (not express); copied ones go out on their own.
        let publisher = declare_publisher(
            &self.session,
            key,
            CongestionControl::Drop,
            self.lender.is_none(),
            priority,
            Encoding::APPLICATION_OCTET_STREAM,
        )
        .map_err(|e| SinkError::Other(crate::error::Chain(&e).to_string()))?;
        // A ROS topic that cannot be declared costs the ROS side only.
        let ros = ros.or_else(|| {
            let cfg = self.ros.as_ref()?;
            super::ros::RosPublisher::declare(
                &self.session,
                cfg,
                &self.camera,
                &frame.view,
                ros_priority,
            )
            .inspect_err(|e| {
                tracing::warn!(
                    "camera {}: view {}: no ROS 2 topic: {}",
                    self.camera,
                    frame.view,
                    crate::error::Chain(e)
                );
            })
            .ok()
        });
        let publishing = Publishing {
            camera: self.camera.clone(),
            publisher,
            ros,
            shm: self.shm.clone(),
            lender: self.lender.as_ref().map(|l| l.id()),
            counts: self.counts.clone(),
        };
        Ok(ViewPub {
            hash: view_hash(&frame.spec),
            spec: frame.spec.clone(),
            class,
            lane: Lane::start(&frame.view, publishing),
        })
    }

    fn view(&mut self, frame: &Arc<ViewFrame>) -> Result<(), SinkError> {
        let class = self.class(sample_bytes(frame));
        if self
            .views
            .get(&frame.view)
            .is_none_or(|vp| vp.class != class)
        {
            // New, resized across LOW_PRIORITY_BYTES (a reload), or a peer that cannot map
            // the lent views came or went: declared (again, for the other priority, once the
            // old lane has put what it holds). A ROS 2 topic whose priority stays is kept, so
            // the ROS graph does not see its publisher go and come back.
            let ros = self
                .views
                .remove(&frame.view)
                .filter(|old| old.class.1 == class.1)
                .and_then(|old| old.lane.into_ros());
            let vp = self.declare_view(frame, class, ros)?;
            self.views.insert(frame.view.clone(), vp);
        }
        let Some(vp) = self.views.get_mut(&frame.view) else {
            return Ok(());
        };
        if !Arc::ptr_eq(&vp.spec, &frame.spec) {
            vp.hash = view_hash(&frame.spec);
            vp.spec = frame.spec.clone();
        }
        let img = &frame.image;
        let stride = img.width * img.kind.channels();
        if img.data.len() < stride * img.height {
            return Err(SinkError::Other(format!(
                "view {}: {} bytes for {}×{}",
                frame.view,
                img.data.len(),
                img.width,
                img.height
            )));
        }
        // One lock for the clock the header carries and the view's entry in `info`.
        let mut state = lock(&self.state);
        let header = ViewHeader {
            sequence: frame.sequence,
            timestamp_ns: frame.timestamp_ns,
            clock: state.clock,
            kind: img.kind,
            arrival_unix_ns: frame.arrival_unix_ns,
            published_unix_ns: frame.published_unix_ns,
            sent_unix_ns: unix_now_ns(),
            width: img.width as u32,
            height: img.height as u32,
            stride: stride as u32,
            view_hash: vp.hash,
            calibration_hash: self.calibration_hash,
        };
        let seen = SeenView {
            width: header.width,
            height: header.height,
            stride: header.stride,
            format: fourcc_str(img.kind),
            last_sequence: frame.sequence,
        };
        // The name is copied once per view, not once per sample.
        match state.seen.get_mut(&*frame.view) {
            Some(s) => *s = seen,
            None => {
                state.seen.insert(frame.view.to_string(), seen);
            }
        }
        drop(state);
        let job = LaneJob {
            frame: frame.clone(),
            header,
        };
        // A view rendered in the pool goes out as it is, and a small one is copied in
        // microseconds: put from this thread, without the hand-off to its lane (unless the
        // lane still holds an earlier sample of the view, which goes first).
        let p = &vp.lane.publishing;
        if p.ros.is_none() && vp.lane.idle() {
            if let Some(payload) = p.quick_payload(&job) {
                p.put(&job.frame, payload, None);
                return Ok(());
            }
        }
        vp.lane.send(job);
        Ok(())
    }

    fn status(&mut self, status: &Status) {
        if let Status::ViewsChanged(change) = status {
            // A removed view's lane ends (after its last sample); a kept one goes on.
            for name in &change.removed {
                self.views.remove(name.as_str());
            }
            let mut s = lock(&self.state);
            if let Some(next) = s.pending.take() {
                self.calibration_hash = next.calibration_hash;
                s.current = next;
            }
            s.seen.clear();
        }
        if let Status::Streaming(info) | Status::Reconnected(info) = status {
            lock(&self.state).stream = Some(info.clone());
        }
        let Some(p) = &self.status else { return };
        let body = status_json(status).to_string();
        match p.put(body).wait() {
            Ok(()) => {
                self.counts.status.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                let key = p.key_expr().to_string();
                self.put_error(&key, &e);
            }
        }
    }

    fn attention(&mut self, out: &AttentionOutput) {
        let Some(p) = &self.attention else { return };
        let body = match serde_json::to_vec(out) {
            Ok(b) => b,
            Err(e) => return tracing::debug!("attention output not encoded: {e}"),
        };
        match p.put(body).wait() {
            Ok(()) => {
                self.counts.attention.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => {
                let key = p.key_expr().to_string();
                self.put_error(&key, &e);
            }
        }
    }
}

impl Sink for ZenohSink {
    fn name(&self) -> &str {
        "zenoh"
    }

    fn wants(&self) -> SinkInput {
        let views = match &self.options.views {
            Some(names) => ViewFilter::Only(names.clone()),
            None => ViewFilter::All,
        };
        let input = SinkInput::views(views, self.options.depth.max(1));
        if self.options.attention {
            input.with_attention()
        } else {
            input
        }
    }

    fn pixel_allocator(&self) -> Option<Arc<dyn PixelAllocator>> {
        self.lender.clone().map(|l| l as Arc<dyn PixelAllocator>)
    }

    fn open(&mut self, stream: &StreamInfo) -> Result<(), SinkError> {
        let declare = |key: String, cc, express| {
            declare_publisher(
                &self.session,
                key,
                cc,
                express,
                Priority::Data,
                Encoding::APPLICATION_JSON,
            )
            .map_err(|e| SinkError::Other(crate::error::Chain(&e).to_string()))
        };
        self.status = Some(declare(
            format!("fovea/{}/status", self.camera),
            CongestionControl::Block,
            false,
        )?);
        if self.options.attention {
            self.attention = Some(declare(
                format!("fovea/{}/attention", self.camera),
                CongestionControl::Drop,
                true,
            )?);
        }
        lock(&self.state).stream = Some(stream.clone());
        Ok(())
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        if !self.sliced {
            // On the sink's thread, once (the lanes it starts inherit the slice); Zenoh's
            // threads again, for those started since the session opened.
            self.sliced = true;
            super::slice::shorten_delivery_thread(self.slice_us, "the Zenoh sink's thread");
            super::slice::shorten_publisher_zenoh_threads(self.slice_us);
        }
        match item {
            SinkItem::View(frame) => self.view(&frame),
            SinkItem::Status(s) => {
                self.status(&s);
                Ok(())
            }
            SinkItem::Attention(out) => {
                self.attention(&out);
                Ok(())
            }
            SinkItem::Frame(_) => Ok(()),
        }
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        // Every lane publishes what it holds before the figures are read.
        self.views.clear();
        let f = self.figures().read();
        Ok(SinkReport {
            kept: f.views,
            summary: format!(
                "zenoh: {} views published on fovea/{}/view/* ({} through shared memory, {} \
                 of them from the buffer they were rendered in ({} lent), {} copied for want of \
                 it), {} status and {} attention samples, {} put errors",
                f.views,
                self.camera,
                f.via_shm,
                f.in_place,
                f.lent_buffers,
                f.shm_fallbacks,
                f.status,
                f.attention,
                f.put_errors
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(config: &zenoh::Config, key: &str) -> String {
        config.get_json(key).unwrap_or_else(|e| format!("<{e}>"))
    }

    /// The runtime advised to local clients parses, and so do Zenoh's own documented
    /// example and every runtime name; what Zenoh would panic on does not.
    #[test]
    fn zenoh_runtime_settings_are_checked_before_zenoh_reads_them() {
        assert_eq!(runtime_problem(LOCAL_SUBSCRIBER_RUNTIME), None);
        let zenoh_example = "(\n  rx: (handover: app),\n  acc: (handover: app),\n  \
                             app: (worker_threads: 2),\n  tx: (max_blocking_threads: 1)\n)";
        assert_eq!(runtime_problem(zenoh_example), None);
        for name in ["app", "acc", "tx", "rx", "net"] {
            assert_eq!(runtime_problem(&format!("({name}: (handover: net))")), None);
        }
        assert_eq!(runtime_problem("()"), None);
        for bad in [
            "",
            "rx",
            "(rx: (handover: gpu))",
            "(rx: (threads: 2))",
            "(video: (worker_threads: 2))",
            "(rx: (worker_threads: 0))",
            "(tx: (max_blocking_threads: 0))",
            "(rx: (worker_threads: -1))",
        ] {
            assert!(runtime_problem(bad).is_some(), "{bad:?} accepted");
        }
    }

    #[test]
    fn copied_views_of_half_a_queue_or_more_go_at_data_low_and_lent_ones_at_data() {
        assert_eq!(view_priority(LOW_PRIORITY_BYTES - 1, false), Priority::Data);
        assert_eq!(view_priority(LOW_PRIORITY_BYTES, false), Priority::DataLow);
        assert_eq!(view_priority(64 << 20, true), Priority::Data);
        // The default views of an Rgb8 frame: `whole` (512×512) low, the rest not.
        assert_eq!(
            view_priority(HEADER_LEN + 512 * 512 * 3, false),
            Priority::DataLow
        );
        assert_eq!(view_priority(HEADER_LEN + 512 * 512, false), Priority::Data);
    }

    /// The daemon's session queues a frame's views for every peer (16 batches of the Data
    /// and DataLow priorities, Zenoh's default 2), waits 3 ms for room before it drops a
    /// view (1 ms by default) and 10 ms more for a fragmented one (50 ms by default), and
    /// changes nothing else of the queue.
    #[test]
    fn the_publisher_queues_16_batches_of_views_and_waits_3_then_10_ms_more_for_fragments() {
        let mut config = zenoh::Config::default();
        let q = "transport/link/tx/queue";
        let drop = format!("{q}/congestion_control/drop");
        assert_eq!(get(&config, &format!("{q}/size/data")), "2");
        assert_eq!(get(&config, &format!("{drop}/wait_before_drop")), "1000");
        tune_publisher(&mut config).unwrap();
        assert_eq!(get(&config, &format!("{q}/size/data")), "16");
        assert_eq!(get(&config, &format!("{q}/size/data_low")), "16");
        assert_eq!(get(&config, &format!("{drop}/wait_before_drop")), "3000");
        assert_eq!(
            get(&config, &format!("{drop}/max_wait_before_drop_fragments")),
            "10000"
        );
        for other in ["control", "real_time", "interactive_high", "data_high"] {
            assert_eq!(get(&config, &format!("{q}/size/{other}")), "2", "{other}");
        }
        assert_eq!(
            get(
                &config,
                &format!("{q}/congestion_control/block/wait_before_close")
            ),
            get(
                &zenoh::Config::default(),
                &format!("{q}/congestion_control/block/wait_before_close")
            ),
        );
    }
}
