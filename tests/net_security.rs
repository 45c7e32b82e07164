//! The Zenoh session's security, end to end on loopback: a publisher session opened from
//! [`NetConfig`] (TLS listener with mutual TLS, user/password authentication and access
//! control) publishes `fovea/cam/view/x` and `fovea/cam/stats` and answers
//! `fovea/cam/info`; client sessions with missing or wrong credentials get nothing, one with
//! the right credentials gets exactly what it was granted. Certificates (a CA, the server's,
//! the client's, and a second, unrelated CA with its own client certificate) are generated
//! by the test with rcgen; no private key is committed.
//!
//! "The daemon logs the refusal": a tracing subscriber in the test captures Zenoh's own
//! log lines (the ones the daemon's log shows at debug level, trace for access control)
//! and each refusal test asserts its line appears.

#![cfg(all(feature = "zenoh", feature = "cli"))]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fovea::net::config::{AccessConfig, Grant, NetConfig, TlsConfig};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::Layer;
use zenoh::Wait;

/// How long a refused client waits for a sample before the test says it got nothing.
const NOTHING_FOR: Duration = Duration::from_secs(2);
/// How long an accepted client may take to get its first sample.
const FIRST_SAMPLE_WITHIN: Duration = Duration::from_secs(10);

// ---------------------------------------------------------------------------------------
// Zenoh's log, captured.

fn log() -> &'static Mutex<Vec<String>> {
    static LOG: OnceLock<Mutex<Vec<String>>> = OnceLock::new();
    LOG.get_or_init(|| Mutex::new(Vec::new()))
}

struct Capture;

struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl<S: tracing::Subscriber> Layer<S> for Capture {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        let mut m = Message(String::new());
        event.record(&mut m);
        let meta = event.metadata();
        let line = format!("{} {}: {}", meta.level(), meta.target(), m.0);
        log().lock().unwrap_or_else(|p| p.into_inner()).push(line);
    }
}

/// Zenoh's lines at debug and above, and access control's trace lines (its decisions).
fn install_capture() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        let filter = tracing_subscriber::filter::filter_fn(|meta| {
            let t = meta.target();
            t.starts_with("zenoh")
                && (*meta.level() <= tracing::Level::DEBUG || t.contains("access_control"))
        });
        let subscriber = tracing_subscriber::registry().with(Capture.with_filter(filter));
        tracing::subscriber::set_global_default(subscriber).unwrap();
    });
}

/// One test at a time (when the harness runs them as threads of one process), so the log
/// lines a test looks at are its own.
fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    install_capture();
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// The TLS listener's refusal: its accept loop logs the failed handshake at WARN (with a
/// hint about open files that does not apply), e.g. `invalid peer certificate:
/// UnknownIssuer`.
fn tls_refusal(from: usize) {
    let l = refusal_logged(
        from,
        &[
            "WARN zenoh_link_tls::unicast",
            "Hint: increase the system open file limit",
        ],
    );
    eprintln!("refusal: {l}");
}

fn log_len() -> usize {
    log().lock().unwrap().len()
}

