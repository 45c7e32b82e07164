//! Short scheduler slices for the threads that deliver samples, on both ends of the host.
//!
//! Linux's EEVDF scheduler (6.6 on; custom slices from 6.12) lets a thread of the normal
//! policy ask for a shorter slice with `sched_setattr` (`sched_runtime`, 0.1–100 ms; no
//! privilege needed, no more CPU than its fair share): its virtual deadlines come sooner,
//! so when it wakes it preempts a thread that is in the middle of a longer slice instead of
//! waiting for it. On the daemon's two cores a view's delivery — the Zenoh sink's thread,
//! the view's lane, Zenoh's transmit thread, then each subscriber's receive thread — is
//! woken while both cores are still rendering the frame's other views; with the kernel's
//! default slice (0.75 ms scaled by the core count) every hop waits for one of them.
//!
//! - A client on the daemon's host calls [`shorten_zenoh_slices`] once its session is open
//!   ([`SUBSCRIBER_SLICE_US`]).
//! - The daemon does it for its own delivery threads ([`PUBLISHER_SLICE_US`], the
//!   `network` section's `scheduler_slice_us`): its Zenoh runtime threads (when the session
//!   opens and again when a camera's sink starts), the Zenoh sink's thread and each view's
//!   lane ([`NetCamera::set_scheduler_slice`](super::NetCamera::set_scheduler_slice)). The
//!   rendering threads keep the kernel's default: they do the long work.
//!
//! Measured in `fovea bench net` (README, "A client on the daemon's host" and the figures
//! of 24 Dec).

use std::io;

/// The slice a client's Zenoh threads should ask for, µs (the kernel's minimum).
pub const SUBSCRIBER_SLICE_US: u32 = 100;

/// The slice of the daemon's delivery threads by default, µs (the kernel's minimum).
pub const PUBLISHER_SLICE_US: u32 = 100;

/// The prefixes of the names of Zenoh's runtime threads (`net-0`, `rx-0`, `tx-0`,
/// `acc-0`, `app-0`).
const ZENOH_THREADS: [&str; 5] = ["net-", "rx-", "tx-", "acc-", "app-"];

/// How long [`shorten_zenoh_slices`] waits for Zenoh's first thread.
const ZENOH_THREADS_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

/// `struct sched_attr` up to `sched_period` (`SCHED_ATTR_SIZE_VER0`).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy)]
struct SchedAttr {
    size: u32,
    policy: u32,
    flags: u64,
    nice: i32,
    priority: u32,
    runtime: u64,
    deadline: u64,
    period: u64,
}

/// The calling thread's id.
fn gettid() -> i64 {
    // SAFETY: gettid has no preconditions.
    unsafe { libc::syscall(libc::SYS_gettid) }
}

const SCHED_OTHER: u32 = 0;
const SCHED_BATCH: u32 = 3;

fn get(tid: i64) -> io::Result<SchedAttr> {
    let mut a = SchedAttr::default();
    let size = std::mem::size_of::<SchedAttr>() as u32;
    // SAFETY: `a` is a writable sched_attr of `size` bytes, as the system call expects.
    let r = unsafe {
        libc::syscall(
            libc::SYS_sched_getattr,
            tid,
            &mut a as *mut SchedAttr,
            size,
            0u32,
        )
    };
    if r == 0 {
        Ok(a)
    } else {
        Err(io::Error::last_os_error())
    }
}

