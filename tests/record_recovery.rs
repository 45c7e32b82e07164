//! Nothing recorded is lost (issue 16 items 1–3): the reader recovers every frame a
//! damaged file still holds, writes are exclusive, and a failing write is reported with
//! what the file holds.
//!
//! The figures printed here (frames recovered after N random 4 KiB zero blocks against
//! frames the damage touched) are those of `fovea recording damage`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use fovea::frame::FramePool;
use fovea::record::{
    damage_trial, record_from, Compression, Limit, RecordError, Recorder, RecorderOptions,
    RecordingReader,
};
use fovea::source::pattern::{PatternSource, PatternSpec};
use fovea::source::FrameSource;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("record_recovery");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// 3,000 frames of a 64×48 GREY pattern at 30 fps: a flush (and chunk) per second, so
/// about 100 chunks of 30 frames, as in the cases.
fn recording(name: &str, compression: Compression) -> PathBuf {
    let path = tmp(name);
    let mut src = PatternSource::new("GREY:64x48@30".parse::<PatternSpec>().unwrap()).unwrap();
    let run = record_from(
        &mut src,
        &path,
        RecorderOptions {
            compression,
            sync: false,
            ..RecorderOptions::default()
        },
        Limit::Frames(3000),
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(run.frames, 3000);
    path
}

/// Sequence numbers read, and how many came flagged `crc_failed`.
fn read(path: &Path) -> (Vec<u64>, u64, RecordingReader) {
    let mut r = RecordingReader::open(path).unwrap();
    let pool = FramePool::new(2);
    let (mut seqs, mut flagged) = (Vec::new(), 0);
    while let Some(f) = r.next_frame(&pool).unwrap() {
        seqs.push(f.frame.sequence);
        flagged += u64::from(f.crc_failed);
    }
    (seqs, flagged, r)
}

/// Top-level records: (offset, opcode, whole length).
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        out.push((i, bytes[i], 9 + len));
        if bytes[i] == 0x02 {
            break;
        }
        i += 9 + len;
    }
    out
}

/// The same file without its summary and footer (as a killed recorder leaves it), so the
/// reader has no chunk index and must resynchronise by scanning.
fn without_summary(path: &Path, name: &str) -> PathBuf {
    let bytes = std::fs::read(path).unwrap();
    let data_end = records(&bytes)
        .iter()
        .find(|r| r.1 == 0x0F)
        .map(|r| r.0)
        .unwrap();
    let out = tmp(name);
    std::fs::write(&out, &bytes[..data_end]).unwrap();
    out
}

#[test]
fn a_flipped_bit_in_any_chunk_length_loses_no_frame() {
    // Issue 16 item 3: one bit flip in a chunk's length field left 63 of 3,000 frames.
    let clean = recording("lenflip.mcap", Compression::Zstd);
    let no_index = without_summary(&clean, "lenflip-noindex.mcap");
    for path in [&clean, &no_index] {
        let bytes = std::fs::read(path).unwrap();
        let chunks: Vec<_> = records(&bytes)
            .into_iter()
            .filter(|r| r.1 == 0x06)
            .collect();
        assert!(chunks.len() > 50, "{} chunks", chunks.len());
        let damaged = tmp("lenflip-damaged.mcap");
        for (k, &(at, _, _)) in chunks.iter().enumerate().step_by(7) {
            for bit in [0, 5, 17, 33, 62] {
                let mut b = bytes.clone();
                b[at + 1 + bit / 8] ^= 1 << (bit % 8);
                std::fs::write(&damaged, &b).unwrap();
                let (seqs, flagged, r) = read(&damaged);
                assert!(
                    seqs.iter().copied().eq(0..3000),
                    "{}: chunk {k} at {at}, bit {bit}: {} frames; damage {:?}",
                    path.display(),
                    seqs.len(),
                    r.damage()
                );
                assert_eq!(flagged, 0);
                assert!(!r.damage().is_empty(), "the repair is reported");
            }
        }
    }
}

fn figure(path: &Path, label: &str) {
    let scratch = tmp(&format!("{label}-scratch.mcap"));
    eprintln!(
        "{label}: blocks  frames  touched  recovered (flagged)  lost_untouched; mean of 8 seeds"
    );
    for blocks in [1, 4, 16] {
        let (mut touched, mut got, mut flagged, mut frames) = (0, 0, 0, 0);
        for seed in 0..8 {
            let t = damage_trial(path, &scratch, blocks, 4096, seed).unwrap();
            assert_eq!(
                t.lost_untouched, 0,
                "{label}: {blocks} block(s), seed {seed}: untouched frames lost: {t:?}"
            );
            assert_eq!(t.recovered + t.recovered_flagged + t.lost_touched, t.frames);
            touched += t.touched;
            got += t.recovered + t.recovered_flagged;
            flagged += t.recovered_flagged;
            frames += t.frames;
        }
        eprintln!(
            "{label}: {blocks:>6}  {:>12}  {:>7}  {:>9} ({})  0",
            frames / 8,
            touched / 8,
            got / 8,
            flagged / 8
        );
        assert!(
            got >= frames - touched,
            "{label}: {got} < {frames} - {touched}"
        );
    }
}

