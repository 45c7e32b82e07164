//! `fovea views` (a WAF frame to the AdWAF views) and `fovea lens-image` (Fig. 5: a
//! planar target seen through any lens).

use super::image_io::{load_png, save_png};
use super::lens_args::LensArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use fovea::calib::Calibration;
use fovea::model::RadialLens;
use fovea::remap::{Image, InputLayout, Interp};
use fovea::view::{parse_config, AdWafParams, PlanarTarget, View, ViewConfig, ViewKind, ViewSpec};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub(crate) fn parse_interp(s: &str) -> Result<Interp, String> {
    Interp::parse(s).ok_or_else(|| {
        format!("unknown interpolation '{s}': expected nearest, bilinear, fixed, fixedN (N = 1..10) or area")
    })
}

/// `fovea views`: remap a WAF frame into the AdWAF views.
#[derive(Debug, Args)]
pub struct ViewsArgs {
    /// Calibration file (RON), e.g. calib/example-waf.ron.
    #[arg(long)]
    pub calib: PathBuf,
    /// Input frame (PNG, grey or colour) from the calibrated camera. A frame of another
    /// size with the same aspect ratio uses the calibration scaled to it.
    #[arg(long)]
    pub input: PathBuf,
    /// Directory for the view PNGs (`NAME.png`).
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Views to produce, by name (default: every view of the configuration).
    #[arg(long, value_delimiter = ',')]
    pub views: Option<Vec<String>>,
    /// View configuration (RON `ViewConfig`); default: whole, fovea, parafovea, polar, rf
    /// on the paper's AdWAF image with R = 256.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Interpolation: nearest, bilinear (f32), fixed (10-bit fixed point), fixedN, area.
    #[arg(long, default_value = "fixed", value_parser = parse_interp)]
    pub interp: Interp,
    /// Grey level written where a view shows nothing.
    #[arg(long, default_value_t = 0)]
    pub fill: u8,
}

/// Load a view configuration file, errors naming the file and position.
pub(crate) fn load_config(path: Option<&Path>) -> Result<ViewConfig> {
    let Some(path) = path else {
        return Ok(ViewConfig::default());
    };
    let text = fovea::calib::ron_error::read_to_string_limited(
        path,
        fovea::calib::ron_error::MAX_RON_FILE_BYTES,
    )
    .with_context(|| format!("reading view configuration {}", path.display()))?;
    parse_config(&text).with_context(|| format!("in view configuration {}", path.display()))
}

/// The calibration for a frame of `width × height`: [`Calibration::for_frame`], the one
/// rule (the same size, or scaled to the same aspect ratio).
pub(crate) fn calibration_for(
    calib: &Calibration,
    width: usize,
    height: usize,
) -> Result<Calibration> {
    let size = |v: usize| u32::try_from(v).context("frame size beyond 2³² pixels");
    Ok(calib.for_frame(size(width)?, size(height)?)?)
}

pub fn run_views(args: ViewsArgs) -> Result<()> {
    let calib = Calibration::load(&args.calib)?;
    let frame = load_png(&args.input)?;
    let calib = calibration_for(&calib, frame.width, frame.height)?;
    let camera = calib.camera();
    let config = load_config(args.config.as_deref())?;
    let selected: Vec<&ViewSpec> = match &args.views {
        None => config.views.iter().collect(),
        Some(names) => {
            let mut out = Vec::new();
            for n in names {
                let Some(v) = config.views.iter().find(|v| v.name() == n) else {
                    let known: Vec<&str> = config.views.iter().map(|v| v.name()).collect();
                    bail!(
                        "no view named '{n}' (the configuration has: {})",
                        known.join(", ")
                    );
                };
                out.push(v);
            }
            out
        }
    };
    let src = frame.as_ref();
    let layout = InputLayout::of(&src);
    let fill = [args.fill; 3];
    let mut rows = vec![vec![
        "view".to_string(),
        "size".into(),
        "interp".into(),
        "lut_ms".into(),
        "plan_ms".into(),
        "remap_ms".into(),
        "file".into(),
    ]];
    for spec in selected {
        let view = View::new(spec, &camera)?;
        let t0 = Instant::now();
        let lut = view.lut()?;
        let t1 = Instant::now();
        let plan = view.remapper(&lut, args.interp, layout, fill)?;
        let t2 = Instant::now();
        let mut out = Image::new(view.width(), view.height(), frame.kind)?;
        plan.run(&src, &mut out.as_mut())?;
        let t3 = Instant::now();
        let path = args.out_dir.join(format!("{}.png", view.name()));
        save_png(&out, &path)?;
        if let Some(retina) = view.rf_retina_lut(128) {
            // The chip image drawn as a retina, for looking at.
            let retina = retina?;
            let chip = out.as_ref();
            let plan = fovea::remap::NearestPlan::new(&retina, InputLayout::of(&chip), fill)?;
            let mut img = Image::new(retina.out_width(), retina.out_height(), frame.kind)?;
            plan.run(&chip, &mut img.as_mut())?;
            save_png(
                &img,
                &args.out_dir.join(format!("{}-retina.png", view.name())),
            )?;
        }
        let ms = |a: Instant, b: Instant| format!("{:.2}", (b - a).as_secs_f64() * 1e3);
        rows.push(vec![
            view.name().to_string(),
            format!("{}x{}", view.width(), view.height()),
            args.interp.name(),
            ms(t0, t1),
            ms(t1, t2),
            ms(t2, t3),
            path.display().to_string(),
        ]);
    }
    super::print_out(&super::table(&rows))
}

