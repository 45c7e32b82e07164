//! Rendering a scene's frames: exact geometry, then only the effects the scene lists.
//!
//! Every sensor pixel is traced through the lens inverse to a ray (at `k × k` stratified
//! points of the pixel, by the crate's one renderer,
//! [`crate::view::scene::render_footprints`]), the ray is moved into the first frame's
//! coordinates by the camera pose of eq. 29 and intersected with the target surface, and
//! the target is averaged over those points: the pixel's footprint, so a fine checkerboard
//! in the compressed periphery is integrated, not aliased. The camera is the scene's
//! [`crate::model::Camera`], non-square pixels included. The effects are a list of stages built from the scene's
//! `effects` and nothing else, in physical order: an effect the scene does not list is not
//! in the list, so it cannot run.

use super::scene::{Effect, LoadedScene};
use crate::model::Pose;
use crate::view::scene::{render_footprints, Footprint};
use glam::{DVec2, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};

/// One processing stage after the geometry.
#[derive(Debug, Clone, PartialEq)]
pub enum Stage {
    /// Gaussian blur, σ in pixels.
    Defocus(f64),
    /// cos^power(θ) falloff, precomputed per pixel.
    Vignetting(Vec<f32>),
    /// Multiply by the gain.
    Exposure(f64),
    /// Poisson noise with this many electrons at white.
    ShotNoise(f64),
    /// Gaussian noise, σ in grey levels.
    ReadNoise(f64),
}

impl Stage {
    /// The effect's name in the scene file.
    pub fn name(&self) -> &'static str {
        match self {
            Stage::Defocus(_) => "Defocus",
            Stage::Vignetting(_) => "Vignetting",
            Stage::Exposure(_) => "Exposure",
            Stage::ShotNoise(_) => "ShotNoise",
            Stage::ReadNoise(_) => "ReadNoise",
        }
    }
}

/// A rendered frame and its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFrame {
    /// Frame number, from 0.
    pub index: u64,
    /// Capture time, ns from the first frame (index / fps).
    pub timestamp_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Gray8 pixels, row-major.
    pub gray: Vec<u8>,
    /// The JPEG the sensor delivers when the scene lists `Mjpeg`.
    pub jpeg: Option<Vec<u8>>,
    /// Checkerboard inner corners in this frame (pixels; `None` where not seen), row by row.
    pub corners: Vec<Option<DVec2>>,
    /// The scene's moving objects in this frame, in the scene's order: field angles of
    /// each patch's centre (see [`Simulator::objects`]).
    pub objects: Vec<Option<ObjectAngles>>,
}

/// Where a moving object's centre is seen: its field angles in the frame's camera
/// coordinates, radians (φ from +x towards +y, in (−π, π]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectAngles {
    /// Incident angle θ.
    pub theta: f64,
    /// Azimuth φ.
    pub phi: f64,
}

/// Renders a scene's frames.
#[derive(Debug, Clone)]
pub struct Simulator {
    scene: LoadedScene,
    motion_blur: Option<(f64, u32)>,
    stages: Vec<Stage>,
    jpeg_quality: Option<u8>,
    drop_every: Option<u32>,
}

impl Simulator {
    /// Build the stages the scene lists (and only those).
    pub fn new(scene: LoadedScene) -> Self {
        let mut motion_blur = None;
        let mut jpeg_quality = None;
        let mut drop_every = None;
        // Physical order, whatever order the file lists them in.
        let mut listed: Vec<&Effect> = scene.scene().effects.iter().collect();
        let rank = |e: &Effect| match e {
            Effect::MotionBlur { .. } => 0,
            Effect::Defocus { .. } => 1,
            Effect::Vignetting { .. } => 2,
            Effect::Exposure { .. } => 3,
            Effect::ShotNoise { .. } => 4,
            Effect::ReadNoise { .. } => 5,
            Effect::Mjpeg { .. } => 6,
            Effect::DropFrames { .. } => 7,
        };
        listed.sort_by_key(|e| rank(e));
        let mut stages = Vec::new();
        for e in listed {
            match *e {
                Effect::MotionBlur { exposure, samples } => motion_blur = Some((exposure, samples)),
                Effect::Defocus { sigma_px } => stages.push(Stage::Defocus(sigma_px)),
                Effect::Vignetting { power } => {
                    stages.push(Stage::Vignetting(vignetting_map(&scene, power)))
                }
                Effect::Exposure { gain } => stages.push(Stage::Exposure(gain)),
                Effect::ShotNoise { full_well } => stages.push(Stage::ShotNoise(full_well)),
                Effect::ReadNoise { sigma } => stages.push(Stage::ReadNoise(sigma)),
                Effect::Mjpeg { quality } => jpeg_quality = Some(quality),
                Effect::DropFrames { every } => drop_every = Some(every),
            }
        }
        Simulator {
            scene,
            motion_blur,
            stages,
            jpeg_quality,
            drop_every,
        }
    }

