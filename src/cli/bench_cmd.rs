//! `fovea bench`: parse the flags, run the library's harness ([`fovea::bench::accuracy`]
//! for `accuracy`, the pipeline benchmark for `pipeline`), print the report as tables or
//! JSON, and draw it with `--plot`.

use super::image_io::load_png;
use super::views_cmd::{calibration_for, parse_size};
use anyhow::Result;
use clap::{Args, Subcommand};
use fovea::bench::accuracy::{self, Input, Options, Report};
use fovea::calib::Calibration;
use fovea::remap::reference::ErrorStats;
use fovea::view::ViewConfig;
use std::path::{Path, PathBuf};

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Every kernel × view: time per frame, ns per output pixel, error against the f64
    /// reference, the LUT's own precision, and OpenCV on the same maps.
    Accuracy(AccuracyArgs),
    /// The live pipeline replaying the bundled recordings: fps, latency, memory.
    Pipeline(super::bench_pipeline::PipelineArgs),
    /// The chessboard detectors on simulated WAF views (detection rate by field angle,
    /// corner error against the truth) and on OpenCV's sample photographs.
    Detect(super::bench_detect::DetectArgs),
    /// The calibration fit against its targets: a simulated 120° set (detected, exact and
    /// noisy corners), OpenCV's photographs beside OpenCV's fisheye calibration, and time.
    Calibrate(super::bench_calibrate::CalibrateBenchArgs),
    /// Zenoh against the in-process channel: views/s, added latency, CPU per view, over
    /// loopback TCP and shared memory, to 4 subscribers.
    #[cfg(feature = "zenoh")]
    Net(super::bench_net::NetArgs),
}

/// `fovea bench accuracy` options.
#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// Input frame (PNG) from the calibrated camera; default: the procedural scene
    /// rendered through the calibration at each of --sizes.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Draw error versus time to this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Calibration (default: the bundled synthetic example, calib/example-waf.ron).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Frame sizes WIDTHxHEIGHT (ignored with --input).
    #[arg(long, value_delimiter = ',', default_value = "640x480,1280x960")]
    pub sizes: Vec<String>,
    /// Views of the default set to measure (default: all).
    #[arg(long, value_delimiter = ',')]
    pub views: Option<Vec<String>>,
    /// Minimum time spent timing each measurement, milliseconds.
    #[arg(long, default_value_t = 300)]
    pub min_time_ms: u64,
    /// Python with cv2 (opencv-python-headless) for the current-OpenCV comparison;
    /// default: $FOVEA_OPENCV_PYTHON, else target/opencv-venv/bin/python under the current
    /// directory if it exists (benches/setup-opencv-venv.sh makes it).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the Python OpenCV comparison.
    #[arg(long)]
    pub no_python: bool,
}

const EXAMPLE_CALIB: &str = include_str!("../../calib/example-waf.ron");

fn inputs(args: &AccuracyArgs, calib: &Calibration) -> Result<Vec<Input>> {
    if let Some(path) = &args.input {
        let img = load_png(path)?;
        let c = calibration_for(calib, img.width, img.height)?;
        return Ok(vec![Input::from_image(c, &img)]);
    }
    let mut out = Vec::new();
    for s in &args.sizes {
        let (w, h) = parse_size(s)?;
        out.push(Input::rendered(calibration_for(calib, w, h)?)?);
    }
    Ok(out)
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Accuracy(args) => run_accuracy(args),
        BenchCommand::Pipeline(args) => super::bench_pipeline::run(args),
        BenchCommand::Detect(args) => super::bench_detect::run(args),
        BenchCommand::Calibrate(args) => super::bench_calibrate::run(args),
        #[cfg(feature = "zenoh")]
        BenchCommand::Net(args) => super::bench_net::run(args),
    }
}

fn run_accuracy(args: AccuracyArgs) -> Result<()> {
    let calib = match &args.calib {
        Some(p) => Calibration::load(p)?,
        None => Calibration::from_ron(EXAMPLE_CALIB, Path::new("calib/example-waf.ron"))?,
    };
    let config = match &args.views {
        None => ViewConfig::default(),
        Some(names) => fovea::config::select_views(&ViewConfig::default(), names)?,
    };
    let views: Vec<_> = config.views.clone();
    let python = if args.no_python {
        None
    } else {
        accuracy::find_python(args.python.as_deref())?
    };
    let options = Options {
        views,
        min_time_s: args.min_time_ms as f64 / 1e3,
        fill: [0; 3],
        python,
    };
    let report = accuracy::run(&inputs(&args, &calib)?, &options)?;
    if let Some(path) = &args.plot {
        super::bench_plot::draw(&report.kernels, path)?;
    }
    if args.json {
        return super::print_json(&report);
    }
    super::print_out(&format_report(&report))
}

fn fmt_db(s: Option<&ErrorStats>) -> String {
    match s {
        None => "-".into(),
        Some(ErrorStats { psnr_db: None, .. }) => "inf".into(),
        Some(ErrorStats {
            psnr_db: Some(db), ..
        }) => format!("{db:.1}"),
    }
}

