//! `ZENOH_RUNTIME`, which Zenoh reads once per process: a value Zenoh would panic on is
//! refused with an error naming it, and the value the README advises a local client
//! (`LOCAL_SUBSCRIBER_RUNTIME`) is one Zenoh runs with, and so is the scheduler slice it
//! advises (`shorten_zenoh_slices`, read back from the kernel); the publisher's delivery
//! threads run on the slice it is given, its rendering threads on the kernel's. In a
//! binary of their own, one at a time, because the variable and the threads are the whole
//! process's.
//!
//! Every wait is bounded; the sessions talk over 127.0.0.1 only.

#![allow(clippy::unwrap_used, clippy::expect_used)]
#![cfg(feature = "zenoh")]

mod common;

use fovea::calib::Calibration;
use fovea::net::config::NetConfig;
use fovea::net::slice::{kernel_keeps_custom_slices, slice_us};
use fovea::net::{
    loopback_locator, open_session, shorten_zenoh_slices, subscriber_config, Clock, NetCamera,
    PublishOptions, LOCAL_SUBSCRIBER_RUNTIME, RUNTIME_ENV,
};
use fovea::pipeline::Pipeline;
use fovea::view::ViewConfig;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The tests change the whole process's Zenoh threads: one at a time.
static PROCESS: Mutex<()> = Mutex::new(());

#[test]
fn a_bad_zenoh_runtime_is_refused_and_the_advised_one_delivers_samples() {
    let _one = PROCESS.lock().unwrap_or_else(PoisonError::into_inner);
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
    let sample = put_until_one_arrives(&put, &sub, "ping")
        .expect("a sample through the advised runtime within 30 s");
    assert_eq!(sample.payload().to_bytes().as_ref(), b"ping");
    // Zenoh runs with it: its receive tasks are handed over, so no `rx` thread exists.
    let threads: Vec<String> = slices().into_iter().map(|(name, _)| name).collect();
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
    if kernel_keeps_custom_slices() {
        for (tid, name) in &changed {
            assert_eq!(slice_us(*tid).unwrap(), 100, "thread {name}");
        }
    }
    // And back to the default.
    let back = shorten_zenoh_slices(0).unwrap();
    assert_eq!(back.len(), changed.len());
    // Samples still arrive (put until one does: a put that may drop is not promised to
    // arrive, and one single put once failed to under the whole suite's load).
    let again = put_until_one_arrives(&put, &sub, "pong");
    assert!(
        again.is_some(),
        "a sample after the slices changed, within 30 s"
    );
}

/// Put `payload` every 100 ms until `sub` receives a sample (`None` after 30 s).
fn put_until_one_arrives(
    put: &zenoh::pubsub::Publisher<'_>,
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    payload: &str,
) -> Option<zenoh::sample::Sample> {
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        put.put(payload).wait().unwrap();
        if let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(100)) {
            return Some(sample);
        }
    }
    None
}

/// This process's threads as (name, slice µs).
fn slices() -> Vec<(String, u64)> {
    std::fs::read_dir("/proc/self/task")
        .unwrap()
        .flatten()
        .filter_map(|t| {
            let tid: i64 = t.file_name().to_str()?.parse().ok()?;
            let name = std::fs::read_to_string(t.path().join("comm")).ok()?;
            Some((name.trim().to_string(), slice_us(tid).ok()?))
        })
        .collect()
}

#[test]
fn the_publishers_delivery_threads_run_on_the_slice_it_is_given_and_its_renderers_do_not() {
    let _one = PROCESS.lock().unwrap_or_else(PoisonError::into_inner);
    std::env::remove_var(RUNTIME_ENV);
    let net = NetConfig {
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..NetConfig::default()
    };
    let session = open_session(net.zenoh_config().unwrap()).unwrap();
    let endpoint = loopback_locator(&session).expect("a loopback locator");
    let client = zenoh::open(subscriber_config(&endpoint, false).unwrap())
        .wait()
        .unwrap();
    let sub = client
        .declare_subscriber("fovea/sliced/view/*")
        .wait()
        .unwrap();
    let calibration = Calibration::load(&common::repo("calib/example-waf.ron")).unwrap();
    let views: ViewConfig = ron::from_str(
        "ViewConfig(views: [(kind: Fovea(size: Some(64))), \
         (adwaf: (rmax_px: 48.0), kind: Whole())])",
    )
    .unwrap();
    let mut camera = NetCamera::declare(
        &session,
        "sliced",
        &calibration,
        &views,
        Clock::Synthetic,
        PublishOptions::default(),
    )
    .unwrap();
    let e = camera.set_scheduler_slice(50).unwrap_err();
    assert!(e.to_string().contains("50"), "{e}");
    camera.set_scheduler_slice(300).unwrap();
    let pipeline = Pipeline::builder()
        .source_factory(
            "pattern",
            Box::new(|| {
                Ok(common::pattern(
                    "GREY:320x240@100",
                    Duration::from_millis(10),
                ))
            }),
        )
        .calibration(calibration)
        .views(views)
        .sink(Box::new(camera.sink()))
        .start()
        .unwrap();
    // Views arrive (the subscription reaches the publisher after a while).
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut got = 0;
    while got < 4 && Instant::now() < deadline {
        if sub
            .recv_timeout(Duration::from_millis(100))
            .ok()
            .flatten()
            .is_some()
        {
            got += 1;
        }
    }
    assert_eq!(got, 4, "views through the sliced threads within 30 s");
    let seen = slices();
    pipeline.stop();
    let of = |prefix: &str| -> Vec<&(String, u64)> {
        seen.iter().filter(|(n, _)| n.starts_with(prefix)).collect()
    };
    let delivery = ["fovea-sink-zeno", "fovea-zv-", "tx-", "net-"].map(of);
    let rendering = ["fovea-process", "fovea-view-", "fovea-capture"].map(of);
    for (group, threads) in delivery.iter().chain(&rendering).enumerate() {
        assert!(!threads.is_empty(), "group {group}: no thread in {seen:?}");
    }
    if kernel_keeps_custom_slices() {
        for (name, us) in delivery.iter().flatten() {
            assert_eq!(*us, 300, "delivery thread {name}: {seen:?}");
        }
        for (name, us) in rendering.iter().flatten() {
            assert_ne!(*us, 300, "rendering thread {name}: {seen:?}");
        }
    }
}
