//! The calibration file: a WAF camera's sensor, optical centre and lens polynomial.
//!
//! This module loads, validates and writes calibration files; [`fit`] produces them from
//! the labelled corners of a chessboard ([`target`]). A file is RON with unknown fields
//! rejected:
//!
//! ```ron
//! Calibration(
//!     width: 1280, height: 960,          // sensor, pixels
//!     cx: 640.0, cy: 480.0,              // optical centre, pixels (image frame)
//!     rmax_px: 470.0,                    // image height of θmax, pixels
//!     theta_max_deg: 60.0,               // half field of view
//!     a: (0.2646, -1.2751, 2.0),         // r = a0 θ³ + a1 θ² + a2 θ, normalised, θ in rad
//!     pixel_aspect: 1.0,                 // optional: pixel width / pixel height
//! )
//! ```
//!
//! A fitted file also carries `fit: Some((...))`, its [`FitQuality`]: the target, views
//! and corners used, the RMS, how θmax was chosen ([`ThetaMaxRule`]), the coefficients in
//! pixels before normalisation (the explicit scale: `a = (k3, k2, k1) / rmax_px` with
//! `rmax_px = r_px(θmax)`), and every parameter's standard deviation. It is optional, so
//! hand-written and older files load unchanged; it is informative and not used by views.
//!
//! Every error names the file, the line and the field: syntax errors carry RON's position;
//! a value that parses but is invalid (a folding polynomial, a centre off the sensor, a
//! polynomial whose `r(θmax)` is not 1) is reported at the line where its field is written
//! (located by [`ron_error`], the helper every RON file of the crate uses).
//!
//! A validated [`Calibration`] holds the one camera model of the crate,
//! [`crate::model::Camera`]; [`Calibration::for_frame`] is the one rule for using it on
//! frames of another size, and [`Calibration::from_intrinsics`] the one place a fit's
//! result becomes a calibration (validated as a file is).
//!
//! A recording may name its calibration by a reference string; [`resolve_reference`]
//! (module [`mod@reference`]) turns that into a file: beside the recording, as given, or a
//! bundled data file.

#[cfg(feature = "detect")]
pub mod detect;
pub mod fit;
pub mod reference;
pub mod ron_error;
pub mod target;

use crate::io::{read_text_limited, ReadError, TEXT_FILE_LIMIT};
use crate::model::{Camera, Lens, ModelError, RadialLens, WafIntrinsics, WafLens};
use glam::DVec2;
pub use reference::{reference_for, resolve_reference, FoundBy, ResolvedReference};
use ron_error::{field_position, parse_error_position};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
pub use target::{Chessboard, CornerIndex, DetectedCorner, Detection, TargetError};

/// How far `r(θmax) = a0 θmax³ + a1 θmax² + a2 θmax` may be from 1 (the normalisation of
/// `a`, MODEL.md): 1e-3 admits coefficients rounded to four decimals, and is 0.5 px at
/// `rmax_px` = 500.
pub const R_MAX_TOLERANCE: f64 = 1e-3;

/// Smallest `rmax_px` accepted, pixels: an image circle of less than a pixel has no image.
pub const MIN_RMAX_PX: f64 = 1.0;

/// Largest `rmax_px` accepted, as a multiple of the sensor's larger side (a lens whose
/// image circle is so large that the sensor sees a sliver of its centre is a wrong file).
pub const MAX_RMAX_PER_SIDE: f64 = 4.0;

/// The calibration of one WAF camera, as written in its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Calibration")]
pub struct CalibrationFile {
    /// Free text: where the calibration comes from.
    #[serde(default)]
    pub description: String,
    /// Sensor width, pixels.
    pub width: u32,
    /// Sensor height, pixels.
    pub height: u32,
    /// Optical centre x, pixels (image frame: origin at the top-left pixel's corner).
    pub cx: f64,
    /// Optical centre y, pixels.
    pub cy: f64,
    /// Image height of θmax, horizontal pixels.
    pub rmax_px: f64,
    /// Half field of view, degrees.
    pub theta_max_deg: f64,
    /// WAF polynomial `(a0, a1, a2)` of `r = a0 θ³ + a1 θ² + a2 θ` (θ in radians, `r`
    /// normalised: `r_px = rmax_px · r`).
    pub a: [f64; 3],
    /// Pixel width over pixel height; 1 (square pixels) when omitted.
    #[serde(default = "one")]
    pub pixel_aspect: f64,
    /// How a fitted calibration was obtained and how good it is; absent in hand-written
    /// files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitQuality>,
}

