//! `fovea bench calibrate`: the calibration fit against issue 11's targets
//! ([`fovea::bench::calibrate`]), printed as tables or JSON.

use super::{header, print_json, print_out, table};
use anyhow::Result;
use clap::Args;
use fovea::bench::calibrate::{self, FitFigures, Options, Report};
use std::path::PathBuf;

/// `fovea bench calibrate` options.
#[derive(Debug, Args)]
pub struct CalibrateBenchArgs {
    /// Samples per pixel side when rendering the simulated views.
    #[arg(long, default_value_t = 3)]
    pub supersample: usize,
    /// Gaussian noise of the noisy true-corner set, pixels per axis.
    #[arg(long, default_value_t = 0.3)]
    pub noise: f64,
    /// Directory of OpenCV's sample photographs (left01.jpg…, right01.jpg…).
    #[arg(long, default_value = fovea::bench::detect::OPENCV_SAMPLES)]
    pub photos: PathBuf,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: CalibrateBenchArgs) -> Result<()> {
    let defaults = Options::default();
    let options = Options {
        supersample: args.supersample.max(1),
        noise_px: args.noise,
        photo_dir: args.photos.clone(),
        ..defaults
    };
    let report = calibrate::run(&options)?;
    if args.json {
        return print_json(&report);
    }
    print_out(&format_report(&report))
}

fn f(v: f64, digits: usize) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.digits$}")
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3}"))
}

fn fit_row(x: &FitFigures) -> Vec<String> {
    vec![
        x.name.clone(),
        format!("{}/{}", x.views_used, x.views),
        format!("{}/{}", x.partial_used.0, x.views_partial),
        x.corners.to_string(),
        x.corners_beyond_50deg.to_string(),
        f(x.rms_px, 4),
        f(x.theta_max_deg, 2),
        if x.max_relative_error.is_nan() {
            "-".into()
        } else {
            format!("{:.1e}", x.max_relative_error)
        },
        f(x.centre_error_px, 4),
        f(x.r_error_px, 4),
    ]
}

fn format_report(r: &Report) -> String {
    let s = &r.simulated;
    let mut out = format!(
        "simulated: {} views of {} at {}x{} rendered through a WAF lens (θmax 60°), the \
         outer ring cut by the image circle; errors against the true camera:\n",
        s.views, s.board, s.width, s.height
    );
    let mut rows = vec![header(&[
        "corners",
        "views used",
        "partial used",
        "N",
        "N beyond 50°",
        "RMS px",
        "θmax °",
        "max rel err",
        "centre err px",
        "r(θ) err px",
    ])];
    for x in &s.fits {
        rows.push(fit_row(x));
    }
    out.push_str(&table(&rows));
    for x in &s.fits {
        if let Some(e) = &x.error {
            out.push_str(&format!("{}: the fit failed: {e}\n", x.name));
        }
    }
    out.push_str("\ntargets (issue 11):\n");
    let mut rows = vec![header(&["set", "figure", "measured", "target", ""])];
    for x in &s.fits {
        for t in &x.targets {
            rows.push(vec![
                x.name.clone(),
                t.name.clone(),
                if t.measured.abs() < 1e-3 && t.measured != 0.0 {
                    format!("{:.2e}", t.measured)
                } else {
                    format!("{:.4}", t.measured)
                },
                t.target.clone(),
                if t.pass { "PASS" } else { "FAIL" }.into(),
            ]);
        }
    }
    out.push_str(&table(&rows));
    out.push_str(&format!(
        "\ntime of the {}-view {}x{} calibration: detection {:.2} s, fit {:.2} s, total {:.2} s \
         (target < 10 s)\n",
        s.views,
        s.width,
        s.height,
        s.detect_s,
        s.fit_s,
        s.detect_s + s.fit_s
    ));
    if r.photos.is_empty() {
        out.push_str(&format!(
            "\nno OpenCV sample photographs in {} (Debian: apt-get install opencv-doc, as \
             scripts/setup-system.sh does)\n",
            r.photo_dir.display()
        ));
        return out;
    }
    out.push_str(&format!(
        "\nOpenCV's sample photographs ({}), RMS px:\n",
        r.photo_dir.display()
    ));
    let mut rows = vec![header(&[
        "set",
        "images",
        "fovea found",
        "fovea used",
        "fovea RMS (own corners)",
        "OpenCV found",
        "OpenCV fisheye RMS",
        "eq. 19 on OpenCV's corners",
        "fovea / eq. 19",
    ])];
    for p in &r.photos {
        rows.push(vec![
            p.set.clone(),
            p.images.to_string(),
            p.fovea_found.to_string(),
            p.fovea_views_used.to_string(),
            opt(p.fovea_rms_px),
            p.opencv_found.map_or("-".into(), |n| n.to_string()),
            opt(p.opencv_fisheye_rms_px),
            opt(p.eq19_on_opencv_rms_px),
            match (p.fovea_rms_px, p.eq19_on_opencv_rms_px) {
                (Some(a), Some(b)) => format!("{:.3}", a / b),
                _ => "-".into(),
            },
        ]);
    }
    out.push_str(&table(&rows));
    for p in &r.photos {
        if let Some(e) = &p.fovea_error {
            out.push_str(&format!("{}: fovea's fit failed: {e}\n", p.set));
        }
    }
    if !r.opencv {
        out.push_str(
            "(built without the opencv feature: fovea's figures alone; \
             `--features opencv` adds OpenCV's in the same run)\n",
        );
    }
    out
}
