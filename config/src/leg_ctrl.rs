//! `[leg_ctrl]`: the force outer loop (eq. 24, 32-33, 38-39) and the learning inner position
//! loop (eq. 19-23) of every leg worker.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use hexmesh_robot::LEG_NAMES;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LegCtrlConfig {
    /// Target inertia m_d, damping b_d and stiffness k_d of eq. 24.
    #[schemars(range(max = 100000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "kg"))]
    pub m_d: f64,
    #[schemars(range(max = 10000000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "N s/m"))]
    pub b_d: f64,
    #[schemars(range(min = 0.0, max = 100000000.0), extend("x-unit" = "N/m"))]
    pub k_d: f64,
    /// Largest impedance position correction, m.
    #[schemars(range(max = 1.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
    pub max_correction: f64,
    /// Lockstep: longest wait for the cycle's setpoint, ms.
    #[schemars(range(min = 1, max = 60000), extend("x-unit" = "ms"))]
    pub lockstep_plan_timeout_ms: u64,
    /// Outer loop of every leg: `position`, `ic` (eq. 24), `ad` (eq. 32-33), `af` (ad with the
    /// fuzzy damping of eq. 38-39).
    #[serde(default)]
    pub method: ForceMethod,
    /// Per-leg overrides of `method`, by leg name: `{ RR = "af" }`.
    #[serde(default)]
    pub methods: std::collections::BTreeMap<String, ForceMethod>,
    /// Adaptive learning rate zeta of eq. 32; must satisfy eq. 37.
    #[serde(default = "default_zeta")]
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub zeta: f64,
    #[serde(default)]
    pub fuzzy: FuzzyConfig,
    #[serde(default)]
    pub inner: InnerLoopConfig,
    /// A support foot near the friction limit yields along the ground's tangential force
    /// (issue 20 item 2); absent: the feet's horizontal position is the plan's.
    #[serde(default)]
    pub slip: Option<SlipConfig>,
    /// The base damping scheduled on each foot's ground (issue 33); absent: b_d throughout.
    #[serde(default)]
    pub schedule: Option<ScheduleConfig>,
}

/// `[leg_ctrl.schedule]`: b_0 = max(b_d, margin x the Routh bound for the foot's k_e).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleConfig {
    /// Off: the table is kept and every loop runs at `b_d` (`--set leg_ctrl.schedule.enabled=true`).
    pub enabled: bool,
    /// Lag tau of the robot's position servo in stance, s (the bound's servo model).
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub servo_lag_s: f64,
    /// b_0 is this many times the bound.
    #[schemars(range(min = 1.0, max = 100.0))]
    pub margin: f64,
    /// Time constant of the damping's fall when the ground turns out softer, s.
    #[schemars(range(max = 100.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub fall_s: f64,
    /// Windows of the force-against-height fit, short and long, s: the estimate is the
    /// shorter one's that spans `min_travel_m`.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 10.0, "x-unit": "s"}))]
    pub window_s: [f64; 2],
    /// Spread of the foot's height in the window below which there is no estimate, m.
    #[schemars(range(max = 0.1), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
    pub min_travel_m: f64,
    /// Foot force below which there is no estimate, N.
    #[schemars(range(min = 0.0, max = 1000000.0), extend("x-unit" = "N"))]
    pub min_force_n: f64,
    /// k_e assumed at touch-down until the estimate says otherwise, N/m.
    #[schemars(range(max = 1.0e9), extend("exclusiveMinimum" = 0.0, "x-unit" = "N/m"))]
    pub touchdown_k_e: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig {
            enabled: true,
            servo_lag_s: 0.18,
            margin: 1.5,
            fall_s: 0.05,
            window_s: [0.015, 0.15],
            min_travel_m: 1.5e-4,
            min_force_n: 1000.0,
            touchdown_k_e: 3.3e6,
        }
    }
}

