//! `fovea calibrate`: frames (a folder of photos, a recording, a live source) → chessboard
//! corners → the WAF camera fit → a calibration file, its figures, and optionally the
//! report PNGs; `fovea calibrate --check FILE.ron` validates a file and prints its figures
//! (given views and `--target` too, it reprojects them through the file: the written file
//! reproduces the RMS it reports).
//!
//! The work is the library's ([`fovea::calib::fit`] for the fit, the chessboard detector
//! for the corners); this module reads frames, shows progress, prints and writes.

use super::calibrate_report;
use super::camera_args::CameraArgs;
use super::image_io::load_png;
use super::{header, print_json, print_out, table};
use anyhow::{bail, Context, Result};
use clap::Args;
use fovea::calib::fit::{self, FitOptions, Fitted, ViewCorners, ViewStatus};
use fovea::calib::{Calibration, Chessboard, Detection};
use fovea::frame::decode::{output_len, Decoder};
use fovea::frame::{Frame, FramePool};
use fovea::model::{fmt_number, RadialLens};
use fovea::remap::PixelKind;
use fovea::source::{self, OpenOptions, SourceSpec};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Arguments of `fovea calibrate`.
#[derive(Debug, Args)]
#[command(group(
    clap::ArgGroup::new("input")
        .args(["images", "recording", "source", "check"])
        .required(true)
        .multiple(true)
))]
pub struct CalibrateArgs {
    /// Every .png/.jpg/.jpeg in this folder is a view.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["recording", "source"])]
    images: Option<PathBuf>,
    /// The frames of this recording (its first stream) are the views.
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "source")]
    recording: Option<PathBuf>,
    /// Use every N-th frame of the recording or source.
    #[arg(long, value_name = "N", default_value_t = 1)]
    every: u64,
    /// A live source (v4l2:/dev/video0, sim:SCENE.ron, ...): `--frames` views from it.
    #[arg(long, value_name = "SPEC", requires = "frames")]
    source: Option<SourceSpec>,
    /// Views taken from `--source`.
    #[arg(long, value_name = "N")]
    frames: Option<u64>,
    /// Capture settings of `--source` (as `fovea record` takes them).
    #[command(flatten)]
    camera: CameraArgs,
    /// The board: chessboard:COLSxROWS:SQUARE_MM (inner corners).
    #[arg(long, value_name = "SPEC", required_unless_present = "check")]
    target: Option<Chessboard>,
    /// The calibration file to write (RON).
    #[arg(
        short = 'o',
        long = "output",
        value_name = "FILE.ron",
        required_unless_present = "check"
    )]
    output: Option<PathBuf>,
    /// Write the report PNGs (residuals, coverage, r(θ), RMS per view) into this folder.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Hold the pixel aspect at 1.
    #[arg(long)]
    fix_aspect: bool,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// Validate a calibration file and print its key figures. With views (`--images`,
    /// `--recording` or `--source`) and `--target`, also reproject them through the file
    /// (every view's pose refitted, the camera held) and print their RMS.
    #[arg(long, value_name = "FILE.ron", conflicts_with_all = ["output", "report", "fix_aspect"])]
    check: Option<PathBuf>,
}

/// One frame in grey, named.
struct GreyView {
    name: String,
    width: usize,
    height: usize,
    gray: Vec<u8>,
}

/// The one place frames meet the chessboard detector ([`fovea::calib::detect`]).
fn detect(view: &GreyView, board: &Chessboard) -> Result<Detection, String> {
    fovea::calib::detect::detect_chessboard(&view.gray, view.width, view.height, board)
        .map_err(|e| fovea::error::Chain(&e).to_string())
}

