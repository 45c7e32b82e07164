//! Scene files (RON): what a simulated frame shows, through which lens, on which sensor,
//! and which optional effects it calls for.
//!
//! ```ron
//! Scene(
//!     target: Checkerboard(rows: 7, cols: 9, square: 20.0),
//!     geometry: Plane(distance: 150.0),
//!     motion: Paper(Lateral),
//!     lens: Model(lens: Waf(theta_max_deg: 60.0, a: (0.2646, -1.2751, 2.0)), rmax_px: 230.0),
//!     sensor: (width: 640, height: 480, fps: 30.0),
//!     effects: [ReadNoise(sigma: 2.0)],
//!     seed: 7,
//! )
//! ```
//!
//! Loading validates everything a frame needs (every number finite, the lens, the sensor
//! and its format, a frame interval of at most an hour, that the target is in front of the
//! camera and inside the field of view) and reports a problem with the file, line and
//! column of the field at fault (located by [`crate::calib::ron_error`]). The camera of a
//! loaded scene is the crate's one camera model, [`Camera`]: non-square pixels included.

use super::camera::Motion;
use crate::calib::ron_error::{field_position, parse_error_position};
use crate::error::Chain;
use crate::io::{read_text_limited, ReadError, TEXT_FILE_LIMIT};
use crate::model::{Camera, LensSpec, ModelError, Pose};
use crate::view::scene::Checkerboard;
use glam::{DMat3, DVec2, DVec3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A scene: target, geometry, motion, lens, sensor and the effects it asks for.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// What is seen.
    pub target: Target,
    /// Where the target is.
    pub geometry: Geometry,
    /// How the camera moves from frame to frame.
    #[serde(default)]
    pub motion: MotionSpec,
    /// The lens.
    pub lens: LensSource,
    /// The sensor.
    pub sensor: Sensor,
    /// Optional effects, applied in a fixed physical order, and only those listed.
    #[serde(default)]
    pub effects: Vec<Effect>,
    /// Seed of every random effect; a scene is repeatable for a given seed.
    #[serde(default)]
    pub seed: u64,
    /// Samples per pixel side when integrating the target over a pixel's footprint.
    #[serde(default = "default_supersample")]
    pub supersample: usize,
    /// Intensity (0–1) of what is not the target.
    #[serde(default = "default_background")]
    pub background: f64,
    /// Objects with their own motion, drawn in front of the target (none unless the scene
    /// lists them); the simulator reports their field angles per frame as ground truth.
    #[serde(default)]
    pub objects: Vec<MovingObject>,
}

/// Most moving objects a scene may list.
pub const MAX_OBJECTS: usize = 16;

/// An independently moving object: a square checkerboard patch facing the first frame's
/// optical axis (its plane is perpendicular to z), drawn in front of the target, moving by
/// `velocity` every frame whatever the camera does.
///
/// ```ron
/// objects: [(at_deg: (40.0, 0.0), distance: 80.0, size: 12.0, square: 3.0, velocity: (0.0, 1.5, 0.0))],
/// ```
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingObject {
    /// Field angles (θ, φ) of the patch's centre in the first frame, degrees (φ from +x
    /// towards +y, as the image frame's azimuth).
    pub at_deg: (f64, f64),
    /// Distance of the centre from the camera in the first frame, along its ray, scene units.
    pub distance: f64,
    /// Side of the square patch, scene units.
    pub size: f64,
    /// Side of its checkerboard squares, scene units.
    pub square: f64,
    /// Displacement per frame in first-frame camera coordinates (x right, y down, z
    /// forward), scene units.
    #[serde(default)]
    pub velocity: (f64, f64, f64),
}

impl MovingObject {
    /// The patch centre in frame `t` (frames, fractional for motion blur), first-frame
    /// camera coordinates.
    pub fn centre(&self, t: f64) -> DVec3 {
        let (theta, phi) = (self.at_deg.0.to_radians(), self.at_deg.1.to_radians());
        let v = DVec3::new(self.velocity.0, self.velocity.1, self.velocity.2);
        crate::model::camera::ray(theta, phi) * self.distance + v * t
    }

