//! `fovea bench net`: the Zenoh sink against the in-process channel, in the same run.
//!
//! For each bundled recording (640×480, 1280×960), output (GREY, Rgb8), transport — the
//! in-process channel (4 pipeline subscriptions), Zenoh over loopback TCP with shared
//! memory off, Zenoh with shared memory (the sink's pool) — and, for Zenoh, where the
//! subscribers run — `in`: 4 sessions of the bench's process; `out`: 4 child processes
//! (the bench itself, started with a hidden option), one session each, which is what
//! "on one host" means for the daemon's clients — the recording is replayed through the
//! default views to 4 subscribers, each connected to the publisher over 127.0.0.1. The
//! replay is paced at `--fps` (30 by default, the target; the bundled recordings
//! are 15 fps, so the replay runs at twice their rate), or as recorded with `--fps 0`, or
//! as fast as possible (lossless) with `--fast`.
//!
//! Per run: views/s received by each subscriber, views lost (published × 4 − received;
//! the sink's own channel drops among them, shown apart), added latency from the
//! pipeline's publication to a subscriber's callback (p50/p99, all views, and the 512×512
//! `whole` view alone, split for it into the wait before the sink sends it — header
//! `sent` − `published` — and the transport — receive − `sent`), and CPU per view
//! delivered (getrusage of the bench process, plus the child subscribers' own, over the
//! run / views received). Figures are reported, never asserted.

use super::run_cmd::{data_file, DEFAULT_CALIBRATION};
use super::{header, print_json, print_out, table};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use fovea::calib::Calibration;
use fovea::net::config::NetConfig;
use fovea::net::{
    loopback_locator, shorten_zenoh_slices, subscriber_config, tune_publisher, Clock, NetCamera,
    PublishOptions, ViewHeader, LOCAL_SUBSCRIBER_RUNTIME, PUBLISHER_SLICE_US, RUNTIME_ENV,
    SUBSCRIBER_SLICE_US,
};
use fovea::pipeline::{Event, Pipeline};
use fovea::remap::PixelKind;
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use fovea::view::ViewConfig;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const INPUTS: [(&str, &str); 2] = [
    ("640x480", "recordings/sim-waf-checkerboard-640x480.mcap"),
    ("1280x960", "recordings/sim-waf-checkerboard-1280x960.mcap"),
];

/// The view the latency target is stated for (512×512 in the default set).
const TARGET_VIEW: &str = "whole";

