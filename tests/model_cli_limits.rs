//! Issue 16 in the model and simulator commands: limits checked before allocating, and
//! messages that say what is wrong without contradicting themselves or dumping internals.

mod common;
use common::*;

fn failure(args: &[&str]) -> String {
    let out = fovea().args(args).assert().failure().get_output().clone();
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("panicked"),
        "{args:?} panicked"
    );
    String::from_utf8(out.stderr).unwrap()
}

// Item 5: --samples 100000000 grew to 22 GB, 4294967296 aborted on a 256 GiB allocation.
#[test]
fn curve_samples_are_capped_before_allocating() {
    for n in ["100000000", "4294967296", "1"] {
        let err = failure(&["model", "curve", "--lens", "fe", "--samples", n]);
        assert!(err.contains("1000000"), "{n}: {err}");
    }
}

// Minor: `--waf=-1e308,0,1` said r′ = … ≤ 0 at θ = -0° with r′ = 1 there.
#[test]
fn fold_messages_do_not_contradict_themselves() {
    let err = failure(&["model", "curve", "--lens", "waf", "--waf=-1e308,0,1"]);
    assert!(err.contains("a0") && err.contains("1e100"), "{err}");
    assert!(!err.contains("-0°") && !err.contains("≤ 0 at"), "{err}");
    let err = failure(&[
        "model",
        "curve",
        "--lens",
        "waf",
        "--waf",
        "0.2646,-1.2751,1.0",
    ]);
    assert!(
        err.contains("folds over") && err.contains("reaches 0"),
        "{err}"
    );
}

// Minor: 1e300 was printed as a 301-digit decimal.
#[test]
fn huge_numbers_print_in_exponent_form() {
    let err = failure(&["model", "curve", "--lens", "fe", "--theta-max", "1e300"]);
    assert!(err.contains("1e300") && !err.contains("000000000"), "{err}");
}

// Minor: `plot --out p` printed a Debug dump of plotters' backend error.
#[test]
fn a_plot_without_png_extension_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("fovea-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("p");
    let err = failure(&[
        "model",
        "plot",
        "--figure",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains(".png") && !err.contains('{'), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

// Item 10: `fovea simulate … | true` or `> /dev/full` panicked in println!.
#[test]
fn simulate_to_a_full_stdout_fails_without_a_panic() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        panic!("/dev/full is needed for this test");
    };
    let out = std::env::temp_dir().join(format!("fovea-full-{}.mcap", std::process::id()));
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes/sample-grey-160x120.ron");
    let status = std::process::Command::new(assert_cmd::cargo::cargo_bin("fovea"))
        .arg("simulate")
        .arg(&scene)
        .args(["--frames", "1", "-o"])
        .arg(&out)
        .stdout(full)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!status.status.success(), "{stderr}");
    assert_ne!(status.status.code(), Some(101), "{stderr}");
    std::fs::remove_file(&out).ok();
}
