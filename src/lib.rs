//! terramem: predict how the terrain ahead will treat a ground robot (resistance, roughness,
//! friction) from the camera alone, learned without human labels from what the robot's own
//! wheels and IMU measured once it drove over that ground.
//!
//! This is the exemplar method of Karlson & Witus, "Terrain Understanding for Robot
//! Navigation". The modules follow the data:
//!
//! `log` (MCAP in) → `vti` (proprioceptive labels) → `geometry` (flat earth, footprints) →
//! `features` (chip appearance) → `bank` (fuzzy c-means, exemplars) → `eval` (scores), with
//! `sim` making drives whose truth is known.

pub mod bank;
pub mod eval;
pub mod features;
pub mod geometry;
pub mod log;
pub mod robot;
pub mod sim;
pub mod vti;
