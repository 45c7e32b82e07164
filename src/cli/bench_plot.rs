//! `fovea bench accuracy --plot`: error against the reference versus time per output pixel.

use anyhow::{anyhow, Context, Result};
use fovea::bench::accuracy::KernelRecord;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

fn ensure_font() {
    // Bundled so that plots need no system fonts (same font and pattern as cli/plot.rs).
    FONT.call_once(|| {
        let _ = register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/DejaVuSans.ttf"),
        );
    });
}

const COLORS: [RGBColor; 5] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 90, 200),
    RGBColor(40, 150, 60),
    RGBColor(200, 120, 0),
    RGBColor(140, 60, 170),
];

/// One panel per pixel kind, for the largest frame size measured: x = ns per output
/// pixel (log), y = PSNR against the reference over the view's downsampled part (whole
/// view where it has none), one point per kernel × view.
pub fn draw(records: &[KernelRecord], out: &Path) -> Result<()> {
    ensure_font();
    let size = records
        .iter()
        .map(|r| r.size.clone())
        .max_by_key(|s| super::views_cmd::parse_size(s).map_or(0, |(w, h)| w * h))
        .context("nothing measured to plot")?;
    let kinds = [
        fovea::remap::PixelKind::Gray8,
        fovea::remap::PixelKind::Rgb8,
    ];
    let mut kernels: Vec<String> = records.iter().map(|r| r.kernel.clone()).collect();
    kernels.dedup();
    kernels.sort();
    kernels.dedup();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let err = |e: String| anyhow!("drawing {}: {e}", out.display());
    let root = BitMapBackend::new(out, (1200, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(
            &format!("What accuracy costs: error vs time, {size} input, one thread"),
            ("sans-serif", 20),
        )
        .map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((1, 2));
    for (kind, area) in kinds.iter().zip(areas.iter()) {
        let pts: Vec<(&KernelRecord, f64, f64)> = records
            .iter()
            .filter(|r| r.size == size && r.kind == *kind)
            .map(|r| {
                let s = r.vs_reference_downsampled.unwrap_or(r.vs_reference);
                (
                    r,
                    r.ns_per_px.max(1e-3),
                    s.psnr_db.unwrap_or(99.0).min(99.0),
                )
            })
            .collect();
        let x_max = pts.iter().map(|p| p.1).fold(1.0, f64::max) * 1.5;
        let x_min = pts.iter().map(|p| p.1).fold(x_max, f64::min) / 1.5;
        let y_max = pts.iter().map(|p| p.2).fold(10.0, f64::max) + 3.0;
        let y_min = pts.iter().map(|p| p.2).fold(y_max, f64::min) - 3.0;
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{kind}"), ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d((x_min..x_max).log_scale(), y_min..y_max)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("ns per output pixel (log)")
            .y_desc("PSNR vs f64 reference, downsampled part (dB)")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (ki, kname) in kernels.iter().enumerate() {
            let color = COLORS[ki % COLORS.len()];
            let series: Vec<(f64, f64, String)> = pts
                .iter()
                .filter(|p| &p.0.kernel == kname)
                .map(|p| (p.1, p.2, p.0.view.clone()))
                .collect();
            chart
                .draw_series(
                    series
                        .iter()
                        .map(|(x, y, _)| Circle::new((*x, *y), 5, color.filled())),
                )
                .map_err(|e| err(e.to_string()))?
                .label(kname.as_str())
                .legend(move |(x, y)| Circle::new((x + 8, y), 5, color.filled()));
            chart
                .draw_series(series.iter().map(|(x, y, v)| {
                    Text::new(
                        v.clone(),
                        (*x, *y),
                        ("sans-serif", 11).into_font().color(&color),
                    )
                }))
                .map_err(|e| err(e.to_string()))?;
        }
        super::plot::draw_legend(&mut chart, SeriesLabelPosition::LowerRight).map_err(&err)?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
