//! Every [`FrameSource`] is a [`FrameFeed`] for [`crate::record::record_from`]: the impl
//! lives here because `source` already depends on `record` (replays read recordings), so
//! `record` needs nothing from `source`.

use super::{FrameSource, SourceError, SourceStats, StreamInfo};
use crate::frame::FramePool;
use crate::record::{Fed, FrameFeed};
use std::time::Duration;

impl<S: FrameSource + ?Sized> FrameFeed for S {
    fn feed_stream(&self) -> &StreamInfo {
        self.stream()
    }
    fn next_fed(&mut self, pool: &FramePool, timeout: Duration) -> Fed {
        match self.next_frame(pool, timeout) {
            Ok(frame) => Fed::Frame(frame),
            Err(SourceError::Timeout { .. }) => Fed::Timeout,
            Err(SourceError::EndOfStream { .. }) => Fed::End,
            Err(e) => Fed::Failed(crate::error::Chain(&e).to_string()),
        }
    }
    fn feed_stats(&self) -> SourceStats {
        self.stats()
    }
}
