//! Pipeline statistics: counters, rates and capture-to-publish latency percentiles.

use super::publisher::SubscriberStats;
use super::sink::SinkStats;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::Instant;

/// How many recent latencies the percentiles are computed over.
const LATENCY_WINDOW: usize = 4096;

/// Counters the threads update.
#[derive(Debug)]
pub(crate) struct Counters {
    started: Instant,
    pub frames_in: u64,
    pub frames_out: u64,
    pub views_out: u64,
    pub dropped_queue: u64,
    pub dropped_decode: u64,
    pub dropped_remap: u64,
    pub views_failed: u64,
    pub reconfigurations: u64,
    pub attention_out: u64,
    pub attention_failed: u64,
    /// Total time the attention stage took, ns.
    pub attention_ns: u64,
    /// Threads that panicked, one line each.
    pub failures: Vec<String>,
    pub timeouts: u64,
    pub disconnects: u64,
    pub reconnects: u64,
    pub source_dropped: u64,
    pub source_corrupt: u64,
    latencies_ns: VecDeque<u64>,
    /// Per frame, where its latency went (same window).
    parts_ns: VecDeque<[u64; 3]>,
    /// (time, frames_in, frames_out) at the last rate sample.
    last: (Instant, u64, u64),
    rates: (f64, f64),
}

impl Counters {
    pub(crate) fn new() -> Self {
        let now = Instant::now();
        Counters {
            started: now,
            frames_in: 0,
            frames_out: 0,
            views_out: 0,
            dropped_queue: 0,
            dropped_decode: 0,
            dropped_remap: 0,
            views_failed: 0,
            reconfigurations: 0,
            attention_out: 0,
            attention_failed: 0,
            attention_ns: 0,
            failures: Vec::new(),
            timeouts: 0,
            disconnects: 0,
            reconnects: 0,
            source_dropped: 0,
            source_corrupt: 0,
            latencies_ns: VecDeque::with_capacity(LATENCY_WINDOW),
            parts_ns: VecDeque::with_capacity(LATENCY_WINDOW),
            last: (now, 0, 0),
            rates: (0.0, 0.0),
        }
    }

    pub(crate) fn latency(&mut self, ns: u64) {
        if self.latencies_ns.len() == LATENCY_WINDOW {
            self.latencies_ns.pop_front();
        }
        self.latencies_ns.push_back(ns);
    }

    /// Where one frame's latency went: waiting for the processing thread, decoding,
    /// rendering and publishing its views (ns each).
    pub(crate) fn latency_parts(&mut self, parts: LatencyParts) {
        if self.parts_ns.len() == LATENCY_WINDOW {
            self.parts_ns.pop_front();
        }
        self.parts_ns
            .push_back([parts.queue_ns, parts.decode_ns, parts.render_ns]);
    }

    pub(crate) fn snapshot(
        &mut self,
        subscribers: Vec<SubscriberStats>,
        sinks: Vec<SinkStats>,
    ) -> Stats {
        let now = Instant::now();
        let dt = now.duration_since(self.last.0).as_secs_f64();
        // Rates over the last half second or more; steadier than per call.
        if dt >= 0.5 {
            self.rates = (
                (self.frames_in - self.last.1) as f64 / dt,
                (self.frames_out - self.last.2) as f64 / dt,
            );
            self.last = (now, self.frames_in, self.frames_out);
        }
        let mut sorted: Vec<u64> = self.latencies_ns.iter().copied().collect();
        sorted.sort_unstable();
        let pct = |p: f64| percentile_ms(&sorted, p);
        let part = |k: usize| {
            let mut v: Vec<u64> = self.parts_ns.iter().map(|p| p[k]).collect();
            v.sort_unstable();
            percentile_ms(&v, 0.5)
        };
        let latency_parts_ms_p50 = (!self.parts_ns.is_empty()).then(|| LatencyPartsMs {
            queue: part(0).unwrap_or(0.0),
            decode: part(1).unwrap_or(0.0),
            render: part(2).unwrap_or(0.0),
        });
        let uptime_s = now.duration_since(self.started).as_secs_f64();
        // Before the first half-second window closes, the average so far.
        if self.rates == (0.0, 0.0) && uptime_s > 0.0 {
            self.rates = (
                self.frames_in as f64 / uptime_s,
                self.frames_out as f64 / uptime_s,
            );
        }
        Stats {
            uptime_s,
            frames_in: self.frames_in,
            frames_out: self.frames_out,
            views_out: self.views_out,
            fps_in: self.rates.0,
            fps_out: self.rates.1,
            latency_ms_p50: pct(0.5),
            latency_ms_p99: pct(0.99),
            latency_ms_max: sorted.last().map(|&v| v as f64 / 1e6),
            latency_parts_ms_p50,
            dropped_queue: self.dropped_queue,
            dropped_decode: self.dropped_decode,
            dropped_remap: self.dropped_remap,
            views_failed: self.views_failed,
            reconfigurations: self.reconfigurations,
            attention_out: self.attention_out,
            attention_failed: self.attention_failed,
            attention_ms_mean: (self.attention_out > 0)
                .then(|| self.attention_ns as f64 / self.attention_out as f64 / 1e6),
            source_dropped: self.source_dropped,
            source_corrupt: self.source_corrupt,
            timeouts: self.timeouts,
            disconnects: self.disconnects,
            reconnects: self.reconnects,
            subscribers,
            sinks,
            failures: self.failures.clone(),
        }
    }
}

