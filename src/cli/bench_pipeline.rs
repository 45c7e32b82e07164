//! `fovea bench pipeline`: throughput, latency and memory of the live pipeline, replaying
//! the bundled recordings as fast as possible; then the 1280×960 GREY recording paced at
//! 30 fps: capture-to-publish latency against the sum of the views' single-threaded kernel
//! times measured in the same run, and the delay of frames around reconfigurations.
//! Figures are reported, and compared as ratios within the run (8 subscribers against 1,
//! memory late against early, latency over kernels), never asserted as timings.

use super::run_cmd::{data_file, DEFAULT_CALIBRATION};
use super::{print_json, print_out, table};
use anyhow::{Context, Result};
use clap::Args;
use fovea::calib::Calibration;
use fovea::frame::decode::decode_into;
use fovea::frame::FramePool;
use fovea::pipeline::{Event, Pipeline, Stats, Status, ViewSet, ViewSetOptions};
use fovea::record::RecordingReader;
use fovea::remap::{Image, ImageRef, PixelKind};
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use fovea::view::ViewConfig;
use serde::Serialize;
use std::collections::BTreeMap;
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
    /// Frames of the paced (30 fps, 1280×960) latency run, and of the reload run.
    #[arg(long, default_value_t = 300)]
    paced_frames: u64,
    /// Reconfigurations during the reload run (one a second).
    #[arg(long, default_value_t = 8)]
    reloads: u32,
    /// Skip the as-fast-as-possible runs and the soak (paced figures only).
    #[arg(long)]
    paced_only: bool,
    /// Frames of each with/without run of the attention cost (1280×960, as fast as
    /// possible; 0: skip it).
    #[arg(long, default_value_t = 200)]
    attention_frames: u64,
    /// Only the attention cost.
    #[arg(long)]
    attention_only: bool,
    /// The attention stage's settings for the cost (RON `AttentionConfig`, e.g.
    /// `(reduce: 2)`); default the stage's defaults.
    #[arg(long, value_name = "FILE.ron")]
    attention_config: Option<std::path::PathBuf>,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

/// The attention stage's cost: the 1280×960 recording replayed as fast as possible with
/// the default views, with and without the stage on the polar view, runs alternated
/// (without, with, without, with, …) in the same process; frame time = 1 / fps.
#[derive(Debug, Serialize)]
struct AttentionCost {
    input: String,
    /// Frames per run.
    frames: u64,
    /// Runs of each kind.
    runs: usize,
    /// The stage's settings.
    config: fovea::attention::AttentionConfig,
    /// Median frame time without the stage, ms.
    frame_ms_without: f64,
    /// Median frame time with it, ms.
    frame_ms_with: f64,
    /// with / without − 1 (target ≤ 0.15).
    added: f64,
    /// The stage's own mean time per frame on the processing thread, ms (from the
    /// pipeline's statistics), and over the frame time without it.
    stage_ms: f64,
    stage_over_frame: f64,
    /// Load average (1 min) before and after.
    load: (f64, f64),
    /// The stage phase by phase, run alone on the recording's polar views (one thread,
    /// after the alternated runs; `frames` frames).
    profile: fovea::attention::StageProfile,
}

/// Passes of the stage alone over the same frames: each phase's time is its least over
/// them (what the stage costs when nothing else wants the core).
const PROFILE_PASSES: usize = 5;

/// The stage alone on the polar view of `frames` frames of the recording (looped), phase
/// by phase: [`PROFILE_PASSES`] passes, a new stage each, each phase's least time.
fn attention_profile(
    input: &Path,
    calib: &Calibration,
    frames: u64,
    config: &fovea::attention::AttentionConfig,
) -> Result<fovea::attention::StageProfile> {
    let mut best: Option<fovea::attention::StageProfile> = None;
    for _ in 0..PROFILE_PASSES {
        let p = attention_profile_pass(input, calib, frames, config)?;
        best = Some(match best {
            None => p,
            Some(b) => fovea::attention::StageProfile {
                load_ns: b.load_ns.min(p.load_ns),
                coarse_ns: b.coarse_ns.min(p.coarse_ns),
                global_lk_ns: b.global_lk_ns.min(p.global_lk_ns),
                cells_ns: b.cells_ns.min(p.cells_ns),
                refine_ns: b.refine_ns.min(p.refine_ns),
                detect_ns: b.detect_ns.min(p.detect_ns),
                flow_ns: b.flow_ns.min(p.flow_ns),
                ..b
            },
        });
    }
    best.context("no profile pass")
}

