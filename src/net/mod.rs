//! Publishing beyond the process over Zenoh (feature `zenoh`, issue 13): views, stats,
//! status and attention under `fovea/<camera>/…`, an `info` queryable, optional ROS 2
//! `sensor_msgs/msg/Image` topics in rmw_zenoh's key scheme, and the session's security
//! (loopback by default; TLS, authentication and access control when exposed).
//!
//! - [`config`]: [`config::NetConfig`], the daemon's `network` section, and the Zenoh
//!   configuration made from it.
//! - [`header`]: the versioned little-endian header in front of each view's pixels.
//! - [`sink`]: [`NetCamera`] (a camera's `info` queryable and statistics) and
//!   [`ZenohSink`], the pipeline sink that publishes views, status and attention.
//! - `shm`: the shared-memory buffers the sink lends the pipeline, so a view is rendered
//!   where it is published from (no copy to a subscriber on the host).
//! - [`slice`]: a client's Zenoh threads on a short scheduler slice (the README's advice for
//!   a subscriber on the daemon's host).
//! - [`ros`]: the CDR encoding of `sensor_msgs/msg/Image` and rmw_zenoh's key expressions
//!   and liveliness tokens.

pub mod config;
pub mod header;
pub mod ros;
mod shm;
pub mod sink;
pub mod slice;

pub use header::{Clock, HeaderError, ViewHeader};
pub use sink::{
    loopback_locator, open_session, runtime_problem, subscriber_config, tune_publisher, NetCamera,
    NetError, PublishOptions, SinkFigures, SinkFiguresHandle, ZenohSink, LOCAL_SUBSCRIBER_RUNTIME,
    RUNTIME_ENV,
};
pub use slice::{shorten_zenoh_slices, PUBLISHER_SLICE_US, SUBSCRIBER_SLICE_US};
