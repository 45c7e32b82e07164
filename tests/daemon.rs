//! `fovea daemon` driven as a process: its config check, the sd_notify protocol against a
//! socket the test binds, SIGHUP with a valid and an invalid config, SIGTERM during a
//! recording, a source that vanishes and returns, a disk that fills (a tmpfs, where the
//! test may mount one), and the unit file checked by `systemd-analyze`.
//!
//! Every wait is bounded; a daemon still running when its test ends is killed.

use fovea::frame::FramePool;
use fovea::record::RecordingReader;
use std::io::Read;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_fovea");
/// The longest any wait of these tests lasts.
const WAIT: Duration = Duration::from_secs(60);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn recording() -> PathBuf {
    root().join("recordings/sim-waf-checkerboard-640x480.mcap")
}

/// One small view keeps the daemon's CPU use low on a shared machine.
const ONE_VIEW: &str = "ViewConfig(views: [(kind: Fovea(size: Some(48)))])";
const TWO_VIEWS: &str = "ViewConfig(views: [(kind: Fovea(size: Some(48))), (name: Some(\"small\"), kind: Fovea(size: Some(24)))])";

fn config(dir: &Path, source: &Path, record: Option<&str>, views: &str) -> PathBuf {
    std::fs::write(dir.join("views.ron"), views).unwrap();
    let record = record.map_or("None".to_string(), |r| format!("Some(({r}))"));
    let text = format!(
        "DaemonConfig(\n    stats_interval_s: 0.5,\n    cameras: [(\n        name: \"cam\",\n        \
         source: \"replay:{}\",\n        calibration: \"{}\",\n        views: Some(\"views.ron\"),\n        \
         record: {record},\n    )],\n)\n",
        source.display(),
        root().join("calib/example-waf.ron").display(),
    );
    let path = dir.join("fovea.ron");
    std::fs::write(&path, text).unwrap();
    path
}

/// A daemon child with its stderr in a file (read while it runs) and the notify socket.
struct Daemon {
    child: Child,
    log: PathBuf,
    /// Filled by a thread that reads the socket all the time, as systemd does: a notify
    /// socket nobody reads fills and blocks the sender.
    received: Arc<Mutex<Vec<(Instant, String)>>>,
    stop: Arc<AtomicBool>,
    /// Notify messages so far, with when they came.
    messages: Vec<(Instant, String)>,
}

impl Daemon {
    fn start(dir: &Path, config: &Path, extra: &[&str], watchdog_usec: Option<u64>) -> Daemon {
        Daemon::start_with(dir, config, extra, watchdog_usec, false)
    }

