//! terramem on a live robot: `terramem node`, a ROS 2 node that predicts and learns from the
//! robot's topics and publishes a costmap for Nav2, and `terramem play`, which publishes a
//! logged drive's topics as `ros2 bag play` does. Pure Rust (ros2-client over RustDDS): no ROS
//! installation is needed. Every message goes through `log::msg`'s CDR codecs.

pub mod args;
pub mod dds;
pub mod live;
pub mod node;
pub mod play;

use crate::agent::AgentError;
use thiserror::Error;

/// Why the node or the player could not go on.
#[derive(Debug, Error)]
pub enum RosError {
    #[error("ROS arguments: {why}")]
    Args { why: String },
    #[error("DDS: {what}: {why}")]
    Dds { what: String, why: String },
    #[error(transparent)]
    Agent(#[from] AgentError),
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error("the robot file: {why}")]
    Robot { why: String },
}
