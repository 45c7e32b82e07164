//! `fovea simulate` and `fovea run --source sim:…` from the command line.

mod common;
use common::*;

use fovea::record::RecordingReader;

#[test]
fn simulate_writes_frames_and_ground_truth() {
    let out = std::env::temp_dir().join(format!("fovea-simulate-{}.mcap", std::process::id()));
    fovea()
        .arg("simulate")
        .arg(repo("tests/scenes/checkerboard-waf.ron"))
        .args(["--frames", "2", "-o"])
        .arg(&out)
        .assert()
        .success();
    let mut reader = RecordingReader::open(&out).unwrap();
    let pool = fovea::frame::FramePool::new(2);
    let mut frames = 0;
    while let Some(f) = reader.next_frame(&pool).unwrap() {
        assert_eq!(f.frame.format.width, 320);
        frames += 1;
    }
    assert_eq!(frames, 2);
    let truth = reader
        .metadata()
        .iter()
        .find(|(name, _)| name == "fovea.ground_truth")
        .map(|(_, m)| m.clone())
        .expect("ground truth metadata");
    let corners: Vec<Vec<Option<[f64; 2]>>> =
        serde_json::from_str(&truth["corners_px_json"]).unwrap();
    assert_eq!(corners.len(), 2);
    assert_eq!(corners[0].len(), 8 * 6, "a 9×7 board has 8×6 inner corners");
    assert!(truth["scene"].contains("Checkerboard"));
    std::fs::remove_file(&out).ok();
}

#[test]
fn run_takes_a_simulated_scene_as_its_camera() {
    let stats = fovea()
        .args([
            "run", "--pace", "fast", "--frames", "3", "--json", "--source",
        ])
        .arg(format!(
            "sim:{}",
            repo("tests/scenes/checkerboard-calibration.ron").display()
        ))
        .arg("--calib")
        .arg(repo("calib/example-waf.ron"))
        .ok_json();
    assert_eq!(stats["frames_in"], 3);
    assert_eq!(stats["frames_out"], 3);
    assert_eq!(stats["dropped_decode"], 0);
}

// Issue 16's leftover: a scene seen through a calibration file was remapped with the
// bundled example unless --calib named the same file again.
#[test]
fn run_on_a_scene_remaps_with_the_scene_s_own_calibration_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(repo("calib/example-waf.ron"), dir.path().join("cam.ron")).unwrap();
    let scene = dir.path().join("scene.ron");
    std::fs::write(
        &scene,
        "Scene(target: Checkerboard(rows: 7, cols: 9, square: 24.0), \
         geometry: Plane(distance: 150.0), lens: Calibration(\"cam.ron\"), \
         sensor: (width: 320, height: 240, fps: 30.0))",
    )
    .unwrap();
    let out = fovea()
        .args(["run", "--pace", "fast", "--frames", "2", "--source"])
        .arg(format!("sim:{}", scene.display()))
        .assert()
        .success()
        .get_output()
        .clone();
    let err = String::from_utf8_lossy(&out.stderr);
    let cam = std::fs::canonicalize(dir.path().join("cam.ron")).unwrap();
    assert!(
        err.contains(&format!("calibration {} (the scene's lens", cam.display())),
        "{err}"
    );
}