#[derive(Debug, Args)]
pub struct NetArgs {
    /// Frames per run (the recordings loop).
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Subscribers.
    #[arg(long, default_value_t = 4)]
    subscribers: usize,
    /// Frames a second the replay is paced at (the target's 30; the bundled recordings
    /// are 15 fps); 0: as recorded.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Replay as fast as possible (lossless) instead of at --fps.
    #[arg(long)]
    fast: bool,
    /// Only these transports (channel, tcp, shm).
    #[arg(long, value_delimiter = ',', default_value = "channel,tcp,shm")]
    transports: Vec<String>,
    /// Where the Zenoh subscribers run: `in` (sessions of this process), `out` (a child
    /// process each).
    #[arg(long, value_delimiter = ',', default_value = "in,out")]
    placement: Vec<String>,
    /// Only these recordings (640x480, 1280x960).
    #[arg(long, value_delimiter = ',', default_value = "640x480,1280x960")]
    sizes: Vec<String>,
    /// Only these outputs (grey, rgb8).
    #[arg(long, value_delimiter = ',', default_value = "grey,rgb8")]
    outputs: Vec<String>,
    /// Only these of the default views (e.g. `whole`); default: all five.
    #[arg(long, value_delimiter = ',')]
    views: Vec<String>,
    /// A Zenoh setting KEY=JSON5 for the publisher's session, over the daemon's (e.g.
    /// `transport/link/tx/queue/size/data=2`); repeatable. For experiments.
    #[arg(long = "publisher-zenoh")]
    publisher_zenoh: Vec<String>,
    /// The same for every subscriber's session.
    #[arg(long = "subscriber-zenoh")]
    subscriber_zenoh: Vec<String>,
    /// The link the Zenoh subscribers connect over.
    #[arg(long, value_enum, default_value_t = Link::Tcp)]
    link: Link,
    /// The Zenoh runtime of the subscribers, over `ZENOH_RUNTIME`. It is this process's
    /// runtime too, so the publisher's for `--placement in`.
    #[arg(long, value_enum, default_value_t = SubscriberRuntime::Local)]
    subscriber_runtime: SubscriberRuntime,
    /// The scheduler slice the out-of-process subscribers' Zenoh threads ask for, µs
    /// (fovea::net::shorten_zenoh_slices, what the README advises a client on the daemon's
    /// host; 0: the kernel's default). Not applied to `--placement in`, whose subscribers
    /// share the publisher's Zenoh threads.
    #[arg(long, default_value_t = SUBSCRIBER_SLICE_US)]
    subscriber_slice_us: u32,
    /// The scheduler slice of the publisher's delivery threads, µs: its Zenoh threads, the
    /// sink's thread and each view's lane (what the daemon does, `network.
    /// scheduler_slice_us`; 0: the kernel's default). With `--placement in` the
    /// subscribers share the publisher's Zenoh threads, so theirs too.
    #[arg(long, default_value_t = PUBLISHER_SLICE_US)]
    publisher_slice_us: u32,
    /// Hold a CPU wake-up latency request of this many µs for the whole bench (the
    /// daemon's `cpu_latency_us`, fovea::cpu_latency; needs write access to
    /// /dev/cpu_dma_latency). Default: none.
    #[arg(long)]
    cpu_latency_us: Option<u32>,
    /// One more Zenoh subscriber, a process of its own, whose callback takes this long for
    /// each sample, ms: a peer that cannot keep up. It is not counted: the table shows what
    /// the others got beside it. Default: none.
    #[arg(long, value_parser = parse_slow_ms)]
    slow_subscriber_ms: Option<f64>,
    /// Over TCP, give the publisher its shared-memory pool all the same, as the daemon has
    /// by default: its views are rendered into the pool and Zenoh copies them for each
    /// subscriber (none of which maps the memory here), as for a client without shared
    /// memory beside others with it.
    #[arg(long)]
    publisher_shm: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Internal: run as one out-of-process subscriber of this endpoint (the bench starts
    /// itself so), report what it saw as JSON on stdout when stdin closes.
    #[arg(long, hide = true)]
    subscriber_of: Option<String>,
    /// Internal: that subscriber has shared memory on.
    #[arg(long, hide = true)]
    subscriber_shm: bool,
    /// Internal: that subscriber's callback sleeps this long for each sample, ms.
    #[arg(long, hide = true, value_parser = parse_slow_ms)]
    subscriber_delay_ms: Option<f64>,
}

/// A slow subscriber's time per sample: 0.01 to 1000 ms.
fn parse_slow_ms(s: &str) -> Result<f64, String> {
    let ms: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(0.01..=1000.0).contains(&ms) {
        return Err(format!("{ms} ms: expected 0.01 to 1000"));
    }
    Ok(ms)
}

/// How the Zenoh subscribers reach the publisher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
enum Link {
    /// 127.0.0.1.
    Tcp,
    /// A Unix socket in the temporary directory.
    Unix,
}

/// The subscribers' Zenoh runtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SubscriberRuntime {
    /// fovea::net::LOCAL_SUBSCRIBER_RUNTIME, what the README advises a client on the
    /// daemon's host.
    Local,
    /// Zenoh's defaults.
    Zenoh,
}

