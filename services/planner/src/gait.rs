//! The gait's timeline: while the torso still rests on the ground the leg groups step to
//! their starting offsets, then the robot stands up, settles, and walks (or the rig steps).

use crate::{trajectory, FootPlan, Planner};
use hexmesh_config::{GaitKind, PlannerConfig};
use ipc_types::{phase, LEGS};

/// Leg pairs that swing together in the four-leg gait, in order: (LF, RM), (LR, RF), (LM, RR).
pub const PAIRS: [[usize; 2]; 3] = [[0, 4], [2, 3], [1, 5]];
/// The tripod gait's two groups: (LF, LR, RM), (LM, RF, RR).
pub const TRIPODS: [[usize; 3]; 2] = [[0, 2, 4], [1, 3, 5]];

/// Where the timeline stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stage {
    /// The torso rests on the ground; the leg groups step to their starting offsets.
    Reposition,
    /// The torso rises to `body_height` (a cycloid over `stand_time_s`).
    StandUp,
    /// Standing still for `settle_time_s` (the torso takes on its posture).
    Settle,
    /// Walking, or the rig stepping.
    Walk,
}

/// The timeline's stages against time from the start, s: repositioning for one swing, the
/// stand-up, settling, then walking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    reposition_end: f64,
    stand_time: f64,
    settle_time: f64,
}

impl Timeline {
    /// The timeline of a gait whose swing lasts `swing_time`, standing up over `stand_time`
    /// and settling for `settle_time`, s.
    pub fn new(swing_time: f64, stand_time: f64, settle_time: f64) -> Self {
        Timeline {
            reposition_end: swing_time,
            stand_time,
            settle_time,
        }
    }

    pub fn reposition_end(&self) -> f64 {
        self.reposition_end
    }

    pub fn stand_end(&self) -> f64 {
        self.reposition_end + self.stand_time
    }

    /// Time walking starts, s.
    pub fn walk_start(&self) -> f64 {
        self.stand_end() + self.settle_time
    }

    /// The stage at `time`, s.
    pub(crate) fn stage(&self, time: f64) -> Stage {
        if time < self.reposition_end() {
            Stage::Reposition
        } else if time < self.stand_end() {
            Stage::StandUp
        } else if time < self.walk_start() {
            Stage::Settle
        } else {
            Stage::Walk
        }
    }

    /// Fraction of the weight the feet carry while standing up (the torso rests on the
    /// ground before): a cycloid from 0 to 1 over the stand-up.
    pub fn load_share(&self, time: f64) -> f64 {
        if time < self.reposition_end() {
            0.0
        } else {
            trajectory::cycloid((time - self.reposition_end()) / self.stand_time).0
        }
    }

    /// How far settling has gone at `time`: a cycloid from 0 at the stand-up's end to 1 at
    /// the walk's start.
    pub fn settled(&self, time: f64) -> f64 {
        trajectory::cycloid(((time - self.stand_end()) / self.settle_time).min(1.0)).0
    }
}

/// The gait's geometry: the swing groups, the feet's stance points, the body speed and the
/// groups' offsets that make the step length over each foot's support time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Gait {
    /// Nominal standing foot positions (x, y), torso frame, m.
    pub stance: [[f64; 2]; LEGS],
    /// Swing group of each leg, and the number of groups (steps per gait cycle).
    pub pair_of: [usize; LEGS],
    pub groups: usize,
    /// Body speed while walking, m/s.
    pub speed: f64,
    /// Body-frame x offset at touch-down.
    pub x_hi: f64,
    pub swing_time: f64,
    pub step_time: f64,
    pub step_length: f64,
}

impl Gait {
    pub fn new(cfg: &PlannerConfig, stance: [[f64; 2]; LEGS]) -> Gait {
        let t = cfg.step_time_s;
        let t_sw = t - cfg.transition_time_s;
        let mut pair_of = [0; LEGS];
        let groups = if cfg.gait == GaitKind::Tripod {
            for (p, legs) in TRIPODS.iter().enumerate() {
                legs.iter().for_each(|&l| pair_of[l] = p);
            }
            TRIPODS.len()
        } else {
            for (p, legs) in PAIRS.iter().enumerate() {
                legs.iter().for_each(|&l| pair_of[l] = p);
            }
            PAIRS.len()
        };
        let n = groups as f64;
        // a foot moves back by the step length over its support time n t - t_sw
        let speed = cfg.step_length / (n * t - t_sw);
        Gait {
            stance,
            pair_of,
            groups,
            speed,
            // the groups' starting offsets average to zero
            x_hi: (cfg.step_length + speed * (n - 1.0) * (n * t / 2.0 - t_sw)) / n,
            swing_time: t_sw,
            step_time: t,
            step_length: cfg.step_length,
        }
    }