    /// The scene's frame number of the `n`-th delivered frame: with `DropFrames(every)`,
    /// one frame number is skipped after every `every` delivered.
    pub fn delivered(&self, n: u64) -> u64 {
        match self.drop_every {
            Some(every) => n + n / u64::from(every.max(1)),
            None => n,
        }
    }

    /// The scene.
    pub fn scene(&self) -> &LoadedScene {
        &self.scene
    }

    /// Names of the effects that run for every frame, in the order they run.
    pub fn effects(&self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.motion_blur.is_some() {
            names.push("MotionBlur");
        }
        names.extend(self.stages.iter().map(Stage::name));
        if self.jpeg_quality.is_some() {
            names.push("Mjpeg");
        }
        if self.drop_every.is_some() {
            names.push("DropFrames");
        }
        names
    }

    /// Render frame `index`.
    pub fn render(&self, index: u64) -> SimFrame {
        let s = self.scene.scene();
        let (w, h) = (s.sensor.width as usize, s.sensor.height as usize);
        let pose = self.scene.pose(index);
        let mut img = match self.motion_blur {
            None => self.geometry(&pose, index as f64),
            Some((exposure, samples)) => {
                let step = self.scene.step(index);
                let mut acc = vec![0.0f32; w * h];
                for j in 0..samples {
                    let f = exposure * (j as f64 + 0.5) / samples as f64;
                    let instant = self.geometry(&step.fraction(f).compose(&pose), index as f64 + f);
                    acc.iter_mut().zip(&instant).for_each(|(a, v)| *a += v);
                }
                acc.iter_mut().for_each(|a| *a /= samples as f32);
                acc
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        for stage in &self.stages {
            match stage {
                Stage::Defocus(sigma) => gaussian_blur(&mut img, w, h, *sigma),
                Stage::Vignetting(map) => img.iter_mut().zip(map).for_each(|(v, m)| *v *= m),
                Stage::Exposure(gain) => img
                    .iter_mut()
                    .for_each(|v| *v = (*v * *gain as f32).min(1.0)),
                Stage::ShotNoise(full_well) => {
                    for v in img.iter_mut() {
                        let electrons = (*v as f64 * full_well).max(0.0);
                        if electrons > 0.0 {
                            if let Ok(p) = Poisson::new(electrons) {
                                *v = (p.sample(&mut rng) / full_well) as f32;
                            }
                        }
                    }
                }
                Stage::ReadNoise(sigma) => {
                    if let Ok(n) = Normal::new(0.0, sigma / 255.0) {
                        img.iter_mut().for_each(|v| *v += n.sample(&mut rng) as f32);
                    }
                }
            }
        }
        let gray: Vec<u8> = img
            .iter()
            .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        let jpeg = self
            .jpeg_quality
            .and_then(|q| encode_jpeg(&gray, s.sensor.width, s.sensor.height, q));
        SimFrame {
            index,
            timestamp_ns: (index as f64 * 1e9 / s.sensor.fps).round() as u64,
            width: s.sensor.width,
            height: s.sensor.height,
            gray,
            jpeg,
            corners: self.corners(index),
            objects: self.objects(index),
        }
    }

    /// Where the centres of the scene's moving objects are seen in frame `index`: field
    /// angles in that frame's camera coordinates, `None` for one behind the camera or
    /// beyond the lens's θmax. Follows from the scene alone: nothing is rendered.
    pub fn objects(&self, index: u64) -> Vec<Option<ObjectAngles>> {
        let pose = self.scene.pose(index);
        let theta_max = self.scene.camera().theta_max();
        self.scene
            .scene()
            .objects
            .iter()
            .map(|o| {
                let p = pose.transform_point(o.centre(index as f64));
                let n = p.length();
                if n.is_nan() || n <= 0.0 {
                    return None;
                }
                let theta = (p.z / n).clamp(-1.0, 1.0).acos();
                (theta <= theta_max).then(|| ObjectAngles {
                    theta,
                    phi: p.y.atan2(p.x),
                })
            })
            .collect()
    }

    /// Where the checkerboard's inner corners are seen in frame `index` (sub-pixel).
    pub fn corners(&self, index: u64) -> Vec<Option<DVec2>> {
        let pose = self.scene.pose(index);
        self.scene
            .checkerboard_corners()
            .into_iter()
            .map(|uv| self.see(&pose, uv))
            .collect()
    }

    /// The true optical flow (pixels) from frame `index` to `index + 1` of the target point at
    /// surface coordinates `uv`; `None` when it is not seen in both.
    pub fn true_flow(&self, index: u64, uv: DVec2) -> Option<DVec2> {
        let before = self.see(&self.scene.pose(index), uv)?;
        let after = self.see(&self.scene.pose(index + 1), uv)?;
        Some(after - before)
    }

    fn see(&self, pose: &Pose, uv: DVec2) -> Option<DVec2> {
        let p = pose.transform_point(self.scene.scene().geometry.point(uv));
        self.scene.camera().project(p).ok()
    }

    /// Geometry only: the target's radiance (0–1) integrated over each pixel's footprint;
    /// samples outside the image circle get no light, rays that miss the target see the
    /// background; the moving objects (at time `t`, frames) are in front of the target.
    fn geometry(&self, frame_from_first: &Pose, t: f64) -> Vec<f32> {
        let loaded = &self.scene;
        let s = loaded.scene();
        let (w, h) = (s.sensor.width as usize, s.sensor.height as usize);
        let first_from_frame = frame_from_first.inverse();
        let origin = first_from_frame.transform_point(DVec3::ZERO);
        let sample = |u: f64, v: f64| {
            let dir = loaded.camera().unproject(DVec2::new(u, v)).ok()?;
            let d = first_from_frame.transform_direction(dir);
            let nearest = s
                .objects
                .iter()
                .filter_map(|o| o.hit(t, origin, d))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((_, value)) = nearest {
                return Some([value]);
            }
            Some([s
                .geometry
                .intersect(origin, d)
                .and_then(|uv| loaded.target_value(uv))
                .unwrap_or(s.background)])
        };
        let store = |fp: &Footprint<1>, px: &mut [f32]| {
            px[0] = (fp.sum[0] / fp.samples as f64) as f32;
        };
        let mut out = vec![0.0f32; w * h];
        render_footprints(&mut out, w, 1, s.supersample, &sample, &store);
        out
    }
}

fn vignetting_map(scene: &LoadedScene, power: f64) -> Vec<f32> {
    let sensor = &scene.scene().sensor;
    let (w, h) = (sensor.width as usize, sensor.height as usize);
    (0..w * h)
        .map(|i| {
            let p = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            scene
                .camera()
                .unproject(p)
                .map_or(0.0, |d: DVec3| d.z.max(0.0).powf(power) as f32)
        })
        .collect()
}

/// Separable Gaussian blur in place, edges clamped.
pub fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    if w == 0 || h == 0 || sigma <= 0.0 {
        return;
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let norm: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / norm).collect();
    let mut tmp = vec![0.0f32; w * h];
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, c)| c * img[y * w + clamp(x as isize + k as isize - radius, w)])
                .sum();
        }
    }
    for y in 0..h {
        for x in 0..w {
            img[y * w + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, c)| c * tmp[clamp(y as isize + k as isize - radius, h) * w + x])
                .sum();
        }
    }
}

