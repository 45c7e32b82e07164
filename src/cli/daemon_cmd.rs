//! `fovea daemon`: the service (library [`fovea::daemon`]); this file parses the
//! arguments, sets up the log and hands over.

use anyhow::Result;
use clap::Args;
use fovea::daemon::{self, Daemon, Signals, SourceOverride};
use std::path::PathBuf;
use tracing::Level;
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{fmt, reload};

#[derive(Debug, Args)]
pub struct DaemonArgs {
    /// The config file (RON; systemd/fovea.ron is a commented example).
    #[arg(long, default_value = daemon::DEFAULT_CONFIG)]
    config: PathBuf,
    /// Replace a camera's source (replay:FILE.mcap, sim:SCENE.ron, …): SPEC when the config
    /// has one camera, CAMERA=SPEC otherwise; repeatable. Kept across reloads.
    #[arg(long, value_parser = parse_override)]
    source: Vec<SourceOverride>,
    /// Check the config and every file it names, print what it would run and exit (0:
    /// valid); starts nothing. For use before `systemctl reload fovea`.
    #[arg(long)]
    check: bool,
}

fn parse_override(s: &str) -> Result<SourceOverride, String> {
    s.parse()
}

/// Whether stderr is the journal's stream: `$JOURNAL_STREAM` (`DEV:INODE`, set by systemd)
/// names the file stderr is.
fn stderr_is_journal() -> bool {
    use std::os::unix::fs::MetadataExt;
    let Some(value) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    let Some((dev, ino)) = value.to_str().and_then(|v| v.split_once(':')) else {
        return false;
    };
    let (Ok(dev), Ok(ino)) = (dev.parse::<u64>(), ino.parse::<u64>()) else {
        return false;
    };
    std::fs::metadata("/proc/self/fd/2").is_ok_and(|m| m.dev() == dev && m.ino() == ino)
}

/// Log lines for the journal's stream: `<PRIORITY>message` (sd-daemon(3)); the journal
/// adds the time, the unit and the process.
struct JournalFormat;

impl<S, N> FormatEvent<S, N> for JournalFormat
where
    S: tracing::Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let priority = match *event.metadata().level() {
            Level::ERROR => 3,
            Level::WARN => 4,
            Level::INFO => 6,
            Level::DEBUG | Level::TRACE => 7,
        };
        write!(writer, "<{priority}>")?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

type LevelHandle = reload::Handle<LevelFilter, tracing_subscriber::Registry>;

/// The log: the journal's format under systemd, else timestamped lines on stderr; the
/// level reloadable.
fn init_logging(level: Level) -> Option<LevelHandle> {
    let (filter, handle) = reload::Layer::new(LevelFilter::from_level(level));
    let registry = tracing_subscriber::registry().with(filter);
    let result = if stderr_is_journal() {
        registry
            .with(
                fmt::layer()
                    .with_writer(std::io::stderr)
                    .with_ansi(false)
                    .event_format(JournalFormat),
            )
            .try_init()
    } else {
        registry
            .with(
                fmt::layer()
                    .with_writer(std::io::stderr)
                    .with_ansi(false)
                    .with_target(false),
            )
            .try_init()
    };
    result.ok().map(|()| handle)
}

pub fn run(args: DaemonArgs) -> Result<()> {
    let checked = daemon::check(&args.config, &args.source)?;
    if args.check {
        let mut out = format!(
            "{}: valid: {} camera(s)\n",
            args.config.display(),
            checked.cameras.len()
        );
        for cam in &checked.cameras {
            let c = &cam.config;
            out.push_str(&format!(
                "  {}: {} · calibration {} · {} views ({}) · {}\n",
                c.name,
                c.source,
                c.calibration.display(),
                cam.views.views.len(),
                cam.views
                    .views
                    .iter()
                    .map(|v| v.name())
                    .collect::<Vec<_>>()
                    .join(", "),
                match &c.record {
                    Some(r) => format!(
                        "recording to {} ({} MiB / {} s segments, {} MiB budget)",
                        r.dir.display(),
                        r.segment_mb,
                        r.segment_s,
                        r.budget_mb
                    ),
                    None => "no recording".into(),
                }
            ));
        }
        return super::print_out(&out);
    }
    let handle = init_logging(checked.log_level());
    // Before any camera starts, so a SIGTERM during start-up is a clean stop too.
    let signals = Signals::install()?;
    let mut d = Daemon::new(checked, args.source);
    if let Some(handle) = handle {
        d.on_log_level(move |level| {
            if let Err(e) = handle.modify(|f| *f = LevelFilter::from_level(level)) {
                tracing::warn!("cannot change the log level: {e}");
            }
        });
    }
    d.run(&signals)?;
    Ok(())
}
