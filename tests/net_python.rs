//! A running `fovea daemon` (a replay, network on a free loopback port) and a Python
//! subscriber (PyPI `eclipse-zenoh`, tests/python/zenoh_sub.py) that decodes the views with
//! the README's header layout alone: its pixels equal what `fovea views` writes for the
//! same frame, exported from the recording by `fovea recording export`.
//!
//! The interpreter is the venv of scripts/setup-python.sh (`target/py-venv`) or
//! `FOVEA_PYTHON`; missing, the test fails naming the setup command. Every wait is bounded.

#![allow(clippy::unwrap_used, clippy::expect_used)]
#![cfg(feature = "zenoh")]

mod common;
use common::*;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);

/// A port nothing listens on now (bound and released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn wait_exit(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "{what} did not end within {WAIT:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

const VIEWS: &str = "ViewConfig(views: [(kind: Fovea(size: Some(48))), \
                     (adwaf: (rmax_px: 40.0), kind: Whole())])";

#[test]
fn a_python_subscriber_decodes_the_daemons_views_as_fovea_views_writes_them() {
    let py = common::venv_python("zenoh", "eclipse-zenoh");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let recording = repo("recordings/sim-waf-checkerboard-640x480.mcap");
    let calib = repo("calib/example-waf.ron");
    std::fs::write(d.join("views.ron"), VIEWS).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let config = d.join("fovea.ron");
    std::fs::write(
        &config,
        format!(
            "DaemonConfig(\n    stats_interval_s: 0.5,\n    network: Some((listen: [\"{endpoint}\"])),\n    \
             publish: (shared_memory_mb: 0),\n    cameras: [(name: \"cam\", source: \"pattern:GREY:64x48@30\", \
             calibration: \"{}\", views: Some(\"views.ron\"))],\n)\n",
            calib.display()
        ),
    )
    .unwrap();
    let log = d.join("daemon.log");
    let daemon = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .args(["daemon", "--config"])
        .arg(&config)
        .arg("--source")
        .arg(format!("replay:{}", recording.display()))
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut daemon = Kill(daemon);
    let read_log = || std::fs::read_to_string(&log).unwrap_or_default();
    let deadline = Instant::now() + WAIT;
    while !read_log().contains("publishing on fovea/cam") {
        assert!(
            daemon.0.try_wait().unwrap().is_none(),
            "the daemon exited:\n{}",
            read_log()
        );
        assert!(Instant::now() < deadline, "not publishing:\n{}", read_log());
        std::thread::sleep(Duration::from_millis(50));
    }

    let out = d.join("py");
    std::fs::create_dir(&out).unwrap();
    let sub = Command::new(&py)
        .arg(repo("tests/python/zenoh_sub.py"))
        .arg(&endpoint)
        .arg("cam")
        .arg(&out)
        .arg("30")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut sub = Kill(sub);
    let status = wait_exit(&mut sub.0, "the Python subscriber");
    let mut err = String::new();
    if let Some(mut e) = sub.0.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    assert!(
        status.success(),
        "zenoh_sub.py failed: {err}\ndaemon log:\n{}",
        read_log()
    );
    // The status line counts what the network sink sent and dropped.
    let deadline = Instant::now() + WAIT;
    while !read_log().contains(", network ") {
        assert!(
            Instant::now() < deadline,
            "no network figures:\n{}",
            read_log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = daemon.0.kill();
    let _ = daemon.0.wait();
    let line = read_log()
        .lines()
        .rev()
        .find(|l| l.contains(", network "))
        .unwrap()
        .to_string();
    assert!(
        line.contains(" sent, ") && line.contains(" dropped"),
        "{line}"
    );

    // A publishing option out of range is a --check error naming it.
    let bad = d.join("bad.ron");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&config)
            .unwrap()
            .replace("shared_memory_mb: 0", "shared_memory_mb: 0, depth: 0"),
    )
    .unwrap();
    let checked = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .args(["daemon", "--check", "--config"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&checked.stderr);
    assert!(
        !checked.status.success() && err.contains("publish.depth"),
        "{err}"
    );

    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("info.json")).unwrap()).unwrap();
    // The README's scheduling advice, from Python: Zenoh's receive thread on a 0.1 ms
    // slice, read back where the kernel keeps custom slices (Linux 6.12 on).
    let slices = result["slices"]
        .as_object()
        .expect("the slices the subscriber set");
    assert!(
        slices.keys().any(|n| n.starts_with("net-")),
        "Zenoh's net thread among them: {slices:?}"
    );
    if fovea::net::slice::kernel_keeps_custom_slices() {
        assert!(
            slices.values().all(|us| us.as_u64() == Some(100)),
            "{slices:?}"
        );
    }
    let sequence = result["sequence"].as_u64().unwrap();

    // The recording's frame that the replay (looping) delivered as `sequence`.
    let exported = d.join("frames");
    fovea()
        .args(["recording", "export"])
        .arg(&recording)
        .arg("--out-dir")
        .arg(&exported)
        .arg("--gray")
        .assert()
        .success();
    let mut frames: Vec<(u64, PathBuf)> = std::fs::read_dir(&exported)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter_map(|p| {
            let stem = p.file_stem()?.to_str()?.to_string();
            let seq = stem.rsplit('_').next()?.parse().ok()?;
            Some((seq, p))
        })
        .collect();
    frames.sort();
    let (first, last) = (frames[0].0, frames[frames.len() - 1].0);
    let recorded = first + (sequence - first) % (last - first + 1);
    let frame = &frames
        .iter()
        .find(|(s, _)| *s == recorded)
        .unwrap_or_else(|| panic!("no recorded frame {recorded} for #{sequence}"))
        .1;

    let views_out = d.join("views");
    fovea()
        .args(["views", "--calib"])
        .arg(&calib)
        .arg("--input")
        .arg(frame)
        .arg("--config")
        .arg(d.join("views.ron"))
        .arg("--out-dir")
        .arg(&views_out)
        .assert()
        .success();
    for (i, name) in ["fovea", "whole"].into_iter().enumerate() {
        let header = &result["views"][name];
        let png = image::open(views_out.join(format!("{name}.png")))
            .unwrap()
            .to_luma8();
        assert_eq!(header["format"], "GREY");
        assert_eq!(header["width"], png.width());
        assert_eq!(header["height"], png.height());
        assert_eq!(header["sequence"], sequence);
        assert_eq!(header["clock"], 2, "the recording's clock");
        assert_eq!(header["view_hash"], info["views"][i]["params_hash"]);
        assert_eq!(header["calibration_hash"], info["calibration"]["hash"]);
        let raw = std::fs::read(out.join(format!("{name}.raw"))).unwrap();
        let want = png.as_raw();
        let differ = raw.iter().zip(want.iter()).filter(|(a, b)| a != b).count();
        assert_eq!(raw.len(), want.len(), "{name}");
        assert_eq!(
            differ,
            0,
            "{name}: {differ} of {} pixels differ from fovea views' for frame #{sequence}",
            raw.len()
        );
    }
}
