//! `fovea recording info | export`.

use super::{print_json, print_out, table};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use fovea::frame::{Decoder, FramePool, PixelFormat, PixelKind};
use fovea::record::{scan, ReadEnd, RecordingReader};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum RecordingCommand {
    /// Streams, formats, frames, duration and sequence gaps of a recording (reads every
    /// frame, so it works on files a crash cut short).
    Info(InfoArgs),
    /// Write frames as PNG images.
    Export(ExportArgs),
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The MCAP file.
    file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The MCAP file.
    file: PathBuf,
    /// Directory for the PNG files (created if missing).
    #[arg(long)]
    out_dir: PathBuf,
    /// Export every Nth frame of each stream.
    #[arg(long, default_value_t = 1)]
    every: u64,
    /// Only this stream (by name).
    #[arg(long)]
    stream: Option<String>,
    /// Write 8-bit greyscale instead of RGB.
    #[arg(long)]
    gray: bool,
}

pub fn run(cmd: RecordingCommand) -> Result<()> {
    match cmd {
        RecordingCommand::Info(a) => info(a),
        RecordingCommand::Export(a) => export(a),
    }
}

fn bytes_bar(path: &Path) -> ProgressBar {
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    ProgressBar::new(len).with_style(
        ProgressStyle::with_template("{bar:40} {bytes}/{total_bytes} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

fn info(args: InfoArgs) -> Result<()> {
    let bar = bytes_bar(&args.file);
    let stats = scan(&args.file, |pos| bar.set_position(pos))
        .with_context(|| format!("reading {}", args.file.display()))?;
    bar.finish_and_clear();
    if args.json {
        return print_json(&stats);
    }
    let mut out = format!(
        "{}: {} bytes, {} stream(s), {}\n",
        args.file.display(),
        stats.file_bytes,
        stats.streams.len(),
        stats.end
    );
    if stats.skipped_chunks > 0 || stats.skipped_messages > 0 {
        out.push_str(&format!(
            "skipped {} corrupt chunk(s), {} undecodable message(s)\n",
            stats.skipped_chunks, stats.skipped_messages
        ));
    }
    let mut rows = vec![[
        "topic",
        "format",
        "frames",
        "duration_s",
        "fps",
        "gaps",
        "device",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect::<Vec<_>>()];
    for s in &stats.streams {
        let d = s.duration_s();
        let fps = if d > 0.0 && s.frames > 1 {
            format!("{:.3}", (s.frames - 1) as f64 / d)
        } else {
            "-".into()
        };
        rows.push(vec![
            s.topic.clone(),
            s.info.format.to_string(),
            s.frames.to_string(),
            format!("{d:.3}"),
            fps,
            s.gaps.to_string(),
            s.info.device.clone(),
        ]);
    }
    out.push_str(&table(&rows));
    print_out(&out)
}

fn export(args: ExportArgs) -> Result<()> {
    let every = args.every.max(1);
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let mut reader = RecordingReader::open(&args.file)
        .with_context(|| format!("opening {}", args.file.display()))?;
    let pool = FramePool::new(2);
    let mut decoder = Decoder::new();
    let mut pixels = Vec::new();
    let mut counts: Vec<u64> = Vec::new();
    let (mut written, mut corrupt) = (0u64, 0u64);
    let bar = bytes_bar(&args.file);
    while let Some(rec) = reader.next_frame(&pool)? {
        bar.set_position(reader.position());
        let Some((info, _)) = reader.stream_info(rec.stream) else {
            continue;
        };
        if args.stream.as_ref().is_some_and(|s| *s != info.name) {
            continue;
        }
        if counts.len() <= rec.stream {
            counts.resize(rec.stream + 1, 0);
        }
        let n = counts[rec.stream];
        counts[rec.stream] += 1;
        if n % every != 0 {
            continue;
        }
        let f = &rec.frame;
        let grey_source = matches!(
            f.format.fourcc.pixel_format(),
            Some(PixelFormat::Grey | PixelFormat::Y16)
        );
        let out = if args.gray || grey_source {
            PixelKind::Gray8
        } else {
            PixelKind::Rgb8
        };
        pixels.resize(out.len(f.format.width, f.format.height), 0);
        if let Err(e) = decoder.decode_into(&f.format, f.bytes(), out, &mut pixels) {
            corrupt += 1;
            tracing::warn!("{} frame {}: {e}", info.name, f.sequence);
            continue;
        }
        let path = args
            .out_dir
            .join(format!("{}_{:08}.png", info.name, f.sequence));
        write_png(&path, f.format.width, f.format.height, out, &pixels)?;
        written += 1;
    }
    bar.finish_and_clear();
    let end = reader.end().cloned().unwrap_or(ReadEnd::Complete);
    print_out(&format!(
        "wrote {written} PNG file(s) to {}{}; recording {end}\n",
        args.out_dir.display(),
        if corrupt > 0 {
            format!(", skipped {corrupt} undecodable frame(s)")
        } else {
            String::new()
        }
    ))
}

fn write_png(path: &Path, w: u32, h: u32, out: PixelKind, pixels: &[u8]) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(match out {
        PixelKind::Gray8 => png::ColorType::Grayscale,
        PixelKind::Rgb8 => png::ColorType::Rgb,
    });
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    writer
        .write_image_data(pixels)
        .with_context(|| format!("writing {}", path.display()))?;
    writer
        .finish()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
