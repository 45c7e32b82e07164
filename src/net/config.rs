//! The network section of the daemon's configuration and the Zenoh configuration made from
//! it. Default: listen on loopback only, no scouting, no connection out.

use serde::Deserialize;

/// How the daemon's Zenoh session is exposed.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Zenoh endpoints the session listens on (`tcp/127.0.0.1:7447`, `unixsock-stream/…`,
    /// `tls/…`). Default: `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Also publish each view as a ROS 2 `sensor_msgs/msg/Image` (rmw_zenoh's scheme).
    pub ros: Option<crate::net::ros::RosConfig>,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            listen: vec!["tcp/127.0.0.1:7447".to_string()],
            ros: None,
        }
    }
}

/// Why a network configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum NetConfigError {
    /// Zenoh refused a setting.
    #[error("network: {field}: {message}")]
    Zenoh {
        /// The setting (Zenoh's configuration path).
        field: &'static str,
        /// Zenoh's message.
        message: String,
    },
}

impl NetConfig {
    /// The Zenoh configuration for the daemon's session: peer mode, listening on
    /// [`NetConfig::listen`] only, multicast and gossip scouting off.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NetConfigError> {
        let mut config = zenoh::Config::default();
        let set = |config: &mut zenoh::Config, field: &'static str, value: String| {
            config
                .insert_json5(field, &value)
                .map_err(|e| NetConfigError::Zenoh {
                    field,
                    message: e.to_string(),
                })
        };
        set(&mut config, "mode", "\"peer\"".to_string())?;
        let endpoints = serde_json::to_string(&self.listen).map_err(|e| NetConfigError::Zenoh {
            field: "listen/endpoints",
            message: e.to_string(),
        })?;
        set(&mut config, "listen/endpoints", endpoints)?;
        set(&mut config, "scouting/multicast/enabled", "false".to_string())?;
        set(&mut config, "scouting/gossip/enabled", "false".to_string())?;
        Ok(config)
    }
}
