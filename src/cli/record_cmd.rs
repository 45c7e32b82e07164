//! `fovea record`: capture (or re-record) a stream into an MCAP file.

use super::camera_args::CameraArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use fovea::record::{
    ensure_not_input, record_from, Compression, Limit, RecordStatus, RecorderOptions, RunEnd,
};
use fovea::source::CaptureConfig;
use fovea::source::{self, OpenOptions, SourceSpec};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Where frames come from: v4l2:/dev/video0, v4l2:0, libcamera:<id or index> (feature
    /// `libcamera`), replay:FILE.mcap, or pattern:FOURCC:WxH@FPS[:drop=N] (a synthetic test
    /// pattern).
    #[arg(long)]
    source: SourceSpec,
    /// Stop after this many frames.
    #[arg(long, conflicts_with = "seconds", required_unless_present = "seconds")]
    frames: Option<u64>,
    /// Stop after this many seconds (driver clock).
    #[arg(long)]
    seconds: Option<f64>,
    /// Output MCAP file.
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    camera: CameraArgs,
    /// Stream name (topic /NAME/image).
    #[arg(long)]
    name: Option<String>,
    /// Calibration file to reference in the recording's metadata.
    #[arg(long)]
    calibration: Option<String>,
    /// Chunk compression: zstd, lz4 or none.
    #[arg(long, default_value = "zstd")]
    compression: String,
    /// Print what was recorded as JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn capture_config(args: &RecordArgs) -> Result<CaptureConfig> {
    let mut cfg = args.camera.capture_config()?;
    if let Some(n) = &args.name {
        cfg.name = n.clone();
    }
    if let Some(c) = &args.calibration {
        cfg.calibration = Some(c.clone());
    }
    Ok(cfg)
}

pub fn run(args: RecordArgs) -> Result<()> {
    let compression = match args.compression.as_str() {
        "zstd" => Compression::Zstd,
        "lz4" => Compression::Lz4,
        "none" => Compression::None,
        other => bail!("--compression {other}: expected zstd, lz4 or none"),
    };
    let limit = match (args.frames, args.seconds) {
        (Some(n), _) => Limit::Frames(n),
        (None, Some(s)) if s > 0.0 && s.is_finite() => Limit::Seconds(s),
        (None, Some(s)) => bail!("--seconds {s}: must be a positive number"),
        (None, None) => bail!("give --frames N or --seconds S"),
    };
    if let SourceSpec::Replay(input) = &args.source {
        ensure_not_input(&args.out, input)?;
    }
    let cfg = capture_config(&args)?;
    let options = OpenOptions {
        capture: cfg.clone(),
        ..OpenOptions::default()
    };
    let mut src =
        source::open(&args.source, &options).with_context(|| format!("opening {}", args.source))?;
    let mut stream = src.stream().clone();
    // The name and calibration reference are ours to set whatever the source.
    if args.name.is_some() || !matches!(args.source, SourceSpec::Replay(_)) {
        stream.name = cfg.name.clone();
    }
    if cfg.calibration.is_some() {
        stream.calibration = cfg.calibration.clone();
    }
    eprintln!(
        "recording {} from {} ({}{}) to {}",
        stream.name,
        args.source,
        stream.format,
        stream
            .interval
            .map(|i| format!(", {:.3} fps", i.fps()))
            .unwrap_or_default(),
        args.out.display()
    );
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        // A second handler cannot be installed (tests call run() once per process).
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed));
    }
    let bar = match limit {
        Limit::Frames(n) => ProgressBar::new(n).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        Limit::Seconds(s) => ProgressBar::new((s * 1000.0) as u64).with_style(
            ProgressStyle::with_template("{bar:40} {msg} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        Limit::Unlimited => ProgressBar::new_spinner(),
    };
    let mut renamed = RenamedSource {
        inner: src.as_mut(),
        info: stream,
    };
    let run = record_from(
        &mut renamed,
        &args.out,
        RecorderOptions {
            compression,
            ..RecorderOptions::default()
        },
        limit,
        &stop,
        &mut |frames, secs| match limit {
            Limit::Frames(_) => bar.set_position(frames),
            _ => {
                bar.set_position((secs * 1000.0) as u64);
                bar.set_message(format!("{frames} frames, {secs:.1} s"));
            }
        },
    )?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} frames ({} bytes) to {}; {} dropped, {} corrupt{}",
        run.frames,
        run.file_bytes,
        args.out.display(),
        run.source.dropped,
        run.source.corrupt,
        match &run.end {
            RunEnd::Limit => String::new(),
            RunEnd::Interrupted => "; interrupted".into(),
            RunEnd::EndOfStream => "; source ended".into(),
            RunEnd::SourceFailed(e) => format!("; stopped: {e}"),
            RunEnd::WriteFailed(_) => "; writing failed".into(),
        }
    );
    if args.json {
        super::print_json(&run)?;
    }
    if let RecordStatus::Partial {
        error,
        readable_frames,
    } = &run.status
    {
        bail!(
            "recording {} is partial: {error}; it holds {readable_frames} readable frame(s) \
             of the {} written",
            args.out.display(),
            run.frames
        );
    }
    if let RunEnd::SourceFailed(e) = run.end {
        bail!(
            "source failed after {} frames (file is complete up to there): {e}",
            run.frames
        );
    }
    Ok(())
}

/// The source with the stream name / calibration reference the command line gave.
struct RenamedSource<'a> {
    inner: &'a mut dyn source::FrameSource,
    info: source::StreamInfo,
}

impl source::FrameSource for RenamedSource<'_> {
    fn stream(&self) -> &source::StreamInfo {
        &self.info
    }
    fn start(&mut self) -> Result<(), source::SourceError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), source::SourceError> {
        self.inner.stop()
    }
    fn next_frame(
        &mut self,
        pool: &fovea::frame::FramePool,
        timeout: std::time::Duration,
    ) -> Result<fovea::frame::Frame, source::SourceError> {
        self.inner.next_frame(pool, timeout)
    }
    fn stats(&self) -> source::SourceStats {
        self.inner.stats()
    }
}
