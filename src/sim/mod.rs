//! Scene simulation: the crate's camera model ([`crate::model::Camera`], any lens, any
//! pixel aspect) on an ideal sensor, camera motion (eq. 29) as rigid poses
//! ([`crate::model::Pose`]), exact rendering of targets with only the effects a scene asks
//! for, ground truth (checkerboard corners, true flow, the field angles of moving objects), and the paper's optical-flow study.
//!
//! No devices or threads leak out: scene files and target images are read by
//! [`scene::Scene::load`]; rendering is pure computation (it splits rows over scoped threads
//! internally, with identical results for any thread count).

pub mod camera;
pub mod flow;
pub mod ground_truth;
pub mod render;
pub mod scene;
pub mod simulator;

pub use camera::Motion;
pub use flow::{FlowConfig, FlowError, FlowMotion, FlowReport};
pub use ground_truth::{GroundTruth, GroundTruthError};
pub use render::{Checkerboard, PlaneTarget};
pub use scene::{LoadedScene, MovingObject, Scene, SceneError};
pub use simulator::{ObjectAngles, SimFrame, Simulator};