    /// Where a ray (first-frame coordinates) meets the patch at time `t`: the distance
    /// along the ray and the patch's intensity there; `None` when it misses.
    pub fn hit(&self, t: f64, origin: DVec3, dir: DVec3) -> Option<(f64, f64)> {
        let c = self.centre(t);
        if dir.z.abs() < 1e-15 {
            return None;
        }
        let s = (c.z - origin.z) / dir.z;
        if s <= 0.0 {
            return None;
        }
        let p = origin + s * dir - c;
        let half = self.size / 2.0;
        (p.x.abs() <= half && p.y.abs() <= half).then(|| {
            let board = Checkerboard {
                square: self.square,
            };
            (s, board.value(p.x + half, p.y + half))
        })
    }
}

fn default_supersample() -> usize {
    4
}

fn default_background() -> f64 {
    0.5
}

/// The pattern on the target surface.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Target {
    /// A checkerboard of `rows × cols` squares of side `square`, centred on the surface
    /// origin; its inner corners are the ground truth of calibration.
    Checkerboard {
        /// Squares down.
        rows: u32,
        /// Squares across.
        cols: u32,
        /// Side of a square, scene units.
        square: f64,
    },
    /// Concentric rings every `spacing` (scene units) and `spokes` radial lines: a polar
    /// test pattern.
    Rings {
        /// Distance between ring edges.
        spacing: f64,
        /// Number of radial lines.
        spokes: u32,
        /// Outer radius of the pattern.
        radius: f64,
    },
    /// An image file (PNG), `width` scene units wide, centred on the surface origin.
    Image {
        /// Path, relative to the scene file.
        path: PathBuf,
        /// Width on the surface, scene units.
        width: f64,
    },
}

/// The target surface.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Geometry {
    /// A plane perpendicular to the optical axis at `distance`.
    Plane {
        /// Distance along the axis, scene units (> 0: in front of the camera).
        distance: f64,
    },
    /// A plane through the point `distance` on the axis, tilted by `tilt_deg` (about x,
    /// then y).
    TiltedPlane {
        /// Distance of the plane's origin along the axis.
        distance: f64,
        /// Tilt about the camera's x and y axes, degrees.
        tilt_deg: [f64; 2],
    },
    /// The virtual cylindrical screen: a cylinder of `radius` around the optical axis;
    /// surface coordinates are arc length and axial distance.
    Cylinder {
        /// Radius, scene units.
        radius: f64,
        /// Axial distance of the pattern's centre.
        centre: f64,
    },
}

/// The paper's three camera motions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum PaperMotion {
    /// Tx = L/20 per frame.
    Lateral,
    /// Ty = L/10 per frame (along the axis).
    Forward,
    /// 10° per frame about the axis.
    Rotation,
}

/// How the camera moves between frames.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
pub enum MotionSpec {
    /// No motion.
    #[default]
    Static,
    /// One of the paper's motions, every frame (L is the target distance).
    Paper(PaperMotion),
    /// The same motion every frame.
    Constant(Motion),
    /// One motion per frame, cycling.
    Sequence(Vec<Motion>),
}

/// Where the lens comes from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LensSource {
    /// A lens model with its image height at r = 1 in pixels; the optical centre defaults
    /// to the sensor's centre.
    Model {
        /// The lens.
        lens: LensSpec,
        /// Image height at r = 1, horizontal pixels.
        rmax_px: f64,
        /// Optical centre (pixels); default the sensor centre.
        #[serde(default)]
        center: Option<(f64, f64)>,
        /// Pixel width over pixel height (a vertical offset spans this many times as many
        /// rows); 1 when omitted.
        #[serde(default = "one")]
        pixel_aspect: f64,
    },
    /// A calibration file (RON, relative to the scene file): its WAF polynomial, optical
    /// centre, rmax and pixel aspect, fitted to the scene's sensor by
    /// [`crate::calib::Calibration::for_frame`] (scaled when only the resolution differs).
    Calibration(PathBuf),
}

/// The sensor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rate, frames per second.
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Pixel format the sensor delivers, as a V4L2 FourCC: GREY (default), YUYV, UYVY,
    /// NV12, RGB3, BGR3 or MJPG. (The `Mjpeg` effect also makes it MJPG, at its quality.)
    #[serde(default = "default_format")]
    pub format: String,
}

fn one() -> f64 {
    1.0
}

fn default_format() -> String {
    "GREY".to_string()
}

/// The sensor formats a scene may ask for.
pub const SENSOR_FORMATS: [&str; 7] = ["GREY", "YUYV", "UYVY", "NV12", "RGB3", "BGR3", "MJPG"];

fn default_fps() -> f64 {
    30.0
}

