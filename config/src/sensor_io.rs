//! `[sensor_io]`: the robot link, the command gather deadline and robot sessions.

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorIoConfig {
    pub bind: String,
    /// The robot's address; datagrams from any other peer are rejected.
    pub robot: String,
    /// Collection window for the six leg commands after a state frame, realtime, us.
    #[schemars(range(min = 100, max = 100000), extend("x-unit" = "us"))]
    pub deadline_us: u64,
    /// The same window in lockstep, ms.
    #[schemars(range(min = 1, max = 60000), extend("x-unit" = "ms"))]
    pub lockstep_deadline_ms: u64,
    /// Robot sessions (docs/protocol.md): a frame continues the session when its `seq` is at
    /// most this many frames ahead of the last accepted one...
    #[serde(default = "default_session_max_gap_frames")]
    #[schemars(range(min = 1, max = 1000))]
    pub session_max_gap_frames: u64,
    /// ... and its `robot_time_ns` at most this much ahead, ms.
    #[serde(default = "default_session_max_gap_ms")]
    #[schemars(range(min = 1, max = 10000), extend("x-unit" = "ms"))]
    pub session_max_gap_ms: u64,
    /// Consecutive frames of a new sequence that start a new session (a robot restart).
    #[serde(default = "default_session_confirm_frames")]
    #[schemars(range(min = 2, max = 50))]
    pub session_confirm_frames: u32,
    /// After a new session of a robot that kept running through a link gap: `hold` every leg
    /// where it stands until a new launch, or `resume` the walk when the new state is the old
    /// one's (docs/protocol.md, "After a link gap").
    #[serde(default)]
    pub after_link_gap: AfterLinkGap,
    /// `resume`: every joint within this of its angle before the gap, deg.
    #[serde(default = "default_resume_max_joint_deg")]
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub resume_max_joint_deg: f64,
    /// `resume`: the torso's roll and pitch within this of theirs before the gap, deg.
    #[serde(default = "default_resume_max_tilt_deg")]
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub resume_max_tilt_deg: f64,
    /// `resume`: a gap longer than this (robot time) is held, ms.
    #[serde(default = "default_resume_max_gap_ms")]
    #[schemars(range(min = 1, max = 600000), extend("x-unit" = "ms"))]
    pub resume_max_gap_ms: u64,
}

#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum AfterLinkGap {
    /// Hold every leg where it stands until a new `hexmesh launch` (the safe side).
    #[default]
    Hold,
    /// Walk on when feet and torso are where they were before the gap.
    Resume,
}

fn default_session_max_gap_frames() -> u64 {
    50
}
fn default_session_max_gap_ms() -> u64 {
    100
}
fn default_session_confirm_frames() -> u32 {
    8
}
// 0.5 deg at a joint moves the foot about 1.3 cm at the leg's 1.5 m reach (eq. 1): a foot
// where it was, well above the joint readings' noise (launch.toml's 20 um cylinder sensors:
// about 1e-4 rad); the IMU's attitude noise is 0.03 deg
fn default_resume_max_joint_deg() -> f64 {
    0.5
}
fn default_resume_max_tilt_deg() -> f64 {
    1.0
}
fn default_resume_max_gap_ms() -> u64 {
    5000
}

impl SensorIoConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        for (key, addr) in [
            ("sensor_io.bind", &self.bind),
            ("sensor_io.robot", &self.robot),
        ] {
            if addr.parse::<std::net::SocketAddr>().is_err() {
                return Err(c.key(key, "not an address of the form ip:port"));
            }
        }
        Ok(())
    }
}
