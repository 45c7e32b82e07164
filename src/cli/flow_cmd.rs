//! `fovea experiment flow`: the paper's optical-flow study (Figs. 15–18).

use super::plot::{draw_panels, ensure_font, Panel, Series, PALETTE};
use super::{print_json, print_out, table};
use anyhow::{anyhow, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use fovea::model::Camera;
use fovea::sim::flow::{self, FlowConfig, FlowMotion, FlowReport, FlowVector};
use fovea::sim::render::{polar_position, render_plane, render_plane_polar, Checkerboard};
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// Optical flow of the AdWAF model and the pinhole under the paper's camera motions.
    Flow(FlowArgs),
    /// Peripheral motion detection and the attention point on simulated scenes, AdWAF
    /// against pinhole, and the stage's cost.
    Attention(super::attention_cmd::AttentionArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum MotionArg {
    Lateral,
    Forward,
    Rotation,
}

#[derive(Debug, Args)]
pub struct FlowArgs {
    /// The camera motion: lateral (Tx = L/20), forward (Ty = L/10), rotation (10° about the axis).
    #[arg(long, value_enum)]
    motion: MotionArg,
    /// Radius R of the virtual cylindrical screen: adds Δr versus θ for Ty/R = 0.1 and 0.2.
    #[arg(long, allow_hyphen_values = true)]
    vcs: Option<f64>,
    /// Write the flow images, polar images and profile plots (PNG) here.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct JsonOut<'a> {
    motion: FlowMotion,
    distance: f64,
    camera_motion: fovea::sim::Motion,
    points: usize,
    claims: &'a [flow::FlowClaim],
    vcs: &'a [flow::VcsCurve],
}

pub fn run(cmd: ExperimentCommand) -> Result<()> {
    let args = match cmd {
        ExperimentCommand::Flow(args) => args,
        ExperimentCommand::Attention(args) => return super::attention_cmd::run(args),
    };
    let motion = match args.motion {
        MotionArg::Lateral => FlowMotion::Lateral,
        MotionArg::Forward => FlowMotion::Forward,
        MotionArg::Rotation => FlowMotion::Rotation,
    };
    let config = FlowConfig::default();
    // The library checks the radius (finite, within 1e-6 … 1e6 × L) and says why.
    let report = flow::run(motion, &config, args.vcs).map_err(|e| match e {
        flow::FlowError::Setting {
            setting: "vcs_radius",
            ..
        } => anyhow!("--vcs: {e}"),
        e => e.into(),
    })?;
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write_pictures(&report, dir)?;
    }
    if args.json {
        return print_json(&JsonOut {
            motion,
            distance: report.distance,
            camera_motion: report.camera_motion,
            points: report.adwaf.len(),
            claims: &report.claims,
            vcs: &report.vcs,
        });
    }
    let mut rows = vec![vec!["holds".to_string(), "value".into(), "claim".into()]];
    for c in &report.claims {
        rows.push(vec![
            if c.holds { "yes" } else { "NO" }.into(),
            format!("{:.6e}", c.value),
            c.claim.clone(),
        ]);
    }
    let mut text = format!(
        "optical flow, {:?} motion: target plane at L = {:.4} (rmax {} px, θmax {}°), {} object points seen by both lenses\n",
        motion,
        report.distance,
        config.rmax_px,
        config.boundaries_deg[3],
        report.adwaf.len()
    );
    text.push_str(&table(&rows));
    for c in &report.claims {
        text.push_str(&format!("  - {}: {}\n", c.claim, c.measure));
    }
    print_out(&text)
}

fn err(path: &Path) -> impl Fn(String) -> anyhow::Error + '_ {
    move |e| anyhow!("drawing {}: {e}", path.display())
}

/// Sparse subset of the vectors for drawing.
fn drawn(vectors: &[FlowVector], config: &FlowConfig) -> Vec<FlowVector> {
    vectors
        .iter()
        .enumerate()
        .filter(|(i, _)| {
            let (t, p) = (i / config.n_phi, i % config.n_phi);
            t % 8 == 7 && p % 2 == 0
        })
        .map(|(_, v)| *v)
        .collect()
}

fn gray_to_rgb(gray: &[u8]) -> Vec<u8> {
    gray.iter().flat_map(|&g| [g, g, g]).collect()
}

/// Copy an RGB `w × h` image into a wider canvas at column offset `x0`.
fn blit(canvas: &mut [u8], canvas_w: usize, img: &[u8], (w, h): (usize, usize), x0: usize) {
    for y in 0..h {
        let dst = 3 * (y * canvas_w + x0);
        canvas[dst..dst + 3 * w].copy_from_slice(&img[3 * y * w..3 * (y + 1) * w]);
    }
}

type Segment = ((i32, i32), (i32, i32));

