//! Helpers shared by the integration tests. A test binary takes them with `mod common;`
//! (each binary compiles its own copy, so not every binary uses every helper).
#![allow(dead_code)]

use assert_cmd::Command;
use fovea::frame::{Frame, FramePool};
use fovea::source::pattern::{PatternSource, PatternSpec};
use fovea::source::{FrameSource, SourceError, SourceStats, StreamInfo};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A path in the source tree.
pub fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The `fovea` binary of this build.
pub fn fovea() -> Command {
    Command::cargo_bin("fovea").expect("the fovea binary is built for the tests")
}

/// Run a command and take what it printed, asserting success or failure (assert_cmd
/// prints the command, its status and both outputs when the assertion fails).
pub trait Run {
    /// Stdout of a run that must succeed.
    fn ok_stdout(&mut self) -> Vec<u8>;
    /// Stdout, as JSON, of a run that must succeed.
    fn ok_json(&mut self) -> serde_json::Value;
    /// Stderr of a run that must fail; it must not be a panic.
    fn failed_stderr(&mut self) -> String;
}

impl Run for Command {
    fn ok_stdout(&mut self) -> Vec<u8> {
        self.assert().success().get_output().stdout.clone()
    }

    fn ok_json(&mut self) -> serde_json::Value {
        let out = self.ok_stdout();
        serde_json::from_slice(&out).unwrap_or_else(|e| {
            panic!(
                "stdout is not JSON ({e}):\n{}",
                String::from_utf8_lossy(&out)
            )
        })
    }

    fn failed_stderr(&mut self) -> String {
        let out = self.assert().failure().get_output().clone();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!err.contains("panicked"), "the command panicked:\n{err}");
        err
    }
}

/// What to run to get the tests' Python venv.
pub const PYTHON_SETUP: &str = "scripts/setup-python.sh";

/// The test venv's interpreter (`target/py-venv`, built by `scripts/setup-python.sh`; or
/// `$FOVEA_PYTHON`), checked to run `import {modules}`: a test that needs it fails, with
/// what to run, when it or `packages` (named for the message) is missing.
pub fn venv_python(modules: &str, packages: &str) -> PathBuf {
    let py = match std::env::var_os("FOVEA_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_TARGET_TMPDIR"))
            .parent()
            .expect("the target directory")
            .join("py-venv/bin/python"),
    };
    assert!(
        py.exists(),
        "{} not found: run {PYTHON_SETUP} (it builds the venv this test needs; or set \
         FOVEA_PYTHON)",
        py.display()
    );
    let check = std::process::Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; run {PYTHON_SETUP}", py.display()));
    assert!(
        check.status.success(),
        "{} lacks {packages} (tests/python/requirements.txt): run {PYTHON_SETUP}\n{}",
        py.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    py
}

/// A test pattern at most every `every` (a camera's pace, not the CPU's).
pub struct Paced {
    inner: PatternSource,
    every: Duration,
    last: Option<Instant>,
}

impl FrameSource for Paced {
    fn stream(&self) -> &StreamInfo {
        self.inner.stream()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.inner.stop()
    }
    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        if let Some(t) = self.last {
            if let Some(left) = self.every.checked_sub(t.elapsed()) {
                std::thread::sleep(left);
            }
        }
        self.last = Some(Instant::now());
        self.inner.next_frame(pool, timeout)
    }
    fn stats(&self) -> SourceStats {
        self.inner.stats()
    }
}

pub fn pattern(spec: &str, every: Duration) -> Box<dyn FrameSource> {
    let spec: PatternSpec = spec.parse().unwrap();
    Box::new(Paced {
        inner: PatternSource::new(spec).unwrap(),
        every,
        last: None,
    })
}

/// The ROS 2 graph's liveliness tokens (`@ros2_lv/**`) `session` sees, sorted.
#[cfg(feature = "zenoh")]
pub fn ros_tokens(session: &zenoh::Session) -> Vec<String> {
    use zenoh::Wait;
    let replies = session
        .liveliness()
        .get("@ros2_lv/**")
        .timeout(Duration::from_secs(2))
        .wait()
        .unwrap();
    let mut keys = Vec::new();
    while let Ok(r) = replies.recv() {
        if let Ok(s) = r.result() {
            keys.push(s.key_expr().as_str().to_string());
        }
    }
    keys.sort();
    keys
}
