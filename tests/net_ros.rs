//! ROS 2 without ROS: the views as `sensor_msgs/msg/Image` under rmw_zenoh's scheme.
//!
//! - The CDR is checked by an independent decoder, PyPI `rosbags` (its ROS 2 Jazzy type
//!   store), run from the venv `scripts/setup-python.sh` builds (`target/py-venv`, or
//!   `FOVEA_PYTHON`): every field decodes to what was sent, rosbags' own serialiser gives
//!   back the same bytes, and rosbags' RIHS01 hash of the type is the one in the keys.
//!   A missing venv or package fails the test (naming the setup command).
//! - Over Zenoh: a subscriber on the data key expression (written here from rmw_zenoh's
//!   design document, not from fovea's code) receives the samples with rmw_zenoh's
//!   attachment, and the node's and the publishers' liveliness tokens are visible to
//!   `liveliness().get("@ros2_lv/**")` and gone when the publishers are dropped.

#![cfg(feature = "zenoh")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use fovea::net::config::NetConfig;
use fovea::net::ros::{self, RosConfig, RosPublisher};
use fovea::pipeline::ViewFrame;
use fovea::remap::{Image, PixelKind};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::qos::Priority;
use zenoh::Wait;

/// sensor_msgs/msg/Image's RIHS01 hash (also what rosbags computes, checked below).
const HASH: &str = "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";

