//! `fovea run`: the driver as its users meet it — capture, views, statistics.

use super::camera_args::CameraArgs;
use super::views_cmd::{load_config, parse_interp};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use fovea::attention::AttentionConfig;
use fovea::calib::Calibration;
use fovea::pipeline::{
    AttentionOutput, Event, Pipeline, PngSink, RecorderSink, Stats, Status, ATTENTION_STREAM,
};
use fovea::record::RecorderOptions;
use fovea::remap::{Interp, PixelKind};
use fovea::source::replay::{Pacing, ReplaySource};
use fovea::source::sim::{SimPacing, SimSource};
use fovea::source::{FrameSource, OpenOptions, SourceSpec};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The recording `fovea run` replays when no camera is attached.
pub const BUNDLED_RECORDING: &str = "recordings/sim-waf-checkerboard-640x480.mcap";
/// The calibration that describes it (and the default for any source).
pub const DEFAULT_CALIBRATION: &str = "calib/example-waf.ron";

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Pace {
    /// Recordings and scenes at their own frame rate, like a camera.
    Realtime,
    /// As fast as the pipeline takes them (benchmarks, batch work).
    Fast,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// v4l2:/dev/video0, v4l2:N, libcamera:ID, replay:FILE.mcap, sim:SCENE.ron or
    /// pattern:…; default the first V4L2 capture device, or the bundled recording when
    /// there is none.
    #[arg(long)]
    source: Option<SourceSpec>,
    /// Calibration (RON); default the one a replayed recording names (beside the
    /// recording, as given, or bundled), else the bundled calib/example-waf.ron.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// View set (RON `ViewConfig`); default whole, fovea, para-fovea, polar and RF grid.
    #[arg(long)]
    views: Option<PathBuf>,
    /// Stop after this many frames.
    #[arg(long)]
    frames: Option<u64>,
    /// Write the views of every N-th frame here as PNG (`--every`).
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// With --out-dir: each view's first frame, then its first at or past every multiple of N
    /// (a frame dropped under load delays a snapshot, never skips it).
    #[arg(long, default_value_t = 1, requires = "out_dir")]
    every: u64,
    /// Also record the raw frames to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Kernel: nearest, bilinear, fixed (default), fixedN, area.
    #[arg(long, default_value = "fixed", value_parser = parse_interp)]
    interp: Interp,
    /// Pacing of recordings and scenes.
    #[arg(long, value_enum, default_value = "realtime")]
    pace: Pace,
    /// Replay the recording in a loop (until --frames or Ctrl-C).
    #[arg(long = "loop")]
    looping: bool,
    /// Views in colour (Rgb8) instead of grey.
    #[arg(long)]
    rgb: bool,
    /// Print the final statistics as JSON on stdout (with --attention: one JSON object a
    /// line, each frame's attention output, then the statistics).
    #[arg(long)]
    json: bool,
    /// Run the attention stage on this Polar or Rf view (default `polar`) and print its
    /// events live: one line per frame with events, on stdout. With --record it is
    /// recorded too, with --out-dir drawn on the view.
    #[arg(long, num_args = 0..=1, default_missing_value = "polar", value_name = "VIEW")]
    attention: Option<String>,
    /// The attention stage's settings (RON `AttentionConfig`; fields left out keep their
    /// defaults).
    #[arg(long, requires = "attention", value_name = "FILE.ron")]
    attention_config: Option<PathBuf>,
    #[command(flatten)]
    camera: CameraArgs,
}

/// A bundled data file (`calib/…`, `recordings/…`), found at run time by
/// [`fovea::data::find`]: `$FOVEA_DATA_DIR`, beside the executable, its source tree, the
/// system data directories. Never a path compiled into the binary.
pub(crate) fn data_file(rel: &str) -> Result<PathBuf> {
    Ok(fovea::data::find(rel)?)
}

fn default_source() -> Result<SourceSpec> {
    #[cfg(feature = "v4l2")]
    {
        let (found, _) = fovea::source::v4l2::list_devices();
        if let Some(dev) = found.first() {
            eprintln!(
                "fovea run: using the first V4L2 capture device, {}",
                dev.path
            );
            return Ok(SourceSpec::V4l2(fovea::source::v4l2::DeviceRef::Path(
                PathBuf::from(&dev.path),
            )));
        }
    }
    let rec = data_file(BUNDLED_RECORDING).context(
        "no V4L2 capture device, and the bundled recording is not installed: give --source \
         (v4l2:/dev/videoN, replay:FILE.mcap, sim:SCENE.ron or pattern:…)",
    )?;
    eprintln!(
        "fovea run: no V4L2 capture device; replaying the bundled recording {}",
        rec.display()
    );
    Ok(SourceSpec::Replay(rec))
}

