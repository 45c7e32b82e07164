//! Views rendered straight into shared memory: the buffers a [`ZenohSink`](super::ZenohSink)
//! lends the pipeline ([`PixelAllocator`]), so a view goes from the remap kernel to a
//! subscriber on the host without a copy.
//!
//! Each buffer is one sample: [`HEADER_LEN`] bytes of header room, then the view's pixels,
//! which is all the pipeline sees of it. The sink writes the header in place when it
//! publishes the view and puts the buffer itself (a reference to it: Zenoh sends its
//! shared-memory descriptor). A buffer is rendered into again only when nobody holds it:
//! no `Arc` of its frame in this process, and Zenoh's own count, which every process that
//! received the sample (or a queue still holding it) raises, back to one. A subscriber
//! that keeps samples makes the pipeline render into other buffers meanwhile, never into
//! one it reads.
//!
//! The buffers stay with the pipeline's rings of output slots, so they are bounded: at most
//! half of the camera's pool is lent ([`ShmLender`]), the rest serves the samples of views
//! rendered in the heap (copied into the pool when published, as before), so a subscriber
//! that holds many samples degrades to copies, not to losses.

use super::header::{ViewHeader, HEADER_LEN};
use crate::remap::{LentPixels, PixelAllocator};
use std::any::Any;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use zenoh::bytes::ZBytes;
use zenoh::shm::{zshmmut, GarbageCollect, PosixShmProviderBackend, ShmProvider, ZShm};
use zenoh::Wait;

/// Identifies the sink that lent a buffer (only it may write the header and publish the
/// buffer itself).
static NEXT_LENDER: AtomicU64 = AtomicU64::new(1);

/// Lends a camera's shared-memory buffers to its pipeline, up to a budget of bytes.
pub(crate) struct ShmLender {
    provider: Arc<ShmProvider<PosixShmProviderBackend>>,
    id: u64,
    /// Bytes lent and not yet freed (shared with every buffer, which gives its share back
    /// when dropped).
    lent: Arc<AtomicUsize>,
    budget: usize,
    /// Buffers lent so far (for the sink's report).
    made: AtomicU64,
}

impl ShmLender {
    /// A lender of `provider`'s buffers, at most `budget` bytes at a time.
    pub(crate) fn new(provider: Arc<ShmProvider<PosixShmProviderBackend>>, budget: usize) -> Self {
        ShmLender {
            provider,
            id: NEXT_LENDER.fetch_add(1, Ordering::Relaxed),
            lent: Arc::new(AtomicUsize::new(0)),
            budget,
            made: AtomicU64::new(0),
        }
    }

    /// Its identity, which its buffers carry.
    pub(crate) fn id(&self) -> u64 {
        self.id
    }

    /// Buffers lent since it was made.
    pub(crate) fn made(&self) -> u64 {
        self.made.load(Ordering::Relaxed)
    }
}

impl PixelAllocator for ShmLender {
    fn alloc(&self, view: &str, len: usize) -> Option<Box<dyn LentPixels>> {
        let total = HEADER_LEN.checked_add(len)?;
        if len < super::sink::SHM_MIN_BYTES {
            return None;
        }
        // Reserve the bytes first, so two pipelines' threads cannot both pass the budget.
        let before = self.lent.fetch_add(total, Ordering::Relaxed);
        if before.saturating_add(total) > self.budget {
            self.lent.fetch_sub(total, Ordering::Relaxed);
            return None;
        }
        let mut buf = match self
            .provider
            .alloc(total)
            .with_policy::<GarbageCollect>()
            .wait()
        {
            Ok(buf) if buf.len() == total => buf,
            Ok(_) | Err(_) => {
                self.lent.fetch_sub(total, Ordering::Relaxed);
                tracing::debug!("view {view}: no shared-memory buffer of {total} bytes to lend");
                return None;
            }
        };
        // The pointer is taken from the unique, mutable buffer; see `ShmPixels`.
        let base = buf.as_mut_ptr();
        self.made.fetch_add(1, Ordering::Relaxed);
        Some(Box::new(ShmPixels {
            shm: ZShm::from(buf),
            base,
            len,
            lender: self.id,
            header_written: AtomicBool::new(false),
            lent: self.lent.clone(),
        }))
    }
}