/// How θmax of a fitted calibration was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ThetaMaxRule {
    /// The largest field angle at which a used corner was seen: the polynomial is not
    /// extrapolated beyond the data.
    LargestCornerAngle,
}

/// Standard deviations of the fitted parameters (0 for a parameter held fixed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterStd {
    /// Of k1, pixels / rad.
    pub k1: f64,
    /// Of k2, pixels / rad².
    pub k2: f64,
    /// Of k3, pixels / rad³.
    pub k3: f64,
    /// Of cx, pixels.
    pub cx: f64,
    /// Of cy, pixels.
    pub cy: f64,
    /// Of the pixel aspect.
    pub pixel_aspect: f64,
    /// The largest standard deviation of `r_px(θ)` over `[0, θmax]`, pixels.
    pub r_px_max: f64,
}

/// The quality figures of a fitted calibration, written with it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitQuality {
    /// The target, as given (`chessboard:9x6:25`).
    pub target: String,
    /// Views used in the final fit.
    pub views_used: usize,
    /// Views given but not used (no board, too few corners, outliers).
    pub views_dropped: usize,
    /// Corners used (N).
    pub corners: usize,
    /// Parameters fitted (P): intrinsics and six per view.
    pub parameters: usize,
    /// RMS reprojection error √(Σ|e|²/N) over the used corners, pixels.
    pub rms_px: f64,
    /// How θmax was chosen.
    pub theta_max_rule: ThetaMaxRule,
    /// The fitted `(k1, k2, k3)` of `r_px = k1 θ + k2 θ² + k3 θ³`, pixels: the scale the
    /// normalised `a` and `rmax_px` are derived from.
    pub k_px: [f64; 3],
    /// Standard deviations.
    pub std: ParameterStd,
    /// Whether the pixel aspect was held at 1.
    pub aspect_fixed: bool,
}

/// A validated calibration: the file's values and the camera they describe.
///
/// The fields are private so that the values, the lens and the camera cannot drift apart
/// after validation: change a calibration by editing a [`CalibrationFile`] and validating
/// it again.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    file: CalibrationFile,
    lens: WafLens,
    camera: Camera,
}

/// Why a calibration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file could not be read: missing, unreadable, larger than
    /// [`TEXT_FILE_LIMIT`], not UTF-8. The cause names the file and is the `source()`, not
    /// part of this message: print the error with [`crate::error::Chain`] or anyhow's
    /// `{:#}` ("cannot load the calibration: cannot read x.ron: No such file or directory
    /// (os error 2)").
    #[error("cannot load the calibration")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why it could not be read.
        #[source]
        source: ReadError,
    },
    /// The file is not a valid RON `Calibration(...)`.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected.
        message: String,
    },
    /// A calibration used on frames of another aspect ratio.
    #[error(
        "the frames are {}×{} but the calibration is for {}×{}, another aspect ratio: a \
         calibration is used on frames of its own size or scaled to one of the same aspect \
         ratio; calibrate the camera at {}×{} or capture at a size with the calibration's \
         aspect ratio",
        frame.0, frame.1, calibration.0, calibration.1, frame.0, frame.1
    )]
    FrameSize {
        /// The calibration's sensor size.
        calibration: (u32, u32),
        /// The frames' size.
        frame: (u32, u32),
    },
    /// A calibration named by a recording ([`resolve_reference`]) is in none of the
    /// places looked.
    #[error("{}", reference::not_found_message(reference, recording, looked))]
    ReferenceNotFound {
        /// The reference as the recording stores it.
        reference: String,
        /// The recording.
        recording: PathBuf,
        /// Every place looked, each with why it was looked at.
        looked: Vec<String>,
    },
    /// A field parses but its value is invalid.
    #[error("{}:{line}: field `{field}`: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the field (0 if it could not be found).
        line: usize,
        /// The field.
        field: &'static str,
        /// What is wrong and what to do.
        message: String,
    },
}

