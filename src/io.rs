//! Bounded reads of the text files fovea is given: calibrations, view sets, capture
//! settings, scenes.
//!
//! A path from a user may name anything: `/dev/zero`, a FIFO, a multi-gigabyte log. Every
//! config and calibration loader reads through [`read_text_limited`], which stops at a
//! documented limit instead of growing a buffer until the machine runs out of memory.
//! The limit is checked against the file's size before anything is read where the size
//! is known (regular files), and enforced while reading where it is not (devices, pipes).
//!
//! This module sits at the bottom of the crate: it depends on nothing else in it, so any
//! loader may use it without creating a cycle.

use std::io::Read;
use std::path::{Path, PathBuf};

/// The limit for configuration and calibration files: 4 MiB, far above any real one (the
/// bundled calibration is under 1 KiB, the largest scene under 4 KiB).
pub const TEXT_FILE_LIMIT: u64 = 4 << 20;

/// Why a text file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is larger than the limit.
    #[error(
        "{} is larger than {limit} bytes, the limit for this kind of file: is it the right \
         file?",
        path.display()
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The limit, bytes.
        limit: u64,
    },
    /// The file is not UTF-8 text.
    #[error(
        "{} is not UTF-8 text (invalid byte at offset {offset}): is it the right file?",
        path.display()
    )]
    NotText {
        /// The file.
        path: PathBuf,
        /// Byte offset of the first invalid sequence.
        offset: usize,
    },
}

impl ReadError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            ReadError::Io { path, .. }
            | ReadError::TooLarge { path, .. }
            | ReadError::NotText { path, .. } => path,
        }
    }
}

/// Read a whole UTF-8 text file of at most `limit` bytes.
///
/// Never allocates more than `limit + 1` bytes, whatever `path` names (a device such as
/// `/dev/zero`, a pipe, a file that grows while it is read).
///
/// ```
/// use fovea::io::{read_text_limited, ReadError, TEXT_FILE_LIMIT};
///
/// let text = read_text_limited("calib/example-waf.ron".as_ref(), TEXT_FILE_LIMIT)?;
/// assert!(text.contains("Calibration"));
/// // A device that never ends is refused at the limit, not read until memory runs out.
/// let err = read_text_limited("/dev/zero".as_ref(), 1024).unwrap_err();
/// assert!(matches!(err, ReadError::TooLarge { limit: 1024, .. }));
/// # Ok::<(), ReadError>(())
/// ```
pub fn read_text_limited(path: &Path, limit: u64) -> Result<String, ReadError> {
    let io = |source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    };
    let too_large = || ReadError::TooLarge {
        path: path.to_path_buf(),
        limit,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if meta.is_file() && meta.len() > limit {
        return Err(too_large());
    }
    // The size of a regular file sizes the buffer (capped by the limit); anything else
    // grows it as it is read, up to one byte past the limit.
    let capacity = if meta.is_file() {
        meta.len().min(limit)
    } else {
        0
    };
    let mut bytes = Vec::with_capacity(usize::try_from(capacity).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_large());
    }
    String::from_utf8(bytes).map_err(|e| ReadError::NotText {
        path: path.to_path_buf(),
        offset: e.utf8_error().valid_up_to(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn reads_a_file_within_the_limit() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all("Calibration(é)".as_bytes()).unwrap();
        let text = read_text_limited(f.path(), 15).unwrap();
        assert_eq!(text, "Calibration(é)");
    }

    #[test]
    fn a_regular_file_over_the_limit_is_refused_before_reading() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(&[b'x'; 100]).unwrap();
        let err = read_text_limited(f.path(), 99).unwrap_err();
        assert!(
            matches!(err, ReadError::TooLarge { limit: 99, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("larger than 99 bytes"), "{err}");
        assert_eq!(read_text_limited(f.path(), 100).unwrap().len(), 100);
    }

    #[test]
    fn an_endless_device_stops_at_the_limit() {
        let err = read_text_limited(Path::new("/dev/zero"), 4096).unwrap_err();
        assert!(
            matches!(err, ReadError::TooLarge { limit: 4096, .. }),
            "{err}"
        );
    }

    #[test]
    fn binary_data_is_not_text() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(b"abc\xff\xfe").unwrap();
        let err = read_text_limited(f.path(), 100).unwrap_err();
        assert!(matches!(err, ReadError::NotText { offset: 3, .. }), "{err}");
    }

    #[test]
    fn a_missing_file_names_the_path_and_keeps_the_cause_as_source() {
        let err = read_text_limited(Path::new("/nonexistent/fovea.ron"), 100).unwrap_err();
        let text = err.to_string();
        assert_eq!(text, "cannot read /nonexistent/fovea.ron");
        let cause = std::error::Error::source(&err).unwrap().to_string();
        assert!(cause.contains("No such file"), "{cause}");
    }
}
