//! Keep the host's cores out of deep idle states while fovea runs: a CPU wake-up latency
//! request through Linux's PM QoS (`/dev/cpu_dma_latency`).
//!
//! An idle core sleeps in the deepest idle state whose exit latency the governor thinks it
//! can afford; waking it for a frame or a subscriber's sample then costs that exit (tens
//! to hundreds of µs on a laptop-class CPU in C6; on a virtual machine whose idle vCPU
//! halts, a VM exit and the host's scheduling). A process that holds the device open with
//! a value written asks every core to stay in states that wake within that many µs (0: the
//! polling state, never halting); closing the device (dropping [`CpuLatencyRequest`])
//! withdraws the request. This is what `tuned`'s latency profiles and real-time robotics
//! guides do: lower latency for more power, so it is off unless configured (the daemon's
//! `cpu_latency_us`, `fovea bench net --cpu-latency-us`). The device is root's (mode 0600):
//! the daemon needs root or write access granted by a udev rule, and under the shipped
//! systemd unit also `DeviceAllow=/dev/cpu_dma_latency w` (README, "Daemon").

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The PM QoS device.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// The largest latency a request may ask for, µs (1 s; Linux's "no constraint" is 2000 s).
pub const MAX_US: u32 = 1_000_000;

/// Why a request could not be held.
#[derive(Debug, thiserror::Error)]
pub enum CpuLatencyError {
    /// Out of range.
    #[error("a CPU wake-up latency of {0} µs: expected 0 to {MAX_US}")]
    Range(u32),
    /// The device could not be opened or written.
    #[error(
        "cannot hold a CPU wake-up latency of {us} µs through {} (it needs root, or write \
         access to the device, e.g. by a udev rule, and under systemd \
         DeviceAllow={DEVICE} w)",
        path.display()
    )]
    Device {
        /// The latency asked for.
        us: u32,
        /// The device.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
}

/// A held request: every core of the host wakes within `us` µs until it is dropped.
#[derive(Debug)]
pub struct CpuLatencyRequest {
    _device: File,
    us: u32,
}

impl CpuLatencyRequest {
    /// Ask for a wake-up latency of at most `us` µs (0: cores poll when idle) through
    /// [`DEVICE`], held until the request is dropped.
    pub fn hold(us: u32) -> Result<CpuLatencyRequest, CpuLatencyError> {
        Self::hold_at(Path::new(DEVICE), us)
    }