fn attention_profile_pass(
    input: &Path,
    calib: &Calibration,
    frames: u64,
    config: &fovea::attention::AttentionConfig,
) -> Result<fovea::attention::StageProfile> {
    let pool = FramePool::new(2);
    let mut reader = RecordingReader::open(input)?;
    let mut stage: Option<(ViewSet, usize, Image, fovea::attention::Attention)> = None;
    let mut decoded = Vec::new();
    let mut done = 0u64;
    while done < frames {
        let Some(rec) = reader.next_frame(&pool)? else {
            anyhow::ensure!(done > 0, "{}: no frame", input.display());
            reader = RecordingReader::open(input)?;
            continue;
        };
        let frame = rec.frame;
        let (w, h) = (frame.format.width, frame.format.height);
        decoded.resize(PixelKind::Gray8.len(w, h), 0);
        decode_into(&frame.format, frame.bytes(), PixelKind::Gray8, &mut decoded)?;
        if stage.is_none() {
            let spec = fovea::pipeline::AttentionSpec {
                view: "polar".into(),
                config: config.clone(),
            };
            let set = ViewSet::build(
                calib,
                &ViewConfig::default(),
                w,
                h,
                ViewSetOptions::default(),
            )?
            .with_attention(&spec)?;
            let index = set
                .views()
                .iter()
                .position(|v| v.name() == "polar")
                .context("the default views have no polar view")?;
            let view = set.views().get(index).context("polar view")?;
            let (vw, vh) = view.size();
            let image = Image::new(vw, vh, PixelKind::Gray8)?;
            let grid = set.attention().context("attention plan")?.grid().clone();
            let attention = fovea::attention::Attention::new(grid, config)?;
            stage = Some((set, index, image, attention));
        }
        let Some((set, index, image, attention)) = stage.as_mut() else {
            continue;
        };
        let src = ImageRef::packed(&decoded, w as usize, h as usize, PixelKind::Gray8)?;
        let view = set.views().get(*index).context("polar view")?;
        view.plan().run(&src, &mut image.as_mut())?;
        attention.process(&image.as_ref())?;
        done += 1;
    }
    Ok(stage.map(|s| *s.3.profile()).unwrap_or_default())
}

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// Frame time (ms) of one as-fast-as-possible lossless run, and the stage's mean ms.
fn attention_run(
    input: &Path,
    calib: &Calibration,
    frames: u64,
    attention: Option<&fovea::attention::AttentionConfig>,
) -> Result<(f64, Option<f64>)> {
    let mut options = OpenOptions::default();
    options.replay.pacing = Pacing::AsFastAsPossible;
    options.replay.looping = true;
    let mut b = Pipeline::builder()
        .source(SourceSpec::Replay(input.to_path_buf()), options)
        .calibration(calib.clone())
        .max_frames(frames)
        .lossless(true);
    if let Some(c) = attention {
        b = b.attention(c.clone(), "polar");
    }
    let sub = b.subscribe(None, 64);
    let t0 = Instant::now();
    let pipeline = b
        .start()
        .with_context(|| format!("replaying {}", input.display()))?;
    while let Some(e) = sub.recv_timeout(Duration::from_secs(30)) {
        if let Event::Status(Status::Stopped) = e {
            break;
        }
    }
    let seconds = t0.elapsed().as_secs_f64();
    let stats = pipeline.stop();
    stats.result()?;
    Ok((
        seconds * 1e3 / stats.frames_out.max(1) as f64,
        stats.attention_ms_mean,
    ))
}

