//! The robot file (contract section 2): vehicle geometry and mass, the robot's base frame,
//! the camera mounting used where the log has no tf chain to the camera, topic overrides.
//! Read from TOML, checked field by field.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// Where a robot file came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotSource {
    File(String),
    Attachment,
    Builtin,
}

impl std::fmt::Display for RobotSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RobotSource::File(p) => write!(f, "{p}"),
            RobotSource::Attachment => write!(f, "the log's robot.toml attachment"),
            RobotSource::Builtin => write!(f, "the built-in robot"),
        }
    }
}

#[derive(Debug, Error)]
pub enum RobotError {
    #[error("cannot read robot file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("robot file {origin} is not valid TOML for a robot: {message}")]
    Parse {
        origin: RobotSource,
        message: String,
    },
    #[error("robot file {origin}: `{field}` {rule}")]
    Invalid {
        origin: RobotSource,
        field: &'static str,
        rule: &'static str,
    },
}

/// `[vehicle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    pub mass_kg: f64,
    pub wheel_radius_m: f64,
    /// Distance between the left and right wheel centres.
    pub track_width_m: f64,
    pub wheelbase_m: f64,
    pub wheel_joints: Vec<String>,
    /// s0 of the tyre model (contract 3.3).
    pub tire_slip_constant: f64,
    /// Length of a wheel's contact patch along the track.
    #[serde(default = "default_contact_length")]
    pub contact_length_m: f64,
    /// Quasi-steady gate (contract 3): minimum ground speed.
    #[serde(default = "default_min_speed")]
    pub min_speed_mps: f64,
    /// Quasi-steady gate: maximum |acceleration|.
    #[serde(default = "default_max_accel")]
    pub max_accel_mps2: f64,
    /// The robot's base frame (REP 105): on the ground under the middle of the axles. Camera,
    /// IMU and odometry are brought into it through the log's tf tree.
    #[serde(default = "default_base_frame")]
    pub base_frame: String,
}

fn default_base_frame() -> String {
    "base_footprint".into()
}

fn default_contact_length() -> f64 {
    0.10
}
fn default_min_speed() -> f64 {
    0.3
}
fn default_max_accel() -> f64 {
    0.5
}

/// `[camera]`: used only where the log's tf tree has no chain from the base frame to the
/// camera's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    pub height_m: f64,
    /// Downward from horizontal.
    pub pitch_deg: f64,
    /// Camera ahead of base_footprint.
    pub forward_m: f64,
}

impl CameraMount {
    /// The simulator's camera: 0.8 m up, pitched 20° down, 0.25 m ahead of base_footprint.
    pub const SIMULATED: CameraMount = CameraMount {
        height_m: 0.80,
        pitch_deg: 20.0,
        forward_m: 0.25,
    };
}

/// `[topics]`: each overrides a default of contract section 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    pub image: String,
    pub image_raw: String,
    pub camera_info: String,
    pub tf_static: String,
    /// Dynamic transforms (`tf2_msgs/msg/TFMessage`), for links that move.
    pub tf: String,
    pub imu: String,
    /// One topic, or a list when the wheels' states come on several topics.
    #[serde(with = "one_or_many")]
    pub joint_states: Vec<String>,
    pub odom: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            image: "/camera/image_raw/compressed".into(),
            image_raw: "/camera/image_raw".into(),
            camera_info: "/camera/camera_info".into(),
            tf_static: "/tf_static".into(),
            tf: "/tf".into(),
            imu: "/imu/data".into(),
            joint_states: vec!["/joint_states".into()],
            odom: "/odom".into(),
        }
    }
}

/// A string, or a list of strings, in TOML: `"/a"` or `["/a", "/b"]`.
mod one_or_many {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(String),
        Many(Vec<String>),
    }

    pub fn serialize<S: Serializer>(v: &[String], s: S) -> Result<S::Ok, S::Error> {
        match v {
            [one] => one.serialize(s),
            many => many.serialize(s),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
        Ok(match OneOrMany::deserialize(d)? {
            OneOrMany::One(s) => vec![s],
            OneOrMany::Many(v) => v,
        })
    }
}

/// A whole robot file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    pub vehicle: Vehicle,
    /// Only where the log has no tf chain to the camera (`inspect` says which was used).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraMount>,
    #[serde(default)]
    pub topics: Topics,
}

impl Robot {
    /// The robot the simulator drives (the contract's example file).
    pub fn builtin() -> Self {
        Self {
            vehicle: Vehicle {
                mass_kg: 50.0,
                wheel_radius_m: 0.12,
                track_width_m: 0.45,
                wheelbase_m: 0.50,
                wheel_joints: [
                    "front_left_wheel",
                    "front_right_wheel",
                    "rear_left_wheel",
                    "rear_right_wheel",
                ]
                .map(String::from)
                .to_vec(),
                tire_slip_constant: 0.08,
                contact_length_m: default_contact_length(),
                min_speed_mps: default_min_speed(),
                max_accel_mps2: default_max_accel(),
                base_frame: default_base_frame(),
            },
            camera: Some(CameraMount::SIMULATED),
            topics: Topics::default(),
        }
    }

