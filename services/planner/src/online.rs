//! The torso posture online: the low-passed slope, the energy-optimal posture (the network
//! inside its trained slopes, else the direct search one evaluation per cycle), the safety-zone
//! lift, and the torso's attitude and height each cycle.

use crate::posture;
use hexmesh_config::{GaitKind, PlannerConfig};
use hexmesh_robot::{Cycle, RobotModel};
use ipc_types::TerrainEstimate;
use nalgebra::Rotation3;

/// Time constant of the slope the torso posture is set against, s.
const SLOPE_FILTER_S: f64 = 0.5;

/// Stride sampling of the planner's own posture search (the fallback), s.
pub const POSTURE_SEARCH_DT: f64 = 0.25;

/// A new search starts when the slope has moved this far from the last one's, rad.
const RESEARCH_SLOPE: f64 = 0.5 * core::f64::consts::PI / 180.0;

/// The energy-optimal posture online: the network inside its trained slopes, else the direct
/// search, one evaluation per cycle; the torso moves to the target at limited rates.
#[derive(Debug, Clone)]
pub(crate) struct PostureState {
    pub(crate) model: posture::EnergyModel,
    pub(crate) net: Option<posture::Net>,
    pub(crate) search: Option<posture::Search>,
    pub(crate) target: Option<posture::Posture>,
    pub(crate) current: Option<posture::Posture>,
    /// Largest change per cycle: m, rad.
    pub(crate) rate: [f64; 2],
    pub(crate) net_cycles: u64,
    pub(crate) searches: u64,
    /// The last search found no feasible posture (the target is kept).
    pub(crate) infeasible: bool,
    /// Height added to the target to keep the safety zone against the estimated ground, m.
    pub(crate) lift: f64,
}

/// How fast the safety-zone lift answers a clearance deficit, and gives way again once the
/// torso clears: m/s per m of deficit or surplus, 1 / s.
const LIFT_RISE: f64 = 5.0;
const LIFT_FALL: f64 = 0.2;

/// What the posture chooser did, for the planner's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PostureReport {
    pub current: Option<posture::Posture>,
    pub target: Option<posture::Posture>,
    pub net_cycles: u64,
    pub searches: u64,
    pub infeasible: bool,
    /// Height added for the safety zone against the estimated ground, m.
    pub lift: f64,
}

impl PostureState {
    /// The safety zone (eq. 7-10) against the ground the estimator sees: a soft patch under
    /// one foot or a bump the stride model does not know can bring the torso nearer than
    /// `min_clearance_m`; then the target height rises (integral action) until it clears, and
    /// sinks back once it is not needed.
    fn guard(&mut self, clearance: Option<f64>, dt: f64) {
        let c = self.model.config();
        if let Some(clear) = clearance.filter(|c| c.is_finite()) {
            let most = c.max_height_m - c.min_height_m;
            let deficit = c.min_clearance_m - clear;
            let gain = if deficit > 0.0 { LIFT_RISE } else { LIFT_FALL };
            self.lift = (self.lift + gain * deficit * dt).clamp(0.0, most);
        }
    }

    /// Updates the target for `slope`: the network when it covers the slope, else one step of
    /// the direct search (restarted when the slope has moved on).
    fn choose(&mut self, slope: &posture::Slope) {
        if let Some(net) = self.net.filter(|n| n.in_range(slope)) {
            self.target = Some(self.model.limit(&net.eval(slope), slope));
            self.net_cycles += 1;
            self.search = None;
            return;
        }
        let moved = |s: &posture::Search| {
            let o = s.slope();
            (o.pitch - slope.pitch)
                .abs()
                .max((o.roll - slope.roll).abs())
                > RESEARCH_SLOPE
        };
        if self.search.as_ref().is_none_or(moved) {
            self.search = Some(posture::Search::new(*slope));
            self.searches += 1;
        }
        if let Some(s) = &mut self.search {
            if let Some(done) = s.advance(&self.model, 1) {
                match done {
                    Some(p) => (self.target, self.infeasible) = (Some(p), false),
                    None => self.infeasible = true,
                }
            }
        }
    }
}