/// Longest frame interval a scene may ask for, seconds: `fps ≥ 1/3600`. Slower scenes are
/// mistakes (an fps of 1e-9 is a frame every 32 years) and would stall a real-time replay.
pub const MAX_FRAME_INTERVAL_S: f64 = 3600.0;

/// Highest frame rate a scene may ask for, frames per second.
pub const MAX_FPS: f64 = 10_000.0;

/// Largest side of a target image, pixels (checked before it is decoded).
pub const MAX_TEXTURE_SIDE: u32 = 16384;

/// An optional effect. Each runs only when the scene lists it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Effect {
    /// Motion blur: the frame integrates `samples` instants over the exposure (a fraction
    /// of the frame interval, 0–1).
    MotionBlur {
        /// Exposure as a fraction of the frame interval.
        exposure: f64,
        /// Instants averaged.
        samples: u32,
    },
    /// Defocus: a Gaussian point-spread function of `sigma_px`.
    Defocus {
        /// Standard deviation, pixels.
        sigma_px: f64,
    },
    /// Vignetting: brightness falls as cos^power of the incident angle.
    Vignetting {
        /// Exponent (4 for natural vignetting).
        power: f64,
    },
    /// Exposure and gain: intensity multiplied by `gain`, then clipped at white.
    Exposure {
        /// Multiplier.
        gain: f64,
    },
    /// Shot noise: Poisson statistics of `full_well` electrons at white.
    ShotNoise {
        /// Electrons at full white.
        full_well: f64,
    },
    /// Gaussian read noise of `sigma` grey levels (of 255).
    ReadNoise {
        /// Standard deviation, grey levels.
        sigma: f64,
    },
    /// MJPEG: the frame is delivered JPEG-compressed at `quality` (1–100).
    Mjpeg {
        /// JPEG quality.
        quality: u8,
    },
    /// The driver drops one frame after every `every` delivered: a gap in the sequence
    /// numbers, as a camera that falls behind makes (applied by the frame source).
    DropFrames {
        /// Frames delivered between two drops.
        every: u32,
    },
}

impl Effect {
    /// Short name, as in the scene file.
    pub fn name(&self) -> &'static str {
        match self {
            Effect::MotionBlur { .. } => "MotionBlur",
            Effect::Defocus { .. } => "Defocus",
            Effect::Vignetting { .. } => "Vignetting",
            Effect::Exposure { .. } => "Exposure",
            Effect::ShotNoise { .. } => "ShotNoise",
            Effect::ReadNoise { .. } => "ReadNoise",
            Effect::Mjpeg { .. } => "Mjpeg",
            Effect::DropFrames { .. } => "DropFrames",
        }
    }
}

/// A problem with a scene file.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read: missing, unreadable, larger than
    /// [`TEXT_FILE_LIMIT`], not UTF-8. The cause names the file and is the `source()`, not
    /// part of this message: print the error with [`crate::error::Chain`] or anyhow's
    /// `{:#}` ("cannot load the scene: cannot read x.ron: No such file or directory (os
    /// error 2)").
    #[error("cannot load the scene")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why it could not be read.
        #[source]
        source: ReadError,
    },
    /// The file is not a valid scene (syntax, unknown or missing field, wrong type).
    #[error("{path}:{line}:{col}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line, 1-based.
        line: usize,
        /// Column, 1-based.
        col: usize,
        /// What ron said.
        message: String,
    },
    /// A field has a value the simulation cannot use.
    #[error("{path}:{line}:{col}: {field}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Line of the field, 1-based.
        line: usize,
        /// Column of the field, 1-based.
        col: usize,
        /// The field at fault.
        field: &'static str,
        /// What is wrong and what to do.
        message: String,
    },
}

impl Scene {
    /// Load and validate a scene file.
    pub fn load(path: &Path) -> Result<LoadedScene, SceneError> {
        let text = read_text_limited(path, TEXT_FILE_LIMIT).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate scene text; `path` names it in errors and anchors relative
    /// image paths.
    pub fn parse(text: &str, path: &Path) -> Result<LoadedScene, SceneError> {
        let scene: Scene = ron::from_str(text).map_err(|e| {
            let (line, col, message) = parse_error_position(&e);
            SceneError::Parse {
                path: path.to_path_buf(),
                line,
                col,
                message,
            }
        })?;
        let invalid = |field: &'static str, message: String| {
            // A defaulted field is not written: the start of the file.
            let (line, col) = field_position(text, field).unwrap_or((1, 1));
            SceneError::Invalid {
                path: path.to_path_buf(),
                line,
                col,
                field,
                message,
            }
        };
        scene.validate(path, &invalid)
    }

