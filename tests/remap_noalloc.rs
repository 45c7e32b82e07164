//! Per frame nothing allocates: every kernel's `run` is watched by a counting allocator.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::calib::Calibration;
use fovea::remap::{Image, InputLayout, Interp, PixelKind};
use fovea::view::{View, ViewConfig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn no_kernel_allocates_per_frame() {
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron"))
        .unwrap()
        .for_frame(160, 120)
        .unwrap();
    let cam = calib.camera();
    let rgb = fovea::view::scene::render(&cam, PixelKind::Rgb8).unwrap();
    let mut cfg = ViewConfig::default();
    for v in &mut cfg.views {
        v.adwaf.rmax_px = 40.0;
    }
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let frame = rgb.to_kind(kind);
        let src = frame.as_ref();
        for spec in &cfg.views {
            let view = View::new(spec, &cam).unwrap();
            let lut = view.lut().unwrap();
            for interp in [
                Interp::Nearest,
                Interp::BilinearF32,
                Interp::FIXED5,
                Interp::FIXED,
                Interp::Area,
            ] {
                let plan = view
                    .remapper(&lut, interp, InputLayout::of(&src), [0; 3])
                    .unwrap();
                let mut out = Image::new(view.width(), view.height(), kind).unwrap();
                let mut dst = out.as_mut();
                let before = ALLOCS.load(Ordering::Relaxed);
                for _ in 0..3 {
                    plan.run(&src, &mut dst).unwrap();
                }
                let after = ALLOCS.load(Ordering::Relaxed);
                assert_eq!(after, before, "{} {interp} {kind} allocated", view.name());
            }
        }
    }
}