/// One lent buffer: header room and pixels in one shared-memory allocation.
///
/// The bytes are only ever reached through `base`, the start of the allocation, taken when
/// the buffer was made (unique and writable): the pixels `[HEADER_LEN, HEADER_LEN + len)`
/// as a slice (shared, or mutable when Zenoh says nobody else holds the buffer and we have
/// `&mut self`), the header room `[0, HEADER_LEN)` written once per rendering by the
/// lending sink ([`publish_payload`](Self::publish_payload)), which no one in this process
/// reads, before the buffer leaves the process. The mapping lives as long as `shm`.
struct ShmPixels {
    shm: ZShm,
    base: *mut u8,
    len: usize,
    lender: u64,
    /// The header room was written since the pixels were last written.
    header_written: AtomicBool,
    lent: Arc<AtomicUsize>,
}

// SAFETY: `base` points into the mapping `shm` keeps alive; every access through it
// follows the discipline above (shared reads of the pixels, writes of the pixels only with
// `&mut self` and Zenoh's uniqueness, one write of the disjoint header room guarded by an
// atomic flag), so moving or sharing the buffer across threads is sound.
unsafe impl Send for ShmPixels {}
// SAFETY: as above.
unsafe impl Sync for ShmPixels {}

impl Drop for ShmPixels {
    fn drop(&mut self) {
        self.lent
            .fetch_sub(HEADER_LEN + self.len, Ordering::Relaxed);
    }
}

impl LentPixels for ShmPixels {
    fn bytes(&self) -> &[u8] {
        // SAFETY: within the allocation (`HEADER_LEN + len` bytes, checked when made); no
        // mutable access to these bytes can exist while `&self` is held (see the type).
        unsafe { std::slice::from_raw_parts(self.base.add(HEADER_LEN), self.len) }
    }

    fn bytes_mut(&mut self) -> Option<&mut [u8]> {
        // Zenoh's check: this process's reference is the only one, in any process.
        <&mut zshmmut>::try_from(&mut self.shm).ok()?;
        self.header_written.store(false, Ordering::Relaxed);
        // SAFETY: unique (checked just above, and `&mut self`), within the allocation.
        Some(unsafe { std::slice::from_raw_parts_mut(self.base.add(HEADER_LEN), self.len) })
    }

    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl ShmPixels {
    /// The sample itself: `header` written into the header room and the buffer as the
    /// payload. `None` (publish a copy instead) when the buffer is not `lender`'s or its
    /// header was already written for these pixels (a second publication of one frame).
    fn publish_payload(&self, lender: u64, header: &ViewHeader) -> Option<ZBytes> {
        if lender != self.lender || self.header_written.swap(true, Ordering::AcqRel) {
            return None;
        }
        let head = header.to_bytes();
        // SAFETY: the header room is disjoint from the pixels (the only bytes anyone in
        // this process reads), the flag above lets one caller per rendering through, and no
        // other process holds the buffer yet: it was unique when rendered, and this sample
        // is its first publication since.
        unsafe { std::ptr::copy_nonoverlapping(head.as_ptr(), self.base, HEADER_LEN) };
        Some(ZBytes::from(self.shm.clone()))
    }
}

/// The payload of a view rendered into a buffer `lender` lent: the buffer itself with
/// `header` in front of the pixels; `None` when the view's pixels are not such a buffer
/// (then the sink copies them).
pub(crate) fn lent_payload(
    pixels: &crate::remap::Pixels,
    lender: u64,
    header: &ViewHeader,
) -> Option<ZBytes> {
    let shm = pixels.lent()?.as_any().downcast_ref::<ShmPixels>()?;
    if shm.len != header.stride as usize * header.height as usize {
        return None;
    }
    shm.publish_payload(lender, header)
}
