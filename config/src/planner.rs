//! `[planner]`: gait, step, torso height and attitude, and its `[planner.posture]` and
//! `[planner.avoid]` tables.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use hexmesh_robot::LEG_NAMES;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Stand-up time from resting torso to `body_height`, s.
    #[schemars(range(max = 600.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub stand_time_s: f64,
    /// Pause after standing before walking, s.
    #[schemars(range(min = 0.0, max = 600.0), extend("x-unit" = "s"))]
    pub settle_time_s: f64,
    /// Torso centre above the ground plane, m (paper: 0.2-0.5, 0.4 nominal).
    #[schemars(range(max = 2.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
    pub body_height: f64,
    /// Foot travel in the torso frame per swing, m (paper: 0.8).
    #[schemars(range(max = 5.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
    pub step_length: f64,
    /// Time of one step (two legs swing, then six-leg co-support), s (paper: 3).
    #[schemars(range(max = 60.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "s"))]
    pub step_time_s: f64,
    /// Six-leg co-support at the end of each step, s.
    #[schemars(range(min = 0.0), extend("x-unit" = "s"))]
    pub transition_time_s: f64,
    /// Swing lift height, m (paper: 0.3).
    #[schemars(range(min = 0.0, max = 2.0), extend("x-unit" = "m"))]
    pub lift_height: f64,
    /// Expected force of a leg in the transition phase, N (paper: 6000).
    #[schemars(range(min = 0.0, max = 1000000.0), extend("x-unit" = "N"))]
    pub transition_force: f64,
    /// Least force the distribution gives a support leg, N (it keeps every foot pressing).
    #[serde(default = "default_force_floor")]
    #[schemars(range(min = 0.0), extend("exclusiveMaximum" = 100000.0, "x-unit" = "N"))]
    pub force_floor_n: f64,
    /// The support's rigid-body spring, N/m per foot: the part of the feet's measured offsets
    /// from their plan that a plane through them takes up (the torso's height, pitch and roll
    /// against the plan, which no foot force can change) asks the support that much less force
    /// per metre; 0: off (the force loops' common mode drifts). 1e4: IC's k_d (the project's
    /// choice; the paper has no such loop), so AD and AF hold the common mode as IC holds a foot.
    #[serde(default = "default_pose_stiffness")]
    #[schemars(range(min = 0.0, max = 1000000.0), extend("x-unit" = "N/m"))]
    pub pose_stiffness_n_m: f64,
    /// Its damper, N s/m per foot, on the rate of that plane. The adaptive laws' integral Z =
    /// zeta / dt makes the common mode (b_d + b) c'' + (k + Z b) c' + Z k c = 0: the spring alone
    /// rings (damping ratio 0.09 at b_d 3e4, zeta 0.01); 1e4 gives 0.87.
    #[serde(default = "default_pose_damping")]
    #[schemars(range(min = 0.0, max = 1000000.0), extend("x-unit" = "N s/m"))]
    pub pose_damping_n_s_m: f64,
    /// Steepest support plane the walk takes a step on, deg: on a steeper one (the estimator's
    /// ground, at the step's start) the step begins with every foot down, until the plane is a
    /// degree below it. 25: under atan 0.5 = 26.6 deg, the friction `[leg_ctrl.slip]` assumes
    /// (on a slope theta every foot must carry tan theta of its load along the ground).
    #[serde(default = "default_max_slope")]
    #[schemars(range(max = 60.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub max_slope_deg: f64,
    /// Lockstep: longest wait for the terrain estimate, ms.
    #[schemars(range(min = 1, max = 60000), extend("x-unit" = "ms"))]
    pub lockstep_input_timeout_ms: u64,
    /// `four-leg`: the paper's walking gait; `tripod`: three legs swing at a time, twice as fast
    /// for the same step; both with a six-leg co-support transition at the end of every step;
    /// `single-leg`: the force-tracking rig, five legs
    /// stand and `rig_leg` steps in place once per `step_time_s`.
    #[serde(default)]
    pub gait: GaitKind,
    #[serde(default = "default_rig_leg")]
    pub rig_leg: String,
    /// The rig leg's desired force in support: `distribution` (from the force distribution),
    /// `ramp` (transition_force + rig_ramp t) or `accelerating` (transition_force + rig_accel t^2),
    /// t from the start of support (paper Fig. 10).
    #[serde(default)]
    pub rig_profile: RigProfile,
    #[serde(default = "default_rig_ramp")]
    #[schemars(range(min = 0.0, max = 10000000.0), extend("x-unit" = "N/s"))]
    pub rig_ramp: f64,
    #[serde(default = "default_rig_accel")]
    #[schemars(range(min = 0.0, max = 100000000.0), extend("x-unit" = "N/s^2"))]
    pub rig_accel: f64,
    /// The rig leg's footholds, m from its stance point (torso x, y), one per step in turn, so
    /// that it lands on fresh ground (soil and sand remember their ruts); empty: in place.
    #[serde(default)]
    #[schemars(length(max = 16), extend("x-unit" = "m"))]
    pub rig_footholds: Vec<[f64; 2]>,
    /// Torso pitch relative to the horizontal, nose up positive, deg, taken on during the settle
    /// phase against the estimated slope (paper Table 3: 0 = level, the slope = parallel to the
    /// ground). Unset: the torso stays parallel to the ground.
    #[serde(default)]
    #[schemars(range(min = -30.0, max = 30.0), extend("x-unit" = "deg"))]
    pub torso_pitch_deg: Option<f64>,
    /// Torso roll relative to the horizontal, deg (eq. 2: positive lifts the left side), taken
    /// on like the pitch. Unset: parallel to the ground across the slope.
    #[serde(default)]
    #[schemars(range(min = -30.0, max = 30.0), extend("x-unit" = "deg"))]
    pub torso_roll_deg: Option<f64>,
    /// Obstacle avoidance and heading hold (paper section 2.2.1); absent: walk straight ahead.
    #[serde(default)]
    pub avoid: Option<AvoidConfig>,
    /// Energy-optimal posture (section 2.2.3): height and attitude chosen on the estimated
    /// slope, replacing `body_height` and `torso_pitch_deg` once standing.
    #[serde(default)]
    pub posture: Option<PostureConfig>,
    /// Touch-down reaction and load transfer in the walk (issue 20); absent: the feet follow
    /// the timeline whatever they meet.
    #[serde(default)]
    pub touchdown: Option<TouchdownConfig>,
    /// Friction cones in the force distribution (issue 20); absent: vertical forces only.
    #[serde(default)]
    pub friction: Option<FrictionConfig>,
}

