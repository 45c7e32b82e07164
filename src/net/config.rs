//! The network section of the daemon's configuration and the Zenoh configuration made from
//! it.
//!
//! Default: listen on loopback only (`tcp/127.0.0.1:7447`), no scouting, no connection out.
//! Publishing beyond the host is an explicit choice: `expose: true`, and then every
//! non-loopback endpoint must be `tls/…`, peers must authenticate (mutual TLS, or
//! user/password, or both) and an `access` section must say which keys each peer may
//! subscribe to and query. [`NetConfig::validate`] checks all of this, and that every file
//! the section names exists and is readable, before a session is opened; each error names
//! the field.
//!
//! ```ron
//! network: (
//!     listen: ["tcp/127.0.0.1:7447", "tls/0.0.0.0:7448"],
//!     expose: true,
//!     tls: Some((
//!         certificate: "/etc/fovea/server.pem",
//!         private_key: "/etc/fovea/server.key",
//!         root_ca: Some("/etc/fovea/ca.pem"),
//!         client_auth: true,
//!     )),
//!     password_file: Some("/etc/fovea/users.txt"),
//!     access: Some((grants: [
//!         (cert_common_names: ["tracker"], keys: ["fovea/head/view/fovea", "fovea/head/info"]),
//!         (usernames: ["laptop"], keys: ["fovea/head/**"]),
//!     ])),
//! )
//! ```

use serde::Deserialize;
use std::net::IpAddr;
use std::path::{Path, PathBuf};

/// How the daemon's Zenoh session is exposed.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Zenoh endpoints the session listens on (`tcp/127.0.0.1:7447`,
    /// `unixsock-stream/<path>`, `tls/<address>:<port>`). Default: `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Allow endpoints beyond loopback. Off by default: a non-loopback endpoint is then a
    /// configuration error. On: every non-loopback endpoint must be `tls/…`, [`Self::tls`]
    /// set, peers authenticated ([`TlsConfig::client_auth`] or [`Self::password_file`]) and
    /// [`Self::access`] set.
    pub expose: bool,
    /// The TLS listener's certificate and key (needed by any `tls/…` endpoint).
    pub tls: Option<TlsConfig>,
    /// User/password authentication: a file of `user:password` lines (Zenoh's
    /// `transport/auth/usrpwd/dictionary_file`). Every peer, on every endpoint, must then
    /// present one of these pairs.
    pub password_file: Option<PathBuf>,
    /// Access control: which keys each peer may subscribe to and query. Without it (allowed
    /// only when not exposed) every peer that connects may read everything.
    pub access: Option<AccessConfig>,
    /// Also publish each view as a ROS 2 `sensor_msgs/msg/Image` (rmw_zenoh's scheme).
    pub ros: Option<crate::net::ros::RosConfig>,
    /// The scheduler slice, µs, of the threads that deliver samples: Zenoh's runtime
    /// threads, each camera's sink thread and view lanes ([`crate::net::slice`]). Default
    /// [`crate::net::PUBLISHER_SLICE_US`] (100, the kernel's minimum); 0 leaves their
    /// scheduling alone; else 100 to 100000. Gives no thread more CPU, only sooner.
    pub scheduler_slice_us: u32,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            listen: vec!["tcp/127.0.0.1:7447".to_string()],
            expose: false,
            tls: None,
            password_file: None,
            access: None,
            ros: None,
            scheduler_slice_us: crate::net::PUBLISHER_SLICE_US,
        }
    }
}

/// The TLS listener (Zenoh's `transport/link/tls`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The server certificate chain, PEM (`listen_certificate`).
    pub certificate: PathBuf,
    /// The server's private key, PEM (`listen_private_key`).
    pub private_key: PathBuf,
    /// The certificate authority that signs client certificates, PEM
    /// (`root_ca_certificate`); required with [`Self::client_auth`].
    #[serde(default)]
    pub root_ca: Option<PathBuf>,
    /// Mutual TLS: a peer must present a certificate signed by [`Self::root_ca`]
    /// (`enable_mtls`); its common name is then a subject for [`AccessConfig`].
    #[serde(default)]
    pub client_auth: bool,
}

