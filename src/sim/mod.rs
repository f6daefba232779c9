//! Simulator: drives whose truth is known. `world` is the ground (terrain regions with their
//! true VTI), `texture` the ground's appearance, `render` the camera that looks at it.

pub mod drive;
pub mod render;
pub mod texture;
pub mod vehicle;
pub mod world;
