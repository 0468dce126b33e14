//! `[[process]]`: what the launcher starts, how often it restarts it, and how.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;
use toml::Spanned;

#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    OnFailure,
    Always,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    #[schemars(with = "String")]
    pub name: Spanned<String>,
    /// Executable; a bare name is looked up beside the `hexmesh` binary, then on PATH.
    #[schemars(with = "String")]
    pub binary: Spanned<String>,
    #[serde(default)]
    pub args: Vec<String>,
    /// Number of instances; instance i gets `--instance i` (leg workers: `--leg i`).
    #[serde(default = "one")]
    #[schemars(with = "usize")]
    #[schemars(range(min = 1, max = 64))]
    pub instances: Spanned<usize>,
    #[serde(default = "never")]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s`; one more failure in the window and the
    /// process stays down (systemd's StartLimitBurst / StartLimitIntervalSec).
    #[serde(default = "five")]
    pub max_restarts: u32,
    /// Delay before the k-th restart in a row: `restart_backoff_s * 2^(k-1)`, at most
    /// `restart_backoff_max_s` (systemd's RestartSec with RestartSteps / RestartMaxDelaySec).
    #[serde(default = "backoff")]
    #[schemars(range(min = 0.0, max = 60.0), extend("x-unit" = "s"))]
    pub restart_backoff_s: f64,
    #[serde(default = "backoff_max")]
    #[schemars(range(min = 0.0, max = 600.0), extend("x-unit" = "s"))]
    pub restart_backoff_max_s: f64,
    /// A process that ran this long since its last start is healthy again: the count of
    /// restarts in a row and the backoff start over.
    #[serde(default = "restart_window")]
    #[schemars(range(min = 0.0, max = 86400.0), extend("x-unit" = "s"))]
    pub restart_window_s: f64,
    #[serde(default = "ready_timeout")]
    #[schemars(range(max = 600.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub ready_timeout_s: f64,
    /// The run is complete when this process exits with status 0 (the plant's duration ran).
    #[serde(default)]
    pub ends_run: bool,
    /// Flag the instance index is passed with.
    #[serde(default = "instance_flag")]
    pub instance_flag: String,
    /// Scheduling niceness (-20..19); the recorder runs nicer than the control path.
    #[serde(default)]
    #[schemars(range(min = -20, max = 19))]
    pub nice: i32,
    /// SCHED_FIFO priority (1..99) for the 1 kHz path; 0 keeps the default scheduler. Needs
    /// root or CAP_SYS_NICE; refused with a warning otherwise.
    #[serde(default)]
    #[schemars(range(min = 0, max = 99))]
    pub rt_priority: i32,
    /// This process is the recorder: it gets `--output PATH`, and `--no-record` skips it.
    #[serde(default)]
    pub records: bool,
    /// For a third-party tool that does not print `hexmesh:ready` (socat making a CAN pty
    /// link): ready once these absolute paths exist. They are removed before it starts, so a
    /// stale link of an earlier run is never taken for a new one.
    #[serde(default)]
    pub ready_paths: Vec<String>,
    /// CPUs this process may run on (set with `sched_setaffinity` before exec); empty: the
    /// mesh's `cpus`.
    #[serde(default)]
    #[schemars(inner(range(min = 0, max = crate::MAX_CPU)))]
    pub cpus: Vec<usize>,
    /// Instance i runs on the single CPU `cpus[i % len]` (its own or the mesh's list): leg
    /// workers spread over the cores.
    #[serde(default)]
    pub pin_instances: bool,
}

impl ProcessConfig {
    /// The CPUs instance `i` may run on, `mesh` the mesh's default list (empty: anywhere).
    pub fn cpus_of(&self, i: usize, mesh: &[usize]) -> Vec<usize> {
        let set = if self.cpus.is_empty() {
            mesh
        } else {
            &self.cpus
        };
        match (self.pin_instances, set.is_empty()) {
            (true, false) => vec![set[i % set.len()]],
            _ => set.to_vec(),
        }
    }
}

fn one() -> Spanned<usize> {
    Spanned::new(0..0, 1)
}
fn never() -> RestartPolicy {
    RestartPolicy::Never
}
fn five() -> u32 {
    5
}
fn ready_timeout() -> f64 {
    10.0
}
fn backoff() -> f64 {
    0.02
}
fn backoff_max() -> f64 {
    5.0
}
fn restart_window() -> f64 {
    60.0
}
fn instance_flag() -> String {
    "--instance".into()
}

impl ProcessConfig {
    /// The checks of one `[[process]]` table, reported at its name (or the key's span).
    pub(crate) fn validate(&self, index: usize, c: &Check) -> Result<(), ConfigError> {
        let at = |sp: std::ops::Range<usize>, key: &str, msg: &str| Err(c.at(sp, key, msg));
        let name = self.name.span();
        if self.ready_paths.iter().any(|r| !r.starts_with('/')) {
            return Err(c.key_in(
                "process",
                index,
                "process.ready_paths",
                "absolute paths only",
            ));
        }
        if self.restart_backoff_max_s < self.restart_backoff_s {
            return at(
                name,
                "process.restart_backoff_max_s",
                "must not be below restart_backoff_s",
            );
        }
        crate::mesh::check_cpus(&self.cpus)
            .map_err(|m| c.key_in("process", index, "process.cpus", &m))?;
        if self.binary.get_ref().trim().is_empty() {
            return at(self.binary.span(), "process.binary", "empty binary name");
        }
        Ok(())
    }
}
