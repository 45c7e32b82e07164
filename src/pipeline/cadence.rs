//! Low-latency waiting: be awake when the next frame is due.
//!
//! A camera delivers frames at a steady rate. A thread blocked on a channel takes a wake-up
//! to react to a frame — on an idle machine (a core in a deep idle state, a virtual CPU
//! halted by its host) that is 0.1–0.5 ms per hand-off, and a frame crosses three of them
//! (capture → processing, processing → view worker, worker → processing). [`Cadence`]
//! learns the arrival period and its jitter; shortly before the next frame is due the
//! processing thread and the view workers stop blocking and poll (with `yield`, so the
//! capture thread gets a core the moment it is woken), and block again when the frame has
//! been rendered or the window has passed. The cost is the window, a fraction of a
//! millisecond per frame and thread (measured by `fovea bench pipeline`: CPU with and
//! without). Irregular sources (jitter above a quarter of the period, periods outside
//! 2–250 ms) get no window: they block as before.

use std::time::{Duration, Instant};

/// The shortest and longest frame period a window is predicted for.
const MIN_PERIOD: Duration = Duration::from_millis(2);
const MAX_PERIOD: Duration = Duration::from_millis(250);
/// The window's lead before the predicted arrival: four times the jitter plus this much,
/// clamped to `[MIN_LEAD, MAX_LEAD]`.
const LEAD_BASE: Duration = Duration::from_micros(250);
const MIN_LEAD: Duration = Duration::from_micros(250);
const MAX_LEAD: Duration = Duration::from_millis(2);
/// Weight of a new observation in the running period and jitter.
const ALPHA: f64 = 1.0 / 16.0;

/// The arrival period and jitter of a frame source, learnt from arrival instants.
#[derive(Debug, Clone, Default)]
pub(crate) struct Cadence {
    last: Option<Instant>,
    /// Running mean of the interval and of its absolute deviation, seconds.
    period: f64,
    jitter: f64,
    /// Intervals observed since the last reset.
    seen: u32,
}

impl Cadence {
    /// A frame arrived at `at`.
    pub(crate) fn observe(&mut self, at: Instant) {
        if let Some(last) = self.last {
            let dt = at.saturating_duration_since(last).as_secs_f64();
            if self.seen == 0 {
                self.period = dt;
                self.jitter = 0.0;
            } else {
                let dev = (dt - self.period).abs();
                // An interval far from the period (a dropped frame, a pause) restarts the
                // learning rather than skewing it.
                if dev > 0.5 * self.period && self.seen > 4 {
                    self.seen = 0;
                    self.period = dt;
                    self.jitter = 0.0;
                    self.last = Some(at);
                    return;
                }
                self.period += ALPHA * (dt - self.period);
                self.jitter += ALPHA * (dev - self.jitter);
            }
            self.seen = self.seen.saturating_add(1);
        }
        self.last = Some(at);
    }

    /// The window `[start, end)` in which the next frame is expected, when the source is
    /// regular enough to predict.
    pub(crate) fn window(&self) -> Option<(Instant, Instant)> {
        let last = self.last?;
        if self.seen < 4 {
            return None;
        }
        let period = Duration::try_from_secs_f64(self.period).ok()?;
        if !(MIN_PERIOD..=MAX_PERIOD).contains(&period) || self.jitter > 0.25 * self.period {
            return None;
        }
        let lead = Duration::try_from_secs_f64(4.0 * self.jitter)
            .ok()?
            .saturating_add(LEAD_BASE)
            .clamp(MIN_LEAD, MAX_LEAD);
        let due = last.checked_add(period)?;
        Some((due.checked_sub(lead).unwrap_or(due), due.checked_add(lead)?))
    }
}

/// Poll `try_recv` until it yields or `until` passes (then `None`), yielding the core
/// between polls.
pub(crate) fn poll_until<T>(until: Instant, mut try_recv: impl FnMut() -> Option<T>) -> Option<T> {
    loop {
        if let Some(v) = try_recv() {
            return Some(v);
        }
        if Instant::now() >= until {
            return None;
        }
        for _ in 0..32 {
            std::hint::spin_loop();
        }
        std::thread::yield_now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(c: &mut Cadence, start: Instant, period_us: u64, jitter_us: &[i64]) -> Instant {
        let mut t = start;
        for (i, j) in jitter_us.iter().enumerate() {
            let base = start + Duration::from_micros(period_us * i as u64);
            t = if *j >= 0 {
                base + Duration::from_micros(*j as u64)
            } else {
                base - Duration::from_micros(j.unsigned_abs())
            };
            c.observe(t);
        }
        t
    }

    #[test]
    fn a_steady_source_gets_a_window_around_its_next_frame() {
        let mut c = Cadence::default();
        let start = Instant::now() + Duration::from_secs(1);
        let last = feed(&mut c, start, 33_333, &[0; 20]);
        let (a, b) = c.window().expect("a steady 30 fps source is predictable");
        let due = last + Duration::from_micros(33_333);
        assert!(a < due && due < b, "{a:?} {due:?} {b:?}");
        assert!(due - a >= MIN_LEAD && due - a <= MAX_LEAD);
        assert!(b - due >= MIN_LEAD && b - due <= MAX_LEAD);
    }

    #[test]
    fn jitter_widens_the_window_and_irregular_sources_get_none() {
        let start = Instant::now() + Duration::from_secs(1);
        let mut steady = Cadence::default();
        feed(&mut steady, start, 33_333, &[0; 30]);
        let mut jittery = Cadence::default();
        let j: Vec<i64> = (0..30)
            .map(|i| if i % 2 == 0 { 150 } else { -150 })
            .collect();
        feed(&mut jittery, start, 33_333, &j);
        let width = |c: &Cadence| c.window().map(|(a, b)| b - a).expect("window");
        assert!(width(&jittery) > width(&steady));
        let mut irregular = Cadence::default();
        let j: Vec<i64> = (0..30)
            .map(|i| if i % 2 == 0 { 12_000 } else { -12_000 })
            .collect();
        feed(&mut irregular, start, 33_333, &j);
        assert!(irregular.window().is_none(), "{irregular:?}");
        // Too few frames, or too slow a source.
        let mut young = Cadence::default();
        feed(&mut young, start, 33_333, &[0; 3]);
        assert!(young.window().is_none());
        let mut slow = Cadence::default();
        feed(&mut slow, start, 500_000, &[0; 10]);
        assert!(slow.window().is_none());
    }

    #[test]
    fn a_pause_restarts_the_learning() {
        let mut c = Cadence::default();
        let start = Instant::now() + Duration::from_secs(1);
        let last = feed(&mut c, start, 33_333, &[0; 10]);
        assert!(c.window().is_some());
        c.observe(last + Duration::from_millis(400));
        assert!(c.window().is_none(), "a pause is not a period");
    }

    #[test]
    fn polling_returns_what_arrives_and_gives_up_at_the_deadline() {
        let mut n = 0;
        let got = poll_until(Instant::now() + Duration::from_secs(5), || {
            n += 1;
            (n == 3).then_some(7)
        });
        assert_eq!(got, Some(7));
        let none: Option<u8> = poll_until(Instant::now() + Duration::from_millis(2), || None);
        assert_eq!(none, None);
    }
}