/// The crate's one JPEG encoder ([`crate::frame::encode::encode_jpeg`]), on a grey frame.
fn encode_jpeg(gray: &[u8], w: u32, h: u32, quality: u8) -> Option<Vec<u8>> {
    crate::frame::encode::encode_jpeg(gray, w, h, crate::remap::PixelKind::Gray8, quality).ok()
}

/// Sub-pixel position of a checkerboard corner near `guess`, by the gradient-orthogonality
/// condition (as OpenCV's `cornerSubPix`): at the corner p, every image gradient g_q in the
/// window is orthogonal to q − p, so p solves `Σ w g gᵀ p = Σ w g gᵀ q` with Gaussian
/// weights w around p; iterate until p moves by less than 1e-3 px. Unlike a quadratic
/// fit, it is unbiased when the window is not centred on the corner. `None` when the window
/// leaves the image or holds no corner.
pub fn refine_saddle(gray: &[u8], w: usize, h: usize, guess: DVec2, half: usize) -> Option<DVec2> {
    if gray.len() != w * h || w < 3 || h < 3 {
        return None;
    }
    let mut img: Vec<f32> = gray.iter().map(|&v| v as f32).collect();
    gaussian_blur(&mut img, w, h, 0.8);
    let at = |x: usize, y: usize| img[y * w + x] as f64;
    let mut p = guess;
    let sigma = half as f64 / 1.5;
    for _ in 0..30 {
        let (cx, cy) = (p.x.floor() as isize, p.y.floor() as isize);
        let half = half as isize;
        if cx - half < 1
            || cy - half < 1
            || cx + half + 1 >= w as isize
            || cy + half + 1 >= h as isize
        {
            return None;
        }
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for y in cy - half..=cy + half {
            for x in cx - half..=cx + half {
                let (xu, yu) = (x as usize, y as usize);
                let gx = 0.5 * (at(xu + 1, yu) - at(xu - 1, yu));
                let gy = 0.5 * (at(xu, yu + 1) - at(xu, yu - 1));
                let q = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                let wgt = (-(q - p).length_squared() / (2.0 * sigma * sigma)).exp();
                let (gxx, gxy, gyy) = (wgt * gx * gx, wgt * gx * gy, wgt * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * q.x + gxy * q.y;
                by += gxy * q.x + gyy * q.y;
            }
        }
        let det = a * c - b * b;
        if det.is_nan() || det.abs() <= 1e-9 * (a * c).abs().max(1e-30) {
            return None;
        }
        let next = DVec2::new((c * bx - b * by) / det, (a * by - b * bx) / det);
        if (next - guess).length() > 2.0 * half as f64 {
            return None;
        }
        let moved = (next - p).length();
        p = next;
        if moved < 1e-3 {
            return Some(p);
        }
    }
    Some(p)
}