/// Access control: everything not granted is denied (Zenoh's `access_control` with
/// `default_permission: "deny"`), on every endpoint, loopback included.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessConfig {
    /// What each subject may read.
    pub grants: Vec<Grant>,
}

/// Which keys a subject may subscribe to and query.
///
/// The subject is every peer matching all of the non-empty lists (each list: any of its
/// entries); a grant whose lists are all empty applies to every peer.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Grant {
    /// Common names of client certificates (mutual TLS).
    pub cert_common_names: Vec<String>,
    /// User names ([`NetConfig::password_file`]).
    pub usernames: Vec<String>,
    /// Network interfaces the peer connects through (`lo`, `eth0`).
    pub interfaces: Vec<String>,
    /// Link protocols the peer connects with (`tcp`, `tls`, `unixsock-stream`).
    pub link_protocols: Vec<String>,
    /// Zenoh key expressions the subject may subscribe to and query (and receive
    /// liveliness tokens on), e.g. `fovea/head/view/*`, `fovea/head/info`; ROS 2 graph
    /// tools need `@ros2_lv/**` too (`**` does not match `@…` chunks).
    pub keys: Vec<String>,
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
    /// A setting of the network section is invalid.
    #[error("network: {field}: {message}")]
    Invalid {
        /// The field, e.g. `listen[1]`, `tls.root_ca`, `access.grants[0].keys[2]`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A file the section names cannot be read.
    #[error("network: {field}: cannot read {}", path.display())]
    File {
        /// The field naming the file.
        field: String,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> NetConfigError {
    NetConfigError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// Where a listen endpoint is reachable from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reach {
    /// This host only (loopback address or Unix socket).
    Local,
    /// Other hosts.
    Network,
}

/// The protocol of a listen endpoint and whether it is loopback-only.
fn classify(endpoint: &str) -> Result<(&str, Reach), String> {
    let (proto, rest) = endpoint
        .split_once('/')
        .ok_or_else(|| "not a Zenoh endpoint (`<protocol>/<address>`)".to_string())?;
    // `<address>[?<metadata>][#<configuration>]`
    let address = rest.split(['?', '#']).next().unwrap_or("");
    if address.is_empty() {
        return Err("no address".into());
    }
    match proto {
        "unixsock-stream" => Ok((proto, Reach::Local)),
        "tcp" | "tls" => {
            let (host, port) = address
                .rsplit_once(':')
                .ok_or_else(|| format!("`{address}` has no port"))?;
            port.parse::<u16>()
                .map_err(|_| format!("`{port}` is not a port"))?;
            let host = host.trim_start_matches('[').trim_end_matches(']');
            let local = if host.eq_ignore_ascii_case("localhost") {
                true
            } else {
                match host.parse::<IpAddr>() {
                    Ok(ip) => ip.is_loopback(),
                    // A host name other than localhost may resolve to any address.
                    Err(_) => false,
                }
            };
            Ok((proto, if local { Reach::Local } else { Reach::Network }))
        }
        other => Err(format!(
            "protocol `{other}` is not offered (tcp, tls, unixsock-stream)"
        )),
    }
}

/// Reads `path` (named by `field`) and checks it holds a PEM block whose label contains
/// `label` (`CERTIFICATE`, `PRIVATE KEY`).
fn check_pem(field: &str, path: &Path, label: &str) -> Result<(), NetConfigError> {
    let text = read(field, path)?;
    let found = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("-----BEGIN "))
        .any(|l| l.contains(label));
    if found {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("{} holds no PEM {label}", path.display()),
        ))
    }
}

fn read(field: &str, path: &Path) -> Result<String, NetConfigError> {
    std::fs::read_to_string(path).map_err(|source| NetConfigError::File {
        field: field.to_string(),
        path: path.to_path_buf(),
        source,
    })
}

/// Zenoh's dictionary format: one `user:password` per non-empty line, neither empty.
fn check_password_file(field: &str, path: &Path) -> Result<(), NetConfigError> {
    let text = read(field, path)?;
    let mut users = 0;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let ok = line
            .split_once(':')
            .is_some_and(|(u, p)| !u.trim().is_empty() && !p.trim().is_empty());
        if !ok {
            return Err(invalid(
                field,
                format!(
                    "{} line {}: not `user:password` (both non-empty)",
                    path.display(),
                    i + 1
                ),
            ));
        }
        users += 1;
    }
    if users == 0 {
        return Err(invalid(field, format!("{} holds no user", path.display())));
    }
    Ok(())
}

