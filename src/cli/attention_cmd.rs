//! `fovea experiment attention`: the attention stage on simulated scenes, AdWAF polar view
//! against a pinhole polar view of the same frames, and its cost beside the pipeline's
//! views (the library's [`fovea::attention::eval`] does the work).

use super::{print_json, print_out, table};
use anyhow::{Context, Result};
use clap::Args;
use fovea::attention::eval::{self, CameraMotion, CaseResult, CostResult, EvalConfig};
use serde::Serialize;

#[derive(Debug, Args)]
pub struct AttentionArgs {
    /// Frames per case.
    #[arg(long, default_value_t = 45)]
    frames: u64,
    /// Sensor size of the cases, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// Frames timed for the cost at 1280×960 (0: skip the cost).
    #[arg(long, default_value_t = 30)]
    cost_frames: usize,
    /// The stage's `reduce` setting (1–4; default: the library's default).
    #[arg(long)]
    reduce: Option<usize>,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct JsonOut<'a> {
    config: &'a EvalConfig,
    cases: &'a [CaseResult],
    cost: Option<&'a CostResult>,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 640x480"))?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|n| (64..=4096).contains(n))
            .with_context(|| format!("--size {s:?}: sides are whole numbers from 64 to 4096"))
    };
    Ok((parse(w)?, parse(h)?))
}

pub fn run(args: AttentionArgs) -> Result<()> {
    anyhow::ensure!(
        (2..=10_000).contains(&args.frames),
        "--frames {}: give 2 to 10000 frames per case",
        args.frames
    );
    let mut config = EvalConfig {
        size: parse_size(&args.size)?,
        frames: args.frames,
        ..EvalConfig::default()
    };
    if let Some(reduce) = args.reduce {
        config.attention.reduce = reduce;
    }
    let mut cases = Vec::new();
    for motion in CameraMotion::ALL {
        for object in [true, false] {
            cases.extend(eval::run_case(&config, motion, object)?);
        }
    }
    let cost = match args.cost_frames {
        0 => None,
        n => Some(eval::measure_cost(&config, n)?),
    };
    if args.json {
        return print_json(&JsonOut {
            config: &config,
            cases: &cases,
            cost: cost.as_ref(),
        });
    }
    let opt =
        |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    let mut rows = vec![[
        "camera",
        "object",
        "view",
        "detected",
        "rate",
        "first",
        "error°",
        "flow err°/true°",
        "φ-flow sign",
        "false/min",
        "roll err°",
        "scale est/true",
    ]
    .map(String::from)
    .to_vec()];
    for c in &cases {
        rows.push(vec![
            format!("{:?}", c.motion).to_lowercase(),
            if c.object { "yes" } else { "no" }.into(),
            c.lens.into(),
            if c.object {
                format!("{}/{}", c.detections, c.eligible)
            } else {
                "-".into()
            },
            opt(c.detection_rate, 2),
            c.first_detection.map_or("-".into(), |f| f.to_string()),
            opt(c.median_error_deg, 2),
            format!(
                "{}/{}",
                opt(c.median_flow_error_deg, 2),
                opt(c.median_true_flow_deg, 2)
            ),
            opt(c.flow_phi_sign_agreement, 2),
            format!("{:.0}", c.false_alarms_per_min),
            format!("{:.3}", c.rotation_error_deg),
            format!("{:.4}/{:.4}", c.scale.0, c.scale.1),
        ]);
    }
    let (w, h) = config.size;
    let mut text = format!(
        "attention stage (reduce {}), {w}×{h} WAF camera, {} frames per case at {} fps, read noise σ {}; \
         patch at θ {}°, φ {}° moving sideways {} units/frame at distance {}; forward {} \
         units/frame towards a plane at {}; roll {}°/frame; a detection is an attention point \
         within {}° of the patch\n",
        config.attention.reduce,
        config.frames,
        config.fps,
        config.noise_sigma,
        config.object_at_deg.0,
        config.object_at_deg.1,
        config.object_speed,
        config.object_distance,
        config.forward_per_frame,
        config.distance,
        config.roll_deg_per_frame,
        config.hit_deg,
    );
    text.push_str(&table(&rows));
    if let Some(c) = &cost {
        text.push_str(&format!(
            "cost at {}×{}: the default views {:.3} ms per frame (median of {} frames, one \
             core, decode excluded); the stage on the polar view (reduce {}) {:.3} ms = \
             {:.1} % of it (reduce {}: {:.3} ms = {:.1} %)\n",
            c.size.0,
            c.size.1,
            c.views_ms,
            c.frames,
            c.reduce,
            c.stage_ms,
            100.0 * c.ratio,
            c.other_reduce,
            c.stage_other_ms,
            100.0 * c.ratio_other
        ));
        text.push_str(&format!(
            "the stage (reduce {}) phase by phase: {}\n",
            c.reduce,
            c.profile.summary()
        ));
    }
    print_out(&text)
}
