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

/// Writes views as `DIR/VIEW-SEQUENCE.png` (sequence zero-padded to six digits): each
/// view's first frame, then its first frame at or past each multiple of `every` (by
/// sequence number), so a frame dropped under load delays a snapshot instead of skipping
/// it. In a lossless stream from sequence 0 that is every `every`-th frame.
pub struct PngSink {
    dir: PathBuf,
    every: u64,
    views: ViewFilter,
    written: u64,
    /// Per view: the sequence from which its next snapshot is due.
    due: Vec<(String, u64)>,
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
            due: Vec::new(),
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
        let seq = view.sequence;
        let i = match self.due.iter().position(|(name, _)| **name == *view.view) {
            Some(i) => i,
            None => {
                self.due.push((view.view.to_string(), 0));
                self.due.len() - 1
            }
        };
        let Some((_, due)) = self.due.get_mut(i) else {
            return Ok(());
        };
        if seq < *due {
            return Ok(());
        }
        *due = (seq - seq % self.every).saturating_add(self.every);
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
    use crate::pipeline::ViewFrame;
    use std::sync::Arc;

    /// Each view's first frame, then the first at or past each multiple of `every`: a
    /// dropped frame 20 moves that snapshot to 21, not to 30.
    #[test]
    fn a_dropped_frame_delays_a_snapshot_instead_of_skipping_it() {
        let dir = tempfile::tempdir().unwrap();
        let mut sink = PngSink::new(dir.path(), 10);
        let img = Image::from_vec(vec![7u8; 4], 2, 2, PixelKind::Gray8).unwrap();
        for seq in [3u64, 4, 9, 12, 19, 21, 22, 30, 31, 45] {
            for view in ["a", "b"] {
                let frame = ViewFrame {
                    sequence: seq,
                    timestamp_ns: 0,
                    arrival_unix_ns: 0,
                    latency_ns: 0,
                    published_unix_ns: 0,
                    view: Arc::from(view),
                    spec: Arc::new(crate::view::ViewSpec::new(crate::view::ViewKind::Fovea {
                        size: None,
                    })),
                    image: img.clone(),
                };
                sink.consume(SinkItem::View(Arc::new(frame))).unwrap();
            }
        }
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let want: Vec<String> = ["a", "b"]
            .iter()
            .flat_map(|v| [3, 12, 21, 30, 45].map(|s| format!("{v}-{s:06}.png")))
            .collect();
        assert_eq!(names, want);
        assert_eq!(sink.finish().unwrap().kept, 10);
    }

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
