//! A sink of your own, and a reload while running: replay the bundled recording, count the
//! fovea views in a sink on its own thread, swap the view set halfway, print the figures.
//!
//! `cargo run --example sink` (from the repository root).

use fovea::calib::Calibration;
use fovea::pipeline::{
    Pipeline, Sink, SinkError, SinkInput, SinkItem, SinkReport, Status, ViewFilter,
};
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use fovea::view::ViewConfig;
use std::time::Duration;

/// Counts the views it is fed and the reloads it hears of.
struct Counter {
    views: u64,
    reloads: u64,
}

impl Sink for Counter {
    fn name(&self) -> &str {
        "counter"
    }
    fn wants(&self) -> SinkInput {
        SinkInput::views(ViewFilter::Only(vec!["fovea".into()]), 8)
    }
    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        match item {
            SinkItem::View(_) => self.views += 1,
            SinkItem::Status(Status::ViewsChanged(_)) => self.reloads += 1,
            _ => {}
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport {
            kept: self.views,
            summary: format!("{} fovea views, {} reloads", self.views, self.reloads),
        })
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let source: SourceSpec = "replay:recordings/sim-waf-checkerboard-640x480.mcap".parse()?;
    let mut options = OpenOptions::default();
    options.replay.pacing = Pacing::RealTime;
    let calib = Calibration::load("calib/example-waf.ron".as_ref())?;
    let pipeline = Pipeline::builder()
        .source(source, options)
        .calibration(calib.clone())
        .sink(Box::new(Counter {
            views: 0,
            reloads: 0,
        }))
        .start()?;
    std::thread::sleep(Duration::from_millis(800));
    // The new LUTs are built here, on this thread; the pipeline swaps them in between two
    // frames. Here: only the fovea and the polar view from now on.
    let mut views = ViewConfig::default();
    views
        .views
        .retain(|v| v.name() == "fovea" || v.name() == "polar");
    let change = pipeline.reconfigure(&calib, &views)?;
    println!("reconfigured: removed {:?}", change.removed);
    pipeline.wait(Duration::from_secs(10));
    let stats = pipeline.stop();
    for sink in &stats.sinks {
        if let Some(report) = &sink.report {
            println!("sink {}: {}", sink.name, report.summary);
        }
    }
    println!("{}", stats.line());
    stats.result()?;
    Ok(())
}
