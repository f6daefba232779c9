//! Pipelines over drives: `frames` walks a drive frame by frame (decode, chips, features and
//! labels in parallel batches, the one drive loop), and `replay` builds a bank from drives on
//! top of it. `eval`, the agent's first build and the studies use them.

pub mod frames;
pub mod replay;
