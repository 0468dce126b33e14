//! `[can]`: the robot's CAN buses and which legs' devices are on each.

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use hexmesh_robot::{LEGS, LEG_NAMES};
use serde::Deserialize;

/// `[can]`: the DBC file and the buses; each bus names the legs whose cylinder sensors, foot
/// force amplifier and valve drivers are on it (the IMU, pump and vision stay on UDP).
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// The DBC file, relative to the launch file: the one source of the frame layout.
    pub dbc: String,
    /// Realtime: how long sensor-io waits after the state frame for the cycle's CAN frames, us.
    #[serde(default = "gather_us")]
    #[schemars(range(min = 1, max = 100000), extend("x-unit" = "us"))]
    pub gather_us: u64,
    /// Lockstep: the same wait, ms (only a dead link runs into it).
    #[serde(default = "lockstep_gather_ms")]
    #[schemars(range(min = 1, max = 60000), extend("x-unit" = "ms"))]
    pub lockstep_gather_ms: u64,
    /// A node that misses this many cycles in a row is silent: held, and not waited for until
    /// it sends again.
    #[serde(default = "silent_after_cycles")]
    #[schemars(range(min = 1, max = 1000000), extend("x-unit" = "cycles"))]
    pub silent_after_cycles: u32,
    /// Polls the SLCAN adapters' status flags every this many cycles (0: never).
    #[serde(default = "status_poll_cycles")]
    #[schemars(range(min = 0, max = 1000000), extend("x-unit" = "cycles"))]
    pub status_poll_cycles: u32,
    #[serde(default)]
    pub bus: Vec<CanBusConfig>,
}

fn gather_us() -> u64 {
    300
}
fn lockstep_gather_ms() -> u64 {
    200
}
fn silent_after_cycles() -> u32 {
    10
}
fn status_poll_cycles() -> u32 {
    100
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CanBusConfig {
    pub name: String,
    /// sensor-io's end: `slcan:/dev/ttyACM0` (a USB-CAN adapter) or `socketcan:can0`.
    pub host: String,
    /// The plant's end of the link (an SLCAN pty), when a plant stands in for the robot.
    pub robot: Option<String>,
    /// Leg names (LF, LM, LR, RF, RM, RR) whose devices are on this bus.
    pub legs: Vec<String>,
}

impl CanConfig {
    /// Bus index of each leg, if it is on CAN.
    pub fn leg_buses(&self) -> [Option<usize>; LEGS] {
        let mut v = [None; LEGS];
        for (b, bus) in self.bus.iter().enumerate() {
            for l in &bus.legs {
                if let Some(i) = LEG_NAMES.iter().position(|n| n == l) {
                    v[i] = Some(b);
                }
            }
        }
        v
    }
}

impl CanConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        if self.bus.len() > 8 {
            return Err(c.key("can.bus", "at most 8 buses"));
        }
        if self.silent_after_cycles == 0 {
            return Err(c.key("can.silent_after_cycles", "must be at least 1"));
        }
        let mut seen = [false; LEGS];
        for (b, bus) in self.bus.iter().enumerate() {
            let bad =
                |key: &str, msg: &str| Err(c.key_in("can.bus", b, &format!("can.bus.{key}"), msg));
            let spec =
                |s: &str| s.starts_with("slcan:/") || s.starts_with("socketcan:") && s.len() > 10;
            if !spec(&bus.host) {
                return bad("host", "expected slcan:/dev/tty... or socketcan:IFACE");
            }
            if bus
                .robot
                .as_deref()
                .is_some_and(|r| !r.starts_with("slcan:/"))
            {
                return bad("robot", "the plant's end is an SLCAN pty: slcan:/path");
            }
            if bus.legs.is_empty() {
                return bad("legs", "name at least one leg");
            }
            for l in &bus.legs {
                let Some(i) = LEG_NAMES.iter().position(|n| n == l) else {
                    return bad(
                        "legs",
                        &format!("unknown leg {l:?} (LF, LM, LR, RF, RM, RR)"),
                    );
                };
                if seen[i] {
                    return bad("legs", &format!("leg {l} is on two buses"));
                }
                seen[i] = true;
            }
        }
        Ok(())
    }
}
