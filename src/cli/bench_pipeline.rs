//! `fovea bench pipeline`: throughput, latency and memory of the live pipeline, replaying
//! the bundled recordings as fast as possible. Figures are reported, and compared as
//! ratios within the run (8 subscribers against 1, memory late against early), never
//! asserted as timings.

use super::run_cmd::{data_file, DEFAULT_CALIBRATION};
use super::{print_json, print_out, table};
use anyhow::{Context, Result};
use clap::Args;
use fovea::calib::Calibration;
use fovea::pipeline::{Event, Pipeline, Stats, Status};
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// The recordings the benchmark replays.
const INPUTS: [&str; 2] = [
    "recordings/sim-waf-checkerboard-640x480.mcap",
    "recordings/sim-waf-checkerboard-1280x960.mcap",
];

#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// Frames per measurement (the recordings loop).
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Frames of the memory soak run (8 subscribers, 640×480).
    #[arg(long, default_value_t = 3000)]
    soak_frames: u64,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Row {
    input: String,
    subscribers: usize,
    frames: u64,
    seconds: f64,
    fps: f64,
    latency_ms_p50: Option<f64>,
    latency_ms_p99: Option<f64>,
    fast_subscriber_frames: u64,
    slow_subscriber_dropped: u64,
}

#[derive(Debug, Serialize)]
struct Soak {
    frames: u64,
    /// (frames processed, resident set in MiB) samples.
    rss_mib: Vec<(u64, f64)>,
    /// Resident set at the end over the one at 10 % of the run.
    growth_late_over_early: f64,
    peak_rss_mib: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    runs: Vec<Row>,
    /// fps with 8 subscribers (one slow) over fps with 1, per input.
    fps_ratio_8_over_1: Vec<(String, f64)>,
    soak: Soak,
}

/// `VmRSS` and `VmHWM` of this process, MiB.
fn rss_mib() -> (f64, f64) {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map_or(0.0, |kib| kib / 1024.0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// One measurement: replay `input` looping for `frames` frames with `subscribers`
/// subscribers to every view, the last of them slow when there are several.
fn measure(
    input: &Path,
    calib: &Calibration,
    frames: u64,
    subscribers: usize,
    mut on_progress: impl FnMut(u64),
) -> Result<(Row, Stats)> {
    let mut options = OpenOptions::default();
    options.replay.pacing = Pacing::AsFastAsPossible;
    options.replay.looping = true;
    let pipeline = Pipeline::builder()
        .source(SourceSpec::Replay(input.to_path_buf()), options)
        .calibration(calib.clone())
        .max_frames(frames)
        .lossless(true)
        .start()
        .with_context(|| format!("replaying {}", input.display()))?;
    let subs: Vec<_> = (0..subscribers)
        .map(|_| pipeline.subscribe(None, 8))
        .collect();
    let t0 = Instant::now();
    let fast_frames = std::thread::scope(|scope| {
        let mut handles = Vec::new();
        for (i, sub) in subs.iter().enumerate() {
            let slow = subscribers > 1 && i == subscribers - 1;
            handles.push(scope.spawn(move || {
                let mut n = 0u64;
                loop {
                    match sub.recv_timeout(Duration::from_secs(30)) {
                        Some(Event::Frame(_)) => {
                            n += 1;
                            if slow {
                                std::thread::sleep(Duration::from_millis(20));
                            }
                        }
                        Some(Event::Status(Status::Stopped)) | None => break,
                        Some(Event::Status(_)) => {}
                    }
                }
                n
            }));
        }
        loop {
            let s = pipeline.stats();
            on_progress(s.frames_out);
            if pipeline.wait(Duration::from_millis(100)) {
                break;
            }
        }
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(0))
            .collect::<Vec<_>>()
    });
    let seconds = t0.elapsed().as_secs_f64();
    let slow_dropped = if subscribers > 1 {
        subs[subscribers - 1].dropped()
    } else {
        0
    };
    let stats = pipeline.stop();
    let row = Row {
        input: input
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        subscribers,
        frames: stats.frames_out,
        seconds,
        fps: stats.frames_out as f64 / seconds,
        latency_ms_p50: stats.latency_ms_p50,
        latency_ms_p99: stats.latency_ms_p99,
        fast_subscriber_frames: fast_frames.first().copied().unwrap_or(0),
        slow_subscriber_dropped: slow_dropped,
    };
    Ok((row, stats))
}

pub fn run(args: PipelineArgs) -> Result<()> {
    let calib = Calibration::load(&data_file(DEFAULT_CALIBRATION)?)?;
    let mut runs = Vec::new();
    let mut ratios = Vec::new();
    for input in INPUTS {
        let path = data_file(input)?;
        let mut fps = Vec::new();
        for subscribers in [1, 8] {
            eprintln!(
                "bench pipeline: {input}, {subscribers} subscriber(s), {} frames",
                args.frames
            );
            let (row, _) = measure(&path, &calib, args.frames, subscribers, |_| {})?;
            fps.push(row.fps);
            runs.push(row);
        }
        ratios.push((input.to_string(), fps[1] / fps[0]));
    }
    eprintln!(
        "bench pipeline: memory soak, {} frames, 8 subscribers",
        args.soak_frames
    );
    let mut samples = Vec::new();
    let step = (args.soak_frames / 30).max(1);
    let mut next = 0;
    measure(
        &data_file(INPUTS[0])?,
        &calib,
        args.soak_frames,
        8,
        |done| {
            if done >= next {
                samples.push((done, rss_mib().0));
                next = done + step;
            }
        },
    )?;
    samples.push((args.soak_frames, rss_mib().0));
    let early = samples
        .iter()
        .find(|(f, _)| *f >= args.soak_frames / 10)
        .map_or(f64::NAN, |s| s.1);
    let late = samples.last().map_or(f64::NAN, |s| s.1);
    let report = Report {
        runs,
        fps_ratio_8_over_1: ratios,
        soak: Soak {
            frames: args.soak_frames,
            rss_mib: samples,
            growth_late_over_early: late / early,
            peak_rss_mib: rss_mib().1,
        },
    };
    if args.json {
        return print_json(&report);
    }
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mut rows = vec![[
        "input",
        "subs",
        "frames",
        "fps",
        "p50_ms",
        "p99_ms",
        "fast_sub_views",
        "slow_sub_dropped",
    ]
    .map(String::from)
    .to_vec()];
    for r in &report.runs {
        rows.push(vec![
            r.input.clone(),
            r.subscribers.to_string(),
            r.frames.to_string(),
            format!("{:.1}", r.fps),
            opt(r.latency_ms_p50),
            opt(r.latency_ms_p99),
            r.fast_subscriber_frames.to_string(),
            r.slow_subscriber_dropped.to_string(),
        ]);
    }
    let mut text = String::from(
        "pipeline: replay as fast as possible, default view set (5 views), one thread per view\n",
    );
    text.push_str(&table(&rows));
    for (input, ratio) in &report.fps_ratio_8_over_1 {
        text.push_str(&format!(
            "fps with 8 subscribers (one slow) / fps with 1, {input}: {ratio:.3}\n"
        ));
    }
    text.push_str(&format!(
        "memory soak, {} frames: RSS {:.1} MiB at 10 % → {:.1} MiB at the end (ratio {:.3}), peak {:.1} MiB\n",
        report.soak.frames,
        early,
        late,
        report.soak.growth_late_over_early,
        report.soak.peak_rss_mib
    ));
    print_out(&text)
}
