//! Every cause printed once: no `thiserror` variant may repeat its source in its message.
//!
//! A variant with a `#[source]`/`#[from]` field (or a field named `source`, which thiserror
//! takes as the source) already hands the cause to whoever walks the chain (anyhow's
//! `{:#}`, `fovea::error::Chain`); putting `{source}` (or `{0}`) in its `#[error("…")]`
//! too prints the cause twice: "cannot read calibration x: No such file or directory (os
//! error 2): No such file or directory (os error 2)". This test reads the crate's sources
//! and finds such variants.

use std::path::{Path, PathBuf};

/// Variants known to repeat their source, in modules whose owners fix them; new ones are
/// errors. (File, message) pairs; remove an entry when its variant is fixed.
const KNOWN: &[(&str, &str)] = &[(
    "src/pipeline/mod.rs",
    "pipeline: cannot start the {what} thread: {source}",
)];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text of an `#[error(…)]` attribute starting at `start` (up to its closing `)]`).
fn attribute(text: &str, start: usize) -> &str {
    let rest = &text[start..];
    let end = rest.find(")]\n").map_or(rest.len(), |i| i + 2);
    &rest[..end]
}

/// The variant after an attribute: up to the next `#[error(` or the end of the enum.
fn variant_body(text: &str, from: usize) -> &str {
    let rest = &text[from..];
    let end = [rest.find("#[error("), rest.find("\n}\n")]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(rest.len());
    &rest[..end]
}

/// The name of the variant's source field: `source` (named, or any field marked
/// `#[source]`/`#[from]`), or `0` for a tuple variant's marked field.
fn source_field(body: &str) -> Option<String> {
    for marker in ["#[source]", "#[from]"] {
        if let Some(i) = body.find(marker) {
            let after = body[i + marker.len()..].trim_start();
            let name: String = after
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            // `#[from] std::io::Error` in a tuple: no `name:` follows.
            let next = after[name.len()..].trim_start();
            let named = next.starts_with(':') && !next.starts_with("::");
            return Some(if named { name } else { "0".into() });
        }
    }
    body.lines()
        .any(|l| l.trim_start().starts_with("source:"))
        .then(|| "source".into())
}