fn bar(len: u64, what: &str) -> ProgressBar {
    ProgressBar::new(len).with_style(
        ProgressStyle::with_template(&format!("{{msg}} [{{bar:30}}] {{pos}}/{{len}} {what}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// The image files of a folder, sorted by name.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("reading the folder {}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|e| {
                    let e = e.to_string_lossy().to_ascii_lowercase();
                    e == "png" || e == "jpg" || e == "jpeg"
                })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        bail!(
            "{} holds no .png, .jpg or .jpeg file: give the folder of the board's photos",
            dir.display()
        );
    }
    Ok(files)
}

/// A frame in grey through the frame module's decoders.
fn frame_to_grey(frame: &Frame, decoder: &mut Decoder, name: String) -> Result<GreyView> {
    let len = output_len(&frame.format, PixelKind::Gray8)
        .with_context(|| format!("{name}: frame format"))?;
    let mut gray = vec![0u8; len];
    decoder
        .decode_into(&frame.format, frame.bytes(), PixelKind::Gray8, &mut gray)
        .with_context(|| format!("decoding {name}"))?;
    Ok(GreyView {
        name,
        width: frame.format.width as usize,
        height: frame.format.height as usize,
        gray,
    })
}

/// What [`gather`] collects: every view's detection, the frame size, and why the detector
/// found no board in a view (`name: reason`).
struct Gathered {
    views: Vec<ViewCorners>,
    size: (u32, u32),
    misses: Vec<String>,
}

/// Detect the board in every view as it is read, with a progress bar.
fn gather(args: &CalibrateArgs, board: &Chessboard) -> Result<Gathered> {
    let every = args.every.max(1);
    let mut views = Vec::new();
    let mut size: Option<(usize, usize)> = None;
    let mut misses = Vec::new();
    let mut take = |v: GreyView, views: &mut Vec<ViewCorners>| -> Result<()> {
        match size {
            None => size = Some((v.width, v.height)),
            Some(s) if s != (v.width, v.height) => bail!(
                "{} is {}×{} but the first view is {}×{}: every view must come from the same \
                 camera mode",
                v.name,
                v.width,
                v.height,
                s.0,
                s.1
            ),
            Some(_) => {}
        }
        let detection = match detect(&v, board) {
            Ok(d) => d,
            Err(why) => {
                misses.push(format!("{}: {why}", v.name));
                Detection::default()
            }
        };
        views.push(ViewCorners {
            name: v.name,
            detection,
        });
        Ok(())
    };
    if let Some(dir) = &args.images {
        let files = image_files(dir)?;
        let pb = bar(files.len() as u64, "images");
        pb.set_message("detecting");
        for f in &files {
            let img = load_png(f)?.to_kind(PixelKind::Gray8);
            let name = f.file_name().map_or_else(
                || f.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            take(
                GreyView {
                    name,
                    width: img.width,
                    height: img.height,
                    gray: img.data.into_vec(),
                },
                &mut views,
            )?;
            pb.inc(1);
        }
        pb.finish_and_clear();
    } else if let Some(path) = &args.recording {
        let mut reader = fovea::record::RecordingReader::open(path)
            .with_context(|| format!("opening the recording {}", path.display()))?;
        let pool = FramePool::new(4);
        let mut decoder = Decoder::new();
        let pb = ProgressBar::new_spinner();
        pb.set_message("detecting");
        let mut index = 0u64;
        while let Some(rf) = reader
            .next_frame(&pool)
            .with_context(|| format!("reading {}", path.display()))?
        {
            if rf.stream != 0 {
                continue;
            }
            if index.is_multiple_of(every) {
                let v = frame_to_grey(&rf.frame, &mut decoder, format!("frame {index}"))?;
                take(v, &mut views)?;
                pb.inc(1);
            }
            index += 1;
        }
        pb.finish_and_clear();
        if views.is_empty() {
            bail!("{} has no frames", path.display());
        }
    } else if let Some(spec) = &args.source {
        let frames = args.frames.unwrap_or(0);
        let options = OpenOptions {
            capture: args.camera.capture_config()?,
            ..OpenOptions::default()
        };
        let mut src = source::open(spec, &options).with_context(|| format!("opening {spec}"))?;
        src.start().with_context(|| format!("starting {spec}"))?;
        let pool = FramePool::new(4);
        let mut decoder = Decoder::new();
        let pb = bar(frames, "views");
        pb.set_message("detecting");
        let mut index = 0u64;
        while (views.len() as u64) < frames {
            let frame = src
                .next_frame(&pool, Duration::from_secs(5))
                .with_context(|| format!("reading a frame from {spec}"))?;
            if index.is_multiple_of(every) {
                let v = frame_to_grey(&frame, &mut decoder, format!("frame {index}"))?;
                take(v, &mut views)?;
                pb.inc(1);
            }
            index += 1;
        }
        let _ = src.stop();
        pb.finish_and_clear();
    }
    let (w, h) = size.unwrap_or((0, 0));
    Ok(Gathered {
        views,
        size: (w as u32, h as u32),
        misses,
    })
}

#[derive(Serialize)]
struct JsonView<'a> {
    name: &'a str,
    corners: usize,
    rms_px: Option<f64>,
    used: bool,
    status: String,
}

#[derive(Serialize)]
struct JsonResult<'a> {
    rms_px: f64,
    views: Vec<JsonView<'a>>,
    calibration: &'a fovea::calib::CalibrationFile,
    std: &'a fovea::calib::ParameterStd,
}

