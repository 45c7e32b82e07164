//! The kernel accuracy / timing harness behind `fovea bench accuracy`: what each step up in
//! accuracy costs in time.
//!
//! For every view, every kernel and every input (an image and the calibration fitted to
//! its size): the time per frame (see [`super::time_median`]), ns per output pixel, and the
//! error against the `f64` supersampled reference (PSNR and maximum absolute error over the
//! whole view and over its downsampled part, where the footprint spans ≥ 2 input pixels),
//! plus each kernel's maximum difference from `f32` bilinear. The LUT's own precision (`f32`
//! and fixed-point coordinates against `f64`) and the LUT build times are reported per
//! view. OpenCV runs on the same maps, input and fill, one thread: Debian's 4.6 through the
//! `opencv` feature, and current OpenCV through `benches/opencv_remap.py`
//! (`opencv-python-headless`, the script is compiled in) when a Python with `cv2` is given
//! ([`find_python`]).

use super::time_median;
use crate::calib::Calibration;
use crate::error::Chain;
use crate::remap::reference::{compare, downsampled_mask, ErrorStats};
use crate::remap::{Image, InputLayout, Interp, LutPrecision, PixelKind, RemapError};
use crate::view::{View, ViewError, ViewSpec};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Why the harness could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A view, its LUT or a kernel plan could not be built.
    #[error(transparent)]
    View(#[from] ViewError),
    /// A remap failed (an image that does not fit its plan).
    #[error(transparent)]
    Remap(#[from] RemapError),
    /// Nothing to measure.
    #[error("nothing to measure: {0}")]
    Empty(&'static str),
    /// The Python interpreter named for the OpenCV comparison does not exist.
    #[error(
        "{path}: no such Python interpreter (from {origin}); run benches/setup-opencv-venv.sh \
         or give --python PATH to a Python with cv2, or --no-python"
    )]
    NoPython {
        /// The path given.
        path: PathBuf,
        /// Where it came from (`--python`, `FOVEA_OPENCV_PYTHON`).
        origin: &'static str,
    },
    /// Writing the scratch files for Python or running it failed.
    #[error("{what} {path}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file or program.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The Python comparison ran but failed.
    #[error("the Python OpenCV comparison failed: {0}")]
    Python(String),
    /// OpenCV (C++) failed.
    #[error("OpenCV: {0}")]
    OpenCv(String),
}

/// One input of the harness: an image (both pixel kinds are measured, converted) and the
/// calibration fitted to its size.
#[derive(Debug, Clone)]
pub struct Input {
    /// Label, `WIDTHxHEIGHT`.
    pub size: String,
    /// The camera's calibration at this size.
    pub calibration: Calibration,
    /// The images to remap (one per pixel kind measured).
    pub images: Vec<Image>,
}

impl Input {
    /// A frame from the camera: measured as Gray8 and as Rgb8.
    pub fn from_image(calibration: Calibration, image: &Image) -> Input {
        Input {
            size: format!("{}x{}", image.width, image.height),
            calibration,
            images: vec![
                image.to_kind(PixelKind::Gray8),
                image.to_kind(PixelKind::Rgb8),
            ],
        }
    }

    /// The procedural scene rendered through `calibration` (at its size), Gray8 and Rgb8.
    pub fn rendered(calibration: Calibration) -> Result<Input, BenchError> {
        let rgb = crate::view::scene::render(&calibration.camera(), PixelKind::Rgb8)?;
        Ok(Input {
            size: format!("{}x{}", rgb.width, rgb.height),
            images: vec![rgb.to_kind(PixelKind::Gray8), rgb],
            calibration,
        })
    }
}

/// How to run the harness.
#[derive(Debug, Clone)]
pub struct Options {
    /// The views to measure.
    pub views: Vec<ViewSpec>,
    /// Minimum time spent timing each measurement, seconds.
    pub min_time_s: f64,
    /// Value of pixels the map does not show.
    pub fill: [u8; 3],
    /// A Python with `cv2` for the current-OpenCV comparison ([`find_python`]).
    pub python: Option<PathBuf>,
}