impl NetConfig {
    /// Checks the section: endpoints parse and are loopback unless [`Self::expose`]; an
    /// exposed session has TLS on every non-loopback endpoint, peer authentication and
    /// access control; every file exists, is readable and holds what it should; every
    /// granted key is a valid key expression. Each error names its field.
    pub fn validate(&self) -> Result<(), NetConfigError> {
        if self.listen.is_empty() {
            return Err(invalid("listen", "no endpoint"));
        }
        let mut exposed = false;
        let mut any_tls = false;
        for (i, endpoint) in self.listen.iter().enumerate() {
            let field = format!("listen[{i}]");
            let (proto, reach) =
                classify(endpoint).map_err(|m| invalid(&field, format!("`{endpoint}`: {m}")))?;
            any_tls |= proto == "tls";
            if reach == Reach::Network {
                if !self.expose {
                    return Err(invalid(
                        field,
                        format!(
                            "`{endpoint}` is reachable from other hosts; set `expose: true` \
                             to publish beyond this host (TLS, authentication and access \
                             control are then required), or listen on 127.0.0.1 or a Unix \
                             socket"
                        ),
                    ));
                }
                if proto != "tls" {
                    return Err(invalid(
                        field,
                        format!("`{endpoint}`: an exposed endpoint must be `tls/…`"),
                    ));
                }
                exposed = true;
            }
        }
        if let Some(tls) = &self.tls {
            check_pem("tls.certificate", &tls.certificate, "CERTIFICATE")?;
            check_pem("tls.private_key", &tls.private_key, "PRIVATE KEY")?;
            match &tls.root_ca {
                Some(ca) => check_pem("tls.root_ca", ca, "CERTIFICATE")?,
                None if tls.client_auth => {
                    return Err(invalid(
                        "tls.root_ca",
                        "client_auth needs the CA that signs client certificates",
                    ))
                }
                None => {}
            }
        } else if any_tls {
            return Err(invalid(
                "tls",
                "a `tls/…` endpoint needs the server certificate and key",
            ));
        }
        if let Some(path) = &self.password_file {
            check_password_file("password_file", path)?;
        }
        if exposed {
            let mtls = self.tls.as_ref().is_some_and(|t| t.client_auth);
            if !mtls && self.password_file.is_none() {
                return Err(invalid(
                    "expose",
                    "an exposed session must authenticate peers: set `tls.client_auth: \
                     true` (mutual TLS) or `password_file`",
                ));
            }
            if self.access.is_none() {
                return Err(invalid(
                    "access",
                    "an exposed session needs access control: grant each subject the keys \
                     it may read",
                ));
            }
        }
        if let Some(access) = &self.access {
            for (g, grant) in access.grants.iter().enumerate() {
                if grant.keys.is_empty() {
                    return Err(invalid(format!("access.grants[{g}].keys"), "no key"));
                }
                for (k, key) in grant.keys.iter().enumerate() {
                    zenoh::key_expr::KeyExpr::try_from(key.as_str()).map_err(|e| {
                        invalid(
                            format!("access.grants[{g}].keys[{k}]"),
                            format!("`{key}` is not a key expression: {e}"),
                        )
                    })?;
                }
                let lists = [
                    ("cert_common_names", &grant.cert_common_names),
                    ("usernames", &grant.usernames),
                    ("interfaces", &grant.interfaces),
                    ("link_protocols", &grant.link_protocols),
                ];
                for (name, list) in lists {
                    if let Some(j) = list.iter().position(|s| s.is_empty()) {
                        return Err(invalid(
                            format!("access.grants[{g}].{name}[{j}]"),
                            "empty (leave the list empty to match any)",
                        ));
                    }
                }
            }
        }
        if let Some(ros) = &self.ros {
            ros.validate().map_err(|e| match e {
                crate::net::ros::RosError::Config { field, message } => {
                    invalid(format!("ros.{field}"), message)
                }
                other => invalid("ros", other.to_string()),
            })?;
        }
        if let Some(p) = crate::net::slice::slice_problem(self.scheduler_slice_us) {
            return Err(invalid("scheduler_slice_us", p));
        }
        Ok(())
    }

