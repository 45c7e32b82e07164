//! Fan-out of view frames and status events to subscribers and sinks, each on its own
//! bounded channel.
//!
//! A subscriber (or sink) that does not keep up loses its own oldest frames (counted); it
//! never blocks the publisher, capture, or any other subscriber. Dropping a
//! [`Subscription`] unsubscribes.
//!
//! Every lock here is taken with [`lock`], which recovers a poisoned mutex: the data it
//! guards (lists of channels) stays consistent whatever panicked while holding it, and a
//! publisher that skipped its work after a panic elsewhere would leave subscriptions that
//! never receive anything.

use super::attention::{AttentionOutput, ATTENTION_STREAM};
use super::sink::{SinkItem, ViewFilter};
use super::{Event, Status, ViewFrame};
use crate::remap::PixelAllocator;
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, Weak};

/// Lock, recovering a poisoned mutex (see the module docs).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// An event that may be dropped under overload (frames) or must not be (status).
pub(crate) trait Droppable {
    fn is_status(&self) -> bool;
}

impl Droppable for Event {
    fn is_status(&self) -> bool {
        matches!(self, Event::Status(_))
    }
}

impl Droppable for SinkItem {
    fn is_status(&self) -> bool {
        matches!(self, SinkItem::Status(_))
    }
}

/// The sending side of one bounded channel, with the handle to pop its oldest item.
pub(crate) struct Feed<T> {
    tx: Sender<T>,
    oldest: Receiver<T>,
    pub(crate) dropped: Arc<AtomicU64>,
}

impl<T> Clone for Feed<T> {
    fn clone(&self) -> Self {
        Feed {
            tx: self.tx.clone(),
            oldest: self.oldest.clone(),
            dropped: self.dropped.clone(),
        }
    }
}

impl<T: Droppable> Feed<T> {
    /// A channel of `depth` items; the receiving end for the consumer.
    pub(crate) fn new(depth: usize, dropped: Arc<AtomicU64>) -> (Feed<T>, Receiver<T>) {
        let (tx, rx) = bounded(depth.max(1));
        (
            Feed {
                tx,
                oldest: rx.clone(),
                dropped,
            },
            rx,
        )
    }