    /// [`hold`](Self::hold) through another device node (tests).
    pub fn hold_at(path: &Path, us: u32) -> Result<CpuLatencyRequest, CpuLatencyError> {
        if us > MAX_US {
            return Err(CpuLatencyError::Range(us));
        }
        let device = |source| CpuLatencyError::Device {
            us,
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(device)?;
        // The device takes the value as a binary s32 (or as hex text); `us` ≤ MAX_US fits.
        let value = i32::try_from(us).map_err(|_| CpuLatencyError::Range(us))?;
        file.write_all(&value.to_ne_bytes()).map_err(device)?;
        Ok(CpuLatencyRequest { _device: file, us })
    }

    /// The latency this request asks for, µs.
    pub fn us(&self) -> u32 {
        self.us
    }
}

/// The host's CPU wake-up latency target now, µs: the smallest of every process's held
/// requests (Linux's 2000000000 when none is held). Reading the device needs the same
/// access as holding a request.
pub fn current_us() -> std::io::Result<u64> {
    let mut buf = [0u8; 4];
    File::open(DEVICE)?.read_exact(&mut buf)?;
    Ok(u64::try_from(i32::from_ne_bytes(buf)).unwrap_or(0))
}

/// How the host's idle cores sleep, read from sysfs under `root` (`/` on a real host), for
/// a benchmark's report: the cpuidle driver and governor and, under the `haltpoll` driver
/// of a KVM guest, how long an idle vCPU polls before it halts (`guest_halt_poll_ns`; 0,
/// as some hosts set it on the guest's kernel command line, means it halts at once, and
/// every wake-up is then an exit to the host). What cannot be read is said so.
pub fn idle_setup_at(root: &Path) -> String {
    let read = |p: &str| {
        std::fs::read_to_string(root.join(p))
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let cpuidle = "sys/devices/system/cpu/cpuidle";
    let driver = read(&format!("{cpuidle}/current_driver"));
    let governor = read(&format!("{cpuidle}/current_governor"))
        .or_else(|| read(&format!("{cpuidle}/current_governor_ro")));
    let mut text = format!(
        "cpuidle driver {}, governor {}",
        driver.as_deref().unwrap_or("unknown"),
        governor.as_deref().unwrap_or("unknown")
    );
    if driver.as_deref() == Some("haltpoll") {
        match read("sys/module/haltpoll/parameters/guest_halt_poll_ns") {
            Some(ns) if ns == "0" => text += ", guest halt polling off (guest_halt_poll_ns 0)",
            Some(ns) => text += &format!(", guest halt polling up to {ns} ns"),
            None => text += ", guest halt polling unknown",
        }
    }
    text
}

/// [`idle_setup_at`] of this host.
pub fn idle_setup() -> String {
    idle_setup_at(Path::new("/"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_idle_setup_names_driver_governor_and_halt_polling_and_says_what_is_unknown() {
        let dir = std::env::temp_dir().join(format!("fovea-idle-{}", std::process::id()));
        let cpuidle = dir.join("sys/devices/system/cpu/cpuidle");
        let haltpoll = dir.join("sys/module/haltpoll/parameters");
        std::fs::create_dir_all(&cpuidle).unwrap();
        std::fs::create_dir_all(&haltpoll).unwrap();
        assert_eq!(
            idle_setup_at(&dir),
            "cpuidle driver unknown, governor unknown"
        );
        std::fs::write(cpuidle.join("current_driver"), "haltpoll\n").unwrap();
        std::fs::write(cpuidle.join("current_governor_ro"), "haltpoll\n").unwrap();
        assert_eq!(
            idle_setup_at(&dir),
            "cpuidle driver haltpoll, governor haltpoll, guest halt polling unknown"
        );
        std::fs::write(haltpoll.join("guest_halt_poll_ns"), "0\n").unwrap();
        assert!(idle_setup_at(&dir).ends_with("guest halt polling off (guest_halt_poll_ns 0)"));
        std::fs::write(haltpoll.join("guest_halt_poll_ns"), "200000\n").unwrap();
        assert!(idle_setup_at(&dir).ends_with("guest halt polling up to 200000 ns"));
        std::fs::write(cpuidle.join("current_driver"), "intel_idle\n").unwrap();
        std::fs::write(cpuidle.join("current_governor"), "menu\n").unwrap();
        assert_eq!(
            idle_setup_at(&dir),
            "cpuidle driver intel_idle, governor menu"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_out_of_range_latency_is_refused_before_the_device_is_touched() {
        let e = CpuLatencyRequest::hold_at(Path::new("/nonexistent"), MAX_US + 1).unwrap_err();
        assert!(matches!(e, CpuLatencyError::Range(_)), "{e}");
        assert!(e.to_string().contains("1000001"), "{e}");
    }

    #[test]
    fn a_device_that_cannot_be_opened_is_named_with_what_to_do() {
        let e = CpuLatencyRequest::hold_at(Path::new("/nonexistent/cpu_dma_latency"), 20)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/nonexistent/cpu_dma_latency") && e.contains("20 µs"),
            "{e}"
        );
        assert!(e.contains("DeviceAllow=/dev/cpu_dma_latency w"), "{e}");
    }

    #[test]
    fn a_held_request_sets_the_hosts_target_until_it_is_dropped() {
        let request = match CpuLatencyRequest::hold(7) {
            Ok(r) => r,
            Err(CpuLatencyError::Device { source, .. })
                if matches!(
                    source.kind(),
                    std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::NotFound
                ) =>
            {
                eprintln!("skipped: {DEVICE} is not writable here ({source})");
                return;
            }
            Err(e) => panic!("{e}"),
        };
        assert_eq!(request.us(), 7);
        // Another process may hold a stricter request: the target is the smallest.
        assert!(current_us().unwrap() <= 7);
        drop(request);
        // Withdrawn: the target is back to what the others hold (no one else asks for
        // exactly 7 µs), or to no constraint.
        assert_ne!(current_us().unwrap(), 7);
    }
}
