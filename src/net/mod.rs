//! Publishing beyond the process over Zenoh (feature `zenoh`, issue 13): views, stats,
//! status and attention under `fovea/<camera>/…`, an `info` queryable, optional ROS 2
//! `sensor_msgs/msg/Image` topics in rmw_zenoh's key scheme, and the session's security
//! (loopback by default; TLS, authentication and access control when exposed).
//!
//! - [`config`]: [`config::NetConfig`], the daemon's `network` section, and the Zenoh
//!   configuration made from it.
//! - [`ros`]: the CDR encoding of `sensor_msgs/msg/Image` and rmw_zenoh's key expressions
//!   and liveliness tokens.

pub mod config;
pub mod ros;
