//! terramem: predict how the terrain ahead will treat a ground robot (resistance, roughness,
//! friction) from the camera alone, learned without human labels from what the robot's own
//! wheels and IMU measured once it drove over that ground.
//!
//! This is the exemplar method of Karlson & Witus, "Terrain Understanding for Robot
//! Navigation". The modules follow the data:
//!
//! `log` (drives in) → `vti` (proprioceptive labels) → `geometry` (tf, camera, flat earth,
//! footprints) → `labels` (VTI tied to chips) → `features` (chip appearance) → `bank` (fuzzy
//! c-means, exemplars) → `predict` (one per-frame path, the terrain map) → `pipeline` (the drive
//! loop, building banks) → `agent` (online) / `eval` (scores) / `viz` (pictures) → `study`
//! (what joins them over whole drives) and `ros` (the agent on a live robot: the ROS 2 node
//! and player), with `sim` making drives whose truth is known. No module imports one above it
//! (`tests/layers.rs`).

// `unsafe` is allowed only behind the feature kernels' wall (`features::kernels`), where the
// vector intrinsics are.
#![deny(unsafe_code)]

pub mod agent;
pub mod bank;
pub mod eval;
pub mod features;
pub mod fsio;
pub mod geometry;
pub mod hash;
pub mod labels;
pub mod log;
pub mod pipeline;
pub mod predict;
pub mod robot;
pub mod robot_draft;
pub mod ros;
pub mod sim;
pub mod study;
pub mod truth;
pub mod viz;
pub mod vti;
