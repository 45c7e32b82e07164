//! Where a RON error is: the one helper every RON file of the crate (calibrations,
//! scenes) uses to report a position.
//!
//! RON's own errors carry the position of a syntax or type error. A value that parses but
//! is invalid (a folding polynomial, an fps of 1e-20) is found by its field name in the
//! text: [`field_position`] returns the line and column where `field:` (or `field(`, for
//! an enum variant written as a field) is first written outside a comment.
//!
//! Text only, no I/O: the loaders read their files through [`crate::io::read_text_limited`]
//! and hand the text here.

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
}