/// The `p`-quantile of sorted nanoseconds, in ms; `None` if there are none.
fn percentile_ms(sorted: &[u64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let i = (last as f64 * p).round() as usize;
    sorted.get(i).map(|&v| v as f64 / 1e6)
}

/// Where one frame's capture-to-publish latency went, ns.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LatencyParts {
    /// From capture to the processing thread taking the frame.
    pub queue_ns: u64,
    /// Decoding (or copying) it into the views' input format.
    pub decode_ns: u64,
    /// From handing out its views to the last one published.
    pub render_ns: u64,
}

/// The medians of where recent frames' latency went, ms: each part's own median (so
/// they need not add up to the latency's median).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyPartsMs {
    /// Capture to the processing thread taking the frame (queueing, a wake-up).
    pub queue: f64,
    /// Decoding or copying the frame into the views' input format.
    pub decode: f64,
    /// Handing out the views to the last one published (render on the workers and the
    /// processing thread, publish).
    pub render: f64,
}

/// What the pipeline has done, readable at any time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stats {
    /// Seconds since start.
    pub uptime_s: f64,
    /// Frames the capture thread received from the source.
    pub frames_in: u64,
    /// Frames processed and published (all their views).
    pub frames_out: u64,
    /// View frames published.
    pub views_out: u64,
    /// Frames per second received, recent.
    pub fps_in: f64,
    /// Frames per second published, recent.
    pub fps_out: f64,
    /// Capture-to-publish latency, median over recent frames, ms.
    pub latency_ms_p50: Option<f64>,
    /// 99th percentile, ms.
    pub latency_ms_p99: Option<f64>,
    /// Largest recent latency, ms.
    pub latency_ms_max: Option<f64>,
    /// Where recent frames' latency went (medians of each part), ms.
    pub latency_parts_ms_p50: Option<LatencyPartsMs>,
    /// Frames dropped because processing fell behind (the oldest waiting frame goes).
    pub dropped_queue: u64,
    /// Frames that could not be decoded (corrupt, short), skipped.
    pub dropped_decode: u64,
    /// Frames not published in full: their views could not be built (a frame size the
    /// views cannot take) or some view could not be rendered.
    pub dropped_remap: u64,
    /// View renders that failed (each also in a `ViewsFailed` status, once per cause).
    pub views_failed: u64,
    /// New view sets swapped in by `reconfigure`.
    pub reconfigurations: u64,
    /// Frames the attention stage published an output for (0 when it is off).
    pub attention_out: u64,
    /// Frames it failed on (each cause also in a `ViewsFailed` status, once).
    pub attention_failed: u64,
    /// Its mean cost per frame on the processing thread, ms.
    pub attention_ms_mean: Option<f64>,
    /// Frames the driver dropped before fovea saw them (sequence gaps).
    pub source_dropped: u64,
    /// Buffers the driver flagged as corrupt.
    pub source_corrupt: u64,
    /// Waits for a frame that timed out.
    pub timeouts: u64,
    /// Times the source was lost.
    pub disconnects: u64,
    /// Times it was reopened.
    pub reconnects: u64,
    /// Per-subscriber drops.
    pub subscribers: Vec<SubscriberStats>,
    /// Per-sink figures: consumed, dropped, failure, final report.
    pub sinks: Vec<SinkStats>,
    /// Pipeline threads that panicked.
    pub failures: Vec<String>,
}

/// A run that did not go as asked: a sink failed or a pipeline thread panicked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the pipeline run failed: {}", .problems.join("; "))]
pub struct RunFailed {
    /// What went wrong, one line each (every cause once).
    pub problems: Vec<String>,
}

impl Stats {
    /// `Err` if a sink failed or a pipeline thread panicked: the run must not count as a
    /// success. Each problem is said once, with what its sink kept.
    pub fn result(&self) -> Result<(), RunFailed> {
        let mut problems = self.failures.clone();
        for s in &self.sinks {
            if let Some(e) = &s.error {
                let kept = s
                    .report
                    .as_ref()
                    .map_or(String::new(), |r| format!(" ({})", r.summary));
                problems.push(format!("sink '{}' failed: {e}{kept}", s.name));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(RunFailed { problems })
        }
    }

    /// One line for a log or a terminal.
    pub fn line(&self) -> String {
        let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        let slow: u64 = self.subscribers.iter().map(|s| s.dropped).sum();
        let mut sinks = String::new();
        for s in &self.sinks {
            let state = if s.error.is_some() { " FAILED" } else { "" };
            sinks.push_str(&format!(
                " | sink {}: {} in, {} dropped{state}",
                s.name, s.consumed, s.dropped
            ));
        }
        if !self.failures.is_empty() {
            sinks.push_str(&format!(" | {} thread(s) panicked", self.failures.len()));
        }
        format!(
            "{:.1}s in {} ({:.1} fps) out {} ({:.1} fps) latency p50 {} ms p99 {} ms | drops: queue {} decode {} \
             remap {} subscribers {} driver {} | timeouts {} disconnects {} reconnects {}{sinks}",
            self.uptime_s,
            self.frames_in,
            self.fps_in,
            self.frames_out,
            self.fps_out,
            ms(self.latency_ms_p50),
            ms(self.latency_ms_p99),
            self.dropped_queue,
            self.dropped_decode,
            self.dropped_remap,
            slow,
            self.source_dropped,
            self.timeouts,
            self.disconnects,
            self.reconnects
        )
    }
}
