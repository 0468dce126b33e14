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
    pub stand_time_s: f64,
    /// Pause after standing before walking, s.
    pub settle_time_s: f64,
    /// Torso centre above the ground plane, m (paper: 0.2-0.5, 0.4 nominal).
    pub body_height: f64,
    /// Foot travel in the torso frame per swing, m (paper: 0.8).
    pub step_length: f64,
    /// Time of one step (two legs swing, then six-leg co-support), s (paper: 3).
    pub step_time_s: f64,
    /// Six-leg co-support at the end of each step, s.
    pub transition_time_s: f64,
    /// Swing lift height, m (paper: 0.3).
    pub lift_height: f64,
    /// Expected force of a leg in the transition phase, N (paper: 6000).
    pub transition_force: f64,
    /// Least force the distribution gives a support leg, N (it keeps every foot pressing).
    #[serde(default = "default_force_floor")]
    pub force_floor_n: f64,
    /// The support's rigid-body spring, N/m per foot: the part of the feet's measured offsets
    /// from their plan that a plane through them takes up (the torso's height, pitch and roll
    /// against the plan, which no foot force can change) asks the support that much less force
    /// per metre; 0: off (the force loops' common mode drifts). 1e4: IC's k_d (the project's
    /// choice; the paper has no such loop), so AD and AF hold the common mode as IC holds a foot.
    #[serde(default = "default_pose_stiffness")]
    pub pose_stiffness_n_m: f64,
    /// Its damper, N s/m per foot, on the rate of that plane. The adaptive laws' integral Z =
    /// zeta / dt makes the common mode (b_d + b) c'' + (k + Z b) c' + Z k c = 0: the spring alone
    /// rings (damping ratio 0.09 at b_d 3e4, zeta 0.01); 1e4 gives 0.87.
    #[serde(default = "default_pose_damping")]
    pub pose_damping_n_s_m: f64,
    /// Lockstep: longest wait for the terrain estimate, ms.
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
    pub rig_ramp: f64,
    #[serde(default = "default_rig_accel")]
    pub rig_accel: f64,
    /// Torso pitch relative to the horizontal, nose up positive, deg, taken on during the settle
    /// phase against the estimated slope (paper Table 3: 0 = level, the slope = parallel to the
    /// ground). Unset: the torso stays parallel to the ground.
    #[serde(default)]
    pub torso_pitch_deg: Option<f64>,
    /// Torso roll relative to the horizontal, deg (eq. 2: positive lifts the left side), taken
    /// on like the pitch. Unset: parallel to the ground across the slope.
    #[serde(default)]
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
    pub mu_min: f64,
    /// Share of the cone a planned force may use, 0-1.
    pub margin: f64,
}

/// `[planner.touchdown]`: how the walk answers the feet's measured forces.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TouchdownConfig {
    /// A foot descending in swing that carries more than this has landed: it stops where it
    /// is and its transition starts, N.
    pub force_n: f64,
    /// A foot that reaches its planned touch-down without that force searches downward at
    /// this speed while the step waits, m/s, ...
    pub search_speed_m_s: f64,
    /// ... down to this far below its planned height, m; then the step goes on.
    pub search_depth_m: f64,
    /// The last part of the six-leg co-support over which the group that swings next hands
    /// its load to the others (its share of the distribution ramps to zero), s.
    pub unload_time_s: f64,
    /// A foot that still carries more than `lift_force_n` at its planned lift-off stays in
    /// support, planned no force, while the step waits, at most this long, s; then it swings
    /// (0: never waits).
    #[serde(default)]
    pub lift_wait_s: f64,
    #[serde(default = "default_lift_force")]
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
    pub min_height_m: f64,
    pub max_height_m: f64,
    /// Torso attitude searched relative to the slope, +- deg.
    pub max_tilt_deg: f64,
    /// Safety zone: lowest torso corner above the support plane, m (eq. 7-10).
    pub min_clearance_m: f64,
    /// Lowest stability margin over the stride, m (eq. 12-18).
    pub min_nesm_m: f64,
    /// How fast the torso moves to a new posture: m/s and deg/s.
    pub height_rate_m_s: f64,
    pub tilt_rate_deg_s: f64,
    /// The horizontal force the ground pushes each support foot inward with, per unit of its
    /// vertical force: [along the torso (front and rear legs), across it (all legs)]. The
    /// legs' internal forces: `tools/analysis/contact_ratio.py` measures them from the foot force
    /// sensors. Absent: vertical foot forces only.
    #[serde(default)]
    pub contact_ratio: [f64; 2],
}

/// `[planner.avoid]`: walk a world heading, steer around reported obstacles (eq. 11), stop
/// when no safe heading is left.
#[derive(Debug, Clone, Deserialize, PartialEq, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AvoidConfig {
    /// Goal heading, world yaw, deg.
    #[serde(default)]
    pub heading_deg: f64,
    /// R: obstacles nearer than this along a heading make it unsafe, m.
    pub safe_distance_m: f64,
    /// w_2: width of the robot's safe zone (feet included), m.
    pub zone_width_m: f64,
    /// Extra clearance the eq. 11 deflection aims for beyond w_2 / 2, m.
    pub margin_m: f64,
    /// Largest torso yaw rate, deg/s (turning also slows the walk so that no foot travels
    /// more than the step length).
    pub max_yaw_rate_deg_s: f64,
    /// Largest deflection from the goal heading, deg.
    pub max_deflection_deg: f64,
    /// Obstacles up to this high are stepped onto, not avoided, m.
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

fn default_rig_leg() -> String {
    "LM".into()
}

