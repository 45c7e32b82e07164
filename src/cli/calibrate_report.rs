//! The report PNGs of `fovea calibrate --report DIR` (plotters, the bundled font of
//! [`super::plot`]):
//!
//! - `residuals.png`: every used corner's reprojection error as a vector over the image,
//!   magnified so that the RMS spans 10 px;
//! - `coverage.png`: where corners were seen, with the field-angle rings θ0, θ1, θ2 of the
//!   default AdWAF view configuration and θmax, drawn through the fitted camera;
//! - `r_theta.png`: the fitted `r_px(θ)` against the fish-eye and pinhole curves of the
//!   same `rmax_px` and θmax, with its ±2σ band (left) and the band alone (right);
//! - `rms_per_view.png`: RMS per view, dropped views in grey.

use super::plot::{draw_legend, ensure_font, PALETTE};
use anyhow::{anyhow, Context, Result};
use fovea::calib::fit::{Fitted, ViewStatus};
use fovea::model::RadialLens;
use fovea::view::AdWafParams;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// The files [`write`] makes.
pub const FILES: [&str; 4] = [
    "residuals.png",
    "coverage.png",
    "r_theta.png",
    "rms_per_view.png",
];

/// Write every report PNG into `dir`.
pub fn write(fit: &Fitted, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    ensure_font();
    residuals(fit, &dir.join(FILES[0]))?;
    coverage(fit, &dir.join(FILES[1]))?;
    r_theta(fit, &dir.join(FILES[2]))?;
    rms_per_view(fit, &dir.join(FILES[3]))?;
    Ok(())
}

fn err(path: &Path) -> impl Fn(String) -> anyhow::Error + '_ {
    move |e| anyhow!("drawing {}: {e}", path.display())
}

/// The image area as a chart (y down, as the image).
fn image_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    fit: &Fitted,
    caption: &str,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    let (w, h) = fit.calibration.size();
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..f64::from(w), f64::from(h)..0.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("u, px")
        .y_desc("v, px")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

fn canvas_size(fit: &Fitted) -> (u32, u32) {
    let (w, h) = fit.calibration.size();
    let scale = 900.0 / f64::from(w.max(1));
    (960, (f64::from(h) * scale) as u32 + 80)
}

