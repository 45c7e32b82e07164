//! Embed the driver in a program: replay the bundled recording through the default views,
//! take the fovea view as it arrives, print the statistics.
//!
//! `cargo run --example subscribe` (from the repository root).

use fovea::calib::Calibration;
use fovea::pipeline::{Event, Pipeline, Status};
use fovea::source::replay::Pacing;
use fovea::source::{OpenOptions, SourceSpec};
use std::time::Duration;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let source: SourceSpec = "replay:recordings/sim-waf-checkerboard-640x480.mcap".parse()?;
    // Paced like the camera that recorded it (as fast as possible, the queue would drop
    // frames the way a slow consumer of a live camera does).
    let mut options = OpenOptions::default();
    options.replay.pacing = Pacing::RealTime;
    let pipeline = Pipeline::builder()
        .source(source, options)
        .calibration(Calibration::load("calib/example-waf.ron".as_ref())?)
        .start()?;
    let fovea = pipeline.subscribe(Some(&["fovea"]), 4);
    while let Some(event) = fovea.recv_timeout(Duration::from_secs(5)) {
        match event {
            Event::Frame(view) => println!(
                "{} #{}: {}×{}, {:.2} ms after capture",
                view.view,
                view.sequence,
                view.image.width,
                view.image.height,
                view.latency_ns as f64 / 1e6
            ),
            Event::Status(Status::Stopped) => break,
            Event::Status(status) => println!("status: {status:?}"),
            // Only with `.attention(…)` on the builder, to subscribers of "attention".
            Event::Attention(_) => {}
        }
    }
    let stats = pipeline.stop();
    println!("{}", stats.line());
    // A failed sink or a panicked pipeline thread makes the run an error.
    stats.result()?;
    Ok(())
}
