//! The single-leg rig (paper Fig. 10): five legs stand, `rig_leg` steps in place.

use crate::{trajectory, FootPlan, Planner};
use hexmesh_config::RigProfile;
use ipc_types::phase;

impl Planner {
    /// The rig leg in `single-leg` mode at rig time `tau`: swing in place for the first half of
    /// the step without the transition, then transition, then support.
    pub(crate) fn rig_step(&self, st: [f64; 2], tau: f64) -> FootPlan {
        let t = self.cfg.step_time_s;
        let t_sw = (t - self.cfg.transition_time_s) / 2.0;
        let s = tau.rem_euclid(t);
        let h = self.cfg.body_height;
        if s < t_sw {
            let (l, dl) = trajectory::lift(s / t_sw);
            FootPlan {
                pos: [st[0], st[1], -h + self.cfg.lift_height * l],
                vel: [0.0, 0.0, self.cfg.lift_height * dl / t_sw],
                phase: phase::SWING,
                fixed: None,
                share: 1.0,
            }
        } else {
            let support = s - t_sw - self.cfg.transition_time_s;
            let f0 = self.cfg.transition_force;
            FootPlan {
                pos: [st[0], st[1], -h],
                vel: [0.0; 3],
                phase: if support < 0.0 {
                    phase::TRANSITION
                } else {
                    phase::SUPPORT
                },
                fixed: match self.cfg.rig_profile {
                    _ if support < 0.0 => None,
                    RigProfile::Distribution => None,
                    RigProfile::Ramp => Some(f0 + self.cfg.rig_ramp * support),
                    RigProfile::Accelerating => Some(f0 + self.cfg.rig_accel * support * support),
                },
                share: 1.0,
            }
        }
    }
}
