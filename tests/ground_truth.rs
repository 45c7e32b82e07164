//! The ground truth `fovea simulate` writes is read back through the library's one type,
//! `fovea::sim::GroundTruth`, from the recording alone.

use fovea::record::RecordingReader;
use fovea::sim::GroundTruth;
use std::path::Path;
use std::process::Command;

#[test]
fn a_simulated_recording_carries_a_ground_truth_the_library_reads_back() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/checkerboard-waf.ron");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim.mcap");
    let status = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .arg("simulate")
        .arg(&scene)
        .args(["--frames", "3", "-o"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let mut reader = RecordingReader::open(&out).unwrap();
    // The reader collects metadata records as it streams through the file.
    let pool = fovea::frame::FramePool::new(2);
    while reader.next_frame(&pool).unwrap().is_some() {}
    let truth = GroundTruth::find(reader.metadata())
        .unwrap()
        .expect("a fovea.ground_truth record");
    assert_eq!(truth.scene, std::fs::read_to_string(&scene).unwrap());
    assert_eq!(truth.scene_path, scene.display().to_string());
    assert_eq!(truth.corners_px.len(), 3, "one entry per delivered frame");
    assert!(truth.corners_px.iter().all(|f| f.len() == 8 * 6));
    assert!(
        truth.corners_px[0].iter().any(Option::is_some),
        "some corners are seen"
    );
}
