//! Printing an error with its causes, each once.
//!
//! fovea's error types follow one rule: a variant that wraps another error keeps it as its
//! `source()` and does not repeat it in its own message, so a printer that walks the chain
//! (anyhow's `{:#}`, [`Chain`]) prints every cause exactly once. Code that turns an error
//! into a string (a status event's `reason`, a log line) uses [`Chain`] rather than
//! `to_string()`, which gives the outermost message alone.
//!
//! This module sits at the bottom of the crate and depends on nothing else in it.

use std::error::Error;
use std::fmt;

/// Displays an error and every cause in its `source()` chain, joined by `": "` (the same
/// text as anyhow's `{:#}`).
///
/// ```
/// use fovea::error::Chain;
/// use fovea::io::read_text_limited;
///
/// let err = read_text_limited("/nonexistent/calib.ron".as_ref(), 1024).unwrap_err();
/// assert_eq!(err.to_string(), "cannot read /nonexistent/calib.ron");
/// assert_eq!(
///     Chain(&err).to_string(),
///     "cannot read /nonexistent/calib.ron: No such file or directory (os error 2)"
/// );
/// ```
#[derive(Clone, Copy)]
pub struct Chain<'a>(pub &'a (dyn Error + 'static));

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(c) = cause {
            write!(f, ": {c}")?;
            cause = c.source();
        }
        Ok(())
    }
}

impl fmt::Debug for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer")]
    struct Outer(#[source] Middle);

    #[derive(Debug, thiserror::Error)]
    #[error("middle")]
    struct Middle(#[source] std::io::Error);

    #[test]
    fn every_cause_once_in_order() {
        let err = Outer(Middle(std::io::Error::other("inner")));
        assert_eq!(Chain(&err).to_string(), "outer: middle: inner");
        assert_eq!(format!("{:?}", Chain(&err)), "outer: middle: inner");
    }

    #[test]
    fn an_error_without_a_source_is_its_message() {
        let err = std::io::Error::other("alone");
        assert_eq!(Chain(&err).to_string(), "alone");
    }
}
