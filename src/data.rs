//! Bundled data (the example calibration in `calib/`, the sample recordings in
//! `recordings/`) found at run time, never through a path compiled into the binary.
//!
//! A `fovea` binary copied to a robot, installed under `/usr/local`, or run from the
//! source tree finds the same files by searching, in order:
//!
//! 1. `$FOVEA_DATA_DIR` (when set and not empty): the directory holding `calib/` and
//!    `recordings/`;
//! 2. `<exe dir>/../share/fovea`: an installed layout (`/opt/fovea/bin/fovea` →
//!    `/opt/fovea/share/fovea`, `~/.cargo/bin/fovea` → `~/.cargo/share/fovea`);
//! 3. the source tree, when the executable lies in cargo's `target/<profile>/` (or
//!    `target/<triple>/<profile>/`, or a subdirectory such as `examples/` or `deps/`):
//!    the directory that holds `target/`;
//! 4. `/usr/local/share/fovea`, then `/usr/share/fovea`: local installations before the
//!    distribution's, the order of `XDG_DATA_DIRS`' default.
//!
//! The executable's path is the one the kernel reports (`/proc/self/exe`), so a symlink
//! to the binary (`/usr/bin/fovea` → `/opt/fovea/bin/fovea`) finds the data beside the
//! real file. When nothing is found, the error lists every place looked, so the user can
//! put the file there or point `FOVEA_DATA_DIR` at it.
//!
//! This module only looks paths up; it reads no file. It depends on nothing else in the
//! crate.

use std::fmt;
use std::path::{Path, PathBuf};

/// The environment variable naming the data directory.
pub const DATA_DIR_ENV: &str = "FOVEA_DATA_DIR";

/// Why a directory is on the search path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// `$FOVEA_DATA_DIR`.
    EnvVar,
    /// `<exe dir>/../share/fovea`.
    Installed,
    /// The source tree the executable was built in.
    SourceTree,
    /// A system-wide data directory.
    System,
}

/// A directory searched for bundled data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// The directory.
    pub dir: PathBuf,
    /// Why it is searched.
    pub origin: Origin,
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let why = match self.origin {
            Origin::EnvVar => "$FOVEA_DATA_DIR",
            Origin::Installed => "installed beside the executable",
            Origin::SourceTree => "the source tree of the executable",
            Origin::System => "system-wide",
        };
        write!(f, "{} ({why})", self.dir.display())
    }
}

/// A bundled file that is nowhere on the search path.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", not_found_message(file, looked))]
pub struct DataError {
    /// The file asked for, relative to a data directory (`calib/example-waf.ron`).
    pub file: PathBuf,
    /// Every directory searched, in order.
    pub looked: Vec<Place>,
}

fn not_found_message(file: &Path, looked: &[Place]) -> String {
    let mut text = format!("{} is in none of the data directories: ", file.display());
    if !looked.iter().any(|p| p.origin == Origin::EnvVar) {
        text.push_str("$FOVEA_DATA_DIR (not set), ");
    }
    let places: Vec<String> = looked.iter().map(Place::to_string).collect();
    text.push_str(&places.join(", "));
    text.push_str(&format!(
        "; set {DATA_DIR_ENV} to the directory that holds {} (the source tree, or an \
         installed share/fovea)",
        file.display()
    ));
    text
}

/// The directories searched for bundled data, in order (see the module docs).
pub fn search_path() -> Vec<Place> {
    let env = std::env::var_os(DATA_DIR_ENV).filter(|v| !v.is_empty());
    let exe = std::env::current_exe().ok();
    search_path_for(env.map(PathBuf::from), exe.as_deref())
}

/// The search path for a given `$FOVEA_DATA_DIR` and executable path (the pure part of
/// [`search_path`]).
pub fn search_path_for(env_dir: Option<PathBuf>, exe: Option<&Path>) -> Vec<Place> {
    let mut places = Vec::new();
    if let Some(dir) = env_dir {
        places.push(Place {
            dir,
            origin: Origin::EnvVar,
        });
    }
    if let Some(exe_dir) = exe.and_then(Path::parent) {
        if let Some(prefix) = exe_dir.parent() {
            places.push(Place {
                dir: prefix.join("share").join("fovea"),
                origin: Origin::Installed,
            });
        }
        if let Some(root) = source_tree_of(exe_dir) {
            places.push(Place {
                dir: root,
                origin: Origin::SourceTree,
            });
        }
    }
    for dir in ["/usr/local/share/fovea", "/usr/share/fovea"] {
        places.push(Place {
            dir: PathBuf::from(dir),
            origin: Origin::System,
        });
    }
    places
}