    /// `journal`: `$JOURNAL_STREAM` names the log file, as systemd names the journal's
    /// stream.
    fn start_with(
        dir: &Path,
        config: &Path,
        extra: &[&str],
        watchdog_usec: Option<u64>,
        journal: bool,
    ) -> Daemon {
        let sock_path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&sock_path);
        let socket = UnixDatagram::bind(&sock_path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let log = dir.join("daemon.log");
        // systemd sets WATCHDOG_PID to the service's pid: a shell that execs the daemon
        // keeps its own.
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "WATCHDOG_PID=$$ exec \"$0\" \"$@\"", BIN])
            .args(["daemon", "--config"])
            .arg(config)
            .args(extra)
            .env("NOTIFY_SOCKET", &sock_path)
            .env_remove("JOURNAL_STREAM")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap());
        if journal {
            use std::os::unix::fs::MetadataExt;
            let m = std::fs::metadata(&log).unwrap();
            cmd.env("JOURNAL_STREAM", format!("{}:{}", m.dev(), m.ino()));
        }
        match watchdog_usec {
            Some(us) => cmd.env("WATCHDOG_USEC", us.to_string()),
            None => cmd.env_remove("WATCHDOG_USEC").env("WATCHDOG_PID", "0"),
        };
        let received = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        {
            let (received, stop) = (received.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(n) = socket.recv(&mut buf) {
                        let m = String::from_utf8_lossy(&buf[..n]).into_owned();
                        received.lock().unwrap().push((Instant::now(), m));
                    }
                }
            });
        }
        Daemon {
            child: cmd.spawn().unwrap(),
            log,
            received,
            stop,
            messages: Vec::new(),
        }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Read the notify messages that came.
    fn drain(&mut self) {
        self.messages = self.received.lock().unwrap().clone();
    }

    /// Wait until `pred` holds of the messages and the log; panics (killing the child)
    /// after [`WAIT`].
    fn wait_for(&mut self, what: &str, pred: impl Fn(&[(Instant, String)], &str) -> bool) {
        let deadline = Instant::now() + WAIT;
        loop {
            self.drain();
            if pred(&self.messages, &self.log()) {
                return;
            }
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!(
                    "the daemon exited ({status}) before {what}; log:\n{}",
                    self.log()
                );
            }
            if Instant::now() > deadline {
                panic!(
                    "no {what} within {WAIT:?}; messages {:?}; log:\n{}",
                    self.texts(),
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn wait_log(&mut self, text: &str) {
        let t = text.to_string();
        self.wait_for(&format!("log line '{text}'"), move |_, log| {
            log.contains(&t)
        });
    }

    fn texts(&self) -> Vec<String> {
        self.messages.iter().map(|(_, m)| m.clone()).collect()
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{sig} failed");
    }

    /// SIGTERM and wait (bounded) for the exit; its exit code.
    fn terminate(&mut self) -> i32 {
        self.signal("TERM");
        let deadline = Instant::now() + WAIT;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                self.drain();
                return status.code().unwrap_or(-1);
            }
            if Instant::now() > deadline {
                panic!(
                    "the daemon did not exit within {WAIT:?} of SIGTERM; log:\n{}",
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn count(messages: &[(Instant, String)], line: &str) -> usize {
    messages
        .iter()
        .filter(|(_, m)| m.lines().any(|l| l == line))
        .count()
}

fn position(messages: &[(Instant, String)], from: usize, line: &str) -> Option<usize> {
    messages[from..]
        .iter()
        .position(|(_, m)| m.lines().any(|l| l == line))
        .map(|i| i + from)
}

/// Frames (sequence numbers) in every segment under `dir`, each opened with fovea's reader.
fn read_segments(dir: &Path) -> Vec<(PathBuf, Vec<u64>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    let pool = FramePool::new(4);
    files
        .into_iter()
        .map(|path| {
            let mut reader = RecordingReader::open(&path)
                .unwrap_or_else(|e| panic!("{}: does not open: {e}", path.display()));
            let mut seqs = Vec::new();
            while let Some(f) = reader
                .next_frame(&pool)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            {
                seqs.push(f.frame.sequence);
            }
            (path, seqs)
        })
        .collect()
}

fn check(config: &Path) -> (bool, String) {
    let out = Command::new(BIN)
        .args(["daemon", "--check", "--config"])
        .arg(config)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

/// `--check` of `config` rewritten as `text`, which it must refuse: what it printed.
fn refused(config: &Path, text: String) -> String {
    std::fs::write(config, text).unwrap();
    let (ok, printed) = check(config);
    assert!(!ok, "accepted:\n{printed}");
    printed
}

#[test]
fn check_accepts_the_example_and_names_file_line_camera_and_field() {
    let (ok, text) = check(&root().join("systemd/fovea.ron"));
    assert!(ok, "{text}");
    assert!(text.contains("valid: 1 camera(s)"), "{text}");

    let dir = tempfile::tempdir().unwrap();
    let good = config(dir.path(), &recording(), None, ONE_VIEW);
    let (ok, text) = check(&good);
    assert!(ok, "{text}");
    let good_text = std::fs::read_to_string(&good).unwrap();

    // An unknown field: file:line:column.
    let text = refused(&good, good_text.replace("views:", "veiws:"));
    assert!(
        text.contains(&format!("{}:7:", good.display())) && text.contains("veiws"),
        "{text}"
    );
    // A value out of range: the line, the camera and the field.
    let text = refused(
        &good,
        good_text.replace(
            "record: None",
            "record: Some((dir: \"rec\", segment_mb: 4, budget_mb: 5))",
        ),
    );
    assert!(
        text.contains(&format!(
            "{}:8: camera 'cam': record.budget_mb: must be at least 2 × segment_mb = 8",
            good.display()
        )),
        "{text}"
    );
    // A daemon-wide value out of range: the field.
    let text = refused(
        &good,
        good_text.replace(
            "stats_interval_s: 0.5,",
            "stats_interval_s: 0.5,\n    cpu_latency_us: Some(2000000),",
        ),
    );
    assert!(
        text.contains("cpu_latency_us: 2000000 is out of range: expected 0 to 1000000 µs"),
        "{text}"
    );
    // A calibration that is not there: the camera and the file.
    let text = refused(
        &good,
        good_text.replace("example-waf.ron", "no-such-calibration.ron"),
    );
    assert!(
        text.contains("camera 'cam': calibration") && text.contains("no-such-calibration.ron"),
        "{text}"
    );
    // Each cause once.
    assert_eq!(
        text.matches("No such file or directory").count(),
        1,
        "{text}"
    );
}

/// READY after the first frame, WATCHDOG at its cadence, STATUS with live figures;
/// SIGHUP with a valid config (views swapped, the recording untouched: no sequence gap)
/// and with an invalid one (rejected, the old one goes on); SIGTERM: STOPPING, exit 0,
/// every segment complete and readable.
#[test]
fn notify_protocol_reloads_and_sigterm_during_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let cfg = config(
        dir.path(),
        &recording(),
        Some(&format!("dir: \"{}\"", rec.display())),
        ONE_VIEW,
    );
    let mut d = Daemon::start(dir.path(), &cfg, &[], Some(400_000));
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    let ready = position(&d.messages, 0, "READY=1").unwrap();
    // The first READY comes after the first frame: its status shows frames.
    assert!(
        d.messages[ready].1.contains("STATUS=cam: "),
        "{:?}",
        d.texts()
    );
    // Pings at half of 400 ms: wait for 5 (≈ 1 s), and a status line with figures.
    d.wait_for("5 WATCHDOG=1", |m, _| count(m, "WATCHDOG=1") >= 5);
    d.wait_for("STATUS with fps", |m, _| {
        m.iter()
            .any(|(_, s)| s.starts_with("STATUS=cam: ") && s.contains(" fps, latency p50 "))
    });

    // A valid reload: two views now.
    std::fs::write(dir.path().join("views.ron"), TWO_VIEWS).unwrap();
    let from = d.messages.len();
    d.signal("HUP");
    d.wait_for("RELOADING=1 then READY=1", move |m, _| {
        position(m, from, "RELOADING=1").is_some_and(|r| position(m, r + 1, "READY=1").is_some())
    });
    let r = position(&d.messages, from, "RELOADING=1").unwrap();
    assert!(
        d.messages[r].1.contains("MONOTONIC_USEC="),
        "{:?}",
        d.messages[r]
    );
    d.wait_log("reloaded: cam: views swapped");

    // An invalid reload: rejected with the reason; the old config goes on.
    let good = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        good.replace("stats_interval_s: 0.5", "stats_interval_s: -1.0"),
    )
    .unwrap();
    let from = d.messages.len();
    d.signal("HUP");
    d.wait_for("READY=1 after the rejected reload", move |m, _| {
        position(m, from, "RELOADING=1").is_some_and(|r| position(m, r + 1, "READY=1").is_some())
    });
    d.wait_log("reload rejected, the running configuration goes on");
    let log = d.log();
    assert!(
        log.contains("stats_interval_s: -1 is out of range"),
        "{log}"
    );
    let after = d.messages.len();
    d.wait_for("pings after the rejected reload", move |m, _| {
        m[after..]
            .iter()
            .filter(|(_, s)| s.lines().any(|l| l == "WATCHDOG=1"))
            .count()
            >= 3
    });
    assert!(d
        .messages
        .iter()
        .any(|(_, s)| s.contains("last reload rejected")));

    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    assert!(
        d.texts().iter().any(|m| m.starts_with("STOPPING=1")),
        "{:?}",
        d.texts()
    );
    let segments = read_segments(&rec);
    assert!(!segments.is_empty(), "no segment in {}", rec.display());
    assert!(
        std::fs::read_dir(&rec)
            .unwrap()
            .flatten()
            .all(|e| !e.file_name().to_string_lossy().ends_with(".part")),
        "a .part file was left"
    );
    // Realtime replay: the recorder keeps every frame the source gave, through the reload.
    let seqs: Vec<u64> = segments.iter().flat_map(|(_, s)| s.clone()).collect();
    assert!(seqs.len() >= 20, "{} frames", seqs.len());
    for w in seqs.windows(2) {
        assert_eq!(w[1], w[0] + 1, "a gap in the recorded sequence: {seqs:?}");
    }
}

/// The replay file renamed away: the source is lost, the daemon reconnects with backoff
/// and keeps the watchdog fed meanwhile; renamed back: frames flow again.
#[test]
fn a_source_that_vanishes_and_returns_keeps_the_watchdog_fed() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("camera.mcap");
    std::fs::copy(recording(), &src).unwrap();
    let cfg = config(dir.path(), &src, None, ONE_VIEW);
    let mut d = Daemon::start(dir.path(), &cfg, &[], Some(400_000));
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    std::fs::rename(&src, dir.path().join("away.mcap")).unwrap();
    d.wait_log("source lost");
    let lost_at = d.messages.len();
    // While it is gone: pings go on (wait for 5 after the loss, about a second).
    d.wait_for("pings while reconnecting", move |m, _| {
        m[lost_at..]
            .iter()
            .filter(|(_, s)| s.lines().any(|l| l == "WATCHDOG=1"))
            .count()
            >= 5
    });
    d.wait_for("STATUS reconnecting", |m, _| {
        m.iter().any(|(_, s)| s.contains("cam: reconnecting ("))
    });
    std::fs::rename(dir.path().join("away.mcap"), &src).unwrap();
    d.wait_log("reconnected");
    let back = d.messages.len();
    d.wait_for("STATUS with frames after the return", move |m, _| {
        m[back..]
            .iter()
            .any(|(_, s)| s.starts_with("STATUS=cam: ") && s.contains(" fps"))
    });
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
}

/// Two cameras, one of them unplugged at start: the other streams, the daemon becomes
/// ready with the failure in STATUS, and the missing one is retried (its error logged
/// once, not at every attempt).
#[test]
fn a_camera_missing_at_start_never_stops_the_other() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("views.ron"), ONE_VIEW).unwrap();
    let cfg = dir.path().join("fovea.ron");
    std::fs::write(
        &cfg,
        format!(
            "DaemonConfig(stats_interval_s: 0.5, cameras: [\n\
             (name: \"left\", source: \"v4l2:/dev/fovea-test-not-plugged\", calibration: \"{c}\", views: Some(\"views.ron\")),\n\
             (name: \"right\", source: \"replay:{r}\", calibration: \"{c}\", views: Some(\"views.ron\")),\n])\n",
            c = root().join("calib/example-waf.ron").display(),
            r = recording().display(),
        ),
    )
    .unwrap();
    let mut d = Daemon::start(dir.path(), &cfg, &[], Some(400_000));
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    d.wait_for("STATUS with both cameras", |m, _| {
        m.iter().any(|(_, s)| {
            s.contains("left: not started, retrying: ")
                && s.contains("right: ")
                && s.contains(" fps")
        })
    });
    // Retries at 0.5 s, 1 s, 2 s…: wait for a few, then the error must be logged once.
    std::thread::sleep(Duration::from_secs(2));
    let log = d.log();
    assert_eq!(log.matches("camera left: cannot start").count(), 1, "{log}");
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
}

/// Mounts a small tmpfs at `dir` (root only); unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A disk that fills: recording stops with the error in the log and in STATUS, the views
/// go on, recording resumes once space returns, and every segment left is readable.
#[test]
fn a_full_disk_stops_recording_views_go_on_and_recording_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    let Some(_mount) = Tmpfs::mount(&rec, "4m") else {
        eprintln!(
            "SKIPPED a_full_disk_stops_recording…: cannot mount a tmpfs (needs root); the \
             disk-full path is then only covered by record::rolling's unit tests"
        );
        return;
    };
    // Leave about 0.6 MiB free: recording fills it within a second or two.
    let filler = rec.join("filler");
    let mut f = std::fs::File::create(&filler).unwrap();
    std::io::Write::write_all(&mut f, &vec![1u8; 3400 << 10]).unwrap();
    drop(f);
    let cfg = config(
        dir.path(),
        &recording(),
        Some(&format!(
            "dir: \"{}\", segment_mb: 1, budget_mb: 64, resume_free_mb: Some(2), retry_s: 0.2",
            rec.display()
        )),
        ONE_VIEW,
    );
    let mut d = Daemon::start(dir.path(), &cfg, &[], Some(400_000));
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    d.wait_log("recording stopped, the disk is full");
    d.wait_for("STATUS recording STOPPED", |m, _| {
        m.iter()
            .any(|(_, s)| s.contains("recording STOPPED (") && s.contains("No space left"))
    });
    // The views go on: STATUS frame counts keep growing, pings keep coming.
    let frames = |m: &[(Instant, String)]| -> Vec<u64> {
        m.iter()
            .filter_map(|(_, s)| {
                let i = s.find(" frames; recording")?;
                s[..i].rsplit(' ').next()?.parse().ok()
            })
            .collect()
    };
    let before = *frames(&d.messages).last().unwrap();
    d.wait_for("frames after the disk filled", move |m, _| {
        frames(m).last().is_some_and(|&n| n > before + 10)
    });
    // Space returns.
    std::fs::remove_file(&filler).unwrap();
    d.wait_log("recording resumed into");
    d.wait_for("STATUS recording again", |m, _| {
        m.iter()
            .rev()
            .find(|(_, s)| s.starts_with("STATUS=cam:"))
            .is_some_and(|(_, s)| !s.contains("STOPPED"))
    });
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    let segments = read_segments(&rec);
    assert!(segments.len() >= 2, "{segments:?}");
    for (path, seqs) in &segments {
        assert!(!seqs.is_empty(), "{}: no readable frame", path.display());
    }
    let log = d.log();
    assert_eq!(
        log.matches("recording stopped, the disk is full").count(),
        1,
        "each stop reported once:\n{log}"
    );
}

