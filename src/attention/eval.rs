//! The evaluation of the stage on simulated scenes with ground truth: the paper's claim
//! (6) measured — the AdWAF polar view against a pinhole polar view of the same frames,
//! the same detector, in the same run — and the stage's cost beside the pipeline's views.
//!
//! Every case renders one scene (a checkerboard plane filling the field, read noise, a
//! small textured patch moving sideways in the periphery, or none) with the camera still,
//! moving forward or rotating about its axis; every frame is remapped into both polar
//! grids, each grid has its own [`Attention`] stage with the same settings, and its
//! attention point is compared with the patch's true field angles
//! ([`crate::sim::Simulator::objects`]).
//!
//! Pure computation on scenes made here (no file is read); the command line prints it.

use super::{Attention, AttentionConfig, AttentionError, PolarGrid, StageProfile};
use crate::calib::{CalibError, Calibration};
use crate::model::camera::ray;
use crate::pipeline::{ViewSet, ViewSetError, ViewSetOptions};
use crate::remap::{Image, InputLayout, Interp, PixelKind, RemapError, Remapper};
use crate::sim::{Scene, SceneError, Simulator};
use crate::view::{View, ViewConfig, ViewError, ViewKind, ViewSpec};
use serde::Serialize;
use std::time::Instant;

/// How the camera moves in a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraMotion {
    /// Still.
    Still,
    /// Forward along the optical axis, [`EvalConfig::forward_per_frame`] per frame.
    Forward,
    /// Rotating about the optical axis, [`EvalConfig::roll_deg_per_frame`] per frame.
    Rotating,
}

impl CameraMotion {
    /// Every motion, in the report's order.
    pub const ALL: [CameraMotion; 3] = [
        CameraMotion::Still,
        CameraMotion::Forward,
        CameraMotion::Rotating,
    ];
}

/// The evaluation's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalConfig {
    /// Sensor size, pixels (the WAF lens of `calib/example-waf.ron` scaled to it).
    pub size: (u32, u32),
    /// Frames per case.
    pub frames: u64,
    /// Frame rate (for false alarms per minute).
    pub fps: f64,
    /// Read noise, grey levels.
    pub noise_sigma: f64,
    /// Samples per pixel side when rendering.
    pub supersample: usize,
    /// Distance of the target plane.
    pub distance: f64,
    /// Forward step per frame (scene units; the plane is at `distance`).
    pub forward_per_frame: f64,
    /// Camera roll per frame, degrees.
    pub roll_deg_per_frame: f64,
    /// The patch: first-frame field angles (θ, φ) in degrees, distance, side, its
    /// checkerboard's square, its speed sideways (perpendicular to its azimuth, scene units
    /// per frame).
    pub object_at_deg: (f64, f64),
    /// Distance of the patch.
    pub object_distance: f64,
    /// Side of the patch.
    pub object_size: f64,
    /// Square of the patch's checkerboard.
    pub object_square: f64,
    /// Speed of the patch across the line of sight, scene units per frame.
    pub object_speed: f64,
    /// An attention point this close to the patch's centre is a detection, degrees.
    pub hit_deg: f64,
    /// The stage's settings (both grids).
    pub attention: AttentionConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            size: (640, 480),
            frames: 45,
            fps: 30.0,
            noise_sigma: 2.0,
            supersample: 2,
            distance: 200.0,
            forward_per_frame: 2.0,
            roll_deg_per_frame: 2.0,
            object_at_deg: (35.0, 30.0),
            object_distance: 140.0,
            object_size: 16.0,
            object_square: 4.0,
            object_speed: 1.2,
            hit_deg: 8.0,
            attention: AttentionConfig::default(),
        }
    }
}