/// `fovea lens-image`: a Cartesian target seen through a lens (paper Fig. 5).
#[derive(Debug, Args)]
pub struct LensImageArgs {
    /// Target image (PNG), taken as the planar image of the field of view: its centre is
    /// the optical axis and half its shorter side is tan θmax.
    #[arg(long)]
    pub target: PathBuf,
    #[command(flatten)]
    pub lens: LensArgs,
    /// Image height of θmax in the output, pixels: 1 to 2048 (the output is a 2·rmax
    /// square, at most the 4096 × 4096 a view may have).
    #[arg(long)]
    pub rmax: f64,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Interpolation: nearest, bilinear, fixed, fixedN, area.
    #[arg(long, default_value = "area", value_parser = parse_interp)]
    pub interp: Interp,
    /// Grey level outside the field of view.
    #[arg(long, default_value_t = 0)]
    pub fill: u8,
}

pub fn run_lens_image(args: LensImageArgs) -> Result<()> {
    let (spec, lens) = args.lens.build()?;
    const MAX_RMAX: f64 = 2048.0;
    if !(args.rmax.is_finite() && args.rmax >= 1.0 && args.rmax <= MAX_RMAX) {
        bail!(
            "--rmax {} must be between 1 and {MAX_RMAX} pixels (a view has at most {} pixels)",
            fovea::model::fmt_number(args.rmax),
            fovea::view::MAX_VIEW_PIXELS
        );
    }
    let target = load_png(&args.target)?;
    let theta_max = lens.theta_max();
    if theta_max >= std::f64::consts::FRAC_PI_2 {
        bail!(
            "a planar target covers less than 90° off axis; --theta-max must be < 90 (got {})",
            theta_max.to_degrees()
        );
    }
    let input = PlanarTarget {
        width: target.width,
        height: target.height,
        theta_max,
    };
    let view_spec = ViewSpec {
        name: Some(format!("{}", spec.kind())),
        adwaf: AdWafParams {
            rmax_px: args.rmax,
            ..AdWafParams::default()
        },
        kind: ViewKind::Whole { lens: Some(spec) },
    };
    let view = View::new(&view_spec, &input)?;
    let lut = view.lut()?;
    let src = target.as_ref();
    let plan = view.remapper(&lut, args.interp, InputLayout::of(&src), [args.fill; 3])?;
    let mut out = Image::new(view.width(), view.height(), target.kind)?;
    plan.run(&src, &mut out.as_mut())?;
    save_png(&out, &args.out)?;
    super::print_out(&format!(
        "{} lens image {}x{} ({} px inside the field) -> {}\n",
        view.name(),
        view.width(),
        view.height(),
        lut.inside_count(),
        args.out.display()
    ))
}

/// `fovea synth-frame`: render the procedural test scene through a calibrated camera (a
/// stand-in WAF frame for trying the views without a camera).
#[derive(Debug, Args)]
pub struct SynthFrameArgs {
    /// Calibration file (RON).
    #[arg(long)]
    pub calib: PathBuf,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame size WIDTHxHEIGHT (default: the calibration's sensor size).
    #[arg(long)]
    pub size: Option<String>,
    /// Grey instead of colour.
    #[arg(long)]
    pub gray: bool,
    /// Render the scene's planar (Cartesian) target of SIZE × SIZE pixels instead, as
    /// `lens-image --target` takes it (half its side is tan 60°).
    #[arg(long)]
    pub planar: Option<usize>,
}

pub(crate) fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s
        .split_once(['x', 'X', '×'])
        .with_context(|| format!("size '{s}' must be WIDTHxHEIGHT"))?;
    Ok((
        w.trim()
            .parse()
            .with_context(|| format!("width in '{s}'"))?,
        h.trim()
            .parse()
            .with_context(|| format!("height in '{s}'"))?,
    ))
}

pub fn run_synth_frame(args: SynthFrameArgs) -> Result<()> {
    let calib = Calibration::load(&args.calib)?;
    let calib = match &args.size {
        Some(s) => {
            let (w, h) = parse_size(s)?;
            calibration_for(&calib, w, h)?
        }
        None => calib,
    };
    let kind = if args.gray {
        fovea::remap::PixelKind::Gray8
    } else {
        fovea::remap::PixelKind::Rgb8
    };
    let img = match args.planar {
        Some(n) => fovea::view::scene::render(
            &PlanarTarget {
                width: n,
                height: n,
                theta_max: 60f64.to_radians(),
            },
            kind,
        )?,
        None => fovea::view::scene::render(&calib.camera(), kind)?,
    };
    save_png(&img, &args.out)
}
