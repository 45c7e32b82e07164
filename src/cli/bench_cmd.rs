//! `fovea bench accuracy`: what each step up in accuracy costs in time.
//!
//! For every view of the default set, every kernel and every input (640×480 and 1280×960
//! by default, Gray8 and Rgb8): median time per frame over repeated single-thread runs
//! (the lowest of three rounds' medians), ns per output pixel, and the error against the `f64` supersampled reference (PSNR and
//! maximum absolute error over the whole view and over its downsampled part, where the
//! footprint spans ≥ 2 input pixels), plus each kernel's maximum difference from `f32`
//! bilinear. The LUT's own precision (`f32` and fixed-point coordinates against `f64`)
//! and the LUT build times are reported per view. OpenCV runs on the same maps, input and
//! fill, one thread: Debian's 4.6 through the `opencv` feature, and current OpenCV through
//! `benches/opencv_remap.py` (`opencv-python-headless`), which this command runs when a
//! Python with `cv2` is available.

use super::image_io::load_png;
use super::views_cmd::{calibration_for, parse_size};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use fovea::calib::Calibration;
use fovea::remap::reference::{compare, downsampled_mask, ErrorStats};
use fovea::remap::{Image, InputLayout, Interp, LutPrecision, PixelKind};
use fovea::view::{View, ViewConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Every kernel × view: time per frame, ns per output pixel, error against the f64
    /// reference, the LUT's own precision, and OpenCV on the same maps.
    Accuracy(AccuracyArgs),
    /// The live pipeline replaying the bundled recordings: fps, latency, memory.
    Pipeline(super::bench_pipeline::PipelineArgs),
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
    /// default: target/opencv-venv/bin/python if it exists (benches/setup-opencv-venv.sh
    /// makes it).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the Python OpenCV comparison.
    #[arg(long)]
    pub no_python: bool,
}

const EXAMPLE_CALIB: &str = include_str!("../../calib/example-waf.ron");

/// One kernel on one view and input.
#[derive(Debug, Clone, Serialize)]
pub struct KernelRecord {
    pub(crate) size: String,
    pub(crate) kind: PixelKind,
    pub(crate) view: String,
    pub(crate) out_size: String,
    pub(crate) kernel: String,
    pub(crate) plan_build_ms: f64,
    pub(crate) median_ms: f64,
    pub(crate) ns_per_px: f64,
    pub(crate) vs_reference: ErrorStats,
    pub(crate) vs_reference_downsampled: Option<ErrorStats>,
    pub(crate) max_vs_bilinear_f32: u8,
    pub(crate) taps_per_px: f64,
}

/// One view's LUT.
#[derive(Debug, Clone, Serialize)]
pub struct LutRecord {
    pub(crate) size: String,
    pub(crate) view: String,
    pub(crate) out_size: String,
    pub(crate) lut_build_ms: f64,
    pub(crate) precision_fixed10: LutPrecision,
    pub(crate) precision_fixed5: LutPrecision,
    pub(crate) downsampled_fraction: f64,
}

/// OpenCV on the same maps.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct CvRecord {
    pub(crate) size: String,
    pub(crate) kind: PixelKind,
    pub(crate) view: String,
    pub(crate) opencv: String,
    pub(crate) kernel: String,
    pub(crate) median_ms: f64,
    pub(crate) ns_per_px: f64,
    pub(crate) max_vs_ours_f32: Option<u8>,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    luts: Vec<LutRecord>,
    lut_total_ms: Vec<(String, f64)>,
    kernels: Vec<KernelRecord>,
    opencv: Vec<CvRecord>,
    notes: Vec<String>,
}

/// The run time of `f`, seconds: the median of repeated runs, taken in three rounds of
/// `min_time / 3` each (two warm-up runs first; at least 5 runs a round, at most 500) and
/// the lowest of the three medians kept, so that a burst of load from other processes on
/// this shared machine spoils one round, not the figure. `benches/opencv_remap.py` times
/// OpenCV the same way.
pub(crate) fn time_median(min_time: f64, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    f()?;
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let mut times = Vec::new();
        let start = Instant::now();
        while times.len() < 5
            || (start.elapsed().as_secs_f64() < min_time / 3.0 && times.len() < 500)
        {
            let t = Instant::now();
            f()?;
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        best = best.min(times[times.len() / 2]);
    }
    Ok(best)
}

