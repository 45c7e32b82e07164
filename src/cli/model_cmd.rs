//! `fovea model curve | inverse | plot`.

use super::lens_args::LensArgs;
use super::{plot, print_json, print_out, table};
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use fovea::model::{LensSpec, RadialLens};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Sample a lens: θ, h, r, dr/dh, r/h at N angles evenly spaced from 0 to θmax.
    Curve(CurveArgs),
    /// Invert a lens: the incident angle of each image height.
    Inverse(InverseArgs),
    /// Draw one of the paper's figures (4, 8 or 12) as PNG.
    Plot(PlotArgs),
}

#[derive(Debug, Args)]
pub struct CurveArgs {
    #[command(flatten)]
    lens: LensArgs,
    /// Number of samples, 0 … θmax inclusive: 2 to 1000000.
    #[arg(long, default_value_t = 101)]
    samples: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct InverseArgs {
    #[command(flatten)]
    lens: LensArgs,
    /// Normalised image heights R1,R2,… (rmax = 1).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        num_args = 1,
        required = true
    )]
    r: Vec<f64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The paper's figure: 4 (AdWAF, LP, FE, PHC, WAF), 8 (AdWAF vs K lens) or 12 (Δr).
    #[arg(long)]
    figure: u32,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Curve(args) => curve(args),
        ModelCommand::Inverse(args) => inverse(args),
        ModelCommand::Plot(args) => {
            let figure = match args.figure {
                4 => plot::Figure::Fig4,
                8 => plot::Figure::Fig8,
                12 => plot::Figure::Fig12,
                n => bail!("--figure {n}: the paper's figures drawn here are 4, 8 and 12"),
            };
            plot::draw(figure, &args.out)?;
            eprintln!("wrote {}", args.out.display());
            Ok(())
        }
    }
}

#[derive(Debug, Serialize)]
struct CurvePoint {
    theta_deg: f64,
    /// `None` where the object height is undefined (θ ≥ 90°).
    h: Option<f64>,
    r: f64,
    dr_dh: Option<f64>,
    r_over_h: Option<f64>,
}

#[derive(Debug, Serialize)]
struct CurveOut {
    lens: &'static str,
    parameters: LensSpec,
    points: Vec<CurvePoint>,
}

/// Most samples `model curve` takes: a million rows is far beyond any plot, and bounds
/// the table it builds (about 100 bytes a row) to ~100 MB.
pub const MAX_CURVE_SAMPLES: usize = 1_000_000;

fn curve(args: CurveArgs) -> Result<()> {
    if !(2..=MAX_CURVE_SAMPLES).contains(&args.samples) {
        bail!(
            "--samples {}: must be between 2 (0 and θmax) and {MAX_CURVE_SAMPLES}",
            args.samples
        );
    }
    let (spec, lens) = args.lens.build()?;
    let theta_max = lens.theta_max();
    let n = args.samples;
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        // The last sample is θmax exactly, not a rounded product.
        let theta = if i + 1 == n {
            theta_max
        } else {
            theta_max * i as f64 / (n - 1) as f64
        };
        points.push(CurvePoint {
            theta_deg: theta.to_degrees(),
            h: lens.h(theta).ok(),
            r: lens.r(theta)?,
            dr_dh: lens.dr_dh(theta).ok(),
            r_over_h: lens.r_over_h(theta).ok(),
        });
    }
    if args.json {
        return print_json(&CurveOut {
            lens: lens.name(),
            parameters: spec,
            points,
        });
    }
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.9}"));
    let mut rows = vec![["theta_deg", "h", "r", "dr_dh", "r_over_h"]
        .map(String::from)
        .to_vec()];
    for p in &points {
        rows.push(vec![
            format!("{:.6}", p.theta_deg),
            opt(p.h),
            format!("{:.9}", p.r),
            opt(p.dr_dh),
            opt(p.r_over_h),
        ]);
    }
    print_out(&format!(
        "lens {}: {:?}\n{}",
        lens.name(),
        spec,
        table(&rows)
    ))
}

#[derive(Debug, Serialize)]
struct InversePoint {
    r: f64,
    theta_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

#[derive(Debug, Serialize)]
struct InverseOut {
    lens: &'static str,
    points: Vec<InversePoint>,
}

fn inverse(args: InverseArgs) -> Result<()> {
    let (spec, lens) = args.lens.build()?;
    let points: Vec<InversePoint> = args
        .r
        .iter()
        .map(|&r| match lens.theta(r) {
            Ok(theta) => InversePoint {
                r,
                theta_deg: Some(theta.to_degrees()),
                error: None,
            },
            Err(e) => InversePoint {
                r,
                theta_deg: None,
                error: Some(e.to_string()),
            },
        })
        .collect();
    if args.json {
        return print_json(&InverseOut {
            lens: lens.name(),
            points,
        });
    }
    let mut rows = vec![vec!["r".to_string(), "theta_deg".to_string()]];
    for p in &points {
        rows.push(vec![
            format!("{}", p.r),
            match (&p.theta_deg, &p.error) {
                (Some(t), _) => format!("{t:.12}"),
                (None, Some(e)) => format!("outside: {e}"),
                (None, None) => "-".to_string(),
            },
        ]);
    }
    print_out(&format!(
        "lens {}: {:?}\n{}",
        lens.name(),
        spec,
        table(&rows)
    ))
}
