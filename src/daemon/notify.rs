//! The systemd service protocol (sd_notify(3)) as the daemon uses it: `READY=1`,
//! `RELOADING=1` (with `MONOTONIC_USEC`, as `Type=notify-reload` wants), `STOPPING=1`,
//! `STATUS=…` and `WATCHDOG=1`, over the datagram socket in `$NOTIFY_SOCKET` (crate
//! `sd-notify`). Without `$NOTIFY_SOCKET` (not under systemd) every call does nothing.
//!
//! A failed send is logged once and otherwise ignored: the service goes on without its
//! supervisor hearing from it, which systemd's own timeouts then handle.

use sd_notify::NotifyState;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Sends notifications to systemd.
#[derive(Debug)]
pub struct Notifier {
    enabled: bool,
    watchdog: Option<Duration>,
    warned: AtomicBool,
}

impl Notifier {
    /// From the environment: `$NOTIFY_SOCKET`, and `$WATCHDOG_USEC` (with
    /// `$WATCHDOG_PID`, when set, naming this process).
    pub fn from_env() -> Notifier {
        let mut usec = 0u64;
        let watchdog = sd_notify::watchdog_enabled(false, &mut usec)
            .then(|| Duration::from_micros(usec))
            .filter(|d| !d.is_zero());
        Notifier {
            enabled: std::env::var_os("NOTIFY_SOCKET").is_some(),
            watchdog,
            warned: AtomicBool::new(false),
        }
    }

    /// Whether systemd listens.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// The watchdog timeout systemd set (`WatchdogSec=`), if any; ping at half of it.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    fn send(&self, states: &[NotifyState]) {
        if !self.enabled {
            return;
        }
        if let Err(e) = sd_notify::notify(false, states) {
            if !self.warned.swap(true, Ordering::Relaxed) {
                tracing::warn!("cannot notify systemd through $NOTIFY_SOCKET: {e}");
            }
        }
    }

    /// Started (or reloaded): `READY=1` with a status line.
    pub fn ready(&self, status: &str) {
        self.send(&[NotifyState::Ready, NotifyState::Status(status)]);
    }

    /// A reload begins: `RELOADING=1` and the monotonic time.
    pub fn reloading(&self) {
        match NotifyState::monotonic_usec_now() {
            Ok(now) => self.send(&[NotifyState::Reloading, now]),
            Err(_) => self.send(&[NotifyState::Reloading]),
        }
    }

    /// Shutting down: `STOPPING=1`.
    pub fn stopping(&self, status: &str) {
        self.send(&[NotifyState::Stopping, NotifyState::Status(status)]);
    }

    /// A status line (`systemctl status` shows it).
    pub fn status(&self, status: &str) {
        self.send(&[NotifyState::Status(status)]);
    }

    /// Alive: `WATCHDOG=1`.
    pub fn watchdog_ping(&self) {
        self.send(&[NotifyState::Watchdog]);
    }
}
