//! `fovea bench detect`: the chessboard detectors on simulated WAF views and OpenCV's
//! sample photographs ([`fovea::bench::detect`]), printed as tables or JSON.

use super::views_cmd::calibration_for;
use anyhow::Result;
use clap::Args;
use fovea::bench::detect::{self, Candidate, Options, Report};
use fovea::calib::Calibration;
use std::path::{Path, PathBuf};

/// `fovea bench detect` options.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Calibration the views are rendered through (default: the bundled synthetic
    /// example, calib/example-waf.ron).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Sensor size WIDTHxHEIGHT of the simulated views (the calibration is scaled to it).
    #[arg(long, default_value = "1280x960")]
    pub size: String,
    /// Samples per pixel side when rendering.
    #[arg(long, default_value_t = 3)]
    pub supersample: usize,
    /// Use only every N-th pose of the standard set (a quick run).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Directory of OpenCV's sample photographs (left01.jpg…, right01.jpg…).
    #[arg(long, default_value = detect::OPENCV_SAMPLES)]
    pub photos: PathBuf,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

const EXAMPLE_CALIB: &str = include_str!("../../calib/example-waf.ron");

pub fn run(args: DetectArgs) -> Result<()> {
    let calib = match &args.calib {
        Some(p) => Calibration::load(p)?,
        None => Calibration::from_ron(EXAMPLE_CALIB, Path::new("calib/example-waf.ron"))?,
    };
    let (w, h) = super::views_cmd::parse_size(&args.size)?;
    let calib = calibration_for(&calib, w, h)?;
    let defaults = Options::default();
    let options = Options {
        poses: defaults
            .poses
            .iter()
            .step_by(args.every.max(1))
            .copied()
            .collect(),
        supersample: args.supersample.max(1),
        photo_dir: args.photos.clone(),
        ..defaults
    };
    let report = detect::run(&calib, &options)?;
    if args.json {
        return super::print_json(&report);
    }
    super::print_out(&format_report(&report))
}

fn px(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3}"))
}

fn rate(found: usize, visible: usize) -> String {
    if visible == 0 {
        "-".into()
    } else {
        format!("{:.1}", 100.0 * found as f64 / visible as f64)
    }
}

fn format_report(r: &Report) -> String {
    let mut s = format!(
        "{} simulated views of {} at {}x{} (corners found %, by field angle θ of the true \
         corner; error = median / p95 px of the found ones):\n",
        r.views, r.board, r.width, r.height
    );
    let mut head = vec!["detector".to_string()];
    if let Some(c) = r.candidates.first() {
        for b in &c.bins {
            head.push(format!("θ {:.0}–{:.0}°", b.lo_deg, b.hi_deg));
        }
    }
    head.extend(["all".into(), "median px".into(), "p95 px".into()]);
    head.extend([
        "wrong".into(),
        "views whole/partial/ambig/none".into(),
        "ms/view".into(),
    ]);
    let mut rows = vec![head];
    for c in &r.candidates {
        rows.push(row(c));
    }
    s.push_str(&super::table(&rows));
    s.push_str("\nerror by θ (median / p95 px):\n");
    let mut rows = vec![vec!["detector".to_string()]];
    if let Some(c) = r.candidates.first() {
        for b in &c.bins {
            rows[0].push(format!("θ {:.0}–{:.0}°", b.lo_deg, b.hi_deg));
        }
    }
    for c in &r.candidates {
        let mut row = vec![c.name.clone()];
        for b in &c.bins {
            row.push(format!("{} / {}", px(b.median_px), px(b.p95_px)));
        }
        rows.push(row);
    }
    s.push_str(&super::table(&rows));
    if r.photos.is_empty() {
        s.push_str(&format!(
            "\nno OpenCV sample photographs in {} (Debian: apt-get install opencv-doc)\n",
            r.photo_dir.display()
        ));
    } else {
        s.push_str(&format!(
            "\nOpenCV's sample photographs ({}):\n",
            r.photo_dir.display()
        ));
        let mut rows = vec![vec![
            "set".to_string(),
            "images".into(),
            "fovea whole".into(),
            "OpenCV found".into(),
            "mean |fovea − OpenCV| px".into(),
            "max px".into(),
        ]];
        for p in &r.photos {
            rows.push(vec![
                p.name.clone(),
                p.images.to_string(),
                p.fovea_whole.to_string(),
                p.opencv_found
                    .map_or("- (feature opencv)".into(), |n| n.to_string()),
                px(p.mean_distance_px),
                px(p.max_distance_px),
            ]);
        }
        s.push_str(&super::table(&rows));
    }
    s
}

fn row(c: &Candidate) -> Vec<String> {
    let mut row = vec![c.name.clone()];
    for b in &c.bins {
        row.push(rate(b.found, b.visible));
    }
    row.push(rate(c.all.found, c.all.visible));
    row.push(px(c.all.median_px));
    row.push(px(c.all.p95_px));
    row.push(c.wrong.to_string());
    row.push(format!(
        "{}/{}/{}/{}",
        c.views_whole, c.views_partial, c.views_ambiguous, c.views_none
    ));
    row.push(format!("{:.0}", c.ms_per_view));
    row
}
