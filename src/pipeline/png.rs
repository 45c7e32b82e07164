//! [`PngSink`]: every Nth frame's views as PNG files (`fovea run --out-dir`, the daemon's
//! `snapshots`), and [`save_png`], the one PNG writer of the crate (feature `png`).
//!
//! When the pipeline runs the attention stage, the view it runs on is also written with
//! the stage's output drawn on it ([`draw_attention`]), as `attention-VIEW-SEQUENCE.png`
//! (in colour: events' extents red, the attention point a green cross); the plain view
//! is written as always.
//!
//! A file appears complete or not at all: it is written under a temporary name in the same
//! directory and renamed at the end, so a full disk or a crash never leaves a truncated PNG
//! under the real name (the temporary file is removed on error).

use super::attention::AttentionOutput;
use super::sink::{Sink, SinkError, SinkInput, SinkItem, SinkReport, ViewFilter};
use super::ViewFrame;
use crate::remap::{Image, PixelKind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Snapshot views kept waiting for their frame's attention output: two frames' worth
/// until the stage's view is known (from its first output), then only that view's.
const PENDING: usize = 16;

/// The view `image` (the one `out` was computed on) in colour with `out` drawn on it:
/// each event's extent (θ ± extent, φ ± extent) as a red outline, the attention point as a
/// green cross. Positions come from the view's grid ([`AttentionOutput::grid`]); an event
/// outside it is not drawn.
pub fn draw_attention(image: &Image, out: &AttentionOutput) -> Image {
    let (w, h) = (image.width, image.height);
    let mut rgb = vec![0u8; w * h * 3];
    let ch = image.kind.channels();
    for (px, dst) in image.data.chunks_exact(ch).zip(rgb.chunks_exact_mut(3)) {
        let g = px.get(ch / 2).copied().unwrap_or(0);
        let c = if ch == 3 {
            [px[0], px[1], px[2]]
        } else {
            [g; 3]
        };
        dst.copy_from_slice(&c);
    }
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if y < 0 || y >= h as i64 || w == 0 {
            return;
        }
        // Columns are azimuths: wrap around.
        let x = x.rem_euclid(w as i64) as usize;
        let i = (y as usize * w + x) * 3;
        if let Some(p) = rgb.get_mut(i..i + 3) {
            p.copy_from_slice(&c);
        }
    };
    let grid = &out.grid;
    let red = [255, 40, 40];
    for e in &out.events {
        let corners = [
            grid.position_of(e.theta - e.extent_theta, e.phi - e.extent_phi),
            grid.position_of(e.theta + e.extent_theta, e.phi + e.extent_phi),
        ];
        let centre = grid.position_of(e.theta, e.phi);
        let (Some((cx, cy)), [lo, hi]) = (centre, corners) else {
            continue;
        };
        // Rows of the extent (clamped to the grid when an edge falls outside it).
        let ya = lo.map_or(cy, |p| p.1).floor() as i64;
        let yb = hi.map_or(cy, |p| p.1).ceil() as i64;
        // Columns: the half-extent in columns either side of the centre.
        let half = (e.extent_phi / grid.dphi()).max(1.0);
        let (xa, xb) = ((cx - half).floor() as i64, (cx + half).ceil() as i64);
        let (ya, yb) = (ya.min(cy as i64 - 1), yb.max(cy as i64 + 1));
        for x in xa..=xb {
            put(x, ya, red);
            put(x, yb, red);
        }
        for y in ya..=yb {
            put(xa, y, red);
            put(xb, y, red);
        }
    }
    if let Some(p) = &out.attention {
        if let Some((x, y)) = grid.position_of(p.theta, p.phi) {
            let (x, y) = (x as i64, y as i64);
            for d in -6..=6 {
                put(x + d, y, [40, 255, 40]);
                put(x, y + d, [40, 255, 40]);
            }
        }
    }
    Image {
        data: rgb.into(),
        width: w,
        height: h,
        kind: PixelKind::Rgb8,
    }
}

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
    attention: bool,
    pending: Vec<Arc<ViewFrame>>,
    /// The view the stage runs on, once its first output came.
    attention_view: Option<Arc<str>>,
    drawn: u64,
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
            attention: true,
            pending: Vec::with_capacity(PENDING),
            attention_view: None,
            drawn: 0,
        }
    }

    /// Whether to draw the attention stage's output on its view (default yes, when the
    /// pipeline runs the stage).
    pub fn attention(mut self, draw: bool) -> PngSink {
        self.attention = draw;
        self
    }

    fn draw(&mut self, out: &AttentionOutput) -> Result<(), SinkError> {
        if self.attention_view.as_deref() != Some(&*out.view) {
            self.attention_view = Some(out.view.clone());
            self.pending.retain(|v| v.view == out.view);
        }
        let Some(i) = self
            .pending
            .iter()
            .position(|v| v.sequence == out.sequence && v.view == out.view)
        else {
            return Ok(());
        };
        let view = self.pending.swap_remove(i);
        // Older snapshots never got theirs (the stage failed on them): let them go.
        self.pending.retain(|v| v.sequence > out.sequence);
        let img = draw_attention(&view.image, out);
        let path = self
            .dir
            .join(format!("attention-{}-{:06}.png", view.view, view.sequence));
        save_png(&img, &path).map_err(|e| SinkError::Other(crate::error::Chain(&e).to_string()))?;
        self.drawn += 1;
        Ok(())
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
        let input = SinkInput::views(self.views.clone(), 64);
        if self.attention {
            input.with_attention()
        } else {
            input
        }
    }

    fn open(&mut self, _stream: &crate::frame::StreamInfo) -> Result<(), SinkError> {
        std::fs::create_dir_all(&self.dir).map_err(|source| SinkError::Io {
            path: self.dir.clone(),
            op: "create the snapshot directory",
            source,
        })
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        let view = match item {
            SinkItem::View(view) => view,
            SinkItem::Attention(out) => return self.draw(&out),
            _ => return Ok(()),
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
        if self.attention_view.as_ref().is_none_or(|a| *a == view.view) && self.attention {
            if self.pending.len() >= PENDING {
                self.pending.remove(0);
            }
            self.pending.push(view.clone());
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
        self.pending.clear();
        let drawn = if self.drawn > 0 {
            format!(
                " and {} with the attention stage's output drawn",
                self.drawn
            )
        } else {
            String::new()
        };
        Ok(SinkReport {
            kept: self.written + self.drawn,
            summary: format!(
                "wrote {} PNG views{drawn} to {}",
                self.written,
                self.dir.display()
            ),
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
            data: vec![0u8; 5].into(),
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