fn systemd_analyze() -> Option<PathBuf> {
    ["/usr/bin/systemd-analyze", "/bin/systemd-analyze"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
}

/// `systemd-analyze verify` is clean and `security --offline=true` exposure ≤ 2.5.
#[test]
fn the_unit_file_verifies_and_its_exposure_is_at_most_2_5() {
    let Some(analyze) = systemd_analyze() else {
        panic!(
            "systemd-analyze is missing: install Debian's `systemd` package \
             (scripts/setup-system.sh does)"
        );
    };
    let dir = tempfile::tempdir().unwrap();
    // The unit as install.sh writes it, pointing at the binary under test.
    let unit = std::fs::read_to_string(root().join("systemd/fovea.service"))
        .unwrap()
        .replace("/usr/local/bin/fovea", BIN);
    let path = dir.path().join("fovea.service");
    std::fs::write(&path, unit).unwrap();
    let out = Command::new(&analyze)
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && text.trim().is_empty(),
        "verify: {text}"
    );
    let out = Command::new(&analyze)
        .args(["security", "--offline=true", "--no-pager"])
        .arg(&path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let exposure: f64 = text
        .lines()
        .find_map(|l| l.split("Overall exposure level for fovea.service: ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no exposure level in: {text}"));
    assert!(exposure <= 2.5, "exposure {exposure}:\n{text}");
}

/// install.sh into a staging directory: every file in place, the config passes the check.
#[test]
fn install_script_stages_everything_and_keeps_an_existing_config() {
    let dir = tempfile::tempdir().unwrap();
    let run = || {
        let out = Command::new("sh")
            .arg(root().join("systemd/install.sh"))
            .env("DESTDIR", dir.path())
            .env("FOVEA_BIN", BIN)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{text}");
        text
    };
    let text = run();
    assert!(text.contains("fovea.ron: valid: 1 camera(s)"), "{text}");
    for f in [
        "usr/local/bin/fovea",
        "usr/local/share/fovea/calib/example-waf.ron",
        "etc/systemd/system/fovea.service",
        "etc/udev/rules.d/60-fovea.rules",
        "etc/fovea/fovea.ron",
        "etc/fovea/example-waf.ron",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} not installed");
    }
    let config = dir.path().join("etc/fovea/fovea.ron");
    let mut edited = String::new();
    std::fs::File::open(&config)
        .unwrap()
        .read_to_string(&mut edited)
        .unwrap();
    edited.push_str("// edited by the operator\n");
    std::fs::write(&config, &edited).unwrap();
    let text = run();
    assert!(text.contains("kept the existing"), "{text}");
    assert_eq!(std::fs::read_to_string(&config).unwrap(), edited);
}