    /// Support time of each foot per gait cycle, s.
    pub fn support_time(&self) -> f64 {
        self.groups as f64 * self.step_time - self.swing_time
    }

    /// Starting x offset of group `p`: group 0 lifts off at x_hi - a, group p has been down
    /// for (n - p) t - t_sw, moving back at the body speed.
    pub fn start_offset(&self, p: usize) -> f64 {
        if p == 0 {
            self.x_hi - self.step_length
        } else {
            let down = (self.groups - p) as f64 * self.step_time - self.swing_time;
            self.x_hi - self.speed * down
        }
    }
}

impl Planner {
    /// Starting x offset of group `p` (zero on the rig: nothing walks).
    pub(crate) fn start_offset(&self, p: usize) -> f64 {
        if self.rig.is_some() {
            0.0
        } else {
            self.walk.gait.start_offset(p)
        }
    }

    /// The touch-down reaction while repositioning: a descending foot carrying more than the
    /// threshold stands from then on (its plan goes on, the force loop takes it over).
    pub(crate) fn rest_feet(&mut self, time: f64, f: &[f64; LEGS]) {
        let Some(td) = &self.cfg.touchdown else {
            return;
        };
        if self.rig.is_some() || self.stage(time) != Stage::Reposition {
            return;
        }
        let descending = time > self.reposition_end() / 2.0;
        for (rested, &f) in self.rested.iter_mut().zip(f) {
            if !*rested && descending && f > td.force_n {
                *rested = true;
                self.touchdowns.early += 1;
            }
        }
        // a stepping foot still loaded as it lifts (the torso settling onto soft ground)
        // stands, planned nothing, until it has unloaded; then it swings on
        let waits = td.lift_wait_s > 0.0 && !descending;
        for (unloading, &f) in self.unloading.iter_mut().zip(f) {
            let loaded = waits && f > td.lift_force_n;
            if loaded && !*unloading {
                self.touchdowns.lift_waits += 1;
            }
            *unloading = loaded;
        }
    }

    pub(crate) fn reposition_end(&self) -> f64 {
        self.timeline.reposition_end()
    }

    pub(crate) fn stand_end(&self) -> f64 {
        self.timeline.stand_end()
    }

    /// Time walking starts, s.
    pub fn walk_start(&self) -> f64 {
        self.timeline.walk_start()
    }

    /// The stage of the timeline at `time`, s.
    pub(crate) fn stage(&self, time: f64) -> Stage {
        self.timeline.stage(time)
    }

