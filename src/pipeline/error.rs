//! The error of a pipeline over drives: the error of the module it came from, or one of the
//! few that belong to the pipelines themselves.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error(transparent)]
    Labels(#[from] crate::labels::LabelError),
    #[error(transparent)]
    Truth(#[from] crate::truth::TruthError),
    #[error("features: {0}")]
    Features(#[from] crate::features::FeatureError),
    #[error("features: {0}")]
    FeatureParams(#[from] crate::features::FeatureParamsError),
    #[error(transparent)]
    Bank(#[from] crate::bank::BankError),
    #[error(transparent)]
    Predict(#[from] crate::predict::PredictError),
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    /// Ctrl-C: the work stopped after saving what it had.
    #[error("stopped {0}")]
    Stopped(&'static str),
    #[error("feature selection needs labelled chips both before and in the held-out part of the drives ({fit} and {check} here): replay longer drives or raise the hold-out share")]
    SelectionNeedsLabels { fit: usize, check: usize },
    #[error("feature selection found no candidate with a finite held-out error: are the held-out chips labelled?")]
    SelectionFoundNothing,
}