const KERNELS: [Interp; 5] = [
    Interp::Nearest,
    Interp::BilinearF32,
    Interp::FIXED5,
    Interp::FIXED,
    Interp::Area,
];

struct Frame {
    size: String,
    calib: Calibration,
    images: Vec<Image>,
}

fn frames(args: &AccuracyArgs, calib: &Calibration) -> Result<Vec<Frame>> {
    if let Some(path) = &args.input {
        let img = load_png(path)?;
        let c = calibration_for(calib, img.width, img.height)?;
        return Ok(vec![Frame {
            size: format!("{}x{}", img.width, img.height),
            calib: c,
            images: vec![img.to_kind(PixelKind::Gray8), img.to_kind(PixelKind::Rgb8)],
        }]);
    }
    let mut out = Vec::new();
    for s in &args.sizes {
        let (w, h) = parse_size(s)?;
        let c = calibration_for(calib, w, h)?;
        let rgb = fovea::view::scene::render(&c.camera(), PixelKind::Rgb8)?;
        out.push(Frame {
            size: format!("{w}x{h}"),
            calib: c,
            images: vec![rgb.to_kind(PixelKind::Gray8), rgb],
        });
    }
    Ok(out)
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Accuracy(args) => accuracy(args),
        BenchCommand::Pipeline(args) => super::bench_pipeline::run(args),
    }
}

