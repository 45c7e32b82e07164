//! Which calibration `fovea run` uses (issue 16 item 13): the one a replayed recording
//! names (`fovea record --calibration REF`), found beside the recording; an error naming
//! it and the places looked when it is missing; `--calib` over both. And `ViewSet::build`
//! checks a view set made in code as `parse_config` checks a file.

mod common;
use common::*;

use assert_cmd::Command;
use fovea::calib::Calibration;
use fovea::pipeline::{ViewSet, ViewSetError, ViewSetOptions};
use fovea::view::{ViewConfig, ViewError, ViewKind, ViewSpec};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fovea_in_tree() -> Command {
    let mut cmd = common::fovea();
    // Bundled names resolve from the source tree whatever the current directory.
    cmd.env("FOVEA_DATA_DIR", repo(""));
    cmd
}

/// The bundled 640×480 recording re-recorded (2 frames) into `dir/cam.mcap`, its stream
/// naming the calibration `reference`.
fn recording_naming(dir: &Path, reference: &str) -> PathBuf {
    let out = dir.join("cam.mcap");
    fovea_in_tree()
        .args(["record", "--frames", "2", "--calibration", reference])
        .arg("--source")
        .arg(format!(
            "replay:{}",
            repo("recordings/sim-waf-checkerboard-640x480.mcap").display()
        ))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    out
}

/// A calibration unlike the bundled example's: the optical centre 40 px off the sensor
/// centre and a smaller image circle (640×480, the recording's size).
const OFF_CENTRE: &str = "Calibration(
    description: \"test: off-centre\",
    width: 640, height: 480,
    cx: 280.0, cy: 260.0,
    rmax_px: 200.0,
    theta_max_deg: 60.0,
    a: (0.2646, -1.2751, 2.0),
)";

/// `fovea run` on `recording` for 1 frame with `extra` flags, views written to `out`:
/// (success, stderr).
fn run(recording: &Path, out: &Path, extra: &[&str]) -> (bool, String) {
    let output = fovea_in_tree()
        .current_dir(std::env::temp_dir())
        .args(["run", "--pace", "fast", "--frames", "1", "--source"])
        .arg(format!("replay:{}", recording.display()))
        .arg("--out-dir")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// Every PNG of a run's output directory, by file name.
fn pngs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, image::open(&p).unwrap().to_luma8().into_raw())
        })
        .collect()
}

#[test]
fn a_recording_naming_a_calibration_beside_it_is_run_with_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("off-centre.ron"), OFF_CENTRE).unwrap();
    let rec = recording_naming(dir.path(), "off-centre.ron");

    let (ok, named) = run(&rec, &dir.path().join("named"), &[]);
    assert!(ok, "{named}");
    let expected = format!(
        "calibration {} (named by the recording as \"off-centre.ron\", found relative to the \
         recording's directory)",
        dir.path().join("off-centre.ron").display()
    );
    assert!(named.contains(&expected), "{expected:?} not in:\n{named}");

    // --calib overrides the recording's, and the views are not the same.
    let example = repo("calib/example-waf.ron");
    let example_arg = example.to_str().unwrap();
    let (ok, given) = run(&rec, &dir.path().join("given"), &["--calib", example_arg]);
    assert!(ok, "{given}");
    let expected = format!("calibration {} (--calib)", example.display());
    assert!(given.contains(&expected), "{expected:?} not in:\n{given}");
    assert!(!given.contains("off-centre"), "{given}");

    let named = pngs(&dir.path().join("named"));
    let given = pngs(&dir.path().join("given"));
    assert_eq!(
        named.keys().collect::<Vec<_>>(),
        given.keys().collect::<Vec<_>>()
    );
    assert!(named.contains_key("whole-000000.png"), "{:?}", named.keys());
    for (name, pixels) in &named {
        assert_ne!(
            pixels, &given[name],
            "{name}: the same with the recording's calibration as with the example"
        );
    }
}

#[test]
fn a_bundled_name_is_found_in_the_data_directory() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording_naming(dir.path(), "calib/example-waf.ron");
    let (ok, stderr) = run(&rec, &dir.path().join("out"), &[]);
    assert!(ok, "{stderr}");
    let expected = format!(
        "calibration {} (named by the recording as \"calib/example-waf.ron\", a bundled data \
         file)",
        repo("calib/example-waf.ron").display()
    );
    assert!(stderr.contains(&expected), "{expected:?} not in:\n{stderr}");
}

#[test]
fn a_named_calibration_that_is_missing_is_an_error_unless_calib_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording_naming(dir.path(), "cams/left.ron");
    let (ok, stderr) = run(&rec, &dir.path().join("out"), &[]);
    assert!(
        !ok,
        "ran with a calibration the recording does not name:\n{stderr}"
    );
    for needle in [
        format!("{} names the calibration \"cams/left.ron\"", rec.display()),
        format!(
            "{} (beside the recording)",
            dir.path().join("cams/left.ron").display()
        ),
        "cams/left.ron (as given)".to_string(),
        repo("cams/left.ron").display().to_string(),
        "pass --calib FILE.ron".to_string(),
    ] {
        assert!(stderr.contains(&needle), "{needle:?} not in:\n{stderr}");
    }
    assert!(!dir.path().join("out").exists(), "nothing is run");

    let example = repo("calib/example-waf.ron");
    let (ok, stderr) = run(
        &rec,
        &dir.path().join("out"),
        &["--calib", example.to_str().unwrap()],
    );
    assert!(ok, "{stderr}");
}

#[test]
fn view_set_build_checks_what_parse_config_checks() {
    let calib = Calibration::load(&repo("calib/example-waf.ron")).unwrap();
    let build = |cfg: &ViewConfig| {
        ViewSet::build(&calib, cfg, 640, 480, ViewSetOptions::default()).map(|_| ())
    };
    let small = |name: &str| {
        let mut spec = ViewSpec::new(ViewKind::Fovea { size: Some(8) });
        spec.name = Some(name.to_string());
        spec
    };
    assert!(build(&ViewConfig {
        views: vec![small("a"), small("b")]
    })
    .is_ok());

    for name in ["../../escape", "/tmp/x", ".hidden", "a b", "x\u{7}"] {
        let cfg = ViewConfig {
            views: vec![small("a"), small(name)],
        };
        match build(&cfg) {
            Err(ViewSetError::View(ViewError::BadName { name: n })) => assert_eq!(n, name),
            other => panic!("{name:?}: {other:?}"),
        }
    }

    match build(&ViewConfig {
        views: vec![small("a"), small("b"), small("a")],
    }) {
        Err(ViewSetError::View(ViewError::DuplicateName {
            name,
            first,
            second,
        })) => assert_eq!((name.as_str(), first, second), ("a", 1, 3)),
        other => panic!("duplicate: {other:?}"),
    }

    // Nine whole views of 2896² (8.4 Mpx each, under the per-view cap): 75 Mpx in all,
    // over the set's cap, refused before a LUT is allocated.
    let views = (0..9)
        .map(|i| {
            let mut spec = ViewSpec::new(ViewKind::Whole { lens: None });
            spec.name = Some(format!("whole{i}"));
            spec.adwaf.rmax_px = 1448.0;
            spec
        })
        .collect();
    match build(&ViewConfig { views }) {
        Err(ViewSetError::View(ViewError::SetTooLarge { views, pixels })) => {
            assert_eq!(views, 9);
            assert!(pixels > fovea::view::MAX_VIEW_SET_PIXELS, "{pixels}");
        }
        other => panic!("too large: {other:?}"),
    }
}
