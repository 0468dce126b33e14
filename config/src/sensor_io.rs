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
    pub deadline_us: u64,
    /// The same window in lockstep, ms.
    pub lockstep_deadline_ms: u64,
    /// Robot sessions (docs/protocol.md): a frame continues the session when its `seq` is at
    /// most this many frames ahead of the last accepted one...
    #[serde(default = "default_session_max_gap_frames")]
    pub session_max_gap_frames: u64,
    /// ... and its `robot_time_ns` at most this much ahead, ms.
    #[serde(default = "default_session_max_gap_ms")]
    pub session_max_gap_ms: u64,
    /// Consecutive frames of a new sequence that start a new session (a robot restart).
    #[serde(default = "default_session_confirm_frames")]
    pub session_confirm_frames: u32,
    /// After a new session of a robot that kept running through a link gap: `hold` every leg
    /// where it stands until a new launch, or `resume` the walk when the new state is the old
    /// one's (docs/protocol.md, "After a link gap").
    #[serde(default)]
    pub after_link_gap: AfterLinkGap,
    /// `resume`: every joint within this of its angle before the gap, deg.
    #[serde(default = "default_resume_max_joint_deg")]
    pub resume_max_joint_deg: f64,
    /// `resume`: the torso's roll and pitch within this of theirs before the gap, deg.
    #[serde(default = "default_resume_max_tilt_deg")]
    pub resume_max_tilt_deg: f64,
    /// `resume`: a gap longer than this (robot time) is held, ms.
    #[serde(default = "default_resume_max_gap_ms")]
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
        if !(1..=1000).contains(&self.session_max_gap_frames) {
            return Err(c.key("sensor_io.session_max_gap_frames", "must be in 1..=1000"));
        }
        if !(1..=10_000).contains(&self.session_max_gap_ms) {
            return Err(c.key("sensor_io.session_max_gap_ms", "must be in 1..=10000 ms"));
        }
        if !(2..=50).contains(&self.session_confirm_frames) {
            return Err(c.key(
                "sensor_io.session_confirm_frames",
                "must be in 2..=50 (a restart is taken within 50 frames)",
            ));
        }
        c.within(&[
            (
                "sensor_io.lockstep_deadline_ms",
                self.lockstep_deadline_ms as f64,
                1.0,
                60_000.0,
                "ms",
            ),
            (
                "sensor_io.resume_max_gap_ms",
                self.resume_max_gap_ms as f64,
                1.0,
                600_000.0,
                "ms",
            ),
        ])?;
        c.above(&[
            (
                "sensor_io.resume_max_joint_deg",
                self.resume_max_joint_deg,
                0.0,
                10.0,
                "deg",
            ),
            (
                "sensor_io.resume_max_tilt_deg",
                self.resume_max_tilt_deg,
                0.0,
                10.0,
                "deg",
            ),
        ])?;
        if !(100..=100_000).contains(&self.deadline_us) {
            return Err(c.key("sensor_io.deadline_us", "must be in 100..=100000 us"));
        }
        Ok(())
    }
}
