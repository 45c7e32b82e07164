//! A crate that depends on fovea with `default-features = false` compiles none of the
//! command line's dependencies (Cargo.toml, feature `cli`).
//!
//! Asked of cargo itself (`cargo tree`, no build): the normal dependencies of fovea
//! without default features must not contain a crate only the `fovea` command uses.

use std::collections::BTreeSet;
use std::process::Command;

/// The crates only the command line uses. A dependency added for the CLI belongs here.
const CLI_ONLY: &[&str] = &[
    "clap",
    "anyhow",
    "plotters",
    "indicatif",
    "ctrlc",
    "tracing-subscriber",
    "png",
];

/// The packages in fovea's normal-dependency tree with these cargo feature flags.
fn tree(flags: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--offline", "--manifest-path"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
        .args(["-e", "normal", "--prefix", "none", "--format", "{p}"])
        .args(flags)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree {flags:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn the_library_alone_pulls_no_command_line_crate() {
    let lib = tree(&["--no-default-features"]);
    assert!(
        lib.contains("fovea") && lib.contains("mcap"),
        "not fovea's tree: {lib:?}"
    );
    let leaked: Vec<&&str> = CLI_ONLY.iter().filter(|c| lib.contains(**c)).collect();
    assert!(
        leaked.is_empty(),
        "fovea with default-features = false depends on {leaked:?}: make them optional \
         behind the `cli` feature (run `cargo tree --no-default-features -e normal -i NAME` \
         to see who pulls them in)"
    );
}

#[test]
fn the_command_line_list_is_what_the_cli_feature_adds() {
    // Every crate of the list is really in the default (CLI) tree, so a renamed or removed
    // dependency does not leave the check above testing nothing.
    let full = tree(&[]);
    for c in CLI_ONLY {
        assert!(
            full.contains(*c),
            "{c} is not a dependency of the default build: update CLI_ONLY"
        );
    }
}
