//! The calibration file: a WAF camera's sensor, optical centre and lens polynomial.
//!
//! This module loads and validates calibration files only; target detection and the fit
//! that produces them come later. A file is RON with unknown fields rejected:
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
//! Every error names the file, the line and the field: syntax errors carry RON's position;
//! a value that parses but is invalid (a folding polynomial, a centre off the sensor)
//! is reported at the line where its field is written.

use crate::model::{Lens, ModelError, RadialLens, WafLens};
use crate::view::Camera;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
}

/// A validated calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The values as written.
    pub file: CalibrationFile,
    /// The lens polynomial (validated strictly increasing on `[0, θmax]`).
    pub lens: WafLens,
}

/// Why a calibration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file could not be read.
    #[error("cannot read calibration {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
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
        let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_ron(&text, path)
    }

    /// Parse and validate calibration text; `origin` names it in errors.
    pub fn from_ron(text: &str, origin: &Path) -> Result<Calibration, CalibError> {
        let file: CalibrationFile = ron::from_str(text).map_err(|e| CalibError::Parse {
            path: origin.to_path_buf(),
            line: e.position.line,
            column: e.position.col,
            message: e.code.to_string(),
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
            line: field_line(text, field),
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
                    file.cx
                ),
            ));
        }
        if !(file.cy.is_finite() && file.cy > 0.0 && file.cy < h) {
            return Err(invalid(
                "cy",
                format!(
                    "optical centre y = {} must lie inside the image (0, {h})",
                    file.cy
                ),
            ));
        }
        if !(file.rmax_px.is_finite() && file.rmax_px > 0.0 && file.rmax_px <= 4.0 * w.max(h)) {
            return Err(invalid(
                "rmax_px",
                format!(
                    "{} must be a positive number of pixels (at most 4 × the sensor's larger side)",
                    file.rmax_px
                ),
            ));
        }
        let a = file.pixel_aspect;
        if !(a.is_finite() && (0.1..=10.0).contains(&a)) {
            return Err(invalid(
                "pixel_aspect",
                format!("{a} must be a pixel width / height ratio in [0.1, 10]"),
            ));
        }
        if !(file.theta_max_deg.is_finite()
            && file.theta_max_deg > 0.0
            && file.theta_max_deg < 90.0)
        {
            return Err(invalid(
                "theta_max_deg",
                format!("{}° must satisfy 0° < θmax < 90°", file.theta_max_deg),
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
        Ok(Calibration { file, lens })
    }

    /// The camera this calibration describes.
    pub fn camera(&self) -> Camera {
        Camera {
            lens: Lens::Waf(self.lens.clone()),
            width: self.file.width as usize,
            height: self.file.height as usize,
            cx: self.file.cx,
            cy: self.file.cy,
            rmax_px: self.file.rmax_px,
            pixel_aspect: self.file.pixel_aspect,
        }
    }

    /// The same lens on a sensor resized to `width × height` (centre and rmax scaled with
    /// the width), e.g. a 1280 × 960 calibration used on 640 × 480 frames.
    pub fn scaled_to(&self, width: u32, height: u32) -> Result<Calibration, CalibError> {
        let sx = f64::from(width) / f64::from(self.file.width);
        let sy = f64::from(height) / f64::from(self.file.height);
        let mut file = self.file.clone();
        file.width = width;
        file.height = height;
        file.cx *= sx;
        file.cy *= sy;
        file.rmax_px *= sx;
        if (sx - sy).abs() > 1e-12 {
            file.pixel_aspect *= sy / sx;
        }
        let origin = PathBuf::from(format!(
            "<{} scaled to {width}×{height}>",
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

/// The 1-based line where `field:` is first written in `text` (0 if it is not there).
fn field_line(text: &str, field: &str) -> usize {
    for (n, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(k) = rest.find(field) {
            let before = rest[..k].chars().next_back();
            let after = rest[k + field.len()..].trim_start();
            let ident = |c: char| c.is_alphanumeric() || c == '_';
            if !before.is_some_and(ident) && after.starts_with(':') {
                return n + 1;
            }
            rest = &rest[k + field.len()..];
        }
    }
    0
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
        let s = c.scaled_to(640, 480).unwrap();
        assert_eq!(s.file.cx, c.file.cx / 2.0);
        assert_eq!(s.file.rmax_px, c.file.rmax_px / 2.0);
        assert_eq!(s.file.pixel_aspect, c.file.pixel_aspect);
    }
}
