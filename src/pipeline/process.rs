//! The processing thread and its persistent view workers: decode each frame once, render
//! every view of the current [`ViewSet`] into a recycled [`ViewFrame`], publish.
//!
//! Per frame nothing is spawned and, once warm, nothing is allocated: the workers live as
//! long as the pipeline (scoped to the processing thread), jobs and results travel over
//! bounded channels as `Arc`s, the decoded frame is one buffer reused in place, and every
//! view's output comes from its [`ArcRing`] (a slot is reused once every subscriber has
//! dropped it). The processing thread works on the jobs too, so with `n` cores `n` views
//! are rendered at once; jobs go out costliest first. A view that takes much more than its
//! share of the work (the default set's `whole`: 60 %) is a job per band of rows
//! ([`super::viewset::Band`]), so that it is shared too rather than being the frame's
//! latency on its own; bands render into buffers of their own, which the processing thread
//! copies into the view's slot once all are in.
//!
//! Between two frames the thread takes a reconfiguration ([`Reload`]) if one is waiting:
//! the new view set was built by the caller, so the swap costs no frame.

use super::attention::AttentionOutput;
use super::cadence::{poll_until, Cadence};
use super::publisher::{lock, Publisher};
use super::ring::ArcRing;
use super::sink::chain;
use super::stats::{Counters, LatencyParts};
use super::viewset::{BuiltView, ViewSet, ViewsChange};
use super::{Captured, Status, ViewFrame};
use crate::attention::Attention;
use crate::frame::decode::{as_packed, Decoder};
use crate::frame::{Frame, FrameFormat};
use crate::remap::{Image, ImageRef, PixelKind, RemapError};
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Output slots kept per view: enough for subscribers that keep up and a few that lag; a
/// subscriber holding more makes the ring allocate (and free) the extra ones.
const RING_SLOTS: usize = 32;

/// A new view set for the processing thread, and where to say it is in place.
pub(crate) struct Reload {
    pub(crate) set: ViewSet,
    pub(crate) done: Sender<ViewsChange>,
}

/// The input size the processing thread is rendering for, shared with reconfiguration
/// (which builds the new set for it).
pub(crate) type CurrentFormat = Arc<Mutex<FrameFormat>>;

/// What a view worker is handed: a view to render, or "a frame is due: poll until then".
enum Work {
    Render(Job),
    Awake(Instant),
}

struct Job {
    set: Arc<ViewSet>,
    index: usize,
    src: Input,
    target: Target,
}

/// Where a job renders: a view's published slot, or one band of a view rendered in bands
/// ([`super::viewset::Band`]) into a buffer of its own, which the processing thread copies
/// into the slot it holds (a worker cannot borrow part of it: the copy is 1/n of the view,
/// ~10 µs for a band of the 512 × 512 `whole`).
enum Target {
    View(Arc<ViewFrame>),
    Band { band: usize, buf: Image },
}

/// What the views of a frame are rendered from: the decoded buffer, or the captured
/// frame itself when its pixels already are the views' input (GREY as Gray8, RGB24 as
/// Rgb8, packed rows: no copy per frame).
#[derive(Clone)]
enum Input {
    Decoded(Arc<Vec<u8>>),
    Frame(Arc<Frame>, PixelKind),
}

impl Input {
    fn bytes(&self) -> &[u8] {
        match self {
            Input::Decoded(v) => v,
            Input::Frame(f, kind) => as_packed(&f.format, f.bytes(), *kind).unwrap_or(&[]),
        }
    }
}

enum JobError {
    Remap(RemapError),
    Panicked(String),
    /// The slot was shared (cannot happen: the ring hands out unshared slots).
    Shared,
}

struct Done {
    index: usize,
    target: Target,
    result: Result<(), JobError>,
}

pub(crate) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".to_string()
    }
}

