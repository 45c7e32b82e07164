//! The Zenoh sink in process, on 127.0.0.1 only: a late joiner gets the next frame and the
//! `info` reply that describes it; a subscriber that never reads loses samples on its side
//! and never stalls the pipeline; the sink's figures account for every view it was
//! offered; shared memory carries large samples between two sessions of one host.
//!
//! Every wait is bounded.

#![allow(clippy::unwrap_used, clippy::expect_used)]
#![cfg(feature = "zenoh")]

mod common;
use common::*;

use fovea::calib::Calibration;
use fovea::net::config::NetConfig;
use fovea::net::header::HEADER_LEN;
use fovea::net::{
    loopback_locator, open_session, subscriber_config, Clock, NetCamera, PublishOptions, ViewHeader,
};
use fovea::pipeline::{Pipeline, Stats};
use fovea::source::{FrameSource, StreamInfo};
use fovea::view::ViewConfig;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

const WAIT: Duration = Duration::from_secs(30);

fn calibration() -> Calibration {
    Calibration::load(&repo("calib/example-waf.ron")).unwrap()
}

fn views() -> ViewConfig {
    ron::from_str(
        "ViewConfig(views: [(kind: Fovea(size: Some(64))), \
         (adwaf: (rmax_px: 48.0), kind: Whole())])",
    )
    .unwrap()
}

/// The daemon side: a session listening on a free loopback port, and its endpoint.
fn publisher_session(shm: bool) -> (zenoh::Session, String) {
    let net = NetConfig {
        listen: vec!["tcp/127.0.0.1:0".into()],
        ..NetConfig::default()
    };
    let mut config = net.zenoh_config().unwrap();
    if !shm {
        config
            .insert_json5("transport/shared_memory/enabled", "false")
            .unwrap();
    }
    let session = open_session(config).unwrap();
    let endpoint = loopback_locator(&session).expect("a loopback locator");
    (session, endpoint)
}

/// A subscriber's session connected to `endpoint`.
fn client(endpoint: &str, shm: bool) -> zenoh::Session {
    zenoh::open(subscriber_config(endpoint, shm).unwrap())
        .wait()
        .unwrap()
}

fn start(net: &NetCamera, views: ViewConfig, spec: &str, every: Duration) -> Pipeline {
    let spec = spec.to_string();
    Pipeline::builder()
        .source_factory("pattern", Box::new(move || Ok(pattern(&spec, every))))
        .calibration(calibration())
        .views(views)
        .sink(Box::new(net.sink()))
        .start()
        .unwrap()
}

