//! `fovea bench net`: the Zenoh sink against the in-process channel, in the same run.
//!
//! For each bundled recording (640×480, 1280×960), output (GREY, Rgb8) and transport — the
//! in-process channel (4 pipeline subscriptions), Zenoh over loopback TCP with shared
//! memory off, Zenoh with shared memory (the sink's pool) — the recording is replayed
//! through the default views, paced as recorded (the bundled recordings are 15 fps) or
//! with `--fast` as fast as possible (lossless), to 4 subscribers (4 Zenoh sessions of this process, each connected to the
//! publisher over 127.0.0.1). Per run: views/s received by each subscriber, views lost
//! (published × 4 − received), added latency from the pipeline's publication to a
//! subscriber's receive (p50/p99, all views, and the 512×512 `whole` view alone), and CPU
//! per view delivered (getrusage of the whole process over the run / views received).
//! Figures are reported, never asserted.

use super::run_cmd::{data_file, DEFAULT_CALIBRATION};
use super::{header, print_json, print_out, table};
use anyhow::{Context, Result};
use clap::Args;
use fovea::calib::Calibration;
use fovea::net::config::NetConfig;
use fovea::net::{
    loopback_locator, open_session, subscriber_config, Clock, NetCamera, PublishOptions, ViewHeader,
};
use fovea::pipeline::{Event, Pipeline};
use fovea::remap::PixelKind;
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use fovea::view::ViewConfig;
use serde::Serialize;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const INPUTS: [&str; 2] = [
    "recordings/sim-waf-checkerboard-640x480.mcap",
    "recordings/sim-waf-checkerboard-1280x960.mcap",
];

