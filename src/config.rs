//! Configuration files as library API: view sets, capture settings, any RON config, and
//! the choice of views by name.
//!
//! The command line is one user of these loaders; a daemon, a test or another program
//! loads the same files through the same functions and gets the same errors: the file,
//! the 1-based line and column, and what the parser expected. Every file is read through
//! [`crate::io::read_text_limited`] with [`crate::io::TEXT_FILE_LIMIT`], so a path naming
//! `/dev/zero` or a huge file is refused instead of read until memory runs out.
//!
//! This module reads files and parses them; it does not open devices or start threads.
//! The maths modules (`view`, `model`, `remap`) stay free of I/O: they take the parsed
//! values ([`view::parse_config`](crate::view::parse_config) takes text).
//!
//! ```
//! use fovea::config::select_views;
//! use fovea::view::ViewConfig;
//!
//! // `--views fovea,polar` on the default view set.
//! let picked = select_views(&ViewConfig::default(), &["fovea", "polar"])?;
//! assert_eq!(picked.views.len(), 2);
//! // An unknown name is an error that lists the names there are.
//! let err = select_views(&ViewConfig::default(), &["whole", "nope"]).unwrap_err();
//! assert!(err.to_string().contains("whole, fovea, parafovea, polar, rf"), "{err}");
//! # Ok::<(), fovea::config::ConfigError>(())
//! ```

use crate::io::{read_text_limited, ReadError, TEXT_FILE_LIMIT};
use crate::source::v4l2::CaptureConfig;
use crate::view::{parse_config, ViewConfig, ViewError};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// Why a configuration file could not be loaded, or a view selection is invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (missing, too large, not text).
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The file is not valid RON for what it should hold (syntax, an unknown or missing
    /// field, a wrong type).
    #[error("{}:{line}:{column}: {message} (in a {what})", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the file should hold (`view set`, `capture config`).
        what: &'static str,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected.
        message: String,
    },
    /// The view set parsed but is not valid.
    #[error("view set {}", path.display())]
    View {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: ViewError,
    },
    /// A view was selected by a name the view set does not have.
    #[error("no view named '{name}': the view set has {}", known.join(", "))]
    UnknownView {
        /// The name asked for.
        name: String,
        /// The names the view set has, in order.
        known: Vec<String>,
    },
    /// A view was selected twice (its outputs would overwrite each other).
    #[error("view '{name}' is selected twice")]
    DuplicateView {
        /// The name.
        name: String,
    },
    /// The selection names no view.
    #[error("no view selected: name at least one of {}", known.join(", "))]
    NoViews {
        /// The names the view set has, in order.
        known: Vec<String>,
    },
}

/// Load any RON configuration type from `path` (unknown fields are errors when the type
/// says `deny_unknown_fields`, as fovea's config types do). `what` names the content in
/// errors (`"capture config"`).
pub fn load_ron<T: DeserializeOwned>(path: &Path, what: &'static str) -> Result<T, ConfigError> {
    let text = read_text_limited(path, TEXT_FILE_LIMIT)?;
    ron::from_str(&text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        what,
        line: e.position.line,
        column: e.position.col,
        message: e.code.to_string(),
    })
}

/// Load a view set (`ViewConfig(views: [...])`, the file `--views` and `--config` take).
pub fn load_view_config(path: &Path) -> Result<ViewConfig, ConfigError> {
    let text = read_text_limited(path, TEXT_FILE_LIMIT)?;
    parse_config(&text).map_err(|e| match e {
        ViewError::Parse {
            line,
            column,
            message,
        } => ConfigError::Parse {
            path: path.to_path_buf(),
            what: "view set",
            line,
            column,
            message,
        },
        source => ConfigError::View {
            path: path.to_path_buf(),
            source,
        },
    })
}

/// Load capture settings (`CaptureConfig(...)`: format, size, fps, buffers, controls).
pub fn load_capture_config(path: &Path) -> Result<CaptureConfig, ConfigError> {
    load_ron(path, "capture config")
}

/// The views of `config` named in `names`, in the order given (`--views fovea,polar`).
///
/// Every name must be a view of `config` and appear once; an empty selection is an
/// error. The errors list the names `config` has.
pub fn select_views<S: AsRef<str>>(
    config: &ViewConfig,
    names: &[S],
) -> Result<ViewConfig, ConfigError> {
    let known = || config.views.iter().map(|v| v.name().to_string()).collect();
    if names.is_empty() {
        return Err(ConfigError::NoViews { known: known() });
    }
    let mut views = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let name = name.as_ref();
        if names[..i].iter().any(|n| n.as_ref() == name) {
            return Err(ConfigError::DuplicateView { name: name.into() });
        }
        let Some(spec) = config.views.iter().find(|v| v.name() == name) else {
            return Err(ConfigError::UnknownView {
                name: name.into(),
                known: known(),
            });
        };
        views.push(spec.clone());
    }
    Ok(ViewConfig { views })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn file(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    #[test]
    fn selection_keeps_the_order_given() {
        let picked = select_views(&ViewConfig::default(), &["polar", "whole"]).unwrap();
        let names: Vec<&str> = picked.views.iter().map(|v| v.name()).collect();
        assert_eq!(names, ["polar", "whole"]);
    }

    #[test]
    fn an_unknown_name_is_an_error_listing_the_known_ones() {
        let err = select_views(&ViewConfig::default(), &["whole", "nope"]).unwrap_err();
        assert!(
            matches!(&err, ConfigError::UnknownView { name, .. } if name == "nope"),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            "no view named 'nope': the view set has whole, fovea, parafovea, polar, rf"
        );
    }

    #[test]
    fn duplicate_and_empty_selections_are_errors() {
        let err = select_views(&ViewConfig::default(), &["fovea", "fovea"]).unwrap_err();
        assert!(matches!(err, ConfigError::DuplicateView { .. }), "{err:?}");
        let err = select_views::<&str>(&ViewConfig::default(), &[]).unwrap_err();
        assert!(matches!(err, ConfigError::NoViews { .. }), "{err:?}");
    }

    #[test]
    fn a_view_set_file_loads_and_a_typo_names_file_line_and_column() {
        let good = file("ViewConfig(views: [(kind: Fovea(size: Some(64)))])");
        let config = load_view_config(good.path()).unwrap();
        assert_eq!(config.views.len(), 1);
        let bad = file("ViewConfig(\n  views: [],\n  colour: true,\n)");
        let err = load_view_config(bad.path()).unwrap_err();
        let text = err.to_string();
        assert!(
            text.starts_with(&format!("{}:3:", bad.path().display())),
            "{text}"
        );
        assert!(text.contains("colour"), "{text}");
    }

    #[test]
    fn a_capture_config_loads_and_a_huge_file_is_refused() {
        let good = file("CaptureConfig(width: Some(640), height: Some(480), buffers: 6)");
        let cfg = load_capture_config(good.path()).unwrap();
        assert_eq!(
            (cfg.width, cfg.height, cfg.buffers),
            (Some(640), Some(480), 6)
        );
        let err = load_capture_config(Path::new("/dev/zero")).unwrap_err();
        assert!(
            matches!(err, ConfigError::Read(ReadError::TooLarge { .. })),
            "{err:?}"
        );
    }
}
