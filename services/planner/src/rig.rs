//! The single-leg rig (paper Fig. 10): five legs stand, `rig_leg` steps in place.

use crate::{trajectory, FootPlan};
use hexmesh_config::{GaitKind, PlannerConfig, RigProfile, MAX_RIG_FOOTHOLDS};
use ipc_types::phase;

/// The rig's stepping leg and its step: swing in place for the first half of the step
/// without the transition, then transition, then support under the rig's force profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rig {
    /// The stepping leg (0 LF .. 5 RR).
    pub leg: usize,
    step_time: f64,
    transition_time: f64,
    body_height: f64,
    lift_height: f64,
    transition_force: f64,
    profile: RigProfile,
    ramp: f64,
    accel: f64,
    /// Footholds from the stance point, one per step in turn (`n` of them; none: in place).
    footholds: [[f64; 2]; MAX_RIG_FOOTHOLDS],
    n: usize,
}

impl Rig {
    /// The rig of `cfg`, in `single-leg` mode only.
    pub fn new(cfg: &PlannerConfig) -> Option<Rig> {
        (cfg.gait == GaitKind::SingleLeg).then(|| Rig {
            leg: hexmesh_robot::LEG_NAMES
                .iter()
                .position(|n| *n == cfg.rig_leg)
                .unwrap_or(1),
            step_time: cfg.step_time_s,
            transition_time: cfg.transition_time_s,
            body_height: cfg.body_height,
            lift_height: cfg.lift_height,
            transition_force: cfg.transition_force,
            profile: cfg.rig_profile,
            ramp: cfg.rig_ramp,
            accel: cfg.rig_accel,
            footholds: core::array::from_fn(|i| {
                cfg.rig_footholds.get(i).copied().unwrap_or([0.0; 2])
            }),
            n: cfg.rig_footholds.len().min(MAX_RIG_FOOTHOLDS),
        })
    }

    /// Step `k`'s foothold from the stance point (before the first step: the stance point).
    fn foothold(&self, k: i64) -> [f64; 2] {
        if self.n == 0 || k < 0 {
            [0.0; 2]
        } else {
            self.footholds[k as usize % self.n]
        }
    }

