//! The daemon's configuration file (RON): its types, path resolution and the whole check
//! that `fovea daemon --check` and every reload run before anything is started or swapped.
//!
//! ```ron
//! DaemonConfig(
//!     log_level: "info",
//!     stats_interval_s: 5.0,
//!     cameras: [(
//!         name: "head",
//!         source: "v4l2:/dev/fovea-head",
//!         calibration: "head-waf.ron",            // beside this file
//!         record: Some((dir: "/var/lib/fovea/recordings", budget_mb: 8192)),
//!     )],
//! )
//! ```
//!
//! Unknown fields are errors with the file, line and column; a value out of range is an
//! error at the line where its field is written, naming the camera and the field. Relative
//! paths (calibration, views, replay and scene files, recording directory) resolve against
//! the config file's directory. The check loads every calibration and view set the config
//! names and builds each camera's views at its calibration's size, so a config that passes
//! starts (devices aside: a camera that is unplugged is retried, not a config error).

use super::DEFAULT_CONFIG;
use crate::calib::ron_error::field_position;
use crate::calib::{CalibError, Calibration};
use crate::config::{load_view_config, ConfigError};
use crate::io::{read_text_limited, TEXT_FILE_LIMIT};
use crate::pipeline::{ViewSet, ViewSetError, ViewSetOptions};
use crate::record::rolling::RollingConfig;
use crate::remap::{Interp, PixelKind};
use crate::source::{CaptureConfig, SourceError, SourceSpec};
use crate::view::ViewConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The daemon's configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "DaemonConfig")]
pub struct DaemonConfig {
    /// Log level: `error`, `warn`, `info` (default), `debug` or `trace`.
    #[serde(default = "default_log_level")]
    pub log_level: String,
    /// Seconds between statistics lines in the log and `STATUS=` updates (0.1..=3600).
    #[serde(default = "default_stats_interval")]
    pub stats_interval_s: f64,
    /// A camera that publishes no frame for this many seconds while its source is not
    /// reconnecting is wedged: the daemon stops sending `WATCHDOG=1` and systemd restarts
    /// it (0.5..=600).
    #[serde(default = "default_stall")]
    pub stall_timeout_s: f64,
    /// SIGTERM: the longest the pipelines may take to drain and finish their recordings
    /// before the daemon exits with an error (1..=600).
    #[serde(default = "default_stop_timeout")]
    pub stop_timeout_s: f64,
    /// Hold a CPU wake-up latency request of this many µs (Linux PM QoS,
    /// `/dev/cpu_dma_latency`; [`crate::cpu_latency`]) while the daemon runs: the host's
    /// idle cores stay in states that wake that fast (0: they poll), for lower latency at
    /// the cost of power. `None` (default): no request. 0..=1000000. Needs root or write
    /// access to the device; without it the daemon logs why and runs without. Read at
    /// start, like `network`.
    #[serde(default)]
    pub cpu_latency_us: Option<u32>,
    /// The cameras, each its own pipeline (a stereo head has two). At least one.
    pub cameras: Vec<CameraConfig>,
    /// Publishing over Zenoh (feature `zenoh`): one session for the daemon, listening on
    /// loopback unless the section says otherwise; every camera publishes its views,
    /// status, statistics and `info` under `fovea/<camera>/…` (README, "Publishing over
    /// Zenoh"). `None`: nothing leaves the process. Read at start: a reload that changes it
    /// is logged and takes effect at the next start.
    #[cfg(feature = "zenoh")]
    #[serde(default, skip_serializing)]
    pub network: Option<crate::net::config::NetConfig>,
    /// What each camera publishes when `network` is on.
    #[cfg(feature = "zenoh")]
    #[serde(default)]
    pub publish: crate::net::PublishOptions,
}

