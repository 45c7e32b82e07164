//! The layout a plan is built for ([`InputLayout`]) and the checks every kernel runs on the
//! frames it is given: the layer below every kernel module, so that the point-sampling
//! kernels ([`point`](super::point)), the area kernel ([`area`](super::area)) and the
//! dispatch ([`kernels`](super::kernels)) share it without importing each other.

use super::image::{ImageMut, ImageRef, PixelKind};
use super::RemapError;

/// The input layout a plan is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputLayout {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row stride, bytes.
    pub stride: usize,
    /// Pixel kind.
    pub kind: PixelKind,
}

impl InputLayout {
    /// Tightly packed rows.
    pub fn packed(width: usize, height: usize, kind: PixelKind) -> Self {
        InputLayout {
            width,
            height,
            stride: width * kind.channels(),
            kind,
        }
    }

    /// The layout of a frame.
    pub fn of(img: &ImageRef<'_>) -> Self {
        InputLayout {
            width: img.width(),
            height: img.height(),
            stride: img.stride(),
            kind: img.kind(),
        }
    }

    /// Byte offset of pixel `(x, y)` if it lies in the image.
    pub(crate) fn offset(&self, x: i64, y: i64) -> Option<usize> {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            Some(y as usize * self.stride + x as usize * self.kind.channels())
        } else {
            None
        }
    }

    /// Check the layout can be addressed by `u32` offsets.
    pub(crate) fn check(&self) -> Result<(), RemapError> {
        super::check_size("input", self.width, self.height)?;
        let bytes = self.stride.saturating_mul(self.height);
        if self.stride < self.width * self.kind.channels() {
            return Err(RemapError::Stride {
                what: "input",
                stride: self.stride,
                width: self.width,
                kind: self.kind,
            });
        }
        if bytes >= u32::MAX as usize {
            return Err(RemapError::TooLarge {
                what: "input",
                width: self.width,
                height: self.height,
                max_side: super::MAX_SIDE,
                max_pixels: (u32::MAX as usize) / self.stride.max(1) * self.width,
            });
        }
        Ok(())
    }

    pub(crate) fn matches(&self, what: &'static str, img: &ImageRef<'_>) -> Result<(), RemapError> {
        let got = InputLayout::of(img);
        if got == *self {
            Ok(())
        } else {
            Err(RemapError::LayoutMismatch {
                what,
                width: got.width,
                height: got.height,
                stride: got.stride,
                kind: got.kind,
                plan_width: self.width,
                plan_height: self.height,
                plan_stride: self.stride,
                plan_kind: self.kind,
            })
        }
    }
}

/// Check that `dst` is the plan's output size with the input's pixel kind.
pub(crate) fn check_output(
    dst: &ImageMut<'_>,
    width: usize,
    height: usize,
    kind: PixelKind,
) -> Result<(), RemapError> {
    if dst.width() == width && dst.height() == height && dst.kind() == kind {
        Ok(())
    } else {
        Err(RemapError::LayoutMismatch {
            what: "output",
            width: dst.width(),
            height: dst.height(),
            stride: dst.width() * dst.kind().channels(),
            kind: dst.kind(),
            plan_width: width,
            plan_height: height,
            plan_stride: width * kind.channels(),
            plan_kind: kind,
        })
    }
}
