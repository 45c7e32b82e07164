//! Moving objects in simulated scenes: drawn only when a scene lists them, their field
//! angles per frame in the ground truth.

use fovea::sim::{GroundTruth, Scene, Simulator};
use std::path::Path;

const SCENE: &str = "tests/scenes/attention-lateral.ron";

fn small(text: &str) -> String {
    text.replace("width: 640, height: 480", "width: 160, height: 120")
        .replace("rmax_px: 235.0", "rmax_px: 58.75")
        .replace("supersample: 2", "supersample: 1")
        .replace("effects: [ReadNoise(sigma: 2.0)],", "")
}

fn load(text: &str) -> Simulator {
    Simulator::new(Scene::parse(text, Path::new(SCENE)).unwrap())
}

#[test]
fn the_patch_is_drawn_where_the_ground_truth_says_and_moves() {
    let text = small(&std::fs::read_to_string(SCENE).unwrap());
    let with = load(&text);
    let without = load(&text.replace(
        &text[text.find("objects:").unwrap()..text.rfind(")]").unwrap() + 2],
        "objects: []",
    ));
    let (a, b) = (with.render(0), without.render(0));
    assert_eq!(a.objects.len(), 1);
    assert!(b.objects.is_empty());
    let o = a.objects[0].expect("the patch is in the field");
    assert!((o.theta.to_degrees() - 35.0).abs() < 1e-9);
    assert!((o.phi.to_degrees() - 30.0).abs() < 1e-9);
    // Only pixels near the patch's centre differ.
    let camera = with.scene().camera();
    let centre = camera.project_angles(o.theta, o.phi).unwrap();
    let (w, _) = camera.size();
    let differ: Vec<(f64, f64)> = a
        .gray
        .iter()
        .zip(&b.gray)
        .enumerate()
        .filter(|(_, (x, y))| x != y)
        .map(|(i, _)| ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5))
        .collect();
    assert!(differ.len() > 10, "the patch covers pixels");
    assert!(differ
        .iter()
        .all(|p| (p.0 - centre.x).hypot(p.1 - centre.y) < 15.0));
    // It moves sideways: φ grows, θ stays about the same.
    let later = with.objects(10)[0].unwrap();
    assert!(later.phi > o.phi + 5f64.to_radians());
    assert!((later.theta - o.theta).abs() < 2f64.to_radians());
}

#[test]
fn the_ground_truth_carries_the_objects_and_old_records_read_without() {
    let text = small(&std::fs::read_to_string(SCENE).unwrap());
    let sim = load(&text);
    let truth = GroundTruth::of_simulation(&sim, 3, text.clone(), SCENE.into());
    assert_eq!(truth.objects_deg.len(), 3);
    let first = truth.objects_deg[0][0].unwrap();
    assert!((first[0] - 35.0).abs() < 1e-6 && (first[1] - 30.0).abs() < 1e-6);
    let back = GroundTruth::from_metadata(&truth.to_metadata()).unwrap();
    assert_eq!(back, truth);
    // A scene without objects writes the record as before.
    let plain = load(&text.replace(
        &text[text.find("objects:").unwrap()..text.rfind(")]").unwrap() + 2],
        "objects: []",
    ));
    let old = GroundTruth::of_simulation(&plain, 2, text, SCENE.into());
    assert!(old.objects_deg.is_empty());
    assert!(!old.to_metadata().contains_key("objects_deg_json"));
}

#[test]
fn a_bad_object_is_reported_at_its_field() {
    let text = small(&std::fs::read_to_string(SCENE).unwrap());
    let bad = text.replace("size: 16.0", "size: -1.0");
    let e = Scene::parse(&bad, Path::new(SCENE))
        .unwrap_err()
        .to_string();
    assert!(e.contains("size") && e.contains("moving object 1"), "{e}");
    let bad = text.replace("at_deg: (35.0", "at_deg: (95.0");
    let e = Scene::parse(&bad, Path::new(SCENE))
        .unwrap_err()
        .to_string();
    assert!(e.contains("at_deg"), "{e}");
}