/// The torso's posture against the ground its feet stand on: the low-passed slope and
/// clearance of the support plane, and the energy-optimal posture ([`PostureState`]), the
/// configured fixed angles, or parallel at the body height.
#[derive(Debug, Clone)]
pub(crate) struct TorsoPosture {
    /// The control cycle, s.
    dt: f64,
    body_height: f64,
    gait: GaitKind,
    /// `torso_pitch_deg`, `torso_roll_deg`.
    fixed: (Option<f64>, Option<f64>),
    /// Low-passed estimated slope (pitch, roll), rad, once there is one.
    slope: Option<[f64; 2]>,
    /// The estimator's last torso clearance above the ground, m (eq. 7-10).
    clearance: Option<f64>,
    optimal: Option<PostureState>,
}

impl TorsoPosture {
    pub fn new(cfg: &PlannerConfig, cycle: Cycle, robot: &RobotModel) -> Self {
        TorsoPosture {
            dt: cycle.s(),
            body_height: cfg.body_height,
            gait: cfg.gait,
            fixed: (cfg.torso_pitch_deg, cfg.torso_roll_deg),
            slope: None,
            clearance: None,
            optimal: cfg.posture.as_ref().map(|pc| PostureState {
                model: crate::energy_model(cfg, cycle, pc, robot, POSTURE_SEARCH_DT),
                net: None,
                search: None,
                target: None,
                current: None,
                rate: [
                    pc.height_rate_m_s * cycle.s(),
                    pc.tilt_rate_deg_s.to_radians() * cycle.s(),
                ],
                net_cycles: 0,
                searches: 0,
                infeasible: false,
                lift: 0.0,
            }),
        }
    }

    /// Takes the cycle's support plane into the low-passed slope. The feet are planned on the
    /// plane they stand on (eq. 4-5), not on the ground before they sank (`slope_pitch`): the
    /// torso's attitude against its feet is what the legs set.
    pub fn take(&mut self, terrain: Option<&TerrainEstimate>) {
        if let Some(t) = terrain.filter(|t| t.plane_valid == 1) {
            let k = self.dt / SLOPE_FILTER_S;
            let (pitch, roll) = hexmesh_robot::geometry::Plane {
                a: t.plane,
                residual: t.residual,
            }
            .slope();
            let now = [pitch, roll];
            self.clearance = Some(t.clearance);
            self.slope = Some(match self.slope {
                Some(f) => [f[0] + k * (now[0] - f[0]), f[1] + k * (now[1] - f[1])],
                None => now,
            });
        }
    }

    /// The torso's attitude against the ground frame the feet are planned in (rel = R_g^T R_t)
    /// and its height: level at `body_height` until `standing`; then the energy-optimal
    /// posture, or the fixed angles taken on by the `settled` weight (0 to 1), or parallel.
    pub fn pose(&mut self, standing: bool, settled: f64) -> (Rotation3<f64>, f64) {
        let level = (Rotation3::identity(), self.body_height);
        let Some(slope) = self.slope else {
            return level;
        };
        if !standing {
            return level;
        }
        if let Some(ps) = &mut self.optimal {
            let s = posture::Slope {
                pitch: slope[0],
                roll: slope[1],
            };
            ps.choose(&s);
            ps.guard(self.clearance, self.dt);
            let parallel = posture::Posture {
                height: self.body_height,
                pitch: s.pitch,
                roll: s.roll,
            };
            let mut target = ps.target.unwrap_or(parallel);
            let top = ps.model.config().max_height_m;
            target.height = (target.height + ps.lift).min(top);
            let cur = ps.current.get_or_insert(parallel);
            let step = |v: &mut f64, to: f64, max: f64| *v += (to - *v).clamp(-max, max);
            step(&mut cur.height, target.height, ps.rate[0]);
            step(&mut cur.pitch, target.pitch, ps.rate[1]);
            step(&mut cur.roll, target.roll, ps.rate[1]);
            let rel = posture::attitude(s.roll, s.pitch).inverse()
                * posture::attitude(cur.roll, cur.pitch);
            return (rel, cur.height);
        }
        let (pitch, roll) = self.fixed;
        if pitch.is_none() && roll.is_none() {
            return level;
        }
        let w = settled;
        // from parallel to the ground towards the targets; rpy pitch is positive nose down
        let to = |target: Option<f64>, ground: f64| {
            target.map_or(ground, |t| ground + w * (t.to_radians() - ground))
        };
        let torso = posture::attitude(to(roll, slope[1]), to(pitch.map(|p| -p), slope[0]));
        (
            posture::attitude(slope[1], slope[0]).inverse() * torso,
            self.body_height,
        )
    }