/// The kernels measured, cheapest first.
pub const KERNELS: [Interp; 5] = [
    Interp::Nearest,
    Interp::BilinearF32,
    Interp::FIXED5,
    Interp::FIXED,
    Interp::Area,
];

/// One kernel on one view and input.
#[derive(Debug, Clone, Serialize)]
pub struct KernelRecord {
    /// Input size, `WIDTHxHEIGHT`.
    pub size: String,
    /// Pixel kind.
    pub kind: PixelKind,
    /// View name.
    pub view: String,
    /// Output size, `WIDTHxHEIGHT`.
    pub out_size: String,
    /// Kernel name ([`Interp::name`]).
    pub kernel: String,
    /// Time to build the plan, ms.
    pub plan_build_ms: f64,
    /// Time per frame, ms.
    pub median_ms: f64,
    /// Time per output pixel, ns.
    pub ns_per_px: f64,
    /// Error against the `f64` reference over the pixels the view shows.
    pub vs_reference: ErrorStats,
    /// Error over the part where the view downsamples ≥ 2×, if it has one.
    pub vs_reference_downsampled: Option<ErrorStats>,
    /// Largest difference from our `f32` bilinear, grey levels.
    pub max_vs_bilinear_f32: u8,
    /// Source reads per output pixel.
    pub taps_per_px: f64,
}

/// One view's LUT.
#[derive(Debug, Clone, Serialize)]
pub struct LutRecord {
    /// Input size.
    pub size: String,
    /// View name.
    pub view: String,
    /// Output size.
    pub out_size: String,
    /// Time to build the LUT, ms.
    pub lut_build_ms: f64,
    /// Coordinate error of `f32` and 10-bit fixed-point coordinates.
    pub precision_fixed10: LutPrecision,
    /// Coordinate error of 5-bit fixed-point coordinates (OpenCV's).
    pub precision_fixed5: LutPrecision,
    /// Fraction of the shown pixels where the view downsamples ≥ 2×.
    pub downsampled_fraction: f64,
}

/// OpenCV on the same maps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CvRecord {
    /// Input size.
    pub size: String,
    /// Pixel kind.
    pub kind: PixelKind,
    /// View name.
    pub view: String,
    /// OpenCV version and binding.
    pub opencv: String,
    /// Their kernel and map format.
    pub kernel: String,
    /// Time per frame, ms.
    pub median_ms: f64,
    /// Time per output pixel, ns.
    pub ns_per_px: f64,
    /// Largest difference from our `f32` bilinear (bilinear kernels only).
    pub max_vs_ours_f32: Option<u8>,
}

/// Everything one run measured.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Report {
    /// Per view and input size: its LUT.
    pub luts: Vec<LutRecord>,
    /// Per input size: all LUTs' build time, ms.
    pub lut_total_ms: Vec<(String, f64)>,
    /// Per kernel, view and input.
    pub kernels: Vec<KernelRecord>,
    /// OpenCV's timings.
    pub opencv: Vec<CvRecord>,
    /// What was left out and why.
    pub notes: Vec<String>,
}

/// One row of [`Report::summary`]: the targets for one view and input.
#[derive(Debug, Clone, Serialize)]
pub struct SummaryRow {
    /// Input size.
    pub size: String,
    /// Pixel kind.
    pub kind: PixelKind,
    /// View name.
    pub view: String,
    /// Our fixed-point bilinear, ns per output pixel.
    pub fixed_ns_per_px: f64,
    /// The fastest OpenCV bilinear (any version, any map format), ns per output pixel.
    pub best_cv_bilinear_ns_per_px: Option<f64>,
    /// Our fixed over their fastest bilinear (≤ 1 is the target).
    pub ratio: Option<f64>,
    /// Our nearest over their fastest nearest.
    pub nearest_ratio: Option<f64>,
    /// Area's time over our fixed bilinear's.
    pub area_over_fixed: Option<f64>,
    /// Area's time over our `f32` bilinear's.
    pub area_over_f32: Option<f64>,
    /// Area's time over OpenCV's fastest bilinear.
    pub area_over_best_cv: Option<f64>,
    /// Area's PSNR over fixed bilinear's where the view downsamples ≥ 2×, dB.
    pub psnr_down_gain_db: Option<f64>,
}