/// `[leg_ctrl.slip]`: the support foot's horizontal yield at the friction cone.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlipConfig {
    /// Lowest friction coefficient of the ground walked on.
    #[schemars(range(max = 2.0), extend("exclusiveMinimum" = 0.0))]
    pub mu_min: f64,
    /// Share of mu_min F_n past which the foot yields (the cone's margin).
    #[schemars(range(max = 1.0), extend("exclusiveMinimum" = 0.0))]
    pub margin: f64,
    /// Admittance of the yield, N s/m: it moves at (|F_t| - margin mu_min F_n) / damping.
    #[schemars(range(max = 100000000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "N s/m"))]
    pub damping: f64,
    /// Largest yield per stance, m.
    #[schemars(range(min = 0.0, max = 0.5), extend("x-unit" = "m"))]
    pub max_m: f64,
    /// A foot also yields past this many times the support feet's common ratio
    /// |sum F_t| / sum F_n, so that on a slope the steepest-loaded feet hand tangential load
    /// to the others; 0: off.
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 10.0))]
    pub common: f64,
}

#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum ForceMethod {
    Position,
    #[default]
    Ic,
    Ad,
    Af,
}

fn default_zeta() -> f64 {
    0.01
}

/// The fuzzy damping adjustment (eq. 38-39); defaults are the paper's ranges.
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FuzzyConfig {
    /// Ranges [min, max] of the force error E_f (N), its rate Ec_f (N/s) and the damping
    /// increment Delta b (N s/m) mapped onto [-1, 1].
    #[schemars(inner(range(min = -1000000.0, max = 1000000.0)))]
    pub e_range: [f64; 2],
    #[schemars(inner(range(min = -10000000.0, max = 10000000.0)))]
    pub ec_range: [f64; 2],
    #[schemars(inner(range(min = -10000000.0, max = 10000000.0)))]
    pub db_range: [f64; 2],
    /// Scale of the error rate, eq. 38: Ec_f = dE_f/dt / kappa.
    #[schemars(range(max = 1000.0), extend("exclusiveMinimum" = 0.0))]
    pub kappa: f64,
    /// Low-pass time constant of dE_f/dt (the foot force is noisy), s.
    #[schemars(range(min = 0.0, max = 10.0), extend("x-unit" = "s"))]
    pub ec_filter_s: f64,
    /// The damping never goes below this, N s/m.
    #[schemars(range(max = 10000000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "N s/m"))]
    pub b_floor: f64,
}

impl Default for FuzzyConfig {
    fn default() -> Self {
        FuzzyConfig {
            e_range: [-5000.0, 5000.0],
            ec_range: [-1000.0, 1000.0],
            db_range: [-5000.0, 5000.0],
            kappa: 1.0,
            ec_filter_s: 0.02,
            b_floor: 500.0,
        }
    }
}

/// The inner position loop: PD plus a feedback-error-learning network per joint (eq. 19-23).
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InnerLoopConfig {
    /// Off: the joint targets go to the robot's own valve loop unchanged.
    pub enabled: bool,
    /// PD on the joint error, rad per rad and rad per rad/s.
    #[schemars(range(min = 0.0, max = 100.0), extend("x-unit" = "rad/rad"))]
    pub kp: f64,
    #[schemars(range(min = 0.0, max = 100.0), extend("x-unit" = "rad/(rad/s)"))]
    pub kd: f64,
    /// Network: hidden units, initial weights uniform in [-w, w], learning rate.
    #[schemars(range(min = 1, max = 64))]
    pub hidden: usize,
    #[schemars(range(min = 0.0, max = 10.0))]
    pub weight_range: f64,
    #[schemars(range(min = 0.0, max = 10.0))]
    pub learning_rate: f64,
    /// Largest network output, rad (the bipolar sigmoid's [-1, 1] scaled).
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "rad"))]
    pub u_max: f64,
    /// Learning pauses while |PD output| stays below this, rad.
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "rad"))]
    pub pause_threshold: f64,
    /// Joint error that maps to a network input of 1, rad.
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "rad"))]
    pub error_scale: f64,
    /// Leakage (sigma-modification): while learning, the weights decay towards zero with this
    /// time constant, s of learning; 0 keeps eq. 21 as the paper writes it.
    #[schemars(range(min = 0.0, max = 1000000.0), extend("x-unit" = "s"))]
    pub forget_s: f64,
    /// Also under the impedance in transition and support (the paper's), learning there too;
    /// off: in free swing only.
    pub in_contact: bool,
}