/// One camera: source, capture settings, calibration, views and sinks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// A plain name (letters, digits, `-`, `_`): logs, status, recording file names.
    pub name: String,
    /// `v4l2:/dev/videoN`, `v4l2:N`, `replay:FILE.mcap`, `sim:SCENE.ron` or `pattern:…`.
    pub source: SourceSpec,
    /// Format, size, rate, buffers and controls asked of a V4L2 camera.
    #[serde(default)]
    pub capture: CaptureConfig,
    /// The camera's calibration file (RON).
    pub calibration: PathBuf,
    /// A view set file (RON `ViewConfig`); `None`: the default five views.
    #[serde(default)]
    pub views: Option<PathBuf>,
    /// Sampling kernel: `nearest`, `bilinear`, `fixed` (default), `fixedN` or `area`.
    #[serde(default = "default_interp")]
    pub interp: String,
    /// Views in colour (Rgb8) instead of grey.
    #[serde(default)]
    pub colour: bool,
    /// A replay or scene source starts again at its end (a daemon runs until stopped).
    #[serde(default = "yes")]
    pub replay_loop: bool,
    /// A replay or scene source paced at its own frame rate like a camera (default), or as
    /// fast as the pipeline takes it (soak tests).
    #[serde(default = "yes")]
    pub realtime: bool,
    /// Rolling recording of the raw frames.
    #[serde(default)]
    pub record: Option<RollingConfig>,
    /// PNG snapshots of the views: for a look at what the camera sees, not a recording.
    #[serde(default)]
    pub snapshots: Option<SnapshotConfig>,
    /// The attention stage on one Polar or Rf view (`attention: Some((view: "polar"))`,
    /// settings in `config: (…)`): published with the views and drawn on `snapshots`
    /// (the rolling `record` does not carry it yet). A change restarts the camera.
    #[serde(default)]
    pub attention: Option<crate::pipeline::AttentionSpec>,
}

/// PNG snapshots of a camera's views (`snapshots: Some((dir: "/var/lib/fovea/snapshots",
/// every: 300))`): the views of every `every`-th frame as `DIR/VIEW-SEQUENCE.png`, each
/// written whole or not at all. Nothing deletes old ones: point `dir` at a place that is
/// cleaned (e.g. a tmpfs) or keep `every` large.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SnapshotConfig {
    /// Directory, created at start (relative to the config file's directory).
    pub dir: PathBuf,
    /// One frame in this many (by sequence number), 1..=1_000_000; default 300 (10 s at
    /// 30 fps).
    #[serde(default = "default_snapshot_every")]
    pub every: u64,
    /// Only these views; `None`: all of them.
    #[serde(default)]
    pub views: Option<Vec<String>>,
}

fn default_snapshot_every() -> u64 {
    300
}

fn default_log_level() -> String {
    "info".into()
}
fn default_stats_interval() -> f64 {
    5.0
}
fn default_stall() -> f64 {
    5.0
}
fn default_stop_timeout() -> f64 {
    10.0
}
fn default_interp() -> String {
    "fixed".into()
}
fn yes() -> bool {
    true
}

/// Why a daemon configuration is not usable. Each names the config file, and where it
/// can the line, the camera and the field.
#[derive(Debug, thiserror::Error)]
pub enum DaemonConfigError {
    /// The file could not be read or parsed (file:line:column).
    #[error(transparent)]
    Load(#[from] Box<ConfigError>),
    /// A value is out of range.
    #[error("{}{}: {field}: {problem}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The config file.
        path: PathBuf,
        /// Where the field is written, when it is.
        line: Option<usize>,
        /// The field, with its camera (`camera 'head': record.budget_mb`).
        field: String,
        /// What is wrong and what is expected.
        problem: String,
    },
    /// A camera's calibration does not load.
    #[error("{}: camera '{camera}': calibration", path.display())]
    Calibration {
        /// The config file.
        path: PathBuf,
        /// The camera.
        camera: String,
        /// Why (with the calibration file's name and line).
        #[source]
        source: Box<CalibError>,
    },
    /// A camera's view set does not load.
    #[error("{}: camera '{camera}': views", path.display())]
    Views {
        /// The config file.
        path: PathBuf,
        /// The camera.
        camera: String,
        /// Why (with the view file's name and line).
        #[source]
        source: Box<ConfigError>,
    },
    /// A camera's views cannot be built from its calibration.
    #[error("{}: camera '{camera}': its views do not work with its calibration", path.display())]
    ViewSet {
        /// The config file.
        path: PathBuf,
        /// The camera.
        camera: String,
        /// Why.
        #[source]
        source: Box<ViewSetError>,
    },
    /// A camera's source settings are invalid, or its recording or scene does not open.
    #[error("{}: camera '{camera}': source", path.display())]
    Source {
        /// The config file.
        path: PathBuf,
        /// The camera.
        camera: String,
        /// Why.
        #[source]
        source: Box<SourceError>,
    },
}