/// The directory holding cargo's `target/` when `exe_dir` lies up to three levels below
/// it (`target/debug`, `target/debug/examples`, `target/x86_64-unknown-linux-gnu/release`).
fn source_tree_of(exe_dir: &Path) -> Option<PathBuf> {
    exe_dir
        .ancestors()
        .skip(1)
        .take(3)
        .find(|dir| dir.file_name().is_some_and(|n| n == "target"))
        .and_then(Path::parent)
        .map(Path::to_path_buf)
}

/// Find a bundled file, e.g. `data::find("calib/example-waf.ron")`: the first directory
/// of [`search_path`] that holds it.
pub fn find(file: impl AsRef<Path>) -> Result<PathBuf, DataError> {
    find_in(file.as_ref(), search_path())
}

/// Find `file` in the first of `places` that holds it.
pub fn find_in(file: &Path, places: Vec<Place>) -> Result<PathBuf, DataError> {
    places
        .iter()
        .map(|p| p.dir.join(file))
        .find(|candidate| candidate.exists())
        .ok_or_else(|| DataError {
            file: file.to_path_buf(),
            looked: places,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dirs(places: &[Place]) -> Vec<(PathBuf, Origin)> {
        places.iter().map(|p| (p.dir.clone(), p.origin)).collect()
    }

    #[test]
    fn the_search_order_of_an_installed_binary() {
        let places = search_path_for(
            Some("/data".into()),
            Some(Path::new("/opt/fovea/bin/fovea")),
        );
        assert_eq!(
            dirs(&places),
            vec![
                (PathBuf::from("/data"), Origin::EnvVar),
                (PathBuf::from("/opt/fovea/share/fovea"), Origin::Installed),
                (PathBuf::from("/usr/local/share/fovea"), Origin::System),
                (PathBuf::from("/usr/share/fovea"), Origin::System),
            ]
        );
    }

    #[test]
    fn a_binary_in_cargos_target_dir_finds_its_source_tree() {
        for exe in [
            "/src/fovea/target/release/fovea",
            "/src/fovea/target/debug/examples/subscribe",
            "/src/fovea/target/x86_64-unknown-linux-gnu/release/fovea",
        ] {
            let places = search_path_for(None, Some(Path::new(exe)));
            assert!(
                places
                    .iter()
                    .any(|p| p.origin == Origin::SourceTree && p.dir == Path::new("/src/fovea")),
                "{exe}: {places:?}"
            );
        }
        let places = search_path_for(None, Some(Path::new("/usr/bin/fovea")));
        assert!(!places.iter().any(|p| p.origin == Origin::SourceTree));
    }

    #[test]
    fn finds_the_first_directory_holding_the_file() {
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        std::fs::create_dir(b.path().join("calib")).unwrap();
        std::fs::write(b.path().join("calib/x.ron"), "x").unwrap();
        let places = vec![
            Place {
                dir: a.path().to_path_buf(),
                origin: Origin::EnvVar,
            },
            Place {
                dir: b.path().to_path_buf(),
                origin: Origin::System,
            },
        ];
        let found = find_in(Path::new("calib/x.ron"), places).unwrap();
        assert_eq!(found, b.path().join("calib/x.ron"));
    }

    #[test]
    fn not_found_lists_every_place_and_the_variable() {
        let places = search_path_for(None, Some(Path::new("/tmp/copy/fovea")));
        let err = find_in(Path::new("calib/example-waf.ron"), places).unwrap_err();
        let text = err.to_string();
        for needle in [
            "calib/example-waf.ron",
            "$FOVEA_DATA_DIR (not set)",
            "/tmp/share/fovea (installed beside the executable)",
            "/usr/local/share/fovea",
            "/usr/share/fovea",
            "set FOVEA_DATA_DIR",
        ] {
            assert!(text.contains(needle), "{needle:?} missing from: {text}");
        }
    }
}