impl Default for InnerLoopConfig {
    fn default() -> Self {
        InnerLoopConfig {
            enabled: false,
            kp: 0.5,
            kd: 0.0,
            hidden: 8,
            weight_range: 0.1,
            learning_rate: 0.07,
            u_max: 0.05,
            pause_threshold: 1e-5,
            error_scale: 0.01,
            forget_s: 0.0,
            in_contact: false,
        }
    }
}

impl LegCtrlConfig {
    /// The method of leg `name`.
    pub fn method_of(&self, name: &str) -> ForceMethod {
        self.methods.get(name).copied().unwrap_or(self.method)
    }

    /// The smallest damping the outer loop of `method` can use, N s/m.
    pub fn min_damping(&self, method: ForceMethod) -> f64 {
        match method {
            ForceMethod::Af => (self.b_d + self.fuzzy.db_range[0]).max(self.fuzzy.b_floor),
            _ => self.b_d,
        }
    }

    /// Eq. 37: 0 < zeta < k b_d / (m_d + k b_d), k the 1 ms sampling period.
    pub fn zeta_bound(&self, method: ForceMethod) -> f64 {
        let k = 0.001;
        let b = self.min_damping(method);
        k * b / (self.m_d + k * b)
    }
}

impl LegCtrlConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        for name in self.methods.keys() {
            if !LEG_NAMES.contains(&name.as_str()) {
                return Err(c.key(
                    "leg_ctrl.methods",
                    format!("`{name}` is not a leg: one of {LEG_NAMES:?}"),
                ));
            }
        }
        let fz = &self.fuzzy;
        for (key, r) in [
            ("leg_ctrl.fuzzy.e_range", fz.e_range),
            ("leg_ctrl.fuzzy.ec_range", fz.ec_range),
            ("leg_ctrl.fuzzy.db_range", fz.db_range),
        ] {
            if !(r[0] < r[1]) {
                return Err(c.key(key, "a range is [min, max] with min < max"));
            }
        }
        // eq. 37 for every leg that adapts
        for name in LEG_NAMES {
            let m = self.method_of(name);
            if matches!(m, ForceMethod::Ad | ForceMethod::Af) {
                let bound = self.zeta_bound(m);
                if !(self.zeta > 0.0 && self.zeta < bound) {
                    return Err(c.key(
                        "leg_ctrl.zeta",
                        format!(
                            "eq. 37 needs 0 < zeta < k b_d / (m_d + k b_d) = {bound:.5} for leg {name} \
                             ({m:?}, smallest damping {:.0} N s/m, k = 1 ms); zeta = {}",
                            self.min_damping(m),
                            self.zeta
                        ),
                    ));
                }
                if let Some(sc) = self.schedule.as_ref().filter(|s| s.enabled) {
                    // the quartic of the loop with the servo's lag: no damping stabilises it
                    // once tau zeta / k >= 1 (services/leg-ctrl/src/schedule.rs)
                    let tau_g = sc.servo_lag_s * self.zeta / 0.001;
                    if !(tau_g < 1.0) {
                        return Err(c.key(
                            "leg_ctrl.zeta",
                            format!(
                                "with the servo's lag (schedule.servo_lag_s = {} s) no damping \
                                 stabilises the adaptation of leg {name} unless zeta < k / tau = \
                                 {:.5}; zeta = {}",
                                sc.servo_lag_s,
                                0.001 / sc.servo_lag_s,
                                self.zeta
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}