#[test]
fn no_error_message_repeats_its_source() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    let mut found = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let rel = file.strip_prefix(root).unwrap().display().to_string();
        for (start, _) in text.match_indices("#[error(") {
            let attr = attribute(&text, start);
            if attr.contains("transparent") {
                continue;
            }
            let Some(field) = source_field(variant_body(&text, start + attr.len())) else {
                continue;
            };
            if attr.contains(&format!("{{{field}}}")) || attr.contains(&format!("{{{field}:")) {
                let known = KNOWN.iter().any(|(f, msg)| *f == rel && attr.contains(msg));
                if !known {
                    found.push(format!("{rel}: {attr}"));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "these variants print their source in their message and again as source(): drop \
         the source from the message (callers that need the whole text use \
         fovea::error::Chain):\n{}",
        found.join("\n")
    );
}

#[test]
fn the_scanner_finds_a_repeated_source() {
    // The check above must be able to fail: the pattern it looks for, in three spellings.
    let samples = [
        "#[error(\"{path}: {source}\")]\n    Io {\n        path: PathBuf,\n        #[source]\n        source: std::io::Error,\n    },\n}\n",
        "#[error(\"cannot read: {0}\")]\n    Io(#[from] std::io::Error),\n}\n",
        "#[error(\"{what}: {source}\")]\n    Thread {\n        what: &'static str,\n        source: std::io::Error,\n    },\n}\n",
    ];
    for text in samples {
        let attr = attribute(text, 0);
        let field = source_field(variant_body(text, attr.len())).expect(text);
        assert!(
            attr.contains(&format!("{{{field}}}")),
            "{text}: field {field}"
        );
    }
    let fine = "#[error(\"cannot read {}\", path.display())]\n    Io {\n        #[source]\n        source: std::io::Error,\n    },\n}\n";
    let attr = attribute(fine, 0);
    let field = source_field(variant_body(fine, attr.len())).unwrap();
    assert!(!attr.contains(&format!("{{{field}}}")));
}

// The variants fixed above, through the public API: the message says what and where, the
// cause comes once, from `source()`, and `Chain` prints both.

/// How often `needle` stands in `text`.
fn count(text: &str, needle: &str) -> usize {
    text.matches(needle).count()
}

const ENOENT: &str = "No such file or directory (os error 2)";

#[test]
fn a_missing_calibration_names_the_file_and_its_cause_once() {
    use fovea::calib::{CalibError, Calibration};
    use fovea::error::Chain;
    let path = Path::new("/nonexistent/fovea-calib.ron");
    let err = Calibration::load(path).unwrap_err();
    assert!(
        matches!(&err, CalibError::Io { path: p, .. } if p == path),
        "{err:?}"
    );
    let text = Chain(&err).to_string();
    assert_eq!(
        text,
        format!(
            "cannot load the calibration: cannot read {}: {ENOENT}",
            path.display()
        )
    );
}

#[test]
fn calibrations_and_scenes_are_read_with_the_crate_limit() {
    // Both loaders read through fovea::io::read_text_limited: /dev/zero is refused at
    // TEXT_FILE_LIMIT instead of read until memory runs out, and the error says so.
    use fovea::calib::{CalibError, Calibration};
    use fovea::io::{ReadError, TEXT_FILE_LIMIT};
    use fovea::sim::scene::{Scene, SceneError};
    let zero = Path::new("/dev/zero");
    let err = Calibration::load(zero).unwrap_err();
    assert!(
        matches!(
            &err,
            CalibError::Io { source: ReadError::TooLarge { limit, .. }, .. } if *limit == TEXT_FILE_LIMIT
        ),
        "{err:?}"
    );
    let err = Scene::load(zero).unwrap_err();
    assert!(
        matches!(
            &err,
            SceneError::Io { source: ReadError::TooLarge { limit, .. }, .. } if *limit == TEXT_FILE_LIMIT
        ),
        "{err:?}"
    );
}

#[test]
fn a_missing_scene_prints_its_cause_once() {
    use fovea::error::Chain;
    use fovea::sim::scene::Scene;
    let path = Path::new("/nonexistent/fovea-scene.ron");
    let err = Scene::load(path).unwrap_err();
    let text = Chain(&err).to_string();
    assert_eq!(
        text,
        format!(
            "cannot load the scene: cannot read {}: {ENOENT}",
            path.display()
        )
    );
    // Opened as a source, the scene's error is the source's reason, cause included.
    let spec: fovea::source::SourceSpec = format!("sim:{}", path.display()).parse().unwrap();
    let err = fovea::source::open(&spec, &Default::default())
        .err()
        .expect("a missing scene is an error");
    let text = Chain(&err).to_string();
    assert_eq!(count(&text, ENOENT), 1, "{text}");
    assert_eq!(count(&text, &path.display().to_string()), 2, "{text}"); // sim:… and the read
}

#[test]
fn a_scene_whose_calibration_is_missing_says_why() {
    // The scene reports the calibration's error as its Invalid message: the whole chain
    // (`to_string()` alone would say "cannot load the calibration" and nothing else).
    use fovea::sim::scene::{Scene, SceneError};
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.ron");
    std::fs::write(
        &scene,
        "Scene(\n  target: Checkerboard(rows: 7, cols: 9, square: 24.0),\n  geometry: \
         Plane(distance: 150.0),\n  lens: Calibration(\"missing.ron\"),\n  sensor: (width: \
         320, height: 240, fps: 30.0),\n)\n",
    )
    .unwrap();
    let err = Scene::load(&scene).unwrap_err();
    assert!(matches!(err, SceneError::Invalid { .. }), "{err:?}");
    let text = err.to_string();
    assert!(
        text.contains("cannot load the calibration: cannot read "),
        "{text}"
    );
    assert!(text.contains("missing.ron"), "{text}");
    assert_eq!(count(&text, ENOENT), 1, "{text}");
}

#[test]
fn a_device_that_cannot_be_opened_prints_its_cause_once() {
    use fovea::error::Chain;
    use fovea::source::SourceError;
    // A directory opens with EISDIR: an I/O error (not a disconnect).
    let dir = tempfile::tempdir().unwrap();
    let spec: fovea::source::SourceSpec = format!("v4l2:{}", dir.path().display()).parse().unwrap();
    let err = fovea::source::open(&spec, &Default::default())
        .err()
        .expect("a directory is no camera");
    assert!(matches!(err, SourceError::Io { .. }), "{err:?}");
    let cause = std::error::Error::source(&err).unwrap().to_string();
    assert!(!err.to_string().contains(&cause), "{err}");
    let text = Chain(&err).to_string();
    assert_eq!(text, format!("{}: open: {cause}", dir.path().display()));
}

#[test]
fn a_failing_source_feeds_the_recorder_its_whole_error() {
    // A source whose frames fail with an I/O error: the recorder's feed gets the chain
    // (device, operation and OS error), not the outermost message alone.
    use fovea::frame::{Frame, FramePool};
    use fovea::record::{Fed, FrameFeed};
    use fovea::source::{FrameSource, SourceError, SourceStats, StreamInfo};
    use std::time::Duration;
    struct Failing(Box<dyn FrameSource>);
    impl FrameSource for Failing {
        fn stream(&self) -> &StreamInfo {
            FrameSource::stream(&*self.0)
        }
        fn start(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), SourceError> {
            Ok(())
        }
        fn next_frame(&mut self, _: &FramePool, _: Duration) -> Result<Frame, SourceError> {
            Err(SourceError::Io {
                device: "/dev/video7".into(),
                op: "VIDIOC_DQBUF".into(),
                source: std::io::Error::from_raw_os_error(5), // EIO
            })
        }
        fn stats(&self) -> SourceStats {
            FrameSource::stats(&*self.0)
        }
    }
    let spec: fovea::source::SourceSpec = "pattern:GREY:16x8@30".parse().unwrap();
    let mut src = Failing(fovea::source::open(&spec, &Default::default()).unwrap());
    let pool = FramePool::new(1);
    match src.next_fed(&pool, Duration::from_millis(1)) {
        Fed::Failed(reason) => assert_eq!(
            reason,
            "/dev/video7: VIDIOC_DQBUF: Input/output error (os error 5)"
        ),
        _ => panic!("expected a failure"),
    }
}

#[test]
fn an_invalid_view_prints_the_model_error_once() {
    use fovea::calib::Calibration;
    use fovea::error::Chain;
    use fovea::view::{View, ViewError, ViewKind, ViewSpec};
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron")).unwrap();
    let cam = calib.for_frame(64, 48).unwrap().camera();
    let mut bad = ViewSpec::new(ViewKind::Whole { lens: None });
    bad.adwaf.theta1_deg = 5.0;
    let Err(err) = View::new(&bad, &cam) else {
        panic!("θ1 of 5° is invalid")
    };
    assert!(matches!(err, ViewError::Model { .. }), "{err:?}");
    let cause = std::error::Error::source(&err).unwrap().to_string();
    let text = Chain(&err).to_string();
    assert_eq!(text, format!("view '{}': {cause}", bad.name()));
}

#[test]
fn a_view_whose_plan_cannot_be_built_prints_the_remap_error_once() {
    use fovea::calib::Calibration;
    use fovea::error::Chain;
    use fovea::remap::{InputLayout, Interp, PixelKind};
    use fovea::view::{View, ViewError, ViewKind, ViewSpec};
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron")).unwrap();
    let cam = calib.for_frame(64, 48).unwrap().camera();
    let spec = ViewSpec::new(ViewKind::Fovea { size: Some(16) });
    let view = View::new(&spec, &cam).unwrap();
    let lut = view.lut().unwrap();
    // A stride shorter than a row: the plan refuses the input.
    let input = InputLayout {
        width: 64,
        height: 48,
        stride: 10,
        kind: PixelKind::Gray8,
    };
    let Err(err) = view.remapper(&lut, Interp::Nearest, input, [0; 3]) else {
        panic!("a stride shorter than a row is refused")
    };
    assert!(matches!(err, ViewError::Remap { .. }), "{err:?}");
    let cause = std::error::Error::source(&err).unwrap().to_string();
    let text = Chain(&err).to_string();
    assert_eq!(text, format!("view '{}': {cause}", spec.name()));
}