/// Why the evaluation cannot run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The generated scene is invalid (a setting out of range).
    #[error("the evaluation's scene")]
    Scene(#[source] SceneError),
    /// A view could not be built.
    #[error(transparent)]
    View(#[from] ViewError),
    /// A remap failed.
    #[error(transparent)]
    Remap(#[from] RemapError),
    /// The stage could not be built.
    #[error(transparent)]
    Attention(#[from] AttentionError),
    /// The cost measurement's calibration or views.
    #[error(transparent)]
    ViewSet(#[from] ViewSetError),
    /// The cost measurement's calibration.
    #[error(transparent)]
    Calibration(#[from] CalibError),
}

/// One case seen through one grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseResult {
    /// The camera's motion.
    pub motion: CameraMotion,
    /// Whether the scene has the moving patch.
    pub object: bool,
    /// `adwaf` (the Polar view) or `pinhole` (the pinhole polar grid).
    pub lens: &'static str,
    /// Frames compared (all but the first).
    pub frames: u64,
    /// Frames where the patch was in the periphery (θ > θ1) and in the field.
    pub eligible: u64,
    /// Of those, frames whose attention point was within `hit_deg` of it.
    pub detections: u64,
    /// detections / eligible (`None` without an object).
    pub detection_rate: Option<f64>,
    /// The first frame with a detection (frames after the first; `None`: never).
    pub first_detection: Option<u64>,
    /// Median angle between the attention point and the patch's centre over the
    /// detections, degrees.
    pub median_error_deg: Option<f64>,
    /// Over the detections: median |event flow − the patch's true residual motion| per
    /// frame (its motion minus what the camera's own roll and forward motion move it by),
    /// degrees on the sphere (θ and sin θ · φ).
    pub median_flow_error_deg: Option<f64>,
    /// The patch's median true residual motion per frame over the same frames, degrees.
    pub median_true_flow_deg: Option<f64>,
    /// Over the detections where the patch moved in φ: the fraction whose event flow in φ
    /// has the sign of the true motion.
    pub flow_phi_sign_agreement: Option<f64>,
    /// Events farther than `hit_deg` from the patch (all events without one).
    pub false_alarms: u64,
    /// False alarms per minute at the configured frame rate.
    pub false_alarms_per_min: f64,
    /// Mean |estimated − true| image rotation per frame, degrees.
    pub rotation_error_deg: f64,
    /// Mean estimated scale (Δ ln tan θ per frame) and its true mean.
    pub scale: (f64, f64),
    /// Mean time of the stage per frame, µs (this grid, this machine).
    pub stage_us: f64,
}

/// The scene of a case as RON text.
pub fn scene_text(config: &EvalConfig, motion: CameraMotion, object: bool) -> String {
    let (w, h) = config.size;
    // calib/example-waf.ron: rmax 470 px at 1280 wide.
    let rmax = 470.0 * f64::from(w) / 1280.0;
    let motion_text = match motion {
        CameraMotion::Still => "Static".to_string(),
        CameraMotion::Forward => format!(
            "Constant((translation: (0.0, 0.0, {:?})))",
            config.forward_per_frame
        ),
        CameraMotion::Rotating => format!(
            "Constant((rotation_deg: (0.0, 0.0, {:?})))",
            config.roll_deg_per_frame
        ),
    };
    let objects = if object {
        let (t, p) = config.object_at_deg;
        let phi = p.to_radians();
        let v = (
            -phi.sin() * config.object_speed,
            phi.cos() * config.object_speed,
        );
        format!(
            "[(at_deg: ({t:?}, {p:?}), distance: {:?}, size: {:?}, square: {:?}, velocity: ({:?}, {:?}, 0.0))]",
            config.object_distance, config.object_size, config.object_square, v.0, v.1
        )
    } else {
        "[]".into()
    };
    let squares = 80;
    let square = 2.0 * config.distance * 70f64.to_radians().tan() / f64::from(squares);
    format!(
        "Scene(\n    target: Checkerboard(rows: {squares}, cols: {squares}, square: {square:?}),\n    \
         geometry: Plane(distance: {:?}),\n    motion: {motion_text},\n    \
         lens: Model(lens: Waf(theta_max_deg: 60.0, a: (0.2646, -1.2751, 2.0)), rmax_px: {rmax:?}),\n    \
         sensor: (width: {w}, height: {h}, fps: {:?}),\n    effects: [ReadNoise(sigma: {:?})],\n    \
         supersample: {},\n    seed: 15,\n    objects: {objects},\n)\n",
        config.distance, config.fps, config.noise_sigma, config.supersample
    )
}

fn wrap_pi(a: f64) -> f64 {
    let a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}

fn angle_between(a: (f64, f64), b: (f64, f64)) -> f64 {
    ray(a.0, a.1).dot(ray(b.0, b.1)).clamp(-1.0, 1.0).acos()
}

struct Track {
    result: CaseResult,
    errors: Vec<f64>,
    flow_errors: Vec<f64>,
    true_flows: Vec<f64>,
    /// (agreeing, compared) signs of the φ flow.
    phi_signs: (u64, u64),
    rotation_err: f64,
    scale_sum: f64,
    time_s: f64,
}

/// Run one case through both grids: `[adwaf, pinhole]`.
pub fn run_case(
    config: &EvalConfig,
    motion: CameraMotion,
    object: bool,
) -> Result<[CaseResult; 2], EvalError> {
    let text = scene_text(config, motion, object);
    let scene =
        Scene::parse(&text, "attention-evaluation.ron".as_ref()).map_err(EvalError::Scene)?;
    let sim = Simulator::new(scene);
    let camera = sim.scene().camera().clone();
    let (w, h) = (
        sim.scene().scene().sensor.width as usize,
        sim.scene().scene().sensor.height as usize,
    );
    let layout = InputLayout::packed(w, h, PixelKind::Gray8);
    let spec = ViewSpec::new(ViewKind::Polar {
        rings: None,
        sectors: None,
    });
    let view = View::new(&spec, &camera)?;
    let lut = view.lut()?;
    let adwaf_plan = view.remapper(&lut, Interp::FIXED, layout, [0; 3])?;
    let adwaf_grid = PolarGrid::of_view(&view)?;
    let theta_max = camera.theta_max();
    let pinhole_grid = PolarGrid::pinhole(view.width(), view.height(), theta_max.min(1.5))?;
    let pinhole_lut = pinhole_grid.lut(&camera)?;
    let map = |x: f64, y: f64| {
        let (t, p) = pinhole_grid.ray(x, y)?;
        crate::view::Projector::position_of_ray(&camera, t, p)
    };
    let pinhole_plan = Remapper::new(&pinhole_lut, &map, Interp::FIXED, layout, [0; 3])?;
    let mut stages = [
        (
            Attention::new(adwaf_grid, &config.attention)?,
            adwaf_plan,
            "adwaf",
        ),
        (
            Attention::new(pinhole_grid.clone(), &config.attention)?,
            pinhole_plan,
            "pinhole",
        ),
    ];
    let mut out = Image::new(view.width(), view.height(), PixelKind::Gray8)?;
    let mut tracks: Vec<Track> = stages
        .iter()
        .map(|(_, _, lens)| Track {
            result: CaseResult {
                motion,
                object,
                lens,
                frames: 0,
                eligible: 0,
                detections: 0,
                detection_rate: None,
                first_detection: None,
                median_error_deg: None,
                median_flow_error_deg: None,
                median_true_flow_deg: None,
                flow_phi_sign_agreement: None,
                false_alarms: 0,
                false_alarms_per_min: 0.0,
                rotation_error_deg: 0.0,
                scale: (0.0, 0.0),
                stage_us: 0.0,
            },
            errors: Vec::new(),
            flow_errors: Vec::new(),
            true_flows: Vec::new(),
            phi_signs: (0, 0),
            rotation_err: 0.0,
            scale_sum: 0.0,
            time_s: 0.0,
        })
        .collect();
    let periphery = config.attention.periphery_deg.to_radians();
    let hit = config.hit_deg.to_radians();
    let true_dphi = match motion {
        CameraMotion::Rotating => -config.roll_deg_per_frame.to_radians(),
        _ => 0.0,
    };
    let mut true_scale_sum = 0.0;
    let mut before: Option<crate::sim::ObjectAngles> = None;
    for i in 0..config.frames {
        let frame = sim.render(i);
        let truth = frame.objects.first().copied().flatten();
        let last = std::mem::replace(&mut before, truth);
        let mut true_scale = 0.0;
        if i > 0 && motion == CameraMotion::Forward {
            let before = config.distance - (i - 1) as f64 * config.forward_per_frame;
            let after = before - config.forward_per_frame;
            true_scale = (before / after).ln();
            true_scale_sum += true_scale;
        }
        let src = crate::remap::ImageRef::packed(&frame.gray, w, h, PixelKind::Gray8)?;
        for ((stage, plan, _), track) in stages.iter_mut().zip(tracks.iter_mut()) {
            plan.run(&src, &mut out.as_mut())?;
            let t0 = Instant::now();
            let result = stage.process(&out.as_ref())?;
            track.time_s += t0.elapsed().as_secs_f64();
            if i == 0 {
                continue;
            }
            let r = &mut track.result;
            r.frames += 1;
            track.rotation_err += (result.ego.dphi - true_dphi).abs();
            track.scale_sum += result.ego.scale;
            let near =
                |e: (f64, f64)| truth.is_some_and(|o| angle_between(e, (o.theta, o.phi)) <= hit);
            r.false_alarms += result
                .events
                .iter()
                .filter(|e| !near((e.theta, e.phi)))
                .count() as u64;
            if let Some(o) = truth.filter(|o| o.theta > periphery) {
                r.eligible += 1;
                if let Some(a) = result.attention {
                    let err = angle_between((a.theta, a.phi), (o.theta, o.phi));
                    if err <= hit {
                        r.detections += 1;
                        r.first_detection.get_or_insert(i);
                        track.errors.push(err.to_degrees());
                        if let (Some(p), Some(e)) = (last, result.events.first()) {
                            // The event's flow is what is left after the ego-motion: the
                            // patch's motion minus what the camera's own roll (a uniform
                            // Δφ) and forward motion (a uniform shift of ln tan θ, i.e.
                            // dθ = s · sin θ cos θ) move it by.
                            let ego_dt = true_scale * o.theta.sin() * o.theta.cos();
                            let (dt, dp) = (
                                o.theta - p.theta - ego_dt,
                                wrap_pi(o.phi - p.phi - true_dphi),
                            );
                            let s = o.theta.sin();
                            let (et, ep) = (e.flow_theta - dt, e.flow_phi - dp);
                            track.flow_errors.push(et.hypot(s * ep).to_degrees());
                            track.true_flows.push(dt.hypot(s * dp).to_degrees());
                            if dp.abs() > 1e-4 {
                                track.phi_signs.1 += 1;
                                if e.flow_phi * dp > 0.0 {
                                    track.phi_signs.0 += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    let results = tracks.into_iter().map(|mut t| {
        let r = &mut t.result;
        let n = r.frames.max(1) as f64;
        r.detection_rate =
            (object && r.eligible > 0).then(|| r.detections as f64 / r.eligible as f64);
        t.errors.sort_by(f64::total_cmp);
        r.median_error_deg = t.errors.get(t.errors.len() / 2).copied();
        t.flow_errors.sort_by(f64::total_cmp);
        t.true_flows.sort_by(f64::total_cmp);
        r.median_flow_error_deg = t.flow_errors.get(t.flow_errors.len() / 2).copied();
        r.median_true_flow_deg = t.true_flows.get(t.true_flows.len() / 2).copied();
        r.flow_phi_sign_agreement =
            (t.phi_signs.1 > 0).then(|| t.phi_signs.0 as f64 / t.phi_signs.1 as f64);
        r.false_alarms_per_min = r.false_alarms as f64 / (n / config.fps / 60.0);
        r.rotation_error_deg = (t.rotation_err / n).to_degrees();
        r.scale = (t.scale_sum / n, true_scale_sum / n);
        r.stage_us = t.time_s / config.frames.max(1) as f64 * 1e6;
        t.result
    });
    let mut it = results;
    match (it.next(), it.next()) {
        (Some(a), Some(b)) => Ok([a, b]),
        _ => unreachable_pair(),
    }
}

fn unreachable_pair() -> Result<[CaseResult; 2], EvalError> {
    Err(EvalError::Attention(AttentionError::Setting {
        setting: "grids",
        value: 0.0,
        constraint: "two grids are evaluated",
    }))
}

/// The stage's cost beside the pipeline's views, measured in the same process.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CostResult {
    /// Input frame size.
    pub size: (u32, u32),
    /// Frames timed.
    pub frames: usize,
    /// Median time of every default view's kernel on one frame, run one after the other
    /// on one core (the pipeline's work per frame without the stage, decode excluded), ms.
    pub views_ms: f64,
    /// Median time of the stage on the polar view of the same frame, ms.
    pub stage_ms: f64,
    /// stage / views.
    pub ratio: f64,
    /// The stage's `reduce` setting.
    pub reduce: usize,
    /// The other one timed beside it (2 beside 1, else 1).
    pub other_reduce: usize,
    /// The same stage working with `other_reduce`, ms.
    pub stage_other_ms: f64,
    /// stage_other / views.
    pub ratio_other: f64,
    /// Where the stage's time went (the `reduce` one), over the frames timed and the one
    /// before them.
    pub profile: StageProfile,
}

/// The synthetic WAF camera of `calib/example-waf.ron`, 1280 × 960.
const EXAMPLE_CALIBRATION: &str = "Calibration(width: 1280, height: 960, cx: 640.0, cy: 480.0, \
     rmax_px: 470.0, theta_max_deg: 60.0, a: (0.2646, -1.2751, 2.0))";

/// Time the default view set and the stage on `frames` frames at 1280 × 960 of a rotating
/// camera with the patch (rendered with one sample per pixel), alternating the two.
pub fn measure_cost(config: &EvalConfig, frames: usize) -> Result<CostResult, EvalError> {
    let cfg = EvalConfig {
        size: (1280, 960),
        supersample: 1,
        ..config.clone()
    };
    let scene = Scene::parse(
        &scene_text(&cfg, CameraMotion::Rotating, true),
        "attention-cost.ron".as_ref(),
    )
    .map_err(EvalError::Scene)?;
    let sim = Simulator::new(scene);
    let calib = Calibration::from_ron(EXAMPLE_CALIBRATION, "example-waf".as_ref())?;
    let set = ViewSet::build(
        &calib,
        &ViewConfig::default(),
        1280,
        960,
        ViewSetOptions::default(),
    )?;
    let camera = calib.camera();
    let polar_spec = ViewSpec::new(ViewKind::Polar {
        rings: None,
        sectors: None,
    });
    let view = View::new(&polar_spec, &camera)?;
    let mut stage = Attention::new(PolarGrid::of_view(&view)?, &config.attention)?;
    let other_reduce = if config.attention.reduce == 1 { 2 } else { 1 };
    let reduced = AttentionConfig {
        reduce: other_reduce,
        ..config.attention.clone()
    };
    let mut stage_reduced = Attention::new(PolarGrid::of_view(&view)?, &reduced)?;
    let mut outputs: Vec<Image> = set
        .views()
        .iter()
        .map(|v| Image::new(v.size().0, v.size().1, PixelKind::Gray8))
        .collect::<Result<_, _>>()?;
    let polar = set
        .views()
        .iter()
        .position(|v| v.name() == "polar")
        .unwrap_or(0);
    // Two frames of the scene, alternated: the stage always sees motion.
    let rendered = [sim.render(0), sim.render(1)];
    let (mut views, mut stage_t, mut reduced_t) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..frames.max(2) + 1 {
        let frame = &rendered[i % 2];
        let src = crate::remap::ImageRef::packed(&frame.gray, 1280, 960, PixelKind::Gray8)?;
        let t0 = Instant::now();
        for (v, out) in set.views().iter().zip(outputs.iter_mut()) {
            v.plan().run(&src, &mut out.as_mut())?;
        }
        let t1 = Instant::now();
        stage.process(&outputs[polar].as_ref())?;
        let t2 = Instant::now();
        stage_reduced.process(&outputs[polar].as_ref())?;
        let t3 = Instant::now();
        if i > 0 {
            views.push((t1 - t0).as_secs_f64());
            stage_t.push((t2 - t1).as_secs_f64());
            reduced_t.push((t3 - t2).as_secs_f64());
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (vm, sm, rm) = (
        median(&mut views),
        median(&mut stage_t),
        median(&mut reduced_t),
    );
    Ok(CostResult {
        size: (1280, 960),
        frames: views.len(),
        views_ms: vm * 1e3,
        stage_ms: sm * 1e3,
        ratio: sm / vm,
        reduce: config.attention.reduce,
        other_reduce,
        stage_other_ms: rm * 1e3,
        ratio_other: rm / vm,
        profile: *stage.profile(),
    })
}