impl PlannerConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        c.above(&[
            ("planner.stand_time_s", self.stand_time_s, 0.0, 600.0, "s"),
            ("planner.body_height", self.body_height, 0.0, 2.0, "m"),
            ("planner.step_length", self.step_length, 0.0, 5.0, "m"),
            ("planner.step_time_s", self.step_time_s, 0.0, 60.0, "s"),
        ])?;
        c.within(&[
            ("planner.settle_time_s", self.settle_time_s, 0.0, 600.0, "s"),
            ("planner.lift_height", self.lift_height, 0.0, 2.0, "m"),
            (
                "planner.transition_force",
                self.transition_force,
                0.0,
                1e6,
                "N",
            ),
            (
                "planner.lockstep_input_timeout_ms",
                self.lockstep_input_timeout_ms as f64,
                1.0,
                60_000.0,
                "ms",
            ),
            ("planner.rig_ramp", self.rig_ramp, 0.0, 1e7, "N/s"),
            ("planner.rig_accel", self.rig_accel, 0.0, 1e8, "N/s^2"),
        ])?;
        if self.torso_pitch_deg.is_some_and(|p| !(p.abs() <= 30.0)) {
            return Err(c.key("planner.torso_pitch_deg", "within +-30 deg"));
        }
        if self.torso_roll_deg.is_some_and(|r| !(r.abs() <= 30.0)) {
            return Err(c.key("planner.torso_roll_deg", "within +-30 deg"));
        }
        if !(self.force_floor_n >= 0.0 && self.force_floor_n < 1e5) {
            return Err(c.key("planner.force_floor_n", "within 0 to 100000 N"));
        }
        if !(self.pose_stiffness_n_m >= 0.0 && self.pose_stiffness_n_m <= 1e6) {
            return Err(c.key("planner.pose_stiffness_n_m", "within 0 to 1e6 N/m"));
        }
        if !(self.pose_damping_n_s_m >= 0.0 && self.pose_damping_n_s_m <= 1e6) {
            return Err(c.key("planner.pose_damping_n_s_m", "within 0 to 1e6 N s/m"));
        }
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
        if let Some(a) = &self.avoid {
            a.validate(c)?;
        }
        if let Some(t) = &self.touchdown {
            c.above(&[
                ("planner.touchdown.force_n", t.force_n, 0.0, 1e5, "N"),
                (
                    "planner.touchdown.lift_force_n",
                    t.lift_force_n,
                    0.0,
                    1e5,
                    "N",
                ),
                (
                    "planner.touchdown.search_speed_m_s",
                    t.search_speed_m_s,
                    0.0,
                    10.0,
                    "m/s",
                ),
            ])?;
            c.within(&[
                (
                    "planner.touchdown.search_depth_m",
                    t.search_depth_m,
                    0.0,
                    1.0,
                    "m",
                ),
                (
                    "planner.touchdown.lift_wait_s",
                    t.lift_wait_s,
                    0.0,
                    10.0,
                    "s",
                ),
            ])?;
            if !(t.unload_time_s >= 0.0 && t.unload_time_s <= self.transition_time_s) {
                return Err(c.key(
                    "planner.touchdown.unload_time_s",
                    "must be in [0, transition_time_s]",
                ));
            }
        }
        if let Some(f) = &self.friction {
            c.above(&[
                ("planner.friction.mu_min", f.mu_min, 0.0, 5.0, ""),
                ("planner.friction.margin", f.margin, 0.0, 1.0, ""),
            ])?;
        }
        if !LEG_NAMES.contains(&self.rig_leg.as_str()) {
            return Err(c.key(
                "planner.rig_leg",
                format!("not a leg: one of {LEG_NAMES:?}"),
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
        if !(p.min_height_m > 0.0 && p.min_height_m < p.max_height_m && p.max_height_m < 2.0) {
            return Err(c.key(
                "planner.posture.min_height_m",
                "heights: 0 < min_height_m < max_height_m < 2 m",
            ));
        }
        if !(p.max_tilt_deg > 0.0 && p.max_tilt_deg <= 30.0) {
            return Err(c.key("planner.posture.max_tilt_deg", "within (0, 30] deg"));
        }
        if !(p.min_clearance_m >= 0.0 && p.min_nesm_m >= 0.0) {
            return Err(c.key(
                "planner.posture.min_clearance_m",
                "clearance and NESM limits must not be negative",
            ));
        }
        if !(p.height_rate_m_s > 0.0 && p.tilt_rate_deg_s > 0.0) {
            return Err(c.key("planner.posture.height_rate_m_s", "rates must be positive"));
        }
        if !p.contact_ratio.iter().all(|r| (0.0..1.0).contains(r)) {
            return Err(c.key(
                "planner.posture.contact_ratio",
                "two ratios within [0, 1): [along, across]",
            ));
        }
        if p.net.as_deref() == Some("") {
            return Err(c.key("planner.posture.net", "an empty path"));
        }
        Ok(())
    }
}

impl AvoidConfig {
    fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        let a = self;
        if !(a.heading_deg.abs() <= 360.0) {
            return Err(c.key("planner.avoid.heading_deg", "within +-360 deg"));
        }
        for (key, v) in [
            ("planner.avoid.safe_distance_m", a.safe_distance_m),
            ("planner.avoid.zone_width_m", a.zone_width_m),
            ("planner.avoid.max_yaw_rate_deg_s", a.max_yaw_rate_deg_s),
        ] {
            if !(v > 0.0 && v < 1e3) {
                return Err(c.key(key, "must be positive"));
            }
        }
        if !(a.margin_m >= 0.0 && a.step_height_m >= 0.0) {
            return Err(c.key(
                "planner.avoid.margin_m",
                "margin and step height not negative",
            ));
        }
        if !(a.max_deflection_deg > 0.0 && a.max_deflection_deg <= 90.0) {
            return Err(c.key("planner.avoid.max_deflection_deg", "within (0, 90] deg"));
        }
        Ok(())
    }
}