impl Calibration {
    /// Read and validate a calibration file.
    pub fn load(path: &Path) -> Result<Calibration, CalibError> {
        let text = read_text_limited(path, TEXT_FILE_LIMIT).map_err(|source| CalibError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_ron(&text, path)
    }

    /// Parse and validate calibration text; `origin` names it in errors.
    pub fn from_ron(text: &str, origin: &Path) -> Result<Calibration, CalibError> {
        let file: CalibrationFile = ron::from_str(text).map_err(|e| {
            let (line, column, message) = parse_error_position(&e);
            CalibError::Parse {
                path: origin.to_path_buf(),
                line,
                column,
                message,
            }
        })?;
        Self::validate(file, text, origin)
    }

    /// Validate parsed values; `text` is searched for field positions.
    pub fn validate(
        file: CalibrationFile,
        text: &str,
        origin: &Path,
    ) -> Result<Calibration, CalibError> {
        let invalid = |field: &'static str, message: String| CalibError::Invalid {
            path: origin.to_path_buf(),
            line: field_position(text, field).map_or(0, |(line, _)| line),
            field,
            message,
        };
        let max = crate::remap::MAX_SIDE as u32;
        for (field, v) in [("width", file.width), ("height", file.height)] {
            if v == 0 || v > max {
                return Err(invalid(
                    field,
                    format!("{v} must be between 1 and {max} pixels"),
                ));
            }
        }
        let (w, h) = (f64::from(file.width), f64::from(file.height));
        if !(file.cx.is_finite() && file.cx > 0.0 && file.cx < w) {
            return Err(invalid(
                "cx",
                format!(
                    "optical centre x = {} must lie inside the image (0, {w})",
                    crate::model::fmt_number(file.cx)
                ),
            ));
        }
        if !(file.cy.is_finite() && file.cy > 0.0 && file.cy < h) {
            return Err(invalid(
                "cy",
                format!(
                    "optical centre y = {} must lie inside the image (0, {h})",
                    crate::model::fmt_number(file.cy)
                ),
            ));
        }
        let rmax_limit = MAX_RMAX_PER_SIDE * w.max(h);
        if !(file.rmax_px.is_finite() && file.rmax_px >= MIN_RMAX_PX && file.rmax_px <= rmax_limit)
        {
            return Err(invalid(
                "rmax_px",
                format!(
                    "{} must be the image height of θmax in pixels, between {MIN_RMAX_PX} and \
                     {rmax_limit} ({MAX_RMAX_PER_SIDE} × the sensor's larger side)",
                    crate::model::fmt_number(file.rmax_px)
                ),
            ));
        }
        let a = file.pixel_aspect;
        if !(a.is_finite() && (0.1..=10.0).contains(&a)) {
            return Err(invalid(
                "pixel_aspect",
                format!(
                    "{} must be a pixel width / height ratio in [0.1, 10]",
                    crate::model::fmt_number(a)
                ),
            ));
        }
        if !(file.theta_max_deg.is_finite()
            && file.theta_max_deg > 0.0
            && file.theta_max_deg < 90.0)
        {
            return Err(invalid(
                "theta_max_deg",
                format!(
                    "{}° must satisfy 0° < θmax < 90°",
                    crate::model::fmt_number(file.theta_max_deg)
                ),
            ));
        }
        let lens = WafLens::new(file.a, file.theta_max_deg.to_radians()).map_err(|e| {
            let field = match &e {
                ModelError::InvalidParameter {
                    param: "theta_max", ..
                } => "theta_max_deg",
                _ => "a",
            };
            invalid(field, e.to_string())
        })?;
        let r_max = lens.r_max();
        if (r_max - 1.0).abs() > R_MAX_TOLERANCE {
            return Err(invalid(
                "a",
                format!(
                    "r(θmax) = a0·θmax³ + a1·θmax² + a2·θmax = {} but must be 1 (within \
                     {R_MAX_TOLERANCE}): `a` is normalised so that rmax_px is the image height \
                     of θmax; divide a by {} or correct rmax_px",
                    crate::model::fmt_number(r_max),
                    crate::model::fmt_number(r_max)
                ),
            ));
        }
        let camera = Camera::new(
            Lens::Waf(lens.clone()),
            (file.width as usize, file.height as usize),
            DVec2::new(file.cx, file.cy),
            file.rmax_px,
            file.pixel_aspect,
        )
        .map_err(|e| invalid("rmax_px", e.to_string()))?;
        Ok(Calibration { file, lens, camera })
    }

    /// A fit's result as a calibration of a `width × height` sensor, validated by the rules
    /// a file is held to: `rmax_px = r_px(θmax)` and `a = (k3, k2, k1) / rmax_px`.
    pub fn from_intrinsics(
        intrinsics: &WafIntrinsics,
        (width, height): (u32, u32),
        description: &str,
    ) -> Result<Calibration, CalibError> {
        let rmax_px = intrinsics.rmax_px();
        let [k1, k2, k3] = intrinsics.k;
        let file = CalibrationFile {
            description: description.to_string(),
            width,
            height,
            cx: intrinsics.cx,
            cy: intrinsics.cy,
            rmax_px,
            theta_max_deg: intrinsics.theta_max.to_degrees(),
            a: [k3, k2, k1].map(|k| k / rmax_px),
            pixel_aspect: intrinsics.pixel_aspect,
            fit: None,
        };
        let origin = PathBuf::from(format!("<fit: {description}>"));
        Self::validate(file, "", &origin)
    }

