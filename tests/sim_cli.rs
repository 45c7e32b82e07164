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
