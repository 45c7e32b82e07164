//! Recordings: record → replay is byte-identical; a recording cut anywhere in its last
//! chunk still opens and yields every frame of the complete chunks; flushing bounds what a
//! crash loses; corrupt and foreign files are errors, not panics.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use fovea::frame::{Frame, FramePool, PixelFormat};
use fovea::record::{
    record_from, Compression, Limit, ReadEnd, Recorder, RecorderOptions, RecordingReader, RunEnd,
};
use fovea::source::pattern::{PatternSource, PatternSpec};
use fovea::source::replay::{Pacing, ReplayOptions, ReplaySource};
use fovea::source::{FrameSource, SourceError};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

struct Owned {
    sequence: u64,
    timestamp_ns: u64,
    arrival_unix_ns: u64,
    format: fovea::frame::FrameFormat,
    bytes: Vec<u8>,
}

impl From<&Frame> for Owned {
    fn from(f: &Frame) -> Owned {
        Owned {
            sequence: f.sequence,
            timestamp_ns: f.timestamp_ns,
            arrival_unix_ns: f.arrival_unix_ns,
            format: f.format,
            bytes: f.bytes().to_vec(),
        }
    }
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("record_roundtrip");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn pattern(spec: &str) -> PatternSource {
    PatternSource::new(spec.parse::<PatternSpec>().unwrap()).unwrap()
}

/// Frames the pattern source makes, kept for comparison, and the recording of them.
fn record(spec: &str, frames: u64, path: &Path, options: RecorderOptions) -> Vec<Owned> {
    let mut expect_src = pattern(spec);
    let pool = FramePool::new(2);
    let expect: Vec<Owned> = (0..frames)
        .map(|_| Owned::from(&expect_src.next_frame(&pool, Duration::ZERO).unwrap()))
        .collect();
    let mut src = pattern(spec);
    let run = record_from(
        &mut src,
        path,
        options,
        Limit::Frames(frames),
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(run.frames, frames);
    assert_eq!(run.end, RunEnd::Limit);
    expect
}

fn read_all(path: &Path) -> (Vec<Owned>, RecordingReader) {
    let mut r = RecordingReader::open(path).unwrap();
    let pool = FramePool::new(2);
    let mut out = Vec::new();
    while let Some(rec) = r.next_frame(&pool).unwrap() {
        assert_eq!(rec.stream, 0);
        out.push(Owned::from(&rec.frame));
    }
    (out, r)
}

fn assert_same(got: &[Owned], want: &[Owned]) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.sequence, w.sequence, "frame {i}");
        assert_eq!(g.timestamp_ns, w.timestamp_ns, "frame {i}");
        assert_eq!(g.arrival_unix_ns, w.arrival_unix_ns, "frame {i}");
        assert_eq!(g.format, w.format, "frame {i}");
        assert!(g.bytes == w.bytes, "frame {i}: bytes differ");
    }
}

#[test]
fn record_then_replay_is_byte_identical_for_every_format() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        for pixel in PixelFormat::ALL {
            let spec = format!("{}:48x32@30:drop=7", pixel.fourcc().to_string().trim_end());
            let path = tmp(&format!("rt-{pixel}-{compression:?}.mcap").replace(' ', "_"));
            let options = RecorderOptions {
                compression,
                ..RecorderOptions::default()
            };
            let want = record(&spec, 40, &path, options);
            let (got, reader) = read_all(&path);
            assert_same(&got, &want);
            assert_eq!(reader.end(), Some(&ReadEnd::Complete));
            let (info, topic) = reader.stream_info(0).unwrap();
            assert_eq!(topic, "/cam0/image");
            assert_eq!(info.format, want[0].format);
            assert_eq!(info.interval.map(|i| i.denominator), Some(30));
            assert!(info.device.starts_with("pattern:"));

            // Through the FrameSource interface too.
            let mut replay = ReplaySource::open(&path, ReplayOptions::default()).unwrap();
            assert_eq!(replay.stream().format, want[0].format);
            let pool = FramePool::new(2);
            let mut got = Vec::new();
            loop {
                match replay.next_frame(&pool, Duration::from_secs(1)) {
                    Ok(f) => got.push(Owned::from(&f)),
                    Err(SourceError::EndOfStream { .. }) => break,
                    Err(e) => panic!("{e}"),
                }
            }
            assert_same(&got, &want);
            // drop=7 leaves a gap after every 7th frame: 40 frames → 5 gaps.
            assert_eq!(replay.stats().dropped, 5);
            std::fs::remove_file(&path).unwrap();
        }
    }
}