fn accuracy(args: AccuracyArgs) -> Result<()> {
    let calib = match &args.calib {
        Some(p) => Calibration::load(p)?,
        None => Calibration::from_ron(EXAMPLE_CALIB, Path::new("calib/example-waf.ron"))?,
    };
    let config = match &args.views {
        None => ViewConfig::default(),
        Some(names) => fovea::config::select_views(&ViewConfig::default(), names)?,
    };
    let specs: Vec<_> = config.views.iter().collect();
    let min_time = args.min_time_ms as f64 / 1e3;
    let fill = [0u8; 3];
    let mut report = Report::default();
    let python = if args.no_python {
        None
    } else {
        python_path(args.python.as_deref())
    };
    let scratch = std::env::temp_dir().join(format!("fovea-bench-{}", std::process::id()));
    let mut py_jobs = Vec::new();
    for frame in frames(&args, &calib)? {
        let camera = frame.calib.camera();
        let mut lut_total = 0.0;
        for spec in &specs {
            let view = View::new(spec, &camera)?;
            let t = Instant::now();
            let lut = view.lut()?;
            let lut_ms = t.elapsed().as_secs_f64() * 1e3;
            lut_total += lut_ms;
            let down = downsampled_mask(&lut, 2.0);
            let inside = lut.inside_count().max(1);
            let out_size = format!("{}x{}", view.width(), view.height());
            let out_px = (view.width() * view.height()) as f64;
            report.luts.push(LutRecord {
                size: frame.size.clone(),
                view: view.name().into(),
                out_size: out_size.clone(),
                lut_build_ms: lut_ms,
                precision_fixed10: lut.precision(10),
                precision_fixed5: lut.precision(5),
                downsampled_fraction: down.iter().filter(|&&d| d).count() as f64 / inside as f64,
            });
            for img in &frame.images {
                let src = img.as_ref();
                let layout = InputLayout::of(&src);
                let (reference, valid) = view.reference(&src, &lut, fill)?;
                let down_valid: Vec<bool> =
                    down.iter().zip(&valid).map(|(a, b)| *a && *b).collect();
                let has_down = down_valid.iter().any(|&d| d);
                let mut outputs: Vec<(Interp, Image)> = Vec::new();
                for interp in KERNELS {
                    let t = Instant::now();
                    let plan = view.remapper(&lut, interp, layout, fill)?;
                    let plan_ms = t.elapsed().as_secs_f64() * 1e3;
                    let mut out = Image::new(view.width(), view.height(), img.kind)?;
                    let secs = time_median(min_time, || Ok(plan.run(&src, &mut out.as_mut())?))?;
                    let vs_reference = compare(&out, &reference, Some(&valid))
                        .context("reference size mismatch")?;
                    let vs_down = if has_down {
                        compare(&out, &reference, Some(&down_valid))
                    } else {
                        None
                    };
                    report.kernels.push(KernelRecord {
                        size: frame.size.clone(),
                        kind: img.kind,
                        view: view.name().into(),
                        out_size: out_size.clone(),
                        kernel: interp.name(),
                        plan_build_ms: plan_ms,
                        median_ms: secs * 1e3,
                        ns_per_px: secs * 1e9 / out_px,
                        vs_reference,
                        vs_reference_downsampled: vs_down,
                        max_vs_bilinear_f32: 0,
                        taps_per_px: plan.tap_count() as f64 / out_px,
                    });
                    outputs.push((interp, out));
                }
                let f32_out = outputs
                    .iter()
                    .find(|(i, _)| *i == Interp::BilinearF32)
                    .map(|(_, o)| o.clone())
                    .context("no f32 output")?;
                let n = report.kernels.len();
                for (rec, (_, out)) in report.kernels[n - outputs.len()..].iter_mut().zip(&outputs)
                {
                    rec.max_vs_bilinear_f32 =
                        compare(out, &f32_out, None).map_or(255, |s| s.max_abs);
                }
                if view.rf_grid().is_some() {
                    // A chip has no cv::remap counterpart: its RFs are not a point map.
                    continue;
                }
                let (mx, my) = lut.opencv_maps();
                #[cfg(feature = "opencv")]
                {
                    let recs = super::bench_opencv::time_remap(
                        &src,
                        &mx,
                        &my,
                        view.width(),
                        view.height(),
                        fill,
                        &f32_out,
                        min_time,
                    )?;
                    for (opencv, kernel, secs, max_diff) in recs {
                        report.opencv.push(CvRecord {
                            size: frame.size.clone(),
                            kind: img.kind,
                            view: view.name().into(),
                            opencv,
                            kernel,
                            median_ms: secs * 1e3,
                            ns_per_px: secs * 1e9 / out_px,
                            max_vs_ours_f32: max_diff,
                        });
                    }
                }
                if python.is_some() {
                    py_jobs.push(PyJob::write(
                        &scratch,
                        py_jobs.len(),
                        &frame.size,
                        view.name(),
                        img,
                        (&mx, &my),
                        (view.width(), view.height()),
                        &f32_out,
                        fill,
                        min_time,
                    )?);
                }
            }
        }
        report.lut_total_ms.push((frame.size.clone(), lut_total));
    }
    #[cfg(not(feature = "opencv"))]
    report
        .notes
        .push("built without the `opencv` feature: no OpenCV 4.6 (C++) timings".into());
    match &python {
        Some(py) if !py_jobs.is_empty() => match run_python(py, &scratch, &py_jobs) {
            Ok(recs) => report.opencv.extend(recs),
            Err(e) => report
                .notes
                .push(format!("Python OpenCV comparison failed: {e:#}")),
        },
        Some(_) => {}
        None => report.notes.push(
            "no Python with cv2 (run benches/setup-opencv-venv.sh or pass --python): no \
             current-OpenCV timings"
                .into(),
        ),
    }
    let _ = std::fs::remove_dir_all(&scratch);
    if let Some(path) = &args.plot {
        super::bench_plot::draw(&report.kernels, path)?;
    }
    if args.json {
        return super::print_json(&report);
    }
    super::print_out(&format_report(&report))
}

fn python_path(given: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = given {
        return Some(p.to_path_buf());
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/opencv-venv/bin/python");
    venv.exists().then_some(venv)
}

/// One remap for the Python script: raw files in the scratch directory, described in
/// `jobs.json`.
#[derive(Debug, Serialize)]
struct PyJob {
    id: usize,
    size: String,
    view: String,
    kind: PixelKind,
    in_w: usize,
    in_h: usize,
    channels: usize,
    out_w: usize,
    out_h: usize,
    fill: u8,
    input: String,
    mapx: String,
    mapy: String,
    ours_f32: String,
    min_time_s: f64,
}

impl PyJob {
    #[allow(clippy::too_many_arguments)]
    fn write(
        dir: &Path,
        id: usize,
        size: &str,
        view: &str,
        img: &Image,
        maps: (&[f32], &[f32]),
        out: (usize, usize),
        ours: &Image,
        fill: [u8; 3],
        min_time: f64,
    ) -> Result<PyJob> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let name = |s: &str| format!("{id}-{s}.raw");
        let write = |f: &str, bytes: &[u8]| -> Result<()> {
            std::fs::write(dir.join(f), bytes).with_context(|| format!("writing {f}"))
        };
        let f32_bytes = |m: &[f32]| m.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
        write(&name("in"), &img.data)?;
        write(&name("mx"), &f32_bytes(maps.0))?;
        write(&name("my"), &f32_bytes(maps.1))?;
        write(&name("ours"), &ours.data)?;
        Ok(PyJob {
            id,
            size: size.into(),
            view: view.into(),
            kind: img.kind,
            in_w: img.width,
            in_h: img.height,
            channels: img.kind.channels(),
            out_w: out.0,
            out_h: out.1,
            fill: fill[0],
            input: name("in"),
            mapx: name("mx"),
            mapy: name("my"),
            ours_f32: name("ours"),
            min_time_s: min_time,
        })
    }
}