fn residuals(fit: &Fitted, path: &Path) -> Result<()> {
    let e = err(path);
    let root = BitMapBackend::new(path, canvas_size(fit)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let gain = if fit.rms_px > 0.0 {
        10.0 / fit.rms_px
    } else {
        1.0
    };
    let caption = format!(
        "reprojection errors × {:.0} (RMS {:.3} px)",
        gain, fit.rms_px
    );
    let mut chart = image_chart(&root, fit, &caption).map_err(&e)?;
    for (i, v) in fit
        .views
        .iter()
        .filter(|v| v.status == ViewStatus::Used)
        .enumerate()
    {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(v.residuals.iter().map(|(p, r)| {
                PathElement::new(
                    vec![(p.x, p.y), (p.x + r.x * gain, p.y + r.y * gain)],
                    color.stroke_width(1),
                )
            }))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

fn coverage(fit: &Fitted, path: &Path) -> Result<()> {
    let e = err(path);
    let root = BitMapBackend::new(path, canvas_size(fit)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut chart =
        image_chart(&root, fit, "corners seen, with the field-angle rings").map_err(&e)?;
    for (i, v) in fit.views.iter().enumerate() {
        let color = if v.status == ViewStatus::Used {
            PALETTE[i % PALETTE.len()]
        } else {
            RGBColor(180, 180, 180)
        };
        chart
            .draw_series(
                v.residuals
                    .iter()
                    .map(|(p, _)| Circle::new((p.x, p.y), 2, color.filled())),
            )
            .map_err(|x| e(x.to_string()))?;
    }
    let camera = fit.calibration.camera();
    let a = AdWafParams::default();
    let theta_max = fit.calibration.lens().theta_max().to_degrees();
    let rings = [
        ("θ0", a.theta0_deg),
        ("θ1", a.theta1_deg),
        ("θ2", a.theta2_deg),
        ("θmax", theta_max),
    ];
    for (k, (label, deg)) in rings.iter().enumerate() {
        if *deg > theta_max + 1e-9 {
            continue;
        }
        let t = deg.to_radians().min(camera.theta_max());
        let pts: Vec<(f64, f64)> = (0..=180)
            .filter_map(|j| {
                let phi = j as f64 / 180.0 * std::f64::consts::TAU;
                camera.project_angles(t, phi).ok().map(|p| (p.x, p.y))
            })
            .collect();
        let color = [BLACK, RGBColor(90, 90, 90), RGBColor(140, 140, 140), RED][k];
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?
            .label(format!("{label} = {deg:.1}°"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

fn r_theta(fit: &Fitted, path: &Path) -> Result<()> {
    let e = err(path);
    let root = BitMapBackend::new(path, (1120, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let areas = root.split_evenly((1, 2));
    let k = &fit.intrinsics;
    let tmax = fit.largest_angle;
    let rmax = k.rmax_px();
    let n = 200;
    let thetas: Vec<f64> = (0..=n).map(|i| tmax * i as f64 / n as f64).collect();
    let deg = |t: f64| t.to_degrees();
    let fitted: Vec<(f64, f64)> = thetas.iter().map(|&t| (deg(t), k.r_px(t))).collect();
    let band_hi: Vec<(f64, f64)> = thetas
        .iter()
        .map(|&t| (deg(t), k.r_px(t) + 2.0 * fit.r_px_std(t)))
        .collect();
    let band_lo: Vec<(f64, f64)> = thetas
        .iter()
        .map(|&t| (deg(t), k.r_px(t) - 2.0 * fit.r_px_std(t)))
        .collect();
    let fisheye: Vec<(f64, f64)> = thetas.iter().map(|&t| (deg(t), rmax * t / tmax)).collect();
    let pinhole: Vec<(f64, f64)> = thetas
        .iter()
        .map(|&t| (deg(t), rmax * t.tan() / tmax.tan()))
        .collect();
    {
        let mut chart = ChartBuilder::on(&areas[0])
            .caption(
                "r(θ) fitted, with the fish-eye and pinhole of the same θmax",
                ("sans-serif", 15),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..deg(tmax), 0.0..rmax * 1.1)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("θ, degrees")
            .y_desc("r_px")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let mut band = band_hi.clone();
        band.extend(band_lo.iter().rev());
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                PALETTE[0].mix(0.3).filled(),
            )))
            .map_err(|x| e(x.to_string()))?;
        for (label, pts, color) in [
            ("fitted WAF (±2σ band)", fitted, PALETTE[0]),
            ("fish-eye r ∝ θ", fisheye, PALETTE[1]),
            ("pinhole r ∝ tan θ", pinhole, PALETTE[2]),
        ] {
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(&e)?;
    }
    {
        let sig: Vec<(f64, f64)> = thetas
            .iter()
            .map(|&t| (deg(t), 2.0 * fit.r_px_std(t)))
            .collect();
        let top = sig.iter().map(|p| p.1).fold(0.0, f64::max).max(1e-6) * 1.1;
        let mut chart = ChartBuilder::on(&areas[1])
            .caption(
                "2σ of r_px(θ), from the parameter covariance",
                ("sans-serif", 15),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..deg(tmax), 0.0..top)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("θ, degrees")
            .y_desc("2σ, px")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series(LineSeries::new(sig, PALETTE[0].stroke_width(2)))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

fn rms_per_view(fit: &Fitted, path: &Path) -> Result<()> {
    let e = err(path);
    let root = BitMapBackend::new(path, (960, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let n = fit.views.len().max(1);
    let top = fit
        .views
        .iter()
        .filter_map(|v| v.rms_px)
        .fold(fit.rms_px, f64::max)
        .max(1e-6)
        * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "RMS per view (overall {:.3} px; grey: not used)",
                fit.rms_px
            ),
            ("sans-serif", 16),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..n as f64, 0.0..top)
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("view (input order)")
        .y_desc("RMS, px")
        .disable_x_mesh()
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(fit.views.iter().enumerate().filter_map(|(i, v)| {
            let r = v.rms_px?;
            let color = if v.status == ViewStatus::Used {
                PALETTE[1]
            } else {
                RGBColor(170, 170, 170)
            };
            Some(Rectangle::new(
                [(i as f64 + 0.15, 0.0), (i as f64 + 0.85, r)],
                color.filled(),
            ))
        }))
        .map_err(|x| e(x.to_string()))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, fit.rms_px), (n as f64, fit.rms_px)],
            BLACK.stroke_width(1),
        )))
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}
