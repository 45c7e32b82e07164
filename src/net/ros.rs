//! ROS 2 without ROS: each view as a `sensor_msgs/msg/Image` in CDR, under rmw_zenoh's key
//! expressions and liveliness tokens, so a ROS 2 graph running rmw_zenoh sees the views as
//! ordinary topics.
//!
//! The scheme follows rmw_zenoh's design document (`docs/design.md` of ros2/rmw_zenoh,
//! sections "Topic and Service name mapping to Zenoh key expressions", "Graph Cache" and
//! "Publishers"):
//!
//! - data: `<domain_id>/<topic without leading />/sensor_msgs::msg::dds_::Image_/<hash>`,
//!   the payload the message in CDR (XCDR1 little-endian, encapsulation `00 01 00 00`);
//! - each sample's attachment: sequence number (i64 LE, from 1), source timestamp (ns since
//!   the Unix epoch, i64 LE), the GID's length (one byte, 16) and the publisher's GID
//!   (16 bytes: XXH3-128 of its liveliness token's key, as rmw_zenoh computes it);
//! - liveliness tokens: one per camera node,
//!   `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/%/<ns>/<node>`, and one per view publisher,
//!   `@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/%/<ns>/<node>/<topic>/<type>/<hash>/<qos>`,
//!   names mangled (`/` → `%`), the enclave `%` (none), the QoS rmw_zenoh's compact string
//!   of the sensor-data profile (best effort, keep last 5: `2::,5:,:,:,,`).
//!
//! Names: camera `head`, view `fovea`, namespace `/robot` give node `fovea_head` in
//! `/robot` and topic `/robot/head/fovea/image`; characters ROS names do not allow become
//! `_`, and a name starting with a digit gets a leading `_`.

use crate::pipeline::ViewFrame;
use crate::remap::PixelKind;
use serde::Deserialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};
use zenoh::Wait;

/// The ROS 2 side of the network section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosConfig {
    /// The ROS domain id (`ROS_DOMAIN_ID`).
    pub domain_id: u32,
    /// The node's namespace, e.g. `/robot/head`; `/` for none.
    pub namespace: String,
}

impl Default for RosConfig {
    fn default() -> Self {
        RosConfig {
            domain_id: 0,
            namespace: "/".to_string(),
        }
    }
}

impl RosConfig {
    /// Checks the namespace: `/`, or `/`-separated ROS name tokens (letters, digits and
    /// `_`, not starting with a digit) with a leading `/` and no trailing one.
    pub fn validate(&self) -> Result<(), RosError> {
        let ns = &self.namespace;
        let bad = |message: String| RosError::Config {
            field: "namespace",
            message,
        };
        if ns == "/" {
            return Ok(());
        }
        let rest = ns
            .strip_prefix('/')
            .ok_or_else(|| bad(format!("`{ns}` does not start with `/`")))?;
        for token in rest.split('/') {
            if !is_ros_token(token) {
                return Err(bad(format!(
                    "`{ns}`: `{token}` is not a ROS name (letters, digits, `_`; not \
                     starting with a digit; no empty part)"
                )));
            }
        }
        Ok(())
    }
}

/// The ROS 2 type of every view topic.
pub const IMAGE_TYPE: &str = "sensor_msgs/msg/Image";
/// [`IMAGE_TYPE`] as DDS (and rmw_zenoh's keys) name it.
pub const IMAGE_DDS_TYPE: &str = "sensor_msgs::msg::dds_::Image_";
/// The RIHS01 type hash (REP-2011) of `sensor_msgs/msg/Image` (with `std_msgs/Header` and
/// `builtin_interfaces/Time`), as rosidl generates it for Jazzy and later; the test
/// `tests/net_ros.rs` checks it against rosbags' own RIHS01 computation.
pub const IMAGE_TYPE_HASH: &str =
    "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";