    /// The motion from frame `i` to frame `i + 1`.
    pub fn step(&self, i: u64) -> Motion {
        match &self.motion {
            MotionSpec::Static => Motion::NONE,
            MotionSpec::Paper(p) => {
                let l = self.geometry.distance_hint();
                match p {
                    PaperMotion::Lateral => Motion::lateral(l),
                    PaperMotion::Forward => Motion::forward(l),
                    PaperMotion::Rotation => Motion::roll(10.0),
                }
            }
            MotionSpec::Constant(m) => *m,
            MotionSpec::Sequence(ms) => ms
                .get((i % ms.len().max(1) as u64) as usize)
                .copied()
                .unwrap_or(Motion::NONE),
        }
    }

    /// The distinct per-frame motions (one for all but a sequence), in order.
    fn motions(&self) -> Vec<Motion> {
        match &self.motion {
            MotionSpec::Sequence(ms) => ms.clone(),
            _ => vec![self.step(0)],
        }
    }

    fn validate(
        self,
        path: &Path,
        invalid: &dyn Fn(&'static str, String) -> SceneError,
    ) -> Result<LoadedScene, SceneError> {
        self.check_finite(invalid)?;
        let s = &self.sensor;
        if s.width == 0 || s.height == 0 || s.width > 8192 || s.height > 8192 {
            return Err(invalid(
                "sensor",
                format!(
                    "sensor size {}×{} must be between 1×1 and 8192×8192",
                    s.width, s.height
                ),
            ));
        }
        if !SENSOR_FORMATS.contains(&s.format.as_str()) {
            return Err(invalid(
                "format",
                format!(
                    "sensor format {:?} is not one of {}",
                    s.format,
                    SENSOR_FORMATS.join(", ")
                ),
            ));
        }
        if s.format == "NV12" && (!s.width.is_multiple_of(2) || !s.height.is_multiple_of(2)) {
            return Err(invalid(
                "format",
                format!(
                    "NV12 needs an even width and height (one chroma pair per 2 × 2 pixels); the \
                     sensor is {}×{}",
                    s.width, s.height
                ),
            ));
        }
        if (s.format == "YUYV" || s.format == "UYVY") && !s.width.is_multiple_of(2) {
            return Err(invalid(
                "format",
                format!(
                    "{} needs an even width (two pixels share one chroma pair); the sensor is \
                     {} pixels wide",
                    s.format, s.width
                ),
            ));
        }
        let min_fps = 1.0 / MAX_FRAME_INTERVAL_S;
        if !(s.fps >= min_fps && s.fps <= MAX_FPS) {
            return Err(invalid(
                "fps",
                format!(
                    "frame rate {} fps must be between 1/{MAX_FRAME_INTERVAL_S} (a frame an hour) \
                     and {MAX_FPS}",
                    crate::model::fmt_number(s.fps)
                ),
            ));
        }
        if !(1..=16).contains(&self.supersample) {
            return Err(invalid(
                "supersample",
                format!("{} must be in 1..=16", self.supersample),
            ));
        }
        if !(0.0..=1.0).contains(&self.background) {
            return Err(invalid(
                "background",
                format!(
                    "{} must be in [0, 1]",
                    crate::model::fmt_number(self.background)
                ),
            ));
        }
        let camera = self.camera(path, invalid)?;
        match &self.target {
            Target::Checkerboard { rows, cols, square } => {
                if *rows < 2 || *cols < 2 || *rows > 1000 || *cols > 1000 {
                    return Err(invalid(
                        "rows",
                        format!("a checkerboard needs 2..=1000 rows and cols, got {rows}×{cols}"),
                    ));
                }
                if *square <= 0.0 {
                    return Err(invalid(
                        "square",
                        format!(
                            "{} must be a positive size",
                            crate::model::fmt_number(*square)
                        ),
                    ));
                }
            }
            Target::Rings {
                spacing,
                spokes,
                radius,
            } => {
                if *spacing <= 0.0 || *radius <= 0.0 || *spokes > 3600 {
                    return Err(invalid(
                        "spacing",
                        "ring spacing and radius must be positive, spokes ≤ 3600".into(),
                    ));
                }
            }
            Target::Image { width, .. } => {
                if *width <= 0.0 {
                    return Err(invalid(
                        "width",
                        format!(
                            "{} must be a positive size",
                            crate::model::fmt_number(*width)
                        ),
                    ));
                }
            }
        }
        match &self.geometry {
            Geometry::Plane { distance } | Geometry::TiltedPlane { distance, .. } => {
                if *distance <= 0.0 {
                    return Err(invalid(
                        "distance",
                        format!(
                            "the target is behind the camera (distance {}); it must be > 0",
                            crate::model::fmt_number(*distance)
                        ),
                    ));
                }
            }
            Geometry::Cylinder { radius, .. } => {
                if *radius <= 0.0 {
                    return Err(invalid(
                        "radius",
                        format!(
                            "cylinder radius {} must be positive",
                            crate::model::fmt_number(*radius)
                        ),
                    ));
                }
            }
        }
        if let Geometry::TiltedPlane { tilt_deg, .. } = &self.geometry {
            if tilt_deg.iter().any(|t| t.abs() >= 89.0) {
                return Err(invalid(
                    "tilt_deg",
                    format!("{tilt_deg:?}: tilts must be below 89°"),
                ));
            }
        }
        for e in &self.effects {
            let bad = match e {
                Effect::MotionBlur { exposure, samples } => {
                    !(0.0..=1.0).contains(exposure) || !(1..=64).contains(samples)
                }
                Effect::Defocus { sigma_px } => !(*sigma_px > 0.0 && *sigma_px <= 50.0),
                Effect::Vignetting { power } => !(*power >= 0.0 && *power <= 16.0),
                Effect::Exposure { gain } => *gain < 0.0,
                Effect::ShotNoise { full_well } => *full_well < 1.0,
                Effect::ReadNoise { sigma } => *sigma < 0.0,
                Effect::Mjpeg { quality } => !(1..=100).contains(quality),
                Effect::DropFrames { every } => *every == 0,
            };
            if bad {
                return Err(invalid(
                    "effects",
                    format!("{} has a parameter out of range: {e:?}", e.name()),
                ));
            }
        }
        if self.objects.len() > MAX_OBJECTS {
            return Err(invalid(
                "objects",
                format!(
                    "{} moving objects listed; at most {MAX_OBJECTS} are accepted",
                    self.objects.len()
                ),
            ));
        }
        for (i, o) in self.objects.iter().enumerate() {
            let problem = if !(0.0..89.0).contains(&o.at_deg.0) {
                Some((
                    "at_deg",
                    "θ must be in [0°, 89°): the patch faces the optical axis",
                ))
            } else if o.distance <= 0.0 {
                Some(("distance", "the distance must be positive"))
            } else if o.size <= 0.0 || o.square <= 0.0 {
                Some(("size", "size and square must be positive"))
            } else if o.size / o.square > 1000.0 {
                Some(("square", "at most 1000 squares across a patch"))
            } else {
                None
            };
            if let Some((field, message)) = problem {
                return Err(invalid(
                    field,
                    format!("moving object {} ({o:?}): {message}", i + 1),
                ));
            }
        }
        if let MotionSpec::Sequence(ms) = &self.motion {
            if ms.is_empty() {
                return Err(invalid(
                    "Sequence",
                    "a motion sequence needs at least one step".into(),
                ));
            }
        }
        let steps = self
            .motions()
            .iter()
            .map(|m| m.pose())
            .collect::<Result<Vec<Pose>, _>>()
            .map_err(|e| invalid("motion", e.to_string()))?;
        let texture = match &self.target {
            Target::Image { path: image, .. } => {
                let full = path.parent().unwrap_or(Path::new(".")).join(image);
                Some(load_texture(&full).map_err(|m| invalid("path", m))?)
            }
            _ => None,
        };
        let loaded = LoadedScene {
            scene: self,
            camera,
            steps,
            texture,
        };
        if !loaded.sees_target() {
            return Err(invalid(
                "geometry",
                "the lens cannot see the target: no pixel of the first frame hits it (move it into the field of view)"
                    .into(),
            ));
        }
        Ok(loaded)
    }

    /// Every float of the scene must be a finite number: the first that is not is reported
    /// at its field (the range checks that follow then compare real numbers).
    fn check_finite(
        &self,
        invalid: &dyn Fn(&'static str, String) -> SceneError,
    ) -> Result<(), SceneError> {
        let mut floats: Vec<(&'static str, f64)> =
            vec![("fps", self.sensor.fps), ("background", self.background)];
        match &self.target {
            Target::Checkerboard { square, .. } => floats.push(("square", *square)),
            Target::Rings {
                spacing, radius, ..
            } => floats.extend([("spacing", *spacing), ("radius", *radius)]),
            Target::Image { width, .. } => floats.push(("width", *width)),
        }
        match &self.geometry {
            Geometry::Plane { distance } => floats.push(("distance", *distance)),
            Geometry::TiltedPlane { distance, tilt_deg } => {
                floats.push(("distance", *distance));
                floats.extend(tilt_deg.iter().map(|t| ("tilt_deg", *t)));
            }
            Geometry::Cylinder { radius, centre } => {
                floats.extend([("radius", *radius), ("centre", *centre)])
            }
        }
        let motions: &[Motion] = match &self.motion {
            MotionSpec::Constant(m) => std::slice::from_ref(m),
            MotionSpec::Sequence(ms) => ms,
            MotionSpec::Static | MotionSpec::Paper(_) => &[],
        };
        for m in motions {
            floats.extend(m.rotation_deg.iter().map(|v| ("rotation_deg", *v)));
            floats.extend(m.translation.iter().map(|v| ("translation", *v)));
        }
        if let LensSource::Model {
            rmax_px,
            center,
            pixel_aspect,
            ..
        } = &self.lens
        {
            floats.extend([("rmax_px", *rmax_px), ("pixel_aspect", *pixel_aspect)]);
            if let Some((x, y)) = center {
                floats.extend([("center", *x), ("center", *y)]);
            }
        }
        for o in &self.objects {
            floats.extend([
                ("at_deg", o.at_deg.0),
                ("at_deg", o.at_deg.1),
                ("distance", o.distance),
                ("size", o.size),
                ("square", o.square),
                ("velocity", o.velocity.0),
                ("velocity", o.velocity.1),
                ("velocity", o.velocity.2),
            ]);
        }
        for e in &self.effects {
            match e {
                Effect::MotionBlur { exposure, .. } => floats.push(("exposure", *exposure)),
                Effect::Defocus { sigma_px } => floats.push(("sigma_px", *sigma_px)),
                Effect::Vignetting { power } => floats.push(("power", *power)),
                Effect::Exposure { gain } => floats.push(("gain", *gain)),
                Effect::ShotNoise { full_well } => floats.push(("full_well", *full_well)),
                Effect::ReadNoise { sigma } => floats.push(("sigma", *sigma)),
                Effect::Mjpeg { .. } | Effect::DropFrames { .. } => {}
            }
        }
        // The lens's own numbers are checked by the model when it is built.
        match floats.into_iter().find(|(_, v)| !v.is_finite()) {
            Some((field, v)) => Err(invalid(
                field,
                format!("{v} is not a finite number; every number of a scene must be"),
            )),
            None => Ok(()),
        }
    }

    /// The scene's camera: a lens model on the sensor, or a calibration fitted to it.
    fn camera(
        &self,
        path: &Path,
        invalid: &dyn Fn(&'static str, String) -> SceneError,
    ) -> Result<Camera, SceneError> {
        let s = &self.sensor;
        let size = (s.width as usize, s.height as usize);
        match &self.lens {
            LensSource::Model {
                lens,
                rmax_px,
                center,
                pixel_aspect,
            } => {
                let model = lens
                    .build()
                    .map_err(|e: ModelError| invalid("lens", format!("{e}")))?;
                if *rmax_px <= 0.0 {
                    return Err(invalid(
                        "rmax_px",
                        format!(
                            "{} must be a positive number of pixels",
                            crate::model::fmt_number(*rmax_px)
                        ),
                    ));
                }
                if !(0.1..=10.0).contains(pixel_aspect) {
                    return Err(invalid(
                        "pixel_aspect",
                        format!(
                            "{} must be a pixel width / height ratio in [0.1, 10]",
                            crate::model::fmt_number(*pixel_aspect)
                        ),
                    ));
                }
                let center = center.unwrap_or((s.width as f64 / 2.0, s.height as f64 / 2.0));
                Camera::new(
                    model,
                    size,
                    DVec2::new(center.0, center.1),
                    *rmax_px,
                    *pixel_aspect,
                )
                .map_err(|e| invalid("lens", e.to_string()))
            }
            LensSource::Calibration(file) => {
                let full = path.parent().unwrap_or(Path::new(".")).join(file);
                let calib = crate::calib::Calibration::load(&full)
                    .map_err(|e| invalid("Calibration", Chain(&e).to_string()))?;
                let calib = calib.for_frame(s.width, s.height).map_err(|e| {
                    invalid(
                        "Calibration",
                        format!("{} does not fit the sensor: {e}", full.display()),
                    )
                })?;
                Ok(calib.camera())
            }
        }
    }
}

/// A target image as a grey texture, its size checked before it is decoded.
fn load_texture(full: &Path) -> Result<Texture, String> {
    let cannot =
        |e: &dyn std::fmt::Display| format!("cannot load target image {}: {e}", full.display());
    let reader = || {
        image::ImageReader::open(full)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| cannot(&e))
    };
    let (w, h) = reader()?.into_dimensions().map_err(|e| cannot(&e))?;
    if w > MAX_TEXTURE_SIDE || h > MAX_TEXTURE_SIDE {
        return Err(format!(
            "target image {} is {w}×{h}; images up to {MAX_TEXTURE_SIDE}×{MAX_TEXTURE_SIDE} \
             pixels are accepted",
            full.display()
        ));
    }
    let img = reader()?.decode().map_err(|e| cannot(&e))?.to_luma8();
    Ok(Texture {
        width: img.width() as usize,
        height: img.height() as usize,
        pixels: img.into_raw(),
    })
}

impl Geometry {
    /// The target distance L used by the paper's motions (the cylinder's radius for the VCS).
    pub fn distance_hint(&self) -> f64 {
        match self {
            Geometry::Plane { distance } | Geometry::TiltedPlane { distance, .. } => *distance,
            Geometry::Cylinder { radius, .. } => *radius,
        }
    }

    fn plane_frame(distance: f64, tilt_deg: [f64; 2]) -> (DVec3, DVec3, DVec3) {
        let r = DMat3::from_rotation_y(tilt_deg[1].to_radians())
            * DMat3::from_rotation_x(tilt_deg[0].to_radians());
        (DVec3::new(0.0, 0.0, distance), r * DVec3::X, r * DVec3::Y)
    }

    /// Where a ray (first-frame coordinates) meets the surface: surface coordinates (u, v),
    /// or `None` when it misses or meets it behind the camera.
    pub fn intersect(&self, origin: DVec3, dir: DVec3) -> Option<DVec2> {
        match *self {
            Geometry::Plane { distance } => {
                Self::intersect_plane(origin, dir, Self::plane_frame(distance, [0.0; 2]))
            }
            Geometry::TiltedPlane { distance, tilt_deg } => {
                Self::intersect_plane(origin, dir, Self::plane_frame(distance, tilt_deg))
            }
            Geometry::Cylinder { radius, centre } => {
                // |o_xy + t d_xy| = R, the root with t > 0 going outwards.
                let (o, d) = (DVec2::new(origin.x, origin.y), DVec2::new(dir.x, dir.y));
                let (a, b, c) = (
                    d.length_squared(),
                    2.0 * o.dot(d),
                    o.length_squared() - radius * radius,
                );
                if a == 0.0 {
                    return None;
                }
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b + disc.sqrt()) / (2.0 * a);
                (t > 0.0).then(|| {
                    let p = origin + t * dir;
                    DVec2::new(radius * p.y.atan2(p.x), p.z - centre)
                })
            }
        }
    }

    fn intersect_plane(
        origin: DVec3,
        dir: DVec3,
        (c, e1, e2): (DVec3, DVec3, DVec3),
    ) -> Option<DVec2> {
        let n = e1.cross(e2);
        let denom = n.dot(dir);
        if denom.abs() < 1e-15 {
            return None;
        }
        let t = n.dot(c - origin) / denom;
        (t > 0.0).then(|| {
            let p = origin + t * dir - c;
            DVec2::new(p.dot(e1), p.dot(e2))
        })
    }

    /// A point of the surface (first-frame camera coordinates) at surface coordinates (u, v).
    pub fn point(&self, uv: DVec2) -> DVec3 {
        match *self {
            Geometry::Plane { distance } => {
                let (c, e1, e2) = Self::plane_frame(distance, [0.0; 2]);
                c + uv.x * e1 + uv.y * e2
            }
            Geometry::TiltedPlane { distance, tilt_deg } => {
                let (c, e1, e2) = Self::plane_frame(distance, tilt_deg);
                c + uv.x * e1 + uv.y * e2
            }
            Geometry::Cylinder { radius, centre } => {
                let phi = uv.x / radius;
                DVec3::new(radius * phi.cos(), radius * phi.sin(), centre + uv.y)
            }
        }
    }
}

/// A target image as a grey texture.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Gray8 pixels, row-major.
    pub pixels: Vec<u8>,
}

/// A validated scene with its camera built.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    scene: Scene,
    camera: Camera,
    /// The validated per-frame motions as poses (`next_from_previous`).
    steps: Vec<Pose>,
    texture: Option<Texture>,
}