/// Run `fovea calibrate`.
pub fn run(args: CalibrateArgs) -> Result<()> {
    if let Some(path) = &args.check {
        if args.images.is_some() || args.recording.is_some() || args.source.is_some() {
            return reproject(&args, path);
        }
        return check(path, args.json);
    }
    let (Some(board), Some(output)) = (args.target, args.output.clone()) else {
        bail!("give --target chessboard:COLSxROWS:SQUARE_MM and -o FILE.ron");
    };
    let Gathered {
        views,
        size,
        misses,
    } = gather(&args, &board)?;
    let options = FitOptions {
        fix_aspect: args.fix_aspect,
        ..FitOptions::default()
    };
    let source = if let Some(d) = &args.images {
        format!("images in {}", d.display())
    } else if let Some(r) = &args.recording {
        format!("recording {}", r.display())
    } else {
        args.source
            .as_ref()
            .map_or_else(String::new, |s| s.to_string())
    };
    let description = format!(
        "fovea calibrate: {board}, {} views from {source}",
        views.len()
    );
    let pb = ProgressBar::new_spinner();
    pb.set_message("fitting");
    pb.enable_steady_tick(Duration::from_millis(200));
    let fitted = fit::calibrate(&board, size, &views, &options, &description);
    pb.finish_and_clear();
    let fitted = match fitted {
        Ok(f) => f,
        Err(e) => {
            // What the detector said about each image it found no board in, then the fit's
            // verdict.
            for m in misses.iter().take(20) {
                eprintln!("no board: {m}");
            }
            return Err(anyhow::Error::new(e));
        }
    };
    write_file(&fitted.calibration, &output)?;
    if let Some(dir) = &args.report {
        calibrate_report::write(&fitted, dir)?;
    }
    let quality = fitted
        .calibration
        .file()
        .fit
        .clone()
        .context("internal: a fit without its quality figures")?;
    if args.json {
        let views: Vec<JsonView> = fitted
            .views
            .iter()
            .map(|v| JsonView {
                name: &v.name,
                corners: v.corners,
                rms_px: v.rms_px,
                used: v.status == ViewStatus::Used,
                status: v.status.describe(),
            })
            .collect();
        return print_json(&JsonResult {
            rms_px: fitted.rms_px,
            views,
            calibration: fitted.calibration.file(),
            std: &quality.std,
        });
    }
    print_out(&summary(&fitted, &output, args.report.as_deref()))
}

