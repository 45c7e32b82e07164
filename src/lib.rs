//! # fovea: a driver for wide-angle foveated cameras
//!
//! A conventional camera behind a wide-angle foveated (WAF) lens sees 120° at once with
//! high resolution only in the centre. fovea inverts the calibrated lens polynomial into
//! the AdWAF model of Shimizu, *Wide-Angle Foveation for All-Purpose Use*, and produces
//! fovea (planar Cartesian), para-fovea (log-polar) and polar views from it.
//!
//! # Brief overview
//! - [`model`]: every lens model of the paper (AdWAF, LP, fish-eye, pinhole, WAF
//!   polynomial, K lens, log-polar chip RF grids) behind one trait,
//!   [`model::RadialLens`]. Pure maths, `f64`, no I/O.
//! - [`sim`]: simulated cameras, camera motion, exact rendering of targets and the paper's
//!   optical-flow study.
//! - [`frame`]: [`frame::Frame`] (bytes in a pooled buffer, driver sequence and
//!   timestamp), pixel formats, and decoders to Gray8 / Rgb8 into caller-owned buffers.
//! - [`source`]: the [`source::FrameSource`] trait every frame comes through — V4L2
//!   cameras, recordings ([`source::replay::ReplaySource`]) and test patterns.
//! - [`record`]: MCAP recordings with Foxglove image schemas; a reader that survives
//!   truncated and corrupt files.
//! - [`calib`]: the calibration file (RON): sensor, optical centre, WAF polynomial;
//!   loading and validation with file/line/field errors.
//! - [`remap`]: LUTs built once from any output→input map, and the per-frame kernels
//!   (nearest, `f32` and fixed-point bilinear, area/RF averaging) writing into buffers the
//!   caller owns; the `f64` reference and error metrics.
//! - [`view`]: the AdWAF views (whole, fovea, para-fovea, polar, RF chip) as `ViewSpec`s
//!   bound to an input camera.
//!
//! ```
//! use fovea::model::{AdWaf, RadialLens, WafLens};
//!
//! // The paper's AdWAF boundaries and a WAF lens polynomial (θ in radians).
//! let adwaf = AdWaf::from_degrees(9.826, 19.107, 34.715, 60.0, [1.0; 4])?;
//! let waf = WafLens::new([0.2646, -1.2751, 2.0], 60f64.to_radians())?;
//!
//! // Where does the AdWAF image height 0.5 come from in the WAF lens's image?
//! let theta = adwaf.theta(0.5)?;
//! let r_input = waf.r(theta)?;
//! assert!((waf.theta(r_input)? - theta).abs() < 1e-12);
//! # Ok::<(), fovea::model::ModelError>(())
//! ```
#![warn(missing_docs)]
// Library code reports errors; it does not unwrap (tests may).
#![warn(clippy::unwrap_used)]

pub mod bench;
pub mod calib;
pub mod frame;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod remap;
pub mod sim;
pub mod source;
pub mod view;
