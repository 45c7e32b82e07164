//! The `fovea` binary at run time: bundled data found wherever the binary is (no path
//! compiled in), each cause of an error printed once, and stdout closed or full.

mod common;
use common::*;

use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// A copy of the binary in `dir/bin/fovea`, as if installed or copied to a robot.
fn copied_binary(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let exe = bin.join("fovea");
    std::fs::copy(env!("CARGO_BIN_EXE_fovea"), &exe).unwrap();
    exe
}

/// Run `exe` in `cwd` with no `FOVEA_DATA_DIR` (or the one given).
fn run(exe: &Path, cwd: &Path, data_dir: Option<&Path>, args: &[&str]) -> Output {
    let mut cmd = Command::new(exe);
    cmd.current_dir(cwd).args(args).env_remove("FOVEA_DATA_DIR");
    if let Some(dir) = data_dir {
        cmd.env("FOVEA_DATA_DIR", dir);
    }
    cmd.output().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const PATTERN: &[&str] = &[
    "run",
    "--source",
    "pattern:YUYV:640x480@30",
    "--pace",
    "fast",
    "--frames",
    "2",
];

#[test]
fn run_with_no_calibration_anywhere_names_the_flag_and_every_place_looked() {
    for system in ["/usr/local/share/fovea", "/usr/share/fovea"] {
        assert!(
            !Path::new(system).join("calib/example-waf.ron").exists(),
            "{system} holds an installed calibration: this test needs a machine without one"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let exe = copied_binary(dir.path());
    let out = run(&exe, dir.path(), None, PATTERN);
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    for needle in [
        "give --calib FILE.ron",
        "calib/example-waf.ron",
        "$FOVEA_DATA_DIR (not set)",
        &format!(
            "{} (installed beside the executable)",
            dir.path().join("share/fovea").display()
        ),
        "/usr/local/share/fovea",
        "/usr/share/fovea",
        "set FOVEA_DATA_DIR",
    ] {
        assert!(err.contains(needle), "{needle:?} missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_copied_binary_finds_its_data_through_the_variable_or_an_installed_share_dir() {
    let dir = tempfile::tempdir().unwrap();
    let exe = copied_binary(dir.path());
    let out = run(&exe, dir.path(), Some(&repo("")), PATTERN);
    assert!(out.status.success(), "FOVEA_DATA_DIR: {}", stderr(&out));
    assert!(
        stderr(&out).contains("calib/example-waf.ron"),
        "{}",
        stderr(&out)
    );

    let share = dir.path().join("share/fovea/calib");
    std::fs::create_dir_all(&share).unwrap();
    std::fs::copy(repo("calib/example-waf.ron"), share.join("example-waf.ron")).unwrap();
    let out = run(&exe, dir.path(), None, PATTERN);
    let err = stderr(&out);
    assert!(out.status.success(), "share/fovea: {err}");
    assert!(
        err.contains(&share.join("example-waf.ron").display().to_string()),
        "{err}"
    );
}

#[test]
fn a_missing_calibration_prints_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.ron");
    let mut args = PATTERN.to_vec();
    let missing_arg = missing.display().to_string();
    args.extend(["--calib", &missing_arg]);
    let out = run(
        Path::new(env!("CARGO_BIN_EXE_fovea")),
        dir.path(),
        None,
        &args,
    );
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains(&missing_arg), "{err}");
    assert_eq!(
        err.matches("No such file or directory").count(),
        1,
        "the cause must be printed exactly once: {err}"
    );
}

/// A pipe whose reading end is already closed: every write to the other end is EPIPE.
fn closed_pipe() -> Stdio {
    let mut fds = [0; 2];
    // SAFETY: `fds` has room for the two descriptors pipe(2) returns; the read end is
    // closed at once and the write end is owned by the `OwnedFd` alone.
    unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
        libc::close(fds[0]);
        Stdio::from(OwnedFd::from_raw_fd(fds[1]))
    }
}

#[test]
fn a_closed_stdout_is_a_quiet_success() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("sim.mcap");
    let cases: Vec<Vec<String>> = vec![
        vec!["paper".into()],
        vec![
            "simulate".into(),
            repo("tests/scenes/checkerboard-waf.ron")
                .display()
                .to_string(),
            "--frames".into(),
            "1".into(),
            "-o".into(),
            recording.display().to_string(),
        ],
    ];
    for args in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_fovea"))
            .args(&args)
            .stdout(closed_pipe())
            .output()
            .unwrap();
        let err = stderr(&out);
        assert!(out.status.success(), "{args:?}: {:?}: {err}", out.status);
        assert!(err.is_empty(), "{args:?}: nothing on stderr, got: {err}");
    }
}