/// A camera of a checked configuration: its settings (paths resolved) and what they name,
/// loaded.
#[derive(Debug, Clone)]
pub struct CheckedCamera {
    /// The settings, every path resolved.
    pub config: CameraConfig,
    /// Its calibration, validated.
    pub calibration: Calibration,
    /// Its view set.
    pub views: ViewConfig,
    /// Its kernel and output.
    pub options: ViewSetOptions,
}

/// A configuration that passed [`check`]: ready to start or to swap in.
#[derive(Debug, Clone)]
pub struct CheckedConfig {
    /// The file it came from.
    pub path: PathBuf,
    /// The settings, every path resolved.
    pub config: DaemonConfig,
    /// Its cameras, loaded.
    pub cameras: Vec<CheckedCamera>,
}

impl CheckedConfig {
    /// The tracing level of `log_level` (checked to be one).
    pub fn log_level(&self) -> tracing::Level {
        parse_level(&self.config.log_level).unwrap_or(tracing::Level::INFO)
    }

    /// `stats_interval_s` as a duration.
    pub fn stats_interval(&self) -> Duration {
        Duration::from_secs_f64(self.config.stats_interval_s)
    }

    /// `stall_timeout_s` as a duration.
    pub fn stall_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.config.stall_timeout_s)
    }

    /// `stop_timeout_s` as a duration.
    pub fn stop_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.config.stop_timeout_s)
    }
}

/// A log level's name as a tracing level.
pub fn parse_level(name: &str) -> Option<tracing::Level> {
    Some(match name {
        "error" => tracing::Level::ERROR,
        "warn" => tracing::Level::WARN,
        "info" => tracing::Level::INFO,
        "debug" => tracing::Level::DEBUG,
        "trace" => tracing::Level::TRACE,
        _ => return None,
    })
}

/// Source overrides from the command line (`--source [CAMERA=]SPEC`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceOverride {
    /// The camera; `None`: the config's only camera.
    pub camera: Option<String>,
    /// Its new source (paths as given, relative to the working directory).
    pub source: SourceSpec,
}

