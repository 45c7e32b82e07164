//! # fovea: a driver for wide-angle foveated cameras
//!
//! A conventional camera behind a wide-angle foveated (WAF) lens sees 120° at once with
//! high resolution only in the centre. fovea inverts the calibrated lens polynomial into
//! the AdWAF model of Shimizu, *Wide-Angle Foveation for All-Purpose Use*, and produces
//! fovea (planar Cartesian), para-fovea (log-polar) and polar views from it.
//!
//! # Embedding: start with [`pipeline`]
//! A program that wants views from a camera builds a [`pipeline::Pipeline`]: a source (a
//! V4L2 camera, a recording, a simulated scene), a calibration and a view set in; a capture
//! thread, a processing thread and one bounded channel per subscriber out. Subscribers
//! receive every view as an immutable, shared [`pipeline::ViewFrame`] and status events;
//! a slow one loses its oldest frames, never stalls the camera.
//!
//! ```
//! use fovea::calib::Calibration;
//! use fovea::config::select_views;
//! use fovea::pipeline::{Event, Pipeline, Status};
//! use fovea::source::SourceSpec;
//! use fovea::view::ViewConfig;
//! use std::time::Duration;
//!
//! // A test pattern stands in for the camera here; a real one is "v4l2:/dev/video0".
//! let source: SourceSpec = "pattern:YUYV:640x480@30".parse()?;
//! let calibration = Calibration::load("calib/example-waf.ron".as_ref())?;
//! let views = select_views(&ViewConfig::default(), &["fovea", "polar"])?;
//! let builder = Pipeline::builder()
//!     .source(source, Default::default())
//!     .calibration(calibration)
//!     .views(views)
//!     .lossless(true) // a test: every frame, none dropped
//!     .max_frames(3);
//! // Subscribed before the start, so no frame is missed.
//! let fovea_views = builder.subscribe(Some(&["fovea"]), 8);
//! let pipeline = builder.start()?;
//! let mut seen = 0;
//! while let Some(event) = fovea_views.recv_timeout(Duration::from_secs(10)) {
//!     match event {
//!         Event::Frame(view) => {
//!             assert_eq!(&*view.view, "fovea");
//!             seen += 1;
//!         }
//!         Event::Status(Status::Stopped) => break,
//!         Event::Attention(_) | Event::Status(_) => {}
//!     }
//! }
//! let stats = pipeline.stop();
//! assert_eq!(seen, 3, "{}", stats.line());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A crate that embeds the driver depends on it without the command line:
//! `fovea = { version = "0.1", default-features = false, features = ["v4l2"] }` (see the
//! README's "Embedding the library" for every feature). With feature `libcamera`, each
//! libcamera camera runs in a worker process that is the program itself re-executed: call
//! [`source::libcamera::run_worker_if_requested`] first thing in `main` (or set
//! `FOVEA_LIBCAMERA_WORKER` to the `fovea` binary).
//!
//! # Modules
//! From the bottom (pure maths, no I/O) up (threads, files, devices):
//! - [`model`]: every lens model of the paper (AdWAF, LP, fish-eye, pinhole, WAF
//!   polynomial, K lens, log-polar chip RF grids) behind one trait,
//!   [`model::RadialLens`]. Pure maths, `f64`, no I/O.
//! - [`remap`]: LUTs built once from any output→input map, and the per-frame kernels
//!   (nearest, `f32` and fixed-point bilinear, area/RF averaging) writing into buffers the
//!   caller owns; the `f64` reference and error metrics. No I/O.
//! - [`view`]: the AdWAF views (whole, fovea, para-fovea, polar, RF chip) as `ViewSpec`s
//!   bound to an input camera. No I/O (configuration arrives as text or values).
//! - [`calib`]: the calibration file (RON): sensor, optical centre, WAF polynomial;
//!   loading and validation with file/line/field errors.
//! - [`frame`]: [`frame::Frame`] (bytes in a pooled buffer, driver sequence and
//!   timestamp), pixel formats, and decoders to Gray8 / Rgb8 into caller-owned buffers.
//! - [`source`]: the [`source::FrameSource`] trait every frame comes through — V4L2
//!   cameras, recordings ([`source::replay::ReplaySource`]), simulated scenes and test
//!   patterns.
//! - [`record`]: MCAP recordings with Foxglove image schemas; a reader that survives
//!   truncated and corrupt files.
//! - [`sim`]: scenes, camera motion, exact rendering of targets, the ground truth of
//!   simulated recordings ([`sim::GroundTruth`]) and the paper's optical-flow study.
//! - [`attention`]: peripheral motion detection on the polar / RF views — the camera's
//!   rotation and forward motion removed, motion events and one attention point per frame.
//! - [`pipeline`]: the main entry point for embedding (above).
//! - [`config`]: configuration files as library API — view sets, capture settings, any
//!   RON config — and the choice of views by name (`--views whole,fovea`).
//! - [`daemon`] (feature `daemon`): `fovea daemon` as a library — the config file and its
//!   check, one supervised pipeline per camera, reload, rolling recording, systemd's
//!   notify protocol and watchdog.
//! - [`data`]: bundled data (`calib/`, `recordings/`) found at run time:
//!   `$FOVEA_DATA_DIR`, beside the executable, the source tree, the system data
//!   directories; never a path compiled in.
//! - [`io`]: bounded reads of text files ([`io::read_text_limited`]): no path, not even
//!   `/dev/zero`, makes a loader read without limit.
//! - [`error`]: [`error::Chain`] prints an error with each cause once.
//!
//! # The maths on its own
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

pub mod attention;
pub mod bench;
pub mod calib;
pub mod config;
pub mod cpu_latency;
#[cfg(feature = "daemon")]
pub mod daemon;
pub mod data;
pub mod error;
pub mod frame;
pub mod io;
pub mod model;
#[cfg(feature = "zenoh")]
pub mod net;
pub mod pipeline;
pub mod record;
pub mod remap;
pub mod sim;
pub mod source;
pub mod view;