/// Draw flow arrows (line plus a dot at the start) and labels on an RGB canvas and save it.
fn save_with_vectors(
    canvas: &mut [u8],
    (w, h): (usize, usize),
    segments: &[Segment],
    labels: &[(String, i32)],
    path: &Path,
) -> Result<()> {
    let e = err(path);
    {
        let root = BitMapBackend::with_buffer(canvas, (w as u32, h as u32)).into_drawing_area();
        let color = RGBColor(255, 60, 40);
        for &(a, b) in segments {
            root.draw(&PathElement::new(vec![a, b], color.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?;
            root.draw(&Circle::new(a, 2, color.filled()))
                .map_err(|x| e(x.to_string()))?;
        }
        for (text, x) in labels {
            root.draw(&Text::new(
                text.clone(),
                (*x + 8, 6),
                ("sans-serif", 18).into_font().color(&YELLOW),
            ))
            .map_err(|x| e(x.to_string()))?;
        }
        root.present().map_err(|x| e(x.to_string()))?;
    }
    image::save_buffer(
        path,
        canvas,
        w as u32,
        h as u32,
        image::ExtendedColorType::Rgb8,
    )
    .with_context(|| format!("writing {}", path.display()))
}

fn write_pictures(report: &FlowReport, dir: &Path) -> Result<()> {
    ensure_font();
    let config = &report.config;
    let (adwaf_cam, phc_cam) = flow::cameras(config)?;
    let size = (2.0 * config.rmax_px).round() as usize;
    let target = Checkerboard {
        square: report.distance * config.boundaries_deg[3].to_radians().tan() / 12.0,
    };
    let lenses: [(&Camera, &[FlowVector], &str); 2] = [
        (&adwaf_cam, &report.adwaf, "AdWAF"),
        (&phc_cam, &report.phc, "PHC"),
    ];

    // Images of the target before the motion, with the flow drawn over them (Figs. 15–18 a, b).
    let canvas_w = 2 * size;
    let mut canvas = vec![255u8; 3 * canvas_w * size];
    let mut segments = Vec::new();
    let mut labels = Vec::new();
    for (k, (cam, vectors, name)) in lenses.iter().enumerate() {
        let img = gray_to_rgb(&render_plane(
            cam,
            &target,
            report.distance,
            (size, size),
            3,
            0,
        ));
        blit(&mut canvas, canvas_w, &img, (size, size), k * size);
        let dx = (k * size) as i32;
        for v in drawn(vectors, config) {
            let p = |q: glam::DVec2| (dx + q.x.round() as i32, q.y.round() as i32);
            segments.push((p(v.before.pixel), p(v.after.pixel)));
        }
        labels.push((name.to_string(), dx));
    }
    save_with_vectors(
        &mut canvas,
        (canvas_w, size),
        &segments,
        &labels,
        &dir.join("flow_images.png"),
    )?;

    // Polar images (row = r, column = φ) with the flow (c, d).
    let (cols, rows) = (size, size / 2);
    let mut canvas = vec![255u8; 3 * canvas_w * rows];
    segments.clear();
    labels.clear();
    for (k, (cam, vectors, name)) in lenses.iter().enumerate() {
        let img = gray_to_rgb(&render_plane_polar(
            cam,
            &target,
            report.distance,
            (cols, rows),
            3,
            0,
        ));
        blit(&mut canvas, canvas_w, &img, (cols, rows), k * cols);
        let dx = (k * cols) as i32;
        for v in drawn(vectors, config) {
            let a = polar_position(cam, v.before.r_px, v.before.phi, (cols, rows));
            let b = polar_position(cam, v.after.r_px, v.after.phi, (cols, rows));
            // A vector across the ±180° seam would be drawn the long way round: skip it.
            if (a.x - b.x).abs() < cols as f64 / 2.0 {
                let p = |q: glam::DVec2| (dx + q.x.round() as i32, q.y.round() as i32);
                segments.push((p(a), p(b)));
            }
        }
        labels.push((format!("{name} polar (row r, column φ)"), dx));
    }
    save_with_vectors(
        &mut canvas,
        (canvas_w, rows),
        &segments,
        &labels,
        &dir.join("flow_polar.png"),
    )?;

    // Δr and Δφ along the field.
    let tm = config.boundaries_deg[3];
    let profile = |f: fn(&FlowVector) -> f64| -> Vec<Series> {
        lenses
            .iter()
            .enumerate()
            .map(|(i, (_, vectors, name))| Series {
                label: name.to_string(),
                color: PALETTE[i],
                dashed: i == 1,
                points: vectors
                    .iter()
                    .filter(|v| v.phi_deg.abs() < 6.0)
                    .map(|v| (v.theta_deg, f(v)))
                    .collect(),
            })
            .collect()
    };
    let panels = vec![
        Panel {
            title: "radial flow Δr (φ = 5°)".into(),
            x_label: "incident angle θ before the motion (°)".into(),
            x_range: (0.0, tm),
            y_label: "Δr (px)".into(),
            series: profile(|v| v.dr_px),
        },
        Panel {
            title: "tangential flow Δφ (φ = 5°)".into(),
            x_label: "incident angle θ before the motion (°)".into(),
            x_range: (0.0, tm),
            y_label: "Δφ (°)".into(),
            series: profile(|v| v.dphi_deg),
        },
    ];
    draw_panels(
        &format!(
            "{:?} motion: optical flow along the field, AdWAF vs PHC",
            report.motion
        ),
        &panels,
        &dir.join("flow_profile.png"),
    )?;

    if !report.vcs.is_empty() {
        let series = report
            .vcs
            .iter()
            .enumerate()
            .map(|(i, c)| Series {
                label: format!("{} Ty/R = {}", c.lens, c.ty_over_r),
                color: PALETTE[i % PALETTE.len()],
                dashed: c.lens == "phc",
                points: c.points.clone(),
            })
            .collect();
        draw_panels(
            "Fig. 17: Δr / rmax on the virtual cylindrical screen, forward motion",
            &[Panel {
                title: "points on a cylinder of radius R around the axis".into(),
                x_label: "incident angle θ before the motion (°)".into(),
                x_range: (0.0, tm),
                y_label: "Δr / rmax".into(),
                series,
            }],
            &dir.join("flow_vcs.png"),
        )?;
    }
    Ok(())
}
