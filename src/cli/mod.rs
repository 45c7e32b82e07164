//! The command line: clap definitions and dispatch. Every command's work is in the
//! library; this module parses, calls, and prints.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::io::Write;
use std::process::ExitCode;

mod attention_cmd;
mod bench_calibrate;
mod bench_cmd;
mod bench_detect;
#[cfg(feature = "zenoh")]
mod bench_net;
mod bench_pipeline;
mod bench_plot;
mod calibrate_cmd;
mod calibrate_report;
mod camera_args;
#[cfg(feature = "daemon")]
mod daemon_cmd;
mod devices_cmd;
mod flow_cmd;
mod image_io;
mod lens_args;
mod model_cmd;
mod paper_cmd;
mod plot;
mod record_cmd;
mod recording_cmd;
mod run_cmd;
mod sim_cmd;
mod views_cmd;

/// fovea: a driver for wide-angle foveated cameras.
#[derive(Debug, Parser)]
#[command(name = "fovea", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Evaluate, invert and plot the lens models.
    #[command(subcommand)]
    Model(model_cmd::ModelCommand),
    /// Recompute the paper's four model comparisons and print them beside the paper's
    /// figures.
    Paper(paper_cmd::PaperArgs),
    /// The paper's experiments, recomputed from the true geometry.
    #[command(subcommand)]
    Experiment(flow_cmd::ExperimentCommand),
    /// Remap a WAF frame into the AdWAF views (whole, fovea, para-fovea, polar, RF grid).
    Views(views_cmd::ViewsArgs),
    /// A planar target seen through a lens: WAF, LP, FE, PHC, AdWAF, K (paper Fig. 5).
    LensImage(views_cmd::LensImageArgs),
    /// Render the procedural test scene through a calibrated camera (a stand-in frame).
    SynthFrame(views_cmd::SynthFrameArgs),
    /// Benchmarks: what accuracy costs in time.
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// List V4L2 capture devices with their formats, sizes, frame rates and controls.
    Devices(devices_cmd::DevicesArgs),
    /// Record a camera (or a replay or test pattern) into an MCAP file.
    Record(record_cmd::RecordArgs),
    /// Run the driver: capture, views, statistics (default source: the first camera, or the
    /// bundled recording).
    Run(run_cmd::RunArgs),
    /// Render a scene file into a recording, with its ground truth in the metadata.
    Simulate(sim_cmd::SimulateArgs),
    /// Inspect or export MCAP recordings.
    #[command(subcommand)]
    Recording(recording_cmd::RecordingCommand),
    /// Run as a service: the cameras of a config file, systemd notify/watchdog, SIGHUP
    /// reload, rolling recording.
    #[cfg(feature = "daemon")]
    Daemon(daemon_cmd::DaemonArgs),
    /// Calibrate a WAF camera from chessboard views (photos, a recording or a source), or
    /// check a calibration file.
    Calibrate(calibrate_cmd::CalibrateArgs),
}

/// Warnings to stderr; or what `RUST_LOG` asks for (`warn,zenoh_transport=trace`: a default
/// level, then levels by module path, the usual directives without span filters), with the
/// module of each line shown.
fn init_log() {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    let asked = std::env::var("RUST_LOG")
        .ok()
        .filter(|s| !s.trim().is_empty());
    let (filter, bad) = match asked.as_deref().map(str::parse::<Targets>) {
        Some(Ok(t)) => (t, None),
        Some(Err(e)) => (Targets::new().with_default(LevelFilter::WARN), Some(e)),
        None => (Targets::new().with_default(LevelFilter::WARN), None),
    };
    let layer = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(asked.is_some() && bad.is_none())
        .without_time()
        .with_filter(filter);
    let _ = tracing_subscriber::registry().with(layer).try_init();
    if let Some(e) = bad {
        tracing::warn!("RUST_LOG is not a list of level directives ({e}); logging warnings");
    }
}

/// Run the command line; the process's exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // Library warnings (driver adjustments, skipped chunks) go to stderr. The daemon sets
    // up its own log (level from its config, the journal's format under systemd).
    #[cfg(feature = "daemon")]
    let own_log = matches!(cli.command, Command::Daemon(_));
    #[cfg(not(feature = "daemon"))]
    let own_log = false;
    if !own_log {
        init_log();
    }
    let result = match cli.command {
        Command::Model(cmd) => model_cmd::run(cmd),
        Command::Paper(args) => paper_cmd::run(args),
        Command::Experiment(cmd) => flow_cmd::run(cmd),
        Command::Views(args) => views_cmd::run_views(args),
        Command::LensImage(args) => views_cmd::run_lens_image(args),
        Command::SynthFrame(args) => views_cmd::run_synth_frame(args),
        Command::Bench(cmd) => bench_cmd::run(cmd),
        Command::Devices(args) => devices_cmd::run(args),
        Command::Record(args) => record_cmd::run(args),
        Command::Run(args) => run_cmd::run(args),
        Command::Simulate(args) => sim_cmd::run(args),
        Command::Recording(cmd) => recording_cmd::run(cmd),
        #[cfg(feature = "daemon")]
        Command::Daemon(args) => daemon_cmd::run(args),
        Command::Calibrate(args) => calibrate_cmd::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of stdout went away (`fovea … | head`): it wants no more output.
        Err(err) if err.chain().any(|e| e.is::<StdoutClosed>()) => ExitCode::SUCCESS,
        Err(err) => {
            // `{:#}`: every cause once, outermost first (library errors keep their cause as
            // `source()` and do not repeat it in their message).
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// Stdout is a closed pipe. Not an error for the user: [`main`] exits quietly with success.
/// Only [`print_out`] makes it, so a broken pipe elsewhere (a child process, a socket)
/// stays an error.
#[derive(Debug, thiserror::Error)]
#[error("stdout is closed")]
pub(crate) struct StdoutClosed;

/// Write `text` to stdout: every command's output goes through here. A closed pipe becomes
/// [`StdoutClosed`] (a quiet exit), any other failure (`> /dev/full`) an error.
pub(crate) fn print_out(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}

/// Print a value as pretty JSON followed by a newline.
pub(crate) fn print_json<T: serde::Serialize>(value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    print_out(&text)
}

/// A [`table`]'s header row.
pub(crate) fn header(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

/// Format rows as an aligned table: the first row is the header; numeric columns are
/// right-aligned.
pub(crate) fn table(rows: &[Vec<String>]) -> String {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut width = vec![0usize; cols];
    for row in rows {
        for (i, cell) in row.iter().enumerate() {
            width[i] = width[i].max(cell.chars().count());
        }
    }
    // A column is numeric (right-aligned, header included) when every body cell is a number.
    let numeric_col: Vec<bool> = (0..cols)
        .map(|i| {
            rows.iter()
                .skip(1)
                .all(|r| r.get(i).is_some_and(|c| c.parse::<f64>().is_ok()))
        })
        .collect();
    let mut out = String::new();
    for row in rows {
        let mut line = String::new();
        for (i, cell) in row.iter().enumerate() {
            let pad = width[i] - cell.chars().count();
            let numeric = numeric_col[i];
            if i > 0 {
                line.push_str("  ");
            }
            if numeric {
                line.extend(std::iter::repeat_n(' ', pad));
                line.push_str(cell);
            } else {
                line.push_str(cell);
                if i + 1 < row.len() {
                    line.extend(std::iter::repeat_n(' ', pad));
                }
            }
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}