fn attention_cost(
    calib: &Calibration,
    frames: u64,
    config_file: Option<&Path>,
) -> Result<AttentionCost> {
    let input = data_file(INPUTS[1])?;
    let config = match config_file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            ron::from_str::<fovea::attention::AttentionConfig>(&text)
                .with_context(|| format!("{}: not an attention configuration", path.display()))?
        }
        None => fovea::attention::AttentionConfig::default(),
    };
    let load0 = loadavg();
    let runs = 3;
    let (mut without, mut with, mut stage) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..runs {
        eprintln!(
            "bench pipeline: attention cost, run {} of {runs}, {frames} frames without and with",
            i + 1
        );
        without.push(attention_run(&input, calib, frames, None)?.0);
        let (ms, st) = attention_run(&input, calib, frames, Some(&config))?;
        with.push(ms);
        stage.push(st.unwrap_or(f64::NAN));
    }
    let (fw, fa, st) = (median(&mut without), median(&mut with), median(&mut stage));
    let load1 = loadavg();
    let profile = attention_profile(&input, calib, frames, &config)?;
    Ok(AttentionCost {
        input: INPUTS[1].to_string(),
        frames,
        runs,
        config,
        frame_ms_without: fw,
        frame_ms_with: fa,
        added: fa / fw - 1.0,
        stage_ms: st,
        stage_over_frame: st / fw,
        load: (load0, load1),
        profile,
    })
}

fn print_attention(c: &AttentionCost) -> Result<()> {
    print_out(&(format!(
        "attention stage cost ({}, default views, stage on polar (reduce {}), {} runs of {} frames each way, alternated, as fast as possible): frame time {:.2} ms without, {:.2} ms with: +{:.1} % (target ≤ 15 %); the stage itself {:.2} ms a frame = {:.1} % of the frame time without it; load {:.1} → {:.1}\n",
        c.input,
        c.config.reduce,
        c.runs,
        c.frames,
        c.frame_ms_without,
        c.frame_ms_with,
        c.added * 100.0,
        c.stage_ms,
        c.stage_over_frame * 100.0,
        c.load.0,
        c.load.1
    ) + &format!(
        "  the stage alone on the recording's polar views, {} frames (each phase the least \
         of {PROFILE_PASSES} passes): {}\n",
        c.profile.frames,
        c.profile.summary()
    )))
}

/// The paced figures: latency at 30 fps against the kernels, and reloads.
#[derive(Debug, Serialize)]
struct Paced {
    input: String,
    fps: f64,
    frames: u64,
    /// Frames the pipeline lost (queue drops) in the steady run.
    dropped: u64,
    latency_ms_p50: f64,
    latency_ms_p99: f64,
    latency_ms_max: f64,
    /// Where the latency went (medians of each part), ms.
    latency_parts_ms_p50: Option<fovea::pipeline::LatencyPartsMs>,
    /// Each default view's single-threaded kernel time on one frame (median of 15), ms.
    kernel_ms: Vec<(String, f64)>,
    kernels_sum_ms: f64,
    /// p50 latency over Σ kernels (target ≤ 1.25).
    p50_over_kernels: f64,
    /// Σ kernels when each round of them starts after a frame interval's sleep (as in
    /// the paced pipeline: caches cooled), medians, ms.
    kernels_cold_sum_ms: f64,
    /// p50 latency over that.
    p50_over_cold_kernels: f64,
    /// Each view's kernel time started a frame interval apart, ms (medians).
    kernel_cold_ms: Vec<(String, f64)>,
    /// The same after a touch pass over every plan, ms (medians), their sum, and the touch
    /// pass's time.
    kernel_touched_ms: Vec<(String, f64)>,
    kernels_touched_sum_ms: f64,
    touch_ms: f64,
    /// Bytes of each view's plan read per frame.
    plan_bytes: Vec<(String, usize)>,
    /// Process CPU time per frame (user + system, every thread), ms.
    cpu_ms_per_frame: f64,
    /// The same run with low-latency waiting off (every wait blocks), right after.
    blocking: Blocking,
    reload: Reload,
}

/// The paced run with [`fovea::pipeline::PipelineBuilder::low_latency`] off.
#[derive(Debug, Serialize)]
struct Blocking {
    latency_ms_p50: f64,
    latency_ms_p99: f64,
    latency_parts_ms_p50: Option<fovea::pipeline::LatencyPartsMs>,
    cpu_ms_per_frame: f64,
}

/// User + system CPU time of this process so far, ms.
fn cpu_ms() -> f64 {
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF is always valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let ms = |t: libc::timeval| t.tv_sec as f64 * 1e3 + t.tv_usec as f64 / 1e3;
    ms(u.ru_utime) + ms(u.ru_stime)
}