/// Waits (a little: Zenoh logs from its own tasks) for a line after `from` containing
/// every one of `parts`, and returns it.
fn refusal_logged(from: usize, parts: &[&str]) -> String {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        {
            let log = log().lock().unwrap();
            if let Some(l) = log[from..]
                .iter()
                .find(|l| parts.iter().all(|p| l.contains(p)))
            {
                return l.clone();
            }
            if Instant::now() > deadline {
                panic!(
                    "no log line with {parts:?}; the test's lines:\n{}",
                    log[from..].join("\n")
                );
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

// ---------------------------------------------------------------------------------------
// Certificates.

struct Pki {
    _dir: tempfile::TempDir,
    ca: PathBuf,
    server_cert: PathBuf,
    server_key: PathBuf,
    client_cert: PathBuf,
    client_key: PathBuf,
    /// Signed by a CA the server does not know, same common name.
    wrong_cert: PathBuf,
    wrong_key: PathBuf,
    wrong_ca: PathBuf,
    users: PathBuf,
}

fn new_ca(name: &str) -> (String, Issuer<'static, KeyPair>) {
    let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, name);
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let key = KeyPair::generate().unwrap();
    let cert = params.self_signed(&key).unwrap();
    (cert.pem(), Issuer::new(params, key))
}

fn leaf(
    issuer: &Issuer<'static, KeyPair>,
    cn: &str,
    sans: &[&str],
    usage: ExtendedKeyUsagePurpose,
) -> (String, String) {
    let mut params =
        CertificateParams::new(sans.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    params.distinguished_name.push(DnType::CommonName, cn);
    params.use_authority_key_identifier_extension = true;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![usage];
    let key = KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, issuer).unwrap();
    (cert.pem(), key.serialize_pem())
}

fn pki() -> Pki {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let (ca_pem, ca) = new_ca("fovea test CA");
    let (server_pem, server_key) = leaf(
        &ca,
        "localhost",
        &["localhost", "127.0.0.1"],
        ExtendedKeyUsagePurpose::ServerAuth,
    );
    let (client_pem, client_key) = leaf(&ca, "tracker", &[], ExtendedKeyUsagePurpose::ClientAuth);
    let (wrong_ca_pem, wrong_ca) = new_ca("unrelated CA");
    let (wrong_pem, wrong_key) = leaf(
        &wrong_ca,
        "tracker",
        &[],
        ExtendedKeyUsagePurpose::ClientAuth,
    );
    Pki {
        ca: write("ca.pem", &ca_pem),
        server_cert: write("server.pem", &server_pem),
        server_key: write("server.key", &server_key),
        client_cert: write("client.pem", &client_pem),
        client_key: write("client.key", &client_key),
        wrong_cert: write("wrong.pem", &wrong_pem),
        wrong_key: write("wrong.key", &wrong_key),
        wrong_ca: write("wrong-ca.pem", &wrong_ca_pem),
        users: write("users.txt", "tracker:s3cret\nlaptop:other\n"),
        _dir: dir,
    }
}

// ---------------------------------------------------------------------------------------
// The publisher.

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The daemon's side: a session from [`NetConfig`] publishing both keys every 50 ms and
/// answering `fovea/cam/info`, until dropped.
struct Publisher {
    endpoint_port: u16,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Publisher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// mTLS with `pki`'s CA, the password file, and one grant: the peer whose certificate says
/// `tracker` and who logs in as `tracker` may read the views and the info, nothing else.
fn secured(pki: &Pki, port: u16) -> NetConfig {
    NetConfig {
        listen: vec![format!("tls/127.0.0.1:{port}")],
        tls: Some(TlsConfig {
            certificate: pki.server_cert.clone(),
            private_key: pki.server_key.clone(),
            root_ca: Some(pki.ca.clone()),
            client_auth: true,
        }),
        password_file: Some(pki.users.clone()),
        access: Some(AccessConfig {
            grants: vec![Grant {
                cert_common_names: vec!["tracker".into()],
                usernames: vec!["tracker".into()],
                keys: vec!["fovea/cam/view/*".into(), "fovea/cam/info".into()],
                ..Grant::default()
            }],
        }),
        ..NetConfig::default()
    }
}

fn publisher(cfg: NetConfig, port: u16) -> Publisher {
    let session = zenoh::open(cfg.zenoh_config().unwrap()).wait().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let thread = std::thread::spawn(move || {
        let _info = session
            .declare_queryable("fovea/cam/info")
            .callback(|q| {
                let _ = q.reply("fovea/cam/info", "info").wait();
            })
            .wait()
            .unwrap();
        let view = session
            .declare_publisher("fovea/cam/view/x")
            .wait()
            .unwrap();
        let stats = session.declare_publisher("fovea/cam/stats").wait().unwrap();
        let mut i = 0u64;
        while !s.load(Ordering::Relaxed) {
            view.put(format!("view {i}")).wait().unwrap();
            stats.put(format!("stats {i}")).wait().unwrap();
            i += 1;
            std::thread::sleep(Duration::from_millis(50));
        }
        drop((view, stats));
        session.close().wait().unwrap();
    });
    Publisher {
        endpoint_port: port,
        stop,
        thread: Some(thread),
    }
}

// ---------------------------------------------------------------------------------------
// The clients.

#[derive(Default)]
struct Client<'a> {
    /// `tcp` or `tls`.
    proto: &'a str,
    /// CA to verify the server with.
    ca: Option<&'a Path>,
    /// Client certificate and key.
    cert: Option<(&'a Path, &'a Path)>,
    user: Option<(&'a str, &'a str)>,
}

/// What a client got: the samples of each key, and whether its session opened at all.
#[derive(Debug)]
struct Got {
    opened: Result<(), String>,
    views: usize,
    stats: usize,
    info: usize,
}

fn connect(c: &Client, port: u16, wait: Duration, until_views: Option<usize>) -> Got {
    let mut config = zenoh::Config::default();
    let mut set = |k: &str, v: String| config.insert_json5(k, &v).unwrap();
    // Client mode: the open fails at once when the daemon refuses the link (no retry).
    set("mode", "\"client\"".into());
    set(
        "connect/endpoints",
        format!("[\"{}/127.0.0.1:{port}\"]", c.proto),
    );
    set("scouting/multicast/enabled", "false".into());
    set("scouting/gossip/enabled", "false".into());
    let path = |p: &Path| serde_json::to_string(p).unwrap();
    if let Some(ca) = c.ca {
        set("transport/link/tls/root_ca_certificate", path(ca));
    }
    if let Some((cert, key)) = c.cert {
        set("transport/link/tls/connect_certificate", path(cert));
        set("transport/link/tls/connect_private_key", path(key));
        set("transport/link/tls/enable_mtls", "true".into());
    }
    if let Some((user, password)) = c.user {
        set("transport/auth/usrpwd/user", format!("\"{user}\""));
        set("transport/auth/usrpwd/password", format!("\"{password}\""));
    }
    let session = match zenoh::open(config).wait() {
        Ok(s) => s,
        Err(e) => {
            return Got {
                opened: Err(e.to_string()),
                views: 0,
                stats: 0,
                info: 0,
            }
        }
    };
    let views = session
        .declare_subscriber("fovea/cam/view/x")
        .wait()
        .unwrap();
    let stats = session
        .declare_subscriber("fovea/cam/stats")
        .wait()
        .unwrap();
    let (mut nv, mut ns) = (0, 0);
    let deadline = Instant::now() + wait;
    while Instant::now() < deadline {
        while views.try_recv().ok().flatten().is_some() {
            nv += 1;
        }
        while stats.try_recv().ok().flatten().is_some() {
            ns += 1;
        }
        if until_views.is_some_and(|n| nv >= n) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let replies = session
        .get("fovea/cam/info")
        .timeout(Duration::from_secs(1))
        .wait()
        .unwrap();
    let mut info = 0;
    while let Ok(r) = replies.recv() {
        if r.result().is_ok() {
            info += 1;
        }
    }
    drop((views, stats, replies));
    session.close().wait().unwrap();
    Got {
        opened: Ok(()),
        views: nv,
        stats: ns,
        info,
    }
}

fn assert_nothing(got: &Got, case: &str) {
    assert_eq!(
        (got.views, got.stats, got.info),
        (0, 0, 0),
        "{case}: a refused client received samples: {got:?}"
    );
}

struct Setup {
    pki: Pki,
    publisher: Publisher,
    _serial: MutexGuard<'static, ()>,
}

fn setup() -> Setup {
    let serial = serial();
    let pki = pki();
    let port = free_port();
    let publisher = publisher(secured(&pki, port), port);
    Setup {
        pki,
        publisher,
        _serial: serial,
    }
}

fn tracker<'a>(pki: &'a Pki) -> Client<'a> {
    Client {
        proto: "tls",
        ca: Some(&pki.ca),
        cert: Some((&pki.client_cert, &pki.client_key)),
        user: Some(("tracker", "s3cret")),
    }
}

// ---------------------------------------------------------------------------------------
// The cases.

#[test]
fn a_plain_tcp_client_of_the_tls_endpoint_gets_nothing() {
    let s = setup();
    let from = log_len();
    let c = Client {
        proto: "tcp",
        user: Some(("tracker", "s3cret")),
        ..Client::default()
    };
    let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
    assert_nothing(&got, "plain TCP");
    tls_refusal(from);
}

#[test]
fn a_tls_client_without_a_certificate_gets_nothing_under_mutual_tls() {
    let s = setup();
    let from = log_len();
    let c = Client {
        cert: None,
        ..tracker(&s.pki)
    };
    let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
    assert_nothing(&got, "no client certificate");
    tls_refusal(from);
}

#[test]
fn a_client_certificate_from_another_ca_gets_nothing() {
    let s = setup();
    let from = log_len();
    let c = Client {
        cert: Some((&s.pki.wrong_cert, &s.pki.wrong_key)),
        ..tracker(&s.pki)
    };
    let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
    assert_nothing(&got, "certificate of an unrelated CA");
    tls_refusal(from);
    // Nor does a client that trusts only the unrelated CA accept the server.
    let c = Client {
        ca: Some(&s.pki.wrong_ca),
        ..tracker(&s.pki)
    };
    let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
    assert_nothing(&got, "server verified against an unrelated CA");
}

#[test]
fn a_wrong_or_missing_password_gets_nothing() {
    let s = setup();
    for (user, case, line) in [
        (
            Some(("tracker", "wrong")),
            "wrong password",
            "Invalid password",
        ),
        (Some(("nobody", "s3cret")), "unknown user", "Invalid user"),
        (None, "no credentials", "UsrPwd extension"),
    ] {
        let from = log_len();
        let c = Client {
            user,
            ..tracker(&s.pki)
        };
        let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
        assert_nothing(&got, case);
        let l = refusal_logged(from, &["zenoh_transport", line]);
        eprintln!("{case}: {l}");
    }
}

#[test]
fn keys_outside_the_grant_get_nothing_while_granted_keys_arrive() {
    let s = setup();
    let from = log_len();
    // Another user with the right certificate: no grant at all.
    let c = Client {
        user: Some(("laptop", "other")),
        ..tracker(&s.pki)
    };
    let got = connect(&c, s.publisher.endpoint_port, NOTHING_FOR, None);
    assert!(got.opened.is_ok(), "{got:?}");
    assert_nothing(&got, "authenticated, no grant");
    refusal_logged(
        from,
        &["access_control", "is unauthorized to", "fovea/cam/view/x"],
    );
    // The tracker: views and info, never stats.
    let from = log_len();
    let got = connect(
        &tracker(&s.pki),
        s.publisher.endpoint_port,
        Duration::from_secs(3),
        None,
    );
    assert!(got.opened.is_ok(), "{got:?}");
    assert!(got.views >= 5, "granted views did not arrive: {got:?}");
    assert!(
        got.info >= 1,
        "the granted info query got no reply: {got:?}"
    );
    assert_eq!(got.stats, 0, "stats were not granted: {got:?}");
    refusal_logged(
        from,
        &["access_control", "is unauthorized to", "fovea/cam/stats"],
    );
}

#[test]
fn the_right_certificate_and_password_receive_samples() {
    let s = setup();
    let t0 = Instant::now();
    let got = connect(
        &tracker(&s.pki),
        s.publisher.endpoint_port,
        FIRST_SAMPLE_WITHIN,
        Some(3),
    );
    assert!(got.opened.is_ok(), "{got:?}");
    assert!(
        got.views >= 3,
        "no views within {FIRST_SAMPLE_WITHIN:?}: {got:?}"
    );
    assert!(got.info >= 1, "{got:?}");
    eprintln!("first 3 views after {:?}", t0.elapsed());
}

#[test]
fn the_default_config_listens_on_loopback_without_credentials() {
    let _g = serial();
    let port = free_port();
    let cfg = NetConfig {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..NetConfig::default()
    };
    let _p = publisher(cfg, port);
    let c = Client {
        proto: "tcp",
        ..Client::default()
    };
    let got = connect(&c, port, FIRST_SAMPLE_WITHIN, Some(3));
    assert!(got.views >= 3 && got.stats >= 1, "{got:?}");
}
