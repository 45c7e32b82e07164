//! `fovea recording info | export | damage`.

use super::{print_json, print_out, table};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use fovea::frame::{Decoder, FramePool, PixelFormat, PixelKind};
use fovea::record::{damage_trial, safe_file_name, scan, ReadEnd, RecordingReader};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum RecordingCommand {
    /// Streams, formats, frames, duration and sequence gaps of a recording (reads every
    /// frame, so it works on files a crash cut short).
    Info(InfoArgs),
    /// Write frames as PNG images (and the attention stream, if recorded, as JSON lines:
    /// `STREAM_attention.jsonl`).
    Export(ExportArgs),
    /// The recovery figure: zero random blocks of a copy of a recording and count the
    /// frames still read against the frames the damage touched (the file itself is not
    /// changed).
    Damage(DamageArgs),
}

#[derive(Debug, Args)]
pub struct DamageArgs {
    /// The MCAP file (only read).
    file: PathBuf,
    /// Blocks to zero per trial.
    #[arg(long, default_value_t = 1)]
    blocks: usize,
    /// Block size, bytes.
    #[arg(long, default_value_t = 4096)]
    block_size: u64,
    /// Trials (seeds SEED, SEED+1, …).
    #[arg(long, default_value_t = 10)]
    trials: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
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
        RecordingCommand::Damage(a) => damage(a),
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
    if stats.skipped_chunks > 0 || stats.skipped_messages > 0 || stats.crc_failed_chunks > 0 {
        out.push_str(&format!(
            "lost {} corrupt chunk(s); kept the well-framed frames of {} chunk(s) whose CRC \
             fails (column crc_failed); skipped {} undecodable message(s)\n",
            stats.skipped_chunks, stats.crc_failed_chunks, stats.skipped_messages
        ));
    }
    for d in &stats.damage {
        out.push_str(&format!(
            "damage at byte {}: {}; {}\n",
            d.offset,
            d.reason,
            match d.resumed_at {
                Some(r) => format!("read on from byte {r}"),
                None => "nothing readable after it".into(),
            }
        ));
    }
    let mut rows = vec![super::header(&[
        "topic",
        "format",
        "frames",
        "duration_s",
        "fps",
        "gaps",
        "crc_failed",
        "device",
    ])];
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
            s.crc_failed.to_string(),
            s.info.device.clone(),
        ]);
    }
    out.push_str(&table(&rows));
    for j in &stats.json_channels {
        out.push_str(&format!(
            "{}: {} message(s) of {} (JSON)\n",
            j.topic, j.messages, j.schema
        ));
    }
    print_out(&out)
}

/// Where `recording export` writes a JSON channel: `/cam/attention` → `cam_attention.jsonl`.
fn jsonl_name(topic: &str) -> String {
    let parts: Vec<&str> = topic.split('/').filter(|p| !p.is_empty()).collect();
    format!("{}.jsonl", safe_file_name(&parts.join("_")))
}

/// The stream a JSON channel belongs to (`/cam/attention` → `cam`).
fn json_stream(topic: &str) -> &str {
    topic
        .trim_start_matches('/')
        .split('/')
        .next()
        .unwrap_or("")
}