fn set(tid: i64, a: &SchedAttr) -> io::Result<()> {
    // SAFETY: `a` is a valid sched_attr whose `size` field says how much the kernel reads.
    let r = unsafe { libc::syscall(libc::SYS_sched_setattr, tid, a as *const SchedAttr, 0u32) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The slice thread `tid` of this process runs with, µs (0: the kernel's default, or a
/// kernel without custom slices).
pub fn slice_us(tid: i64) -> io::Result<u64> {
    get(tid).map(|a| a.runtime / 1000)
}

/// Whether the running kernel keeps a custom slice for the normal policy (Linux 6.12 on;
/// an older one accepts the value and ignores it). `false` when the release cannot be read.
pub fn kernel_keeps_custom_slices() -> bool {
    let Ok(release) = std::fs::read_to_string("/proc/sys/kernel/osrelease") else {
        return false;
    };
    let mut v = release
        .trim()
        .split(|c: char| !c.is_ascii_digit())
        .map(|n| n.parse::<u32>().ok());
    match (v.next().flatten(), v.next().flatten()) {
        (Some(major), Some(minor)) => (major, minor) >= (6, 12),
        _ => false,
    }
}

/// The threads of this process whose names start with one of `prefixes`, as (tid, name).
fn threads(prefixes: &[&str]) -> io::Result<Vec<(i64, String)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        let entry = entry?;
        let Ok(tid) = entry.file_name().to_string_lossy().parse::<i64>() else {
            continue;
        };
        // A thread that ended meanwhile has no name to read: skip it.
        let Ok(name) = std::fs::read_to_string(entry.path().join("comm")) else {
            continue;
        };
        let name = name.trim().to_string();
        if prefixes.iter().any(|p| name.starts_with(p)) {
            out.push((tid, name));
        }
    }
    Ok(out)
}

/// What is wrong with a slice of `us` µs: `None` for 0 (the kernel's default) and for
/// 100 to 100000 µs (what the kernel accepts).
pub fn slice_problem(us: u32) -> Option<String> {
    if us != 0 && !(100..=100_000).contains(&us) {
        return Some(format!(
            "a scheduler slice of {us} µs: expected 100 to 100000 (or 0: the default)"
        ));
    }
    None
}

pub(crate) fn check(us: u32) -> io::Result<()> {
    match slice_problem(us) {
        Some(p) => Err(io::Error::new(io::ErrorKind::InvalidInput, p)),
        None => Ok(()),
    }
}

/// Thread `tid` on a slice of `us` µs, keeping its policy and nice value; `false` when it
/// runs under another policy (real-time, idle), which is left alone.
fn shorten(tid: i64, us: u32) -> io::Result<bool> {
    let mut a = get(tid)?;
    if a.policy != SCHED_OTHER && a.policy != SCHED_BATCH {
        return Ok(false);
    }
    a.size = std::mem::size_of::<SchedAttr>() as u32;
    a.runtime = u64::from(us) * 1000;
    a.flags = 0;
    set(tid, &a).map(|()| true)
}

/// Ask for a slice of `us` µs (0.1–100 ms; 0: back to the kernel's default) for every
/// thread of Zenoh's runtimes in this process, keeping each thread's policy and nice
/// value; threads of another policy (real-time, idle) are left alone. Call it once the
/// process's first Zenoh session is open (Zenoh starts its threads then; the threads a
/// runtime thread starts later inherit its slice). Returns the threads changed, as
/// (tid, name).
///
/// Fails when there is no Zenoh thread within a second, when `us` is out of range, or when
/// the kernel refuses (a kernel before 3.14 has no `sched_setattr`; one before 6.12 accepts
/// the value and ignores it).
pub fn shorten_zenoh_slices(us: u32) -> io::Result<Vec<(i64, String)>> {
    check(us)?;
    // Zenoh starts its runtimes' threads as the session comes up, not always before
    // `open` returns: give them a moment (the bench missed them once in about 40 runs).
    let deadline = std::time::Instant::now() + ZENOH_THREADS_WAIT;
    let found = loop {
        let found = threads(&ZENOH_THREADS)?;
        if !found.is_empty() {
            break found;
        }
        if std::time::Instant::now() >= deadline {
            return Err(io::Error::new(
                io::ErrorKind::NotFound,
                format!(
                    "no Zenoh runtime thread in this process within {} ms (open a session \
                     first)",
                    ZENOH_THREADS_WAIT.as_millis()
                ),
            ));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let mut changed = Vec::new();
    for (tid, name) in found {
        match shorten(tid, us) {
            Ok(true) => changed.push((tid, name)),
            Ok(false) => {}
            // Ended since it was listed.
            Err(e) if e.raw_os_error() == Some(libc::ESRCH) => {}
            Err(e) => return Err(io::Error::new(e.kind(), format!("thread {name}: {e}"))),
        }
    }
    Ok(changed)
}

/// Put the calling thread on a slice of `us` µs (0: the kernel's default), keeping its
/// policy and nice value (a thread of another policy is left alone: `Ok(false)`).
pub fn shorten_this_threads_slice(us: u32) -> io::Result<bool> {
    check(us)?;
    shorten(gettid(), us)
}

/// [`shorten_this_threads_slice`] for one of the daemon's delivery threads, `what`: a
/// refusal is logged, once per process, and changes nothing else (the thread keeps the
/// kernel's slice). `us == 0` leaves the thread alone.
pub(crate) fn shorten_delivery_thread(us: u32, what: &str) {
    shorten_or_warn(us, what, |us| shorten_this_threads_slice(us).map(drop));
}

/// [`shorten_zenoh_slices`] for the daemon's Zenoh threads, logged like
/// [`shorten_delivery_thread`]; `us == 0` leaves them alone.
pub(crate) fn shorten_publisher_zenoh_threads(us: u32) {
    shorten_or_warn(us, "Zenoh's threads", |us| {
        shorten_zenoh_slices(us).map(drop)
    });
}

/// Nothing for `us == 0`; else `shorten(us)`, its first refusal in this process logged.
fn shorten_or_warn(us: u32, what: &str, shorten: impl FnOnce(u32) -> io::Result<()>) {
    static WARNED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if us == 0 {
        return;
    }
    if let Err(e) = shorten(us) {
        if !WARNED.swap(true, std::sync::atomic::Ordering::Relaxed) {
            tracing::warn!("{what}: kept the kernel's scheduler slice ({e})");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_out_of_range_slice_is_refused_before_anything_changes() {
        for us in [1, 99, 100_001, u32::MAX] {
            let e = shorten_zenoh_slices(us).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{us}: {e}");
            assert!(e.to_string().contains(&us.to_string()), "{e}");
        }
    }

    #[test]
    fn a_custom_slice_reads_back_on_a_kernel_that_keeps_it_and_new_threads_inherit_it() {
        // On a thread of its own, so the test's thread keeps its scheduling.
        std::thread::spawn(|| {
            assert!(shorten_this_threads_slice(250).unwrap());
            let tid = gettid();
            let keeps = kernel_keeps_custom_slices();
            assert_eq!(slice_us(tid).unwrap(), if keeps { 250 } else { 0 });
            // What the docs count on for the Zenoh threads a runtime thread starts later.
            let child = std::thread::spawn(|| slice_us(gettid()).unwrap())
                .join()
                .unwrap();
            if keeps {
                assert_eq!(child, 250);
            }
            let e = shorten_this_threads_slice(99).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{e}");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn this_threads_scheduling_reads_back() {
        let tid = gettid();
        let a = get(tid).unwrap();
        assert!(a.policy == SCHED_OTHER || a.policy == SCHED_BATCH, "{a:?}");
        assert!(slice_us(tid).is_ok());
    }
}