impl std::str::FromStr for SourceOverride {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        // `NAME=SPEC`: a camera name holds no ':' and comes before the spec's kind.
        if let Some((name, spec)) = s.split_once('=') {
            if !name.contains(':') && valid_name(name) {
                return Ok(SourceOverride {
                    camera: Some(name.to_string()),
                    source: spec.parse()?,
                });
            }
        }
        Ok(SourceOverride {
            camera: None,
            source: s.parse()?,
        })
    }
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('-')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// Load `path` and check everything it names (see the module docs); `overrides` replace
/// cameras' sources first.
pub fn check(
    path: &Path,
    overrides: &[SourceOverride],
) -> Result<CheckedConfig, DaemonConfigError> {
    let text =
        read_text_limited(path, TEXT_FILE_LIMIT).map_err(|e| Box::new(ConfigError::from(e)))?;
    let mut config: DaemonConfig =
        crate::config::load_ron(path, "daemon config").map_err(Box::new)?;
    let base = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let at = |config: &DaemonConfig, camera: Option<usize>, field: &str, problem: String| {
        let name = camera.and_then(|i| config_name(config, i));
        DaemonConfigError::Invalid {
            path: path.to_path_buf(),
            line: locate(
                &text,
                name.as_deref(),
                field.rsplit('.').next().unwrap_or(field),
            ),
            field: match name {
                Some(n) => format!("camera '{n}': {field}"),
                None => field.to_string(),
            },
            problem,
        }
    };
    if parse_level(&config.log_level).is_none() {
        return Err(at(
            &config,
            None,
            "log_level",
            format!(
                "{:?} is not a level: expected error, warn, info, debug or trace",
                config.log_level
            ),
        ));
    }
    for (field, v, lo, hi) in [
        ("stats_interval_s", config.stats_interval_s, 0.1, 3600.0),
        ("stall_timeout_s", config.stall_timeout_s, 0.5, 600.0),
        ("stop_timeout_s", config.stop_timeout_s, 1.0, 600.0),
    ] {
        if !(v.is_finite() && (lo..=hi).contains(&v)) {
            return Err(at(
                &config,
                None,
                field,
                format!("{v} is out of range: expected {lo} to {hi} seconds"),
            ));
        }
    }
    if let Some(us) = config
        .cpu_latency_us
        .filter(|&us| us > crate::cpu_latency::MAX_US)
    {
        return Err(at(
            &config,
            None,
            "cpu_latency_us",
            format!(
                "{us} is out of range: expected 0 to {} µs",
                crate::cpu_latency::MAX_US
            ),
        ));
    }
    #[cfg(feature = "zenoh")]
    if let Some(problem) = network_problem(&config) {
        return Err(at(&config, None, &problem.0, problem.1));
    }
    if config.cameras.is_empty() {
        return Err(at(
            &config,
            None,
            "cameras",
            "no camera: give at least one".into(),
        ));
    }
    for (i, cam) in config.cameras.iter().enumerate() {
        if !valid_name(&cam.name) {
            return Err(at(
                &config,
                Some(i),
                "name",
                format!(
                    "{:?} is not a plain name: use letters, digits, '-' and '_' (at most 64)",
                    cam.name
                ),
            ));
        }
        if config.cameras[..i].iter().any(|c| c.name == cam.name) {
            return Err(at(
                &config,
                Some(i),
                "name",
                "is used by two cameras: give each its own".into(),
            ));
        }
    }
    for o in overrides {
        let i = match &o.camera {
            Some(name) => config.cameras.iter().position(|c| &c.name == name).ok_or_else(|| {
                at(
                    &config,
                    None,
                    "cameras",
                    format!(
                        "--source names camera '{name}', which the config does not have (it has {})",
                        names(&config)
                    ),
                )
            })?,
            None if config.cameras.len() == 1 => 0,
            None => {
                return Err(at(
                    &config,
                    None,
                    "cameras",
                    format!(
                        "--source without a camera name, and the config has {} cameras ({}): \
                         write --source CAMERA=SPEC",
                        config.cameras.len(),
                        names(&config)
                    ),
                ))
            }
        };
        // Given on the command line: relative to the working directory, not the config.
        config.cameras[i].source = absolute_source(&o.source);
    }
    let mut cameras = Vec::with_capacity(config.cameras.len());
    for cam in config.cameras.iter_mut() {
        resolve(cam, &base);
        let camera = cam.name.clone();
        let interp = Interp::parse(&cam.interp).ok_or_else(|| DaemonConfigError::Invalid {
            path: path.to_path_buf(),
            line: locate(&text, Some(&camera), "interp"),
            field: format!("camera '{camera}': interp"),
            problem: format!(
                "{:?}: expected nearest, bilinear, fixed, fixedN (N = 1..10) or area",
                cam.interp
            ),
        })?;
        if let Some(snap) = &cam.snapshots {
            if !(1..=1_000_000).contains(&snap.every) {
                return Err(DaemonConfigError::Invalid {
                    path: path.to_path_buf(),
                    line: locate(&text, Some(&camera), "every"),
                    field: format!("camera '{camera}': snapshots.every"),
                    problem: "must be 1 ..= 1000000 (one frame in this many)".into(),
                });
            }
        }
        if let Some(rec) = &cam.record {
            if let Err((field, expected)) = rec.check() {
                return Err(DaemonConfigError::Invalid {
                    path: path.to_path_buf(),
                    line: locate(&text, Some(&camera), field),
                    field: format!("camera '{camera}': record.{field}"),
                    problem: format!("must be {expected}"),
                });
            }
        }
        cam.capture
            .validate(&format!("camera '{camera}'"))
            .map_err(|source| DaemonConfigError::Source {
                path: path.to_path_buf(),
                camera: camera.clone(),
                source: Box::new(source),
            })?;
        check_source(&cam.source).map_err(|source| DaemonConfigError::Source {
            path: path.to_path_buf(),
            camera: camera.clone(),
            source: Box::new(source),
        })?;
        let calibration = Calibration::load(&cam.calibration).map_err(|source| {
            DaemonConfigError::Calibration {
                path: path.to_path_buf(),
                camera: camera.clone(),
                source: Box::new(source),
            }
        })?;
        let views = match &cam.views {
            Some(p) => load_view_config(p).map_err(|source| DaemonConfigError::Views {
                path: path.to_path_buf(),
                camera: camera.clone(),
                source: Box::new(source),
            })?,
            None => ViewConfig::default(),
        };
        let options = ViewSetOptions {
            interp,
            output: if cam.colour {
                PixelKind::Rgb8
            } else {
                PixelKind::Gray8
            },
            ..ViewSetOptions::default()
        };
        let (w, h) = (calibration.file().width, calibration.file().height);
        let set = ViewSet::build(&calibration, &views, w, h, options).map_err(|source| {
            DaemonConfigError::ViewSet {
                path: path.to_path_buf(),
                camera: camera.clone(),
                source: Box::new(source),
            }
        })?;
        if let Some(names) = cam.snapshots.as_ref().and_then(|s| s.views.as_ref()) {
            if let Some(unknown) = names.iter().find(|n| !set.contains(n)) {
                let known: Vec<&str> = set.names().collect();
                return Err(DaemonConfigError::Invalid {
                    path: path.to_path_buf(),
                    line: locate(&text, Some(&camera), "views"),
                    field: format!("camera '{camera}': snapshots.views"),
                    problem: format!(
                        "no view named {unknown:?} in the camera's view set ({})",
                        known.join(", ")
                    ),
                });
            }
        }
        if let Some(spec) = &cam.attention {
            match set.with_attention(spec) {
                Ok(_) => {}
                Err(ViewSetError::AttentionView { view, available }) => {
                    return Err(DaemonConfigError::Invalid {
                        path: path.to_path_buf(),
                        line: locate(&text, Some(&camera), "attention"),
                        field: format!("camera '{camera}': attention.view"),
                        problem: format!(
                            "no view named {view:?} in the camera's view set ({})",
                            available.join(", ")
                        ),
                    });
                }
                Err(source) => {
                    return Err(DaemonConfigError::ViewSet {
                        path: path.to_path_buf(),
                        camera: camera.clone(),
                        source: Box::new(source),
                    })
                }
            }
        }
        cameras.push(CheckedCamera {
            config: cam.clone(),
            calibration,
            views,
            options,
        });
    }
    Ok(CheckedConfig {
        path: path.to_path_buf(),
        config,
        cameras,
    })
}