/// Under systemd (`$JOURNAL_STREAM` names stderr) the log is in the journal's format:
/// `<priority>message`, no timestamp (the journal adds its own).
#[test]
fn under_systemd_the_log_is_in_the_journal_format() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), &recording(), None, ONE_VIEW);
    let mut d = Daemon::start_with(dir.path(), &cfg, &[], None, true);
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    assert_eq!(d.terminate(), 0);
    let log = d.log();
    let lines: Vec<&str> = log.lines().collect();
    assert!(lines.len() >= 3, "{log}");
    for l in &lines {
        assert!(
            l.starts_with("<6>") || l.starts_with("<4>") || l.starts_with("<3>"),
            "not journal format: {l:?}"
        );
    }
    assert!(log.contains("<6>ready: cam: "), "{log}");
}

/// A recording damaged in the middle (as a flaky USB link or a bad disk would): the daemon
/// replays what is readable, loops, stays ready and stops cleanly.
#[test]
fn corrupt_frames_do_not_stop_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("damaged.mcap");
    let mut bytes = std::fs::read(recording()).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 4096] {
        *b ^= 0x5a;
    }
    std::fs::write(&src, &bytes).unwrap();
    let cfg = config(dir.path(), &src, None, ONE_VIEW);
    let mut d = Daemon::start(dir.path(), &cfg, &[], Some(400_000));
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    // Two passes over the file (30 frames at 15 fps): more frames than it holds whole.
    d.wait_for("frames past a loop", |m, _| {
        m.iter().any(|(_, s)| {
            s.find(" frames")
                .and_then(|i| s[..i].rsplit(' ').next()?.parse::<u64>().ok())
                .is_some_and(|n| n > 30)
        })
    });
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    assert!(!d.log().contains("panicked"), "{}", d.log());
}

