//! The README quotes `fovea paper`: the quote must be what the command prints now.

mod common;
use common::*;

#[test]
fn readme_quotes_the_current_paper_figures() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let (begin, end) = ("<!-- fovea paper: begin -->", "<!-- fovea paper: end -->");
    let i = readme.find(begin).expect("README has the begin marker") + begin.len();
    let j = readme.find(end).expect("README has the end marker");
    let quoted = readme[i..j]
        .trim()
        .trim_start_matches("```text")
        .trim_end_matches("```")
        .trim();
    let out = fovea().arg("paper").ok_stdout();
    let printed = String::from_utf8(out).unwrap();
    assert_eq!(
        quoted,
        printed.trim(),
        "README.md's `fovea paper` block is stale: run scripts/update-readme.sh"
    );
}
