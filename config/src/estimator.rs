//! `[estimator]`: contact thresholds and the sinkage fit's memory.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Contact on above this vertical foot force, off below the lower one, N.
    #[schemars(range(min = 0.0, max = 1e6), extend("x-unit" = "N"))]
    pub contact_on_n: f64,
    #[schemars(range(min = 0.0, max = 1e6), extend("x-unit" = "N"))]
    pub contact_off_n: f64,
    /// A foot the plan has on the ground (transition, support, stand) is in contact above
    /// this force, and out below half of it, N; absent: the force thresholds alone.
    #[serde(default)]
    #[schemars(extend("exclusiveMinimum" = 0.0, "x-unit" = "N"))]
    pub contact_planned_n: Option<f64>,
    /// How long the fit of slope and sinkage (s = c F_max^e, e of `EXPONENTS`) remembers the support feet, s;
    /// 0: the support plane as the feet stand (no sinkage correction).
    #[serde(default = "default_sinkage_memory")]
    #[schemars(range(min = 0.0, max = 60.0), extend("x-unit" = "s"))]
    pub sinkage_memory_s: f64,
}

fn default_sinkage_memory() -> f64 {
    1.0
}

impl EstimatorConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        if let Some(v) = self.contact_planned_n {
            if !(v > 0.0 && v <= self.contact_on_n) {
                return Err(c.key(
                    "estimator.contact_planned_n",
                    format!("must be in (0, contact_on_n] N, got {v}"),
                ));
            }
        }
        if !(self.contact_off_n < self.contact_on_n) {
            return Err(c.key(
                "estimator.contact_off_n",
                "must be below contact_on_n (hysteresis)",
            ));
        }
        Ok(())
    }
}
