//! [`RollingSink`]: the rolling recorder ([`crate::record::rolling`]) as a pipeline sink,
//! sharing its state with the supervisor for status lines.
//!
//! It never fails as a sink (a failed sink is fed no more, and recording must resume when
//! space returns): a write failure stops the recording inside the recorder, is logged
//! once here, and shows in [`RollingSink::state`] until the recording resumes.

use crate::pipeline::{Sink, SinkError, SinkInput, SinkItem, SinkReport, Status};
use crate::record::rolling::{RollingConfig, RollingEvent, RollingRecorder, RollingState};
use crate::source::StreamInfo;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// How often the shared state is refreshed between events.
const SHARE_EVERY: Duration = Duration::from_millis(250);

/// The state a [`RollingSink`] shares.
pub type SharedRollingState = Arc<Mutex<RollingState>>;

/// Rolling recording of a camera's raw frames, as a sink.
pub struct RollingSink {
    camera: String,
    config: RollingConfig,
    recorder: Option<RollingRecorder>,
    shared: SharedRollingState,
    shared_at: Instant,
    /// The attention output's JSON, reused.
    json: Vec<u8>,
}

impl RollingSink {
    /// A sink recording camera `camera`'s frames with `config` (the directory is made
    /// when the pipeline starts).
    pub fn new(config: RollingConfig, camera: &str) -> RollingSink {
        RollingSink {
            camera: camera.to_string(),
            config,
            recorder: None,
            shared: Arc::default(),
            shared_at: Instant::now(),
            json: Vec::with_capacity(4096),
        }
    }

    /// Its state, updated from its thread.
    pub fn state(&self) -> SharedRollingState {
        self.shared.clone()
    }

    fn share(&mut self, force: bool) {
        if !force && self.shared_at.elapsed() < SHARE_EVERY {
            return;
        }
        self.shared_at = Instant::now();
        if let Some(r) = &self.recorder {
            r.state()
                .clone_into(&mut self.shared.lock().unwrap_or_else(PoisonError::into_inner));
        }
    }

    fn report(&mut self, events: Vec<RollingEvent>) {
        if events.is_empty() {
            self.share(false);
            return;
        }
        for e in &events {
            match e {
                RollingEvent::Stopped { reason, disk_full } => {
                    let free = self.config.resume_free_mb.unwrap_or(self.config.segment_mb);
                    if *disk_full {
                        tracing::error!(
                            "camera {}: recording stopped, the disk is full: {reason}; the views \
                             go on, and recording resumes once {free} MiB are free",
                            self.camera
                        );
                    } else {
                        tracing::error!(
                            "camera {}: recording stopped: {reason}; the views go on; retrying \
                             every {} s",
                            self.camera,
                            self.config.retry_s
                        );
                    }
                }
                RollingEvent::Resumed { segment } => tracing::info!(
                    "camera {}: recording resumed into {}",
                    self.camera,
                    segment.display()
                ),
                RollingEvent::Closed { segment, frames } => tracing::info!(
                    "camera {}: segment {} closed ({frames} frames)",
                    self.camera,
                    segment.display()
                ),
            }
        }
        self.share(true);
    }
}

impl Sink for RollingSink {
    fn name(&self) -> &str {
        "rolling-record"
    }

    fn wants(&self) -> SinkInput {
        // The attention stream too, when the camera runs the stage (its messages go into
        // the segment holding their frame).
        SinkInput::raw_frames(32).with_attention()
    }

    fn open(&mut self, stream: &StreamInfo) -> Result<(), SinkError> {
        let mut recorder = RollingRecorder::new(self.config.clone(), &self.camera)?;
        let events = recorder.set_stream(stream);
        self.recorder = Some(recorder);
        self.report(events);
        Ok(())
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        let Some(rec) = self.recorder.as_mut() else {
            return Err(SinkError::Other(format!(
                "camera {}: the rolling recorder was not opened",
                self.camera
            )));
        };
        let events = match item {
            SinkItem::Frame(frame) => rec.write(&frame),
            SinkItem::Status(Status::Streaming(s) | Status::Reconnected(s)) => rec.set_stream(&s),
            SinkItem::Attention(out) => {
                self.json.clear();
                match serde_json::to_writer(&mut self.json, &*out) {
                    Ok(()) => rec.write_attention(
                        &out.view,
                        out.sequence,
                        out.arrival_unix_ns,
                        out.timestamp_ns,
                        &self.json,
                    ),
                    Err(e) => {
                        tracing::debug!(
                            "camera {}: attention output not encoded: {e}",
                            self.camera
                        );
                        Vec::new()
                    }
                }
            }
            _ => Vec::new(),
        };
        self.report(events);
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        let Some(mut rec) = self.recorder.take() else {
            return Ok(SinkReport {
                kept: 0,
                summary: format!("camera {}: nothing recorded", self.camera),
            });
        };
        let events = rec.finish();
        self.recorder = Some(rec);
        self.report(events);
        let state = self
            .shared
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        Ok(SinkReport {
            kept: state.frames_written,
            summary: format!(
                "{} frames{} recorded in {} segments under {} ({} skipped while \
                 stopped, {} segments deleted for the budget)",
                state.frames_written,
                if state.attention_written > 0 {
                    format!(" and {} attention messages", state.attention_written)
                } else {
                    String::new()
                },
                state.segments_closed,
                self.config.dir.display(),
                state.frames_skipped,
                state.segments_deleted
            ),
        })
    }
}
