//! The single-leg rig (paper Fig. 10): five legs stand, `rig_leg` steps in place.

use crate::{trajectory, FootPlan};
use hexmesh_config::{GaitKind, PlannerConfig, RigProfile};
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
        })
    }

    /// The stepping leg's plan over its stance point `st` at rig time `tau`.
    pub fn plan(&self, st: [f64; 2], tau: f64) -> FootPlan {
        let t = self.step_time;
        let t_sw = (t - self.transition_time) / 2.0;
        let s = tau.rem_euclid(t);
        let h = self.body_height;
        if s < t_sw {
            let (l, dl) = trajectory::lift(s / t_sw);
            FootPlan {
                pos: [st[0], st[1], -h + self.lift_height * l],
                vel: [0.0, 0.0, self.lift_height * dl / t_sw],
                phase: phase::SWING,
                fixed: None,
                share: 1.0,
            }
        } else {
            let support = s - t_sw - self.transition_time;
            let f0 = self.transition_force;
            FootPlan {
                pos: [st[0], st[1], -h],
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
}
