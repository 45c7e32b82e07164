//! The `fovea` command: parses arguments and hands over to the `cli` module.
#![warn(clippy::unwrap_used)]
use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    // Before anything else: this process may be a libcamera camera's worker (started by a
    // `libcamera:` source in another fovea process); then it serves that and exits.
    fovea::source::libcamera::run_worker_if_requested();
    cli::main()
}
