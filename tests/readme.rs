//! The README quotes `fovea paper`: the quote must be what the command prints now; and the
//! Python it shows for a client's scheduler slices is the function the Python test runs.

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

#[test]
fn readme_shows_the_python_slice_advice_the_test_runs() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let script = std::fs::read_to_string(repo("tests/python/zenoh_sub.py")).unwrap();
    let i = script
        .find("def shorten_zenoh_slices")
        .expect("the function in the test subscriber");
    let j = script[i..].find("\n\n\n").map_or(script.len(), |j| i + j);
    assert!(
        readme.contains(&script[i..j]),
        "README.md's shorten_zenoh_slices differs from tests/python/zenoh_sub.py's"
    );
}