fn run_python(py: &Path, dir: &Path, jobs: &[PyJob]) -> Result<Vec<CvRecord>> {
    // The script beside the sources this binary was built from, else in the working
    // directory's checkout.
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/opencv_remap.py");
    let script = if built.exists() {
        built
    } else {
        PathBuf::from("benches/opencv_remap.py")
    };
    std::fs::write(dir.join("jobs.json"), serde_json::to_vec(jobs)?)?;
    let out = std::process::Command::new(py)
        .arg(&script)
        .arg(dir)
        .output()
        .with_context(|| format!("running {} {}", py.display(), script.display()))?;
    if !out.status.success() {
        bail!(
            "{} exited with {}: {}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    serde_json::from_slice(&out.stdout).context("parsing the script's JSON")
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
            let ours_kernel = if c.kernel.starts_with("nearest") {
                "nearest".to_string()
            } else {
                Interp::FIXED.name()
            };
            let ours = r.kernels.iter().find(|k| {
                k.size == c.size && k.kind == c.kind && k.view == c.view && k.kernel == ours_kernel
            });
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

/// The targets in one table: our fixed-point bilinear against the fastest OpenCV bilinear
/// (any version, any map format) and our nearest against theirs; area's cost over
/// bilinear's and what it buys where the view downsamples.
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
    let find = |k: &KernelRecord, name: &str| {
        r.kernels
            .iter()
            .find(|x| x.size == k.size && x.kind == k.kind && x.view == k.view && x.kernel == name)
    };
    for k in r
        .kernels
        .iter()
        .filter(|k| k.kernel == Interp::FIXED.name())
    {
        let same = |c: &&CvRecord| c.size == k.size && c.kind == k.kind && c.view == k.view;
        let best = |prefix: &str| {
            r.opencv
                .iter()
                .filter(same)
                .filter(|c| c.kernel.starts_with(prefix))
                .map(|c| c.ns_per_px)
                .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.min(v))))
        };
        let cv_lin = best("bilinear");
        let cv_near = best("nearest");
        let nearest = find(k, "nearest");
        let area = find(k, "area");
        let f32k = find(k, "bilinear");
        let gain = area
            .and_then(|a| a.vs_reference_downsampled)
            .zip(k.vs_reference_downsampled)
            .and_then(|(a, b)| Some(a.psnr_db.unwrap_or(99.0) - b.psnr_db?));
        let f2 = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
        rows.push(vec![
            k.size.clone(),
            k.kind.to_string(),
            k.view.clone(),
            format!("{:.2}", k.ns_per_px),
            f2(cv_lin),
            f2(cv_lin.map(|c| k.ns_per_px / c)),
            f2(nearest.zip(cv_near).map(|(n, c)| n.ns_per_px / c)),
            f2(area.map(|a| a.ns_per_px / k.ns_per_px)),
            f2(area.zip(f32k).map(|(a, f)| a.ns_per_px / f.ns_per_px)),
            f2(area.zip(cv_lin).map(|(a, c)| a.ns_per_px / c)),
            gain.map_or("-".into(), |g| format!("{g:.1}")),
        ]);
    }
    format!(
        "\nSummary (ratio = our time / theirs, ≤ 1 is the target; area/… = area's time over \
         our fixed, our f32 and OpenCV's fastest bilinear; gain = area's PSNR over fixed bilinear's where the view downsamples ≥ 2×):\n{}",
        super::table(&rows)
    )
}
