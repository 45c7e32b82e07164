//! Benchmark harnesses that other programs (the `fovea bench` command, CI scripts, a user's
//! own comparison) can run: [`accuracy`] measures every remap kernel × view against the
//! `f64` reference and against OpenCV on the same maps; [`detect`] scores the chessboard
//! detectors on simulated WAF views and OpenCV's sample photographs; [`calibrate`] the
//! calibration fit against issue 11's targets.
//!
//! What this module may touch: it times code on the caller's thread, writes scratch files
//! under the system temporary directory and runs a Python interpreter for the current-OpenCV
//! comparison (only when the caller names one, see [`accuracy::find_python`]). It pulls in
//! no command-line, plotting or terminal crate: printing the report as tables or drawing it
//! is the caller's job. With the `opencv` feature it also times Debian's OpenCV (C++)
//! through the `opencv` crate. Nothing in the driver's own path (pipeline, sources)
//! depends on it.

pub mod accuracy;
#[cfg(feature = "detect")]
pub mod calibrate;
#[cfg(feature = "detect")]
pub mod detect;
#[cfg(feature = "opencv")]
mod opencv;
mod python;

/// The run time of `f`, seconds: the median of repeated runs, taken in three rounds of
/// `min_time / 3` each (two warm-up runs first; at least 5 runs a round, at most 500) and
/// the lowest of the three medians kept, so that a burst of load from other processes on a
/// shared machine spoils one round, not the figure. `benches/opencv_remap.py` times OpenCV
/// the same way. The first error `f` returns ends the timing.
pub fn time_median<E>(min_time: f64, mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    f()?;
    f()?;
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let mut times = Vec::new();
        let start = std::time::Instant::now();
        while times.len() < 5
            || (start.elapsed().as_secs_f64() < min_time / 3.0 && times.len() < 500)
        {
            let t = std::time::Instant::now();
            f()?;
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        best = best.min(times[times.len() / 2]);
    }
    Ok(best)
}
