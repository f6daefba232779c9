//! Errors of building, using and storing a bank.

use crate::bank::{partial, FcmError};
use thiserror::Error;

/// Errors of building, using and storing a bank.
#[derive(Error, Debug)]
pub enum BankError {
    #[error("the bank holds a non-finite {what}: not saved (what is on disk is kept); the labels behind it hold values too large to add, so check the log with `terramem inspect`")]
    NonFiniteBank { what: String },
    #[error(transparent)]
    Fcm(#[from] FcmError),
    #[error("training set has {got} {what} for {expected} feature rows")]
    TrainingSetShape {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("a chip's weight must be finite and > 0, got {0}")]
    ChipWeight(f32),
    #[error("training set is empty")]
    EmptyTrainingSet,
    #[error("feature row {row} is not finite")]
    NonFinite { row: usize },
    #[error("feature vector has {got} values, the bank uses {expected}")]
    FeatureLength { got: usize, expected: usize },
    #[error("exemplar {index} does not exist (the bank has {len})")]
    NoSuchExemplar { index: usize, len: usize },
    #[error("unknown percentiles must be in (0, 100], got {0}")]
    UnknownPercentile(f64),
    #[error("unknown_scale must be finite and > 0, got {0}")]
    UnknownScale(f32),
    #[error("confidence_prior must be finite and >= 0, got {0}")]
    ConfidencePrior(f64),
    #[error("max_exemplars cannot be 0")]
    MaxExemplars,
    #[error("blend cannot be 0 (1 takes the nearest exemplar's values)")]
    Blend,
    #[error("max_range_m must be finite and > 0, got {0}")]
    MaxRange(f64),
    #[error("high_grip_friction must be within [0, 1.5] (the contract's friction range), got {0}")]
    HighGripFriction(f64),
    #[error("level table {name}: {why}")]
    LevelTable { name: String, why: String },
    #[error("decision tree: {0}")]
    Tree(String),
    #[error("no exemplar bank at {path}: build one with `terramem replay LOG --bank {path}`")]
    NotFound { path: String },
    #[error("{path} is missing from the bank; rebuild it with `terramem replay LOG --bank DIR`")]
    MissingFile { path: String },
    #[error("{path} is corrupt at line {line}, column {column}: {message}")]
    Corrupt {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path} has bank format version {found}, expected {expected}; rebuild the bank")]
    FormatVersion {
        path: String,
        found: u64,
        expected: u64,
    },
    #[error("{path} is inconsistent: {why}")]
    Inconsistent { path: String, why: String },
    #[error("chip image {path} is missing; the bank directory is incomplete")]
    MissingChip { path: String },
    #[error("chip image {path}: {source}")]
    Image {
        path: String,
        #[source]
        source: image::ImageError,
    },
    #[error(transparent)]
    Partial(Box<partial::PartialError>),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}
