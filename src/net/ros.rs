//! ROS 2 without ROS: each view as a `sensor_msgs/msg/Image` in CDR, under rmw_zenoh's key
//! expressions and liveliness tokens, so a ROS 2 graph running rmw_zenoh sees the views as
//! ordinary topics.

use serde::Deserialize;

/// The ROS 2 side of the network section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosConfig {
    /// The ROS domain id (`ROS_DOMAIN_ID`).
    pub domain_id: u32,
    /// The node's namespace, e.g. `/robot/head`.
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