    /// Newest wins: when the channel is full, drop its oldest *frame* and count it. Status
    /// events are never dropped: one found at the front is put back at the end, so under
    /// overload a status can be delivered after frames published just after it (never
    /// after `Stopped`, which is last).
    pub(crate) fn offer(&self, mut item: T) {
        for _ in 0..8 {
            match self.tx.try_send(item) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    item = back;
                    match self.oldest.try_recv() {
                        Ok(old) if !old.is_status() => {
                            self.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(status) => {
                            // Room was just made by taking it; give it back its place.
                            if let Err(TrySendError::Full(status)) = self.tx.try_send(status) {
                                // The reader cannot have filled the slot; if it somehow
                                // did, keep the status and lose the frame instead.
                                if !item.is_status() {
                                    self.dropped.fetch_add(1, Ordering::Relaxed);
                                }
                                item = status;
                            }
                        }
                        Err(_) => {}
                    }
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
        if !item.is_status() {
            // The reader raced us every time; count the new frame as lost.
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub(crate) fn queued(&self) -> usize {
        self.tx.len()
    }
}

struct Subscriber {
    id: u64,
    /// `None`: every view.
    views: Option<Vec<String>>,
    feed: Feed<Event>,
}

struct SinkSub {
    views: ViewFilter,
    attention: bool,
    feed: Feed<SinkItem>,
    allocator: Option<Arc<dyn PixelAllocator>>,
}

/// The set of subscribers and sinks.
#[derive(Default)]
pub(crate) struct Publisher {
    subs: Mutex<Vec<Subscriber>>,
    sinks: Mutex<Vec<SinkSub>>,
    next_id: AtomicU64,
    /// The stream being delivered, for subscribers that join late.
    stream: Mutex<Option<crate::source::StreamInfo>>,
    /// The names of the views being published (once known).
    views: Mutex<Option<Vec<String>>>,
    /// `Stopped` was sent (set with the subscriber list held, so a subscriber either
    /// was in the list then or is told when it joins, [`subscribe_late`](Publisher::subscribe_late)).
    stopped: AtomicBool,
}

/// Per-subscriber drop counts, as the statistics report them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SubscriberStats {
    /// Subscription id.
    pub id: u64,
    /// Views it receives (`None`: all).
    pub views: Option<Vec<String>>,
    /// View frames it lost by not keeping up (status events are never dropped).
    pub dropped: u64,
    /// Events waiting in its channel now.
    pub queued: usize,
}

/// The names of `wanted` not in `have`.
fn missing(wanted: &Option<Vec<String>>, have: &[String]) -> Vec<String> {
    match wanted {
        None => Vec::new(),
        Some(w) => w.iter().filter(|n| !have.contains(n)).cloned().collect(),
    }
}

impl Publisher {
    pub(crate) fn subscribe(
        self: &Arc<Self>,
        views: Option<Vec<String>>,
        depth: usize,
    ) -> Subscription {
        let (sub, s) = self.subscriber(views, depth);
        lock(&self.subs).push(s);
        sub
    }

    /// A new subscription and its entry for the subscriber list.
    fn subscriber(
        self: &Arc<Self>,
        views: Option<Vec<String>>,
        depth: usize,
    ) -> (Subscription, Subscriber) {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let dropped = Arc::new(AtomicU64::new(0));
        let (feed, rx) = Feed::new(depth, dropped.clone());
        let sub = Subscription {
            id,
            rx,
            dropped,
            publisher: Arc::downgrade(self),
        };
        (sub, Subscriber { id, views, feed })
    }

    /// Feed a sink from now on.
    pub(crate) fn add_sink(
        &self,
        views: ViewFilter,
        attention: bool,
        feed: Feed<SinkItem>,
        allocator: Option<Arc<dyn PixelAllocator>>,
    ) {
        lock(&self.sinks).push(SinkSub {
            views,
            attention,
            feed,
            allocator,
        });
    }

    /// The buffers of view `view`: the allocator of the first sink that takes the view and
    /// offers one ([`Sink::pixel_allocator`](super::Sink::pixel_allocator)).
    pub(crate) fn allocator_for(&self, view: &str) -> Option<Arc<dyn PixelAllocator>> {
        lock(&self.sinks)
            .iter()
            .find(|s| s.allocator.is_some() && s.views.accepts(view))
            .and_then(|s| s.allocator.clone())
    }

    /// Tell every sink `Stopped`, its last item, and stop feeding it (its thread sees the
    /// channel close once the capture thread has let go too). The subscribers hear
    /// `Stopped` from [`status`](Self::status) once the sinks have finished, so that a
    /// failure of a sink while it drains comes before it; nothing reaches a sink after
    /// this, so the other sinks do not hear of such a failure.
    pub(crate) fn stop_sinks(&self) {
        let sinks = std::mem::take(&mut *lock(&self.sinks));
        for s in &sinks {
            s.feed.offer(SinkItem::Status(Status::Stopped));
        }
    }

    /// Whether `Stopped` was sent to the subscribers.
    pub(crate) fn has_stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }

    pub(crate) fn set_stream(&self, stream: crate::source::StreamInfo) {
        *lock(&self.stream) = Some(stream);
    }

    /// The names of the views published from now on. Every subscriber that asked for a view
    /// not among them is told so (`ViewsMissing`) rather than left waiting.
    pub(crate) fn set_views(&self, names: Vec<String>) {
        let subs = lock(&self.subs);
        for s in subs.iter() {
            let gone = missing(&s.views, &names);
            if !gone.is_empty() {
                s.feed
                    .offer(Event::Status(Status::ViewsMissing { views: gone }));
            }
        }
        *lock(&self.views) = Some(names);
    }

    /// A subscription made while the pipeline runs (a late joiner): first the current
    /// stream, then the names it asked for that are not published, and `Stopped` if the
    /// pipeline has already stopped (so nobody waits for a status that was sent before
    /// they came). Joined and greeted with the subscriber list held, so no status sent
    /// meanwhile comes before the greeting or twice.
    pub(crate) fn subscribe_late(
        self: &Arc<Self>,
        views: Option<Vec<String>>,
        depth: usize,
    ) -> Subscription {
        let mut subs = lock(&self.subs);
        let (sub, s) = self.subscriber(views, depth);
        if let Some(stream) = lock(&self.stream).clone() {
            s.feed.offer(Event::Status(Status::Streaming(stream)));
        }
        if let Some(names) = lock(&self.views).as_ref() {
            let gone = missing(&s.views, names);
            if !gone.is_empty() {
                s.feed
                    .offer(Event::Status(Status::ViewsMissing { views: gone }));
            }
        }
        if self.stopped.load(Ordering::Relaxed) {
            s.feed.offer(Event::Status(Status::Stopped));
        }
        subs.push(s);
        sub
    }

    fn unsubscribe(&self, id: u64) {
        lock(&self.subs).retain(|s| s.id != id);
    }

    /// Send to every subscriber and sink of `frame.view`, never blocking.
    pub(crate) fn publish(&self, frame: &Arc<ViewFrame>) {
        for s in lock(&self.subs).iter() {
            if s.views
                .as_ref()
                .is_some_and(|v| !v.iter().any(|n| **n == *frame.view))
            {
                continue;
            }
            s.feed.offer(Event::Frame(frame.clone()));
        }
        for s in lock(&self.sinks).iter() {
            if s.views.accepts(&frame.view) {
                s.feed.offer(SinkItem::View(frame.clone()));
            }
        }
    }

    /// Send an attention output to every subscriber of all streams or of `attention`, and
    /// to every sink that asked for it, never blocking.
    pub(crate) fn publish_attention(&self, out: &Arc<AttentionOutput>) {
        for s in lock(&self.subs).iter() {
            if s.views
                .as_ref()
                .is_some_and(|v| !v.iter().any(|n| n == ATTENTION_STREAM))
            {
                continue;
            }
            s.feed.offer(Event::Attention(out.clone()));
        }
        for s in lock(&self.sinks).iter() {
            if s.attention {
                s.feed.offer(SinkItem::Attention(out.clone()));
            }
        }
    }

    /// Send a status event to every subscriber and sink.
    pub(crate) fn status(&self, status: &Status) {
        let subs = lock(&self.subs);
        if *status == Status::Stopped {
            self.stopped.store(true, Ordering::Relaxed);
        }
        for s in subs.iter() {
            s.feed.offer(Event::Status(status.clone()));
        }
        drop(subs);
        for s in lock(&self.sinks).iter() {
            s.feed.offer(SinkItem::Status(status.clone()));
        }
    }

    pub(crate) fn stats(&self) -> Vec<SubscriberStats> {
        lock(&self.subs)
            .iter()
            .map(|s| SubscriberStats {
                id: s.id,
                views: s.views.clone(),
                dropped: s.feed.dropped.load(Ordering::Relaxed),
                queued: s.feed.queued(),
            })
            .collect()
    }
}

/// A subscriber's end: view frames and status events, newest kept when it falls behind.
/// Dropping it unsubscribes.
pub struct Subscription {
    id: u64,
    rx: Receiver<Event>,
    dropped: Arc<AtomicU64>,
    publisher: Weak<Publisher>,
}

impl Subscription {
    /// This subscription's id (as in the statistics).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// The channel: `recv`, `recv_timeout`, `try_recv`, or use it in `select!`.
    pub fn receiver(&self) -> &Receiver<Event> {
        &self.rx
    }

    /// Wait up to `timeout` for the next event.
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Option<Event> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// View frames this subscriber lost by not keeping up.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for Subscription {
    fn drop(&mut self) {
        if let Some(p) = self.publisher.upgrade() {
            p.unsubscribe(self.id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Status;
    use std::time::Duration;

    #[test]
    fn a_late_joiner_of_a_stopped_pipeline_is_told_it_stopped() {
        let p = Arc::new(Publisher::default());
        p.set_views(vec!["fovea".into()]);
        p.status(&Status::EndOfStream);
        p.status(&Status::Stopped);
        let late = p.subscribe_late(Some(vec!["nope".into()]), 4);
        let mut got = Vec::new();
        while let Some(Event::Status(s)) = late.recv_timeout(Duration::from_millis(100)) {
            got.push(s);
        }
        assert_eq!(
            got,
            [
                Status::ViewsMissing {
                    views: vec!["nope".into()]
                },
                Status::Stopped
            ]
        );
        // One that joined before hears `Stopped` once, from the pipeline.
        let p = Arc::new(Publisher::default());
        let early = p.subscribe_late(None, 4);
        p.status(&Status::Stopped);
        assert!(matches!(
            early.recv_timeout(Duration::from_millis(100)),
            Some(Event::Status(Status::Stopped))
        ));
        assert!(early.recv_timeout(Duration::from_millis(100)).is_none());
    }

    #[test]
    fn a_poisoned_lock_does_not_leave_a_dead_subscription() {
        let p = Arc::new(Publisher::default());
        let early = p.subscribe(None, 4);
        let p2 = p.clone();
        // A thread that panics while holding the subscriber list poisons its mutex.
        let _ = std::thread::spawn(move || {
            let _held = p2.subs.lock();
            panic!("poisoning the subscriber list on purpose");
        })
        .join();
        let late = p.subscribe(None, 4);
        p.status(&Status::EndOfStream);
        for sub in [&early, &late] {
            assert!(
                matches!(
                    sub.recv_timeout(Duration::from_secs(1)),
                    Some(Event::Status(Status::EndOfStream))
                ),
                "subscription {} received nothing",
                sub.id()
            );
        }
    }
}
