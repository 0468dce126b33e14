//! `[mesh]` (clock, seed, run length, files, domain) and `[services]` (the capacities every
//! iceoryx2 service is created with).
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The plant steps every 1 ms on the wall clock; a late command is a counted miss.
    Realtime,
    /// The plant steps once the previous frame's commands arrived (or a counted timeout).
    Lockstep,
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(ClockMode::Realtime),
            "lockstep" => Ok(ClockMode::Lockstep),
            o => Err(format!("unknown clock mode `{o}` (realtime | lockstep)")),
        }
    }
}

/// Longest run a launch file or `--duration` may ask for, s (about 116 days).
pub const MAX_DURATION_S: f64 = 1e7;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshSection {
    pub clock: ClockMode,
    pub seed: u64,
    /// The control cycle, us: the robot protocol, the mesh and every controller step once per
    /// cycle (1000: 1 kHz, 500: 2 kHz, 250: 4 kHz); it divides 10 ms.
    #[serde(default = "default_cycle_us")]
    #[schemars(range(min = 100, max = 10000), extend("x-unit" = "us"))]
    pub cycle_us: u32,
    /// Run length, s of robot time; 0 runs until stopped.
    #[schemars(range(min = 0.0, max = MAX_DURATION_S), extend("x-unit" = "s"))]
    pub duration_s: f64,
    /// Robot file, relative to the launch file.
    pub robot: String,
    /// iceoryx2 domain: "" is iceoryx2's default (seen by `iox2`), else files are `iox2_<domain>_*`.
    #[serde(default)]
    pub domain: String,
    /// Recording directory (a new file per run) or `.mcap` path; "" records nothing.
    #[serde(default)]
    pub record: String,
    /// Time each stop stage waits before SIGKILL, s.
    #[serde(default = "default_stop_timeout")]
    #[schemars(range(max = 60.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub stop_timeout_s: f64,
    /// While the mesh runs, the launcher asks Linux PM QoS (`/dev/cpu_dma_latency`, root) for
    /// CPU wake-ups within this many us, keeping idle CPUs out of deep idle states, as
    /// `cyclictest` does; unset leaves the machine's setting.
    #[serde(default)]
    #[schemars(range(min = 0, max = 10000), extend("x-unit" = "us"))]
    pub cpu_wakeup_latency_us: Option<u32>,
    /// CPUs every process may run on unless its `[[process]]` says otherwise (set with
    /// `sched_setaffinity` before exec); empty: wherever the launcher may run.
    #[serde(default)]
    #[schemars(inner(range(min = 0, max = MAX_CPU)))]
    pub cpus: Vec<usize>,
}

/// Largest CPU number a launch file may name (glibc's CPU_SETSIZE).
pub const MAX_CPU: usize = 1023;

/// A CPU list: CPUs in 0..=MAX_CPU, each once.
pub(crate) fn check_cpus(cpus: &[usize]) -> Result<(), String> {
    if let Some(c) = cpus.iter().find(|c| **c > MAX_CPU) {
        return Err(format!("cpu {c} is not a CPU number (0 to {MAX_CPU})"));
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(c) = cpus.iter().find(|c| !seen.insert(**c)) {
        return Err(format!("cpu {c} listed twice"));
    }
    Ok(())
}

fn default_cycle_us() -> u32 {
    hexmesh_robot::DEFAULT_CYCLE_US
}

fn default_stop_timeout() -> f64 {
    1.0
}

/// Capacities every mesh service is created with (a later opener cannot raise them).
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ServicesSection {
    #[schemars(range(min = 10, max = MAX_CAPACITY))]
    pub max_subscribers: usize,
    #[schemars(range(min = 1, max = MAX_CAPACITY))]
    pub max_publishers: usize,
    #[schemars(range(min = 12, max = MAX_CAPACITY))]
    pub max_nodes: usize,
    #[schemars(range(min = 4, max = MAX_CAPACITY))]
    pub subscriber_max_buffer_size: usize,
    #[schemars(range(min = 10, max = MAX_CAPACITY))]
    pub max_listeners: usize,
    #[schemars(range(min = 7, max = MAX_CAPACITY))]
    pub max_notifiers: usize,
}

/// Largest capacities iceoryx2 is asked for; above them a file is refused as impossible.
pub const MAX_CAPACITY: usize = 4096;

impl MeshSection {
    /// The control cycle (valid once the file is: [`crate::Launch::load`] checked it).
    pub fn cycle(&self) -> hexmesh_robot::Cycle {
        hexmesh_robot::Cycle::from_us(self.cycle_us).unwrap_or_default()
    }

    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        hexmesh_robot::Cycle::from_us(self.cycle_us).map_err(|m| c.key("mesh.cycle_us", m))?;
        if !self
            .domain
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(c.key("mesh.domain", "only letters, digits and _ are allowed"));
        }
        check_cpus(&self.cpus).map_err(|m| c.key("mesh.cpus", m))?;
        Ok(())
    }
}