    /// Reads and checks a robot file.
    pub fn from_file(path: &Path) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, RobotSource::File(path.display().to_string()))
    }

    /// Parses and checks robot TOML.
    pub fn from_toml(text: &str, origin: RobotSource) -> Result<Self, RobotError> {
        let robot: Robot = toml::from_str(text).map_err(|e| RobotError::Parse {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        robot.check(origin)?;
        Ok(robot)
    }

    /// The TOML text of this robot (as attached to simulated drives).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    fn check(&self, origin: RobotSource) -> Result<(), RobotError> {
        let v = &self.vehicle;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let rule = |field, rule| {
            Err(RobotError::Invalid {
                origin: origin.clone(),
                field,
                rule,
            })
        };
        if !positive(v.mass_kg) {
            return rule("vehicle.mass_kg", "must be a positive number of kilograms");
        }
        if !positive(v.wheel_radius_m) {
            return rule(
                "vehicle.wheel_radius_m",
                "must be a positive number of metres",
            );
        }
        if !positive(v.track_width_m) {
            return rule(
                "vehicle.track_width_m",
                "must be a positive number of metres",
            );
        }
        if !positive(v.wheelbase_m) {
            return rule("vehicle.wheelbase_m", "must be a positive number of metres");
        }
        if v.wheel_joints.is_empty() {
            return rule("vehicle.wheel_joints", "must name at least one wheel joint");
        }
        if !positive(v.tire_slip_constant) {
            return rule(
                "vehicle.tire_slip_constant",
                "must be positive (typically 0.05 to 0.2)",
            );
        }
        if !positive(v.contact_length_m) {
            return rule(
                "vehicle.contact_length_m",
                "must be a positive number of metres",
            );
        }
        if !(v.min_speed_mps.is_finite() && v.min_speed_mps >= 0.0) {
            return rule("vehicle.min_speed_mps", "must be zero or positive");
        }
        if !positive(v.max_accel_mps2) {
            return rule("vehicle.max_accel_mps2", "must be positive");
        }
        if v.base_frame.trim().is_empty() {
            return rule(
                "vehicle.base_frame",
                "must name a frame (usually base_footprint)",
            );
        }
        if self.topics.joint_states.is_empty() {
            return rule("topics.joint_states", "must name at least one topic");
        }
        let Some(c) = &self.camera else {
            return Ok(());
        };
        if !positive(c.height_m) {
            return rule(
                "camera.height_m",
                "must be a positive number of metres above the ground",
            );
        }
        if !(c.pitch_deg.is_finite() && c.pitch_deg > 0.0 && c.pitch_deg < 90.0) {
            return rule(
                "camera.pitch_deg",
                "must lie between 0 and 90 degrees (downward from horizontal)",
            );
        }
        if !c.forward_m.is_finite() {
            return rule("camera.forward_m", "must be a number of metres");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONTRACT_EXAMPLE: &str = r#"
[vehicle]
mass_kg = 50.0
wheel_radius_m = 0.12
track_width_m = 0.45          # distance between the left and right wheel centres
wheelbase_m = 0.50
wheel_joints = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]
tire_slip_constant = 0.08     # s0 in section 3.3

[camera]                      # used only where the log has no /tf_static for the camera
height_m = 0.80
pitch_deg = 20.0              # downward from horizontal
forward_m = 0.25              # camera ahead of base_footprint

[topics]                      # optional, each overriding a default of section 1
image = "/camera/image_raw/compressed"
"#;

    #[test]
    fn contract_example_parses_to_builtin() {
        let r = Robot::from_toml(CONTRACT_EXAMPLE, RobotSource::Builtin).unwrap();
        assert_eq!(r, Robot::builtin());
        let again = Robot::from_toml(&r.to_toml(), RobotSource::Builtin).unwrap();
        assert_eq!(again, r);
    }

    #[test]
    fn wrong_robot_files_name_the_field() {
        let bad = CONTRACT_EXAMPLE.replace("mass_kg = 50.0", "mass_kg = -1.0");
        let e = Robot::from_toml(&bad, RobotSource::File("r.toml".into())).unwrap_err();
        assert!(e.to_string().contains("vehicle.mass_kg"), "{e}");
        assert!(e.to_string().contains("r.toml"), "{e}");
        let bad = CONTRACT_EXAMPLE.replace("wheelbase_m", "wheel_base_m");
        let e = Robot::from_toml(&bad, RobotSource::Builtin).unwrap_err();
        assert!(e.to_string().contains("wheel_base_m"), "{e}");
        let bad = CONTRACT_EXAMPLE.replace("pitch_deg = 20.0", "pitch_deg = 120.0");
        let e = Robot::from_toml(&bad, RobotSource::Builtin).unwrap_err();
        assert!(e.to_string().contains("camera.pitch_deg"), "{e}");
    }

    #[test]
    fn camera_is_optional_and_joint_topics_may_be_a_list() {
        let start = CONTRACT_EXAMPLE.find("[camera]").unwrap();
        let end = CONTRACT_EXAMPLE.find("[topics]").unwrap();
        let text = format!(
            "{}{}\njoint_states = [\"/joint_states\", \"/wheel_joint_states\"]\n",
            &CONTRACT_EXAMPLE[..start],
            &CONTRACT_EXAMPLE[end..]
        );
        let r = Robot::from_toml(&text, RobotSource::Builtin).unwrap();
        assert_eq!(r.camera, None);
        assert_eq!(
            r.topics.joint_states,
            ["/joint_states", "/wheel_joint_states"]
        );
        assert_eq!(r.vehicle.base_frame, "base_footprint");
        let again = Robot::from_toml(&r.to_toml(), RobotSource::Builtin).unwrap();
        assert_eq!(again, r);
        // one topic round-trips as a string
        let b = Robot::builtin().to_toml();
        assert!(b.contains("joint_states = \"/joint_states\""), "{b}");
    }
}
