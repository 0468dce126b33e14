//! The torso posture online: the low-passed slope, the energy-optimal posture (the network
//! inside its trained slopes, else the direct search one evaluation per cycle), the safety-zone
//! lift, and the torso's attitude and height each cycle.

use crate::{posture, Planner};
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

impl Planner {
    /// Takes the cycle's support plane into the low-passed slope. The feet are planned on the
    /// plane they stand on (eq. 4-5), not on the ground before they sank (`slope_pitch`): the
    /// torso's attitude against its feet is what the legs set.
    pub(crate) fn filter_slope(&mut self, terrain: Option<&TerrainEstimate>) {
        if let Some(t) = terrain.filter(|t| t.plane_valid == 1) {
            let k = self.cycle.s() / SLOPE_FILTER_S;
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
    /// and its height, once standing: the energy-optimal posture, or `torso_pitch_deg` and
    /// `torso_roll_deg` taken on over the settle phase, or parallel at `body_height`.
    pub(crate) fn torso_pose(&mut self, time: f64) -> (Rotation3<f64>, f64) {
        let level = (Rotation3::identity(), self.cfg.body_height);
        let Some(slope) = self.slope else {
            return level;
        };
        if time <= self.stand_end() {
            return level;
        }
        if let Some(ps) = &mut self.posture {
            let s = posture::Slope {
                pitch: slope[0],
                roll: slope[1],
            };
            ps.choose(&s);
            ps.guard(self.clearance, self.cycle.s());
            let parallel = posture::Posture {
                height: self.cfg.body_height,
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
        let (pitch, roll) = (self.cfg.torso_pitch_deg, self.cfg.torso_roll_deg);
        if pitch.is_none() && roll.is_none() {
            return level;
        }
        let w = self.timeline.settled(time);
        // from parallel to the ground towards the targets; rpy pitch is positive nose down
        let to = |target: Option<f64>, ground: f64| {
            target.map_or(ground, |t| ground + w * (t.to_radians() - ground))
        };
        let torso = posture::attitude(to(roll, slope[1]), to(pitch.map(|p| -p), slope[0]));
        (
            posture::attitude(slope[1], slope[0]).inverse() * torso,
            self.cfg.body_height,
        )
    }

    /// The posture chooser's state.
    pub fn posture_report(&self) -> Option<PostureReport> {
        self.posture.as_ref().map(|p| PostureReport {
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
    pub fn set_posture_net(&mut self, net: posture::Net) -> Result<(), String> {
        if net.gait != self.cfg.gait {
            return Err(format!(
                "the posture network was trained for the {:?} gait, this walk is {:?}: \
                 using the direct search (retrain with hexmesh posture-train)",
                net.gait, self.cfg.gait
            ));
        }
        if let Some(p) = &mut self.posture {
            p.net = Some(net);
        }
        Ok(())
    }
}
