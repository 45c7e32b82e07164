//! The daemon's sources: [`crate::source::open`], with a replay or scene file that is
//! removed treated like a camera that is unplugged.
//!
//! A recording is read through an open file descriptor, so deleting or renaming it does not
//! end a replay by itself. For replay debugging of the whole service (and its tests), the
//! daemon watches the path: when it no longer names a file, the source reports
//! [`SourceError::Disconnected`], and the pipeline reopens it with backoff until the file is
//! back — the same path a V4L2 camera takes when its cable is pulled.

use crate::frame::{Frame, FramePool, SourceStats, StreamInfo};
use crate::pipeline::SourceFactory;
use crate::source::{self, FrameSource, OpenOptions, SourceError, SourceSpec};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How often the watched path is looked at (a `stat`).
const WATCH_EVERY: Duration = Duration::from_millis(100);

/// A source whose file is watched (see the module docs).
struct Watched {
    inner: Box<dyn FrameSource>,
    path: PathBuf,
    name: String,
    looked_at: Instant,
}

impl FrameSource for Watched {
    fn stream(&self) -> &StreamInfo {
        self.inner.stream()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.inner.stop()
    }
    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        if self.looked_at.elapsed() >= WATCH_EVERY {
            self.looked_at = Instant::now();
            if !self.path.is_file() {
                return Err(SourceError::Disconnected {
                    device: self.name.clone(),
                    reason: format!("{} is gone", self.path.display()),
                });
            }
        }
        self.inner.next_frame(pool, timeout)
    }
    fn stats(&self) -> SourceStats {
        self.inner.stats()
    }
}

/// Opens `spec` with `options` (and again after a disconnect), watching a replay's or a
/// scene's file.
pub fn factory(spec: SourceSpec, options: OpenOptions) -> SourceFactory {
    Box::new(move || {
        let inner = source::open(&spec, &options)?;
        match &spec {
            SourceSpec::Replay(p) | SourceSpec::Sim(p) => Ok(Box::new(Watched {
                inner,
                path: p.clone(),
                name: spec.to_string(),
                looked_at: Instant::now(),
            })
                as Box<dyn FrameSource>),
            _ => Ok(inner),
        }
    })
}