/// One paced steady run: its statistics and the process CPU per frame, ms.
fn steady_run(
    input: &Path,
    calib: &Calibration,
    frames: u64,
    fps: f64,
    low_latency: bool,
) -> Result<(Stats, f64)> {
    let cpu0 = cpu_ms();
    let pipeline = Pipeline::builder()
        .source(SourceSpec::Replay(input.to_path_buf()), paced_options(fps))
        .calibration(calib.clone())
        .max_frames(frames)
        .low_latency(low_latency)
        .start()
        .with_context(|| format!("replaying {}", input.display()))?;
    let sub = pipeline.subscribe(None, 64);
    while let Some(e) = sub.recv_timeout(Duration::from_secs(30)) {
        if let Event::Status(Status::Stopped) = e {
            break;
        }
    }
    let stats = pipeline.stop();
    let cpu = (cpu_ms() - cpu0) / stats.frames_out.max(1) as f64;
    Ok((stats, cpu))
}

#[derive(Debug, Serialize)]
struct Reload {
    reconfigurations: u64,
    /// Time one reconfigure call took (building the new LUTs on the calling thread), ms.
    reconfigure_ms_max: f64,
    frames: u64,
    dropped: u64,
    /// Largest capture-to-publish latency of a frame published while a reconfigure call
    /// was running or within two frame intervals after, in frame intervals (target ≤ 2).
    max_delay_intervals_around_reload: f64,
    /// Largest over every frame of the run, in frame intervals.
    max_delay_intervals_overall: f64,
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
    soak: Option<Soak>,
    paced: Paced,
    attention: Option<AttentionCost>,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// How warm the caches are when [`kernel_times`] runs a round of the views.
#[derive(Debug, Clone, Copy)]
enum Warmth {
    /// Rounds back to back.
    Warm,
    /// Each round after sleeping this long (as the paced pipeline waits between frames:
    /// caches cooled by the wait).
    Cold(Duration),
    /// As `Cold`, then every plan read once ([`fovea::remap::Remapper::touch`], the costliest
    /// last) before the round: what a touch pass just before a frame would buy.
    ColdTouched(Duration),
}

/// One view's kernel time: name, median ms, plan bytes read per frame.
type KernelTime = (String, f64, usize);

/// Each view's kernel on the recording's first frame, single-threaded, on caches as warm as
/// `warmth` says, and the median time of the touch passes (ms; 0 without them).
fn kernel_times(
    input: &Path,
    calib: &Calibration,
    warmth: Warmth,
) -> Result<(Vec<KernelTime>, f64)> {
    let mut reader = RecordingReader::open(input)?;
    let pool = FramePool::new(2);
    let frame = reader
        .next_frame(&pool)?
        .with_context(|| format!("{}: no frame", input.display()))?
        .frame;
    let (w, h) = (frame.format.width, frame.format.height);
    let mut decoded = vec![0u8; PixelKind::Gray8.len(w, h)];
    decode_into(&frame.format, frame.bytes(), PixelKind::Gray8, &mut decoded)?;
    let set = ViewSet::build(
        calib,
        &ViewConfig::default(),
        w,
        h,
        ViewSetOptions::default(),
    )?;
    let src = ImageRef::packed(&decoded, w as usize, h as usize, PixelKind::Gray8)?;
    let mut images = Vec::new();
    for view in set.views() {
        let (vw, vh) = view.size();
        let mut img = Image::new(vw, vh, PixelKind::Gray8)?;
        view.plan().run(&src, &mut img.as_mut())?; // warm the caches
        images.push(img);
    }
    // The costliest plan last (the one the processing thread renders itself).
    let mut by_cost: Vec<usize> = (0..set.views().len()).collect();
    by_cost.sort_by_key(|&i| set.views()[i].plan().tap_count());
    let mut times = vec![Vec::new(); images.len()];
    let mut touches = Vec::new();
    for _ in 0..15 {
        match warmth {
            Warmth::Warm => {}
            Warmth::Cold(gap) => std::thread::sleep(gap),
            Warmth::ColdTouched(gap) => {
                std::thread::sleep(gap);
                let start = Instant::now();
                for &i in &by_cost {
                    set.views()[i].plan().touch();
                }
                touches.push(start.elapsed().as_secs_f64() * 1e3);
            }
        }
        for ((view, img), t) in set.views().iter().zip(&mut images).zip(&mut times) {
            let start = Instant::now();
            let r = view.plan().run(&src, &mut img.as_mut());
            t.push(if r.is_err() {
                f64::NAN
            } else {
                start.elapsed().as_secs_f64() * 1e3
            });
        }
    }
    let touch_ms = if touches.is_empty() {
        0.0
    } else {
        median(&mut touches)
    };
    Ok((
        set.views()
            .iter()
            .zip(&mut times)
            .map(|(v, t)| (v.name().to_string(), median(t), v.plan().frame_bytes()))
            .collect(),
        touch_ms,
    ))
}

fn paced_options(fps: f64) -> OpenOptions {
    let mut options = OpenOptions::default();
    options.replay.pacing = Pacing::FixedRate(fps);
    options.replay.looping = true;
    options
}

/// The paced run: `frames` at `fps`, default views, one subscriber to every view.
fn paced(input: &Path, calib: &Calibration, frames: u64, reloads: u32) -> Result<Paced> {
    let fps = 30.0;
    let interval_ms = 1e3 / fps;
    let gap = Duration::from_secs_f64(1.0 / fps);
    let (warm, _) = kernel_times(input, calib, Warmth::Warm)?;
    let (cold, _) = kernel_times(input, calib, Warmth::Cold(gap))?;
    let (touched, touch_ms) = kernel_times(input, calib, Warmth::ColdTouched(gap))?;
    let sum = |k: &[KernelTime]| k.iter().map(|k| k.1).sum::<f64>();
    let (kernels_sum_ms, kernels_cold_sum_ms) = (sum(&warm), sum(&cold));
    let kernels_touched_sum_ms = sum(&touched);
    let plan_bytes: Vec<(String, usize)> = warm.iter().map(|k| (k.0.clone(), k.2)).collect();
    let ms_of = |k: Vec<KernelTime>| -> Vec<(String, f64)> {
        k.into_iter().map(|(n, ms, _)| (n, ms)).collect()
    };
    let (kernel_ms, kernel_cold_ms) = (ms_of(warm), ms_of(cold));
    let kernel_touched_ms = ms_of(touched);

    let (steady, cpu_ms_per_frame) = steady_run(input, calib, frames, fps, true)?;
    let (blocking, blocking_cpu) = steady_run(input, calib, frames, fps, false)?;
    let ms = |v: Option<f64>| v.unwrap_or(f64::NAN);

    // The reload run: reconfigure once a second with the same calibration and views (a
    // reconfiguration rebuilds every LUT whatever changed, so this is the full cost).
    // Long enough for every reload (a second apart, each taking up to about a second to
    // build on a loaded machine); the run ends early once they are done.
    let reload_frames = (2 * u64::from(reloads) + 2) * fps as u64;
    let pipeline = Pipeline::builder()
        .source(SourceSpec::Replay(input.to_path_buf()), paced_options(fps))
        .calibration(calib.clone())
        .max_frames(reload_frames)
        .start()?;
    let sub = pipeline.subscribe(None, 256);
    let handle = pipeline.handle();
    let views = ViewConfig::default();
    let c = calib.clone();
    let reloader = std::thread::spawn(move || {
        let mut windows = Vec::new();
        for _ in 0..reloads {
            std::thread::sleep(Duration::from_secs(1));
            let start = fovea::frame::unix_now_ns();
            let t = Instant::now();
            if handle.reconfigure(&c, &views).is_err() {
                break;
            }
            windows.push((
                start,
                fovea::frame::unix_now_ns(),
                t.elapsed().as_secs_f64(),
            ));
        }
        windows
    });
    // Per frame: its latest view's latency and publication time.
    let mut per_frame: BTreeMap<u64, (u64, u64)> = BTreeMap::new();
    let mut reloads_done: Option<Instant> = None;
    loop {
        if reloads_done.is_none() && reloader.is_finished() {
            reloads_done = Some(Instant::now());
        }
        // A second of frames after the last reload, then stop.
        if reloads_done.is_some_and(|t| t.elapsed() > Duration::from_secs(1)) {
            break;
        }
        match sub.recv_timeout(Duration::from_millis(100)) {
            Some(Event::Frame(v)) => {
                let e = per_frame.entry(v.sequence).or_insert((0, 0));
                e.0 = e.0.max(v.latency_ns);
                e.1 = e.1.max(v.published_unix_ns);
            }
            Some(Event::Status(Status::Stopped)) => break,
            Some(Event::Status(_) | Event::Attention(_)) | None => {}
        }
    }
    let windows = reloader.join().unwrap_or_default();
    let reload_stats = pipeline.stop();
    let slack_ns = (2.0 * interval_ms * 1e6) as u64;
    let intervals = |ns: u64| ns as f64 / 1e6 / interval_ms;
    let around = per_frame
        .values()
        .filter(|(_, at)| {
            windows
                .iter()
                .any(|(s, e, _)| *at >= *s && *at <= e.saturating_add(slack_ns))
        })
        .map(|(l, _)| intervals(*l))
        .fold(0.0, f64::max);
    let overall = per_frame
        .values()
        .map(|(l, _)| intervals(*l))
        .fold(0.0, f64::max);
    let p50 = ms(steady.latency_ms_p50);
    Ok(Paced {
        input: input
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        fps,
        frames: steady.frames_out,
        dropped: steady.dropped_queue,
        latency_ms_p50: p50,
        latency_ms_p99: ms(steady.latency_ms_p99),
        latency_ms_max: ms(steady.latency_ms_max),
        latency_parts_ms_p50: steady.latency_parts_ms_p50,
        kernel_ms,
        kernels_sum_ms,
        p50_over_kernels: p50 / kernels_sum_ms,
        kernels_cold_sum_ms,
        p50_over_cold_kernels: p50 / kernels_cold_sum_ms,
        kernel_cold_ms,
        kernel_touched_ms,
        kernels_touched_sum_ms,
        touch_ms,
        plan_bytes,
        cpu_ms_per_frame,
        blocking: Blocking {
            latency_ms_p50: ms(blocking.latency_ms_p50),
            latency_ms_p99: ms(blocking.latency_ms_p99),
            latency_parts_ms_p50: blocking.latency_parts_ms_p50,
            cpu_ms_per_frame: blocking_cpu,
        },
        reload: Reload {
            reconfigurations: reload_stats.reconfigurations,
            reconfigure_ms_max: windows.iter().map(|w| w.2 * 1e3).fold(0.0, f64::max),
            frames: reload_stats.frames_out,
            dropped: reload_stats.dropped_queue,
            max_delay_intervals_around_reload: around,
            max_delay_intervals_overall: overall,
        },
    })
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
                        Some(Event::Status(_) | Event::Attention(_)) => {}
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
    if args.frames == 0 || args.paced_frames == 0 || (!args.paced_only && args.soak_frames == 0) {
        anyhow::bail!("--frames, --paced-frames and --soak-frames must be at least 1");
    }
    let calib = Calibration::load(&data_file(DEFAULT_CALIBRATION)?)?;
    if args.attention_only {
        anyhow::ensure!(
            args.attention_frames > 0,
            "--attention-only needs --attention-frames ≥ 1"
        );
        let c = attention_cost(
            &calib,
            args.attention_frames,
            args.attention_config.as_deref(),
        )?;
        return if args.json {
            print_json(&c)
        } else {
            print_attention(&c)
        };
    }
    let mut runs = Vec::new();
    let mut ratios = Vec::new();
    let fast_inputs: &[&str] = if args.paced_only { &[] } else { &INPUTS };
    for &input in fast_inputs {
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
    let soak = if args.paced_only {
        None
    } else {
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
        Some(Soak {
            frames: args.soak_frames,
            rss_mib: samples,
            growth_late_over_early: late / early,
            peak_rss_mib: rss_mib().1,
        })
    };
    eprintln!(
        "bench pipeline: paced 30 fps, {}, {} frames, then {} reloads",
        INPUTS[1], args.paced_frames, args.reloads
    );
    let paced = paced(
        &data_file(INPUTS[1])?,
        &calib,
        args.paced_frames,
        args.reloads,
    )?;
    let attention = match args.attention_frames {
        0 => None,
        n => Some(attention_cost(&calib, n, args.attention_config.as_deref())?),
    };
    let report = Report {
        runs,
        fps_ratio_8_over_1: ratios,
        soak,
        paced,
        attention,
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
    let mut text = String::new();
    if !report.runs.is_empty() {
        text.push_str(
            "pipeline: replay as fast as possible, default view set (5 views), persistent view workers\n",
        );
        text.push_str(&table(&rows));
    }
    for (input, ratio) in &report.fps_ratio_8_over_1 {
        text.push_str(&format!(
            "fps with 8 subscribers (one slow) / fps with 1, {input}: {ratio:.3}\n"
        ));
    }
    if let Some(soak) = &report.soak {
        let early = soak
            .rss_mib
            .iter()
            .find(|(f, _)| *f >= soak.frames / 10)
            .map_or(f64::NAN, |s| s.1);
        let late = soak.rss_mib.last().map_or(f64::NAN, |s| s.1);
        text.push_str(&format!(
            "memory soak, {} frames: RSS {:.1} MiB at 10 % → {:.1} MiB at the end (ratio {:.3}), peak {:.1} MiB\n",
            soak.frames, early, late, soak.growth_late_over_early, soak.peak_rss_mib
        ));
    }
    let p = &report.paced;
    let kernels: Vec<String> = p
        .kernel_ms
        .iter()
        .map(|(n, ms)| format!("{n} {ms:.3}"))
        .collect();
    text.push_str(&format!(
        "paced {} at {} fps, {} frames ({} dropped): capture-to-publish p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms\n\
         kernels, single-threaded, ms: {} (sum {:.3})\n\
         p50 / sum of kernels: {:.3} (target <= 1.25); p99 {:.3} ms (target <= 3)\n",
        p.input,
        p.fps,
        p.frames,
        p.dropped,
        p.latency_ms_p50,
        p.latency_ms_p99,
        p.latency_ms_max,
        kernels.join(", "),
        p.kernels_sum_ms,
        p.p50_over_kernels,
        p.latency_ms_p99,
    ));
    let per_view = |k: &[(String, f64)]| -> String {
        k.iter()
            .map(|(n, ms)| format!("{n} {ms:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    text.push_str(&format!(
        "the same kernels started a frame interval apart (caches cooled, as paced), ms: {} (sum {:.3}); p50 / that: {:.3}\n\
         cooled, then every plan read once ({:.3} ms, a touch pass before the round), ms: {} (sum {:.3})\n\
         plan bytes read per frame, KiB: {} (sum {:.0})\n",
        per_view(&p.kernel_cold_ms),
        p.kernels_cold_sum_ms,
        p.p50_over_cold_kernels,
        p.touch_ms,
        per_view(&p.kernel_touched_ms),
        p.kernels_touched_sum_ms,
        p.plan_bytes
            .iter()
            .map(|(n, b)| format!("{n} {:.0}", *b as f64 / 1024.0))
            .collect::<Vec<_>>()
            .join(", "),
        p.plan_bytes.iter().map(|b| b.1).sum::<usize>() as f64 / 1024.0,
    ));
    if let Some(parts) = &p.latency_parts_ms_p50 {
        text.push_str(&format!(
            "where the latency went (medians), ms: queue {:.3}, decode {:.3}, render + publish {:.3}\n",
            parts.queue, parts.decode, parts.render
        ));
    }
    let b = &p.blocking;
    text.push_str(&format!(
        "low-latency waiting: CPU {:.3} ms per frame; off (every wait blocks): p50 {:.3} ms, p99 {:.3} ms, \
         CPU {:.3} ms per frame (p50 on / off {:.3}, CPU on / off {:.3})\n",
        p.cpu_ms_per_frame,
        b.latency_ms_p50,
        b.latency_ms_p99,
        b.cpu_ms_per_frame,
        p.latency_ms_p50 / b.latency_ms_p50,
        p.cpu_ms_per_frame / b.cpu_ms_per_frame,
    ));
    if let Some(parts) = &b.latency_parts_ms_p50 {
        text.push_str(&format!(
            "  off: queue {:.3}, decode {:.3}, render + publish {:.3}\n",
            parts.queue, parts.decode, parts.render
        ));
    }
    let r = &p.reload;
    text.push_str(&format!(
        "reload: {} reconfigurations (each up to {:.0} ms on the calling thread) over {} frames ({} dropped): \
         max delay around a reload {:.2} frame intervals (target <= 2), over the whole run {:.2}\n",
        r.reconfigurations,
        r.reconfigure_ms_max,
        r.frames,
        r.dropped,
        r.max_delay_intervals_around_reload,
        r.max_delay_intervals_overall,
    ));
    print_out(&text)?;
    match &report.attention {
        Some(c) => print_attention(c),
        None => Ok(()),
    }
}