impl Report {
    /// The targets, one row per (input, kind, view) with a fixed-point measurement.
    pub fn summary(&self) -> Vec<SummaryRow> {
        let find = |k: &KernelRecord, name: &str| {
            self.kernels.iter().find(|x| {
                x.size == k.size && x.kind == k.kind && x.view == k.view && x.kernel == name
            })
        };
        let fixed = Interp::FIXED.name();
        self.kernels
            .iter()
            .filter(|k| k.kernel == fixed)
            .map(|k| {
                let best = |prefix: &str| {
                    self.opencv
                        .iter()
                        .filter(|c| c.size == k.size && c.kind == k.kind && c.view == k.view)
                        .filter(|c| c.kernel.starts_with(prefix))
                        .map(|c| c.ns_per_px)
                        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.min(v))))
                };
                let cv_lin = best("bilinear");
                let cv_near = best("nearest");
                let area = find(k, "area");
                let f32k = find(k, "bilinear");
                SummaryRow {
                    size: k.size.clone(),
                    kind: k.kind,
                    view: k.view.clone(),
                    fixed_ns_per_px: k.ns_per_px,
                    best_cv_bilinear_ns_per_px: cv_lin,
                    ratio: cv_lin.map(|c| k.ns_per_px / c),
                    nearest_ratio: find(k, "nearest")
                        .zip(cv_near)
                        .map(|(n, c)| n.ns_per_px / c),
                    area_over_fixed: area.map(|a| a.ns_per_px / k.ns_per_px),
                    area_over_f32: area.zip(f32k).map(|(a, f)| a.ns_per_px / f.ns_per_px),
                    area_over_best_cv: area.zip(cv_lin).map(|(a, c)| a.ns_per_px / c),
                    psnr_down_gain_db: area
                        .and_then(|a| a.vs_reference_downsampled)
                        .zip(k.vs_reference_downsampled)
                        .and_then(|(a, b)| Some(a.psnr_db.unwrap_or(99.0) - b.psnr_db?)),
                }
            })
            .collect()
    }

    /// Our kernel a record of OpenCV's is compared with: nearest with nearest, every
    /// bilinear with our fixed-point bilinear.
    pub fn ours_for(&self, c: &CvRecord) -> Option<&KernelRecord> {
        let ours = if c.kernel.starts_with("nearest") {
            Interp::Nearest.name()
        } else {
            Interp::FIXED.name()
        };
        self.kernels
            .iter()
            .find(|k| k.size == c.size && k.kind == c.kind && k.view == c.view && k.kernel == ours)
    }
}

