//! The recovery figure: zero random blocks of a copy of a recording and count the frames
//! the reader still returns against the frames the damage touched (`fovea recording
//! damage`, and the tests). Touches only the copy it is given.

use super::{FrameLocation, RecordError, RecordingReader};
use crate::frame::FramePool;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::collections::HashMap;
use std::os::unix::fs::FileExt;
use std::path::Path;

/// What one damage trial found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct DamageTrial {
    /// The seed of the block positions.
    pub seed: u64,
    /// Offsets of the zeroed blocks.
    pub blocks: Vec<u64>,
    /// Block size, bytes.
    pub block_size: u64,
    /// Frames in the intact recording.
    pub frames: u64,
    /// Frames the damage touched: a zeroed byte in the frame's own message, or in its
    /// chunk when the chunk is compressed (one bad byte spoils the whole compressed chunk),
    /// or in the header of its uncompressed chunk.
    pub touched: u64,
    /// Frames read back with their CRC intact.
    pub recovered: u64,
    /// Frames read back from a chunk whose CRC failed (flagged `crc_failed`).
    pub recovered_flagged: u64,
    /// Touched frames that were lost.
    pub lost_touched: u64,
    /// Frames lost although the damage did not touch them: what a perfect reader loses
    /// is 0.
    pub lost_untouched: u64,
}

type Key = (usize, u64, u64);

fn frames_of(path: &Path) -> Result<Vec<(Key, FrameLocation, bool)>, RecordError> {
    let mut reader = RecordingReader::open(path)?;
    let pool = FramePool::new(2);
    let mut out = Vec::new();
    while let Some(f) = reader.next_frame(&pool)? {
        let key = (f.stream, f.frame.sequence, f.frame.timestamp_ns);
        out.push((key, f.location, f.crc_failed));
    }
    Ok(out)
}

fn overlaps(r: &std::ops::Range<u64>, blocks: &[u64], size: u64) -> bool {
    blocks
        .iter()
        .any(|&b| b < r.end && r.start < b.saturating_add(size))
}

/// Copy `original` to `scratch`, zero `blocks` random `block_size`-aligned blocks of the
/// copy (seeded), read both and count. `scratch` is overwritten.
pub fn damage_trial(
    original: &Path,
    scratch: &Path,
    blocks: usize,
    block_size: u64,
    seed: u64,
) -> Result<DamageTrial, RecordError> {
    let io = |path: &Path, op| {
        let path = path.to_path_buf();
        move |source| RecordError::Io { path, op, source }
    };
    let intact = frames_of(original)?;
    std::fs::copy(original, scratch).map_err(io(scratch, "copy the recording to"))?;
    let len = std::fs::metadata(scratch)
        .map_err(io(scratch, "stat"))?
        .len();
    let size = block_size.max(1);
    let slots = len.div_ceil(size).max(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut offsets: Vec<u64> = (0..blocks)
        .map(|_| rng.random_range(0..slots) * size)
        .collect();
    offsets.sort_unstable();
    offsets.dedup();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(scratch)
        .map_err(io(scratch, "open"))?;
    for &b in &offsets {
        let n = size.min(len.saturating_sub(b)) as usize;
        file.write_all_at(&vec![0u8; n], b)
            .map_err(io(scratch, "write"))?;
    }
    drop(file);
    let mut got: HashMap<Key, bool> = HashMap::new();
    // A damaged copy may no longer open at all (its magic zeroed): nothing recovered.
    if let Ok(read) = frames_of(scratch) {
        for (k, _, flagged) in read {
            got.insert(k, flagged);
        }
    }
    let mut t = DamageTrial {
        seed,
        blocks: offsets.clone(),
        block_size: size,
        frames: intact.len() as u64,
        touched: 0,
        recovered: 0,
        recovered_flagged: 0,
        lost_touched: 0,
        lost_untouched: 0,
    };
    for (key, loc, _) in &intact {
        let touched = match &loc.message {
            Some(m) => {
                let chunk_head = loc.record.start..loc.record.start + 64;
                overlaps(m, &offsets, size)
                    || (*m != loc.record && overlaps(&chunk_head, &offsets, size))
            }
            None => overlaps(&loc.record, &offsets, size),
        };
        t.touched += u64::from(touched);
        match got.get(key) {
            Some(false) => t.recovered += 1,
            Some(true) => t.recovered_flagged += 1,
            None if touched => t.lost_touched += 1,
            None => t.lost_untouched += 1,
        }
    }
    Ok(t)
}