/// rmw_zenoh's compact QoS string of the publishers: reliability best effort (2), the rest
/// rmw_zenoh's defaults but the depth (keep last 5) — ROS 2's sensor-data profile, the
/// one a camera driver uses. Fovea drops samples for a slow subscriber rather than block,
/// which is best effort's contract.
pub const PUBLISHER_QOS: &str = "2::,5:,:,:,,";
/// The admin space of rmw_zenoh's liveliness tokens.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// Why a view cannot be published to ROS 2.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// A setting of `network.ros` is invalid.
    #[error("ROS 2: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// Zenoh refused a declaration or a sample.
    #[error("ROS 2: camera `{camera}`, view `{view}`: {what} `{key}`: {message}")]
    Zenoh {
        /// The camera.
        camera: String,
        /// The view.
        view: String,
        /// What was being done (`declaring the node token`, `publishing`, …).
        what: &'static str,
        /// The key expression.
        key: String,
        /// Zenoh's message.
        message: String,
    },
    /// The frame does not fit `sensor_msgs/msg/Image` (a dimension beyond u32, pixels
    /// short of the size).
    #[error("ROS 2: view `{view}` frame {sequence}: {message}")]
    Frame {
        /// The view.
        view: String,
        /// The frame's sequence number.
        sequence: u64,
        /// What does not fit.
        message: String,
    },
}

fn is_ros_token(t: &str) -> bool {
    let mut chars = t.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A camera or view name as a ROS name token: other characters than letters, digits and
/// `_` become `_`; a leading digit (or an empty name) gets a leading `_`.
pub fn ros_token(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        s.insert(0, '_');
    }
    s
}

/// `/` → `%`, as rmw_zenoh mangles names in liveliness tokens.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The node of a camera: `fovea_<camera>`.
pub fn node_name(camera: &str) -> String {
    format!("fovea_{}", ros_token(camera))
}

/// The fully qualified topic of a view: `<namespace>/<camera>/<view>/image`.
pub fn topic_name(cfg: &RosConfig, camera: &str, view: &str) -> String {
    let ns = cfg.namespace.trim_end_matches('/');
    format!("{ns}/{}/{}/image", ros_token(camera), ros_token(view))
}

/// rmw_zenoh's data key expression of a topic of type [`IMAGE_TYPE`]:
/// `<domain>/<topic without leading and trailing />/<dds type>/<type hash>`.
pub fn topic_key(domain_id: u32, topic: &str) -> String {
    format!(
        "{domain_id}/{}/{IMAGE_DDS_TYPE}/{IMAGE_TYPE_HASH}",
        topic.trim_matches('/')
    )
}

/// rmw_zenoh's liveliness token of a node.
pub fn node_token(domain_id: u32, zid: &str, nid: u64, namespace: &str, node: &str) -> String {
    format!(
        "{ADMIN_SPACE}/{domain_id}/{zid}/{nid}/{nid}/NN/%/{}/{}",
        mangle(namespace),
        mangle(node)
    )
}

/// rmw_zenoh's liveliness token of a publisher of [`IMAGE_TYPE`] with [`PUBLISHER_QOS`].
pub fn publisher_token(
    domain_id: u32,
    zid: &str,
    nid: u64,
    eid: u64,
    namespace: &str,
    node: &str,
    topic: &str,
) -> String {
    format!(
        "{ADMIN_SPACE}/{domain_id}/{zid}/{nid}/{eid}/MP/%/{}/{}/{}/{IMAGE_DDS_TYPE}/{IMAGE_TYPE_HASH}/{PUBLISHER_QOS}",
        mangle(namespace),
        mangle(node),
        mangle(topic),
    )
}