fn frame(view: &str, seq: u64, w: usize, h: usize, kind: PixelKind, unix_ns: u64) -> ViewFrame {
    let n = kind.len(w as u32, h as u32);
    let data: Vec<u8> = (0..n).map(|i| (i * 7 + seq as usize) as u8).collect();
    ViewFrame {
        sequence: seq,
        timestamp_ns: 1,
        arrival_unix_ns: unix_ns,
        latency_ns: 0,
        published_unix_ns: unix_ns,
        view: Arc::from(view),
        spec: Arc::new(fovea::view::ViewSpec::new(fovea::view::ViewKind::Fovea {
            size: None,
        })),
        image: Image::from_vec(data, w, h, kind).unwrap(),
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn rosbags_decodes_the_image_messages_and_computes_the_same_type_hash() {
    let py = common::venv_python("rosbags.typesys", "rosbags");
    let dir = tempfile::tempdir().unwrap();
    // Odd sizes and frame ids, so every alignment rule is exercised.
    let frames = [
        (
            frame(
                "fovea",
                3,
                5,
                3,
                PixelKind::Gray8,
                1_765_000_000_123_456_789,
            ),
            "head_fovea",
        ),
        (
            frame("para", 4, 3, 2, PixelKind::Rgb8, 1_765_000_001_000_000_001),
            "h_p",
        ),
        (frame("polar", 5, 1, 1, PixelKind::Gray8, 999), "abcd"),
    ];
    let mut paths = Vec::new();
    for (i, (f, id)) in frames.iter().enumerate() {
        let p = dir.path().join(format!("{i}.cdr"));
        let cdr = ros::image_cdr(f, id).unwrap();
        assert_eq!(&cdr[..4], &[0, 1, 0, 0], "XCDR1 little-endian header");
        std::fs::write(&p, cdr).unwrap();
        paths.push(p);
    }
    let out = Command::new(&py)
        .arg("tests/python/ros_image_decode.py")
        .args(&paths)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ros_image_decode.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["rihs01"], HASH,
        "rosbags' RIHS01 of sensor_msgs/msg/Image"
    );
    assert_eq!(ros::IMAGE_TYPE_HASH, HASH);
    for (m, (f, id)) in v["messages"].as_array().unwrap().iter().zip(&frames) {
        let ns = f.arrival_unix_ns;
        let channels = f.image.kind.channels();
        assert_eq!(m["sec"], ns / 1_000_000_000, "{m}");
        assert_eq!(m["nanosec"], ns % 1_000_000_000, "{m}");
        assert_eq!(m["frame_id"], *id, "{m}");
        assert_eq!(m["height"], f.image.height, "{m}");
        assert_eq!(m["width"], f.image.width, "{m}");
        let enc = if channels == 1 { "mono8" } else { "rgb8" };
        assert_eq!(m["encoding"], enc, "{m}");
        assert_eq!(m["is_bigendian"], 0, "{m}");
        assert_eq!(m["step"], f.image.width * channels, "{m}");
        assert_eq!(m["data_hex"], hex(&f.image.data), "{m}");
        assert_eq!(
            m["reserialized_equal"], true,
            "rosbags re-encodes other bytes: {m}"
        );
    }
    assert_eq!(v["messages"].as_array().unwrap().len(), frames.len());
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_zenoh_subscriber_receives_the_views_with_rmw_zenohs_key_attachment_and_tokens() {
    let port = free_port();
    let daemon = zenoh::open(
        NetConfig {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..NetConfig::default()
        }
        .zenoh_config()
        .unwrap(),
    )
    .wait()
    .unwrap();
    let cfg = RosConfig {
        domain_id: 42,
        namespace: "/robot".into(),
    };
    let fovea_pub = RosPublisher::declare(&daemon, &cfg, "head", "fovea", Priority::Data).unwrap();
    let para_pub = RosPublisher::declare(&daemon, &cfg, "head", "para", Priority::Data).unwrap();

    let config = fovea::net::subscriber_config(&format!("tcp/127.0.0.1:{port}"), false).unwrap();
    let ros_side = zenoh::open(config).wait().unwrap();

    // rmw_zenoh's data key: <domain>/<fully qualified topic>/<DDS type>/<type hash>.
    let key = format!("42/robot/head/fovea/image/sensor_msgs::msg::dds_::Image_/{HASH}");
    assert_eq!(fovea_pub.key(), key);
    let sub = ros_side.declare_subscriber(&key).wait().unwrap();

    // The graph: one node token, one publisher token per view.
    let zid = daemon.zid().to_string();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seen = common::ros_tokens(&ros_side);
    while seen.len() < 3 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
        seen = common::ros_tokens(&ros_side);
    }
    assert_eq!(seen.len(), 3, "{seen:#?}");
    let node = seen.iter().find(|t| t.contains("/NN/")).unwrap();
    let parts: Vec<&str> = node.split('/').collect();
    assert_eq!(
        (
            parts[0],
            parts[1],
            parts[2],
            parts[3] == parts[4],
            &parts[5..]
        ),
        (
            "@ros2_lv",
            "42",
            zid.as_str(),
            true,
            &["NN", "%", "%robot", "fovea_head"][..]
        ),
        "{node}"
    );
    let nid = parts[3];
    let publisher = format!(
        "@ros2_lv/42/{zid}/{nid}/{{eid}}/MP/%/%robot/fovea_head/%robot%head%fovea%image/\
         sensor_msgs::msg::dds_::Image_/{HASH}/2::,5:,:,:,,"
    );
    let (pre, post) = publisher.split_once("{eid}").unwrap();
    let token = seen
        .iter()
        .find(|t| {
            t.starts_with(pre)
                && t.ends_with(post)
                && !t[pre.len()..t.len() - post.len()].contains('/')
        })
        .unwrap_or_else(|| panic!("no token like {publisher} in {seen:#?}"));
    assert_eq!(token, fovea_pub.token());
    assert!(seen.iter().any(|t| t.contains("%para%image/")), "{seen:#?}");

    // Samples: payload, attachment.
    let unix_ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let f = frame("fovea", 10, 8, 6, PixelKind::Rgb8, unix_ns);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut got = Vec::new();
    while got.len() < 2 && Instant::now() < deadline {
        fovea_pub.put(&f).unwrap();
        para_pub
            .put(&frame("para", 10, 2, 2, PixelKind::Gray8, unix_ns))
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
        while let Ok(Some(s)) = sub.try_recv() {
            got.push(s);
        }
    }
    assert!(got.len() >= 2, "no samples on {key}");
    let want = ros::image_cdr(&f, "head_fovea").unwrap();
    let mut last_seq = 0;
    for s in &got {
        assert_eq!(s.key_expr().as_str(), key);
        assert_eq!(s.payload().to_bytes().as_ref(), want.as_slice());
        let a = s.attachment().expect("rmw_zenoh's attachment").to_bytes();
        assert_eq!(a.len(), 33, "8 + 8 + 1 + 16 bytes");
        let seq = i64::from_le_bytes(a[..8].try_into().unwrap());
        let stamp = i64::from_le_bytes(a[8..16].try_into().unwrap());
        assert!(
            seq > last_seq,
            "sequence numbers increase from 1: {seq} after {last_seq}"
        );
        last_seq = seq;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i64;
        assert!(
            (now - stamp).abs() < 60_000_000_000,
            "source timestamp {stamp}, now {now}"
        );
        assert_eq!(a[16], 16, "GID length");
        assert_eq!(
            &a[17..],
            &ros::gid(token),
            "GID = XXH3-128 of the publisher's token"
        );
    }

    // Dropping the publishers withdraws the tokens, the node's with the last one.
    drop(fovea_pub);
    let after_one = common::ros_tokens(&ros_side);
    assert!(
        after_one.iter().any(|t| t.contains("/NN/")),
        "{after_one:#?}"
    );
    drop(para_pub);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut left = common::ros_tokens(&ros_side);
    while !left.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
        left = common::ros_tokens(&ros_side);
    }
    assert!(left.is_empty(), "tokens left: {left:#?}");
    drop(sub);
    ros_side.close().wait().unwrap();
    daemon.close().wait().unwrap();
}
