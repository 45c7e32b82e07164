//! `fovea simulate`: render a scene into a recording, ground truth in its metadata.

use anyhow::{Context, Result};
use clap::Args;
use fovea::frame::FramePool;
use fovea::record::{Recorder, RecorderOptions};
use fovea::sim::GroundTruth;
use fovea::source::sim::{SimClock, SimOptions, SimSource};
use fovea::source::FrameSource;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scene file (RON).
    scene: PathBuf,
    /// Output MCAP file.
    #[arg(short, long)]
    out: PathBuf,
    /// Frames to render.
    #[arg(long, default_value_t = 30)]
    frames: u64,
    /// Calibration file to reference in the recording (the one that describes the scene's
    /// lens, for `fovea run`).
    #[arg(long)]
    calibration: Option<String>,
}

pub fn run(args: SimulateArgs) -> Result<()> {
    let scene_text = fovea::io::read_text_limited(&args.scene, fovea::io::TEXT_FILE_LIMIT)?;
    // Scene time stamps: the same scene makes the same file, byte for byte.
    let options = SimOptions {
        clock: SimClock::Scene,
        ..SimOptions::default()
    };
    let mut source = SimSource::open(&args.scene, options)?;
    let mut info = source.stream().clone();
    info.name = "cam0".into();
    info.calibration = args.calibration.clone();
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut recorder = Recorder::create(&args.out, RecorderOptions::default())?;
    let stream = recorder.add_stream(&info)?;
    let sim = source.simulator();
    // The ground truth first (it follows from the scene alone), so a file cut short still
    // has it and the frames stay at the end, as a camera recording's do.
    let truth = GroundTruth::of_simulation(
        sim,
        args.frames,
        scene_text,
        args.scene.display().to_string(),
    );
    let effects = truth.effects.clone();
    recorder.write_metadata(GroundTruth::METADATA_NAME, truth.to_metadata())?;
    let pool = FramePool::new(4);
    let bar = ProgressBar::new(args.frames).with_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} frames, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("rendering {}", args.scene.display()));
    for _ in 0..args.frames {
        let frame = source.next_frame(&pool, Duration::from_secs(3600))?;
        recorder.write_frame(stream, &frame)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let summary = recorder.finish()?;
    // Through print_out: a closed stdout (`| true`, /dev/full) is an error, not a panic.
    super::print_out(&format!(
        "wrote {}: {} frames of {}, {} bytes; effects: {}\n",
        args.out.display(),
        summary.frames.first().copied().unwrap_or(0),
        info.format,
        summary.file_bytes,
        if effects.is_empty() {
            "none".to_string()
        } else {
            effects.join(", ")
        }
    ))
}