impl LoadedScene {
    /// The scene as written.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The simulated camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The target image, for image targets.
    pub fn texture(&self) -> Option<&Texture> {
        self.texture.as_ref()
    }

    /// The camera motion from frame `i` to frame `i + 1`, as the map of a point's camera
    /// coordinates (`frame_{i+1}_from_frame_i`).
    pub fn step(&self, i: u64) -> Pose {
        let n = self.steps.len().max(1) as u64;
        self.steps
            .get((i % n) as usize)
            .copied()
            .unwrap_or(Pose::IDENTITY)
    }

    /// The camera pose of frame `i`: first-frame camera coordinates → frame `i`'s
    /// (`frame_i_from_frame_0`).
    pub fn pose(&self, i: u64) -> Pose {
        // Frame by frame (no closed form for sequences): the poses a real camera would
        // accumulate.
        (0..i).fold(Pose::IDENTITY, |pose, k| self.step(k).compose(&pose))
    }

    /// Intensity of the target at surface coordinates, `None` off the target.
    pub fn target_value(&self, uv: DVec2) -> Option<f64> {
        match &self.scene.target {
            Target::Checkerboard { rows, cols, square } => {
                let (w, h) = (*cols as f64 * square, *rows as f64 * square);
                let (x, y) = (uv.x + w / 2.0, uv.y + h / 2.0);
                if x < 0.0 || y < 0.0 || x >= w || y >= h {
                    return None;
                }
                Some(Checkerboard { square: *square }.value(x, y))
            }
            Target::Rings {
                spacing,
                spokes,
                radius,
            } => {
                let rho = uv.length();
                if rho > *radius {
                    return None;
                }
                let ring = ((rho / spacing) as u64).is_multiple_of(2);
                let spoke = *spokes > 0 && {
                    let a = uv.y.atan2(uv.x).rem_euclid(std::f64::consts::TAU);
                    let k = a / std::f64::consts::TAU * *spokes as f64;
                    (k - k.round()).abs() * std::f64::consts::TAU / *spokes as f64 * rho
                        < spacing * 0.15
                };
                Some(if spoke || ring {
                    Checkerboard::LIGHT
                } else {
                    Checkerboard::DARK
                })
            }
            Target::Image { width, .. } => {
                let t = self.texture.as_ref()?;
                let scale = t.width as f64 / width;
                let x = uv.x * scale + t.width as f64 / 2.0;
                let y = uv.y * scale + t.height as f64 / 2.0;
                if x < 0.0 || y < 0.0 || x >= t.width as f64 || y >= t.height as f64 {
                    return None;
                }
                Some(t.pixels[y as usize * t.width + x as usize] as f64 / 255.0)
            }
        }
    }

    /// Inner corners of a checkerboard target in surface coordinates, row by row.
    pub fn checkerboard_corners(&self) -> Vec<DVec2> {
        let Target::Checkerboard { rows, cols, square } = self.scene.target else {
            return Vec::new();
        };
        let (w, h) = (cols as f64 * square, rows as f64 * square);
        (1..rows)
            .flat_map(|j| {
                (1..cols).map(move |i| {
                    DVec2::new(i as f64 * square - w / 2.0, j as f64 * square - h / 2.0)
                })
            })
            .collect()
    }

    fn sees_target(&self) -> bool {
        // Any pixel on a coarse grid of the first frame that hits the target.
        let (w, h) = (
            self.scene.sensor.width as f64,
            self.scene.sensor.height as f64,
        );
        (0..=32).any(|j| {
            (0..=32).any(|i| {
                let px = DVec2::new(w * i as f64 / 32.0, h * j as f64 / 32.0);
                self.camera
                    .unproject(px)
                    .ok()
                    .and_then(|d| self.scene.geometry.intersect(DVec3::ZERO, d))
                    .and_then(|uv| self.target_value(uv))
                    .is_some()
            })
        })
    }
}