/// `[planner.friction]`: every support foot is planned enough normal force to carry its
/// measured tangential force inside `margin` of its friction cone.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FrictionConfig {
    /// Lowest friction coefficient of the ground walked on.
    #[schemars(range(max = 5.0), extend("exclusiveMinimum" = 0.0))]
    pub mu_min: f64,
    /// Share of the cone a planned force may use, 0-1.
    #[schemars(range(max = 1.0), extend("exclusiveMinimum" = 0.0))]
    pub margin: f64,
}

/// `[planner.touchdown]`: how the walk answers the feet's measured forces.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TouchdownConfig {
    /// A foot descending in swing that carries more than this has landed: it stops where it
    /// is and its transition starts, N.
    #[schemars(range(max = 100000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "N"))]
    pub force_n: f64,
    /// A foot that reaches its planned touch-down without that force searches downward at
    /// this speed while the step waits, m/s, ...
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m/s"))]
    pub search_speed_m_s: f64,
    /// ... down to this far below its planned height, m; then the step goes on.
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "m"))]
    pub search_depth_m: f64,
    /// The last part of the six-leg co-support over which the group that swings next hands
    /// its load to the others (its share of the distribution ramps to zero), s.
    #[schemars(range(min = 0.0), extend("x-unit" = "s"))]
    pub unload_time_s: f64,
    /// A foot that still carries more than `lift_force_n` at its planned lift-off stays in
    /// support, planned no force, while the step waits, at most this long, s; then it swings
    /// (0: never waits).
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 10.0), extend("x-unit" = "s"))]
    pub lift_wait_s: f64,
    #[serde(default = "default_lift_force")]
    #[schemars(range(max = 100000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "N"))]
    pub lift_force_n: f64,
}

fn default_lift_force() -> f64 {
    500.0
}

/// `[planner.posture]`: limits of the posture search and the network that replaces it online.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PostureConfig {
    /// Weights file of the posture network (`hexmesh posture-train` writes it), relative to the
    /// launch file; absent: the direct optimisation only.
    #[serde(default)]
    pub net: Option<String>,
    /// Torso heights searched, m (paper: 0.2-0.5).
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 2.0, "x-unit" = "m"))]
    pub min_height_m: f64,
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 2.0, "x-unit" = "m"))]
    pub max_height_m: f64,
    /// Torso attitude searched relative to the slope, +- deg.
    #[schemars(range(max = 30.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub max_tilt_deg: f64,
    /// Safety zone: lowest torso corner above the support plane, m (eq. 7-10).
    #[schemars(range(min = 0.0), extend("x-unit" = "m"))]
    pub min_clearance_m: f64,
    /// Lowest stability margin over the stride, m (eq. 12-18).
    #[schemars(range(min = 0.0), extend("x-unit" = "m"))]
    pub min_nesm_m: f64,
    /// How fast the torso moves to a new posture: m/s and deg/s.
    #[schemars(extend("exclusiveMinimum" = 0.0, "x-unit" = "m/s"))]
    pub height_rate_m_s: f64,
    #[schemars(extend("exclusiveMinimum" = 0.0, "x-unit" = "deg/s"))]
    pub tilt_rate_deg_s: f64,
    /// The horizontal force the ground pushes each support foot inward with, per unit of its
    /// vertical force: [along the torso (front and rear legs), across it (all legs)]. The
    /// legs' internal forces: `tools/analysis/contact_ratio.py` measures them from the foot force
    /// sensors. Absent: vertical foot forces only.
    #[serde(default)]
    #[schemars(extend("items" = {"type": "number", "minimum": 0.0, "exclusiveMaximum": 1.0}))]
    pub contact_ratio: [f64; 2],
}

