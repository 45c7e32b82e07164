//! [`Pixels`]: an [`Image`](super::Image)'s bytes, in the process's heap or in a buffer
//! another component lent it (a shared-memory segment a network sink publishes from), so a
//! view can be rendered where it will be sent and sent without a copy.
//!
//! Either way the image reads as a `[u8]`. Writing into a lent buffer is copy-on-write: a
//! lent buffer that someone outside this process still reads (a subscriber holding a
//! sample) is never written; the image takes a heap copy first. The pipeline checks
//! [`Pixels::writable_in_place`] before it renders into a recycled buffer, so that copy only
//! happens to a caller that writes into a frame it was handed.

use std::any::Any;
use std::ops::{Deref, DerefMut};

/// A buffer lent to an [`Image`](super::Image) by the component that will publish it (see
/// [`PixelAllocator`]).
pub trait LentPixels: Send + Sync + Any {
    /// The image's bytes.
    fn bytes(&self) -> &[u8];
    /// The image's bytes for writing, when nobody outside this process holds the buffer
    /// (its owner's check); `None` otherwise.
    fn bytes_mut(&mut self) -> Option<&mut [u8]>;
    /// For the owner to recognise its own buffers.
    fn as_any(&self) -> &dyn Any;
}

/// Makes the buffers a pipeline renders a view into (one per output slot, made while the
/// view's ring of slots grows, then reused). A sink offers one with its
/// [`SinkInput`](crate::pipeline::SinkInput); `None`: the pipeline uses its heap.
pub trait PixelAllocator: Send + Sync {
    /// A buffer of exactly `len` bytes for view `view`, or `None`.
    fn alloc(&self, view: &str, len: usize) -> Option<Box<dyn LentPixels>>;
}

/// An image's bytes: owned (`Vec<u8>`), or lent by a [`PixelAllocator`].
pub enum Pixels {
    /// In this process's heap.
    Owned(Vec<u8>),
    /// Lent (e.g. a shared-memory buffer).
    Lent(Box<dyn LentPixels>),
}

impl Pixels {
    /// The lent buffer, if the bytes are one.
    pub fn lent(&self) -> Option<&dyn LentPixels> {
        match self {
            Pixels::Owned(_) => None,
            Pixels::Lent(b) => Some(&**b),
        }
    }

    /// Whether writing would go to this very buffer (owned, or lent and held by nobody
    /// else); `false`: a write first copies the bytes to the heap.
    pub fn writable_in_place(&mut self) -> bool {
        match self {
            Pixels::Owned(_) => true,
            Pixels::Lent(b) => b.bytes_mut().is_some(),
        }
    }

    /// The bytes as a vector (a copy when lent).
    pub fn into_vec(self) -> Vec<u8> {
        match self {
            Pixels::Owned(v) => v,
            Pixels::Lent(b) => b.bytes().to_vec(),
        }
    }
}

impl Default for Pixels {
    fn default() -> Self {
        Pixels::Owned(Vec::new())
    }
}

impl From<Vec<u8>> for Pixels {
    fn from(v: Vec<u8>) -> Self {
        Pixels::Owned(v)
    }
}

impl Deref for Pixels {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Pixels::Owned(v) => v,
            Pixels::Lent(b) => b.bytes(),
        }
    }
}

impl DerefMut for Pixels {
    /// Copy-on-write for a lent buffer someone else still holds.
    fn deref_mut(&mut self) -> &mut [u8] {
        if !self.writable_in_place() {
            let copy = self.to_vec();
            *self = Pixels::Owned(copy);
        }
        match self {
            Pixels::Owned(v) => v,
            // Checked writable just above; the owner's check cannot turn false while we
            // hold `&mut` (others can only let go). Should it anyway, nothing is written.
            Pixels::Lent(b) => b.bytes_mut().unwrap_or_default(),
        }
    }
}

impl Clone for Pixels {
    /// A heap copy (a lent buffer stays with its image).
    fn clone(&self) -> Self {
        Pixels::Owned(self.to_vec())
    }
}

impl PartialEq for Pixels {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl Eq for Pixels {}

impl std::fmt::Debug for Pixels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Pixels::Owned(v) => write!(f, "Owned({} bytes)", v.len()),
            Pixels::Lent(b) => write!(f, "Lent({} bytes)", b.bytes().len()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    /// A lent buffer whose "held elsewhere" flag the test sets.
    struct Held {
        bytes: Vec<u8>,
        elsewhere: Arc<AtomicBool>,
    }

    impl LentPixels for Held {
        fn bytes(&self) -> &[u8] {
            &self.bytes
        }
        fn bytes_mut(&mut self) -> Option<&mut [u8]> {
            (!self.elsewhere.load(Ordering::SeqCst)).then_some(&mut self.bytes[..])
        }
        fn as_any(&self) -> &dyn Any {
            self
        }
    }

    #[test]
    fn a_lent_buffer_is_written_in_place_only_while_nobody_else_holds_it() {
        let elsewhere = Arc::new(AtomicBool::new(false));
        let mut p = Pixels::Lent(Box::new(Held {
            bytes: vec![1, 2, 3],
            elsewhere: elsewhere.clone(),
        }));
        assert!(p.writable_in_place());
        p[0] = 9;
        assert!(p.lent().is_some(), "written in place");
        assert_eq!(&*p, &[9, 2, 3]);
        elsewhere.store(true, Ordering::SeqCst);
        assert!(!p.writable_in_place());
        p[1] = 7;
        assert!(p.lent().is_none(), "copied before the write");
        assert_eq!(&*p, &[9, 7, 3]);
    }

    #[test]
    fn a_clone_of_lent_pixels_is_an_owned_copy_equal_to_it() {
        let p = Pixels::Lent(Box::new(Held {
            bytes: vec![4, 5],
            elsewhere: Arc::new(AtomicBool::new(true)),
        }));
        let c = p.clone();
        assert!(c.lent().is_none());
        assert_eq!(c, p);
        assert_eq!(p.into_vec(), vec![4, 5]);
        assert_eq!(format!("{c:?}"), "Owned(2 bytes)");
    }
}
