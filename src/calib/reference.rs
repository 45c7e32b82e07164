//! A calibration named by reference: the string a recording stores in its stream
//! metadata (`fovea record --calibration REF`, [`crate::frame::StreamInfo::calibration`]),
//! resolved to a file.
//!
//! [`resolve_reference`] looks, in order:
//!
//! 1. relative to the recording's directory (a recording shipped with its calibration
//!    beside it: `run/cam.mcap` naming `cam.ron` finds `run/cam.ron`);
//! 2. as given (an absolute path, or relative to the current directory);
//! 3. among the bundled data files, through [`crate::data::find`] (`calib/example-waf.ron`).
//!
//! Only regular files count (a reference that names a directory is not found). When none
//! of the places holds the file, [`CalibError::ReferenceNotFound`] names the reference, the
//! recording and every place looked. This module looks paths up and reads no file: the
//! caller loads the result with [`super::Calibration::load`].

use super::CalibError;
use std::fmt;
use std::path::{Path, PathBuf};

/// Where a referenced calibration was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FoundBy {
    /// In (or relative to) the recording's directory.
    BesideRecording,
    /// The reference as given: absolute, or relative to the current directory.
    AsGiven,
    /// A bundled data file ([`crate::data::find`]).
    Bundled,
}

impl fmt::Display for FoundBy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FoundBy::BesideRecording => "found relative to the recording's directory",
            FoundBy::AsGiven => "found as given",
            FoundBy::Bundled => "a bundled data file",
        })
    }
}

/// A calibration reference resolved to a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResolvedReference {
    /// The reference as the recording stores it.
    pub reference: String,
    /// The file it names.
    pub path: PathBuf,
    /// Which of the places held it.
    pub found_by: FoundBy,
}

/// The reference a new recording at `recording` should store for the calibration file
/// `calibration`, so that [`resolve_reference`] finds that file again from wherever the
/// recording is read: the path relative to the recording's directory when the file lies
/// inside it (the pair moves together), else the absolute path. A path that cannot be
/// made absolute (the file is gone) is kept as given.
pub fn reference_for(calibration: &Path, recording: &Path) -> String {
    let Ok(file) = std::fs::canonicalize(calibration) else {
        return calibration.display().to_string();
    };
    let dir = recording
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if let Ok(dir) = std::fs::canonicalize(dir) {
        if let Ok(rel) = file.strip_prefix(&dir) {
            return rel.display().to_string();
        }
    }
    file.display().to_string()
}

/// The file a calibration reference stored in `recording` names (see the module docs for
/// the order of the places looked).
pub fn resolve_reference(
    reference: &str,
    recording: &Path,
) -> Result<ResolvedReference, CalibError> {
    resolve_reference_in(reference, recording, crate::data::search_path())
}

/// [`resolve_reference`] with the bundled-data search path given (the pure part, for
/// tests and embedders with their own data directories).
pub fn resolve_reference_in(
    reference: &str,
    recording: &Path,
    data_places: Vec<crate::data::Place>,
) -> Result<ResolvedReference, CalibError> {
    let found = |path: PathBuf, found_by| ResolvedReference {
        reference: reference.to_string(),
        path,
        found_by,
    };
    let mut looked = Vec::new();
    if reference.trim().is_empty() {
        return Err(not_found(reference, recording, looked));
    }
    let given = PathBuf::from(reference);
    // A bare file name's parent is empty: beside it is as given (and looked at once).
    let dir = recording.parent().unwrap_or(Path::new(""));
    let beside = dir.join(&given);
    if beside.is_file() {
        return Ok(found(beside, FoundBy::BesideRecording));
    }
    looked.push(format!("{} (beside the recording)", beside.display()));
    if given != beside {
        if given.is_file() {
            return Ok(found(given, FoundBy::AsGiven));
        }
        looked.push(format!("{} (as given)", given.display()));
    }
    for place in data_places {
        let candidate = place.dir.join(&given);
        if candidate.is_file() {
            return Ok(found(candidate, FoundBy::Bundled));
        }
        looked.push(format!("{} (data directory: {place})", candidate.display()));
    }
    Err(not_found(reference, recording, looked))
}

fn not_found(reference: &str, recording: &Path, looked: Vec<String>) -> CalibError {
    CalibError::ReferenceNotFound {
        reference: reference.to_string(),
        recording: recording.to_path_buf(),
        looked,
    }
}

