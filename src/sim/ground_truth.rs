//! The ground truth of a simulated recording: the schema `fovea simulate` writes into the
//! recording's `fovea.ground_truth` metadata record and the calibration code reads back.
//!
//! A recording made from a scene carries what the scene makes true: the scene file itself,
//! the effects that ran, and where every inner checkerboard corner is seen in every
//! delivered frame. A calibration fitted to the recording is checked against these
//! corners, so writer and reader share this one type.
//!
//! Metadata records are maps of strings (MCAP), so the type is stored as string fields:
//!
//! | key | value |
//! |---|---|
//! | `schema_version` | `"1"` (files from before this type have none, and are version 1) |
//! | `scene` | the scene file's text |
//! | `scene_path` | where it was read from, as given |
//! | `effects` | the effects that ran, comma-separated, in order (`""` for none) |
//! | `corners_px_json` | JSON: per delivered frame, every inner corner row by row, `[x, y]` in pixels or `null` where not seen |
//! | `corners_note` | the same description in words, for a person reading the file |
//! | `objects_deg_json` | only for a scene with moving objects: JSON, per delivered frame, every object's centre `[θ, φ]` in degrees or `null` where not in the field |
//!
//! A record without `objects_deg_json` (every file written before moving objects existed,
//! and every scene without them) reads back with no objects.
//!
//! Pure data: no file or device is touched here (the recorder writes the map, the reader
//! returns it).

use super::Simulator;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The ground truth of a simulated recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// The scene file's text.
    pub scene: String,
    /// Where the scene was read from, as given.
    pub scene_path: String,
    /// The effects that ran for every frame, in order (`Simulator::effects`).
    pub effects: Vec<String>,
    /// Per delivered frame, every inner checkerboard corner row by row: `[x, y]` in pixels
    /// (image frame, pixel centres at +0.5, rounded to 1e-4), `None` where it is not seen.
    pub corners_px: Vec<Vec<Option<[f64; 2]>>>,
    /// Per delivered frame, the centre of every moving object of the scene in the scene's
    /// order: field angles `[θ, φ]` in degrees (frame's camera coordinates, rounded to
    /// 1e-6°), `None` where it is behind the camera or beyond θmax. Empty for a scene
    /// without moving objects.
    #[serde(default)]
    pub objects_deg: Vec<Vec<Option<[f64; 2]>>>,
}

/// Why a metadata record is not a readable ground truth.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GroundTruthError {
    /// A key the schema requires is missing.
    #[error("ground truth metadata has no '{key}' (is the recording from `fovea simulate`?)")]
    MissingKey {
        /// The key.
        key: &'static str,
    },
    /// The record was written by a newer fovea.
    #[error(
        "ground truth schema version '{found}' is not one this fovea reads (it reads {})",
        GroundTruth::SCHEMA_VERSION
    )]
    Version {
        /// The version in the file.
        found: String,
    },
    /// `corners_px_json` is not the expected JSON.
    #[error("ground truth corners_px_json is not a list of frames of [x, y] or null: {message}")]
    Corners {
        /// What the JSON parser said.
        message: String,
    },
    /// `objects_deg_json` is not the expected JSON.
    #[error(
        "ground truth objects_deg_json is not a list of frames of [theta, phi] or null: {message}"
    )]
    Objects {
        /// What the JSON parser said.
        message: String,
    },
}

const NOTE: &str = "per delivered frame, every inner checkerboard corner row by row: [x, y] in \
                    pixels (image frame, pixel centres at +0.5, rounded to 1e-4) or null where \
                    it is not seen";

impl GroundTruth {
    /// The name of the metadata record.
    pub const METADATA_NAME: &'static str = "fovea.ground_truth";
    /// The schema version this fovea writes and reads.
    pub const SCHEMA_VERSION: &'static str = "1";

    /// The ground truth of the first `frames` delivered frames of `sim` (it follows from
    /// the scene alone: nothing is rendered).
    pub fn of_simulation(
        sim: &Simulator,
        frames: u64,
        scene: String,
        scene_path: String,
    ) -> GroundTruth {
        let round = |v: f64| (v * 1e4).round() / 1e4;
        let corners_px = (0..frames)
            .map(|n| {
                sim.corners(sim.delivered(n))
                    .iter()
                    .map(|c| c.map(|p| [round(p.x), round(p.y)]))
                    .collect()
            })
            .collect();
        let has_objects = !sim.scene().scene().objects.is_empty();
        let objects_deg = if has_objects {
            let round = |v: f64| (v.to_degrees() * 1e6).round() / 1e6;
            (0..frames)
                .map(|n| {
                    sim.objects(sim.delivered(n))
                        .iter()
                        .map(|o| o.map(|a| [round(a.theta), round(a.phi)]))
                        .collect()
                })
                .collect()
        } else {
            Vec::new()
        };
        GroundTruth {
            scene,
            scene_path,
            effects: sim.effects().iter().map(|e| e.to_string()).collect(),
            corners_px,
            objects_deg,
        }
    }