fn wait_frames(p: &Pipeline, n: u64) -> Stats {
    let deadline = Instant::now() + WAIT;
    loop {
        let s = p.stats();
        if s.frames_out >= n {
            return s;
        }
        assert!(Instant::now() < deadline, "no {n} frames: {}", s.line());
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn info(session: &zenoh::Session, camera: &str) -> serde_json::Value {
    let replies = session
        .get(format!("fovea/{camera}/info"))
        .timeout(Duration::from_secs(5))
        .wait()
        .unwrap();
    let reply = replies.recv().expect("an info reply");
    let sample = reply.result().expect("an info sample");
    serde_json::from_slice(&sample.payload().to_bytes()).unwrap()
}

/// Camera `name` on `session`: the test calibration, `views`, a synthetic clock and a
/// shared-memory pool of `shm_mb` MiB (0: off).
fn camera(session: &zenoh::Session, name: &str, views: &ViewConfig, shm_mb: u32) -> NetCamera {
    NetCamera::declare(
        session,
        name,
        &calibration(),
        views,
        Clock::Synthetic,
        options(shm_mb),
    )
    .unwrap()
}

fn options(shm_mb: u32) -> PublishOptions {
    PublishOptions {
        shared_memory_mb: shm_mb,
        ..PublishOptions::default()
    }
}

#[test]
fn a_late_joiner_gets_the_next_frame_and_an_info_reply_that_describes_it() {
    let (session, endpoint) = publisher_session(false);
    let net = camera(&session, "cam", &views(), 0);
    let pipeline = start(&net, views(), "GREY:320x240@100", Duration::from_millis(10));
    let before = wait_frames(&pipeline, 5);

    let late = client(&endpoint, false);
    let info = info(&late, "cam");
    assert_eq!(info["header_version"], 1);
    assert_eq!(info["header_len"], 96);
    assert_eq!(info["clock"], "synthetic");
    assert_eq!(info["stream"]["format"]["width"], 320);
    let names: Vec<&str> = info["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["fovea", "whole"]);
    assert_eq!(info["views"][0]["width"], 64);
    assert_eq!(info["views"][0]["format"], "GREY");
    assert!(info["calibration"]["ron"]
        .as_str()
        .unwrap()
        .contains("Calibration("));

    let sub = late
        .declare_subscriber("fovea/cam/view/fovea")
        .wait()
        .unwrap();
    let sample = sub
        .recv_timeout(WAIT)
        .unwrap()
        .expect("a view within the wait");
    let bytes = sample.payload().to_bytes();
    let (h, pixels) = ViewHeader::read(&bytes).unwrap();
    assert!(
        h.sequence + 1 >= before.frames_out,
        "a frame published after joining (#{}), not an old one ({} were out before)",
        h.sequence,
        before.frames_out
    );
    assert_eq!((h.width, h.height, h.stride), (64, 64, 64));
    assert_eq!(pixels.len(), 64 * 64);
    assert_eq!(h.clock, Clock::Synthetic);
    assert_eq!(
        format!("{:016x}", h.view_hash),
        info["views"][0]["params_hash"].as_str().unwrap()
    );
    assert_eq!(
        format!("{:016x}", h.calibration_hash),
        info["calibration"]["hash"].as_str().unwrap()
    );
    assert!(h.published_unix_ns <= h.sent_unix_ns);
    let stats = pipeline.stop();
    stats.result().unwrap();
    let sink = stats.sinks.iter().find(|s| s.name == "zenoh").unwrap();
    assert!(sink.consumed > 0);
    assert!(sink
        .report
        .as_ref()
        .unwrap()
        .summary
        .contains("views published"));
}

#[test]
fn a_subscriber_that_never_reads_loses_samples_and_never_stalls_the_pipeline() {
    let (session, endpoint) = publisher_session(false);
    let net = camera(&session, "cam", &views(), 0);
    // A subscriber whose callback blocks at its first sample until the test ends: the
    // session's reading stops, the TCP window fills, the publisher's queue fills.
    let stuck = client(&endpoint, false);
    let (release_tx, release_rx) = crossbeam_channel::bounded::<()>(1);
    let received = Arc::new(AtomicU64::new(0));
    let r = received.clone();
    let _sub = stuck
        .declare_subscriber("fovea/cam/view/*")
        .callback(move |_| {
            r.fetch_add(1, Ordering::Relaxed);
            let _ = release_rx.recv_timeout(WAIT);
        })
        .wait()
        .unwrap();
    // And one that reads everything it gets.
    let healthy = client(&endpoint, false);
    let read = Arc::new(AtomicU64::new(0));
    let h = read.clone();
    let _reader = healthy
        .declare_subscriber("fovea/cam/view/*")
        .callback(move |_| {
            h.fetch_add(1, Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // Large views at 200 frames/s: far more than a reader that never reads takes.
    let big: ViewConfig =
        ron::from_str("ViewConfig(views: [(kind: Fovea(size: Some(256)))])").unwrap();
    let pipeline = start(&net, big, "GREY:640x480@200", Duration::from_millis(5));
    std::thread::sleep(Duration::from_secs(3));
    let mid = pipeline.stats();
    std::thread::sleep(Duration::from_secs(1));
    let stats = pipeline.stats();
    let _ = release_tx.send(());
    let stats_end = pipeline.stop();
    stats_end.result().unwrap();
    let sink = stats_end.sinks.iter().find(|s| s.name == "zenoh").unwrap();
    // Frames kept flowing through the pipeline and the sink while the reader was stuck.
    assert!(
        stats.frames_out > mid.frames_out + 20,
        "the pipeline went on: {} then {}",
        mid.frames_out,
        stats.frames_out
    );
    assert!(stats.frames_out > 50, "{}", stats.line());
    assert!(
        sink.consumed * 2 >= stats_end.views_out && sink.consumed > 50,
        "the sink kept sending: {} of {} views consumed, {} dropped",
        sink.consumed,
        stats_end.views_out,
        sink.dropped
    );
    let read = read.load(Ordering::Relaxed);
    assert!(
        read * 2 >= sink.consumed && read > 100,
        "the other subscriber was not held up: it read {read} of {} sent",
        sink.consumed
    );
    assert!(
        received.load(Ordering::Relaxed) <= 2,
        "the stuck subscriber read {}",
        received.load(Ordering::Relaxed)
    );
    // Every view offered to the sink is either sent or counted as dropped.
    assert_eq!(
        sink.consumed + sink.dropped,
        stats_end.views_out,
        "consumed {} + dropped {} = views out {}",
        sink.consumed,
        sink.dropped,
        stats_end.views_out
    );
}

/// The Zenoh sink's closing report of a stopped pipeline.
fn zenoh_summary(stats: &Stats) -> String {
    stats
        .sinks
        .iter()
        .find(|s| s.name == "zenoh")
        .and_then(|s| s.report.clone())
        .expect("the zenoh sink's report")
        .summary
}

/// One 256×256 `fovea` view (64 KiB in GREY: above the shared-memory threshold).
fn fovea_256() -> ViewConfig {
    ron::from_str("ViewConfig(views: [(kind: Fovea(size: Some(256)))])").unwrap()
}

/// A publisher with shared memory on and camera `cam` (that view, a pool of `shm_mb`
/// MiB), a client with shared memory on subscribed to the view, the subscription given
/// time to reach the publisher.
fn fovea_256_through_shm(
    shm_mb: u32,
) -> (
    zenoh::Session,
    NetCamera,
    zenoh::Session,
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) {
    let (session, endpoint) = publisher_session(true);
    let net = camera(&session, "cam", &fovea_256(), shm_mb);
    let reader = client(&endpoint, true);
    let sub = reader
        .declare_subscriber("fovea/cam/view/fovea")
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    (session, net, reader, sub)
}

#[test]
fn large_views_go_through_shared_memory_between_sessions_of_one_host() {
    let (_session, net, _reader, sub) = fovea_256_through_shm(8);
    let pipeline = start(
        &net,
        fovea_256(),
        "GREY:320x240@100",
        Duration::from_millis(10),
    );
    let (mut shm, mut got) = (0, 0);
    let deadline = Instant::now() + WAIT;
    while shm < 3 && Instant::now() < deadline {
        if let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(200)) {
            got += 1;
            if sample.payload().as_shm().is_some() {
                shm += 1;
            }
            let bytes = sample.payload().to_bytes();
            let (h, pixels) = ViewHeader::read(&bytes).unwrap();
            assert_eq!((h.width, h.height, pixels.len()), (256, 256, 65536));
        }
    }
    let stats = pipeline.stop();
    let summary = zenoh_summary(&stats);
    assert!(
        shm >= 3,
        "{shm} of {got} samples in shared memory; {summary}"
    );
    assert!(
        !summary.contains("(0 through shared memory"),
        "the sink wrote them into its pool: {summary}"
    );
}

/// The 256×256 GREY `fovea` view ([`fovea_256`]) of the first `n` frames of `spec`, rendered by a
/// pipeline without sinks (into its heap), by sequence.
fn heap_views(spec: &str, n: usize) -> std::collections::HashMap<u64, Vec<u8>> {
    let spec = spec.to_string();
    let pipeline = Pipeline::builder()
        .source_factory(
            "pattern",
            Box::new(move || Ok(pattern(&spec, Duration::from_millis(10)))),
        )
        .calibration(calibration())
        .views(fovea_256())
        .start()
        .unwrap();
    let sub = pipeline.subscribe(None, 256);
    let mut out = std::collections::HashMap::new();
    let deadline = Instant::now() + WAIT;
    while out.len() < n && Instant::now() < deadline {
        if let Some(fovea::pipeline::Event::Frame(f)) = sub.recv_timeout(Duration::from_millis(200))
        {
            assert!(f.image.data.lent().is_none(), "no sink lends buffers here");
            out.insert(f.sequence, f.image.data.to_vec());
        }
    }
    pipeline.stop();
    out
}

#[test]
fn views_are_sent_from_the_shared_memory_they_were_rendered_in_and_held_samples_stay_intact() {
    // A 1 MiB pool: half of it (7 buffers of this 64 KiB view) is lent to the pipeline.
    let (session, net, _reader, sub) = fovea_256_through_shm(1);
    // A second client without shared memory (a remote one): it gets the same bytes copied
    // into the transport.
    let remote = client(&loopback_locator(&session).unwrap(), false);
    let remote_sub = remote
        .declare_subscriber("fovea/cam/view/fovea")
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let spec = "GREY:320x240@100";
    let pipeline = start(&net, fovea_256(), spec, Duration::from_millis(10));
    // Read 24 samples and let them go, hold the next 12 (more than the lent buffers) with
    // a copy of each as it came, read 16 more.
    let mut held = Vec::new();
    let mut seen = Vec::new();
    let deadline = Instant::now() + WAIT;
    while seen.len() < 52 && Instant::now() < deadline {
        let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let bytes = sample.payload().to_bytes().to_vec();
        let (h, pixels) = ViewHeader::read(&bytes).unwrap();
        assert_eq!((h.width, h.height, pixels.len()), (256, 256, 65536));
        seen.push((
            h.sequence,
            pixels.to_vec(),
            sample.payload().as_shm().is_some(),
        ));
        if (25..=36).contains(&seen.len()) {
            held.push((sample, bytes));
        }
    }
    let stats = pipeline.stop();
    assert_eq!(
        seen.len(),
        52,
        "52 samples within the wait: {}",
        stats.line()
    );
    // Lent samples are put by the sink's thread, copied ones (while the 12 held samples
    // keep the pool full) by the view's lane: still in the order of their frames.
    assert!(
        seen.windows(2).all(|w| w[0].0 < w[1].0),
        "samples in frame order: {:?}",
        seen.iter().map(|s| s.0).collect::<Vec<_>>()
    );
    let mut copied = Vec::new();
    while let Ok(Some(sample)) = remote_sub.recv_timeout(Duration::from_millis(200)) {
        assert!(
            sample.payload().as_shm().is_none(),
            "no shared memory for it"
        );
        let bytes = sample.payload().to_bytes();
        let (h, pixels) = ViewHeader::read(&bytes).unwrap();
        copied.push((h.sequence, pixels.to_vec()));
    }
    assert!(
        copied.len() >= 40,
        "{} samples to the remote client",
        copied.len()
    );
    assert!(
        copied.windows(2).all(|w| w[0].0 < w[1].0),
        "the remote client's samples in frame order"
    );
    // What a subscriber holds is never written over: the pipeline rendered the next
    // frames elsewhere.
    for (sample, at_arrival) in &held {
        let now = sample.payload().to_bytes();
        assert!(
            now.as_ref() == at_arrival.as_slice(),
            "held sample of frame {} changed",
            ViewHeader::read(at_arrival).unwrap().0.sequence
        );
    }
    let summary = zenoh_summary(&stats);
    let figure = |after: &str| -> u64 {
        let rest = &summary[summary
            .find(after)
            .unwrap_or_else(|| panic!("{after:?} in {summary}"))
            + after.len()..];
        rest.split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let in_place = figure("through shared memory, ");
    let lent = figure("rendered in (");
    assert!(in_place >= 20, "most samples sent as rendered: {summary}");
    assert!(
        (1..=7).contains(&lent),
        "at most half the 1 MiB pool lent: {summary}"
    );
    assert!(
        seen.iter().all(|s| s.2),
        "every sample came through shared memory (lent, or copied into the pool): {summary}"
    );
    // And the pixels are the view's, as a pipeline rendering into its heap makes them.
    let heap = heap_views(spec, 80);
    let mut compared = 0;
    let through_shm = seen.iter().map(|(seq, pixels, _)| (seq, pixels));
    for (seq, pixels) in through_shm.chain(copied.iter().map(|(s, p)| (s, p))) {
        if let Some(expected) = heap.get(seq) {
            assert!(
                pixels == expected,
                "frame {seq}: pixels differ from the heap render"
            );
            compared += 1;
        }
    }
    assert!(compared >= 80, "{compared} samples compared");
}

#[test]
fn status_and_statistics_arrive_as_json() {
    let (session, endpoint) = publisher_session(false);
    let net = camera(&session, "cam", &views(), 0);
    let reader = client(&endpoint, false);
    let status = reader
        .declare_subscriber("fovea/cam/status")
        .wait()
        .unwrap();
    let stats = reader.declare_subscriber("fovea/cam/stats").wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let pipeline = start(&net, views(), "GREY:320x240@100", Duration::from_millis(10));
    let first = status.recv_timeout(WAIT).unwrap().expect("a status sample");
    let first: serde_json::Value = serde_json::from_slice(&first.payload().to_bytes()).unwrap();
    assert_eq!(first["status"], "streaming", "{first}");
    assert_eq!(first["stream"]["format"]["width"], 320);
    let now = wait_frames(&pipeline, 3);
    net.publish_stats(&now);
    let sample = stats.recv_timeout(WAIT).unwrap().expect("a stats sample");
    let body: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(body["camera"], "cam");
    assert!(body["stats"]["frames_out"].as_u64().unwrap() >= 3, "{body}");
    assert!(body["stats"]["sinks"][0]["name"] == "zenoh", "{body}");
    drop(pipeline);
    let stopped = (0..10)
        .filter_map(|_| status.recv_timeout(Duration::from_secs(3)).ok().flatten())
        .map(|s| serde_json::from_slice::<serde_json::Value>(&s.payload().to_bytes()).unwrap())
        .any(|v| v["status"] == "stopped");
    assert!(stopped, "a 'stopped' status at the end");
}

/// With `ros` in the network section, the camera's sink also publishes every view as a
/// ROS 2 image on rmw_zenoh's data key (the encoding itself: tests/net_ros.rs).
#[test]
fn with_ros_the_sink_also_publishes_each_view_as_a_ros_image() {
    let (session, endpoint) = publisher_session(false);
    let mut net = camera(&session, "cam", &views(), 0);
    let ros = fovea::net::ros::RosConfig::default();
    let key = fovea::net::ros::topic_key(
        ros.domain_id,
        &fovea::net::ros::topic_name(&ros, "cam", "fovea"),
    );
    net.set_ros(Some(ros));
    let peer = client(&endpoint, false);
    let sub = peer.declare_subscriber(key.as_str()).wait().unwrap();
    let pipeline = start(&net, views(), "GREY:320x240@100", Duration::from_millis(10));
    let sample = sub
        .recv_timeout(WAIT)
        .unwrap()
        .unwrap_or_else(|| panic!("no ROS image on {key}"));
    let bytes = sample.payload().to_bytes();
    // CDR little-endian encapsulation, then the header; the 64×64 mono8 pixels at the end.
    assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
    assert!(bytes.len() >= 64 * 64, "{} bytes", bytes.len());
    assert!(sample.attachment().is_some(), "rmw_zenoh's attachment");
    pipeline.stop();
}

/// The runs `fovea bench net --json` reports for 640×480 GREY with `args` (bounded).
fn bench_net(args: &[&str]) -> Vec<serde_json::Value> {
    let base = [
        "bench",
        "net",
        "--sizes",
        "640x480",
        "--outputs",
        "grey",
        "--json",
    ];
    let runs = fovea()
        .args(base.iter().chain(args))
        .timeout(Duration::from_secs(300))
        .ok_json();
    runs.as_array().expect("a list of runs").clone()
}

/// The one run of `bench net` (640×480 GREY) over `transport` with one subscriber placed
/// `placement`, `frames` frames, and `extra` arguments.
fn one_bench_run(
    transport: &str,
    placement: &str,
    frames: &str,
    extra: &[&str],
) -> serde_json::Value {
    let mut args = vec![
        "--frames",
        frames,
        "--transports",
        transport,
        "--placement",
        placement,
        "--subscribers",
        "1",
    ];
    args.extend_from_slice(extra);
    let runs = bench_net(&args);
    assert_eq!(runs.len(), 1, "{runs:?}");
    runs[0].clone()
}

/// `fovea bench net` with its subscribers in other processes (the bench starts itself as
/// each one, with a hidden option) and the replay paced at the target's 30 fps: every
/// child reports what it received, no view is counted twice, and the 512×512 view's
/// latency comes split into the sink's wait and the transport.
#[test]
fn bench_net_measures_subscribers_in_other_processes() {
    let runs = bench_net(&[
        "--frames",
        "20",
        "--transports",
        "tcp,shm",
        "--placement",
        "out",
        "--subscribers",
        "2",
        "--fps",
        "30",
    ]);
    let transports: Vec<&str> = runs
        .iter()
        .map(|r| r["transport"].as_str().unwrap())
        .collect();
    assert_eq!(transports, ["tcp", "shm"]);
    for r in runs {
        assert_eq!(r["placement"], "out", "{r}");
        assert_eq!(r["fps_target"], 30.0, "{r}");
        // The children ran with the runtime and the scheduler slice the README advises
        // (they fail if Zenoh does not take the one or the kernel refuses the other).
        assert_eq!(r["link"], "tcp", "{r}");
        assert_eq!(
            r["subscriber_runtime"],
            fovea::net::LOCAL_SUBSCRIBER_RUNTIME,
            "{r}"
        );
        assert_eq!(
            r["subscriber_slice_us"],
            fovea::net::SUBSCRIBER_SLICE_US,
            "{r}"
        );
        let published = r["views_published"].as_u64().unwrap();
        let received = r["views_received"].as_u64().unwrap();
        assert!(published >= 20 * 5, "{r}");
        assert!(received > 0 && received <= published * 2, "{r}");
        assert_eq!(r["views_lost"].as_u64().unwrap(), published * 2 - received);
        for k in ["whole_ms_p50", "whole_sink_ms_p50", "whole_wire_ms_p50"] {
            assert!(r[k].as_f64().is_some_and(|v| v >= 0.0), "{k}: {r}");
        }
    }
}

/// `--publisher-shm`: over TCP the publisher renders into its pool as the daemon does by
/// default, and a subscriber that maps no shared memory gets the views copied by Zenoh.
#[test]
fn bench_net_over_tcp_with_the_publishers_pool_sends_lent_views_copied_by_zenoh() {
    let r = one_bench_run("tcp", "in", "10", &["--publisher-shm"]);
    assert_eq!(r["publisher_shm"], true, "{r}");
    // Rendered into the pool (4 of the 5 default views are large enough), and received by
    // a subscriber that maps no shared memory.
    assert!(r["in_place"].as_f64().unwrap() > 0.5, "{r}");
    assert!(r["views_received"].as_u64().unwrap() > 0, "{r}");
    let plain = one_bench_run("tcp", "in", "10", &[]);
    assert_eq!(plain["publisher_shm"], false, "{plain}");
    assert_eq!(plain["in_place"].as_f64(), Some(0.0), "{plain}");
}

/// The bench's other link and runtime: subscribers over a Unix socket, with Zenoh's
/// default runtime.
#[test]
fn bench_net_runs_over_a_unix_socket_with_zenohs_default_runtime() {
    let r = &one_bench_run(
        "shm",
        "in",
        "10",
        &["--link", "unix", "--subscriber-runtime", "zenoh"],
    );
    assert_eq!(r["link"], "unix", "{r}");
    assert!(r["subscriber_runtime"].is_null(), "{r}");
    assert!(
        r["subscriber_slice_us"].is_null(),
        "in process: no slice: {r}"
    );
    assert!(r["views_received"].as_u64().unwrap() > 0, "{r}");
}

/// `--slow-subscriber-ms`: one more subscriber, a process whose callback sleeps for each
/// sample, beside the measured ones and not counted with them (what it received would
/// otherwise push `views_received` past published × subscribers); a time outside
/// 0.01–1000 ms is refused, naming the range.
#[test]
fn bench_net_runs_a_slow_subscriber_beside_the_measured_ones_and_leaves_it_out() {
    for placement in ["in", "out"] {
        let r = &one_bench_run("tcp", placement, "20", &["--slow-subscriber-ms", "5"]);
        assert_eq!(r["slow_subscriber_ms"], 5.0, "{r}");
        let published = r["views_published"].as_u64().unwrap();
        let received = r["views_received"].as_u64().unwrap();
        assert!(published >= 20 * 5, "{r}");
        assert!(received > 0 && received <= published, "{r}");
        assert_eq!(r["views_lost"].as_u64().unwrap(), published - received);
    }
    let err = fovea()
        .args(["bench", "net", "--slow-subscriber-ms", "0"])
        .failed_stderr();
    assert!(err.contains("expected 0.01 to 1000"), "{err}");
}

/// A view of `name`, frame `sequence`, its first byte the sequence (so the subscriber can
/// tell the frames apart).
fn view_frame(
    name: &str,
    spec: &fovea::view::ViewSpec,
    sequence: u64,
) -> fovea::pipeline::ViewFrame {
    sized_view_frame(name, spec, sequence, (96, 64))
}

/// A GREY view frame of `size`, its first pixel the sequence's low byte.
fn sized_view_frame(
    name: &str,
    spec: &fovea::view::ViewSpec,
    sequence: u64,
    (width, height): (usize, usize),
) -> fovea::pipeline::ViewFrame {
    let mut image =
        fovea::remap::Image::new(width, height, fovea::remap::PixelKind::Gray8).unwrap();
    image.data[0] = sequence as u8;
    fovea::pipeline::ViewFrame {
        sequence,
        timestamp_ns: sequence * 1000,
        arrival_unix_ns: 0,
        latency_ns: 0,
        published_unix_ns: 0,
        view: name.into(),
        spec: Arc::new(spec.clone()),
        image,
    }
}

/// `net`'s sink, opened on a 96×64 GREY stream once the subscriber declared just before
/// has had time to reach the publisher.
fn opened_sink(net: &NetCamera) -> fovea::net::ZenohSink {
    use fovea::pipeline::Sink;
    std::thread::sleep(Duration::from_millis(300));
    let mut sink = net.sink();
    let stream: StreamInfo = pattern("GREY:96x64@30", Duration::ZERO).stream().clone();
    sink.open(&stream).unwrap();
    sink
}

/// Each view is published from a thread of its own: every view of every frame arrives,
/// each view's frames in order, and the sink's report (read once its lanes are drained)
/// counts every one, also the last frame's, offered just before the end.
#[test]
fn every_view_of_every_frame_arrives_in_order_from_its_own_lane() {
    use fovea::pipeline::{Sink, SinkItem};
    use std::collections::BTreeMap;
    use std::sync::Mutex;
    let (session, endpoint) = publisher_session(true);
    let config = views();
    let net = camera(&session, "lanes", &config, 8);
    let reader = client(&endpoint, true);
    let got: Arc<Mutex<BTreeMap<String, Vec<u64>>>> = Arc::default();
    let g = got.clone();
    let _sub = reader
        .declare_subscriber("fovea/lanes/view/*")
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let (h, pixels) = ViewHeader::read(&bytes).unwrap();
            assert_eq!(
                pixels[0], h.sequence as u8,
                "the pixels of the frame stamped"
            );
            let view = sample.key_expr().as_str().rsplit('/').next().unwrap();
            g.lock()
                .unwrap()
                .entry(view.to_string())
                .or_default()
                .push(h.sequence);
        })
        .wait()
        .unwrap();
    let mut sink = opened_sink(&net);
    let names = ["a", "b", "c"];
    let frames = 40u64;
    for seq in 0..frames {
        for (name, spec) in names.iter().zip(config.views.iter().cycle()) {
            let item = SinkItem::View(Arc::new(view_frame(name, spec, seq)));
            sink.consume(item).unwrap();
        }
        // A reader's pace: the drop policy is not what this test is about.
        std::thread::sleep(Duration::from_millis(2));
    }
    let report = sink.finish().unwrap();
    assert_eq!(
        report.kept,
        frames * names.len() as u64,
        "{}",
        report.summary
    );
    let deadline = Instant::now() + WAIT;
    loop {
        let n: usize = got.lock().unwrap().values().map(Vec::len).sum();
        if n as u64 == report.kept || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let got = got.lock().unwrap();
    for name in names {
        let seqs = got.get(name).map(Vec::as_slice).unwrap_or_default();
        let expected: Vec<u64> = (0..frames).collect();
        assert_eq!(seqs, expected.as_slice(), "view {name}");
    }
}

type Seen = Vec<(String, u64, u32, zenoh::qos::Priority)>;

/// A subscriber on `reader` to camera `camera`'s views: (view, sequence, width, priority)
/// of each sample it gets.
fn priorities_seen(
    reader: &zenoh::Session,
    camera: &str,
) -> (zenoh::pubsub::Subscriber<()>, Arc<std::sync::Mutex<Seen>>) {
    let got: Arc<std::sync::Mutex<Seen>> = Arc::default();
    let g = got.clone();
    let sub = reader
        .declare_subscriber(format!("fovea/{camera}/view/*"))
        .callback(move |sample| {
            let (h, _) = ViewHeader::read(&sample.payload().to_bytes()).unwrap();
            let view = sample.key_expr().as_str().rsplit('/').next().unwrap();
            g.lock()
                .unwrap()
                .push((view.to_string(), h.sequence, h.width, sample.priority()));
        })
        .wait()
        .unwrap();
    (sub, got)
}

/// Frames `seqs` of two views, `big` (1024 × 512 GREY, 512 KiB of pixels and the header;
/// 96 × 64 from frame `shrink_from` on) and `small` (96 × 64), consumed by `sink`.
fn big_and_small(
    sink: &mut fovea::net::ZenohSink,
    spec: &fovea::view::ViewSpec,
    seqs: std::ops::Range<u64>,
    shrink_from: u64,
) {
    use fovea::pipeline::{Sink, SinkItem};
    for seq in seqs {
        let size = if seq < shrink_from {
            (1024, 512)
        } else {
            (96, 64)
        };
        for (name, size) in [("big", size), ("small", (96, 64))] {
            let frame = sized_view_frame(name, spec, seq, size);
            sink.consume(SinkItem::View(Arc::new(frame))).unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Wait until `got` holds `n` samples; then they are sorted by view and sequence.
fn wait_for(got: &std::sync::Mutex<Seen>, n: usize) -> Seen {
    let deadline = Instant::now() + WAIT;
    while got.lock().unwrap().len() < n && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut got = got.lock().unwrap().clone();
    got.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    got
}

/// Wait until `net` counts `n` peers that cannot map its shared memory.
fn wait_copying_peers(net: &NetCamera, n: usize) {
    let deadline = Instant::now() + WAIT;
    while net.copying_peers() != n && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(net.copying_peers(), n, "peers without shared memory");
}

/// Copied views of at least `LOW_PRIORITY_BYTES` go at DataLow, the smaller ones at Data
/// (Zenoh's queue for one priority holds 1 MiB: a frame's views are spread over two); a
/// view resized across the threshold is declared again at the other priority; a camera
/// that lends shared memory keeps every view at Data for a peer that maps it, so a frame's
/// views share batches, and spreads them as copied ones for a peer that cannot (Zenoh
/// copies them for it).
#[test]
fn large_copied_views_go_at_data_low_and_the_others_at_data() {
    use fovea::net::sink::LOW_PRIORITY_BYTES;
    use fovea::pipeline::Sink;
    use zenoh::qos::Priority;
    const { assert!(1024 * 512 + HEADER_LEN >= LOW_PRIORITY_BYTES) };
    // (the camera lends shared memory, the subscriber maps it)
    for (shm, mapped) in [(false, false), (true, true), (true, false)] {
        let (session, endpoint) = publisher_session(shm);
        let config = views();
        let net = camera(&session, "prio", &config, if shm { 8 } else { 0 });
        let reader = client(&endpoint, mapped);
        let (_sub, got) = priorities_seen(&reader, "prio");
        wait_copying_peers(&net, usize::from(shm && !mapped));
        let mut sink = opened_sink(&net);
        let frames = 6u64;
        // `big` is resized to the small size from frame 3 on.
        big_and_small(&mut sink, &config.views[0], 0..frames, 3);
        let report = sink.finish().unwrap();
        assert_eq!(report.kept, 2 * frames, "{}", report.summary);
        let got = wait_for(&got, 2 * frames as usize);
        let expected: Seen = ["big", "small"]
            .into_iter()
            .flat_map(|name| {
                (0..frames).map(move |seq| {
                    let large = name == "big" && seq < 3;
                    let width = if large { 1024 } else { 96 };
                    let priority = if large && !mapped {
                        Priority::DataLow
                    } else {
                        Priority::Data
                    };
                    (name.to_string(), seq, width, priority)
                })
            })
            .collect();
        assert_eq!(got, expected, "shared memory {shm}, mapped {mapped}");
    }
}

/// A camera lending shared memory to a peer that maps it puts its large views at Data;
/// while a second peer that cannot map it is connected, at DataLow (for both peers: one
/// publisher); once that peer has gone, at Data again. The copying peer gets every view.
/// The views' ROS 2 topics, whose priority does not change, keep their publishers: the
/// ROS graph's tokens stay the same.
#[test]
fn lent_views_go_at_data_low_only_while_a_peer_cannot_map_them() {
    use fovea::pipeline::Sink;
    use zenoh::qos::Priority;
    let (session, endpoint) = publisher_session(true);
    let config = views();
    let mut net = camera(&session, "mixed", &config, 8);
    net.set_ros(Some(fovea::net::ros::RosConfig {
        domain_id: 7,
        namespace: "/robot".into(),
    }));
    let local = client(&endpoint, true);
    let (_sub, got) = priorities_seen(&local, "mixed");
    wait_copying_peers(&net, 0);
    let mut sink = opened_sink(&net);
    let spec = &config.views[0];
    big_and_small(&mut sink, spec, 0..2, u64::MAX);
    let before = ros_tokens(&local);
    // The node and one publisher a view.
    assert_eq!(before.len(), 3, "{before:#?}");
    let remote = client(&endpoint, false);
    let (remote_sub, remote_got) = priorities_seen(&remote, "mixed");
    wait_copying_peers(&net, 1);
    big_and_small(&mut sink, spec, 2..4, u64::MAX);
    assert_eq!(ros_tokens(&local), before, "the ROS 2 graph's tokens");
    // The remote peer has all it was sent before it goes.
    let remote_seen = wait_for(&remote_got, 4);
    drop(remote_sub);
    remote.close().wait().unwrap();
    wait_copying_peers(&net, 0);
    big_and_small(&mut sink, spec, 4..6, u64::MAX);
    let report = sink.finish().unwrap();
    assert_eq!(report.kept, 12, "{}", report.summary);
    let got = wait_for(&got, 12);
    let big: Vec<(u64, Priority)> = got
        .iter()
        .filter(|s| s.0 == "big")
        .map(|s| (s.1, s.3))
        .collect();
    let data_low = |seq: u64| (2..4).contains(&seq);
    let expected: Vec<(u64, Priority)> = (0..6)
        .map(|seq| {
            let p = if data_low(seq) {
                Priority::DataLow
            } else {
                Priority::Data
            };
            (seq, p)
        })
        .collect();
    assert_eq!(big, expected, "the big view's priority, frame by frame");
    assert!(
        got.iter().all(|s| s.0 != "small" || s.3 == Priority::Data),
        "small views stay at Data: {got:?}"
    );
    let remote_expected: Seen = ["big", "small"]
        .into_iter()
        .flat_map(|name| {
            (2..4).map(move |seq| {
                let (width, p) = if name == "big" {
                    (1024, Priority::DataLow)
                } else {
                    (96, Priority::Data)
                };
                (name.to_string(), seq, width, p)
            })
        })
        .collect();
    assert_eq!(remote_seen, remote_expected, "what the copying peer got");
}
