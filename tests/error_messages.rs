//! Every cause printed once: no `thiserror` variant may repeat its source in its message.
//!
//! A variant with a `#[source]`/`#[from]` field (or a field named `source`, which thiserror
//! takes as the source) already hands the cause to whoever walks the chain (anyhow's
//! `{:#}`, `fovea::error::Chain`); putting `{source}` (or `{0}`) in its `#[error("…")]`
//! too prints the cause twice: "cannot read calibration x: No such file or directory (os
//! error 2): No such file or directory (os error 2)". This test reads the crate's sources
//! and finds such variants.

use std::path::{Path, PathBuf};

/// Variants known to repeat their source, in modules whose owners fix them; new ones are
/// errors. (File, message) pairs; remove an entry when its variant is fixed.
const KNOWN: &[(&str, &str)] = &[
    ("src/source/mod.rs", "{device}: {op}: {source}"),
    ("src/view/mod.rs", "view '{view}': {source}"),
    ("src/sim/scene.rs", "{path}: {source}"),
    (
        "src/pipeline/mod.rs",
        "pipeline: cannot start the {what} thread: {source}",
    ),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text of an `#[error(…)]` attribute starting at `start` (up to its closing `)]`).
fn attribute(text: &str, start: usize) -> &str {
    let rest = &text[start..];
    let end = rest.find(")]\n").map_or(rest.len(), |i| i + 2);
    &rest[..end]
}

/// The variant after an attribute: up to the next `#[error(` or the end of the enum.
fn variant_body(text: &str, from: usize) -> &str {
    let rest = &text[from..];
    let end = [rest.find("#[error("), rest.find("\n}\n")]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(rest.len());
    &rest[..end]
}

/// The name of the variant's source field: `source` (named, or any field marked
/// `#[source]`/`#[from]`), or `0` for a tuple variant's marked field.
fn source_field(body: &str) -> Option<String> {
    for marker in ["#[source]", "#[from]"] {
        if let Some(i) = body.find(marker) {
            let after = body[i + marker.len()..].trim_start();
            let name: String = after
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            // `#[from] std::io::Error` in a tuple: no `name:` follows.
            let next = after[name.len()..].trim_start();
            let named = next.starts_with(':') && !next.starts_with("::");
            return Some(if named { name } else { "0".into() });
        }
    }
    body.lines()
        .any(|l| l.trim_start().starts_with("source:"))
        .then(|| "source".into())
}

#[test]
fn no_error_message_repeats_its_source() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    let mut found = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let rel = file.strip_prefix(root).unwrap().display().to_string();
        for (start, _) in text.match_indices("#[error(") {
            let attr = attribute(&text, start);
            if attr.contains("transparent") {
                continue;
            }
            let Some(field) = source_field(variant_body(&text, start + attr.len())) else {
                continue;
            };
            if attr.contains(&format!("{{{field}}}")) || attr.contains(&format!("{{{field}:")) {
                let known = KNOWN.iter().any(|(f, msg)| *f == rel && attr.contains(msg));
                if !known {
                    found.push(format!("{rel}: {attr}"));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "these variants print their source in their message and again as source(): drop \
         the source from the message (callers that need the whole text use \
         fovea::error::Chain):\n{}",
        found.join("\n")
    );
}

#[test]
fn the_scanner_finds_a_repeated_source() {
    // The check above must be able to fail: the pattern it looks for, in three spellings.
    let samples = [
        "#[error(\"{path}: {source}\")]\n    Io {\n        path: PathBuf,\n        #[source]\n        source: std::io::Error,\n    },\n}\n",
        "#[error(\"cannot read: {0}\")]\n    Io(#[from] std::io::Error),\n}\n",
        "#[error(\"{what}: {source}\")]\n    Thread {\n        what: &'static str,\n        source: std::io::Error,\n    },\n}\n",
    ];
    for text in samples {
        let attr = attribute(text, 0);
        let field = source_field(variant_body(text, attr.len())).expect(text);
        assert!(
            attr.contains(&format!("{{{field}}}")),
            "{text}: field {field}"
        );
    }
    let fine = "#[error(\"cannot read {}\", path.display())]\n    Io {\n        #[source]\n        source: std::io::Error,\n    },\n}\n";
    let attr = attribute(fine, 0);
    let field = source_field(variant_body(fine, attr.len())).unwrap();
    assert!(!attr.contains(&format!("{{{field}}}")));
}