/// Measure every kernel on every view of `options` and every input.
pub fn run(inputs: &[Input], options: &Options) -> Result<Report, BenchError> {
    if options.views.is_empty() {
        return Err(BenchError::Empty("no views selected"));
    }
    if inputs.is_empty() {
        return Err(BenchError::Empty("no input frames"));
    }
    let (min_time, fill) = (options.min_time_s, options.fill);
    let mut report = Report::default();
    let mut py = options
        .python
        .as_ref()
        .map(|p| super::python::Jobs::new(p.clone()));
    for input in inputs {
        let camera = input.calibration.camera();
        let mut lut_total = 0.0;
        for spec in &options.views {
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
                size: input.size.clone(),
                view: view.name().into(),
                out_size: out_size.clone(),
                lut_build_ms: lut_ms,
                precision_fixed10: lut.precision(10),
                precision_fixed5: lut.precision(5),
                downsampled_fraction: down.iter().filter(|&&d| d).count() as f64 / inside as f64,
            });
            for img in &input.images {
                let src = img.as_ref();
                let layout = InputLayout::of(&src);
                let (reference, valid) = view.reference(&src, &lut, fill)?;
                let down_valid: Vec<bool> =
                    down.iter().zip(&valid).map(|(a, b)| *a && *b).collect();
                let has_down = down_valid.iter().any(|&d| d);
                let first = report.kernels.len();
                let mut outputs: Vec<(Interp, Image)> = Vec::new();
                for interp in KERNELS {
                    let t = Instant::now();
                    let plan = view.remapper(&lut, interp, layout, fill)?;
                    let plan_ms = t.elapsed().as_secs_f64() * 1e3;
                    let mut out = Image::new(view.width(), view.height(), img.kind)?;
                    let secs = time_median(min_time, || plan.run(&src, &mut out.as_mut()))?;
                    let vs_reference = compare(&out, &reference, Some(&valid))
                        .ok_or(BenchError::Empty("reference of another size"))?;
                    let vs_down = if has_down {
                        compare(&out, &reference, Some(&down_valid))
                    } else {
                        None
                    };
                    report.kernels.push(KernelRecord {
                        size: input.size.clone(),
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
                    .ok_or(BenchError::Empty("no f32 bilinear output"))?;
                for (rec, (_, out)) in report.kernels[first..].iter_mut().zip(&outputs) {
                    rec.max_vs_bilinear_f32 =
                        compare(out, &f32_out, None).map_or(255, |s| s.max_abs);
                }
                if view.rf_grid().is_some() {
                    // A chip has no cv::remap counterpart: its RFs are not a point map.
                    continue;
                }
                let (mx, my) = lut.opencv_maps();
                let label = Label {
                    size: &input.size,
                    view: view.name(),
                    out_w: view.width(),
                    out_h: view.height(),
                };
                #[cfg(feature = "opencv")]
                report.opencv.extend(super::opencv::time_remap(
                    &label,
                    &src,
                    (&mx, &my),
                    fill,
                    &f32_out,
                    min_time,
                )?);
                if let Some(py) = py.as_mut() {
                    py.add(&label, img, (&mx, &my), &f32_out, fill, min_time)?;
                }
            }
        }
        report.lut_total_ms.push((input.size.clone(), lut_total));
    }
    #[cfg(not(feature = "opencv"))]
    report
        .notes
        .push("built without the `opencv` feature: no OpenCV 4.6 (C++) timings".into());
    match py {
        Some(py) => match py.run() {
            Ok(recs) => report.opencv.extend(recs),
            Err(e) => report.notes.push(Chain(&e).to_string()),
        },
        None => report.notes.push(
            "no Python with cv2 (run benches/setup-opencv-venv.sh, or give --python or \
             FOVEA_OPENCV_PYTHON): no current-OpenCV timings"
                .into(),
        ),
    }
    Ok(report)
}

/// What an OpenCV record is of.
pub(crate) struct Label<'a> {
    pub(crate) size: &'a str,
    pub(crate) view: &'a str,
    pub(crate) out_w: usize,
    pub(crate) out_h: usize,
}

/// Where the venv of `benches/setup-opencv-venv.sh` puts its Python, relative to the
/// checkout the command runs in.
pub const VENV_PYTHON: &str = "target/opencv-venv/bin/python";

/// The Python for the current-OpenCV comparison: `given` (a flag) if any, else
/// `FOVEA_OPENCV_PYTHON`, else [`VENV_PYTHON`] under the current directory if it exists,
/// else none (the report then says so). A Python that is named but missing is an error.
pub fn find_python(given: Option<&Path>) -> Result<Option<PathBuf>, BenchError> {
    let named = match (given, std::env::var_os("FOVEA_OPENCV_PYTHON")) {
        (Some(p), _) => Some((p.to_path_buf(), "--python")),
        (None, Some(p)) if !p.is_empty() => Some((PathBuf::from(p), "FOVEA_OPENCV_PYTHON")),
        _ => None,
    };
    if let Some((path, origin)) = named {
        if !path.exists() {
            return Err(BenchError::NoPython { path, origin });
        }
        return Ok(Some(path));
    }
    let venv = PathBuf::from(VENV_PYTHON);
    Ok(venv.exists().then_some(venv))
}