    /// The same calibration with its fit's quality figures (informative: they change
    /// nothing the views use).
    pub fn with_fit_quality(mut self, quality: FitQuality) -> Calibration {
        self.file.fit = Some(quality);
        self
    }

    /// The file's text (RON), as [`Calibration::load`] reads it back: every number in
    /// full precision.
    pub fn to_ron(&self) -> String {
        let config = ron::ser::PrettyConfig::new()
            .depth_limit(3)
            .struct_names(true);
        let body = ron::ser::to_string_pretty(&self.file, config)
            .unwrap_or_else(|e| format!("// cannot serialise the calibration: {e}"));
        format!(
            "// fovea calibration: the WAF camera model r_px = rmax_px · (a0 θ³ + a1 θ² + a2 θ)\n\
             // (θ in radians) about the optical centre (cx, cy); see `fovea calibrate --check`.\n{body}\n"
        )
    }

    /// The values as written.
    pub fn file(&self) -> &CalibrationFile {
        &self.file
    }

    /// The lens polynomial (validated strictly increasing on `[0, θmax]`, r(θmax) = 1).
    pub fn lens(&self) -> &WafLens {
        &self.lens
    }

    /// The camera this calibration describes.
    pub fn camera(&self) -> Camera {
        self.camera.clone()
    }

    /// The calibration for frames of `width × height`: the one rule of the crate.
    ///
    /// - The calibration's own size: itself.
    /// - The same aspect ratio (`width · cal_height = height · cal_width`, exactly, in
    ///   integers): the same lens on the sensor scaled by `width / cal_width` — the optical
    ///   centre and `rmax_px` are scaled, the polynomial and pixel aspect kept (a binned or
    ///   scaled readout of the calibrated sensor).
    /// - Another aspect ratio: [`CalibError::FrameSize`] naming both sizes. Such frames
    ///   are a crop or a different sensor mode, which a scale cannot describe.
    pub fn for_frame(&self, width: u32, height: u32) -> Result<Calibration, CalibError> {
        let (cw, ch) = self.size();
        if (cw, ch) == (width, height) {
            return Ok(self.clone());
        }
        if u64::from(width) * u64::from(ch) != u64::from(height) * u64::from(cw) {
            return Err(CalibError::FrameSize {
                calibration: (cw, ch),
                frame: (width, height),
            });
        }
        let scale = f64::from(width) / f64::from(cw);
        let mut file = self.file.clone();
        file.width = width;
        file.height = height;
        file.cx *= scale;
        file.cy *= scale;
        file.rmax_px *= scale;
        let origin = PathBuf::from(format!(
            "<calibration \"{}\" scaled from {cw}×{ch} to {width}×{height}>",
            self.file.description
        ));
        Self::validate(file, "", &origin)
    }

    /// The sensor size.
    pub fn size(&self) -> (u32, u32) {
        (self.file.width, self.file.height)
    }

    /// The WAF lens's central magnification over the fish-eye's, `a2 · θmax` (the fish-eye
    /// of the same field has `r′(0) = 1/θmax`).
    pub fn central_gain_over_fisheye(&self) -> f64 {
        self.file.a[2] * self.lens.theta_max()
    }
}

