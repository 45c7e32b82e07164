//! The paper's curve figures (4, 8, 12b) drawn from the models with plotters.

use super::lens_args::EXAMPLE_WAF;
use anyhow::{anyhow, Context, Result};
use fovea::model::paper::{self, delta_r, DELTA_R_SCALE};
use fovea::model::{AdWaf, FishEye, LpLens, Pinhole, RadialLens, WafLens};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::Once;

/// The figures `fovea model plot` draws.
#[derive(Debug, Clone, Copy)]
pub enum Figure {
    /// Fig. 4: r, dr/dh, r/h versus h for AdWAF, LP, FE, PHC and a WAF lens.
    Fig4,
    /// Fig. 8: the same for AdWAF and the K lens (with FE, PHC).
    Fig8,
    /// Fig. 12(b): Δr = r(h) − r(0.95 h) versus h for AdWAF, LP and K lens.
    Fig12,
}

static FONT: Once = Once::new();

/// Register the bundled font once; every plot needs it.
pub(crate) fn ensure_font() {
    // Bundled so that plots need no system fonts (DejaVu Sans, free licence).
    FONT.call_once(|| {
        let _ = register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/DejaVuSans.ttf"),
        );
    });
}

/// One curve of a panel.
pub(crate) struct Series {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

/// One chart of a figure.
pub(crate) struct Panel {
    pub title: String,
    pub x_label: String,
    pub x_range: (f64, f64),
    pub y_label: String,
    pub series: Vec<Series>,
}

pub(crate) const H_AXIS: &str = "object height h = tan θ / tan θmax";

pub(crate) const PALETTE: [RGBColor; 7] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 90, 200),
    RGBColor(40, 150, 60),
    RGBColor(120, 120, 120),
    RGBColor(0, 0, 0),
    RGBColor(200, 120, 0),
    RGBColor(140, 60, 170),
];

/// Sample `f(h)` for h in (0, 1]; points where f fails are left out.
fn sample(f: impl Fn(f64) -> Option<f64>) -> Vec<(f64, f64)> {
    let n = 400;
    (0..=n)
        .filter_map(|i| {
            let h = i as f64 / n as f64;
            f(h).filter(|v| v.is_finite()).map(|v| (h, v))
        })
        .collect()
}

fn theta_of_h(lens: &dyn RadialLens, h: f64) -> Option<f64> {
    let tm = lens.tan_theta_max().ok()?;
    Some((h * tm).atan().min(lens.theta_max()))
}

/// r, dr/dh and r/h panels for a set of lenses.
fn magnification_panels(lenses: &[(String, &dyn RadialLens, bool)]) -> Vec<Panel> {
    type Quantity = fn(&dyn RadialLens, f64) -> Option<f64>;
    let quantities: [(&str, &str, Quantity); 3] = [
        ("(a) image height", "r", |l, t| l.r(t).ok()),
        ("(b) radial magnification", "dr/dh", |l, t| l.dr_dh(t).ok()),
        ("(c) tangential magnification", "r/h", |l, t| {
            l.r_over_h(t).ok()
        }),
    ];
    quantities
        .iter()
        .map(|(title, y, q)| Panel {
            title: title.to_string(),
            x_label: H_AXIS.to_string(),
            x_range: (0.0, 1.0),
            y_label: y.to_string(),
            series: lens_series(lenses, |lens, h| {
                theta_of_h(lens, h).and_then(|t| q(lens, t))
            }),
        })
        .collect()
}

/// One series a lens, in palette order: `f(lens, h)` sampled over h ∈ [0, 1].
fn lens_series(
    lenses: &[(String, &dyn RadialLens, bool)],
    f: impl Fn(&dyn RadialLens, f64) -> Option<f64>,
) -> Vec<Series> {
    lenses
        .iter()
        .enumerate()
        .map(|(i, (label, lens, dashed))| Series {
            label: label.clone(),
            color: PALETTE[i % PALETTE.len()],
            dashed: *dashed,
            points: sample(|h| f(*lens, h)),
        })
        .collect()
}

/// "θ0 9.826°, θ1 19.107°, …" from the paper's constants.
fn boundaries([t0, t1, t2, tm]: [f64; 4]) -> String {
    format!("θ0 {t0}°, θ1 {t1}°, θ2 {t2}°, θmax {tm}°")
}

fn fig4() -> Result<(String, Vec<Panel>)> {
    let (adwaf, lp) = paper::fig4_models()?;
    let tm = paper::FIG4_DEG[3].to_radians();
    let c = paper::adwaf_vs_lp()?
        .ours
        .iter()
        .find(|f| f.name.starts_with("c for equal"))
        .map(|f| f.value)
        .ok_or_else(|| anyhow!("comparison lacks the equal-magnification c"))?;
    let scaled = adwaf.with_c([c; 4])?;
    let fe = FishEye::new(tm)?;
    let phc = Pinhole::new(tm)?;
    let waf = WafLens::new(EXAMPLE_WAF, tm)?;
    let lenses: Vec<(String, &dyn RadialLens, bool)> = vec![
        ("AdWAF (c = 1)".into(), &adwaf, false),
        (format!("AdWAF (c = {c:.3}, LP fovea)"), &scaled, true),
        ("LP lens".into(), &lp, false),
        ("FE lens".into(), &fe, true),
        ("PHC lens".into(), &phc, true),
        ("WAF lens (synthetic example)".into(), &waf, false),
    ];
    Ok((
        format!(
            "Fig. 4: AdWAF and other lenses ({})",
            boundaries(paper::FIG4_DEG)
        ),
        magnification_panels(&lenses),
    ))
}