/// A view worker: render what it is handed; after a wake-up, poll until the frame's first
/// job arrives or the window passes, then block again.
fn worker(jobs: &Receiver<Work>, done: &Sender<Done>) {
    let mut awake_until: Option<Instant> = None;
    loop {
        let polled = awake_until
            .take()
            .and_then(|until| poll_until(until, || jobs.try_recv().ok()));
        let work = match polled {
            Some(w) => w,
            None => match jobs.recv() {
                Ok(w) => w,
                Err(_) => return,
            },
        };
        match work {
            Work::Render(job) => {
                if done.send(run_job(job)).is_err() {
                    return;
                }
            }
            Work::Awake(until) => awake_until = Some(until),
        }
    }
}

fn run_job(job: Job) -> Done {
    let Job {
        set,
        index,
        src,
        mut target,
    } = job;
    let view = set.views().get(index);
    let (plan, out) = match &mut target {
        Target::View(slot) => (
            view.map(|v| v.plan()),
            Arc::get_mut(slot).map(|vf| &mut vf.image),
        ),
        Target::Band { band, buf } => (
            view.and_then(|v| v.bands().get(*band)).map(|b| &b.plan),
            Some(buf),
        ),
    };
    let result = match (plan, out) {
        (Some(plan), Some(out)) => {
            let layout = set.layout();
            match ImageRef::packed(src.bytes(), layout.width, layout.height, layout.kind) {
                Err(e) => Err(JobError::Remap(e)),
                Ok(img) => {
                    match catch_unwind(AssertUnwindSafe(|| plan.run(&img, &mut out.as_mut()))) {
                        Ok(r) => r.map_err(JobError::Remap),
                        Err(p) => Err(JobError::Panicked(panic_message(&*p))),
                    }
                }
            }
        }
        _ => Err(JobError::Shared),
    };
    // Let go of the input before reporting, so the processing thread may reuse it.
    drop(src);
    drop(set);
    Done {
        index,
        target,
        result,
    }
}

pub(crate) struct ProcessCtx {
    pub(crate) set: Arc<ViewSet>,
    pub(crate) workers: usize,
    /// Poll instead of blocking around the predicted arrival of each frame
    /// ([`super::cadence`]).
    pub(crate) low_latency: bool,
    pub(crate) publisher: Arc<Publisher>,
    pub(crate) counters: Arc<Mutex<Counters>>,
    pub(crate) control: Receiver<Reload>,
    pub(crate) format: CurrentFormat,
}

struct State {
    set: Arc<ViewSet>,
    rings: Vec<ArcRing<ViewFrame>>,
    /// An input size no view set could be built for (its frames are skipped).
    failed_size: Option<(u32, u32)>,
    decoder: Decoder,
    decoded: Arc<Vec<u8>>,
    /// The last view failure reported (the next different one is reported too).
    last_failure: Option<String>,
    /// The attention stage, when the set has one.
    attention: Option<AttentionState>,
    /// Per view: the frame being rendered in bands.
    banded: Vec<Banded>,
}

/// A view rendered in bands, this frame: its slot (held until every band is in), the bands
/// still out, the first failure, and each band's buffer (allocated on the first frame,
/// then reused).
#[derive(Default)]
struct Banded {
    /// Whether this frame's first band has been handed out (the slot taken or failed).
    taken: bool,
    slot: Option<Arc<ViewFrame>>,
    left: usize,
    failure: Option<JobError>,
    bufs: Vec<Option<Image>>,
}

fn banded_for(set: &ViewSet) -> Vec<Banded> {
    set.views()
        .iter()
        .map(|v| Banded {
            bufs: v.bands().iter().map(|_| None).collect(),
            ..Banded::default()
        })
        .collect()
}

/// The running attention stage: a copy of the set's plan, its input of this frame, its
/// recycled outputs.
struct AttentionState {
    index: usize,
    name: Arc<str>,
    max_events: usize,
    grid: Arc<crate::attention::PolarGrid>,
    stage: Attention,
    ring: ArcRing<AttentionOutput>,
    /// The view frame it runs on, kept from publication until the stage has read it.
    input: Option<Arc<ViewFrame>>,
}

