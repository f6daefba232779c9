//! Simulator: drives whose truth is known. The ground it drives on is [`crate::truth::world`]
//! (terrain regions with their true VTI); `texture` is the ground's appearance, `render` the
//! camera that looks at it, `vehicle` the wheels on it, and `drive` writes the log and its
//! truth file. Only the CLI and the studies call it.

pub mod drive;
pub mod render;
pub mod texture;
pub mod vehicle;
