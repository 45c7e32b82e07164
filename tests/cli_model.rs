//! The `fovea model …` and `fovea paper` command-line contract: other tools parse this
//! output, so its shape is tested, not only its exit code.

mod common;
use common::*;

use serde_json::Value;

fn json(args: &[&str]) -> Value {
    let out = fovea().args(args).ok_stdout();
    serde_json::from_slice(&out).unwrap_or_else(|e| panic!("{args:?}: not JSON: {e}"))
}

fn stderr_of_failure(args: &[&str]) -> String {
    let out = fovea()
        .args(args)
        .assert()
        .failure()
        .get_output()
        .stderr
        .clone();
    String::from_utf8(out).unwrap()
}

#[test]
fn curve_json_has_the_documented_shape() {
    for lens in ["adwaf", "lp", "fe", "phc", "waf", "klens"] {
        let v = json(&["model", "curve", "--lens", lens, "--json"]);
        assert_eq!(v["lens"], lens);
        let points = v["points"].as_array().unwrap();
        assert_eq!(points.len(), 101, "{lens}: default 101 samples");
        let first = &points[0];
        let last = &points[100];
        assert_eq!(first["theta_deg"].as_f64().unwrap(), 0.0);
        assert!((last["theta_deg"].as_f64().unwrap() - 60.0).abs() < 1e-12);
        for key in ["theta_deg", "h", "r", "dr_dh", "r_over_h"] {
            assert!(first[key].is_number(), "{lens}: {key} missing");
        }
        assert_eq!(first["r"].as_f64().unwrap(), 0.0);
        assert!((last["h"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        // Evenly spaced in θ.
        let step = points[1]["theta_deg"].as_f64().unwrap();
        assert!((step - 0.6).abs() < 1e-12, "{lens}: step {step}");
    }
    let v = json(&[
        "model",
        "curve",
        "--lens",
        "adwaf",
        "--samples",
        "7",
        "--json",
    ]);
    assert_eq!(v["points"].as_array().unwrap().len(), 7);
    assert!((v["points"][6]["r"].as_f64().unwrap() - 1.0).abs() < 1e-14);
}

#[test]
fn curve_table_is_aligned_text() {
    let out = fovea()
        .args(["model", "curve", "--lens", "phc", "--samples", "3"])
        .ok_stdout();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(lines.len(), 4, "{text}");
    assert!(lines[0].starts_with("theta_deg"));
    let widths: Vec<usize> = lines.iter().map(|l| l.len()).collect();
    assert!(widths.windows(2).all(|w| w[0] == w[1]), "{text}");
}

#[test]
fn inverse_json_marks_points_outside_the_field_of_view() {
    let v = json(&[
        "model",
        "inverse",
        "--lens",
        "waf",
        "--r",
        "0,0.5,0.99995,2,-0.1",
        "--json",
    ]);
    let p = v["points"].as_array().unwrap();
    assert_eq!(p.len(), 5);
    assert_eq!(p[0]["theta_deg"].as_f64().unwrap(), 0.0);
    assert!(p[1]["theta_deg"].as_f64().unwrap() > 0.0);
    assert!(p[1].get("error").is_none());
    for bad in [&p[3], &p[4]] {
        assert!(bad["theta_deg"].is_null());
        assert!(bad["error"].as_str().unwrap().contains("outside"));
    }
}

#[test]
fn inverse_agrees_with_curve() {
    let curve = json(&[
        "model",
        "curve",
        "--lens",
        "klens",
        "--samples",
        "11",
        "--json",
    ]);
    let rs: Vec<String> = curve["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| format!("{}", p["r"].as_f64().unwrap()))
        .collect();
    let inv = json(&[
        "model",
        "inverse",
        "--lens",
        "klens",
        "--r",
        &rs.join(","),
        "--json",
    ]);
    for (c, i) in curve["points"]
        .as_array()
        .unwrap()
        .iter()
        .zip(inv["points"].as_array().unwrap())
    {
        let (a, b) = (
            c["theta_deg"].as_f64().unwrap(),
            i["theta_deg"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
}

#[test]
fn negative_values_are_accepted_in_both_spellings() {
    let a = json(&[
        "model",
        "curve",
        "--lens",
        "waf",
        "--waf=-0.1,-0.2,2.0",
        "--samples",
        "3",
        "--json",
    ]);
    let b = json(&[
        "model",
        "curve",
        "--lens",
        "waf",
        "--waf",
        "-0.1,-0.2,2.0",
        "--samples",
        "3",
        "--json",
    ]);
    assert_eq!(a, b);
    assert_eq!(a["parameters"]["Waf"]["a"][0].as_f64().unwrap(), -0.1);
}

#[test]
fn a_flag_the_lens_does_not_take_is_an_error() {
    let err = stderr_of_failure(&["model", "curve", "--lens", "fe", "--theta0", "10"]);
    assert!(err.contains("--lens fe does not take --theta0"), "{err}");
    let err = stderr_of_failure(&["model", "curve", "--lens", "adwaf", "--fk1", "3"]);
    assert!(err.contains("does not take --fk1"), "{err}");
    let err = stderr_of_failure(&["model", "curve", "--lens", "waf", "--c", "1,1,1,1"]);
    assert!(err.contains("does not take --c"), "{err}");
}

#[test]
fn invalid_parameters_are_reported_by_name() {
    let err = stderr_of_failure(&["model", "curve", "--lens", "adwaf", "--theta1", "5"]);
    assert!(err.contains("theta1"), "{err}");
    let err = stderr_of_failure(&[
        "model",
        "curve",
        "--lens",
        "waf",
        "--waf",
        "0.2646,-1.2751,1.0",
    ]);
    assert!(err.contains("folds over"), "{err}");
    let err = stderr_of_failure(&["model", "curve", "--lens", "adwaf", "--c", "1,1,1"]);
    assert!(err.contains("exactly 4"), "{err}");
    let err = stderr_of_failure(&["model", "curve", "--lens", "nope"]);
    assert!(err.contains("unknown lens"), "{err}");
    let err = stderr_of_failure(&["model", "curve", "--lens", "phc", "--theta-max", "90"]);
    assert!(err.contains("theta_max"), "{err}");
}

#[test]
fn klens_without_fk1_is_slope_continuous() {
    let v = json(&[
        "model",
        "curve",
        "--lens",
        "klens",
        "--samples",
        "2",
        "--json",
    ]);
    assert!(v["parameters"]["K"]["fk1"].is_null());
    let with = json(&[
        "model",
        "curve",
        "--lens",
        "klens",
        "--fk1",
        "5",
        "--samples",
        "2",
        "--json",
    ]);
    assert_eq!(with["parameters"]["K"]["fk1"].as_f64().unwrap(), 5.0);
    assert_ne!(v["points"][0]["dr_dh"], with["points"][0]["dr_dh"]);
}

#[test]
fn paper_json_lists_four_comparisons_with_both_sides() {
    let v = json(&["paper", "--json"]);
    let all = v.as_array().unwrap();
    assert_eq!(all.len(), 4);
    for c in all {
        assert!(!c["paper"].as_array().unwrap().is_empty());
        assert!(!c["ours"].as_array().unwrap().is_empty());
        assert!(c["explanation"].as_str().unwrap().len() > 40);
    }
    let text = fovea().arg("paper").ok_stdout();
    let text = String::from_utf8(text).unwrap();
    assert!(text.contains("13.5") && text.contains("why:"));
}

#[test]
fn plots_are_written_as_png() {
    let dir = std::env::temp_dir().join(format!("fovea-plot-{}", std::process::id()));
    for fig in ["4", "8", "12"] {
        let out = dir.join(format!("fig{fig}.png"));
        fovea()
            .args([
                "model",
                "plot",
                "--figure",
                fig,
                "--out",
                out.to_str().unwrap(),
            ])
            .assert()
            .success();
        let bytes = std::fs::read(&out).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "fig {fig}");
        assert!(bytes.len() > 10_000, "fig {fig}: {} bytes", bytes.len());
    }
    let err = stderr_of_failure(&["model", "plot", "--figure", "5", "--out", "x.png"]);
    assert!(err.contains("4, 8 and 12"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