fn attention_for(set: &ViewSet) -> Option<AttentionState> {
    set.attention().map(|plan| AttentionState {
        index: plan.index,
        name: plan.name.clone(),
        max_events: plan.spec.config.max_events,
        grid: Arc::new(plan.stage.grid().clone()),
        stage: plan.stage.clone(),
        ring: ArcRing::new(RING_SLOTS),
        input: None,
    })
}

fn rings_for(set: &ViewSet) -> Vec<ArcRing<ViewFrame>> {
    set.views()
        .iter()
        .map(|_| ArcRing::new(RING_SLOTS))
        .collect()
}

impl ProcessCtx {
    fn count(&self, f: impl FnOnce(&mut Counters)) {
        f(&mut lock(&self.counters));
    }

    pub(crate) fn run(self, rx: Receiver<Captured>) {
        let mut state = State {
            rings: rings_for(&self.set),
            banded: banded_for(&self.set),
            attention: attention_for(&self.set),
            set: self.set.clone(),
            failed_size: None,
            decoder: Decoder::new(),
            decoded: Arc::new(Vec::new()),
            last_failure: None,
        };
        // Room for every view of a frame and the wake-ups sent before it.
        let cap = super::viewset::MAX_JOBS + 8;
        let (jobs_tx, jobs_rx) = bounded::<Work>(cap);
        let (done_tx, done_rx) = bounded::<Done>(cap);
        std::thread::scope(|scope| {
            for i in 0..self.workers {
                let jobs = jobs_rx.clone();
                let done = done_tx.clone();
                let spawned = std::thread::Builder::new()
                    .name(format!("fovea-view-{i}"))
                    .spawn_scoped(scope, move || worker(&jobs, &done));
                if let Err(e) = spawned {
                    // Fewer workers: the processing thread renders what they would have.
                    tracing::warn!("pipeline: cannot start a view worker: {e}");
                }
            }
            drop(done_tx);
            let mut cadence = Cadence::default();
            let mut awake = false;
            loop {
                if let Ok(reload) = self.control.try_recv() {
                    self.install(&mut state, reload);
                }
                match self.next_frame(&rx, &cadence, &mut awake, &jobs_tx) {
                    Ok(captured) => {
                        cadence.observe(captured.at);
                        awake = false;
                        self.frame(&mut state, captured, &jobs_tx, &jobs_rx, &done_rx);
                    }
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            }
            // Workers end when the job channel closes; the scope joins them.
            drop(jobs_tx);
        });
        // A reload that came too late: its caller hears `Stopped`, not a timeout.
        while let Ok(late) = self.control.try_recv() {
            drop(late);
        }
        // `Stopped` is the thread's caller's to send, once the sinks have finished too.
    }

    /// Swap in a new view set between two frames.
    /// The next captured frame: blocking (at most 10 ms, so reloads are taken), or — in
    /// low-latency mode, inside the window where the next frame is due — polling, with the
    /// view workers woken to poll too.
    fn next_frame(
        &self,
        rx: &Receiver<Captured>,
        cadence: &Cadence,
        awake: &mut bool,
        jobs_tx: &Sender<Work>,
    ) -> Result<Captured, RecvTimeoutError> {
        let tick = Duration::from_millis(10);
        let Some((start, end)) = cadence.window().filter(|_| self.low_latency) else {
            return rx.recv_timeout(tick);
        };
        let now = Instant::now();
        if now < start {
            return rx.recv_timeout((start - now).min(tick));
        }
        if now >= end {
            return rx.recv_timeout(tick);
        }
        if !*awake {
            *awake = true;
            for _ in 0..self.workers {
                // Full only if the workers are stuck; then they are not waiting anyway.
                let _ = jobs_tx.try_send(Work::Awake(end));
            }
        }
        match poll_until(end, || match rx.try_recv() {
            Ok(c) => Some(Ok(c)),
            Err(TryRecvError::Disconnected) => Some(Err(RecvTimeoutError::Disconnected)),
            Err(TryRecvError::Empty) => None,
        }) {
            Some(r) => r,
            None => Err(RecvTimeoutError::Timeout),
        }
    }

    fn install(&self, state: &mut State, reload: Reload) {
        let Reload { set, done } = reload;
        let change = ViewsChange::between(&state.set, &set);
        state.rings = rings_for(&set);
        state.banded = banded_for(&set);
        state.attention = attention_for(&set);
        state.set = Arc::new(set);
        state.failed_size = None;
        state.last_failure = None;
        self.count(|c| c.reconfigurations += 1);
        self.publisher.status(&Status::ViewsChanged(change.clone()));
        self.publisher.set_views(state.set.published());
        let _ = done.send(change);
    }

    /// Make sure the view set is for `format`'s size; false if frames of it are skipped.
    fn fit(&self, state: &mut State, format: &FrameFormat) -> bool {
        let size = (format.width, format.height);
        if state.set.input_size() == size {
            return true;
        }
        if state.failed_size == Some(size) {
            return false;
        }
        match state.set.for_size(size.0, size.1) {
            Ok(set) => {
                state.rings = rings_for(&set);
                state.banded = banded_for(&set);
                state.attention = attention_for(&set);
                state.set = Arc::new(set);
                state.failed_size = None;
                *lock(&self.format) = *format;
                true
            }
            Err(e) => {
                state.failed_size = Some(size);
                self.publisher
                    .status(&Status::ViewsFailed { reason: chain(&e) });
                false
            }
        }
    }

    fn frame(
        &self,
        state: &mut State,
        captured: Captured,
        jobs_tx: &Sender<Work>,
        jobs_rx: &Receiver<Work>,
        done_rx: &Receiver<Done>,
    ) {
        let Captured { frame, at } = captured;
        let taken = at.elapsed();
        if !self.fit(state, &frame.format) {
            self.count(|c| c.dropped_remap += 1);
            return;
        }
        let layout = state.set.layout();
        let output = layout.kind;
        let input = if as_packed(&frame.format, frame.bytes(), output).is_some() {
            Input::Frame(frame.clone(), output)
        } else {
            let need = output.len(frame.format.width, frame.format.height);
            if Arc::get_mut(&mut state.decoded).is_none() {
                // A job still holds it (only if a worker died mid-job): start a new buffer.
                state.decoded = Arc::new(Vec::new());
            }
            let Some(decoded) = Arc::get_mut(&mut state.decoded) else {
                return;
            };
            if decoded.len() != need {
                decoded.resize(need, 0);
            }
            if let Err(e) = state
                .decoder
                .decode_into(&frame.format, frame.bytes(), output, decoded)
            {
                tracing::debug!("frame {}: {e}", frame.sequence);
                self.count(|c| c.dropped_decode += 1);
                return;
            }
            Input::Decoded(state.decoded.clone())
        };
        let decoded_at = at.elapsed();
        // Hand out every view, costliest first.
        let mut pending = 0usize;
        let mut ok = 0usize;
        // In low-latency mode the first (costliest) job stays on this thread, which has
        // just handled the frame; the polling workers take the others at once.
        let mut local: Option<Job> = None;
        let set = state.set.clone();
        // Bands of the last frame still out (only if a worker died mid-job) are given up.
        for (i, b) in state.banded.iter_mut().enumerate() {
            if let (Some(slot), Some(ring)) = (b.slot.take(), state.rings.get_mut(i)) {
                ring.put(slot);
            }
            b.taken = false;
            b.left = 0;
            b.failure = None;
        }
        // The attention stage's view first (its stage then runs while the rest render),
        // the others costliest first; a view in bands is a job per band.
        for &piece in set.pieces() {
            let i = piece.view;
            let Some(view) = set.views().get(i) else {
                continue;
            };
            if let Some(band) = piece.band {
                let Some(target) = self.band_target(state, i, band, &frame) else {
                    continue;
                };
                let job = Job {
                    set: set.clone(),
                    index: i,
                    src: input.clone(),
                    target,
                };
                if let Some(done) = self.hand_out(job, &mut local, &mut pending, jobs_tx) {
                    if self.finish_view(state, done, at) {
                        ok += 1;
                    }
                }
                continue;
            }
            let Some(slot) = self.view_slot(state, i, view, &frame) else {
                continue;
            };
            let job = Job {
                set: set.clone(),
                index: i,
                src: input.clone(),
                target: Target::View(slot),
            };
            if let Some(done) = self.hand_out(job, &mut local, &mut pending, jobs_tx) {
                if self.finish_view(state, done, at) {
                    ok += 1;
                }
            }
        }
        // Publish what is done, render what the workers have not taken yet, then collect
        // theirs; the attention stage as soon as its view is published (while the workers
        // render the rest).
        let mut attended = None;
        if let Some(job) = local.take() {
            let done = run_job(job);
            if self.finish_view(state, done, at) {
                ok += 1;
            }
            attended = self.attend(state, &frame);
        }
        while pending > 0 {
            let done = match done_rx.try_recv() {
                Ok(done) => done,
                Err(_) => match jobs_rx.try_recv() {
                    Ok(Work::Render(job)) => run_job(job),
                    Ok(Work::Awake(_)) => continue,
                    Err(_) => match self.wait_done(done_rx) {
                        Some(done) => done,
                        None => break,
                    },
                },
            };
            pending -= 1;
            if self.finish_view(state, done, at) {
                ok += 1;
            }
            if attended.is_none() {
                attended = self.attend(state, &frame);
            }
        }
        let latency = at.elapsed().as_nanos() as u64;
        if attended.is_none() {
            attended = self.attend(state, &frame);
        }
        let total = state.set.views().len();
        self.count(|c| {
            match attended {
                Some(Ok(ns)) => {
                    c.attention_out += 1;
                    c.attention_ns += ns;
                }
                Some(Err(())) => c.attention_failed += 1,
                None => {}
            }
            if ok == total {
                c.frames_out += 1;
            } else {
                c.dropped_remap += 1;
            }
            c.views_out += ok as u64;
            c.views_failed += (total - ok) as u64;
            c.latency(latency);
            c.latency_parts(LatencyParts {
                queue_ns: taken.as_nanos() as u64,
                decode_ns: decoded_at.saturating_sub(taken).as_nanos() as u64,
                render_ns: latency.saturating_sub(decoded_at.as_nanos() as u64),
            });
        });
    }

    /// View `i`'s output for this frame from its ring (allocated while the ring grows),
    /// stamped with the frame's sequence and times; `None` if it cannot be allocated (the
    /// view is reported failed).
    fn view_slot(
        &self,
        state: &mut State,
        i: usize,
        view: &BuiltView,
        frame: &Frame,
    ) -> Option<Arc<ViewFrame>> {
        let kind = state.set.layout().kind;
        let (w, h) = view.size();
        let publisher = &self.publisher;
        // A slot is reused once nobody holds it: no `Arc` in this process, and for a buffer
        // lent by a sink, no other process either (a subscriber still reading a sample).
        let free = |vf: &mut ViewFrame| vf.image.data.writable_in_place();
        let slot = state.rings.get_mut(i)?.take_where(free, || {
            let lent = publisher.allocator_for(view.name()).and_then(|a| {
                a.alloc(
                    view.name(),
                    w.saturating_mul(h).saturating_mul(kind.channels()),
                )
            });
            let image = match lent {
                Some(buf) => Image::from_lent(buf, w, h, kind),
                None => Image::new(w, h, kind),
            };
            image.map(|image| ViewFrame {
                sequence: 0,
                timestamp_ns: 0,
                arrival_unix_ns: 0,
                latency_ns: 0,
                published_unix_ns: 0,
                view: view.name_arc().clone(),
                spec: view.spec().clone(),
                image,
            })
        });
        let mut slot = match slot {
            Ok(s) => s,
            Err(e) => {
                self.view_failed(state, view.name(), &chain(&e));
                return None;
            }
        };
        if let Some(vf) = Arc::get_mut(&mut slot) {
            stamp(vf, frame);
        }
        Some(slot)
    }

    /// Hand a job out: kept for this thread (the first, in low-latency mode), sent to the
    /// workers, or — if their channel is full, which cannot happen (it holds every job of a
    /// frame and the wake-ups, and is empty between frames) — rendered here, its result
    /// returned.
    fn hand_out(
        &self,
        job: Job,
        local: &mut Option<Job>,
        pending: &mut usize,
        jobs_tx: &Sender<Work>,
    ) -> Option<Done> {
        if self.low_latency && self.workers > 0 && local.is_none() {
            *local = Some(job);
            return None;
        }
        match jobs_tx.try_send(Work::Render(job)) {
            Ok(()) => {
                *pending += 1;
                None
            }
            Err(e) => match e.into_inner() {
                Work::Render(job) => Some(run_job(job)),
                Work::Awake(_) => None,
            },
        }
    }

    /// Where band `band` of view `i` renders this frame. The view's first band of the
    /// frame takes its slot (stamped, held until every band is in) and makes sure every
    /// band has its buffer (allocated on the first frame, then reused); `None` if the view
    /// failed this frame (reported) or the band is not in the set.
    fn band_target(
        &self,
        state: &mut State,
        i: usize,
        band: usize,
        frame: &Frame,
    ) -> Option<Target> {
        let set = state.set.clone();
        let view = set.views().get(i)?;
        let kind = set.layout().kind;
        let b = state.banded.get_mut(i)?;
        if !b.taken {
            b.taken = true;
            let w = view.size().0;
            let slot = self.view_slot(state, i, view, frame)?;
            let b = state.banded.get_mut(i)?;
            for (buf, part) in b.bufs.iter_mut().zip(view.bands()) {
                if buf.is_none() {
                    match Image::new(w, part.rows, kind) {
                        Ok(img) => *buf = Some(img),
                        Err(e) => {
                            if let Some(ring) = state.rings.get_mut(i) {
                                ring.put(slot);
                            }
                            self.view_failed(state, view.name(), &chain(&e));
                            return None;
                        }
                    }
                }
            }
            b.slot = Some(slot);
            b.left = view.bands().len();
        }
        let b = state.banded.get_mut(i)?;
        b.slot.as_ref()?;
        let buf = b.bufs.get_mut(band)?.take()?;
        Some(Target::Band { band, buf })
    }

    /// A band of view `index` is in: copied into the view's slot (or its failure kept),
    /// its buffer back in place. The view's slot and result once it was the last band.
    fn band_done(
        &self,
        state: &mut State,
        index: usize,
        band: usize,
        buf: Image,
        result: Result<(), JobError>,
    ) -> Option<(Arc<ViewFrame>, Result<(), JobError>)> {
        let set = state.set.clone();
        let b = state.banded.get_mut(index)?;
        let part = set.views().get(index).and_then(|v| v.bands().get(band));
        match (result, part, b.slot.as_mut().and_then(Arc::get_mut)) {
            (Ok(()), Some(part), Some(vf)) => {
                let src = buf.as_ref().data();
                let start = part.first * src.len() / part.rows.max(1);
                let mut dst = vf.image.as_mut();
                match dst.data().get_mut(start..start + src.len()) {
                    Some(d) => d.copy_from_slice(src),
                    None => {
                        b.failure.get_or_insert(JobError::Shared);
                    }
                }
            }
            (Ok(()), _, _) => {
                b.failure.get_or_insert(JobError::Shared);
            }
            (Err(e), _, _) => {
                b.failure.get_or_insert(e);
            }
        }
        if let Some(place) = b.bufs.get_mut(band) {
            *place = Some(buf);
        }
        b.left = b.left.saturating_sub(1);
        if b.left > 0 {
            return None;
        }
        let slot = b.slot.take()?;
        Some((slot, b.failure.take().map_or(Ok(()), Err)))
    }

    /// A worker's result: it is rendering, so in low-latency mode poll for it (a few ms at
    /// most) rather than block; `None` when every worker is gone.
    fn wait_done(&self, done_rx: &Receiver<Done>) -> Option<Done> {
        if self.low_latency {
            let until = Instant::now() + Duration::from_millis(5);
            let polled = poll_until(until, || match done_rx.try_recv() {
                Ok(d) => Some(Some(d)),
                Err(TryRecvError::Disconnected) => Some(None),
                Err(TryRecvError::Empty) => None,
            });
            if let Some(got) = polled {
                return got;
            }
        }
        done_rx.recv().ok()
    }

    /// Publish one rendered view (or report why it failed); the slot goes back to its ring.
    fn finish_view(&self, state: &mut State, done: Done, at: std::time::Instant) -> bool {
        let Done {
            index,
            target,
            result,
        } = done;
        let (mut slot, result) = match target {
            Target::View(slot) => (slot, result),
            Target::Band { band, buf } => match self.band_done(state, index, band, buf, result) {
                Some(whole) => whole,
                None => return false,
            },
        };
        let ok = match result {
            Ok(()) => {
                if let Some(vf) = Arc::get_mut(&mut slot) {
                    vf.latency_ns = at.elapsed().as_nanos() as u64;
                    vf.published_unix_ns = crate::frame::unix_now_ns();
                }
                self.publisher.publish(&slot);
                if let Some(a) = state.attention.as_mut().filter(|a| a.index == index) {
                    a.input = Some(slot.clone());
                }
                true
            }
            Err(e) => {
                let name = slot.view.clone();
                let reason = match e {
                    JobError::Remap(e) => chain(&e),
                    JobError::Panicked(m) => format!("the kernel panicked: {m}"),
                    JobError::Shared => "internal: output slot shared".to_string(),
                };
                self.view_failed(state, &name, &reason);
                false
            }
        };
        if let Some(ring) = state.rings.get_mut(index) {
            ring.put(slot);
        }
        ok
    }

    /// Run the attention stage on its view of this frame (if the stage is on and the view
    /// was rendered) and publish its output: `None` if it did not run, else its cost (ns)
    /// or a failure (reported like a view's).
    fn attend(&self, state: &mut State, frame: &Frame) -> Option<Result<u64, ()>> {
        let a = state.attention.as_mut()?;
        let input = a.input.take()?;
        let started = std::time::Instant::now();
        let slot = a.ring.take(|| {
            Ok::<_, std::convert::Infallible>(AttentionOutput::empty(
                a.name.clone(),
                a.grid.clone(),
                a.max_events,
            ))
        });
        let Ok(mut slot) = slot;
        let result = match a.stage.process(&input.image.as_ref()) {
            Ok(out) => match Arc::get_mut(&mut slot) {
                Some(o) => {
                    o.fill(&out);
                    o.sequence = frame.sequence;
                    o.timestamp_ns = frame.timestamp_ns;
                    o.arrival_unix_ns = frame.arrival_unix_ns;
                    Ok(())
                }
                None => Err("internal: output slot shared".to_string()),
            },
            Err(e) => Err(chain(&e)),
        };
        drop(input);
        match result {
            Ok(()) => {
                let ns = started.elapsed().as_nanos() as u64;
                if let Some(o) = Arc::get_mut(&mut slot) {
                    o.cost_ns = ns;
                }
                self.publisher.publish_attention(&slot);
                a.ring.put(slot);
                Some(Ok(ns))
            }
            Err(reason) => {
                a.ring.put(slot);
                let text = format!("the attention stage on view '{}': {reason}", a.name);
                self.report_failure(state, text);
                Some(Err(()))
            }
        }
    }

    /// A view could not be rendered: counted by the caller; the cause goes to subscribers
    /// as `ViewsFailed` when it differs from the last one reported (not once per frame).
    fn view_failed(&self, state: &mut State, view: &str, reason: &str) {
        self.report_failure(state, format!("view '{view}': {reason}"));
    }

    fn report_failure(&self, state: &mut State, text: String) {
        if state.last_failure.as_deref() != Some(text.as_str()) {
            tracing::debug!("{text}");
            self.publisher.status(&Status::ViewsFailed {
                reason: text.clone(),
            });
            state.last_failure = Some(text);
        }
    }
}

fn stamp(vf: &mut ViewFrame, frame: &Frame) {
    vf.sequence = frame.sequence;
    vf.timestamp_ns = frame.timestamp_ns;
    vf.arrival_unix_ns = frame.arrival_unix_ns;
    vf.latency_ns = 0;
    vf.published_unix_ns = 0;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::Calibration;
    use crate::pipeline::viewset::ViewSetOptions;
    use crate::pipeline::Event;
    use crate::view::ViewConfig;

    #[test]
    fn a_view_that_fails_to_render_is_counted_and_reported_with_its_cause() {
        let calib = Calibration::from_ron(
            include_str!("../../calib/example-waf.ron"),
            std::path::Path::new("example-waf.ron"),
        )
        .unwrap();
        let mut cfg = ViewConfig::default();
        for v in &mut cfg.views {
            v.adwaf.rmax_px = 40.0;
        }
        let set =
            Arc::new(ViewSet::build(&calib, &cfg, 160, 120, ViewSetOptions::default()).unwrap());
        let publisher = Arc::new(Publisher::default());
        let sub = publisher.subscribe(None, 16);
        let (_control_tx, control) = bounded(1);
        let ctx = ProcessCtx {
            set: set.clone(),
            workers: 0,
            low_latency: true,
            publisher: publisher.clone(),
            counters: Arc::new(Mutex::new(Counters::new())),
            control,
            format: Arc::new(Mutex::new(FrameFormat::packed(
                crate::frame::FourCc::GREY,
                160,
                120,
            ))),
        };
        let mut state = State {
            rings: rings_for(&set),
            set: set.clone(),
            failed_size: None,
            decoder: Decoder::new(),
            decoded: Arc::new(Vec::new()),
            last_failure: None,
            attention: None,
            banded: banded_for(&set),
        };
        // An input the plan was not built for: the kernel refuses it.
        let short = Input::Decoded(Arc::new(vec![0u8; 100]));
        let (w, h) = set.views()[0].size();
        let slot = Arc::new(ViewFrame {
            sequence: 7,
            timestamp_ns: 0,
            arrival_unix_ns: 0,
            latency_ns: 0,
            published_unix_ns: 0,
            view: set.views()[0].name_arc().clone(),
            spec: set.views()[0].spec().clone(),
            image: Image::new(w, h, crate::remap::PixelKind::Gray8).unwrap(),
        });
        let job = |slot| Job {
            set: set.clone(),
            index: 0,
            src: short.clone(),
            target: Target::View(slot),
        };
        let done = run_job(job(slot));
        assert!(matches!(done.result, Err(JobError::Remap(_))));
        let at = std::time::Instant::now();
        assert!(!ctx.finish_view(&mut state, done, at), "not published");
        // The same failure again is not reported again.
        let slot = state.rings[0].take(|| Err::<ViewFrame, ()>(())).unwrap();
        let done = run_job(job(slot));
        assert!(!ctx.finish_view(&mut state, done, at));
        let mut reasons = Vec::new();
        while let Ok(e) = sub.receiver().try_recv() {
            match e {
                Event::Status(Status::ViewsFailed { reason }) => reasons.push(reason),
                other => panic!("unexpected {other:?}"),
            }
        }
        assert_eq!(reasons.len(), 1, "{reasons:?}");
        assert!(
            reasons[0].starts_with("view 'whole': input buffer holds 100 bytes"),
            "{}",
            reasons[0]
        );
    }
}