fn export(args: ExportArgs) -> Result<()> {
    let every = args.every.max(1);
    let mut reader = RecordingReader::open(&args.file)
        .with_context(|| format!("opening {}", args.file.display()))?;
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let pool = FramePool::new(2);
    let mut decoder = Decoder::new();
    let mut pixels = Vec::new();
    let mut counts: Vec<u64> = Vec::new();
    let (mut written, mut corrupt) = (0u64, 0u64);
    let bar = bytes_bar(&args.file);
    reader.keep_json(true);
    let mut jsonl: Vec<Option<(PathBuf, std::io::BufWriter<std::fs::File>, u64)>> = Vec::new();
    let mut write_json = |reader: &mut RecordingReader| -> Result<()> {
        for m in reader.take_json() {
            let Some(ch) = reader.json_channels().get(m.channel) else {
                continue;
            };
            if args
                .stream
                .as_ref()
                .is_some_and(|s| s != json_stream(&ch.topic))
            {
                continue;
            }
            if jsonl.len() <= m.channel {
                jsonl.resize_with(m.channel + 1, || None);
            }
            let slot = &mut jsonl[m.channel];
            if slot.is_none() {
                let path = args.out_dir.join(jsonl_name(&ch.topic));
                let file = std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?;
                *slot = Some((path, std::io::BufWriter::new(file), 0));
            }
            if let Some((path, w, n)) = slot.as_mut() {
                use std::io::Write;
                writeln!(w, "{}", m.json).with_context(|| format!("writing {}", path.display()))?;
                *n += 1;
            }
        }
        Ok(())
    };
    while let Some(rec) = reader.next_frame(&pool)? {
        write_json(&mut reader)?;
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
        if !n.is_multiple_of(every) {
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
        // The reader hands out only frames whose header fits their data and the size limit
        // (`record::check_frame`), so the output can be sized by the header.
        pixels.resize(out.len(f.format.width, f.format.height), 0);
        if let Err(e) = decoder.decode_into(&f.format, f.bytes(), out, &mut pixels) {
            corrupt += 1;
            tracing::warn!("{} frame {}: {e}", info.name, f.sequence);
            continue;
        }
        // Stream names come from the file: never let one name a path outside --out-dir.
        let name = format!("{}_{:08}.png", safe_file_name(&info.name), f.sequence);
        write_png(
            &args.out_dir,
            &name,
            f.format.width,
            f.format.height,
            out,
            &pixels,
        )?;
        written += 1;
    }
    write_json(&mut reader)?;
    bar.finish_and_clear();
    let mut json_note = String::new();
    for (path, mut w, n) in jsonl.into_iter().flatten() {
        use std::io::Write;
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        json_note.push_str(&format!(", {n} attention message(s) to {}", path.display()));
    }
    if let Some(want) = &args.stream {
        let names: Vec<&str> = (0..reader.stream_count())
            .filter_map(|i| reader.stream_info(i).map(|(s, _)| s.name.as_str()))
            .collect();
        if !names.contains(&want.as_str()) {
            bail!(
                "{}: no stream '{want}'; the streams are: {}",
                args.file.display(),
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            );
        }
    }
    let end = reader.end().cloned().unwrap_or(ReadEnd::Complete);
    print_out(&format!(
        "wrote {written} PNG file(s) to {}{json_note}{}; recording {end}\n",
        args.out_dir.display(),
        if corrupt > 0 {
            format!(", skipped {corrupt} undecodable frame(s)")
        } else {
            String::new()
        }
    ))
}

fn damage(args: DamageArgs) -> Result<()> {
    let dir = tempdir_near(&args.file)?;
    let scratch = dir.join("damaged.mcap");
    let mut trials = Vec::new();
    for t in 0..args.trials.max(1) {
        let seed = args.seed.wrapping_add(t);
        trials.push(
            damage_trial(&args.file, &scratch, args.blocks, args.block_size, seed)
                .with_context(|| format!("damage trial {seed} on {}", args.file.display()))?,
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    if args.json {
        return print_json(&trials);
    }
    let mut rows = vec![super::header(&[
        "seed",
        "frames",
        "touched",
        "recovered",
        "flagged",
        "lost_touched",
        "lost_untouched",
    ])];
    for t in &trials {
        rows.push(
            [
                t.seed,
                t.frames,
                t.touched,
                t.recovered,
                t.recovered_flagged,
                t.lost_touched,
                t.lost_untouched,
            ]
            .iter()
            .map(|v| v.to_string())
            .collect(),
        );
    }
    let sum = |f: fn(&fovea::record::DamageTrial) -> u64| trials.iter().map(f).sum::<u64>();
    print_out(&format!(
        "{}: {} trial(s), {} zeroed block(s) of {} bytes each\n{}\
         total: {} of {} frames read back ({} flagged crc_failed); the damage touched {}; \
         {} untouched frame(s) lost\n",
        args.file.display(),
        trials.len(),
        args.blocks,
        args.block_size,
        table(&rows),
        sum(|t| t.recovered + t.recovered_flagged),
        sum(|t| t.frames),
        sum(|t| t.recovered_flagged),
        sum(|t| t.touched),
        sum(|t| t.lost_untouched),
    ))
}

/// A fresh scratch directory for damaged copies (the system temp dir).
fn tempdir_near(file: &Path) -> Result<PathBuf> {
    let stem = file
        .file_stem()
        .map(|s| safe_file_name(&s.to_string_lossy()))
        .unwrap_or_default();
    let dir = std::env::temp_dir().join(format!("fovea-damage-{}-{stem}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// Write a PNG as `dir/name`, through a temporary name renamed at the end, so a full disk
/// never leaves a truncated image under the real name.
fn write_png(dir: &Path, name: &str, w: u32, h: u32, out: PixelKind, pixels: &[u8]) -> Result<()> {
    let path = dir.join(name);
    let part = dir.join(format!(".{name}.part"));
    let write = || -> Result<()> {
        let file =
            std::fs::File::create(&part).with_context(|| format!("creating {}", part.display()))?;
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
        std::fs::rename(&part, &path).with_context(|| format!("renaming onto {}", path.display()))
    };
    let result = write();
    if result.is_err() {
        let _ = std::fs::remove_file(&part);
    }
    result
}
