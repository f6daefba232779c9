//! Scoring: the contract's error measure (section 5) and its summaries, as pure functions.

pub mod run;

/// Errors of scoring drives.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error(transparent)]
    Labels(#[from] crate::labels::LabelError),
    #[error(transparent)]
    Truth(#[from] crate::truth::TruthError),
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
}

pub use crate::vti::relative_error;
pub use crate::vti::stats::{mean, median, quantile};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contract_error_by_hand() {
        assert_eq!(relative_error(0.0, 0.0), 0.0);
        assert!((relative_error(0.11, 0.09) - 0.2).abs() < 1e-12);
        assert!((relative_error(1.0, 0.0) - 2.0).abs() < 1e-12);
        assert_eq!(relative_error(-1.0, 1.0), 2.0);
    }
}
