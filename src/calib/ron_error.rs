//! Where a RON error is: the one helper every RON file of the crate (calibrations,
//! scenes) uses to report a position.
//!
//! RON's own errors carry the position of a syntax or type error. A value that parses but
//! is invalid (a folding polynomial, an fps of 1e-20) is found by its field name in the
//! text: [`field_position`] returns the line and column where `field:` (or `field(`, for
//! an enum variant written as a field) is first written outside a comment.
//!
//! Text only: no I/O, apart from [`read_to_string_limited`], which reads a file with a
//! size limit before it is parsed.

use std::io::Read;
use std::path::Path;

/// Largest RON file (calibration, scene) read, bytes: far above any real file, small
/// enough that `/dev/zero` or a wrong path to a video cannot exhaust memory.
pub const MAX_RON_FILE_BYTES: u64 = 4 << 20;

/// `(line, column, message)` of a RON parse error, 1-based.
pub fn parse_error_position(e: &ron::error::SpannedError) -> (usize, usize, String) {
    (e.position.line, e.position.col, e.code.to_string())
}

/// Line and column (1-based, columns in characters) where `field:` or `field(` is first
/// written in `text` as a whole word outside a `//` comment; `None` when it is not (a
/// defaulted field).
pub fn field_position(text: &str, field: &str) -> Option<(usize, usize)> {
    if field.is_empty() {
        return None;
    }
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    for (n, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let mut from = 0;
        while let Some(k) = code[from..].find(field) {
            let at = from + k;
            let before = code[..at].chars().next_back();
            let after = code[at + field.len()..].trim_start();
            if !before.is_some_and(ident) && (after.starts_with(':') || after.starts_with('(')) {
                return Some((n + 1, code[..at].chars().count() + 1));
            }
            from = at + field.len();
        }
    }
    None
}

/// Read a text file of at most `limit` bytes; a larger file is an `InvalidData` error
/// that says so (before more than `limit + 1` bytes are read).
pub fn read_to_string_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    let file = std::fs::File::open(path)?;
    let mut text = String::new();
    file.take(limit + 1).read_to_string(&mut text)?;
    if text.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {limit}-byte limit for a RON file"),
        ));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_whole_words_outside_comments() {
        let text = "Scene(\n  // fps: in a comment\n  sensor: (width: 4, fps: 2.0),\n  Calibration(\"x\")\n)";
        assert_eq!(field_position(text, "fps"), Some((3, 22)));
        assert_eq!(field_position(text, "sensor"), Some((3, 3)));
        assert_eq!(field_position(text, "Calibration"), Some((4, 3)));
        // `width` inside `bandwidth:` is not the field.
        assert_eq!(
            field_position("bandwidth: 3, width: 2", "width"),
            Some((1, 15))
        );
        assert_eq!(field_position(text, "missing"), None);
        assert_eq!(field_position(text, ""), None);
    }

    #[test]
    fn a_file_over_the_limit_is_refused() {
        let path = std::env::temp_dir().join(format!("fovea-ron-limit-{}.ron", std::process::id()));
        std::fs::write(&path, "x".repeat(100)).unwrap();
        assert!(read_to_string_limited(&path, 100).is_ok());
        let e = read_to_string_limited(&path, 99).unwrap_err();
        assert!(e.to_string().contains("99-byte limit"), "{e}");
        std::fs::remove_file(&path).ok();
    }
}
