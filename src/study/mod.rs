//! Studies that join the online agent, the scores and the pictures over whole drives: the
//! learning curve (`curve`), the paper's protocol on simulated drives (`protocol`), and the
//! panels of `terramem show` (`show`). This is the one layer that imports `agent`, `eval`,
//! `viz` and the simulator together; they import none of each other.

pub mod curve;
pub mod protocol;
pub mod show;

/// Errors of a study: the error of the module it came from, or one of its own.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error(transparent)]
    Agent(#[from] crate::agent::AgentError),
    #[error(transparent)]
    Viz(#[from] crate::viz::VizError),
    #[error(transparent)]
    Sim(#[from] crate::sim::drive::SimError),
    #[error(transparent)]
    Truth(#[from] crate::truth::TruthError),
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error(transparent)]
    Labels(#[from] crate::labels::LabelError),
    #[error(transparent)]
    Bank(#[from] crate::bank::BankError),
    #[error(transparent)]
    Predict(#[from] crate::predict::PredictError),
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("writing JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Ctrl-C: the work stopped after saving what it had.
    #[error("stopped {0}")]
    Stopped(&'static str),
    #[error("{0:?} needs the whole drive twice: give --frames when reading stdin")]
    ShowNeedsFrames(String),
}

pub use show::{
    choose_frames, panel_file_name, show_drive, write_panels_mcap, FrameChoice, ShowParams,
    ShownFrame, PANEL_TOPIC,
};