    /// The metadata record's map.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let corners = serde_json::to_string(&self.corners_px)
            // A Vec of arrays of finite or non-finite f64 always serialises (non-finite
            // values become null, which the reader takes as "not seen").
            .unwrap_or_else(|_| "[]".into());
        let mut map = BTreeMap::from([
            ("schema_version".into(), Self::SCHEMA_VERSION.into()),
            ("scene".into(), self.scene.clone()),
            ("scene_path".into(), self.scene_path.clone()),
            ("effects".into(), self.effects.join(",")),
            ("corners_px_json".into(), corners),
            ("corners_note".into(), NOTE.into()),
        ]);
        if !self.objects_deg.is_empty() {
            // As the corners: always serialises, a non-finite angle becoming null.
            let objects = serde_json::to_string(&self.objects_deg).unwrap_or_else(|_| "[]".into());
            map.insert("objects_deg_json".into(), objects);
        }
        map
    }

    /// Read the record's map back.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<GroundTruth, GroundTruthError> {
        let get = |key: &'static str| map.get(key).ok_or(GroundTruthError::MissingKey { key });
        if let Some(found) = map.get("schema_version") {
            if found != Self::SCHEMA_VERSION {
                return Err(GroundTruthError::Version {
                    found: found.clone(),
                });
            }
        }
        let effects = get("effects")?;
        let corners_px = serde_json::from_str(get("corners_px_json")?).map_err(|e| {
            GroundTruthError::Corners {
                message: e.to_string(),
            }
        })?;
        let objects_deg = match map.get("objects_deg_json") {
            None => Vec::new(),
            Some(json) => serde_json::from_str(json).map_err(|e| GroundTruthError::Objects {
                message: e.to_string(),
            })?,
        };
        Ok(GroundTruth {
            objects_deg,
            scene: get("scene")?.clone(),
            scene_path: get("scene_path")?.clone(),
            effects: effects
                .split(',')
                .filter(|e| !e.is_empty())
                .map(str::to_string)
                .collect(),
            corners_px,
        })
    }

    /// The ground truth among a recording's metadata records
    /// (`RecordingReader::metadata`), `None` when it has none.
    pub fn find(
        metadata: &[(String, BTreeMap<String, String>)],
    ) -> Result<Option<GroundTruth>, GroundTruthError> {
        metadata
            .iter()
            .find(|(name, _)| name == Self::METADATA_NAME)
            .map(|(_, map)| GroundTruth::from_metadata(map))
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> GroundTruth {
        GroundTruth {
            scene: "Scene(...)".into(),
            scene_path: "tests/scenes/x.ron".into(),
            effects: vec!["Noise".into(), "Mjpeg".into()],
            corners_px: vec![vec![Some([1.5, 2.25]), None], vec![None, Some([3.0, 4.0])]],
            objects_deg: Vec::new(),
        }
    }

    #[test]
    fn moving_objects_round_trip_and_are_absent_without_them() {
        let t = GroundTruth {
            objects_deg: vec![vec![Some([40.0, -12.5])], vec![None]],
            ..truth()
        };
        let map = t.to_metadata();
        assert_eq!(map["objects_deg_json"], "[[[40.0,-12.5]],[null]]");
        assert_eq!(GroundTruth::from_metadata(&map).unwrap(), t);
        assert!(!truth().to_metadata().contains_key("objects_deg_json"));
        let mut bad = map;
        bad.insert("objects_deg_json".into(), "{".into());
        assert!(matches!(
            GroundTruth::from_metadata(&bad),
            Err(GroundTruthError::Objects { .. })
        ));
    }

    #[test]
    fn metadata_round_trips() {
        let t = truth();
        let map = t.to_metadata();
        assert_eq!(map["effects"], "Noise,Mjpeg");
        assert_eq!(
            map["corners_px_json"],
            "[[[1.5,2.25],null],[null,[3.0,4.0]]]"
        );
        assert_eq!(GroundTruth::from_metadata(&map).unwrap(), t);
        let none = GroundTruth {
            effects: vec![],
            ..t
        };
        assert_eq!(
            GroundTruth::from_metadata(&none.to_metadata()).unwrap(),
            none
        );
    }

    #[test]
    fn a_record_without_a_version_is_version_one() {
        let mut map = truth().to_metadata();
        map.remove("schema_version");
        assert_eq!(GroundTruth::from_metadata(&map).unwrap(), truth());
    }

    #[test]
    fn bad_records_are_typed_errors() {
        let mut map = truth().to_metadata();
        map.insert("schema_version".into(), "2".into());
        assert!(matches!(
            GroundTruth::from_metadata(&map),
            Err(GroundTruthError::Version { .. })
        ));
        let mut map = truth().to_metadata();
        map.insert("corners_px_json".into(), "[[1, 2]]".into());
        assert!(matches!(
            GroundTruth::from_metadata(&map),
            Err(GroundTruthError::Corners { .. })
        ));
        let mut map = truth().to_metadata();
        map.remove("scene");
        assert_eq!(
            GroundTruth::from_metadata(&map),
            Err(GroundTruthError::MissingKey { key: "scene" })
        );
    }

    #[test]
    fn found_among_other_records() {
        let records = vec![
            ("other".to_string(), BTreeMap::new()),
            (
                GroundTruth::METADATA_NAME.to_string(),
                truth().to_metadata(),
            ),
        ];
        assert_eq!(GroundTruth::find(&records).unwrap(), Some(truth()));
        assert_eq!(GroundTruth::find(&records[..1]).unwrap(), None);
    }
}
