//! [`PngSink`]: every Nth frame's views as PNG files (`fovea run --out-dir`, the daemon's
//! `snapshots`), and [`save_png`], the one PNG writer of the crate (feature `png`).
//!
//! A file appears complete or not at all: it is written under a temporary name in the same
//! directory and renamed at the end, so a full disk or a crash never leaves a truncated PNG
//! under the real name (the temporary file is removed on error).

use super::sink::{Sink, SinkError, SinkInput, SinkItem, SinkReport, ViewFilter};
use crate::remap::{Image, PixelKind};
use std::path::{Path, PathBuf};

/// A PNG that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The image's buffer does not hold `width × height` pixels of its kind.
    #[error("cannot write {}: the image buffer does not hold {width}×{height} pixels", path.display())]
    BadImage {
        /// The file.
        path: PathBuf,
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
    },
    /// Encoding or writing failed (a full disk, a directory that is not writable).
    #[error("cannot write {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The encoder's or the file system's error.
        #[source]
        source: image::ImageError,
    },
    /// The finished file could not be renamed into place.
    #[error("cannot rename the finished PNG onto {}", path.display())]
    Rename {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Write `img` to `path` as PNG, atomically (see the module docs). The directory must
/// exist.
pub fn save_png(img: &Image, path: &Path) -> Result<(), PngError> {
    let (w, h) = (img.width, img.height);
    let color = match img.kind {
        PixelKind::Gray8 => image::ColorType::L8,
        PixelKind::Rgb8 => image::ColorType::Rgb8,
    };
    let (Ok(w32), Ok(h32)) = (u32::try_from(w), u32::try_from(h)) else {
        return Err(PngError::BadImage {
            path: path.to_path_buf(),
            width: w,
            height: h,
        });
    };
    if Some(img.data.len())
        != w.checked_mul(h)
            .and_then(|n| n.checked_mul(img.kind.channels()))
    {
        return Err(PngError::BadImage {
            path: path.to_path_buf(),
            width: w,
            height: h,
        });
    }
    let name = path
        .file_name()
        .map_or_else(|| "image".into(), |n| n.to_string_lossy().into_owned());
    let part = path.with_file_name(format!(".{name}.{}.part", std::process::id()));
    if let Err(source) =
        image::save_buffer_with_format(&part, &img.data, w32, h32, color, image::ImageFormat::Png)
    {
        let _ = std::fs::remove_file(&part);
        return Err(PngError::Write {
            path: path.to_path_buf(),
            source,
        });
    }
    std::fs::rename(&part, path).map_err(|source| {
        let _ = std::fs::remove_file(&part);
        PngError::Rename {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// Writes the views of every `every`-th frame (by sequence number) as
/// `DIR/VIEW-SEQUENCE.png` (sequence zero-padded to six digits).
pub struct PngSink {
    dir: PathBuf,
    every: u64,
    views: ViewFilter,
    written: u64,
}

impl PngSink {
    /// Every view of every `every`-th frame (`every` 0 counts as 1) into `dir`, which is
    /// created when the pipeline starts.
    pub fn new(dir: &Path, every: u64) -> PngSink {
        PngSink {
            dir: dir.to_path_buf(),
            every: every.max(1),
            views: ViewFilter::All,
            written: 0,
        }
    }

    /// Only these views.
    pub fn views(mut self, views: ViewFilter) -> PngSink {
        self.views = views;
        self
    }
}

impl Sink for PngSink {
    fn name(&self) -> &str {
        "png"
    }

    fn wants(&self) -> SinkInput {
        SinkInput::views(self.views.clone(), 64)
    }

    fn open(&mut self, _stream: &crate::frame::StreamInfo) -> Result<(), SinkError> {
        std::fs::create_dir_all(&self.dir).map_err(|source| SinkError::Io {
            path: self.dir.clone(),
            op: "create the snapshot directory",
            source,
        })
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        let SinkItem::View(view) = item else {
            return Ok(());
        };
        if view.sequence % self.every != 0 {
            return Ok(());
        }
        // View names are checked to be plain file names when the view set is built.
        let path = self
            .dir
            .join(format!("{}-{:06}.png", view.view, view.sequence));
        save_png(&view.image, &path)
            .map_err(|e| SinkError::Other(crate::error::Chain(&e).to_string()))?;
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: self.written,
            summary: format!("wrote {} PNG views to {}", self.written, self.dir.display()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_png_is_written_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let img = Image::from_vec(vec![7u8; 12], 4, 3, PixelKind::Gray8).unwrap();
        let path = dir.path().join("a.png");
        save_png(&img, &path).unwrap();
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        // A directory that does not exist: an error naming the file, no partial file.
        let missing = dir.path().join("no/such/b.png");
        let e = save_png(&img, &missing).unwrap_err();
        assert!(e.to_string().contains("b.png"), "{e}");
        // A buffer that does not match its size is refused before anything is written.
        let bad = Image {
            data: vec![0u8; 5],
            ..img.clone()
        };
        assert!(matches!(
            save_png(&bad, &dir.path().join("c.png")),
            Err(PngError::BadImage { .. })
        ));
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("a.png")]);
    }
}