    /// The Zenoh configuration for the daemon's session: peer mode, listening on
    /// [`NetConfig::listen`] only, multicast and gossip scouting off, plus TLS,
    /// user/password authentication and access control as configured. Validates first
    /// ([`NetConfig::validate`]).
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NetConfigError> {
        self.validate()?;
        let mut config = zenoh::Config::default();
        let set = |config: &mut zenoh::Config, field: &'static str, value: String| {
            config
                .insert_json5(field, &value)
                .map_err(|e| NetConfigError::Zenoh {
                    field,
                    message: e.to_string(),
                })
        };
        let json = |field: &'static str, v: &dyn erased::Json| {
            v.to_json().map_err(|e| NetConfigError::Zenoh {
                field,
                message: e.to_string(),
            })
        };
        set(&mut config, "mode", "\"peer\"".to_string())?;
        set(
            &mut config,
            "listen/endpoints",
            json("listen/endpoints", &self.listen)?,
        )?;
        set(
            &mut config,
            "scouting/multicast/enabled",
            "false".to_string(),
        )?;
        set(&mut config, "scouting/gossip/enabled", "false".to_string())?;
        if let Some(tls) = &self.tls {
            set(
                &mut config,
                "transport/link/tls/listen_certificate",
                json("transport/link/tls/listen_certificate", &tls.certificate)?,
            )?;
            set(
                &mut config,
                "transport/link/tls/listen_private_key",
                json("transport/link/tls/listen_private_key", &tls.private_key)?,
            )?;
            if let Some(ca) = &tls.root_ca {
                set(
                    &mut config,
                    "transport/link/tls/root_ca_certificate",
                    json("transport/link/tls/root_ca_certificate", ca)?,
                )?;
            }
            set(
                &mut config,
                "transport/link/tls/enable_mtls",
                tls.client_auth.to_string(),
            )?;
        }
        if let Some(path) = &self.password_file {
            set(
                &mut config,
                "transport/auth/usrpwd/dictionary_file",
                json("transport/auth/usrpwd/dictionary_file", path)?,
            )?;
        }
        if let Some(access) = &self.access {
            set(
                &mut config,
                "access_control",
                json("access_control", &access_control(access))?,
            )?;
        }
        Ok(config)
    }
}

