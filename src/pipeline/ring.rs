//! [`ArcRing`]: shared slots recycled once every other holder has let go, so publishing a
//! frame or a view in steady state allocates neither the `Arc` nor what it holds.
//!
//! The ring keeps one reference to each slot. A slot whose strong count is back to one is
//! held by nobody else (the ring never hands out `Weak`s and only the owning thread clones
//! from it), so it can be taken and written in place with `Arc::get_mut`.

use std::sync::Arc;

pub(crate) struct ArcRing<T> {
    slots: Vec<Arc<T>>,
    /// Slots kept at most; a slot made beyond that is freed when its last holder drops it.
    max: usize,
    /// Slots made since the ring was created (the warm-up, then only under overload).
    pub(crate) made: u64,
}

impl<T> ArcRing<T> {
    pub(crate) fn new(max: usize) -> Self {
        ArcRing {
            slots: Vec::with_capacity(max),
            max: max.max(1),
            made: 0,
        }
    }

    /// A slot nobody else holds (count one: the caller may `Arc::get_mut` it), reused when
    /// one is free, else made with `make`. Give it back with [`put`](Self::put).
    pub(crate) fn take<E>(&mut self, make: impl FnOnce() -> Result<T, E>) -> Result<Arc<T>, E> {
        self.take_where(|_| true, make)
    }

    /// [`take`](Self::take), reusing only a slot that `free` also accepts (e.g. one whose
    /// pixels no other process still reads).
    pub(crate) fn take_where<E>(
        &mut self,
        mut free: impl FnMut(&mut T) -> bool,
        make: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        let found = self
            .slots
            .iter_mut()
            .position(|s| Arc::get_mut(s).is_some_and(&mut free));
        match found {
            Some(i) => Ok(self.slots.swap_remove(i)),
            None => {
                self.made += 1;
                make().map(Arc::new)
            }
        }
    }

    /// Keep `slot` for reuse (its other holders may still read it).
    pub(crate) fn put(&mut self, slot: Arc<T>) {
        if self.slots.len() < self.max {
            self.slots.push(slot);
        }
    }

    /// Slots kept now.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.slots.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_is_reused_only_once_every_reader_let_go() {
        let mut ring = ArcRing::new(4);
        let mut a = ring.take(|| Ok::<_, ()>(1u32)).unwrap();
        *Arc::get_mut(&mut a).unwrap() = 5;
        let reader = a.clone();
        ring.put(a);
        // Held by a reader: a second slot is made.
        let b = ring.take(|| Ok::<_, ()>(2u32)).unwrap();
        assert_eq!(*b, 2);
        assert_eq!(ring.made, 2);
        ring.put(b);
        drop(reader);
        for _ in 0..10 {
            let mut s = ring.take(|| Ok::<_, ()>(9)).unwrap();
            assert!(Arc::get_mut(&mut s).is_some());
            ring.put(s);
        }
        assert_eq!(ring.made, 2, "no slot made once warm");
        assert_eq!(ring.len(), 2);
    }

    #[test]
    fn a_slot_the_caller_says_is_busy_is_not_reused() {
        let mut ring = ArcRing::new(4);
        let a = ring.take(|| Ok::<_, ()>(1u32)).unwrap();
        ring.put(a);
        let b = ring.take_where(|v| *v != 1, || Ok::<_, ()>(2)).unwrap();
        assert_eq!((*b, ring.made), (2, 2), "slot 1 refused: a new one made");
        ring.put(b);
        let c = ring.take_where(|v| *v != 1, || Ok::<_, ()>(3)).unwrap();
        assert_eq!((*c, ring.made), (2, 2), "slot 2 reused");
    }

    #[test]
    fn the_ring_is_bounded() {
        let mut ring = ArcRing::new(2);
        let held: Vec<_> = (0..5)
            .map(|i| {
                let s = ring.take(|| Ok::<_, ()>(i)).unwrap();
                let r = s.clone();
                ring.put(s);
                r
            })
            .collect();
        assert_eq!(ring.len(), 2);
        assert_eq!(held.len(), 5);
    }
}