/// Top-level records of an MCAP file: (offset, opcode, total length).
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= bytes.len() {
        let op = bytes[i];
        let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        out.push((i, op, 9 + len));
        if op == 0x02 {
            break;
        }
        i += 9 + len;
    }
    out
}

#[test]
fn a_recording_cut_anywhere_in_its_last_chunk_yields_every_complete_frame() {
    let path = tmp("cut-src.mcap");
    // 10 fps, flush every second → chunks of ~10 frames.
    let want = record("YUYV:32x16@10", 35, &path, RecorderOptions::default());
    let bytes = std::fs::read(&path).unwrap();
    let recs = records(&bytes);
    let chunks: Vec<_> = recs.iter().filter(|r| r.1 == 0x06).collect();
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let &&(last_start, _, last_len) = chunks.last().unwrap();
    let last_end = last_start + last_len;
    // Frames in complete chunks before the last one.
    let complete_before = {
        let cut = tmp("cut-probe.mcap");
        std::fs::write(&cut, &bytes[..last_start]).unwrap();
        let (got, r) = read_all(&cut);
        assert_eq!(
            r.end(),
            Some(&ReadEnd::NoFooter {
                offset: last_start as u64
            })
        );
        got.len()
    };
    assert!(complete_before > 0 && complete_before < want.len());
    // One file, truncated further and further (truncation only shortens).
    let cut_path = tmp("cut.mcap");
    std::fs::write(&cut_path, &bytes[..last_end]).unwrap();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&cut_path)
        .unwrap();
    for cut in (last_start..=last_end).rev() {
        file.set_len(cut as u64).unwrap();
        let (got, r) = read_all(&cut_path);
        let expect = if cut == last_end {
            want.len()
        } else {
            complete_before
        };
        assert_eq!(got.len(), expect, "cut at {cut}");
        assert_same(&got, &want[..expect]);
        match r.end().unwrap() {
            ReadEnd::NoFooter { offset } => assert_eq!(*offset as usize, cut),
            ReadEnd::Truncated {
                offset, available, ..
            } => {
                assert_eq!(*offset as usize, last_start, "cut at {cut}");
                assert_eq!(*available as usize, cut - last_start);
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
}

#[test]
fn a_killed_recorder_loses_at_most_a_second() {
    // The writer is alive while we copy its file: as if the process died right then.
    let path = tmp("live.mcap");
    let copy = tmp("live-copy.mcap");
    let spec: PatternSpec = "GREY:32x16@30".parse().unwrap();
    let mut src = PatternSource::new(spec).unwrap();
    let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let id = rec.add_stream(src.stream()).unwrap();
    let pool = FramePool::new(2);
    for n in 1..=100u64 {
        let f = src.next_frame(&pool, Duration::ZERO).unwrap();
        let newest_ns = f.arrival_unix_ns;
        rec.write_frame(id, &f).unwrap();
        std::fs::copy(rec.file_being_written(), &copy).unwrap();
        let (got, r) = read_all(&copy);
        assert!(!matches!(r.end(), Some(ReadEnd::Complete)));
        // Every frame older than one second (plus one frame interval) survives.
        let lost_ns = got
            .last()
            .map_or(u64::MAX, |g| newest_ns - g.arrival_unix_ns);
        if n > 31 {
            assert!(
                lost_ns <= 1_000_000_000 + 33_333_334,
                "after {n} frames lost {lost_ns} ns"
            );
        }
        assert!(got.len() as u64 <= n);
    }
    rec.finish().unwrap();
    let (got, r) = read_all(&path);
    assert_eq!(got.len(), 100);
    assert_eq!(r.end(), Some(&ReadEnd::Complete));
}

#[test]
fn a_corrupt_chunk_is_skipped_and_the_rest_read() {
    let path = tmp("corrupt.mcap");
    let want = record("RGB3:16x8@10", 30, &path, RecorderOptions::default());
    let clean = std::fs::read(&path).unwrap();
    let chunks: Vec<_> = records(&clean)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .collect();
    // The clean file with one byte in the middle of chunk `k` flipped, read back.
    let read_with_chunk_corrupted = |k: usize| {
        let (start, _, len) = chunks[k];
        let mut bytes = clean.clone();
        bytes[start + len / 2] ^= 0x55;
        std::fs::write(&path, &bytes).unwrap();
        read_all(&path)
    };
    // The first chunk holds only the schema and channel records: losing it loses nothing,
    // since the stream's Metadata record (outside chunks) names the channel too.
    let (got, r) = read_with_chunk_corrupted(0);
    assert_eq!(r.skipped_chunks(), 1);
    assert_same(&got, &want);
    // A chunk of frames: those frames are lost, the others read.
    let (got, r) = read_with_chunk_corrupted(1);
    assert_eq!(r.skipped_chunks(), 1);
    assert!(!got.is_empty() && got.len() < want.len());
    // What survives is exactly the frames of the other chunks.
    let lost = want.len() - got.len();
    assert_same(&got, &want[lost..]);
}

#[test]
fn garbage_and_foreign_files_are_errors_not_panics() {
    let path = tmp("garbage.mcap");
    for content in [
        &b""[..],
        b"\x89MCA",
        b"not an mcap file at all",
        &[0u8; 100],
    ] {
        std::fs::write(&path, content).unwrap();
        assert!(RecordingReader::open(&path).is_err());
        assert!(ReplaySource::open(&path, ReplayOptions::default()).is_err());
    }
    // Magic then nonsense: opens, reads nothing, says where it stopped.
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.extend_from_slice(&[
        0x06, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f, 1, 2, 3,
    ]);
    std::fs::write(&path, &bytes).unwrap();
    let (got, r) = read_all(&path);
    assert!(got.is_empty());
    assert!(matches!(
        r.end(),
        Some(ReadEnd::Truncated { offset: 8, .. })
    ));
    assert!(ReplaySource::open(&path, ReplayOptions::default()).is_err());
    assert!(RecordingReader::open(Path::new("/nonexistent/x.mcap")).is_err());
}

#[test]
fn looping_replay_continues_the_sequence() {
    let path = tmp("loop.mcap");
    let want = record("UYVY:16x8@20", 5, &path, RecorderOptions::default());
    let mut replay = ReplaySource::open(
        &path,
        ReplayOptions {
            looping: true,
            pacing: Pacing::AsFastAsPossible,
            stream: None,
        },
    )
    .unwrap();
    let pool = FramePool::new(2);
    let got: Vec<Owned> = (0..12)
        .map(|_| Owned::from(&replay.next_frame(&pool, Duration::from_secs(1)).unwrap()))
        .collect();
    assert_same(&got[..5], &want);
    for (i, g) in got.iter().enumerate() {
        assert_eq!(g.sequence, i as u64);
        assert_eq!(g.timestamp_ns, want[0].timestamp_ns + i as u64 * 50_000_000);
        assert!(g.bytes == want[i % 5].bytes);
    }
    assert_eq!(replay.stats().dropped, 0);
}

#[test]
fn paced_replay_never_blocks_past_its_timeout() {
    let path = tmp("paced.mcap");
    record("GREY:16x8@1", 3, &path, RecorderOptions::default());
    // 1 fps in real time: asking with a zero timeout must return at once with Timeout,
    // then deliver the held frame once asked with enough time.
    let mut replay = ReplaySource::open(
        &path,
        ReplayOptions {
            pacing: Pacing::RealTime,
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    let pool = FramePool::new(2);
    let first = replay.next_frame(&pool, Duration::ZERO).unwrap();
    assert_eq!(first.sequence, 0);
    assert!(matches!(
        replay.next_frame(&pool, Duration::ZERO),
        Err(SourceError::Timeout { .. })
    ));
    let second = replay.next_frame(&pool, Duration::from_secs(5)).unwrap();
    assert_eq!(second.sequence, 1);
}

#[test]
fn a_paced_replay_interrupted_by_timeouts_loses_no_frame() {
    // 50 fps: the next frame is read 10 ms after a delivery and due 20 ms after it; timeouts
    // of 0–3 ms interrupt both waits (before the read and before the frame is due) over and
    // over, and every frame still comes, once, in order.
    let path = tmp("paced-timeouts.mcap");
    let want = record("GREY:16x8@50", 6, &path, RecorderOptions::default());
    let mut replay = ReplaySource::open(
        &path,
        ReplayOptions {
            pacing: Pacing::FixedRate(50.0),
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    let pool = FramePool::new(2);
    let mut got = Vec::new();
    let mut timeouts = 0;
    for i in 0..10_000u64 {
        match replay.next_frame(&pool, Duration::from_millis(i % 4)) {
            Ok(f) => got.push(Owned::from(&f)),
            Err(SourceError::Timeout { .. }) => timeouts += 1,
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) => panic!("{e}"),
        }
    }
    assert_same(&got, &want);
    assert!(timeouts > 0, "the timeouts never interrupted a wait");
    assert_eq!(replay.stats().timeouts, timeouts);
}

#[test]
fn two_streams_in_one_file() {
    let path = tmp("two.mcap");
    let mut a = pattern("YUYV:16x8@10");
    let mut b = pattern("MJPG:32x16@5");
    let mut info_b = b.stream().clone();
    info_b.name = "cam1".into();
    let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let ia = rec.add_stream(a.stream()).unwrap();
    let ib = rec.add_stream(&info_b).unwrap();
    assert!(rec.add_stream(a.stream()).is_err(), "same name twice");
    let pool = FramePool::new(4);
    for _ in 0..6 {
        rec.write_frame(ia, &a.next_frame(&pool, Duration::ZERO).unwrap())
            .unwrap();
        rec.write_frame(ib, &b.next_frame(&pool, Duration::ZERO).unwrap())
            .unwrap();
    }
    // A frame of the wrong format is refused.
    let wrong = b.next_frame(&pool, Duration::ZERO).unwrap();
    assert!(rec.write_frame(ia, &wrong).is_err());
    rec.finish().unwrap();
    let stats = fovea::record::scan(&path, |_| {}).unwrap();
    assert_eq!(stats.streams.len(), 2);
    assert_eq!(stats.streams[0].frames, 6);
    assert_eq!(stats.streams[1].frames, 6);
    assert_eq!(stats.streams[1].topic, "/cam1/image");
    assert_eq!(
        stats.streams[1].info.format.fourcc,
        PixelFormat::Mjpeg.fourcc()
    );
    let replay = ReplaySource::open(
        &path,
        ReplayOptions {
            stream: Some("cam1".into()),
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    assert_eq!(replay.stream().name, "cam1");
    let err = ReplaySource::open(
        &path,
        ReplayOptions {
            stream: Some("cam9".into()),
            ..ReplayOptions::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("cam0, cam1"), "{err}");
}

#[test]
fn flipped_bytes_anywhere_never_panic() {
    let path = tmp("flip-src.mcap");
    record("MJPG:32x16@10", 25, &path, RecorderOptions::default());
    let clean = std::fs::read(&path).unwrap();
    let flipped = tmp("flip.mcap");
    for i in (0..clean.len()).step_by(13) {
        let mut bytes = clean.clone();
        bytes[i] ^= 0xA5;
        std::fs::write(&flipped, &bytes).unwrap();
        if let Ok(mut r) = RecordingReader::open(&flipped) {
            let pool = FramePool::new(2);
            let mut n = 0;
            while let Ok(Some(_)) = r.next_frame(&pool) {
                n += 1;
                assert!(n <= 25, "flip at {i}: more frames than recorded");
            }
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
    #[test]
    fn arbitrary_records_after_the_magic_never_panic(
        body in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..400),
        opcode in 0u8..0x11,
        len in 0u64..500,
    ) {
        let path = tmp(&format!("arb-{}.mcap", std::process::id()));
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.push(opcode);
        bytes.extend_from_slice(&len.to_le_bytes());
        bytes.extend_from_slice(&body);
        std::fs::write(&path, &bytes).unwrap();
        let mut r = RecordingReader::open(&path).unwrap();
        let pool = FramePool::new(2);
        while let Ok(Some(_)) = r.next_frame(&pool) {}
        proptest::prop_assert!(r.end().is_some());
    }
}