/// `cpu_latency_us`: held from the start (where the device may be written: as root) and
/// withdrawn when the daemon exits; elsewhere the log says why and the camera runs anyway.
#[test]
fn a_cpu_latency_request_is_held_while_the_daemon_runs_and_withdrawn_after() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), &recording(), None, ONE_VIEW);
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "stats_interval_s: 0.5,",
        "stats_interval_s: 0.5,\n    cpu_latency_us: Some(9),",
    );
    std::fs::write(&cfg, text).unwrap();
    let mut d = Daemon::start(dir.path(), &cfg, &[], None);
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    let held = d
        .log()
        .contains("cpu_latency_us: the host's cores wake within 9 µs");
    if held {
        assert!(fovea::cpu_latency::current_us().unwrap() <= 9);
    } else {
        let log = d.log();
        assert!(
            log.contains("cpu_latency_us: cannot hold a CPU wake-up latency of 9 µs")
                && log.contains("running without it"),
            "{log}"
        );
    }
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    if held {
        assert_ne!(
            fovea::cpu_latency::current_us().unwrap(),
            9,
            "withdrawn at exit"
        );
    }
}

/// PNG snapshots: the views of every N-th frame as complete PNG files, only the views
/// asked for; a view that the camera's set lacks is a --check error naming it.
#[test]
fn snapshots_write_whole_pngs_of_the_views_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), &recording(), None, TWO_VIEWS);
    let text = std::fs::read_to_string(&cfg).unwrap();
    let with = |views: &str| {
        text.replace(
            "record: None,",
            &format!("record: None,\n        snapshots: Some((dir: \"snap\", every: 2, views: Some([{views}]))),"),
        )
    };
    std::fs::write(&cfg, with("\"nope\"")).unwrap();
    let (ok, out) = check(&cfg);
    assert!(!ok, "{out}");
    assert!(
        out.contains("camera 'cam': snapshots.views") && out.contains("\"nope\""),
        "{out}"
    );
    std::fs::write(&cfg, with("\"small\"")).unwrap();
    let (ok, out) = check(&cfg);
    assert!(ok, "{out}");
    let mut d = Daemon::start(dir.path(), &cfg, &[], None);
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    let snap = dir.path().join("snap");
    let deadline = Instant::now() + WAIT;
    let pngs = loop {
        let names: Vec<String> = std::fs::read_dir(&snap)
            .map(|r| {
                r.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        if names.iter().filter(|n| n.ends_with(".png")).count() >= 3 || Instant::now() > deadline {
            break names;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    let done: Vec<&String> = pngs.iter().filter(|n| n.ends_with(".png")).collect();
    assert!(done.len() >= 3, "{pngs:?}\n{}", d.log());
    let mut seqs = Vec::new();
    for name in done {
        assert!(
            name.starts_with("small-"),
            "{name}: only the view asked for"
        );
        let seq: u64 = name
            .trim_start_matches("small-")
            .trim_end_matches(".png")
            .parse()
            .unwrap();
        seqs.push(seq);
        let bytes = std::fs::read(snap.join(name)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{name}");
    }
    // Every second frame: each snapshot at or past the next multiple of 2.
    seqs.sort_unstable();
    for w in seqs.windows(2) {
        assert!(w[1] >= w[0] - w[0] % 2 + 2, "{seqs:?}");
    }
}

/// The rolling recorder carries the attention stream: each segment holds, on its
/// `/STREAM/attention` channel, the stage's output for frames it holds.
#[test]
fn the_rolling_recorder_records_the_attention_stream_beside_the_frames() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let views = "ViewConfig(views: [(kind: Polar(rings: Some(48), sectors: Some(96)))])";
    let cfg = config(
        dir.path(),
        &recording(),
        Some(&format!("dir: \"{}\"", rec.display())),
        views,
    );
    let text = std::fs::read_to_string(&cfg).unwrap();
    let text = text.replace(
        "record: Some(",
        "attention: Some((view: \"polar\")),\n        record: Some(",
    );
    std::fs::write(&cfg, text).unwrap();
    let (ok, out) = check(&cfg);
    assert!(ok, "{out}");
    let mut d = Daemon::start(dir.path(), &cfg, &[], None);
    d.wait_for("READY=1", |m, _| count(m, "READY=1") == 1);
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(d.terminate(), 0, "log:\n{}", d.log());
    let pool = FramePool::new(4);
    let (mut frames, mut messages) = (0usize, 0usize);
    for (path, _) in read_segments(&rec) {
        let mut reader = RecordingReader::open(&path).unwrap();
        reader.keep_json(true);
        let mut seqs = std::collections::BTreeSet::new();
        while let Some(f) = reader.next_frame(&pool).unwrap() {
            seqs.insert(f.frame.sequence as u32);
        }
        let json = reader.take_json();
        let channels = reader.json_channels();
        if !json.is_empty() {
            assert_eq!(channels.len(), 1, "{}", path.display());
            assert!(channels[0].topic.ends_with("/attention"), "{channels:?}");
        }
        for m in &json {
            assert!(
                seqs.contains(&m.sequence),
                "{}: message {} without its frame",
                path.display(),
                m.sequence
            );
            let v: serde_json::Value = serde_json::from_str(&m.json).unwrap();
            assert_eq!(v["view"], "polar");
        }
        frames += seqs.len();
        messages += json.len();
    }
    assert!(frames > 5, "{frames} frames recorded\n{}", d.log());
    // Every frame but the last few in flight at the stop has its message.
    assert!(
        messages + 4 >= frames && messages > 0,
        "{messages} messages for {frames} frames\n{}",
        d.log()
    );
}