impl SubscriberRuntime {
    /// Its `ZENOH_RUNTIME` value (`None`: the variable unset).
    fn value(self) -> Option<&'static str> {
        match self {
            SubscriberRuntime::Local => Some(LOCAL_SUBSCRIBER_RUNTIME),
            SubscriberRuntime::Zenoh => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Transport {
    Channel,
    Tcp,
    Shm,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Placement {
    /// The pipeline's own subscriptions (the channel).
    Pipeline,
    /// Zenoh sessions of the bench's process.
    In,
    /// A child process per subscriber.
    Out,
}

#[derive(Debug, Serialize)]
struct Run {
    input: String,
    output: &'static str,
    transport: Transport,
    placement: Placement,
    /// The pace asked for, frames/s (`None`: as recorded or as fast as possible).
    fps_target: Option<f64>,
    frames: u64,
    subscribers: usize,
    /// Views the pipeline published (one subscriber's share).
    views_published: u64,
    /// Views received, all subscribers.
    views_received: u64,
    /// published × subscribers − received.
    views_lost: u64,
    /// The sink's own channel drops (Zenoh runs), among the views lost (× subscribers).
    sink_dropped: u64,
    /// Which views were lost: `view#sequence ×n` (n subscribers missed it), for the
    /// frames between the first and the last any subscriber received (a loss outside
    /// them is counted in `views_lost` but cannot be placed).
    lost_at: Vec<String>,
    /// The first and last frame sequence any subscriber received.
    received_frames: Option<(u64, u64)>,
    /// Views a second received by one subscriber (mean of the subscribers).
    views_per_s: f64,
    /// Frames a second the pipeline published.
    fps: f64,
    /// Publication → receive, ms.
    added_ms_p50: Option<f64>,
    added_ms_p99: Option<f64>,
    /// The same for the 512×512 `whole` view alone.
    whole_ms_p50: Option<f64>,
    whole_ms_p99: Option<f64>,
    /// `whole`: publication → the sink's send (header `sent`), p50, ms.
    whole_sink_ms_p50: Option<f64>,
    /// `whole`: the sink's send → receive, p50, ms.
    whole_wire_ms_p50: Option<f64>,
    /// Zenoh runs: the share of the views put that went out of the very shared-memory
    /// buffer they were rendered into (no copy), 0–1.
    in_place: Option<f64>,
    /// CPU (user + system) of the bench process and of the child subscribers over the
    /// run per view received, µs.
    cpu_us_per_view: f64,
    /// Load average (1 min) at the start.
    load: f64,
    /// The subscribers' link (`tcp`, `unix`) and Zenoh runtime (`ZENOH_RUNTIME`; `None`:
    /// Zenoh's defaults).
    link: Link,
    subscriber_runtime: Option<String>,
    /// The scheduler slice of the out-of-process subscribers' Zenoh threads, µs (`None`:
    /// the kernel's default, or subscribers in process).
    subscriber_slice_us: Option<u32>,
    /// The scheduler slice of the publisher's delivery threads, µs (`None`: the kernel's
    /// default, or the in-process channel).
    publisher_slice_us: Option<u32>,
    /// The CPU wake-up latency request held during the run, µs (`None`: none).
    cpu_latency_us: Option<u32>,
    /// A slow subscriber beside the measured ones (Zenoh runs): its time per sample, ms.
    slow_subscriber_ms: Option<f64>,
    /// Over TCP, the publisher had its shared-memory pool (`--publisher-shm`).
    publisher_shm: bool,
}

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// User + system CPU of this process, seconds.
fn cpu_s() -> f64 {
    // SAFETY: getrusage writes the struct it is given and nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    if rc != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 / 1e6;
    t(u.ru_utime) + t(u.ru_stime)
}

fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn ms_between(from_ns: u64, to_ns: u64) -> f64 {
    to_ns.saturating_sub(from_ns) as f64 / 1e6
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted.get(i).copied()
}

/// What subscribers saw: latencies (ms) of every view and of `whole` (with its split),
/// counts, and (a child's) CPU. A child sends its own as JSON.
#[derive(Debug, Default, Serialize, Deserialize)]
struct Seen {
    all_ms: Vec<f64>,
    whole_ms: Vec<f64>,
    whole_sink_ms: Vec<f64>,
    whole_wire_ms: Vec<f64>,
    received: u64,
    /// Every view received: the source frames' sequence numbers, by view.
    got: BTreeMap<String, Vec<u64>>,
    cpu_s: f64,
}

impl Seen {
    fn merge(&mut self, other: Seen) {
        self.all_ms.extend(other.all_ms);
        self.whole_ms.extend(other.whole_ms);
        self.whole_sink_ms.extend(other.whole_sink_ms);
        self.whole_wire_ms.extend(other.whole_wire_ms);
        self.received += other.received;
        for (view, seqs) in other.got {
            self.got.entry(view).or_default().extend(seqs);
        }
        self.cpu_s += other.cpu_s;
    }
}

fn lock(seen: &Mutex<Seen>) -> std::sync::MutexGuard<'_, Seen> {
    seen.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A view of frame `sequence` received now: published at `published_ns`, sent by the sink
/// at `sent_ns` (Zenoh).
fn record(seen: &Mutex<Seen>, view: &str, sequence: u64, published_ns: u64, sent_ns: Option<u64>) {
    let now = unix_now_ns();
    let mut s = lock(seen);
    s.received += 1;
    // A name is copied once per view, not once per sample.
    match s.got.get_mut(view) {
        Some(seqs) => seqs.push(sequence),
        None => {
            s.got.insert(view.to_string(), vec![sequence]);
        }
    }
    s.all_ms.push(ms_between(published_ns, now));
    if view == TARGET_VIEW {
        s.whole_ms.push(ms_between(published_ns, now));
        if let Some(sent) = sent_ns {
            s.whole_sink_ms.push(ms_between(published_ns, sent));
            s.whole_wire_ms.push(ms_between(sent, now));
        }
    }
}

/// Apply `KEY=JSON5` settings to a Zenoh configuration.
fn apply_settings(config: &mut zenoh::Config, settings: &[String]) -> Result<()> {
    for s in settings {
        let (key, value) = s
            .split_once('=')
            .with_context(|| format!("Zenoh setting {s:?}: expected KEY=JSON5"))?;
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow::anyhow!("Zenoh setting {key}: {e}"))?;
    }
    Ok(())
}

/// A subscriber session on `endpoint` with `settings`, subscribed to the bench camera's
/// views; what it receives goes into `seen`. The callback does what a client does: the
/// payload as contiguous bytes, the header decoded.
fn subscriber(
    endpoint: &str,
    shm: bool,
    settings: &[String],
    seen: Arc<Mutex<Seen>>,
    delay: Option<Duration>,
) -> Result<(zenoh::Session, zenoh::pubsub::Subscriber<()>)> {
    let mut config = subscriber_config(endpoint, shm)?;
    apply_settings(&mut config, settings)?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("subscriber session: {e}"))?;
    let sub = session
        .declare_subscriber("fovea/bench/view/*")
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if let Ok((h, _)) = ViewHeader::read(&bytes) {
                let view = sample.key_expr().as_str().rsplit('/').next();
                record(
                    &seen,
                    view.unwrap_or(""),
                    h.sequence,
                    h.published_unix_ns,
                    Some(h.sent_unix_ns),
                );
            }
            if let Some(d) = delay {
                std::thread::sleep(d);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;
    Ok((session, sub))
}

/// The child side of an out-of-process subscriber: say `ready` once subscribed, count
/// until stdin closes, then print what was seen (JSON, one line) and the CPU spent since
/// `ready`.
fn run_child(endpoint: &str, args: &NetArgs) -> Result<()> {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let (session, sub) = subscriber(
        endpoint,
        args.subscriber_shm,
        &args.subscriber_zenoh,
        seen.clone(),
        args.subscriber_delay_ms
            .map(|ms| Duration::from_secs_f64(ms / 1e3)),
    )?;
    if args.subscriber_slice_us > 0 {
        shorten_zenoh_slices(args.subscriber_slice_us)
            .context("the subscriber's scheduler slice")?;
    }
    let cpu0 = cpu_s();
    let mut out = std::io::stdout().lock();
    writeln!(out, "ready")?;
    out.flush()?;
    let mut rest = Vec::new();
    let _ = std::io::stdin().read_to_end(&mut rest);
    let cpu = cpu_s() - cpu0;
    drop(sub);
    let _ = session.close().wait();
    let mut s = std::mem::take(&mut *lock(&seen));
    s.cpu_s = cpu;
    writeln!(out, "{}", serde_json::to_string(&s)?)?;
    out.flush()?;
    Ok(())
}

/// Out-of-process subscribers this run started, the measured ones then the slow one if
/// any (`slow`: it is last); killed if the run ends early.
struct Children {
    procs: Vec<(Child, BufReader<ChildStdout>)>,
    slow: bool,
}

impl Children {
    fn spawn(
        n: usize,
        slow_ms: Option<f64>,
        endpoint: &str,
        shm: bool,
        settings: &[String],
        slice_us: u32,
    ) -> Result<Children> {
        let exe = std::env::current_exe().context("the bench's own executable")?;
        let mut children = Children {
            procs: Vec::new(),
            slow: slow_ms.is_some(),
        };
        let delays = std::iter::repeat_n(None, n).chain(slow_ms.map(Some));
        for delay in delays {
            let mut cmd = Command::new(&exe);
            cmd.args(["bench", "net", "--subscriber-of", endpoint]);
            cmd.arg(format!("--subscriber-slice-us={slice_us}"));
            if let Some(ms) = delay {
                cmd.arg(format!("--subscriber-delay-ms={ms}"));
            }
            if shm {
                cmd.arg("--subscriber-shm");
            }
            for s in settings {
                cmd.arg(format!("--subscriber-zenoh={s}"));
            }
            let mut child = cmd
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .with_context(|| format!("starting a subscriber ({})", exe.display()))?;
            let stdout = child
                .stdout
                .take()
                .context("a subscriber's stdout was not piped")?;
            children.procs.push((child, BufReader::new(stdout)));
        }
        for (i, (_, out)) in children.procs.iter_mut().enumerate() {
            let mut line = String::new();
            out.read_line(&mut line)
                .with_context(|| format!("subscriber {i}: reading its start"))?;
            anyhow::ensure!(
                line.trim() == "ready",
                "subscriber {i} did not start (it said {:?})",
                line.trim()
            );
        }
        Ok(children)
    }

    /// Close their stdin, collect what each measured one saw (the slow one's is read and
    /// left out).
    fn finish(mut self) -> Result<Seen> {
        let mut all = Seen::default();
        for (child, _) in &mut self.procs {
            drop(child.stdin.take());
        }
        let procs = std::mem::take(&mut self.procs);
        let measured = procs.len() - usize::from(self.slow);
        for (i, (mut child, mut out)) in procs.into_iter().enumerate() {
            let mut line = String::new();
            let read = out.read_line(&mut line);
            let status = child.wait();
            read.with_context(|| format!("subscriber {i}: reading its report"))?;
            let seen: Seen = serde_json::from_str(line.trim())
                .with_context(|| format!("subscriber {i}: its report {:?}", line.trim()))?;
            let status = status.with_context(|| format!("subscriber {i}: waiting for it"))?;
            anyhow::ensure!(status.success(), "subscriber {i}: {status}");
            if i < measured {
                all.merge(seen);
            }
        }
        Ok(all)
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (child, _) in &mut self.procs {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Where views were lost: every (view, frame) between the first and the last frame any
/// subscriber received that fewer than `subscribers` received, as `view#sequence ×n`
/// (at most 20 listed), and that range of frames.
fn place_losses(
    got: &BTreeMap<String, Vec<u64>>,
    views: &[&str],
    subscribers: usize,
) -> (Vec<String>, Option<(u64, u64)>) {
    let mut count: std::collections::HashMap<(&str, u64), usize> = Default::default();
    for (v, seqs) in got {
        for &q in seqs {
            *count.entry((v.as_str(), q)).or_default() += 1;
        }
    }
    let all = || got.values().flatten().copied();
    let (Some(lo), Some(hi)) = (all().min(), all().max()) else {
        return (Vec::new(), None);
    };
    let mut lost = Vec::new();
    for q in lo..=hi {
        for v in views {
            let n = count.get(&(*v, q)).copied().unwrap_or(0);
            if n < subscribers && lost.len() < 20 {
                lost.push(format!("{v}#{q} ×{}", subscribers - n));
            }
        }
    }
    (lost, Some((lo, hi)))
}

struct Case<'a> {
    name: &'a str,
    input: &'a str,
    output: PixelKind,
    transport: Transport,
    placement: Placement,
}

fn one_run(case: &Case, calib: &Calibration, views: &ViewConfig, args: &NetArgs) -> Result<Run> {
    let path = data_file(case.input)?;
    let mut options = OpenOptions::default();
    options.replay.looping = true;
    options.replay.pacing = if args.fast {
        Pacing::AsFastAsPossible
    } else if args.fps > 0.0 {
        Pacing::FixedRate(args.fps)
    } else {
        Pacing::RealTime
    };
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut builder = Pipeline::builder()
        .source(SourceSpec::Replay(path.clone()), options)
        .calibration(calib.clone())
        .views(views.clone())
        .output(case.output)
        .max_frames(args.frames)
        .lossless(args.fast);
    // Zenoh: the publisher's session, its camera, and the subscribers.
    let mut sessions = Vec::new();
    let mut subs = Vec::new();
    let mut children = None;
    let mut _net = None;
    let mut figures = None;
    let mut channel_subs = Vec::new();
    match case.transport {
        Transport::Channel => {
            for _ in 0..args.subscribers {
                channel_subs.push(builder.subscribe(None, 8));
            }
        }
        Transport::Tcp | Transport::Shm => {
            let shm = case.transport == Transport::Shm;
            // The subscribers map shared memory only in the shm case; the publisher has it
            // over TCP too with --publisher-shm.
            let publisher_shm = shm || args.publisher_shm;
            let listen = if args.link == Link::Unix {
                let path = std::env::temp_dir().join(format!(
                    "fovea-bench-net-{}-{}.sock",
                    std::process::id(),
                    unix_now_ns()
                ));
                format!("unixsock-stream/{}", path.display())
            } else {
                "tcp/127.0.0.1:0".to_string()
            };
            let net = NetConfig {
                listen: vec![listen.clone()],
                ..NetConfig::default()
            };
            let mut config = net.zenoh_config()?;
            if !publisher_shm {
                config
                    .insert_json5("transport/shared_memory/enabled", "false")
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            // What `open_session` does, then the experiment's settings over it.
            tune_publisher(&mut config)?;
            apply_settings(&mut config, &args.publisher_zenoh)?;
            let session = zenoh::open(config)
                .wait()
                .map_err(|e| anyhow::anyhow!("the publisher's session: {e}"))?;
            if args.publisher_slice_us > 0 {
                shorten_zenoh_slices(args.publisher_slice_us)
                    .context("--publisher-slice-us: the publisher's Zenoh threads")?;
            }
            let endpoint = if args.link == Link::Unix {
                listen
            } else {
                loopback_locator(&session)
                    .context("the publisher's session has no loopback locator")?
            };
            let mut camera = NetCamera::declare(
                &session,
                "bench",
                calib,
                views,
                Clock::Recording,
                PublishOptions {
                    shared_memory_mb: if publisher_shm { 128 } else { 0 },
                    depth: 8,
                    ..PublishOptions::default()
                },
            )?;
            camera
                .set_scheduler_slice(args.publisher_slice_us)
                .context("--publisher-slice-us")?;
            let sink = camera.sink();
            figures = Some(sink.figures());
            builder = builder.sink(Box::new(sink));
            // The slow subscriber, if any, is a process of its own either way: in this
            // process its sleeping callback would hold the Zenoh threads the others share.
            let spawned = if case.placement == Placement::Out {
                args.subscribers
            } else {
                0
            };
            if spawned > 0 || args.slow_subscriber_ms.is_some() {
                children = Some(Children::spawn(
                    spawned,
                    args.slow_subscriber_ms,
                    &endpoint,
                    shm,
                    &args.subscriber_zenoh,
                    args.subscriber_slice_us,
                )?);
            }
            if case.placement == Placement::In {
                for _ in 0..args.subscribers {
                    let (s, sub) =
                        subscriber(&endpoint, shm, &args.subscriber_zenoh, seen.clone(), None)?;
                    subs.push(sub);
                    sessions.push(s);
                }
            }
            sessions.push(session);
            _net = Some(camera);
            // Let the subscriptions reach the publisher before the first frame.
            std::thread::sleep(Duration::from_millis(700));
        }
    }
    let load = loadavg();
    let cpu0 = cpu_s();
    let t0 = Instant::now();
    let pipeline = builder
        .start()
        .with_context(|| format!("replaying {}", path.display()))?;
    // The channel's subscribers, read on threads of their own like the Zenoh sessions'.
    let readers: Vec<_> = channel_subs
        .into_iter()
        .map(|sub| {
            let seen = seen.clone();
            std::thread::spawn(move || {
                while let Some(event) = sub.recv_timeout(Duration::from_secs(10)) {
                    match event {
                        Event::Frame(v) => {
                            record(&seen, &v.view, v.sequence, v.published_unix_ns, None)
                        }
                        Event::Status(fovea::pipeline::Status::Stopped) => break,
                        _ => {}
                    }
                }
            })
        })
        .collect();
    let deadline = Instant::now() + Duration::from_secs(600);
    while !pipeline.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let stats = pipeline.stop();
    // The last samples in flight.
    std::thread::sleep(Duration::from_millis(300));
    for r in readers {
        let _ = r.join();
    }
    let cpu = cpu_s() - cpu0;
    let mut s = std::mem::take(&mut *lock(&seen));
    if let Some(children) = children {
        s.merge(children.finish()?);
    }
    drop(subs);
    for session in sessions {
        let _ = session.close().wait();
    }
    for v in [
        &mut s.all_ms,
        &mut s.whole_ms,
        &mut s.whole_sink_ms,
        &mut s.whole_wire_ms,
    ] {
        v.sort_by(f64::total_cmp);
    }
    let expected = stats.views_out * args.subscribers as u64;
    let names: Vec<&str> = views.views.iter().map(|v| v.name()).collect();
    let (lost_at, received_frames) = place_losses(&s.got, &names, args.subscribers);
    let sink_dropped = stats
        .sinks
        .iter()
        .find(|k| k.name == "zenoh")
        .map_or(0, |k| k.dropped);
    Ok(Run {
        input: case.name.to_string(),
        output: match case.output {
            PixelKind::Gray8 => "GREY",
            PixelKind::Rgb8 => "Rgb8",
        },
        transport: case.transport,
        placement: case.placement,
        fps_target: (!args.fast && args.fps > 0.0).then_some(args.fps),
        frames: stats.frames_out,
        subscribers: args.subscribers,
        views_published: stats.views_out,
        views_received: s.received,
        views_lost: expected.saturating_sub(s.received),
        sink_dropped: sink_dropped * args.subscribers as u64,
        lost_at,
        received_frames,
        views_per_s: s.received as f64 / args.subscribers.max(1) as f64 / elapsed,
        fps: stats.frames_out as f64 / elapsed,
        added_ms_p50: percentile(&s.all_ms, 0.5),
        added_ms_p99: percentile(&s.all_ms, 0.99),
        whole_ms_p50: percentile(&s.whole_ms, 0.5),
        whole_ms_p99: percentile(&s.whole_ms, 0.99),
        whole_sink_ms_p50: percentile(&s.whole_sink_ms, 0.5),
        whole_wire_ms_p50: percentile(&s.whole_wire_ms, 0.5),
        in_place: figures
            .map(|f| f.read())
            .map(|f| f.in_place as f64 / f.views.max(1) as f64),
        cpu_us_per_view: (cpu + s.cpu_s) * 1e6 / s.received.max(1) as f64,
        load,
        link: args.link,
        subscriber_runtime: args.subscriber_runtime.value().map(String::from),
        subscriber_slice_us: (case.placement == Placement::Out && args.subscriber_slice_us > 0)
            .then_some(args.subscriber_slice_us),
        publisher_slice_us: (case.transport != Transport::Channel && args.publisher_slice_us > 0)
            .then_some(args.publisher_slice_us),
        cpu_latency_us: args.cpu_latency_us,
        slow_subscriber_ms: args
            .slow_subscriber_ms
            .filter(|_| case.transport != Transport::Channel),
        publisher_shm: case.transport == Transport::Tcp && args.publisher_shm,
    })
}

fn parse_list<T: Copy>(what: &str, given: &[String], known: &[(&str, T)]) -> Result<Vec<T>> {
    given
        .iter()
        .map(|g| {
            known
                .iter()
                .find(|(name, _)| name.eq_ignore_ascii_case(g))
                .map(|&(_, v)| v)
                .ok_or_else(|| {
                    let names: Vec<&str> = known.iter().map(|(n, _)| *n).collect();
                    anyhow::anyhow!("{what}: {g:?}: expected {}", names.join(", "))
                })
        })
        .collect()
}

pub fn run(args: NetArgs) -> Result<()> {
    if let Some(endpoint) = &args.subscriber_of {
        return run_child(endpoint, &args);
    }
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    let runtime = args.subscriber_runtime.value();
    // Zenoh reads it when this process's first session opens (below), and the child
    // subscribers inherit it. No other thread runs yet.
    match runtime {
        Some(r) => std::env::set_var(RUNTIME_ENV, r),
        None => std::env::remove_var(RUNTIME_ENV),
    }
    anyhow::ensure!(
        (1..=16).contains(&args.subscribers),
        "--subscribers must be 1 to 16"
    );
    anyhow::ensure!(
        args.fps.is_finite() && (0.0..=1000.0).contains(&args.fps),
        "--fps must be 0 (as recorded) to 1000"
    );
    for (flag, us) in [
        ("--subscriber-slice-us", args.subscriber_slice_us),
        ("--publisher-slice-us", args.publisher_slice_us),
    ] {
        if let Some(p) = fovea::net::slice::slice_problem(us) {
            anyhow::bail!("{flag}: {p}");
        }
    }
    // Held until the bench returns.
    let _cpu_latency = args
        .cpu_latency_us
        .map(fovea::cpu_latency::CpuLatencyRequest::hold)
        .transpose()
        .context("--cpu-latency-us")?;
    let transports = parse_list(
        "--transports",
        &args.transports,
        &[
            ("channel", Transport::Channel),
            ("tcp", Transport::Tcp),
            ("shm", Transport::Shm),
        ],
    )?;
    let placements = parse_list(
        "--placement",
        &args.placement,
        &[("in", Placement::In), ("out", Placement::Out)],
    )?;
    let inputs = parse_list("--sizes", &args.sizes, &INPUTS)?;
    let outputs = parse_list(
        "--outputs",
        &args.outputs,
        &[("grey", PixelKind::Gray8), ("rgb8", PixelKind::Rgb8)],
    )?;
    let mut views = ViewConfig::default();
    if !args.views.is_empty() {
        let names: Vec<String> = views.views.iter().map(|v| v.name().to_string()).collect();
        for v in &args.views {
            anyhow::ensure!(
                names.contains(v),
                "--views: {v:?} is not a default view ({})",
                names.join(", ")
            );
        }
        views
            .views
            .retain(|v| args.views.iter().any(|n| n == v.name()));
    }
    let calib = Calibration::load(&data_file(DEFAULT_CALIBRATION)?)?;
    let mut runs = Vec::new();
    for &input in &inputs {
        let name = INPUTS
            .iter()
            .find(|(_, p)| *p == input)
            .map_or(input, |(n, _)| n);
        for &output in &outputs {
            for &transport in &transports {
                let places: &[Placement] = if transport == Transport::Channel {
                    &[Placement::Pipeline]
                } else {
                    &placements
                };
                for &placement in places {
                    eprintln!("bench net: {name}, {output:?}, {transport:?}, {placement:?}");
                    let case = Case {
                        name,
                        input,
                        output,
                        transport,
                        placement,
                    };
                    runs.push(one_run(&case, &calib, &views, &args)?);
                }
            }
        }
    }
    if args.json {
        return print_json(&runs);
    }
    let ms = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
    let mut rows = vec![header(&[
        "input",
        "output",
        "transport",
        "subs",
        "fps",
        "views/s/sub",
        "lost",
        "(sink)",
        "added p50 ms",
        "p99",
        "whole p50",
        "p99",
        "(sink",
        "wire)",
        "CPU µs/view",
        "load",
        "in place",
    ])];
    for r in &runs {
        rows.push(vec![
            r.input.clone(),
            r.output.into(),
            format!("{:?}", r.transport).to_lowercase(),
            match r.placement {
                Placement::Pipeline => "-".into(),
                p => format!("{p:?}").to_lowercase(),
            },
            format!("{:.1}", r.fps),
            format!("{:.1}", r.views_per_s),
            format!("{}", r.views_lost),
            format!("{}", r.sink_dropped),
            ms(r.added_ms_p50),
            ms(r.added_ms_p99),
            ms(r.whole_ms_p50),
            ms(r.whole_ms_p99),
            ms(r.whole_sink_ms_p50),
            ms(r.whole_wire_ms_p50),
            format!("{:.0}", r.cpu_us_per_view),
            format!("{:.2}", r.load),
            r.in_place
                .map_or("-".into(), |f| format!("{:.0}%", 100.0 * f)),
        ]);
    }
    let pace = if args.fast {
        "as fast as possible".to_string()
    } else if args.fps > 0.0 {
        format!("paced at {} fps", args.fps)
    } else {
        "paced as recorded (15 fps)".to_string()
    };
    let views_line = if args.views.is_empty() {
        "the default views".to_string()
    } else {
        format!("views {}", args.views.join(","))
    };
    let mut losses = String::new();
    for r in runs.iter().filter(|r| r.views_lost > 0) {
        let placed = if r.lost_at.is_empty() {
            "none between the first and the last frame received".to_string()
        } else {
            r.lost_at.join(", ")
        };
        let range = r
            .received_frames
            .map_or("no frame received".into(), |(a, b)| {
                format!("frames {a}–{b} received")
            });
        losses += &format!(
            "lost in {} {} {:?} {:?}: {placed} ({range})\n",
            r.input, r.output, r.transport, r.placement
        );
    }
    let extra = format!(
        "{}{}",
        args.cpu_latency_us.map_or(String::new(), |us| format!(
            ", a CPU wake-up latency request of {us} µs held"
        )),
        args.slow_subscriber_ms.map_or(String::new(), |ms| format!(
            "; beside the Zenoh subscribers, one more (a process) taking {ms} ms a sample, not \
             counted"
        )) + if args.publisher_shm {
            "; over TCP too the publisher has its shared-memory pool (Zenoh copies the views \
             for the subscribers)"
        } else {
            ""
        }
    );
    print_out(&format!(
        "{} subscribers (subs: in = sessions of this process, out = a process each), {} \
         frames a run, {pace}, {views_line}; latency from the pipeline's publication to a \
         subscriber's callback; lost = published × subscribers − received, (sink) = those \
         the sink's channel dropped; whole split into (publication → the sink's send, the \
         send → receive) p50; in place = views sent from the shared memory they were \
         rendered in; Zenoh subscribers over {}, runtime {}, out-of-process subscribers' \
         scheduler slice {}, the publisher's delivery threads' {}{}; host: {}\n{}{losses}",
        args.subscribers,
        args.frames,
        if args.link == Link::Unix {
            "a Unix socket"
        } else {
            "127.0.0.1 (TCP)"
        },
        runtime.map_or("Zenoh's defaults".to_string(), |r| format!(
            "{RUNTIME_ENV}={r}"
        )),
        slice_text(args.subscriber_slice_us),
        slice_text(args.publisher_slice_us),
        extra,
        fovea::cpu_latency::idle_setup(),
        table(&rows)
    ))
}

fn slice_text(us: u32) -> String {
    match us {
        0 => "the kernel's default".to_string(),
        us => format!("{us} µs"),
    }
}

#[cfg(test)]
mod tests {
    use super::place_losses;
    use std::collections::BTreeMap;

    /// Losses are placed by view and frame between the first and the last frame received,
    /// with how many subscribers missed each; a view no subscriber received in that range
    /// counts for all of them.
    #[test]
    fn losses_are_placed_by_view_and_frame() {
        let views = ["whole", "rf"];
        let mut got: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for sub in 0..3 {
            for q in 10..15u64 {
                for v in views {
                    // Subscriber 1 misses whole#12; nobody gets rf#13.
                    if (sub == 1 && v == "whole" && q == 12) || (v == "rf" && q == 13) {
                        continue;
                    }
                    got.entry(v.to_string()).or_default().push(q);
                }
            }
        }
        let (lost, range) = place_losses(&got, &views, 3);
        assert_eq!(lost, ["whole#12 ×1", "rf#13 ×3"]);
        assert_eq!(range, Some((10, 14)));
        assert_eq!(
            place_losses(&BTreeMap::new(), &views, 3),
            (Vec::<String>::new(), None)
        );
    }
}
