//! `fovea::daemon` embedded in a program: a subscriber that stops reading stalls nobody,
//! and a reload swaps the views under a subscription that stays (no new subscribe).

use fovea::daemon::{check, Daemon, Signals};
use fovea::pipeline::{Event, Status, Subscription};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn a_stalled_subscriber_stalls_nobody_and_a_reload_keeps_subscriptions() {
    let dir = tempfile::tempdir().unwrap();
    let views = dir.path().join("views.ron");
    std::fs::write(&views, "ViewConfig(views: [(kind: Fovea(size: Some(48)))])").unwrap();
    let cfg = dir.path().join("fovea.ron");
    std::fs::write(
        &cfg,
        format!(
            "DaemonConfig(cameras: [(name: \"cam\", source: \"replay:{}\", calibration: \"{}\", \
             views: Some(\"views.ron\"))])",
            root()
                .join("recordings/sim-waf-checkerboard-640x480.mcap")
                .display(),
            root().join("calib/example-waf.ron").display()
        ),
    )
    .unwrap();
    let checked = check(&cfg, &[]).unwrap();
    let mut daemon = Daemon::new(checked, Vec::new());
    let (tx, rx) = crossbeam_channel::bounded::<(Subscription, Subscription)>(4);
    daemon.on_camera_start(move |name, handle| {
        assert_eq!(name, "cam");
        // One that never reads (depth 1), one that does.
        let stalled = handle.subscribe(None, 1);
        let reader = handle.subscribe(None, 64);
        let _ = tx.send((stalled, reader));
    });
    let signals = Signals::default();
    let flags = signals.clone();
    let running = std::thread::spawn(move || daemon.run(&flags));
    let stop = |running: std::thread::JoinHandle<_>| {
        signals.terminate.store(true, Ordering::SeqCst);
        let r: Result<(), fovea::daemon::DaemonError> = running.join().unwrap();
        r.unwrap();
    };
    let (stalled, reader) = rx.recv_timeout(WAIT).expect("the camera started");
    // The reader gets frames while the other subscriber reads nothing.
    let frames_of = |name: &str, n: usize| {
        let deadline = Instant::now() + WAIT;
        let mut got = 0;
        let mut changed = false;
        while got < n {
            assert!(Instant::now() < deadline, "{got} of {n} '{name}' frames");
            match reader.recv_timeout(Duration::from_millis(200)) {
                Some(Event::Frame(v)) if &*v.view == name => got += 1,
                Some(Event::Status(Status::ViewsChanged(_))) => changed = true,
                _ => {}
            }
        }
        changed
    };
    frames_of("fovea", 20);
    // A reload with another view set: the same subscription sees the change and the new
    // view's frames.
    std::fs::write(
        &views,
        "ViewConfig(views: [(name: Some(\"small\"), kind: Fovea(size: Some(24)))])",
    )
    .unwrap();
    signals.reload.store(true, Ordering::SeqCst);
    let changed = frames_of("small", 10);
    assert!(changed, "no ViewsChanged before the new view's frames");
    // The stalled one lost its oldest events (counted) instead of holding anything up.
    assert!(
        stalled.dropped() > 0,
        "the stalled subscriber dropped nothing"
    );
    assert!(
        rx.try_recv().is_err(),
        "the camera was restarted, not reconfigured"
    );
    stop(running);
}