/// An entity's GID as rmw_zenoh computes it: XXH3-128 of its liveliness token's key,
/// the low 64 bits then the high 64 bits, each little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The attachment rmw_zenoh puts on each sample: sequence number and source timestamp
/// (i64 little-endian each), the GID's length (16, one byte) and the GID.
pub fn attachment(sequence: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut a = [0u8; 33];
    a[..8].copy_from_slice(&sequence.to_le_bytes());
    a[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

/// A CDR writer: XCDR1 little-endian (encapsulation `00 01 00 00`), primitives aligned to
/// their size from the end of the 4-byte encapsulation header.
struct Cdr {
    buf: Vec<u8>,
}

impl Cdr {
    fn with_capacity(n: usize) -> Cdr {
        let mut buf = Vec::with_capacity(n + 4);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr { buf }
    }
    fn align(&mut self, n: usize) {
        while !self.buf.len().saturating_sub(4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A string: u32 length including the terminating NUL, the bytes, NUL.
    fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len()).unwrap_or(u32::MAX).saturating_add(1));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `sequence<uint8>`: u32 length, the bytes.
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
}

/// The fields of a `sensor_msgs/msg/Image` fovea fills.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageMsg<'a> {
    /// `header.stamp.sec`.
    pub sec: i32,
    /// `header.stamp.nanosec`.
    pub nanosec: u32,
    /// `header.frame_id`.
    pub frame_id: &'a str,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `mono8` or `rgb8`.
    pub encoding: &'static str,
    /// Bytes per row.
    pub step: u32,
    /// `step · height` bytes.
    pub data: &'a [u8],
}

impl ImageMsg<'_> {
    /// The message in CDR, encapsulation header included (`is_bigendian` 0).
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Cdr::with_capacity(self.data.len() + self.frame_id.len() + 48);
        w.i32(self.sec);
        w.u32(self.nanosec);
        w.string(self.frame_id);
        w.u32(self.height);
        w.u32(self.width);
        w.string(self.encoding);
        w.u8(0);
        w.u32(self.step);
        w.bytes(self.data);
        w.buf
    }
}

/// The ROS encoding of a pixel kind.
pub fn encoding(kind: PixelKind) -> &'static str {
    match kind {
        PixelKind::Gray8 => "mono8",
        PixelKind::Rgb8 => "rgb8",
    }
}

/// `sensor_msgs/msg/Image` of a view frame, stamped with the frame's arrival (wall clock,
/// as ROS stamps are), in CDR.
pub fn image_cdr(view: &ViewFrame, frame_id: &str) -> Result<Vec<u8>, RosError> {
    let err = |message: String| RosError::Frame {
        view: view.view.to_string(),
        sequence: view.sequence,
        message,
    };
    let img = &view.image;
    let step = img.width.checked_mul(img.kind.channels());
    let len = step.and_then(|s| s.checked_mul(img.height));
    let (step, len) = match (step, len) {
        (Some(s), Some(l)) => (s, l),
        _ => return Err(err(format!("{}×{} overflows", img.width, img.height))),
    };
    let data = img.data.get(..len).ok_or_else(|| {
        err(format!(
            "{} bytes of pixels for {}×{} {:?}",
            img.data.len(),
            img.width,
            img.height,
            img.kind
        ))
    })?;
    let u32_of = |v: usize, what: &str| {
        u32::try_from(v).map_err(|_| err(format!("{what} {v} does not fit sensor_msgs/Image")))
    };
    let msg = ImageMsg {
        sec: i32::try_from(view.arrival_unix_ns / 1_000_000_000).unwrap_or(i32::MAX),
        nanosec: (view.arrival_unix_ns % 1_000_000_000) as u32,
        frame_id,
        height: u32_of(img.height, "height")?,
        width: u32_of(img.width, "width")?,
        encoding: encoding(img.kind),
        step: u32_of(step, "step")?,
        data,
    };
    u32_of(len, "data length")?;
    Ok(msg.to_cdr())
}

/// Entity ids within this process, as rmw_zenoh numbers the entities of a context: nodes
/// and publishers from one counter.
static NEXT_ENTITY: AtomicU64 = AtomicU64::new(0);

/// A camera's node: its id and liveliness token, shared by the camera's view publishers
/// and undeclared with the last of them.
struct Node {
    id: u64,
    _token: zenoh::liveliness::LivelinessToken,
}

type NodeKey = (String, u32, String, String);

fn nodes() -> &'static Mutex<HashMap<NodeKey, Weak<Node>>> {
    static NODES: OnceLock<Mutex<HashMap<NodeKey, Weak<Node>>>> = OnceLock::new();
    NODES.get_or_init(|| Mutex::new(HashMap::new()))
}