#[derive(Debug, Args)]
pub struct NetArgs {
    /// Frames per run (the recordings loop).
    #[arg(long, default_value_t = 150)]
    frames: u64,
    /// Subscribers.
    #[arg(long, default_value_t = 4)]
    subscribers: usize,
    /// Replay as fast as possible (lossless) instead of at the recorded rate (15 fps).
    #[arg(long)]
    fast: bool,
    /// Only these transports (channel, tcp, shm).
    #[arg(long, value_delimiter = ',', default_value = "channel,tcp,shm")]
    transports: Vec<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Transport {
    Channel,
    Tcp,
    Shm,
}

#[derive(Debug, Serialize)]
struct Run {
    input: String,
    output: &'static str,
    transport: Transport,
    frames: u64,
    subscribers: usize,
    /// Views the pipeline published (one subscriber's share).
    views_published: u64,
    /// Views received, all subscribers.
    views_received: u64,
    /// published × subscribers − received.
    views_lost: u64,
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
    /// Process CPU (user + system) over the run per view received, µs.
    cpu_us_per_view: f64,
    /// The sink's own channel drops (Zenoh runs).
    sink_dropped: u64,
    /// Load average (1 min) at the start.
    load: f64,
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

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted.get(i).copied()
}

/// What the subscribers saw: latencies (ms) of every view and of `whole`, and counts.
#[derive(Default)]
struct Seen {
    all_ms: Vec<f64>,
    whole_ms: Vec<f64>,
    received: u64,
}

fn record(seen: &Mutex<Seen>, view: &str, published_unix_ns: u64) {
    let ms = unix_now_ns().saturating_sub(published_unix_ns) as f64 / 1e6;
    let mut s = seen
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    s.received += 1;
    s.all_ms.push(ms);
    if view == "whole" {
        s.whole_ms.push(ms);
    }
}

fn one_run(
    input: &str,
    calib: &Calibration,
    output: PixelKind,
    transport: Transport,
    args: &NetArgs,
) -> Result<Run> {
    let path = data_file(input)?;
    let mut options = OpenOptions::default();
    options.replay.looping = true;
    options.replay.pacing = if args.fast {
        Pacing::AsFastAsPossible
    } else {
        Pacing::RealTime
    };
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut builder = Pipeline::builder()
        .source(SourceSpec::Replay(path.clone()), options)
        .calibration(calib.clone())
        .views(ViewConfig::default())
        .output(output)
        .max_frames(args.frames)
        .lossless(args.fast);
    // Zenoh: the publisher's session, its camera, and the subscribers' sessions.
    let mut sessions = Vec::new();
    let mut subs = Vec::new();
    let mut _net = None;
    let mut channel_subs = Vec::new();
    match transport {
        Transport::Channel => {
            for _ in 0..args.subscribers {
                channel_subs.push(builder.subscribe(None, 8));
            }
        }
        Transport::Tcp | Transport::Shm => {
            let shm = transport == Transport::Shm;
            let net = NetConfig {
                listen: vec!["tcp/127.0.0.1:0".into()],
                ..NetConfig::default()
            };
            let mut config = net.zenoh_config()?;
            if !shm {
                config
                    .insert_json5("transport/shared_memory/enabled", "false")
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            let session = open_session(config)?;
            let endpoint = loopback_locator(&session)
                .context("the publisher's session has no loopback locator")?;
            let camera = NetCamera::declare(
                &session,
                "bench",
                calib,
                &ViewConfig::default(),
                Clock::Recording,
                PublishOptions {
                    shared_memory_mb: if shm { 128 } else { 0 },
                    depth: 8,
                    ..PublishOptions::default()
                },
            )?;
            builder = builder.sink(Box::new(camera.sink()));
            for _ in 0..args.subscribers {
                let s = zenoh::open(subscriber_config(&endpoint, shm)?)
                    .wait()
                    .map_err(|e| anyhow::anyhow!("subscriber session: {e}"))?;
                let seen = seen.clone();
                let sub = s
                    .declare_subscriber("fovea/bench/view/*")
                    .callback(move |sample| {
                        let bytes = sample.payload().to_bytes();
                        if let Ok((h, _)) = ViewHeader::read(&bytes) {
                            let view = sample.key_expr().as_str().rsplit('/').next();
                            record(&seen, view.unwrap_or(""), h.published_unix_ns);
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;
                subs.push(sub);
                sessions.push(s);
            }
            sessions.push(session);
            _net = Some(camera);
            // Let the subscriptions reach the publisher before the first frame.
            std::thread::sleep(Duration::from_millis(500));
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
                        Event::Frame(v) => record(&seen, &v.view, v.published_unix_ns),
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
    drop(subs);
    for s in sessions {
        let _ = s.close().wait();
    }
    let mut s = std::mem::take(
        &mut *seen
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner),
    );
    s.all_ms.sort_by(f64::total_cmp);
    s.whole_ms.sort_by(f64::total_cmp);
    let expected = stats.views_out * args.subscribers as u64;
    let sink_dropped = stats
        .sinks
        .iter()
        .find(|k| k.name == "zenoh")
        .map_or(0, |k| k.dropped);
    Ok(Run {
        input: input.rsplit('/').next().unwrap_or(input).to_string(),
        output: match output {
            PixelKind::Gray8 => "GREY",
            PixelKind::Rgb8 => "Rgb8",
        },
        transport,
        frames: stats.frames_out,
        subscribers: args.subscribers,
        views_published: stats.views_out,
        views_received: s.received,
        views_lost: expected.saturating_sub(s.received),
        views_per_s: s.received as f64 / args.subscribers.max(1) as f64 / elapsed,
        fps: stats.frames_out as f64 / elapsed,
        added_ms_p50: percentile(&s.all_ms, 0.5),
        added_ms_p99: percentile(&s.all_ms, 0.99),
        whole_ms_p50: percentile(&s.whole_ms, 0.5),
        whole_ms_p99: percentile(&s.whole_ms, 0.99),
        cpu_us_per_view: cpu * 1e6 / s.received.max(1) as f64,
        sink_dropped,
        load,
    })
}

pub fn run(args: NetArgs) -> Result<()> {
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    anyhow::ensure!(
        (1..=16).contains(&args.subscribers),
        "--subscribers must be 1 to 16"
    );
    let transports: Vec<Transport> = args
        .transports
        .iter()
        .map(|t| match t.as_str() {
            "channel" => Ok(Transport::Channel),
            "tcp" => Ok(Transport::Tcp),
            "shm" => Ok(Transport::Shm),
            other => Err(anyhow::anyhow!(
                "--transports: {other:?}: expected channel, tcp or shm"
            )),
        })
        .collect::<Result<_>>()?;
    let calib = Calibration::load(&data_file(DEFAULT_CALIBRATION)?)?;
    let mut runs = Vec::new();
    for input in INPUTS {
        for output in [PixelKind::Gray8, PixelKind::Rgb8] {
            for &t in &transports {
                eprintln!("bench net: {input}, {output:?}, {t:?}");
                runs.push(one_run(input, &calib, output, t, &args)?);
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
        "fps",
        "views/s/sub",
        "lost",
        "added p50 ms",
        "p99",
        "whole p50",
        "p99",
        "CPU µs/view",
        "load",
    ])];
    for r in &runs {
        rows.push(vec![
            r.input.clone(),
            r.output.into(),
            format!("{:?}", r.transport).to_lowercase(),
            format!("{:.1}", r.fps),
            format!("{:.1}", r.views_per_s),
            format!("{}", r.views_lost),
            ms(r.added_ms_p50),
            ms(r.added_ms_p99),
            ms(r.whole_ms_p50),
            ms(r.whole_ms_p99),
            format!("{:.0}", r.cpu_us_per_view),
            format!("{:.2}", r.load),
        ]);
    }
    print_out(&format!(
        "{} subscribers, {} frames a run, {}; latency from the pipeline's publication to a \
         subscriber's callback\n{}",
        args.subscribers,
        args.frames,
        if args.fast {
            "as fast as possible"
        } else {
            "paced as recorded (15 fps)"
        },
        table(&rows)
    ))
}
