//! Scene files, the renderer, its ground truth and its effects.

use fovea::sim::scene::{Scene, SceneError};
use fovea::sim::simulator::refine_saddle;
use fovea::sim::Simulator;
use glam::DVec2;
use std::path::{Path, PathBuf};

fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes")
        .join(name)
}

fn load(name: &str) -> Simulator {
    Simulator::new(Scene::load(&scene_path(name)).unwrap_or_else(|e| panic!("{name}: {e}")))
}

#[test]
fn shipped_scenes_load() {
    for entry in std::fs::read_dir(scene_path("")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn rendered_corners_lie_where_the_ground_truth_says() {
    let sim = load("checkerboard-waf.ron");
    let frame = sim.render(0);
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    let mut errors = Vec::new();
    for truth in frame.corners.iter().flatten() {
        // Start a pixel off so the fit has to find the corner.
        let guess = *truth + DVec2::new(0.6, -0.4);
        if let Some(found) = refine_saddle(&frame.gray, w, h, guess, 3) {
            worst = worst.max((found - *truth).length());
            errors.push((found - *truth).length());
            checked += 1;
        }
    }
    assert!(checked >= 40, "only {checked} corners refined");
    // The gradient-orthogonality fit assumes straight edges; the WAF lens bends them, more
    // so towards the periphery, which is what the worst corners show.
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!("corner error: median {median:.4} px, worst {worst:.4} px over {checked} corners");
    assert!(worst < 0.1, "corner error up to {worst} px");
    assert!(median < 0.05, "median corner error {median} px");
}

#[test]
fn a_scene_without_effects_is_bit_for_bit_repeatable_and_runs_none() {
    let sim = load("checkerboard-waf.ron");
    assert!(sim.effects().is_empty());
    let a = sim.render(0);
    let b = sim.render(0);
    assert_eq!(a, b);
    assert!(a.jpeg.is_none());
}

#[test]
fn only_the_listed_effects_run_in_physical_order() {
    let sim = load("checkerboard-tilted-noisy.ron");
    // Listed as ReadNoise, ShotNoise, Vignetting, Defocus, Exposure; run in physical order.
    assert_eq!(
        sim.effects(),
        [
            "Defocus",
            "Vignetting",
            "Exposure",
            "ShotNoise",
            "ReadNoise"
        ]
    );
    let mjpeg = load("rings-cylinder-mjpeg.ron");
    assert_eq!(mjpeg.effects(), ["MotionBlur", "Mjpeg"]);
}

#[test]
fn noise_is_repeatable_for_a_seed_and_differs_across_seeds() {
    let text = std::fs::read_to_string(scene_path("checkerboard-tilted-noisy.ron")).unwrap();
    let path = scene_path("checkerboard-tilted-noisy.ron");
    let a = Simulator::new(Scene::parse(&text, &path).unwrap()).render(3);
    let b = Simulator::new(Scene::parse(&text, &path).unwrap()).render(3);
    assert_eq!(a, b);
    let other = text.replace("seed: 42", "seed: 43");
    let c = Simulator::new(Scene::parse(&other, &path).unwrap()).render(3);
    assert_ne!(a.gray, c.gray);
    // Noise is noise: the frames differ by a few grey levels, not by content.
    let mean_diff: f64 = a
        .gray
        .iter()
        .zip(&c.gray)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .sum::<f64>()
        / a.gray.len() as f64;
    assert!(mean_diff > 0.5 && mean_diff < 10.0, "{mean_diff}");
}

#[test]
fn mjpeg_frames_decode() {
    let sim = load("rings-cylinder-mjpeg.ron");
    let f = sim.render(1);
    let jpeg = f.jpeg.expect("Mjpeg listed");
    let img = image::load_from_memory(&jpeg).unwrap().to_luma8();
    assert_eq!((img.width(), img.height()), (f.width, f.height));
    let err: f64 = img
        .as_raw()
        .iter()
        .zip(&f.gray)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum::<f64>()
        / f.gray.len() as f64;
    assert!(
        err < 8.0,
        "JPEG at quality 85 differs by {err} grey levels on average"
    );
    assert_eq!(f.timestamp_ns, 66_666_667);
}

#[test]
fn true_flow_matches_the_corners_of_consecutive_frames() {
    let sim = load("flow-lateral-adwaf.ron");
    let (c0, c1) = (sim.corners(0), sim.corners(1));
    let corners_uv = sim.scene().checkerboard_corners();
    let mut n = 0;
    for ((a, b), uv) in c0.iter().zip(&c1).zip(&corners_uv) {
        if let (Some(a), Some(b)) = (a, b) {
            let flow = sim.true_flow(0, *uv).unwrap();
            assert!((flow - (*b - *a)).length() < 1e-9);
            n += 1;
        }
    }
    assert!(n > 50);
}

fn invalid(text: &str) -> SceneError {
    Scene::parse(text, Path::new("bad.ron")).unwrap_err()
}

const GOOD: &str = "Scene(
    target: Checkerboard(rows: 7, cols: 9, square: 24.0),
    geometry: Plane(distance: 150.0),
    lens: Model(lens: Fe(theta_max_deg: 60.0), rmax_px: 100.0),
    sensor: (width: 64, height: 48),
)";

#[test]
fn invalid_scenes_say_what_and_where() {
    Scene::parse(GOOD, Path::new("good.ron")).unwrap();
    // Unknown field: ron's own position.
    match invalid(&GOOD.replace("rmax_px", "rmax")) {
        SceneError::Parse { line, message, .. } => {
            assert_eq!(line, 4);
            assert!(message.contains("rmax"), "{message}");
        }
        e => panic!("{e}"),
    }
    // Target behind the camera.
    match invalid(&GOOD.replace("distance: 150.0", "distance: -5.0")) {
        e @ SceneError::Invalid {
            field: "distance",
            line: 3,
            ..
        } => {
            assert!(e.to_string().starts_with("bad.ron:3:"), "{e}");
            assert!(e.to_string().contains("behind the camera"), "{e}");
        }
        e => panic!("{e}"),
    }
    // A lens that cannot see the target: a small pattern on the cylinder, 34° off axis, for
    // a 5° pinhole.
    let narrow = GOOD
        .replace("Fe(theta_max_deg: 60.0)", "Phc(theta_max_deg: 5.0)")
        .replace(
            "Checkerboard(rows: 7, cols: 9, square: 24.0)",
            "Rings(spacing: 1.0, spokes: 4, radius: 5.0)",
        )
        .replace(
            "Plane(distance: 150.0)",
            "Cylinder(radius: 100.0, centre: 150.0)",
        );
    match invalid(&narrow) {
        e @ SceneError::Invalid {
            field: "geometry", ..
        } => assert!(e.to_string().contains("cannot see"), "{e}"),
        e => panic!("{e}"),
    }
    // An invalid lens: the model's own message, at the lens field.
    match invalid(&GOOD.replace("Fe(theta_max_deg: 60.0)", "Phc(theta_max_deg: 95.0)")) {
        e @ SceneError::Invalid {
            field: "lens",
            line: 4,
            ..
        } => assert!(e.to_string().contains("theta_max"), "{e}"),
        e => panic!("{e}"),
    }
    match invalid(&GOOD.replace("(width: 64, height: 48)", "(width: 0, height: 48)")) {
        SceneError::Invalid {
            field: "sensor",
            line: 5,
            ..
        } => {}
        e => panic!("{e}"),
    }
    match invalid("Scene(") {
        SceneError::Parse { .. } => {}
        e => panic!("{e}"),
    }
    // A missing target image names the file.
    let img = GOOD.replace(
        "Checkerboard(rows: 7, cols: 9, square: 24.0)",
        "Image(path: \"nope.png\", width: 100.0)",
    );
    match invalid(&img) {
        e @ SceneError::Invalid { field: "path", .. } => {
            assert!(e.to_string().contains("nope.png"), "{e}")
        }
        e => panic!("{e}"),
    }
}

#[test]
fn sim_source_delivers_the_sensor_format_the_scene_asks_for() {
    use fovea::frame::decode::Decoder;
    use fovea::frame::PixelKind;
    use fovea::frame::{FourCc, FramePool};
    use fovea::source::sim::{SimOptions, SimSource};
    use fovea::source::FrameSource;
    let base = std::fs::read_to_string(scene_path("checkerboard-waf.ron")).unwrap();
    let reference = load("checkerboard-waf.ron").render(0).gray;
    for (format, tolerance) in [
        ("GREY", 0.0),
        ("YUYV", 1.0),
        ("NV12", 1.0),
        ("RGB3", 1.0),
        ("MJPG", 6.0),
    ] {
        let text = base.replace("fps: 30.0)", &format!("fps: 30.0, format: \"{format}\")"));
        let path =
            std::env::temp_dir().join(format!("fovea-sim-{format}-{}.ron", std::process::id()));
        std::fs::write(&path, &text).unwrap();
        let mut src = SimSource::open(&path, SimOptions::default()).unwrap();
        assert_eq!(src.stream().format.fourcc, FourCc::parse(format).unwrap());
        let pool = FramePool::new(2);
        let frame = src
            .next_frame(&pool, std::time::Duration::from_secs(60))
            .unwrap();
        // Through Rgb8: a YUV format's Gray8 is its limited-range luma Y (as OpenCV's), not
        // the grey level it encodes.
        let mut rgb = vec![0u8; 320 * 240 * 3];
        Decoder::new()
            .decode_into(&frame.format, frame.bytes(), PixelKind::Rgb8, &mut rgb)
            .unwrap();
        let gray: Vec<u8> = rgb.chunks(3).map(|p| p[1]).collect();
        let err = gray
            .iter()
            .zip(&reference)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / gray.len() as f64;
        assert!(err <= tolerance, "{format}: mean error {err}");
        std::fs::remove_file(&path).ok();
    }
    let bad = base.replace("fps: 30.0)", "fps: 30.0, format: \"XYZW\")");
    match Scene::parse(&bad, Path::new("bad.ron")) {
        Err(
            e @ SceneError::Invalid {
                field: "format", ..
            },
        ) => assert!(e.to_string().contains("YUYV"), "{e}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted XYZW"),
    }
}

#[test]
fn a_scene_can_take_its_lens_from_a_calibration_file() {
    let from_calib = load("checkerboard-calibration.ron");
    let cam = from_calib.scene().camera();
    // example-waf.ron is 1280×960 with rmax 470 px centred; scaled to 320×240.
    assert!((cam.rmax_px() - 117.5).abs() < 1e-12);
    assert_eq!(cam.centre(), DVec2::new(160.0, 120.0));
    assert!(from_calib.corners(0).iter().flatten().count() > 40);
    let text = std::fs::read_to_string(scene_path("checkerboard-calibration.ron")).unwrap();
    let missing = text.replace("example-waf.ron", "nope.ron");
    match Scene::parse(&missing, &scene_path("checkerboard-calibration.ron")) {
        Err(
            e @ SceneError::Invalid {
                field: "Calibration",
                ..
            },
        ) => assert!(e.to_string().contains("nope.ron"), "{e}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("loaded a missing calibration"),
    }
}

fn corner_errors(sim: &Simulator) -> (usize, f64, f64) {
    let frame = sim.render(0);
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut errors = Vec::new();
    for truth in frame.corners.iter().flatten() {
        let guess = *truth + DVec2::new(0.6, -0.4);
        if let Some(found) = refine_saddle(&frame.gray, w, h, guess, 3) {
            errors.push((found - *truth).length());
        }
    }
    errors.sort_by(f64::total_cmp);
    let worst = errors.last().copied().unwrap_or(f64::INFINITY);
    let median = errors
        .get(errors.len() / 2)
        .copied()
        .unwrap_or(f64::INFINITY);
    (errors.len(), median, worst)
}

// Issue 10: the simulator refused non-square pixels. With pixel_aspect 1.25 a vertical
// offset spans 1.25 times as many rows; the rendered corners still lie where the ground
// truth (the same camera's projection) says.
#[test]
fn non_square_pixels_render_corners_that_match_the_ground_truth() {
    let base = std::fs::read_to_string(scene_path("checkerboard-waf.ron")).unwrap();
    let text = base.replace("rmax_px: 115.0,", "rmax_px: 115.0, pixel_aspect: 1.25,");
    assert_ne!(text, base);
    let sim = Simulator::new(Scene::parse(&text, Path::new("aspect.ron")).unwrap());
    assert_eq!(sim.scene().camera().pixel_aspect(), 1.25);
    let square = load("checkerboard-waf.ron");
    // The same corner seen lower down (y) by the aspect, at the same x.
    let (a, b) = (square.corners(0), sim.corners(0));
    let centre = sim.scene().camera().centre();
    let mut compared = 0;
    for (p, q) in a.iter().zip(&b) {
        if let (Some(p), Some(q)) = (p, q) {
            assert!((q.x - p.x).abs() < 1e-9, "{p} {q}");
            assert!(((q.y - centre.y) - 1.25 * (p.y - centre.y)).abs() < 1e-9);
            compared += 1;
        }
    }
    assert!(compared > 30);
    let (n, median, worst) = corner_errors(&sim);
    eprintln!("aspect 1.25: median {median:.4} px, worst {worst:.4} px over {n} corners");
    assert!(n >= 30, "only {n} corners refined");
    assert!(
        worst < 0.1 && median < 0.05,
        "median {median}, worst {worst}"
    );
}

#[test]
fn a_calibration_with_non_square_pixels_is_simulated() {
    let dir = std::env::temp_dir().join(format!("fovea-aspect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let calib = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/example-waf.ron"),
    )
    .unwrap();
    let calib = calib.replace("pixel_aspect: 1.0,", "pixel_aspect: 0.9,");
    std::fs::write(dir.join("c.ron"), calib).unwrap();
    let scene = std::fs::read_to_string(scene_path("checkerboard-calibration.ron"))
        .unwrap()
        .replace("../../calib/example-waf.ron", "c.ron");
    let path = dir.join("s.ron");
    std::fs::write(&path, &scene).unwrap();
    let loaded = Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(loaded.camera().pixel_aspect(), 0.9);
    let sim = Simulator::new(loaded);
    let (n, median, worst) = corner_errors(&sim);
    eprintln!(
        "calibration, aspect 0.9: median {median:.4} px, worst {worst:.4} px over {n} corners"
    );
    assert!(
        n >= 30 && worst < 0.1 && median < 0.05,
        "{n} {median} {worst}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn invalid_field(text: &str) -> (&'static str, String) {
    match Scene::parse(text, Path::new("bad.ron")) {
        Err(e @ SceneError::Invalid { field, .. }) => (field, e.to_string()),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted {text}"),
    }
}

// Issue 16 item 9: fps 1e-20 passed validation and the capture thread panicked converting
// the frame interval to a Duration; fps 1e-9 stalled a real-time run.
#[test]
fn a_frame_interval_beyond_an_hour_is_rejected_at_the_fps_field() {
    for fps in ["1e-20", "1e-9", "0.0002", "0.0", "-1.0", "1e5"] {
        let (field, msg) = invalid_field(&GOOD.replace(
            "(width: 64, height: 48)",
            &format!("(width: 64, height: 48, fps: {fps})"),
        ));
        assert_eq!(field, "fps", "{fps}: {msg}");
        assert!(msg.starts_with("bad.ron:5:"), "{msg}");
        assert!(!msg.contains("00000000"), "no long decimals: {msg}");
    }
    // One frame an hour is the slowest accepted.
    Scene::parse(
        &GOOD.replace(
            "(width: 64, height: 48)",
            "(width: 64, height: 48, fps: 0.00028)",
        ),
        Path::new("ok.ron"),
    )
    .unwrap();
}

// Issue 16 item 11: NaN and inf motions rendered uniform grey; a NaN cylinder centre was
// reported as "radius must be positive".
#[test]
fn non_finite_numbers_are_rejected_at_their_field() {
    let cases = [
        (
            "motion: Constant((translation: (NaN, 0.0, 0.0))),",
            "translation",
        ),
        (
            "motion: Constant((rotation_deg: (0.0, inf, 0.0))),",
            "rotation_deg",
        ),
        (
            "motion: Sequence([(translation: (1.0, 0.0, 0.0)), (translation: (0.0, -inf, 0.0))]),",
            "translation",
        ),
    ];
    for (motion, field) in cases {
        let text = GOOD.replace("geometry:", &format!("{motion}\n    geometry:"));
        let (got, msg) = invalid_field(&text);
        assert_eq!(got, field, "{msg}");
        assert!(msg.contains("finite"), "{msg}");
    }
    let cylinder = GOOD.replace(
        "Plane(distance: 150.0)",
        "Cylinder(radius: 100.0, centre: NaN)",
    );
    let (field, msg) = invalid_field(&cylinder);
    assert_eq!(field, "centre", "{msg}");
    assert!(!msg.contains("radius must be positive"), "{msg}");
    for (from, to, field) in [
        ("square: 24.0", "square: inf", "square"),
        ("rmax_px: 100.0", "rmax_px: NaN", "rmax_px"),
        (
            "rmax_px: 100.0",
            "rmax_px: 100.0, center: Some((NaN, 3.0))",
            "center",
        ),
    ] {
        let (got, msg) = invalid_field(&GOOD.replace(from, to));
        assert_eq!(got, field, "{msg}");
    }
}

// Issue 16 (minor): YUYV and UYVY carry one chroma pair per two pixels of a row.
#[test]
fn odd_width_yuyv_and_uyvy_scenes_are_rejected() {
    for format in ["YUYV", "UYVY"] {
        let (field, msg) = invalid_field(&GOOD.replace(
            "(width: 64, height: 48)",
            &format!("(width: 63, height: 48, format: \"{format}\")"),
        ));
        assert_eq!(field, "format", "{msg}");
        assert!(msg.contains("even width") && msg.contains("63"), "{msg}");
        Scene::parse(
            &GOOD.replace(
                "(width: 64, height: 48)",
                &format!("(width: 64, height: 47, format: \"{format}\")"),
            ),
            Path::new("ok.ron"),
        )
        .unwrap();
    }
}

// Issue 10: the simulator scaled a calibration inline with its own aspect rule; it now
// applies Calibration::for_frame, so another aspect ratio is the same typed error as in
// `fovea views` and `fovea run`.
#[test]
fn a_calibration_of_another_aspect_ratio_is_refused_by_the_one_rule() {
    let text = std::fs::read_to_string(scene_path("checkerboard-calibration.ron"))
        .unwrap()
        .replace("(width: 320, height: 240", "(width: 320, height: 180");
    match Scene::parse(&text, &scene_path("checkerboard-calibration.ron")) {
        Err(
            e @ SceneError::Invalid {
                field: "Calibration",
                ..
            },
        ) => {
            let msg = e.to_string();
            assert!(msg.contains("320×180") && msg.contains("1280×960"), "{msg}");
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted a 16:9 sensor for a 4:3 calibration"),
    }
}