/// One view published as a ROS 2 topic: its Zenoh publisher, its liveliness token (and its
/// camera node's), GID and sequence counter. Dropping it undeclares them.
pub struct RosPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    _node: Arc<Node>,
    camera: String,
    view: String,
    key: String,
    token_key: String,
    topic: String,
    frame_id: String,
    gid: [u8; 16],
    sequence: AtomicI64,
}

impl std::fmt::Debug for RosPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RosPublisher")
            .field("key", &self.key)
            .field("token", &self.token_key)
            .finish_non_exhaustive()
    }
}

impl RosPublisher {
    /// Declares the topic of `view` of `camera` on `session`: the camera's node token
    /// (once per camera and session), the publisher's token and the Zenoh publisher
    /// (congestion control drop: a slow ROS subscriber loses samples, capture goes on; at
    /// `priority`, the view's own, [`super::sink::view_priority`]).
    pub fn declare(
        session: &zenoh::Session,
        cfg: &RosConfig,
        camera: &str,
        view: &str,
        priority: zenoh::qos::Priority,
    ) -> Result<RosPublisher, RosError> {
        cfg.validate()?;
        let zerr = |what: &'static str, key: &str, e: zenoh::Error| RosError::Zenoh {
            camera: camera.to_string(),
            view: view.to_string(),
            what,
            key: key.to_string(),
            message: e.to_string(),
        };
        let zid = session.zid().to_string();
        let node = node_name(camera);
        let node_key: NodeKey = (
            zid.clone(),
            cfg.domain_id,
            cfg.namespace.clone(),
            node.clone(),
        );
        let node_entity = {
            let mut map = nodes().lock().unwrap_or_else(|p| p.into_inner());
            map.retain(|_, w| w.strong_count() > 0);
            match map.get(&node_key).and_then(Weak::upgrade) {
                Some(n) => n,
                None => {
                    let id = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
                    let key = node_token(cfg.domain_id, &zid, id, &cfg.namespace, &node);
                    let token = session
                        .liveliness()
                        .declare_token(key.clone())
                        .wait()
                        .map_err(|e| zerr("declaring the node token", &key, e))?;
                    let n = Arc::new(Node { id, _token: token });
                    map.insert(node_key, Arc::downgrade(&n));
                    n
                }
            }
        };
        let topic = topic_name(cfg, camera, view);
        let key = topic_key(cfg.domain_id, &topic);
        let eid = NEXT_ENTITY.fetch_add(1, Ordering::Relaxed);
        let token_key = publisher_token(
            cfg.domain_id,
            &zid,
            node_entity.id,
            eid,
            &cfg.namespace,
            &node,
            &topic,
        );
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(priority)
            .wait()
            .map_err(|e| zerr("declaring the publisher", &key, e))?;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| zerr("declaring the publisher token", &token_key, e))?;
        Ok(RosPublisher {
            publisher,
            _token: token,
            _node: node_entity,
            camera: camera.to_string(),
            view: view.to_string(),
            frame_id: format!("{}_{}", ros_token(camera), ros_token(view)),
            gid: gid(&token_key),
            key,
            token_key,
            topic,
            sequence: AtomicI64::new(1),
        })
    }

    /// Publishes one frame of the view as `sensor_msgs/msg/Image` with rmw_zenoh's
    /// attachment.
    pub fn put(&self, view: &ViewFrame) -> Result<(), RosError> {
        let payload = image_cdr(view, &self.frame_id)?;
        let seq = self.sequence.fetch_add(1, Ordering::Relaxed);
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
            .unwrap_or(0);
        self.publisher
            .put(payload)
            .attachment(attachment(seq, now, &self.gid).to_vec())
            .wait()
            .map_err(|e| RosError::Zenoh {
                camera: self.camera.clone(),
                view: self.view.clone(),
                what: "publishing",
                key: self.key.clone(),
                message: e.to_string(),
            })
    }

    /// The data key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The publisher's liveliness token key.
    pub fn token(&self) -> &str {
        &self.token_key
    }

    /// The fully qualified topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The `header.frame_id` of its messages: `<camera>_<view>`.
    pub fn frame_id(&self) -> &str {
        &self.frame_id
    }

    /// The GID in each sample's attachment.
    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // rmw_zenoh_cpp 0.2.13's token of demo_nodes_cpp's talker on /chatter (domain 87),
    // and the attachment of one of its samples, as captured and published in the test
    // suite of a public rmw_zenoh client (xblick, tests/test_ros.py): the GID in the
    // attachment is XXH3-128 of the token.
    const TALKER_CHATTER: &str = "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,";
    const CHATTER_ATTACHMENT: &str =
        "0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748";
    // rmw_zenoh_cpp 0.10.6's cam2image publisher token and its GID (same source).
    const CAM2IMAGE: &str = "@ros2_lv/77/1b98790c445491809533e78cc3304fd5/0/10/MP/%/%/cam2image/%lyrg%image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/::2,10:,:,:,,/backends:cpu:";
    const CAM2IMAGE_GID: &str = "3d71c655915d7801d6885bcb18590281";

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn gid_and_attachment_match_rmw_zenoh() {
        let a = attachment(3, 0x18e8ac392df0a5dc, &gid(TALKER_CHATTER));
        assert_eq!(hex(&a), CHATTER_ATTACHMENT);
        assert_eq!(hex(&gid(CAM2IMAGE)), CAM2IMAGE_GID);
    }

    #[test]
    fn tokens_and_keys_follow_the_design() {
        let t = publisher_token(
            87,
            "78cf7f7f723020cd89f943acf3eb2710",
            0,
            11,
            "/",
            "talker",
            "/chatter",
        );
        // Same shape as the talker's but for type and QoS.
        let want = TALKER_CHATTER
            .replace("std_msgs::msg::dds_::String_", IMAGE_DDS_TYPE)
            .replace(
                "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
                IMAGE_TYPE_HASH,
            )
            .replace("::,7:,:,:,,", PUBLISHER_QOS);
        assert_eq!(t, want);
        assert_eq!(
            node_token(87, "78cf7f7f723020cd89f943acf3eb2710", 0, "/", "talker"),
            "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/0/NN/%/%/talker"
        );
        let cfg = RosConfig {
            domain_id: 3,
            namespace: "/robot/head".into(),
        };
        let topic = topic_name(&cfg, "cam-0", "3d view");
        assert_eq!(topic, "/robot/head/cam_0/_3d_view/image");
        assert_eq!(
            topic_key(3, &topic),
            format!("3/robot/head/cam_0/_3d_view/image/{IMAGE_DDS_TYPE}/{IMAGE_TYPE_HASH}")
        );
        assert_eq!(
            topic_name(&RosConfig::default(), "head", "fovea"),
            "/head/fovea/image"
        );
        assert_eq!(node_name("head"), "fovea_head");
    }

    #[test]
    fn namespaces_are_checked() {
        for (ns, ok) in [
            ("/", true),
            ("/robot", true),
            ("/robot/head_1", true),
            ("robot", false),
            ("/robot/", false),
            ("//robot", false),
            ("/1robot", false),
            ("/ro-bot", false),
            ("", false),
        ] {
            let c = RosConfig {
                domain_id: 0,
                namespace: ns.into(),
            };
            assert_eq!(c.validate().is_ok(), ok, "{ns:?}");
        }
    }

    #[test]
    fn cdr_layout() {
        let msg = ImageMsg {
            sec: 1,
            nanosec: 2,
            frame_id: "ab",
            height: 1,
            width: 2,
            encoding: "mono8",
            step: 2,
            data: &[9, 8],
        };
        let cdr = msg.to_cdr();
        #[rustfmt::skip]
        let want: Vec<u8> = vec![
            0, 1, 0, 0,                 // XCDR1 little-endian
            1, 0, 0, 0, 2, 0, 0, 0,     // stamp
            3, 0, 0, 0, b'a', b'b', 0,  // frame_id
            0,                          // align 4
            1, 0, 0, 0, 2, 0, 0, 0,     // height, width
            6, 0, 0, 0, b'm', b'o', b'n', b'o', b'8', 0, // encoding
            0,                          // is_bigendian
            0,                          // align 4
            2, 0, 0, 0,                 // step
            2, 0, 0, 0, 9, 8,           // data
        ];
        assert_eq!(cdr, want);
    }
}