/// The message of [`CalibError::ReferenceNotFound`].
pub(super) fn not_found_message(reference: &str, recording: &Path, looked: &[String]) -> String {
    let mut text = format!(
        "{} names the calibration {reference:?}, which is not found",
        recording.display()
    );
    if looked.is_empty() {
        text.push_str(" (an empty reference names no file)");
    } else {
        text.push_str(&format!("; looked at {}", looked.join(", ")));
    }
    text.push_str(
        "; pass --calib FILE.ron to say which calibration to use, or put the file beside the \
         recording",
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Origin, Place};

    fn place(dir: &Path) -> Vec<Place> {
        vec![Place {
            dir: dir.to_path_buf(),
            origin: Origin::EnvVar,
        }]
    }

    #[test]
    fn a_reference_for_a_new_recording_resolves_back_to_the_file() {
        let root = tempfile::tempdir().unwrap();
        let (inside, outside) = (root.path().join("run"), root.path().join("elsewhere"));
        std::fs::create_dir_all(inside.join("calib")).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        let beside = inside.join("calib/cam.ron");
        let far = outside.join("other.ron");
        std::fs::write(&beside, "x").unwrap();
        std::fs::write(&far, "x").unwrap();
        let recording = inside.join("rec.mcap");
        // Inside the recording's directory: relative, so the pair can move together.
        let r = reference_for(&beside, &recording);
        assert_eq!(Path::new(&r), Path::new("calib/cam.ron"));
        // Elsewhere: absolute.
        let r = reference_for(&far, &recording);
        assert!(Path::new(&r).is_absolute(), "{r}");
        for file in [&beside, &far] {
            let r = reference_for(file, &recording);
            let found = resolve_reference_in(&r, &recording, Vec::new()).unwrap();
            assert_eq!(
                std::fs::canonicalize(found.path).unwrap(),
                std::fs::canonicalize(file).unwrap()
            );
        }
        // A file that is gone is named as given.
        let gone = outside.join("gone.ron");
        assert_eq!(reference_for(&gone, &recording), gone.display().to_string());
    }

    #[test]
    fn beside_the_recording_comes_before_the_data_directories() {
        let rec_dir = tempfile::tempdir().unwrap();
        let data = tempfile::tempdir().unwrap();
        for d in [rec_dir.path(), data.path()] {
            std::fs::create_dir_all(d.join("calib")).unwrap();
            std::fs::write(d.join("calib/cam.ron"), "x").unwrap();
        }
        let rec = rec_dir.path().join("x.mcap");
        let r = resolve_reference_in("calib/cam.ron", &rec, place(data.path())).unwrap();
        assert_eq!(r.found_by, FoundBy::BesideRecording);
        assert_eq!(r.path, rec_dir.path().join("calib/cam.ron"));
        std::fs::remove_file(rec_dir.path().join("calib/cam.ron")).unwrap();
        let r = resolve_reference_in("calib/cam.ron", &rec, place(data.path())).unwrap();
        assert_eq!(r.found_by, FoundBy::Bundled);
        assert_eq!(r.path, data.path().join("calib/cam.ron"));
    }

    #[test]
    fn an_absolute_reference_is_found_as_itself() {
        let dir = tempfile::tempdir().unwrap();
        let cal = dir.path().join("cam.ron");
        std::fs::write(&cal, "x").unwrap();
        let r = resolve_reference_in(
            cal.to_str().unwrap(),
            Path::new("/nonexistent/x.mcap"),
            vec![],
        )
        .unwrap();
        assert_eq!(r.path, cal);
    }

    #[test]
    fn a_directory_or_an_empty_reference_is_not_a_calibration() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("calib")).unwrap();
        let rec = dir.path().join("x.mcap");
        for reference in ["calib", "", "  "] {
            let err = resolve_reference_in(reference, &rec, place(dir.path())).unwrap_err();
            assert!(
                matches!(err, CalibError::ReferenceNotFound { .. }),
                "{reference:?}: {err}"
            );
        }
    }

    #[test]
    fn not_found_names_the_reference_every_place_and_the_remedy() {
        let dir = tempfile::tempdir().unwrap();
        let data = tempfile::tempdir().unwrap();
        let rec = dir.path().join("x.mcap");
        let err = resolve_reference_in("cams/left.ron", &rec, place(data.path())).unwrap_err();
        let text = err.to_string();
        for needle in [
            rec.display().to_string(),
            "\"cams/left.ron\"".to_string(),
            format!(
                "{} (beside the recording)",
                dir.path().join("cams/left.ron").display()
            ),
            "cams/left.ron (as given)".to_string(),
            data.path().join("cams/left.ron").display().to_string(),
            "$FOVEA_DATA_DIR".to_string(),
            "--calib".to_string(),
        ] {
            assert!(text.contains(&needle), "{needle:?} missing from: {text}");
        }
    }
}