/// The calibration `fovea run` uses and why.
struct Chosen {
    path: PathBuf,
    why: String,
    /// A bundled data file, named by its bundled name (found on any machine with fovea).
    bundled: Option<String>,
}

impl Chosen {
    /// The reference a recording made at `recording` stores for it.
    fn reference(&self, recording: &Path) -> String {
        match &self.bundled {
            Some(name) => name.clone(),
            None => fovea::calib::reference_for(&self.path, recording),
        }
    }
}

/// The calibration `fovea run` uses and why: `--calib`; else the one a replayed recording
/// names ([`fovea::calib::resolve_reference`]; an error when it cannot be found); else the
/// calibration file a scene's lens is (`lens: Calibration("…")`); else the bundled
/// example.
fn choose_calibration(
    given: Option<&Path>,
    source: &SourceSpec,
    options: &OpenOptions,
) -> Result<Chosen> {
    if let Some(path) = given {
        return Ok(Chosen {
            path: path.to_path_buf(),
            why: "--calib".into(),
            bundled: None,
        });
    }
    if let SourceSpec::Replay(recording) = source {
        let replay = ReplaySource::open(recording, options.replay.clone())
            .with_context(|| format!("opening {source}"))?;
        if let Some(reference) = &replay.stream().calibration {
            let found = fovea::calib::resolve_reference(reference, recording)?;
            return Ok(Chosen {
                why: format!(
                    "named by the recording as {reference:?}, {}",
                    found.found_by
                ),
                bundled: (found.found_by == fovea::calib::FoundBy::Bundled)
                    .then(|| reference.clone()),
                path: found.path,
            });
        }
    }
    if let SourceSpec::Sim(scene) = source {
        let sim = SimSource::open(scene, options.sim.clone())
            .with_context(|| format!("opening {source}"))?;
        if let Some(file) = &sim.stream().calibration {
            return Ok(Chosen {
                path: PathBuf::from(file),
                why: "the scene's lens: Calibration(…)".into(),
                bundled: None,
            });
        }
    }
    let path = data_file(DEFAULT_CALIBRATION).context(
        "no calibration: give --calib FILE.ron (your camera's calibration); the bundled \
         example calibration is not installed",
    )?;
    Ok(Chosen {
        path,
        why: "the bundled example: the source names no calibration; pass --calib FILE.ron \
              for your camera"
            .into(),
        bundled: Some(DEFAULT_CALIBRATION.into()),
    })
}