fn one() -> f64 {
    1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../calib/example-waf.ron");

    #[test]
    fn example_loads_and_is_a_waf_lens() {
        let c = Calibration::from_ron(EXAMPLE, Path::new("example-waf.ron")).unwrap();
        assert!((c.lens.r_max() - 1.0).abs() < 1e-3);
        assert!(c.central_gain_over_fisheye() > 1.5);
        assert!(c.file.description.contains("ynthetic"));
    }

    #[test]
    fn folding_polynomial_names_line_and_field() {
        let bad = EXAMPLE.replace("a: (0.2646, -1.2751, 2.0)", "a: (0.2646, -2.5, 2.0)");
        let e = Calibration::from_ron(&bad, Path::new("bad.ron")).unwrap_err();
        let line = EXAMPLE
            .lines()
            .position(|l| l.trim_start().starts_with("a:"))
            .unwrap()
            + 1;
        match &e {
            CalibError::Invalid { line: l, field, .. } => {
                assert_eq!((*l, *field), (line, "a"));
            }
            other => panic!("unexpected {other}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("bad.ron") && msg.contains("folds"), "{msg}");
    }

    #[test]
    fn centre_outside_and_unknown_field_are_errors() {
        let bad = EXAMPLE.replace("cx: 640.0", "cx: 1400.0");
        let e = Calibration::from_ron(&bad, Path::new("c.ron")).unwrap_err();
        assert!(matches!(e, CalibError::Invalid { field: "cx", line, .. } if line > 0));
        let bad = EXAMPLE.replace("cx: 640.0", "cx: 640.0, cz: 1.0");
        let e = Calibration::from_ron(&bad, Path::new("c.ron")).unwrap_err();
        assert!(
            matches!(e, CalibError::Parse { line, .. } if line > 0),
            "{e}"
        );
        assert!(e.to_string().contains("cz"), "{e}");
    }

    #[test]
    fn scaling_keeps_the_lens() {
        let c = Calibration::from_ron(EXAMPLE, Path::new("x")).unwrap();
        let s = c.for_frame(640, 480).unwrap();
        assert_eq!(s.file.cx, c.file.cx / 2.0);
        assert_eq!(s.file.rmax_px, c.file.rmax_px / 2.0);
        assert_eq!(s.file.pixel_aspect, c.file.pixel_aspect);
        assert_eq!(c.for_frame(1280, 960).unwrap(), c);
        // Another aspect ratio: both sizes named, no silent stretch.
        let e = c.for_frame(640, 360).unwrap_err();
        assert!(matches!(
            e,
            CalibError::FrameSize {
                calibration: (1280, 960),
                frame: (640, 360)
            }
        ));
        let msg = e.to_string();
        assert!(msg.contains("640×360") && msg.contains("1280×960"), "{msg}");
    }

    fn invalid_field(text: &str) -> (&'static str, String) {
        match Calibration::from_ron(text, Path::new("bad.ron")) {
            Err(e @ CalibError::Invalid { field, line, .. }) => {
                assert!(line > 0, "{e}");
                (field, e.to_string())
            }
            Err(e) => panic!("unexpected {e}"),
            Ok(_) => panic!("accepted {text}"),
        }
    }

    // Issue 16 item 12: each of these was accepted before r(θmax) = 1 and the rmax_px
    // bounds were checked.
    #[test]
    fn polynomial_contradicting_rmax_is_rejected() {
        for a in [
            "a: (0, 0, 100)",
            "a: (0.2646, -1.2751, 2.1)",
            "a: (0, 0, 1e90)",
        ] {
            let (field, msg) = invalid_field(&EXAMPLE.replace("a: (0.2646, -1.2751, 2.0)", a));
            assert_eq!(field, "a", "{msg}");
            assert!(msg.contains("must be 1"), "{msg}");
        }
        // Beyond what r′ can be evaluated for: the coefficient limit, and no 309-digit
        // decimal in the message.
        let (field, msg) =
            invalid_field(&EXAMPLE.replace("a: (0.2646, -1.2751, 2.0)", "a: (0, 0, 1e308)"));
        assert_eq!(field, "a", "{msg}");
        assert!(msg.len() < 400 && msg.contains("1e308"), "{msg}");
    }

    #[test]
    fn absurd_rmax_is_rejected() {
        for r in [
            "rmax_px: 1e-300",
            "rmax_px: 0.5",
            "rmax_px: 1e300",
            "rmax_px: 5121.0",
        ] {
            let (field, msg) = invalid_field(&EXAMPLE.replace("rmax_px: 470.0", r));
            assert_eq!(field, "rmax_px", "{msg}");
        }
    }

    #[test]
    fn a_fit_result_becomes_a_validated_calibration() {
        let c = Calibration::from_ron(EXAMPLE, Path::new("x")).unwrap();
        let k = c.camera().waf_intrinsics().unwrap();
        let back = Calibration::from_intrinsics(&k, c.size(), "refit").unwrap();
        assert!((back.file.rmax_px - c.file.rmax_px * c.lens.r_max()).abs() < 1e-9);
        for (a, b) in back.file.a.iter().zip(&c.file.a) {
            assert!((a / b - 1.0).abs() < R_MAX_TOLERANCE);
        }
        // A folded trial step is refused when it becomes a calibration.
        let folded = WafIntrinsics {
            k: [k.k[0], -4.0 * k.k[0], k.k[2]],
            ..k
        };
        assert!(Calibration::from_intrinsics(&folded, c.size(), "folded").is_err());
    }
}
