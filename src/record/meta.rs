//! [`StreamInfo`] ↔ MCAP channel metadata (keys `fovea.*`): the encoder the writer uses
//! and the decoder the reader uses, side by side so the two cannot drift apart.

use crate::frame::{FourCc, FrameFormat, FrameInterval, PixelFormat, StreamInfo};
use std::collections::BTreeMap;

/// `StreamInfo` ↔ MCAP channel metadata (keys `fovea.*`).
pub fn stream_metadata(info: &StreamInfo) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(format!("fovea.{k}"), v);
    };
    put("name", info.name.clone());
    put("fourcc", info.format.fourcc.to_string());
    put("width", info.format.width.to_string());
    put("height", info.format.height.to_string());
    put("stride", info.format.stride.to_string());
    if let Some(i) = info.interval {
        put("frame_interval", i.to_string());
    }
    put("device", info.device.clone());
    put("driver", info.driver.clone());
    put("card", info.card.clone());
    put("bus", info.bus.clone());
    if let Some(c) = &info.calibration {
        put("calibration", c.clone());
    }
    put(
        "publish_time",
        "driver timestamp, CLOCK_MONOTONIC ns".to_string(),
    );
    put(
        "log_time",
        "arrival at fovea, ns since the Unix epoch".to_string(),
    );
    m
}

/// The stream a channel carries, from fovea's `fovea.*` metadata where present (any other
/// recorder's images still read: fourcc from the first frame's encoding is not known yet,
/// so such streams default to what the schema implies).
pub(crate) fn stream_from_metadata(
    topic: &str,
    m: &BTreeMap<String, String>,
    compressed: bool,
) -> StreamInfo {
    let get = |k: &str| m.get(&format!("fovea.{k}")).cloned();
    let num = |k: &str| get(k).and_then(|v| v.parse::<u32>().ok()).unwrap_or(0);
    let fourcc = get("fourcc")
        .and_then(|f| FourCc::parse(&f))
        .unwrap_or(if compressed {
            PixelFormat::Mjpeg.fourcc()
        } else {
            FourCc(*b"    ")
        });
    let name = get("name").unwrap_or_else(|| {
        topic
            .trim_start_matches('/')
            .trim_end_matches("/image")
            .to_string()
    });
    StreamInfo {
        name,
        format: FrameFormat {
            fourcc,
            width: num("width"),
            height: num("height"),
            stride: num("stride"),
        },
        interval: get("frame_interval").and_then(|i| FrameInterval::parse(&i)),
        device: get("device").unwrap_or_default(),
        driver: get("driver").unwrap_or_default(),
        card: get("card").unwrap_or_default(),
        bus: get("bus").unwrap_or_default(),
        calibration: get("calibration"),
    }
}
