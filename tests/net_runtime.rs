//! `ZENOH_RUNTIME`, which Zenoh reads once per process: a value Zenoh would panic on is
//! refused with an error naming it, and the value the README advises a local client
//! (`LOCAL_SUBSCRIBER_RUNTIME`) is one Zenoh runs with, and so is the scheduler slice it
//! advises (`shorten_zenoh_slices`, read back from the kernel). One test, in a binary of
//! its own, because the variable and the threads are the whole process's.
//!
//! Every wait is bounded; the sessions talk over 127.0.0.1 only.

#![allow(clippy::unwrap_used, clippy::expect_used)]
#![cfg(feature = "zenoh")]

use fovea::net::config::NetConfig;
use fovea::net::{
    loopback_locator, open_session, shorten_zenoh_slices, subscriber_config,
    LOCAL_SUBSCRIBER_RUNTIME, RUNTIME_ENV,
};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[test]
fn a_bad_zenoh_runtime_is_refused_and_the_advised_one_delivers_samples() {
    let net = NetConfig {
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..NetConfig::default()
    };
    // Before any session: Zenoh would panic on this when its runtime starts.
    std::env::set_var(RUNTIME_ENV, "(rx: (handover: gpu))");
    let err = open_session(net.zenoh_config().unwrap()).expect_err("a bad ZENOH_RUNTIME refused");
    let msg = err.to_string();
    assert!(
        msg.contains("ZENOH_RUNTIME") && msg.contains("gpu"),
        "the error names the variable and its value: {msg}"
    );
    let err = subscriber_config("tcp/127.0.0.1:7447", true).expect_err("refused for a client too");
    assert!(err.to_string().contains("ZENOH_RUNTIME"), "{err}");

    std::env::set_var(RUNTIME_ENV, LOCAL_SUBSCRIBER_RUNTIME);
    let publisher = open_session(net.zenoh_config().unwrap()).unwrap();
    let endpoint = loopback_locator(&publisher).expect("a loopback locator");
    let client = zenoh::open(subscriber_config(&endpoint, true).unwrap())
        .wait()
        .unwrap();
    let sub = client.declare_subscriber("fovea/rt/test").wait().unwrap();
    let put = publisher.declare_publisher("fovea/rt/test").wait().unwrap();
    // The subscription reaches the publisher after a while: put until one arrives.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut got = None;
    while got.is_none() && Instant::now() < deadline {
        put.put("ping").wait().unwrap();
        got = sub.recv_timeout(Duration::from_millis(100)).ok().flatten();
    }
    let sample = got.expect("a sample through the advised runtime within 30 s");
    assert_eq!(sample.payload().to_bytes().as_ref(), b"ping");
    // Zenoh runs with it: its receive tasks are handed over, so no `rx` thread exists.
    let threads: Vec<String> = std::fs::read_dir("/proc/self/task")
        .unwrap()
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
        .map(|c| c.trim().to_string())
        .collect();
    assert!(
        threads.iter().any(|t| t.starts_with("net-")),
        "a net runtime thread: {threads:?}"
    );
    assert!(
        !threads.iter().any(|t| t.starts_with("rx-")),
        "no rx runtime thread when rx is handed over to net: {threads:?}"
    );
    // The client's scheduling advice: every Zenoh thread of the process on a 0.1 ms slice,
    // read back from the kernel where it keeps custom slices (Linux 6.12 on).
    let changed = shorten_zenoh_slices(100).unwrap();
    assert!(
        changed.iter().any(|(_, n)| n.starts_with("net-")),
        "the net thread is among those changed: {changed:?}"
    );
    if fovea::net::slice::kernel_keeps_custom_slices() {
        for (tid, name) in &changed {
            assert_eq!(
                fovea::net::slice::slice_us(*tid).unwrap(),
                100,
                "thread {name}"
            );
        }
    }
    // And back to the default.
    let back = shorten_zenoh_slices(0).unwrap();
    assert_eq!(back.len(), changed.len());
    // Samples still arrive.
    put.put("pong").wait().unwrap();
    let again = sub.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(again.is_some(), "a sample after the slices changed");
}