    /// The stepping leg's plan over its stance point `st` at rig time `tau`.
    pub fn plan(&self, st: [f64; 2], tau: f64) -> FootPlan {
        let t = self.step_time;
        let t_sw = (t - self.transition_time) / 2.0;
        let s = tau.rem_euclid(t);
        let k = (tau / t).floor() as i64;
        let (from, to) = (self.foothold(k - 1), self.foothold(k));
        let h = self.body_height;
        if s < t_sw {
            let (l, dl) = trajectory::lift(s / t_sw);
            // across from the last foothold to this step's, on the walk's cycloid
            let (c, dc) = trajectory::cycloid(s / t_sw);
            let d = [to[0] - from[0], to[1] - from[1]];
            FootPlan {
                pos: [
                    st[0] + from[0] + d[0] * c,
                    st[1] + from[1] + d[1] * c,
                    -h + self.lift_height * l,
                ],
                vel: [
                    d[0] * dc / t_sw,
                    d[1] * dc / t_sw,
                    self.lift_height * dl / t_sw,
                ],
                phase: phase::SWING,
                fixed: None,
                share: 1.0,
            }
        } else {
            let support = s - t_sw - self.transition_time;
            let f0 = self.transition_force;
            FootPlan {
                pos: [st[0] + to[0], st[1] + to[1], -h],
                vel: [0.0; 3],
                phase: if support < 0.0 {
                    phase::TRANSITION
                } else {
                    phase::SUPPORT
                },
                fixed: match self.profile {
                    _ if support < 0.0 => None,
                    RigProfile::Distribution => None,
                    RigProfile::Ramp => Some(f0 + self.ramp * support),
                    RigProfile::Accelerating => Some(f0 + self.accel * support * support),
                },
                share: 1.0,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig(profile: RigProfile) -> Rig {
        let cfg = PlannerConfig {
            gait: GaitKind::SingleLeg,
            rig_leg: "RR".into(),
            rig_profile: profile,
            ..crate::tests::cfg()
        };
        Rig::new(&cfg).unwrap()
    }

    #[test]
    fn only_the_single_leg_mode_has_a_rig_and_it_steps_the_named_leg() {
        assert_eq!(Rig::new(&crate::tests::cfg()), None);
        assert_eq!(rig(RigProfile::Ramp).leg, 5);
    }

    /// One step: the swing lifts and lands in place over the first half of the step without
    /// the transition, the transition follows, then the support holds the foot at the body
    /// height with the profile's force (none before the support); every step the same.
    #[test]
    fn the_step_swings_in_place_then_transitions_then_supports_on_its_profile() {
        let r = rig(RigProfile::Ramp);
        let t_sw = (r.step_time - r.transition_time) / 2.0;
        let st = [0.3, -0.9];
        let at = |tau: f64| r.plan(st, tau);
        assert_eq!(at(0.0).phase, phase::SWING);
        let top = at(t_sw / 2.0);
        assert!(
            (top.pos[2] - (-r.body_height + r.lift_height)).abs() < 1e-9,
            "{top:?}"
        );
        assert_eq!(at(t_sw + 0.5 * r.transition_time).phase, phase::TRANSITION);
        assert_eq!(at(t_sw + 0.5 * r.transition_time).fixed, None);
        let support = 0.7;
        let p = at(t_sw + r.transition_time + support);
        assert_eq!(p.phase, phase::SUPPORT);
        assert_eq!((p.pos, p.vel), ([st[0], st[1], -r.body_height], [0.0; 3]));
        let near = |f: Option<f64>, want: f64| f.is_some_and(|f| (f - want).abs() < 1e-6);
        assert!(
            near(p.fixed, r.transition_force + r.ramp * support),
            "{p:?}"
        );
        let later = at(t_sw + r.transition_time + support + 3.0 * r.step_time);
        assert!(
            near(later.fixed, r.transition_force + r.ramp * support),
            "{later:?}"
        );
        let acc = rig(RigProfile::Accelerating).plan(st, t_sw + r.transition_time + support);
        let want = r.transition_force + r.accel * support * support;
        assert!(near(acc.fixed, want), "{acc:?}");
        let dist = rig(RigProfile::Distribution).plan(st, t_sw + r.transition_time + support);
        assert_eq!(dist.fixed, None);
    }

    /// The shipped rig's footholds: each reachable at the body height inside the joints'
    /// ranges, none within a plate's diameter (0.3 m) of another or of the stance point the leg
    /// stands up on, so that no step reloads a rut (the plant reloads from a rut whose centre
    /// lies within a foot radius), and all on the test patches of terrain/foam-patch.toml and
    /// soil-patch.toml with the plate inside.
    #[test]
    fn the_shipped_rig_footholds_are_fresh_and_reachable() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let l =
            hexmesh_config::Launch::load_with(&root.join("launch-single-leg.toml"), &[]).unwrap();
        let p = &l.file.planner;
        let robot =
            hexmesh_robot::RobotModel::from_str("robot.toml", hexmesh_robot::DEFAULT_ROBOT_TOML)
                .unwrap();
        let r = Rig::new(p).unwrap();
        let (leg, st) = (robot.legs[r.leg], robot.stance[r.leg]);
        let holds = &p.rig_footholds;
        assert!(holds.len() >= 10, "{holds:?}");
        // a closed tour of short steps, the first from the stance point
        assert!(holds[0][0].hypot(holds[0][1]) <= 0.35);
        for (i, h) in holds.iter().enumerate() {
            let g = holds[(i + 1) % holds.len()];
            assert!(
                (h[0] - g[0]).hypot(h[1] - g[1]) <= 0.3 + 1e-9,
                "{h:?} {g:?}"
            );
        }
        for (i, h) in holds.iter().enumerate() {
            let at = nalgebra::Vector3::new(st[0] + h[0], st[1] + h[1], -p.body_height);
            let q = leg.ik(&at).unwrap_or_else(|e| panic!("{h:?}: {e:?}"));
            for k in 0..3 {
                assert!(q[k] > leg.q_min[k] && q[k] < leg.q_max[k], "{h:?}: {q:?}");
            }
            for g in holds[..i].iter().chain([&[0.0, 0.0]]) {
                assert!(
                    (h[0] - g[0]).hypot(h[1] - g[1]) >= 0.3 - 1e-9,
                    "{h:?} {g:?}"
                );
            }
            // the patches: x in [-0.6, 0.6], y in [1.3, 2.4], the plate's 0.15 m inside
            let (x, y) = (st[0] + h[0], st[1] + h[1]);
            assert!(
                x.abs() <= 0.45 + 1e-9 && (1.45 - 1e-9..=2.25 + 1e-9).contains(&y),
                "{h:?}"
            );
        }
    }

    /// With footholds the foot lands on each in turn: step k's swing leaves step k - 1's
    /// foothold (the first leaves the stance point), crosses on the cycloid with its velocity
    /// the position's derivative, and lands with no speed; transition and support stay there;
    /// after the last foothold the first comes again.
    #[test]
    fn the_rig_foot_lands_on_its_footholds_in_turn() {
        let holds = vec![[0.3, 0.0], [0.3, -0.3], [-0.3, 0.2]];
        let cfg = PlannerConfig {
            gait: GaitKind::SingleLeg,
            rig_leg: "RR".into(),
            rig_footholds: holds.clone(),
            ..crate::tests::cfg()
        };
        let r = Rig::new(&cfg).unwrap();
        let t = r.step_time;
        let t_sw = (t - r.transition_time) / 2.0;
        let st = [-1.8, -1.4];
        let xy = |p: &FootPlan| [p.pos[0] - st[0], p.pos[1] - st[1]];
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9;
        for k in 0..7 {
            let t0 = k as f64 * t;
            let from = if k == 0 { [0.0; 2] } else { holds[(k - 1) % 3] };
            let to = holds[k % 3];
            assert!(close(xy(&r.plan(st, t0)), from), "step {k}");
            let mid = r.plan(st, t0 + 0.5 * t_sw);
            let half = [(from[0] + to[0]) / 2.0, (from[1] + to[1]) / 2.0];
            assert!(close(xy(&mid), half), "step {k}: {mid:?}");
            // the velocity is the derivative of the position
            let e = 1e-6;
            let (a, b) = (
                r.plan(st, t0 + 0.3 * t_sw - e),
                r.plan(st, t0 + 0.3 * t_sw + e),
            );
            let v = r.plan(st, t0 + 0.3 * t_sw).vel;
            for (i, v) in v.iter().enumerate() {
                assert!(
                    ((b.pos[i] - a.pos[i]) / (2.0 * e) - v).abs() < 1e-4,
                    "{k} {i}"
                );
            }
            let landed = r.plan(st, t0 + t_sw - 1e-9);
            assert!(landed.vel.iter().all(|v| v.abs() < 1e-6), "{landed:?}");
            for s in [t_sw + 0.1, t_sw + r.transition_time + 0.3] {
                let p = r.plan(st, t0 + s);
                assert!(p.phase != phase::SWING && close(xy(&p), to), "{k}: {p:?}");
            }
        }
    }
}