/// `[planner.avoid]`: walk a world heading, steer around reported obstacles (eq. 11), stop
/// when no safe heading is left.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AvoidConfig {
    /// Goal heading, world yaw, deg.
    #[serde(default)]
    #[schemars(range(min = -360.0, max = 360.0), extend("x-unit" = "deg"))]
    pub heading_deg: f64,
    /// R: obstacles nearer than this along a heading make it unsafe, m.
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 1000.0, "x-unit" = "m"))]
    pub safe_distance_m: f64,
    /// w_2: width of the robot's safe zone (feet included), m.
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 1000.0, "x-unit" = "m"))]
    pub zone_width_m: f64,
    /// Extra clearance the eq. 11 deflection aims for beyond w_2 / 2, m.
    #[schemars(range(min = 0.0), extend("x-unit" = "m"))]
    pub margin_m: f64,
    /// Largest torso yaw rate, deg/s (turning also slows the walk so that no foot travels
    /// more than the step length).
    #[schemars(extend("exclusiveMinimum" = 0.0, "exclusiveMaximum" = 1000.0, "x-unit" = "deg/s"))]
    pub max_yaw_rate_deg_s: f64,
    /// Largest deflection from the goal heading, deg.
    #[schemars(range(max = 90.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub max_deflection_deg: f64,
    /// Obstacles up to this high are stepped onto, not avoided, m.
    #[schemars(range(min = 0.0), extend("x-unit" = "m"))]
    pub step_height_m: f64,
}

#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum RigProfile {
    #[default]
    Distribution,
    Ramp,
    Accelerating,
}

fn default_pose_stiffness() -> f64 {
    1e4
}

fn default_pose_damping() -> f64 {
    1e4
}

fn default_max_slope() -> f64 {
    25.0
}

fn default_force_floor() -> f64 {
    500.0
}

fn default_rig_ramp() -> f64 {
    4000.0
}

fn default_rig_accel() -> f64 {
    8000.0
}

#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum GaitKind {
    /// The paper's: three steps a cycle, two legs (LF+RM, LR+RF, LM+RR) swing in each.
    #[default]
    FourLeg,
    /// Two steps a cycle, three legs (LF+LR+RM, LM+RF+RR) swing in each.
    Tripod,
    SingleLeg,
}

/// Most footholds `planner.rig_footholds` takes.
pub const MAX_RIG_FOOTHOLDS: usize = 16;

fn default_rig_leg() -> String {
    "LM".into()
}

impl PlannerConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        if let Some(p) = &self.posture {
            for (key, set) in [
                ("planner.torso_pitch_deg", self.torso_pitch_deg.is_some()),
                ("planner.torso_roll_deg", self.torso_roll_deg.is_some()),
            ] {
                if set {
                    return Err(c.key(
                        key,
                        "[planner.posture] chooses the attitude: set one or the other",
                    ));
                }
            }
            p.validate(c)?;
        }
        if let Some(t) = &self.touchdown {
            if !(t.unload_time_s <= self.transition_time_s) {
                return Err(c.key(
                    "planner.touchdown.unload_time_s",
                    "must be in [0, transition_time_s]",
                ));
            }
        }
        if !LEG_NAMES.contains(&self.rig_leg.as_str()) {
            return Err(c.key(
                "planner.rig_leg",
                format!("not a leg: one of {LEG_NAMES:?}"),
            ));
        }
        let near = |h: &[f64; 2]| h.iter().all(|v| v.abs() <= 1.0);
        if self.rig_footholds.len() > MAX_RIG_FOOTHOLDS || !self.rig_footholds.iter().all(near) {
            return Err(c.key(
                "planner.rig_footholds",
                format!("at most {MAX_RIG_FOOTHOLDS} footholds, each [x, y] within 1 m"),
            ));
        }
        if !(self.transition_time_s >= 0.0 && self.transition_time_s < self.step_time_s) {
            return Err(c.key("planner.transition_time_s", "must be in [0, step_time_s)"));
        }
        Ok(())
    }
}

impl PostureConfig {
    fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        let p = self;
        if !(p.min_height_m < p.max_height_m) {
            return Err(c.key(
                "planner.posture.min_height_m",
                "heights: 0 < min_height_m < max_height_m < 2 m",
            ));
        }
        if p.net.as_deref() == Some("") {
            return Err(c.key("planner.posture.net", "an empty path"));
        }
        Ok(())
    }
}