/// Write the file through a temporary name, so a failed write leaves no half file.
fn write_file(cal: &Calibration, path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let name = path.file_name().map_or_else(
        || "calibration".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    let part = path.with_file_name(format!(".{name}.{}.part", std::process::id()));
    std::fs::write(&part, cal.to_ron()).with_context(|| format!("writing {}", part.display()))?;
    std::fs::rename(&part, path).with_context(|| {
        let _ = std::fs::remove_file(&part);
        format!("renaming the finished file onto {}", path.display())
    })
}

fn f3(v: f64) -> String {
    format!("{v:.3}")
}

/// The text report of a fit.
fn summary(fit: &Fitted, output: &Path, report: Option<&Path>) -> String {
    let mut rows = vec![header(&["view", "corners", "rms_px", "status"])];
    for v in &fit.views {
        rows.push(vec![
            v.name.clone(),
            v.corners.to_string(),
            v.rms_px.map_or_else(|| "-".into(), f3),
            v.status.describe(),
        ]);
    }
    let mut out = table(&rows);
    let k = &fit.intrinsics;
    let s = fit.std.values;
    let used = fit
        .views
        .iter()
        .filter(|v| v.status == ViewStatus::Used)
        .count();
    out.push_str(&format!(
        "\nRMS reprojection error {} px over {} corners of {used} views ({} parameters)\n\n",
        f3(fit.rms_px),
        fit.corners_used,
        fit.parameters
    ));
    let mut p = vec![header(&["parameter", "value", "std"])];
    for (i, name) in fovea::model::WafIntrinsics::PARAMETERS.iter().enumerate() {
        let v = k.to_array()[i];
        p.push(vec![
            name.to_string(),
            format!("{v:.6}"),
            if s[i] == 0.0 && i == 5 {
                "held".into()
            } else {
                format!("{:.6}", s[i])
            },
        ]);
    }
    out.push_str(&table(&p));
    let file = fit.calibration.file();
    out.push_str(&format!(
        "\nθmax {}° (the largest field angle a corner was seen at), rmax_px {}, a = ({}, {}, {})\n\
         r_px(θ) standard deviation at most {} px over [0, θmax]\n",
        fmt_number((file.theta_max_deg * 1000.0).round() / 1000.0),
        f3(file.rmax_px),
        fmt_number(file.a[0]),
        fmt_number(file.a[1]),
        fmt_number(file.a[2]),
        f3(file.fit.as_ref().map_or(0.0, |q| q.std.r_px_max)),
    ));
    out.push_str(&format!("wrote {}\n", output.display()));
    if let Some(dir) = report {
        out.push_str(&format!(
            "report: {}\n",
            calibrate_report::FILES
                .iter()
                .map(|f| dir.join(f).display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    out
}

#[derive(Serialize)]
struct JsonCheck<'a> {
    path: String,
    valid: bool,
    calibration: &'a fovea::calib::CalibrationFile,
    central_gain_over_fisheye: f64,
    min_slope_px_per_rad: f64,
}

/// `fovea calibrate --check FILE.ron`.
fn check(path: &Path, json: bool) -> Result<()> {
    let cal = Calibration::load(path)?;
    let f = cal.file();
    let lens = cal.lens();
    let mono = fovea::model::WafLens::monotonicity(lens.coefficients(), lens.theta_max());
    let min_slope = mono.min_slope * f.rmax_px;
    if json {
        return print_json(&JsonCheck {
            path: path.display().to_string(),
            valid: true,
            calibration: f,
            central_gain_over_fisheye: cal.central_gain_over_fisheye(),
            min_slope_px_per_rad: min_slope,
        });
    }
    let mut out = format!(
        "{}: valid\n  {}\n  sensor {}×{}, optical centre ({}, {}), pixel aspect {}\n  \
         θmax {}°, rmax_px {}, a = ({}, {}, {})\n  r_px(θ) strictly increasing on [0, θmax] \
         (smallest slope {} px/rad at {}°); central magnification {}× the fish-eye's\n",
        path.display(),
        if f.description.is_empty() {
            "(no description)"
        } else {
            &f.description
        },
        f.width,
        f.height,
        f3(f.cx),
        f3(f.cy),
        fmt_number(f.pixel_aspect),
        fmt_number((f.theta_max_deg * 1000.0).round() / 1000.0),
        f3(f.rmax_px),
        fmt_number(f.a[0]),
        fmt_number(f.a[1]),
        fmt_number(f.a[2]),
        f3(min_slope),
        f3(mono.theta_at_min.to_degrees()),
        f3(cal.central_gain_over_fisheye()),
    );
    let _ = lens.r_max();
    match &f.fit {
        Some(q) => out.push_str(&format!(
            "  fitted to {} ({} views used, {} dropped, {} corners): RMS {} px; σ cx {} px, \
             σ cy {} px, σ r_px(θ) ≤ {} px{}\n",
            q.target,
            q.views_used,
            q.views_dropped,
            q.corners,
            f3(q.rms_px),
            f3(q.std.cx),
            f3(q.std.cy),
            f3(q.std.r_px_max),
            if q.aspect_fixed {
                "; pixel aspect held at 1"
            } else {
                ""
            }
        )),
        None => out.push_str("  no fit figures (not written by fovea calibrate)\n"),
    }
    print_out(&out)
}

#[derive(Serialize)]
struct JsonReprojected {
    path: String,
    rms_px: f64,
    file_rms_px: Option<f64>,
    views: Vec<JsonReprojectedView>,
}

#[derive(Serialize)]
struct JsonReprojectedView {
    name: String,
    corners: usize,
    rms_px: Option<f64>,
}

/// `fovea calibrate --check FILE.ron --images DIR --target ...`: the views through the
/// file, each view's pose refitted with the camera held ([`fit::evaluate`]).
fn reproject(args: &CalibrateArgs, path: &Path) -> Result<()> {
    let cal = Calibration::load(path)?;
    let Some(board) = args.target else {
        bail!(
            "reprojecting views through {} needs --target chessboard:COLSxROWS:SQUARE_MM",
            path.display()
        );
    };
    let Gathered { views, size, .. } = gather(args, &board)?;
    let (w, h) = cal.size();
    if size != (w, h) {
        bail!(
            "the views are {}×{} but {} is for {w}×{h}",
            size.0,
            size.1,
            path.display()
        );
    }
    let (rms, per_view) = fit::evaluate(&cal, &board, &views, &FitOptions::default())
        .with_context(|| format!("reprojecting the views through {}", path.display()))?;
    let file_rms = cal.file().fit.as_ref().map(|q| q.rms_px);
    if args.json {
        return print_json(&JsonReprojected {
            path: path.display().to_string(),
            rms_px: rms,
            file_rms_px: file_rms,
            views: views
                .iter()
                .zip(&per_view)
                .map(|(v, r)| JsonReprojectedView {
                    name: v.name.clone(),
                    corners: v.detection.corners.len(),
                    rms_px: *r,
                })
                .collect(),
        });
    }
    let mut rows = vec![header(&["view", "corners", "rms_px"])];
    for (v, r) in views.iter().zip(&per_view) {
        rows.push(vec![
            v.name.clone(),
            v.detection.corners.len().to_string(),
            r.map_or_else(|| "-".into(), f3),
        ]);
    }
    let mut out = table(&rows);
    out.push_str(&format!(
        "\n{} views reprojected through {}: RMS {} px{}\n",
        per_view.iter().flatten().count(),
        path.display(),
        f3(rms),
        file_rms.map_or_else(String::new, |r| format!(" (the file's fit: {} px)", f3(r)))
    ));
    print_out(&out)
}
