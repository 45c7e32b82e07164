//! A client on the daemon's host: its Zenoh threads ask Linux for a short scheduler slice,
//! so a sample's wake-up takes a core at once even while the daemon renders on all of them.
//!
//! Linux's EEVDF scheduler (6.6 on; custom slices from 6.12) lets a thread of the normal
//! policy ask for a shorter slice with `sched_setattr` (`sched_runtime`, 0.1–100 ms; no
//! privilege needed, no more CPU than its fair share): its virtual deadlines come sooner,
//! so when it wakes it preempts a thread that is in the middle of a longer slice instead of
//! waiting for it. On the daemon's two cores a subscriber's receive thread is woken while
//! both are still rendering the frame's other views; with the kernel's default slice
//! (0.75 ms scaled by the core count) it waits for one of them. Measured in `fovea bench
//! net` (README, "A client on the daemon's host").

use std::io;

/// The slice [`shorten_zenoh_slices`] asks for by default, µs (the kernel's minimum).
pub const SUBSCRIBER_SLICE_US: u32 = 100;

/// The prefixes of the names of Zenoh's runtime threads (`net-0`, `rx-0`, `tx-0`,
/// `acc-0`, `app-0`).
const ZENOH_THREADS: [&str; 5] = ["net-", "rx-", "tx-", "acc-", "app-"];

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

/// Ask for a slice of `us` µs (0.1–100 ms; 0: back to the kernel's default) for every
/// thread of Zenoh's runtimes in this process, keeping each thread's policy and nice
/// value; threads of another policy (real-time, idle) are left alone. Call it once the
/// process's first Zenoh session is open (Zenoh starts its threads then). Returns the
/// threads changed, as (tid, name).
///
/// Fails when there is no Zenoh thread yet, when `us` is out of range, or when the kernel
/// refuses (a kernel before 3.14 has no `sched_setattr`; one before 6.12 accepts the value
/// and ignores it).
pub fn shorten_zenoh_slices(us: u32) -> io::Result<Vec<(i64, String)>> {
    if us != 0 && !(100..=100_000).contains(&us) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("a scheduler slice of {us} µs: expected 100 to 100000 (or 0: the default)"),
        ));
    }
    let found = threads(&ZENOH_THREADS)?;
    if found.is_empty() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            "no Zenoh runtime thread in this process yet (open a session first)",
        ));
    }
    let mut changed = Vec::new();
    for (tid, name) in found {
        let shortened = get(tid).and_then(|mut a| {
            if a.policy != SCHED_OTHER && a.policy != SCHED_BATCH {
                return Ok(false);
            }
            a.size = std::mem::size_of::<SchedAttr>() as u32;
            a.runtime = u64::from(us) * 1000;
            a.flags = 0;
            set(tid, &a).map(|()| true)
        });
        match shortened {
            Ok(true) => changed.push((tid, name)),
            Ok(false) => {}
            // Ended since it was listed.
            Err(e) if e.raw_os_error() == Some(libc::ESRCH) => {}
            Err(e) => return Err(io::Error::new(e.kind(), format!("thread {name}: {e}"))),
        }
    }
    Ok(changed)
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
    fn a_custom_slice_reads_back_on_a_kernel_that_keeps_it() {
        // On a thread of its own, so the test's thread keeps its scheduling.
        std::thread::spawn(|| {
            // SAFETY: gettid has no preconditions.
            let tid = unsafe { libc::syscall(libc::SYS_gettid) };
            let mut a = get(tid).unwrap();
            a.size = std::mem::size_of::<SchedAttr>() as u32;
            a.runtime = 250_000;
            set(tid, &a).unwrap();
            let expected = if kernel_keeps_custom_slices() { 250 } else { 0 };
            assert_eq!(slice_us(tid).unwrap(), expected);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn this_threads_scheduling_reads_back() {
        // SAFETY: gettid has no preconditions.
        let tid = unsafe { libc::syscall(libc::SYS_gettid) };
        let a = get(tid).unwrap();
        assert!(a.policy == SCHED_OTHER || a.policy == SCHED_BATCH, "{a:?}");
        assert!(slice_us(tid).is_ok());
    }
}
