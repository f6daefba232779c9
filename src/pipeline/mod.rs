//! Pipelines over drives: `frames` walks a drive frame by frame (decode, chips, features and
//! labels in parallel batches, the one drive loop), and `replay` builds a bank from drives on
//! top of it; `merge` reduces a fleet's partial banks to one bank through the same builder.
//! `eval`, the agent's first build and the studies use them.

pub mod drive;
mod error;
pub mod labels;
pub mod merge;
pub mod replay;

pub use error::PipelineError;
