//! Borrowed and owned 8-bit images: the only pixel types the kernels read and write.

use super::{check_size, try_vec, Pixels, RemapError};

/// The pixel layouts the kernels sample and the frame decoders produce
/// ([`frame::decode`](crate::frame::decode)): one type for both, so a decoded frame feeds a
/// remap plan without a conversion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum PixelKind {
    /// One 8-bit grey channel.
    Gray8,
    /// Three interleaved 8-bit channels, R G B.
    Rgb8,
}

impl PixelKind {
    /// Bytes per pixel.
    pub const fn channels(self) -> usize {
        match self {
            PixelKind::Gray8 => 1,
            PixelKind::Rgb8 => 3,
        }
    }

    /// Bytes a tightly packed `width × height` image of this kind needs (saturating: a
    /// size that overflows is refused by every consumer's own size check).
    pub fn len(self, width: u32, height: u32) -> usize {
        (width as usize)
            .saturating_mul(height as usize)
            .saturating_mul(self.channels())
    }
}

impl std::fmt::Display for PixelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PixelKind::Gray8 => "Gray8",
            PixelKind::Rgb8 => "Rgb8",
        })
    }
}

fn check_layout(
    what: &'static str,
    len: usize,
    width: usize,
    height: usize,
    stride: usize,
    kind: PixelKind,
) -> Result<(), RemapError> {
    check_size(what, width, height)?;
    let row = width * kind.channels();
    if stride < row {
        return Err(RemapError::Stride {
            what,
            stride,
            width,
            kind,
        });
    }
    // Sizes are bounded by check_size, so this cannot overflow.
    let expected = stride * (height - 1) + row;
    if len < expected {
        return Err(RemapError::BufferSize {
            what,
            expected,
            actual: len,
            width,
            height,
            stride,
            kind,
        });
    }
    Ok(())
}

/// A read-only image: rows of `width` pixels, `stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct ImageRef<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
    kind: PixelKind,
}

impl<'a> ImageRef<'a> {
    /// Borrow `data` as an image; checks that it holds every row.
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        check_layout("input", data.len(), width, height, stride, kind)?;
        Ok(ImageRef {
            data,
            width,
            height,
            stride,
            kind,
        })
    }

    /// Borrow tightly packed rows (`stride = width · channels`).
    pub fn packed(
        data: &'a [u8],
        width: usize,
        height: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        Self::new(data, width, height, width * kind.channels(), kind)
    }

    /// The bytes.
    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row stride, bytes.
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// Pixel layout.
    pub fn kind(&self) -> PixelKind {
        self.kind
    }
}

/// A writable image the caller owns; tightly packed rows.
#[derive(Debug)]
pub struct ImageMut<'a> {
    data: &'a mut [u8],
    width: usize,
    height: usize,
    kind: PixelKind,
}

impl<'a> ImageMut<'a> {
    /// Borrow `data` as a packed image; checks its length.
    pub fn new(
        data: &'a mut [u8],
        width: usize,
        height: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        check_layout(
            "output",
            data.len(),
            width,
            height,
            width * kind.channels(),
            kind,
        )?;
        Ok(ImageMut {
            data,
            width,
            height,
            kind,
        })
    }

    /// The bytes.
    pub fn data(&mut self) -> &mut [u8] {
        self.data
    }
    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Pixel layout.
    pub fn kind(&self) -> PixelKind {
        self.kind
    }
}

/// An owned, tightly packed image (for callers that do not bring their own buffers).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// The bytes, row after row: owned, or a buffer lent by whoever will publish the image
    /// ([`Pixels`]).
    pub data: Pixels,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Pixel layout.
    pub kind: PixelKind,
}

impl Image {
    /// A black image; a typed error (not an abort) if it is empty or too large.
    pub fn new(width: usize, height: usize, kind: PixelKind) -> Result<Self, RemapError> {
        check_size("image", width, height)?;
        Ok(Image {
            data: try_vec("image", width * height * kind.channels(), 0u8)?.into(),
            width,
            height,
            kind,
        })
    }

    /// Wrap packed bytes; checks the length.
    pub fn from_vec(
        data: Vec<u8>,
        width: usize,
        height: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        Self::from_pixels(data.into(), width, height, kind)
    }

    /// Wrap a buffer lent by a [`PixelAllocator`](super::PixelAllocator) ([`Pixels::Lent`]);
    /// checks its length.
    pub fn from_lent(
        data: Box<dyn super::LentPixels>,
        width: usize,
        height: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        Self::from_pixels(Pixels::Lent(data), width, height, kind)
    }

    fn from_pixels(
        data: Pixels,
        width: usize,
        height: usize,
        kind: PixelKind,
    ) -> Result<Self, RemapError> {
        check_layout(
            "image",
            data.len(),
            width,
            height,
            width * kind.channels(),
            kind,
        )?;
        Ok(Image {
            data,
            width,
            height,
            kind,
        })
    }

    /// Borrow for reading.
    pub fn as_ref(&self) -> ImageRef<'_> {
        ImageRef {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: self.width * self.kind.channels(),
            kind: self.kind,
        }
    }

    /// Borrow for writing.
    pub fn as_mut(&mut self) -> ImageMut<'_> {
        ImageMut {
            data: &mut self.data,
            width: self.width,
            height: self.height,
            kind: self.kind,
        }
    }

    /// Convert to grey (ITU-R BT.601 luma, rounded) or to RGB (grey replicated).
    pub fn to_kind(&self, kind: PixelKind) -> Image {
        let data = match (self.kind, kind) {
            (a, b) if a == b => self.data.to_vec(),
            (PixelKind::Rgb8, PixelKind::Gray8) => self
                .data
                .chunks_exact(3)
                .map(|p| {
                    let y = 299 * p[0] as u32 + 587 * p[1] as u32 + 114 * p[2] as u32;
                    ((y + 500) / 1000) as u8
                })
                .collect(),
            _ => self.data.iter().flat_map(|&g| [g, g, g]).collect(),
        };
        Image {
            data: data.into(),
            width: self.width,
            height: self.height,
            kind,
        }
    }
}