fn format_report(r: &Report) -> String {
    let mut s = String::new();
    s.push_str("LUTs (built once; coordinate error of the stored formats against f64):\n");
    let mut rows = vec![vec![
        "size".to_string(),
        "view".into(),
        "out".into(),
        "build_ms".into(),
        "f32_max_px".into(),
        "fixed10_max_px".into(),
        "fixed5_max_px".into(),
        "downsampled_%".into(),
    ]];
    for l in &r.luts {
        rows.push(vec![
            l.size.clone(),
            l.view.clone(),
            l.out_size.clone(),
            format!("{:.2}", l.lut_build_ms),
            format!("{:.2e}", l.precision_fixed10.f32_max_px),
            format!("{:.2e}", l.precision_fixed10.fixed_max_px),
            format!("{:.2e}", l.precision_fixed5.fixed_max_px),
            format!("{:.1}", 100.0 * l.downsampled_fraction),
        ]);
    }
    s.push_str(&super::table(&rows));
    for (size, ms) in &r.lut_total_ms {
        s.push_str(&format!(
            "all LUTs of the default view set at {size}: {ms:.1} ms\n"
        ));
    }
    s.push_str("\nKernels (one thread; error against the f64 supersampled reference):\n");
    let mut rows = vec![vec![
        "size".to_string(),
        "kind".into(),
        "view".into(),
        "kernel".into(),
        "ms".into(),
        "ns/px".into(),
        "PSNR".into(),
        "max".into(),
        "PSNR_down".into(),
        "max_down".into(),
        "max_vs_f32".into(),
        "taps/px".into(),
        "plan_ms".into(),
    ]];
    for k in &r.kernels {
        rows.push(vec![
            k.size.clone(),
            k.kind.to_string(),
            k.view.clone(),
            k.kernel.clone(),
            format!("{:.3}", k.median_ms),
            format!("{:.2}", k.ns_per_px),
            fmt_db(Some(&k.vs_reference)),
            k.vs_reference.max_abs.to_string(),
            fmt_db(k.vs_reference_downsampled.as_ref()),
            k.vs_reference_downsampled
                .map_or("-".into(), |d| d.max_abs.to_string()),
            k.max_vs_bilinear_f32.to_string(),
            format!("{:.1}", k.taps_per_px),
            format!("{:.1}", k.plan_build_ms),
        ]);
    }
    s.push_str(&super::table(&rows));
    if !r.opencv.is_empty() {
        s.push_str("\nOpenCV on the same maps (one thread) and our time over theirs:\n");
        let mut rows = vec![vec![
            "size".to_string(),
            "kind".into(),
            "view".into(),
            "opencv".into(),
            "their_kernel".into(),
            "their_ns/px".into(),
            "ours".into(),
            "our_ns/px".into(),
            "ratio".into(),
            "max_vs_our_f32".into(),
        ]];
        for c in &r.opencv {
            let ours = r.ours_for(c);
            let ours_kernel = ours.map_or("-".to_string(), |k| k.kernel.clone());
            rows.push(vec![
                c.size.clone(),
                c.kind.to_string(),
                c.view.clone(),
                c.opencv.clone(),
                c.kernel.clone(),
                format!("{:.2}", c.ns_per_px),
                ours_kernel,
                ours.map_or("-".into(), |k| format!("{:.2}", k.ns_per_px)),
                ours.map_or("-".into(), |k| format!("{:.2}", k.ns_per_px / c.ns_per_px)),
                c.max_vs_ours_f32.map_or("-".into(), |m| m.to_string()),
            ]);
        }
        s.push_str(&super::table(&rows));
    }
    s.push_str(&format_summary(r));
    for n in &r.notes {
        s.push_str(&format!("note: {n}\n"));
    }
    s
}

/// The targets in one table ([`Report::summary`]): our fixed-point bilinear against the
/// fastest OpenCV bilinear (any version, any map format) and our nearest against theirs;
/// area's cost over bilinear's and what it buys where the view downsamples.
fn format_summary(r: &Report) -> String {
    let mut rows = vec![vec![
        "size".to_string(),
        "kind".into(),
        "view".into(),
        "fixed_ns/px".into(),
        "best_cv_bilinear_ns/px".into(),
        "ratio".into(),
        "nearest_ratio".into(),
        "area/fixed".into(),
        "area/f32".into(),
        "area/best_cv".into(),
        "PSNR_down_gain_dB".into(),
    ]];
    let f2 = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    for row in r.summary() {
        rows.push(vec![
            row.size,
            row.kind.to_string(),
            row.view,
            format!("{:.2}", row.fixed_ns_per_px),
            f2(row.best_cv_bilinear_ns_per_px),
            f2(row.ratio),
            f2(row.nearest_ratio),
            f2(row.area_over_fixed),
            f2(row.area_over_f32),
            f2(row.area_over_best_cv),
            row.psnr_down_gain_db
                .map_or("-".into(), |g| format!("{g:.1}")),
        ]);
    }
    format!(
        "\nSummary (ratio = our time / theirs, ≤ 1 is the target; area/… = area's time over \
         our fixed, our f32 and OpenCV's fastest bilinear; gain = area's PSNR over fixed \
         bilinear's where the view downsamples ≥ 2×):\n{}",
        super::table(&rows)
    )
}