pub fn run(args: RunArgs) -> Result<()> {
    let source = match args.source.clone() {
        Some(source) => source,
        None => default_source()?,
    };
    let mut options = OpenOptions {
        capture: args.camera.capture_config()?,
        ..OpenOptions::default()
    };
    let (replay_pacing, sim_pacing) = match args.pace {
        Pace::Realtime => (Pacing::RealTime, SimPacing::RealTime),
        Pace::Fast => (Pacing::AsFastAsPossible, SimPacing::AsFastAsPossible),
    };
    options.replay.pacing = replay_pacing;
    options.replay.looping = args.looping;
    options.sim.pacing = sim_pacing;
    let chosen = choose_calibration(args.calib.as_deref(), &source, &options)?;
    eprintln!(
        "fovea run: calibration {} ({})",
        chosen.path.display(),
        chosen.why
    );
    let calibration = Calibration::load(&chosen.path)?;
    let views = load_config(args.views.as_deref())?;
    let mut builder = Pipeline::builder()
        .source(source.clone(), options)
        .calibration(calibration)
        .views(views)
        .interp(args.interp)
        .output(if args.rgb {
            PixelKind::Rgb8
        } else {
            PixelKind::Gray8
        });
    if let Some(n) = args.frames {
        builder = builder.max_frames(n);
    }
    if let Some(view) = &args.attention {
        let config = match &args.attention_config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                ron::from_str::<AttentionConfig>(&text).with_context(|| {
                    format!("{}: not an attention configuration", path.display())
                })?
            }
            None => AttentionConfig::default(),
        };
        builder = builder.attention(config, view);
    }
    // A recording or scene as fast as possible: process every frame rather than drop.
    if matches!(args.pace, Pace::Fast) && !source.is_camera() {
        builder = builder.lossless(true);
    }
    if let Some(path) = &args.record {
        // The calibration used, as this recording must name it (not the source's reference,
        // which is relative to the replayed recording).
        builder = builder.sink(Box::new(
            RecorderSink::new(path, RecorderOptions::default())
                .calibration_reference(chosen.reference(path)),
        ));
    }
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        builder = builder.sink(Box::new(PngSink::new(dir, args.every)));
    }
    // Status only (no views; the attention stream when it runs): the sinks take the frames.
    let sub = if args.attention.is_some() {
        builder.subscribe(Some(&[ATTENTION_STREAM]), 256)
    } else {
        builder.subscribe(Some(&[]), 64)
    };
    let pipeline = builder
        .start()
        .with_context(|| format!("starting the pipeline on {source}"))?;
    eprintln!(
        "fovea run: {source}: {} ({})",
        pipeline.stream().format,
        pipeline.stream().card,
    );
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        // A second handler cannot be installed (tests run several pipelines in one process);
        // then Ctrl-C keeps its default meaning.
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let mut last_print = Instant::now();
    loop {
        if interrupted.load(Ordering::SeqCst) {
            eprintln!("fovea run: interrupted; stopping");
            break;
        }
        let event = sub.recv_timeout(Duration::from_millis(100));
        if let Some(Event::Attention(out)) = &event {
            if !out.events.is_empty() {
                let line = if args.json {
                    serde_json::to_string(&**out)?
                } else {
                    attention_line(out)
                };
                super::print_out(&format!("{line}\n"))?;
            }
        }
        if let Some(Event::Status(status)) = event {
            match &status {
                Status::Disconnected { reason } => {
                    eprintln!("fovea run: source lost ({reason}); reconnecting")
                }
                Status::Reconnected(s) => eprintln!("fovea run: reconnected: {}", s.format),
                Status::ViewsFailed { reason } => eprintln!("fovea run: {reason}"),
                // Sink failures and panics are reported once, at the end, with what was kept.
                _ => {}
            }
            if status == Status::Stopped {
                break;
            }
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            eprintln!("{}", pipeline.stats().line());
            last_print = Instant::now();
        }
    }
    let stats: Stats = pipeline.stop();
    eprintln!("fovea run: done. {}", stats.line());
    for sink in &stats.sinks {
        if let (Some(report), None) = (&sink.report, &sink.error) {
            eprintln!("fovea run: {}", report.summary);
        }
    }
    if args.attention.is_some() {
        eprintln!(
            "fovea run: attention stage: {} frames, {} failed, {} ms per frame",
            stats.attention_out,
            stats.attention_failed,
            stats
                .attention_ms_mean
                .map_or("-".to_string(), |v| format!("{v:.2}"))
        );
    }
    if args.json && args.attention.is_some() {
        // JSON lines: the statistics as the last one.
        super::print_out(&format!("{}\n", serde_json::to_string(&stats)?))?;
    } else if args.json {
        super::print_json(&stats)?;
    }
    stats.result()?;
    Ok(())
}

/// One line for a frame with events: where to look, then every event (degrees).
fn attention_line(out: &AttentionOutput) -> String {
    let deg = f64::to_degrees;
    let mut line = format!("frame {} ({}):", out.sequence, out.view);
    match &out.attention {
        Some(p) => line.push_str(&format!(
            " look at θ {:.1}° φ {:.1}° (score {:.1});",
            deg(p.theta),
            deg(p.phi),
            p.score
        )),
        None => line.push_str(" no attention point;"),
    }
    line.push_str(&format!(" {} event(s):", out.events.len()));
    for e in &out.events {
        line.push_str(&format!(
            " [θ {:.1}°±{:.1} φ {:.1}°±{:.1} flow ({:.2}, {:.2})°/frame, {} cells, confidence {:.2}]",
            deg(e.theta),
            deg(e.extent_theta),
            deg(e.phi),
            deg(e.extent_phi),
            deg(e.flow_theta),
            deg(e.flow_phi),
            e.cells,
            e.confidence
        ));
    }
    line.push_str(&format!(
        " ego roll {:.2}°/frame scale {:+.4}",
        deg(out.ego.dphi),
        out.ego.scale
    ));
    line
}