    /// The posture chooser's state.
    pub fn report(&self) -> Option<PostureReport> {
        self.optimal.as_ref().map(|p| PostureReport {
            current: p.current,
            target: p.target,
            net_cycles: p.net_cycles,
            searches: p.searches,
            infeasible: p.infeasible,
            lift: p.lift,
        })
    }

    /// The network that replaces the posture search inside its trained slopes; refused when
    /// it was trained for another gait (the search is used instead).
    pub fn set_net(&mut self, net: posture::Net) -> Result<(), String> {
        if net.gait != self.gait {
            return Err(format!(
                "the posture network was trained for the {:?} gait, this walk is {:?}: \
                 using the direct search (retrain with hexmesh posture-train)",
                net.gait, self.gait
            ));
        }
        if let Some(p) = &mut self.optimal {
            p.net = Some(net);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::{cfg, sloped};
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    fn torso(cfg: &PlannerConfig) -> TorsoPosture {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        TorsoPosture::new(cfg, Cycle::default(), &robot)
    }

    fn angle(r: &Rotation3<f64>) -> f64 {
        r.angle()
    }

    /// Level at the body height until there is a plane and the robot stands; the first plane
    /// is taken whole, later ones low-passed with SLOPE_FILTER_S; an invalid one changes nothing.
    #[test]
    fn the_slope_is_low_passed_and_the_torso_is_level_until_standing() {
        let mut t = torso(&cfg());
        assert_eq!(t.pose(true, 1.0).1, 0.4);
        t.take(Some(&sloped(0.0)));
        assert_eq!(t.slope, Some([0.0, 0.0]));
        let ten = 10f64.to_radians();
        t.take(Some(&sloped(ten)));
        let k = 1e-3 / SLOPE_FILTER_S;
        let pitch = t.slope.unwrap()[0];
        assert!(
            (pitch.abs() - k * ten).abs() < 1e-6 * ten,
            "{pitch} against {}",
            k * ten
        );
        let invalid = TerrainEstimate {
            plane_valid: 0,
            ..sloped(0.3)
        };
        t.take(Some(&invalid));
        t.take(None);
        assert_eq!(t.slope.unwrap()[0], pitch);
        let (rel, h) = t.pose(false, 1.0);
        assert_eq!((angle(&rel), h), (0.0, 0.4));
    }

    /// Fixed angles: parallel to the ground before the settling (weight 0), the configured
    /// pitch against the world once settled (weight 1), at the body height.
    #[test]
    fn fixed_angles_are_taken_on_over_the_settling() {
        let mut t = torso(&PlannerConfig {
            torso_pitch_deg: Some(3.0),
            ..cfg()
        });
        let ground = 8f64.to_radians();
        t.take(Some(&sloped(ground)));
        let (rel, h) = t.pose(true, 0.0);
        assert!(angle(&rel) < 1e-12 && h == 0.4, "{rel:?}");
        let (rel, _) = t.pose(true, 1.0);
        let slope = t.slope.unwrap();
        let world = posture::attitude(slope[1], slope[0]) * rel;
        let want = posture::attitude(slope[1], -3f64.to_radians());
        assert!(angle(&(want.inverse() * world)) < 1e-12, "{world:?}");
        assert!(t.report().is_none());
    }
}