/// What is wrong with the `network` and `publish` sections, as (field, problem).
#[cfg(feature = "zenoh")]
fn network_problem(config: &DaemonConfig) -> Option<(String, String)> {
    if let Some((field, problem)) = config.publish.problem() {
        return Some((format!("publish.{field}"), problem));
    }
    let net = config.network.as_ref()?;
    match net.zenoh_config() {
        Ok(_) => None,
        Err(e) => Some(("network".into(), crate::error::Chain(&e).to_string())),
    }
}

/// The config file the daemon reads when none is given.
pub fn default_config_path() -> PathBuf {
    PathBuf::from(DEFAULT_CONFIG)
}

fn config_name(config: &DaemonConfig, i: usize) -> Option<String> {
    config.cameras.get(i).map(|c| c.name.clone())
}

fn names(config: &DaemonConfig) -> String {
    config
        .cameras
        .iter()
        .map(|c| c.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The line of `field:` in the camera named `camera` (the first after its name), or in the
/// whole file.
fn locate(text: &str, camera: Option<&str>, field: &str) -> Option<usize> {
    let (skip, tail) = match camera {
        Some(name) => {
            let quoted = format!("\"{name}\"");
            let at = text.find(&quoted)?;
            let line_start = text[..at].rfind('\n').map_or(0, |n| n + 1);
            (text[..line_start].lines().count(), &text[line_start..])
        }
        None => (0, text),
    };
    field_position(tail, field).map(|(line, _)| skip + line)
}

fn resolve_path(p: &Path, base: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn absolute_source(spec: &SourceSpec) -> SourceSpec {
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    resolve_source(spec, &cwd)
}

fn resolve_source(spec: &SourceSpec, base: &Path) -> SourceSpec {
    match spec {
        SourceSpec::Replay(p) => SourceSpec::Replay(resolve_path(p, base)),
        SourceSpec::Sim(p) => SourceSpec::Sim(resolve_path(p, base)),
        other => other.clone(),
    }
}

fn resolve(cam: &mut CameraConfig, base: &Path) {
    cam.source = resolve_source(&cam.source, base);
    cam.calibration = resolve_path(&cam.calibration, base);
    if let Some(v) = &cam.views {
        cam.views = Some(resolve_path(v, base));
    }
    if let Some(rec) = &mut cam.record {
        rec.dir = resolve_path(&rec.dir, base);
    }
    if let Some(snap) = &mut cam.snapshots {
        snap.dir = resolve_path(&snap.dir, base);
    }
}

/// Files a source names must exist and open (a recording's header is read; a V4L2
/// device is not touched: the running daemon may hold it, and an unplugged camera is
/// retried at run time, not a config error).
fn check_source(spec: &SourceSpec) -> Result<(), SourceError> {
    match spec {
        SourceSpec::Replay(p) => {
            crate::source::replay::ReplaySource::open(p, Default::default()).map(|_| ())
        }
        SourceSpec::Sim(_) | SourceSpec::Pattern(_) => {
            crate::source::open(spec, &Default::default()).map(|_| ())
        }
        SourceSpec::V4l2(_) | SourceSpec::Libcamera(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_parse_with_and_without_a_camera() {
        let o: SourceOverride = "left=replay:a.mcap".parse().unwrap();
        assert_eq!(o.camera.as_deref(), Some("left"));
        let o: SourceOverride = "replay:a=b.mcap".parse().unwrap();
        assert_eq!(o.camera, None);
        assert_eq!(o.source, SourceSpec::Replay("a=b.mcap".into()));
    }

    #[test]
    fn fields_are_located_in_their_camera() {
        let text = "(\n cameras: [\n  (name: \"a\",\n   interp: \"x\"),\n  (name: \"b\",\n   interp: \"y\"),\n ])";
        assert_eq!(locate(text, Some("b"), "interp"), Some(6));
        assert_eq!(locate(text, Some("a"), "interp"), Some(4));
        assert_eq!(locate(text, None, "cameras"), Some(2));
    }
}