    /// One foot at `time` before walking, and every foot on the rig (walking feet come from
    /// `walk_plan`).
    pub(crate) fn foot_plan(&self, leg: usize, time: f64) -> FootPlan {
        let gait = &self.walk.gait;
        let st = gait.stance[leg];
        let x0 = self.start_offset(gait.pair_of[leg]);
        let (h, rest) = (self.cfg.body_height, self.rest_height);
        let stage = self.stage(time);
        match stage {
            // torso on the ground: the groups step to their starting offsets
            Stage::Reposition if x0.abs() < 1e-9 => FootPlan {
                pos: [st[0], st[1], -rest],
                vel: [0.0; 3],
                phase: phase::STAND,
                fixed: None,
                share: 1.0,
            },
            Stage::Reposition => {
                let u = time / gait.swing_time;
                let (c, dc) = trajectory::cycloid(u);
                let (l, dl) = trajectory::lift(u);
                let lift = self.cfg.lift_height / 2.0;
                FootPlan {
                    pos: [st[0] + x0 * c, st[1], -rest + lift * l],
                    vel: [x0 * dc / gait.swing_time, 0.0, lift * dl / gait.swing_time],
                    // a foot that met the ground already stands (the touch-down reaction)
                    phase: if self.rested[leg] || self.unloading[leg] {
                        phase::STAND
                    } else {
                        phase::SWING
                    },
                    fixed: None,
                    share: if self.unloading[leg] { 0.0 } else { 1.0 },
                }
            }
            Stage::Walk if self.rig.is_some() => match self.rig {
                Some(r) if r.leg == leg => r.plan(st, time - self.walk_start()),
                _ => FootPlan {
                    pos: [st[0], st[1], -h],
                    vel: [0.0; 3],
                    phase: phase::SUPPORT,
                    fixed: None,
                    share: 1.0,
                },
            },
            // the torso rises from resting to `body_height`, then holds it
            Stage::StandUp | Stage::Settle | Stage::Walk => {
                let u = ((time - self.reposition_end()) / self.cfg.stand_time_s).min(1.0);
                let (c, dc) = trajectory::cycloid(u);
                let vz = if stage == Stage::StandUp {
                    -(h - rest) * dc / self.cfg.stand_time_s
                } else {
                    0.0
                };
                // the end of settling: the group that swings first hands its load over
                let share = match self.walk.handover(self.walk_start() - time) {
                    Some(r) if stage == Stage::Settle && gait.pair_of[leg] == 0 => r,
                    _ => 1.0,
                };
                FootPlan {
                    pos: [st[0] + x0, st[1], -rest - (h - rest) * c],
                    vel: [0.0, 0.0, vz],
                    phase: phase::STAND,
                    fixed: None,
                    share,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timeline_repositions_stands_up_settles_then_walks() {
        let t = Timeline::new(2.5, 4.0, 1.0);
        assert_eq!(
            (t.reposition_end(), t.stand_end(), t.walk_start()),
            (2.5, 6.5, 7.5)
        );
        let stages: Vec<Stage> = [0.0, 2.4999, 2.5, 6.4999, 6.5, 7.4999, 7.5, 100.0]
            .iter()
            .map(|&s| t.stage(s))
            .collect();
        use Stage::*;
        assert_eq!(
            stages,
            [Reposition, Reposition, StandUp, StandUp, Settle, Settle, Walk, Walk]
        );
    }

    #[test]
    fn the_feet_take_the_weight_over_the_stand_up_and_settling_ends_at_the_walk() {
        let t = Timeline::new(2.5, 4.0, 1.0);
        assert_eq!(t.load_share(1.0), 0.0);
        assert_eq!(t.load_share(2.5), 0.0);
        assert!((t.load_share(6.5) - 1.0).abs() < 1e-12);
        let shares: Vec<f64> = (0..=40)
            .map(|k| t.load_share(2.5 + 0.1 * k as f64))
            .collect();
        assert!(shares.windows(2).all(|w| w[1] >= w[0]), "{shares:?}");
        assert_eq!(t.settled(6.5), 0.0);
        assert!((t.settled(7.5) - 1.0).abs() < 1e-12 && t.settled(50.0) == t.settled(7.5));
    }

    /// Four-leg and tripod gaits: three and two groups, every leg in one; the body covers the
    /// step length over a foot's support time; the groups' starting offsets average to zero
    /// and group 0 starts a full step length behind its touch-down offset.
    #[test]
    fn the_gaits_groups_speed_and_offsets() {
        let stance = [[0.0; 2]; LEGS];
        for (kind, groups) in [(GaitKind::FourLeg, 3), (GaitKind::Tripod, 2)] {
            let cfg = PlannerConfig {
                gait: kind,
                ..crate::tests::cfg()
            };
            let g = Gait::new(&cfg, stance);
            assert_eq!(g.groups, groups);
            for p in 0..groups {
                assert!(g.pair_of.contains(&p), "{kind:?}: group {p} is empty");
            }
            let support = g.support_time();
            assert!((support - (groups as f64 * 3.0 - 2.5)).abs() < 1e-12);
            assert!((g.speed * support - cfg.step_length).abs() < 1e-12);
            let mean = (0..groups).map(|p| g.start_offset(p)).sum::<f64>() / groups as f64;
            assert!(mean.abs() < 1e-12, "{kind:?}: offsets average {mean}");
            assert!((g.start_offset(0) - (g.x_hi - cfg.step_length)).abs() < 1e-15);
        }
    }
}
