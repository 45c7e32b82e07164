//! The camera settings `fovea record`, `fovea run` and `fovea calibrate --source` share: a
//! capture config file and the flags that override it.

use anyhow::{Context, Result};
use clap::Args;
use fovea::frame::FourCc;
use fovea::source::CaptureConfig;
use std::path::PathBuf;

/// Camera settings (they apply to V4L2 and libcamera sources; other sources ignore them).
#[derive(Debug, Clone, Args)]
pub struct CameraArgs {
    /// Capture settings (RON, `CaptureConfig`): format, size, fps, buffers, controls.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Pixel format to ask a camera for (YUYV, MJPG, …); overrides the config.
    #[arg(long)]
    pub format: Option<String>,
    /// Width to ask for (default the largest offered).
    #[arg(long)]
    pub width: Option<u32>,
    /// Height to ask for.
    #[arg(long)]
    pub height: Option<u32>,
    /// Frame rate to ask for.
    #[arg(long)]
    pub fps: Option<u32>,
    /// A control to set, NAME=VALUE (repeatable; also after every reconnect): exposure,
    /// auto_exposure, gain, …
    #[arg(long = "control", value_name = "NAME=VALUE")]
    pub controls: Vec<String>,
}

impl CameraArgs {
    /// The capture config: the file's (or the default), with the flags applied over it.
    pub fn capture_config(&self) -> Result<CaptureConfig> {
        let mut cfg = match &self.config {
            Some(path) => fovea::config::load_capture_config(path)?,
            None => CaptureConfig::default(),
        };
        if let Some(f) = &self.format {
            cfg.format =
                Some(FourCc::parse(f).with_context(|| format!("--format {f}: not a FourCC"))?);
        }
        cfg.width = self.width.or(cfg.width);
        cfg.height = self.height.or(cfg.height);
        cfg.fps = self.fps.or(cfg.fps);
        for c in &self.controls {
            let (name, value) = c
                .split_once('=')
                .with_context(|| format!("--control {c}: expected NAME=VALUE"))?;
            let value: i64 = value
                .trim()
                .parse()
                .with_context(|| format!("--control {c}: value is not an integer"))?;
            cfg.controls.insert(name.trim().to_string(), value);
        }
        Ok(cfg)
    }
}
