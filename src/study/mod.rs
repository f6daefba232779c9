//! Studies that join the online agent, the scores and the pictures over whole drives: the
//! learning curve (`curve`), the paper's protocol on simulated drives (`protocol`), and the
//! panels of `terramem show` (`show`). This is the one layer that imports `agent`, `eval`,
//! `viz` and the simulator together; they import none of each other.

pub mod curve;
pub mod protocol;
pub mod show;

pub use show::{
    choose_frames, panel_file_name, show_drive, write_panels_mcap, FrameChoice, ShowParams,
    ShownFrame, PANEL_TOPIC,
};
