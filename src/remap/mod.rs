//! Look-up-table remapping: build once from any output→input map, sample every frame.
//!
//! A [`Lut`] holds, for every output pixel, the input position it shows (or "outside"),
//! computed once in `f64` from any function `output position → input position`. From it a
//! [`Remapper`] precomputes what its kernel needs per output pixel, so that per frame a
//! kernel only gathers, weighs and stores:
//!
//! | [`Interp`] | per output pixel, precomputed | per frame |
//! |---|---|---|
//! | `Nearest` | source byte offset | 1 load |
//! | `BilinearF32` | `f32` coordinates (like `cv::remap` with float maps) | floor, weights, 4 loads |
//! | `Fixed { frac_bits }` | source offset and fixed-point fractions (like `cv::convertMaps`, but exact to the `f64` map) | 4 loads, 3 integer lerps |
//! | `Area` | a sparse list of source offsets and 15-bit weights: the output pixel's footprint, supersampled | one multiply-add per tap |
//!
//! and [`reference`](mod@reference) renders the slow `f64` supersampled image that only the benchmark
//! and the tests use to measure each kernel's error.
//!
//! # Conventions
//! - Image frame: x right, y down, origin at the top-left pixel's *corner*, pixel centres
//!   at `+0.5`. A map takes and returns positions in this frame: output pixel `(i, j)` is
//!   evaluated at `(i + 0.5, j + 0.5)`; input position `(u, v)` lies in input pixel
//!   `(⌊u⌋, ⌊v⌋)`. (OpenCV's maps use pixel centres at integers: `map = u − 0.5`;
//!   [`Lut::opencv_maps`] converts.)
//! - Bilinear interpolation takes the four pixels around `(u − 0.5, v − 0.5)`; a neighbour
//!   outside the input counts as the fill value, as `cv::BORDER_CONSTANT` does, so our
//!   kernels and OpenCV's agree on the same maps.
//! - Per frame nothing allocates: the caller owns the output buffer ([`ImageMut`]).
//! - [`Remapper::frame_bytes`] says how many bytes of plan a frame reads, and
//!   [`Remapper::touch`] reads a plan once, sequentially, to bring it into the caches
//!   (`fovea bench pipeline` measures cooled kernels with and without it).
//!
//! This module does no I/O and spawns no threads.
//!
//! # Layout of the module (dependencies point down)
//! - `kernels`: [`Interp`] and [`Remapper`], the dispatch over every plan;
//! - `area`: [`AreaPlan`] (and its bilinear base, a [`FixedPlan`]);
//! - `point`: [`NearestPlan`], [`BilinearF32Plan`], [`FixedPlan`];
//! - `layout`, `lut`, `image`: [`InputLayout`], [`Lut`], the image types and [`PixelKind`],
//!   which [`frame`](crate::frame)'s decoders also produce (one pixel-kind type for the
//!   crate: it lives here, in the maths layer that has no dependencies, and `frame`
//!   depends on it).

mod area;
mod image;
mod kernels;
mod layout;
mod lut;
mod pixels;
mod point;
pub mod reference;

pub use area::{AreaBuilder, AreaPlan};
pub use image::{Image, ImageMut, ImageRef, PixelKind};
pub use kernels::{Interp, Remapper};
pub use layout::InputLayout;
pub use lut::{Lut, LutPrecision};
pub use pixels::{LentPixels, PixelAllocator, Pixels};
pub use point::{BilinearF32Plan, FixedPlan, NearestPlan, Walk};

/// Largest image side accepted (input or output), pixels.
pub const MAX_SIDE: usize = 1 << 16;
/// Largest pixel count accepted for one image (input or output): 2²⁸ (256 Mpx).
pub const MAX_PIXELS: usize = 1 << 28;

