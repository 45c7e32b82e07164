//! Current OpenCV (`opencv-python-headless`) on the same maps: the jobs are raw files in a
//! scratch directory described by `jobs.json`, timed by `benches/opencv_remap.py`, which is
//! compiled into this binary and written beside them (no path into the source tree).

use super::accuracy::{BenchError, CvRecord, Label};
use crate::remap::{Image, PixelKind};
use serde::Serialize;
use std::path::PathBuf;

/// The timing script (see its docstring).
const SCRIPT: &str = include_str!("../../benches/opencv_remap.py");

/// One remap for the script.
#[derive(Debug, Serialize)]
struct Job {
    id: usize,
    size: String,
    view: String,
    kind: PixelKind,
    in_w: usize,
    in_h: usize,
    channels: usize,
    out_w: usize,
    out_h: usize,
    fill: u8,
    input: String,
    mapx: String,
    mapy: String,
    ours_f32: String,
    min_time_s: f64,
}

/// The jobs collected during a run, their files in a scratch directory removed on drop.
pub(super) struct Jobs {
    python: PathBuf,
    dir: PathBuf,
    jobs: Vec<Job>,
}

impl Jobs {
    pub(super) fn new(python: PathBuf) -> Jobs {
        let dir = std::env::temp_dir().join(format!("fovea-bench-{}", std::process::id()));
        Jobs {
            python,
            dir,
            jobs: Vec::new(),
        }
    }

    fn write(&self, name: &str, bytes: &[u8]) -> Result<(), BenchError> {
        let path = self.dir.join(name);
        std::fs::write(&path, bytes).map_err(|source| BenchError::Io {
            what: "writing",
            path,
            source,
        })
    }

    pub(super) fn add(
        &mut self,
        label: &Label<'_>,
        img: &Image,
        maps: (&[f32], &[f32]),
        ours: &Image,
        fill: [u8; 3],
        min_time: f64,
    ) -> Result<(), BenchError> {
        std::fs::create_dir_all(&self.dir).map_err(|source| BenchError::Io {
            what: "creating",
            path: self.dir.clone(),
            source,
        })?;
        let id = self.jobs.len();
        let name = |s: &str| format!("{id}-{s}.raw");
        let f32_bytes = |m: &[f32]| m.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
        self.write(&name("in"), &img.data)?;
        self.write(&name("mx"), &f32_bytes(maps.0))?;
        self.write(&name("my"), &f32_bytes(maps.1))?;
        self.write(&name("ours"), &ours.data)?;
        self.jobs.push(Job {
            id,
            size: label.size.into(),
            view: label.view.into(),
            kind: img.kind,
            in_w: img.width,
            in_h: img.height,
            channels: img.kind.channels(),
            out_w: label.out_w,
            out_h: label.out_h,
            fill: fill[0],
            input: name("in"),
            mapx: name("mx"),
            mapy: name("my"),
            ours_f32: name("ours"),
            min_time_s: min_time,
        });
        Ok(())
    }

    /// Run the script on every job; its records.
    pub(super) fn run(&self) -> Result<Vec<CvRecord>, BenchError> {
        if self.jobs.is_empty() {
            return Ok(Vec::new());
        }
        let script = self.dir.join("opencv_remap.py");
        self.write("opencv_remap.py", SCRIPT.as_bytes())?;
        let jobs = serde_json::to_vec(&self.jobs).map_err(|e| BenchError::Python(e.to_string()))?;
        self.write("jobs.json", &jobs)?;
        let out = std::process::Command::new(&self.python)
            .arg(&script)
            .arg(&self.dir)
            .output()
            .map_err(|source| BenchError::Io {
                what: "running",
                path: self.python.clone(),
                source,
            })?;
        if !out.status.success() {
            return Err(BenchError::Python(format!(
                "{} {} exited with {}: {}",
                self.python.display(),
                script.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        serde_json::from_slice(&out.stdout)
            .map_err(|e| BenchError::Python(format!("parsing the script's JSON: {e}")))
    }
}

impl Drop for Jobs {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