fn fig8() -> Result<(String, Vec<Panel>)> {
    let (adwaf, klens) = paper::fig8_models()?;
    let tm = paper::FIG8_DEG[3].to_radians();
    let fe = FishEye::new(tm)?;
    let phc = Pinhole::new(tm)?;
    let lenses: Vec<(String, &dyn RadialLens, bool)> = vec![
        ("AdWAF".into(), &adwaf, false),
        (format!("K lens (fk1 = {:.4})", klens.fk1()), &klens, false),
        ("FE lens".into(), &fe, true),
        ("PHC lens".into(), &phc, true),
    ];
    Ok((
        format!("Fig. 8: AdWAF and K lens ({})", boundaries(paper::FIG8_DEG)),
        magnification_panels(&lenses),
    ))
}

fn fig12() -> Result<(String, Vec<Panel>)> {
    let [t0, _, t2, tm] = paper::FIG8_DEG;
    let (adwaf, klens) = paper::fig8_models()?;
    let lp = LpLens::new(t0.to_radians(), tm.to_radians())?;
    // The K lens "simulated by the AdWAF model": no para-fovea, the spherical-log part
    // running to 34.715°.
    let k_as_adwaf = AdWaf::from_degrees(t0, t0, t2, tm, [1.0; 4])?;
    let lenses: Vec<(String, &dyn RadialLens, bool)> = vec![
        ("AdWAF".into(), &adwaf, false),
        ("LP lens".into(), &lp, true),
        (
            format!("K lens (θ1 = {}°)", paper::FIG8_DEG[1]),
            &klens,
            false,
        ),
        // Identical to the slope-continuous K lens with θ1 = 34.715° (a test checks it).
        (
            format!("AdWAF as K lens (θ0 = θ1 = {t0}°, θ2 = {t2}°)"),
            &k_as_adwaf,
            false,
        ),
    ];
    let series = lens_series(&lenses, |lens, h| {
        (h > 0.0)
            .then(|| delta_r(lens, h, DELTA_R_SCALE).ok())
            .flatten()
    });
    Ok((
        format!(
            "Fig. 12(b): Δr = r(h) − r({DELTA_R_SCALE} h) ({})",
            boundaries(paper::FIG8_DEG)
        ),
        vec![Panel {
            title: "scale invariance: Δr constant ⇔ scale-invariant".into(),
            x_label: H_AXIS.to_string(),
            x_range: (0.0, 1.0),
            y_label: "Δr".into(),
            series,
        }],
    ))
}

/// Draw `figure` to `out` (PNG).
pub fn draw(figure: Figure, out: &Path) -> Result<()> {
    let (title, panels) = match figure {
        Figure::Fig4 => fig4()?,
        Figure::Fig8 => fig8()?,
        Figure::Fig12 => fig12()?,
    };
    draw_panels(&title, &panels, out)
}

/// Draw panels side by side under one title into a PNG, one legend on the first panel.
pub(crate) fn draw_panels(title: &str, panels: &[Panel], out: &Path) -> Result<()> {
    // plotters picks the encoder from the extension and reports anything else as a Debug
    // dump of its backend error: say it plainly before drawing.
    let png = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !png {
        anyhow::bail!(
            "{}: plots are written as PNG; give a file name ending in .png",
            out.display()
        );
    }
    ensure_font();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let width = if panels.len() == 1 {
        900
    } else {
        560 * panels.len() as u32
    };
    let height = 560u32;
    let plot_err = |e: String| anyhow!("drawing {}: {e}", out.display());
    {
        let root = BitMapBackend::new(out, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(e.to_string()))?;
        let root = root
            .titled(title, ("sans-serif", 20))
            .map_err(|e| plot_err(e.to_string()))?;
        let areas = root.split_evenly((1, panels.len()));
        for (i, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
            // One legend for the figure, on its first panel.
            draw_panel(panel, area, i == 0).map_err(plot_err)?;
        }
        root.present().map_err(|e| plot_err(e.to_string()))?;
    }
    Ok(())
}

fn draw_panel(
    panel: &Panel,
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    legend: bool,
) -> Result<(), String> {
    let y_max = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(0.0_f64, f64::max)
        * 1.05;
    let y_min = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(0.0_f64, f64::min)
        * 1.05;
    let y_max = if y_max > y_min { y_max } else { y_min + 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(panel.x_range.0..panel.x_range.1, y_min..y_max)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    for s in &panel.series {
        let color = s.color;
        let style = ShapeStyle {
            color: color.to_rgba(),
            filled: false,
            stroke_width: 2,
        };
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))
        };
        drawn
            .map_err(|e| e.to_string())?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if !legend {
        return Ok(());
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
}

/// The legend of every chart the command draws: a translucent white box with a black
/// border, 12 px labels, at `position`.
pub(super) fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}
