//! Receive a `fovea daemon`'s views over Zenoh: ask `fovea/<camera>/info` what is
//! published, subscribe to `fovea/<camera>/view/*`, decode each sample's header (the
//! layout in the README, read here with `fovea::net::ViewHeader`) and print the views per
//! second and the median latency from the daemon's publication (the header's
//! `published_unix_ns`; one host, one clock) to this process's receive.
//!
//! `cargo run --example zenoh_subscribe -- [ENDPOINT] [CAMERA] [SECONDS]`
//! (default `tcp/127.0.0.1:7447 head 10`, the daemon's default listening endpoint).

use fovea::net::ViewHeader;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use zenoh::Wait;

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut args = std::env::args().skip(1);
    let endpoint = args.next().unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let camera = args.next().unwrap_or_else(|| "head".into());
    let seconds: f64 = args.next().map_or(Ok(10.0), |s| s.parse())?;

    // On the daemon's host a sample reaches the callback through fewer threads with
    // fovea's advised runtime (see the README); Zenoh reads it when the first session
    // opens. No other thread runs yet.
    if std::env::var_os(fovea::net::RUNTIME_ENV).is_none() {
        std::env::set_var(
            fovea::net::RUNTIME_ENV,
            fovea::net::LOCAL_SUBSCRIBER_RUNTIME,
        );
    }

    // A peer that connects to the daemon and listens nowhere, with no scouting.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"")?;
    config.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))?;
    config.insert_json5("listen/endpoints", "[]")?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    let session = zenoh::open(config).wait()?;
    // Its threads now run: let them take a core at once when a sample wakes them (see the
    // README; Linux 6.12 on, ignored before).
    if let Err(e) = fovea::net::shorten_zenoh_slices(fovea::net::SUBSCRIBER_SLICE_US) {
        eprintln!("keeping the kernel's scheduler slice: {e}");
    }

    let replies = session
        .get(format!("fovea/{camera}/info"))
        .timeout(Duration::from_secs(5))
        .wait()?;
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            let info: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes())?;
            println!(
                "camera {}: header version {}, calibration {}, views:",
                info["camera"], info["header_version"], info["calibration"]["hash"]
            );
            for v in info["views"].as_array().into_iter().flatten() {
                println!(
                    "  {} ({}×{} {}, parameters {})",
                    v["name"], v["width"], v["height"], v["format"], v["params_hash"]
                );
            }
        }
    }

    let views = session
        .declare_subscriber(format!("fovea/{camera}/view/*"))
        .wait()?;
    let start = Instant::now();
    let mut window = Instant::now();
    // Per view: latencies (ms) of the samples of the current window.
    let mut counts: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut first = true;
    while start.elapsed().as_secs_f64() < seconds {
        if let Ok(Some(sample)) = views.recv_timeout(Duration::from_millis(200)) {
            let bytes = sample.payload().to_bytes();
            match ViewHeader::read(&bytes) {
                Ok((h, pixels)) => {
                    let name = sample.key_expr().as_str().rsplit('/').next().unwrap_or("");
                    let now = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_nanos() as u64);
                    let ms = now.saturating_sub(h.published_unix_ns) as f64 / 1e6;
                    counts.entry(name.to_string()).or_default().push(ms);
                    if std::mem::take(&mut first) {
                        println!(
                            "first: {name} #{} {}×{} {:?}, {} pixel bytes",
                            h.sequence,
                            h.width,
                            h.height,
                            h.kind,
                            pixels.len()
                        );
                    }
                }
                Err(e) => eprintln!("{}: {e}", sample.key_expr()),
            }
        }
        if window.elapsed() >= Duration::from_secs(1) {
            let secs = window.elapsed().as_secs_f64();
            let line: Vec<String> = counts
                .iter_mut()
                .map(|(k, ms)| {
                    ms.sort_by(f64::total_cmp);
                    let p50 = ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN);
                    format!("{k} {:.1}/s p50 {p50:.2} ms", ms.len() as f64 / secs)
                })
                .collect();
            println!("{}", line.join(", "));
            counts.clear();
            window = Instant::now();
        }
    }
    Ok(())
}