#[test]
fn zeroed_blocks_lose_only_the_frames_they_touch() {
    // Issue 16 item 3: one zeroed 4 KiB block left 125 of 3,000 frames.
    let zstd = recording("zero-zstd.mcap", Compression::Zstd);
    figure(&zstd, "zstd");
    figure(
        &without_summary(&zstd, "zero-zstd-noindex.mcap"),
        "zstd, no index",
    );
    let none = recording("zero-none.mcap", Compression::None);
    figure(&none, "uncompressed");
    figure(
        &without_summary(&none, "zero-none-noindex.mcap"),
        "uncompressed, no index",
    );
}

#[test]
fn an_uncompressed_chunk_whose_crc_fails_keeps_its_frames_flagged() {
    // Issue 16 item 3: with --compression none one flipped pixel bit lost a whole chunk.
    let path = recording("crc.mcap", Compression::None);
    let mut bytes = std::fs::read(&path).unwrap();
    let chunks: Vec<_> = records(&bytes)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .collect();
    let (at, _, len) = chunks[chunks.len() / 2];
    // The middle of the chunk is pixel data of one of its ~30 frames.
    bytes[at + len / 2] ^= 0x10;
    let damaged = tmp("crc-damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let (seqs, flagged, r) = read(&damaged);
    assert!(seqs.iter().copied().eq(0..3000), "{} frames", seqs.len());
    assert!((20..=40).contains(&flagged), "{flagged} flagged");
    assert_eq!(r.crc_failed_chunks(), 1);
    assert_eq!(r.skipped_chunks(), 0);
    let stats = fovea::record::scan(&damaged, |_| {}).unwrap();
    assert_eq!(stats.streams[0].crc_failed, flagged);
    assert_eq!(stats.streams[0].frames, 3000);
}

#[test]
fn a_second_recorder_on_the_same_path_fails_at_once_and_the_old_file_survives_until_finish() {
    let path = tmp("exclusive.mcap");
    let _ = std::fs::remove_file(&path);
    std::fs::write(&path, b"the previous recording").unwrap();
    let mut src = PatternSource::new("GREY:16x8@30".parse::<PatternSpec>().unwrap()).unwrap();
    let pool = FramePool::new(2);
    let mut a = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let id = a.add_stream(src.stream()).unwrap();
    for _ in 0..5 {
        a.write_frame(id, &src.next_frame(&pool, Duration::ZERO).unwrap())
            .unwrap();
    }
    let err = Recorder::create(&path, RecorderOptions::default()).unwrap_err();
    assert!(matches!(err, RecordError::Busy { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    // Until A finishes, the path still holds what was there.
    assert_eq!(std::fs::read(&path).unwrap(), b"the previous recording");
    assert!(a.file_being_written().exists());
    let part = a.file_being_written().to_path_buf();
    a.finish().unwrap();
    assert!(!part.exists());
    let (seqs, _, _) = read(&path);
    assert_eq!(seqs.len(), 5);
    // The lock is gone with A: a new recorder may start, and one that writes nothing and
    // is dropped leaves the finished file alone.
    let b = Recorder::create(&path, RecorderOptions::default()).unwrap();
    drop(b);
    assert_eq!(read(&path).0.len(), 5);
    let dir = path.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("exclusive.mcap") && n != "exclusive.mcap")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn recording_onto_its_own_input_is_refused_by_path_symlink_and_hard_link() {
    let input = recording("own-input.mcap", Compression::Zstd);
    let link = tmp("own-input-symlink.mcap");
    let hard = tmp("own-input-hardlink.mcap");
    let _ = std::fs::remove_file(&link);
    let _ = std::fs::remove_file(&hard);
    std::os::unix::fs::symlink(&input, &link).unwrap();
    std::fs::hard_link(&input, &hard).unwrap();
    let dotted = input
        .parent()
        .unwrap()
        .join("../record_recovery/own-input.mcap");
    for out in [&input, &link, &hard, &dotted] {
        let err = fovea::record::ensure_not_input(out, &input).unwrap_err();
        assert!(matches!(err, RecordError::OwnInput { .. }), "{err:?}");
    }
    fovea::record::ensure_not_input(&tmp("elsewhere.mcap"), &input).unwrap();
}