/// Zenoh's `access_control` section for `access`: per grant one subject, one rule for what
/// the peer sends (subscriptions, queries, liveliness interest on its keys), one for what
/// fovea sends it (samples, replies, queryable and liveliness declarations on its keys),
/// and a policy tying them; everything else denied.
fn access_control(access: &AccessConfig) -> serde_json::Value {
    use serde_json::{json, Map, Value};
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (g, grant) in access.grants.iter().enumerate() {
        let mut subject = Map::new();
        subject.insert("id".into(), json!(format!("grant{g}")));
        for (name, list) in [
            ("cert_common_names", &grant.cert_common_names),
            ("usernames", &grant.usernames),
            ("interfaces", &grant.interfaces),
            ("link_protocols", &grant.link_protocols),
        ] {
            // Zenoh: an absent property matches any; an empty list is invalid.
            if !list.is_empty() {
                subject.insert(name.into(), json!(list));
            }
        }
        subjects.push(Value::Object(subject));
        rules.push(json!({
            "id": format!("grant{g}-in"),
            "messages": ["declare_subscriber", "query", "liveliness_query",
                         "declare_liveliness_subscriber"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": grant.keys,
        }));
        rules.push(json!({
            "id": format!("grant{g}-out"),
            "messages": ["put", "delete", "reply", "declare_queryable", "liveliness_token"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": grant.keys,
        }));
        policies.push(json!({
            "id": format!("grant{g}"),
            "rules": [format!("grant{g}-in"), format!("grant{g}-out")],
            "subjects": [format!("grant{g}")],
        }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// `serde_json::to_string` behind a trait object, so one closure serialises the settings'
/// different types.
mod erased {
    pub trait Json {
        fn to_json(&self) -> Result<String, serde_json::Error>;
    }
    impl<T: serde::Serialize + ?Sized> Json for T {
        fn to_json(&self) -> Result<String, serde_json::Error> {
            serde_json::to_string(self)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_loopback_and_valid() {
        let c = NetConfig::default();
        assert_eq!(c.listen, ["tcp/127.0.0.1:7447"]);
        assert!(!c.expose);
        c.validate().unwrap();
        c.zenoh_config().unwrap();
    }

    #[test]
    fn endpoints_are_classified() {
        for (e, reach) in [
            ("tcp/127.0.0.1:7447", Reach::Local),
            ("tcp/[::1]:7447", Reach::Local),
            ("tls/localhost:7448", Reach::Local),
            ("unixsock-stream//run/fovea.sock", Reach::Local),
            ("tcp/0.0.0.0:7447", Reach::Network),
            ("tcp/[::]:7447", Reach::Network),
            ("tls/192.168.1.4:7448#iface=eth0", Reach::Network),
            ("tcp/robot.local:7447", Reach::Network),
        ] {
            assert_eq!(classify(e).unwrap().1, reach, "{e}");
        }
        for e in [
            "tcp127.0.0.1",
            "tcp/127.0.0.1",
            "udp/127.0.0.1:7447",
            "tcp/",
        ] {
            assert!(classify(e).is_err(), "{e}");
        }
    }

    #[test]
    fn a_non_loopback_endpoint_needs_expose_and_says_where() {
        let c = NetConfig {
            listen: vec!["tcp/127.0.0.1:7447".into(), "tcp/0.0.0.0:7447".into()],
            ..NetConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.starts_with("network: listen[1]: `tcp/0.0.0.0:7447`"),
            "{e}"
        );
        assert!(e.contains("expose: true"), "{e}");
        // Exposed, but plain TCP.
        let c = NetConfig { expose: true, ..c };
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("listen[1]") && e.contains("must be `tls/"),
            "{e}"
        );
    }

    #[test]
    fn exposure_requires_tls_authentication_and_access() {
        let dir = tempfile::tempdir().unwrap();
        let pem = |name: &str, label: &str| {
            let p = dir.path().join(name);
            std::fs::write(
                &p,
                format!("-----BEGIN {label}-----\nAA==\n-----END {label}-----\n"),
            )
            .unwrap();
            p
        };
        let tls = TlsConfig {
            certificate: pem("c.pem", "CERTIFICATE"),
            private_key: pem("k.pem", "PRIVATE KEY"),
            root_ca: None,
            client_auth: false,
        };
        let base = NetConfig {
            listen: vec!["tls/0.0.0.0:7448".into()],
            expose: true,
            ..NetConfig::default()
        };
        let err = |c: &NetConfig| c.validate().unwrap_err().to_string();
        assert!(err(&base).starts_with("network: tls:"), "{}", err(&base));
        let c = NetConfig {
            tls: Some(tls.clone()),
            ..base.clone()
        };
        assert!(err(&c).starts_with("network: expose:"), "{}", err(&c));
        let c = NetConfig {
            tls: Some(TlsConfig {
                client_auth: true,
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(err(&c).starts_with("network: tls.root_ca:"), "{}", err(&c));
        let c = NetConfig {
            tls: Some(TlsConfig {
                client_auth: true,
                root_ca: Some(pem("ca.pem", "CERTIFICATE")),
                ..tls.clone()
            }),
            ..base.clone()
        };
        assert!(err(&c).starts_with("network: access:"), "{}", err(&c));
        let c = NetConfig {
            access: Some(AccessConfig {
                grants: vec![Grant {
                    cert_common_names: vec!["tracker".into()],
                    keys: vec!["fovea/cam/view/*".into()],
                    ..Grant::default()
                }],
            }),
            ..c
        };
        c.validate().unwrap();
        c.zenoh_config().unwrap();
    }

    #[test]
    fn files_are_checked_and_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.pem");
        let c = NetConfig {
            tls: Some(TlsConfig {
                certificate: missing.clone(),
                private_key: missing.clone(),
                root_ca: None,
                client_auth: false,
            }),
            ..NetConfig::default()
        };
        let e = c.validate().unwrap_err();
        let chain = crate::error::Chain(&e).to_string();
        assert!(
            chain.starts_with("network: tls.certificate: cannot read"),
            "{chain}"
        );
        assert!(chain.contains("missing.pem"), "{chain}");
        // A key where the certificate should be.
        let key = dir.path().join("k.pem");
        std::fs::write(
            &key,
            "-----BEGIN PRIVATE KEY-----\nAA==\n-----END PRIVATE KEY-----\n",
        )
        .unwrap();
        let c = NetConfig {
            tls: Some(TlsConfig {
                certificate: key.clone(),
                private_key: key.clone(),
                root_ca: None,
                client_auth: false,
            }),
            ..NetConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.starts_with("network: tls.certificate:") && e.contains("no PEM CERTIFICATE"),
            "{e}"
        );
        // Password files in Zenoh's format.
        let pw = dir.path().join("users.txt");
        for (text, ok) in [
            ("a:b\n\nc: d\n", true),
            ("a:\n", false),
            ("ab\n", false),
            ("\n", false),
        ] {
            std::fs::write(&pw, text).unwrap();
            let c = NetConfig {
                password_file: Some(pw.clone()),
                ..NetConfig::default()
            };
            match c.validate() {
                Ok(()) => assert!(ok, "{text:?}"),
                Err(e) => {
                    assert!(!ok, "{text:?}: {e}");
                    assert!(e.to_string().starts_with("network: password_file:"), "{e}");
                }
            }
        }
    }

    #[test]
    fn grants_are_checked_and_translated() {
        let mut c = NetConfig {
            access: Some(AccessConfig {
                grants: vec![Grant {
                    usernames: vec!["u".into()],
                    keys: vec!["fovea/cam/stats".into(), "fovea//x".into()],
                    ..Grant::default()
                }],
            }),
            ..NetConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.starts_with("network: access.grants[0].keys[1]:"), "{e}");
        c.access = Some(AccessConfig {
            grants: vec![
                Grant {
                    usernames: vec!["u".into()],
                    keys: vec!["fovea/cam/stats".into()],
                    ..Grant::default()
                },
                Grant {
                    keys: vec!["fovea/**".into()],
                    ..Grant::default()
                },
            ],
        });
        c.validate().unwrap();
        let acl = access_control(c.access.as_ref().unwrap());
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"][0]["usernames"][0], "u");
        // An empty grant is Zenoh's wildcard subject: no property at all.
        assert_eq!(acl["subjects"][1].as_object().unwrap().len(), 1);
        assert_eq!(acl["rules"].as_array().unwrap().len(), 4);
        assert_eq!(acl["policies"][1]["rules"][1], "grant1-out");
        c.zenoh_config().unwrap();
    }

    #[test]
    fn the_section_parses_from_ron() {
        let c: NetConfig = ron::from_str(
            r#"(listen: ["tls/0.0.0.0:7448"], expose: true,
                tls: Some((certificate: "c.pem", private_key: "k.pem", root_ca: Some("ca.pem"), client_auth: true)),
                access: Some((grants: [(cert_common_names: ["t"], keys: ["fovea/**"])])))"#,
        )
        .unwrap();
        assert!(c.expose && c.tls.unwrap().client_auth);
        assert_eq!(c.scheduler_slice_us, crate::net::PUBLISHER_SLICE_US);
        assert!(ron::from_str::<NetConfig>("(exposed: true)").is_err());
    }

    #[test]
    fn the_scheduler_slice_is_checked_and_names_its_field() {
        for us in [0, 100, 2000, 100_000] {
            let c: NetConfig = ron::from_str(&format!("(scheduler_slice_us: {us})")).unwrap();
            assert_eq!(c.scheduler_slice_us, us);
            c.validate().unwrap();
        }
        for us in [1, 99, 100_001] {
            let c = NetConfig {
                scheduler_slice_us: us,
                ..NetConfig::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(
                e.contains("scheduler_slice_us") && e.contains(&us.to_string()),
                "{e}"
            );
        }
    }
}