/// Why a LUT, a plan or a remap could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RemapError {
    /// A width or height of zero.
    #[error("{what} has an empty size {width}×{height}: both sides must be ≥ 1")]
    Empty {
        /// Which image (`input`, `output`, …).
        what: &'static str,
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
    },
    /// An image too large to index or to allocate.
    #[error(
        "{what} size {width}×{height} is too large: sides must be ≤ {max_side} and the pixel \
         count ≤ {max_pixels}"
    )]
    TooLarge {
        /// Which image.
        what: &'static str,
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// Limit on a side.
        max_side: usize,
        /// Limit on the pixel count.
        max_pixels: usize,
    },
    /// A buffer whose length does not fit its declared size.
    #[error(
        "{what} buffer holds {actual} bytes, but {width}×{height} {kind} with a stride of \
         {stride} bytes needs {expected}"
    )]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        actual: usize,
        /// Declared width.
        width: usize,
        /// Declared height.
        height: usize,
        /// Declared row stride, bytes.
        stride: usize,
        /// Pixel kind.
        kind: PixelKind,
    },
    /// A stride shorter than a row.
    #[error("{what} stride {stride} bytes is shorter than a row of {width} {kind} pixels")]
    Stride {
        /// Which buffer.
        what: &'static str,
        /// Declared stride.
        stride: usize,
        /// Declared width.
        width: usize,
        /// Pixel kind.
        kind: PixelKind,
    },
    /// A frame that does not match the layout the plan was built for.
    #[error(
        "{what} is {width}×{height} {kind} (stride {stride}) but the remap plan was built for \
         {plan_width}×{plan_height} {plan_kind} (stride {plan_stride}); rebuild the plan for \
         this layout"
    )]
    LayoutMismatch {
        /// Which image.
        what: &'static str,
        /// Given width.
        width: usize,
        /// Given height.
        height: usize,
        /// Given stride.
        stride: usize,
        /// Given kind.
        kind: PixelKind,
        /// Plan's width.
        plan_width: usize,
        /// Plan's height.
        plan_height: usize,
        /// Plan's stride.
        plan_stride: usize,
        /// Plan's kind.
        plan_kind: PixelKind,
    },
    /// An allocation that failed (the table would not fit in memory).
    #[error("cannot allocate {bytes} bytes for the {what}")]
    Alloc {
        /// What was being allocated.
        what: &'static str,
        /// Size asked for.
        bytes: usize,
    },
    /// A kernel parameter out of range.
    #[error("invalid remap parameter {param} = {value}: {constraint}")]
    InvalidParameter {
        /// Parameter name.
        param: &'static str,
        /// Value given.
        value: f64,
        /// What it must satisfy.
        constraint: &'static str,
    },
}

/// Check an image size against [`MAX_SIDE`] and [`MAX_PIXELS`].
pub(crate) fn check_size(
    what: &'static str,
    width: usize,
    height: usize,
) -> Result<(), RemapError> {
    if width == 0 || height == 0 {
        return Err(RemapError::Empty {
            what,
            width,
            height,
        });
    }
    if width > MAX_SIDE || height > MAX_SIDE || width.saturating_mul(height) > MAX_PIXELS {
        return Err(RemapError::TooLarge {
            what,
            width,
            height,
            max_side: MAX_SIDE,
            max_pixels: MAX_PIXELS,
        });
    }
    Ok(())
}

/// A `Vec` of `len` copies of `value`, or a typed error instead of an allocation abort.
pub(crate) fn try_vec<T: Clone>(
    what: &'static str,
    len: usize,
    value: T,
) -> Result<Vec<T>, RemapError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| RemapError::Alloc {
        what,
        bytes: len.saturating_mul(std::mem::size_of::<T>()),
    })?;
    v.resize(len, value);
    Ok(v)
}

/// An empty `Vec` with room for `len` elements, or a typed error.
pub(crate) fn try_with_capacity<T>(what: &'static str, len: usize) -> Result<Vec<T>, RemapError> {
    let mut v = Vec::new();
    v.try_reserve(len).map_err(|_| RemapError::Alloc {
        what,
        bytes: len.saturating_mul(std::mem::size_of::<T>()),
    })?;
    Ok(v)
}