#[test]
fn a_full_stdout_is_an_error_that_says_so() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .arg("paper")
        .stdout(full)
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("error: writing to stdout: No space left on device"),
        "{err}"
    );
}

#[test]
fn bench_accuracy_refuses_an_unknown_view_name_and_lists_the_known_ones() {
    let out = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .current_dir(repo(""))
        .args(["bench", "accuracy", "--views", "whole,nope", "--no-python"])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("no view named 'nope': the view set has whole, fovea, parafovea, polar, rf"),
        "{err}"
    );
}

// Issue 16's leftover: `fovea run --record` from a replay copied the replayed recording's
// calibration reference ("cam.ron", relative to *that* recording), so the new recording
// named a file that is not beside it and could not be replayed.
#[test]
fn a_recording_made_from_a_replay_names_the_calibration_it_was_made_with() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    std::fs::copy(repo("calib/example-waf.ron"), a.join("cam.ron")).unwrap();
    let first = a.join("first.mcap");
    fovea()
        .args([
            "record",
            "--calibration",
            "cam.ron",
            "--frames",
            "4",
            "--source",
        ])
        .arg(format!(
            "replay:{}",
            repo("recordings/sim-waf-checkerboard-640x480.mcap").display()
        ))
        .arg("-o")
        .arg(&first)
        .assert()
        .success();
    let second = b.join("second.mcap");
    fovea()
        .current_dir(dir.path())
        .args(["run", "--pace", "fast", "--source"])
        .arg(format!("replay:{}", first.display()))
        .arg("--record")
        .arg(&second)
        .assert()
        .success();
    let info = fovea()
        .args(["recording", "info", "--json"])
        .arg(&second)
        .ok_json();
    let reference = info["streams"][0]["info"]["calibration"]
        .as_str()
        .unwrap_or_else(|| panic!("no calibration reference: {info}"))
        .to_string();
    assert_eq!(
        Path::new(&reference),
        std::fs::canonicalize(a.join("cam.ron")).unwrap(),
        "{info}"
    );
    // And it replays from anywhere, finding that file.
    let out = fovea()
        .current_dir(&b)
        .args(["run", "--pace", "fast", "--json", "--source"])
        .arg(format!("replay:{}", second.display()))
        .ok_json();
    assert_eq!(out["frames_out"], 4, "{out}");
}

#[test]
fn rust_log_is_read_and_a_value_that_does_not_parse_is_said_once() {
    let run_with = |value: &str| {
        Command::new(env!("CARGO_BIN_EXE_fovea"))
            .args(PATTERN)
            .env("FOVEA_DATA_DIR", env!("CARGO_MANIFEST_DIR"))
            .env("RUST_LOG", value)
            .output()
            .unwrap()
    };
    let out = run_with("fovea=loud");
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert_eq!(
        err.matches("RUST_LOG is not a list of level directives")
            .count(),
        1,
        "{err}"
    );
    assert!(
        err.contains("\"off\", \"error\", \"warn\""),
        "what it expected: {err}"
    );
    let out = run_with("warn,fovea::pipeline=debug,zenoh_transport=trace");
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!stderr(&out).contains("RUST_LOG"), "{}", stderr(&out));
}
