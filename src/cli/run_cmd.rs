//! `fovea run`: the driver as its users meet it — capture, views, statistics.

use super::camera_args::CameraArgs;
use super::image_io::save_png;
use super::views_cmd::{load_config, parse_interp};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use fovea::calib::Calibration;
use fovea::pipeline::{
    Event, Pipeline, RecorderSink, Sink, SinkError, SinkInput, SinkItem, SinkReport, Stats, Status,
    ViewFilter,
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
    /// v4l2:/dev/video0, v4l2:N, replay:FILE.mcap, sim:SCENE.ron or pattern:…; default the
    /// first V4L2 capture device, or the bundled recording when there is none.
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
    /// Write every view of every N-th frame here as PNG.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// With --out-dir: which frames (sequence number multiple of N).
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
    /// Print the final statistics as JSON on stdout.
    #[arg(long)]
    json: bool,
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

/// `--out-dir`: every view of every N-th frame as a PNG, written under a temporary name
/// and renamed, so a full disk never leaves a truncated PNG behind.
struct PngSink {
    dir: PathBuf,
    every: u64,
    written: u64,
}

impl Sink for PngSink {
    fn name(&self) -> &str {
        "png"
    }

    fn wants(&self) -> SinkInput {
        SinkInput::views(ViewFilter::All, 64)
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        let SinkItem::View(view) = item else {
            return Ok(());
        };
        if view.sequence % self.every.max(1) != 0 {
            return Ok(());
        }
        // View names are checked to be plain file names when the view set is built.
        let name = format!("{}-{:06}.png", view.view, view.sequence);
        let tmp = self.dir.join(format!(".{name}.partial.png"));
        let path = self.dir.join(&name);
        if let Err(e) = save_png(&view.image, &tmp) {
            let _ = std::fs::remove_file(&tmp);
            return Err(SinkError::Other(format!("{e:#}")));
        }
        std::fs::rename(&tmp, &path).map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            SinkError::Io {
                path: path.clone(),
                op: "rename a PNG into place as",
                source,
            }
        })?;
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: self.written,
            summary: format!("wrote {} PNG views to {}", self.written, self.dir.display()),
        })
    }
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
    // A recording or scene as fast as possible: process every frame rather than drop.
    if matches!(args.pace, Pace::Fast) && !matches!(source, SourceSpec::V4l2(_)) {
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
        builder = builder.sink(Box::new(PngSink {
            dir: dir.clone(),
            every: args.every,
            written: 0,
        }));
    }
    // Status only (no views): the sinks take the frames.
    let sub = builder.subscribe(Some(&[]), 64);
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
        if let Some(Event::Status(status)) = sub.recv_timeout(Duration::from_millis(100)) {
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
    if args.json {
        super::print_json(&stats)?;
    }
    stats.result()?;
    Ok(())
}
