//! The planner's logic: a function of the cycle and the terrain estimate (the torso pitch
//! keeps one low-passed slope).
//!
//! Timeline: while the torso still rests on the ground, the leg groups step to the gait's
//! starting offsets; then the robot stands up to `body_height`, settles, and walks: the
//! paper's four-leg-support gait (three steps a cycle, a pair of legs swings in each) or the
//! tripod gait (two steps a cycle, three legs swing in each), with a six-leg co-support
//! transition at the end of every step where the legs that just landed expect a constant
//! force. Desired forces come from the least-norm force distribution.
//!
//! The single-leg rig (paper Fig. 10) instead keeps five legs standing and steps `rig_leg` in
//! place once per `step_time_s`: swing, six-leg transition with the constant expected force,
//! then support with the distributed force.

pub mod distribution;
pub mod trajectory;

use hexmesh_config::{GaitKind, PlannerConfig, RigProfile};
use hexmesh_robot::RobotModel;
use ipc_types::{phase, Header, LegSetpoint, TerrainEstimate, LEGS};
use nalgebra::Vector3;

/// Leg pairs that swing together in the four-leg gait, in order: (LF, RM), (LR, RF), (LM, RR).
pub const PAIRS: [[usize; 2]; 3] = [[0, 4], [2, 3], [1, 5]];
/// The tripod gait's two groups: (LF, LR, RM), (LM, RF, RR).
pub const TRIPODS: [[usize; 3]; 2] = [[0, 2, 4], [1, 3, 5]];

pub struct PlannerInputs<'a> {
    /// The cycle the setpoints are for.
    pub cycle: u64,
    pub terrain: Option<&'a TerrainEstimate>,
}

pub struct Planner {
    cfg: PlannerConfig,
    stance: [[f64; 2]; LEGS],
    rest_height: f64,
    weight: f64,
    com: Vector3<f64>,
    /// Swing group of each leg, and the number of groups (steps per gait cycle).
    pair_of: [usize; LEGS],
    groups: usize,
    /// Body speed while walking, m/s.
    pub speed: f64,
    /// Body-frame x offset at touch-down.
    x_hi: f64,
    swing_time: f64,
    /// The rig's stepping leg, in `single-leg` mode.
    rig: Option<usize>,
    /// Low-passed estimated slope pitch, rad (for the torso pitch), once there is one.
    slope_pitch: std::cell::Cell<Option<f64>>,
}

/// Time constant of the slope the torso pitch is set against, s.
const SLOPE_FILTER_S: f64 = 0.5;

#[derive(Debug, Clone, Copy)]
struct Gait {
    x: f64,
    vx: f64,
    lift: f64,
    vz: f64,
    phase: u32,
}

/// One leg's plan at one instant, before forces.
#[derive(Debug, Clone, Copy)]
struct FootPlan {
    pos: [f64; 3],
    vel: [f64; 3],
    phase: u32,
    /// A desired force set by the plan (the rig's profiles), not by the distribution.
    fixed: Option<f64>,
}

impl Planner {
    pub fn new(cfg: &PlannerConfig, robot: &RobotModel) -> Self {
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
        Planner {
            cfg: cfg.clone(),
            stance: robot.stance,
            rest_height: robot.size.z / 2.0,
            weight: robot.weight(),
            com: robot.com,
            pair_of,
            groups,
            speed,
            // the groups' starting offsets average to zero
            x_hi: (cfg.step_length + speed * (n - 1.0) * (n * t / 2.0 - t_sw)) / n,
            swing_time: t_sw,
            rig: (cfg.gait == GaitKind::SingleLeg).then(|| {
                hexmesh_robot::LEG_NAMES
                    .iter()
                    .position(|n| *n == cfg.rig_leg)
                    .unwrap_or(1)
            }),
            slope_pitch: std::cell::Cell::new(None),
        }
    }

    /// Pitch of the torso relative to the ground frame the feet are planned in, rad (about +y,
    /// positive nose down): the target pitch against the filtered slope estimate, taken on over
    /// the settle phase.
    fn relative_pitch(&self, time: f64, terrain: Option<&TerrainEstimate>) -> f64 {
        let Some(target) = self.cfg.torso_pitch_deg else {
            return 0.0;
        };
        if let Some(t) = terrain.filter(|t| t.plane_valid == 1) {
            let k = 1e-3 / SLOPE_FILTER_S;
            let f = match self.slope_pitch.get() {
                Some(f) => f + k * (t.slope_pitch - f),
                None => t.slope_pitch,
            };
            self.slope_pitch.set(Some(f));
        }
        let Some(slope) = self.slope_pitch.get() else {
            return 0.0;
        };
        let w = if time <= self.stand_end() {
            0.0
        } else {
            trajectory::cycloid(((time - self.stand_end()) / self.cfg.settle_time_s).min(1.0)).0
        };
        // rpy pitch is positive nose down: the target nose up, against the ground's
        w * (-target.to_radians() - slope)
    }

    /// The rig leg in `single-leg` mode at rig time `tau`: swing in place for the first half of
    /// the step without the transition, then transition, then support.
    fn rig_step(&self, st: [f64; 2], tau: f64) -> FootPlan {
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
            }
        }
    }

    /// Starting x offset of a leg's pair (zero on the rig: nothing walks).
    fn start_offset(&self, p: usize) -> f64 {
        if self.rig.is_some() {
            0.0
        } else {
            self.gait(p, 0.0).x
        }
    }

    fn reposition_end(&self) -> f64 {
        self.swing_time
    }

    fn stand_end(&self) -> f64 {
        self.reposition_end() + self.cfg.stand_time_s
    }

    /// Time walking starts, s.
    pub fn walk_start(&self) -> f64 {
        self.stand_end() + self.cfg.settle_time_s
    }

    /// Body-frame x offset, lift and phase of group `p` at walk time `tau`.
    fn gait(&self, p: usize, tau: f64) -> Gait {
        let t = self.cfg.step_time_s;
        let s = (tau - p as f64 * t).rem_euclid(self.groups as f64 * t);
        let a = self.cfg.step_length;
        let v = self.speed;
        if s < self.swing_time {
            let u = s / self.swing_time;
            let stride = a + v * self.swing_time; // over ground
            let (c, dc) = trajectory::cycloid(u);
            let (l, dl) = trajectory::lift(u);
            Gait {
                x: self.x_hi - a + stride * c - v * s,
                vx: stride * dc / self.swing_time - v,
                lift: self.cfg.lift_height * l,
                vz: self.cfg.lift_height * dl / self.swing_time,
                phase: phase::SWING,
            }
        } else {
            // the pair that just landed co-supports with a constant expected force until the step ends
            let ph = if s < t {
                phase::TRANSITION
            } else {
                phase::SUPPORT
            };
            Gait {
                x: self.x_hi - v * (s - self.swing_time),
                vx: -v,
                lift: 0.0,
                vz: 0.0,
                phase: ph,
            }
        }
    }

    fn foot_plan(&self, leg: usize, time: f64) -> FootPlan {
        let st = self.stance[leg];
        let p = self.pair_of[leg];
        let h = self.cfg.body_height;
        let rest = self.rest_height;
        if time < self.reposition_end() {
            // torso on the ground: the groups step to their starting offsets
            let x0 = self.start_offset(p);
            if x0.abs() < 1e-9 {
                return FootPlan {
                    pos: [st[0], st[1], -rest],
                    vel: [0.0; 3],
                    phase: phase::STAND,
                    fixed: None,
                };
            }
            let u = time / self.swing_time;
            let (c, dc) = trajectory::cycloid(u);
            let (l, dl) = trajectory::lift(u);
            let lift = self.cfg.lift_height / 2.0;
            return FootPlan {
                pos: [st[0] + x0 * c, st[1], -rest + lift * l],
                vel: [x0 * dc / self.swing_time, 0.0, lift * dl / self.swing_time],
                phase: phase::SWING,
                fixed: None,
            };
        }
        let x0 = self.start_offset(p);
        if time < self.walk_start() {
            let u = ((time - self.reposition_end()) / self.cfg.stand_time_s).min(1.0);
            let (c, dc) = trajectory::cycloid(u);
            let z = -rest - (h - rest) * c;
            let vz = if time < self.stand_end() {
                -(h - rest) * dc / self.cfg.stand_time_s
            } else {
                0.0
            };
            return FootPlan {
                pos: [st[0] + x0, st[1], z],
                vel: [0.0, 0.0, vz],
                phase: phase::STAND,
                fixed: None,
            };
        }
        if let Some(rig) = self.rig {
            if leg == rig {
                return self.rig_step(st, time - self.walk_start());
            }
            return FootPlan {
                pos: [st[0], st[1], -h],
                vel: [0.0; 3],
                phase: phase::SUPPORT,
                fixed: None,
            };
        }
        let g = self.gait(p, time - self.walk_start());
        FootPlan {
            pos: [st[0] + g.x, st[1], -h + g.lift],
            vel: [g.vx, 0.0, g.vz],
            phase: g.phase,
            fixed: None,
        }
    }

    /// Fraction of the weight the feet carry while standing up (the torso rests on the ground).
    fn load_share(&self, time: f64) -> f64 {
        if time < self.reposition_end() {
            0.0
        } else {
            trajectory::cycloid((time - self.reposition_end()) / self.cfg.stand_time_s).0
        }
    }

    /// The six setpoints for `inp.cycle`.
    pub fn step(&self, inp: &PlannerInputs) -> [LegSetpoint; LEGS] {
        let time = inp.cycle as f64 * 1e-3;
        let mut plans: [FootPlan; LEGS] = core::array::from_fn(|l| self.foot_plan(l, time));
        // the torso pitched by `rel` against the ground: feet in the torso frame, R_y(rel)^T p
        let rel = self.relative_pitch(time, inp.terrain);
        if rel != 0.0 {
            let (s, c) = rel.sin_cos();
            let turn = |v: [f64; 3]| [c * v[0] - s * v[2], v[1], s * v[0] + c * v[2]];
            for p in plans.iter_mut() {
                (p.pos, p.vel) = (turn(p.pos), turn(p.vel));
            }
        }
        // foot positions for the distribution: measured (frame B) when known, else planned
        let points: [[f64; 2]; LEGS] = core::array::from_fn(|l| match inp.terrain {
            Some(t) => [t.foot_b[l][0], t.foot_b[l][1]],
            None => [plans[l].pos[0], plans[l].pos[1]],
        });
        let mut force = [0.0; LEGS];
        let mut free = [false; LEGS];
        let mut down = 0;
        for l in 0..LEGS {
            match (plans[l].fixed, plans[l].phase) {
                (Some(f), _) => force[l] = f,
                (None, phase::TRANSITION) => force[l] = self.cfg.transition_force,
                (None, phase::SUPPORT | phase::STAND) => {
                    free[l] = true;
                    down += 1;
                }
                _ => {}
            }
        }
        let share = if plans.iter().any(|p| p.phase == phase::STAND) {
            self.load_share(time)
        } else {
            1.0
        };
        if down >= 3 && share > 0.0 {
            if !distribution::distribute(
                &points,
                &free,
                &mut force,
                [self.com.x, self.com.y],
                self.weight,
            ) {
                force = [0.0; LEGS];
            }
            for f in force.iter_mut() {
                *f = (*f * share).max(0.0);
            }
        }
        core::array::from_fn(|l| LegSetpoint {
            header: Header {
                seq: inp.cycle,
                robot_time_ns: inp.cycle * 1_000_000,
                publish_time_ns: 0,
            },
            foot_pos: plans[l].pos,
            foot_vel: plans[l].vel,
            force_desired: force[l],
            phase: plans[l].phase,
            leg: l as u32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    fn cfg() -> PlannerConfig {
        PlannerConfig {
            stand_time_s: 4.0,
            settle_time_s: 1.0,
            body_height: 0.4,
            step_length: 0.8,
            step_time_s: 3.0,
            transition_time_s: 0.5,
            lift_height: 0.3,
            transition_force: 6000.0,
            lockstep_input_timeout_ms: 100,
            gait: GaitKind::FourLeg,
            rig_leg: "LM".into(),
            rig_profile: RigProfile::Distribution,
            rig_ramp: 4000.0,
            rig_accel: 8000.0,
            torso_pitch_deg: None,
        }
    }

    /// A level torso (pitch 0) on a 10 deg uphill slope: the feet planned in the torso frame
    /// rise towards the front with the slope; parallel (pitch 10) they lie level.
    #[test]
    fn the_torso_pitch_is_set_against_the_estimated_slope() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let slope = 10f64.to_radians();
        let est = TerrainEstimate {
            plane_valid: 1,
            slope_pitch: -slope,
            ..Default::default()
        };
        for (pitch, rise) in [(0.0, slope.tan()), (10.0, 0.0), (5.0, (slope / 2.0).tan())] {
            let p = Planner::new(
                &PlannerConfig {
                    torso_pitch_deg: Some(pitch),
                    ..cfg()
                },
                &robot,
            );
            let n = (p.walk_start() * 1000.0) as u64;
            let mut sp = None;
            for k in 0..=n {
                sp = Some(p.step(&PlannerInputs {
                    cycle: k,
                    terrain: Some(&est),
                }));
            }
            let sp = sp.unwrap();
            // LF (front) and LR (rear), both down at the start of walking
            let (f, r) = (sp[0].foot_pos, sp[2].foot_pos);
            let measured = (f[2] - r[2]) / (f[0] - r[0]);
            assert!(
                (measured - rise).abs() < 1e-3,
                "pitch {pitch}: {measured} vs {rise}"
            );
        }
    }

    fn planner() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(&cfg(), &robot)
    }

    fn tripod() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(
            &PlannerConfig {
                gait: GaitKind::Tripod,
                ..cfg()
            },
            &robot,
        )
    }

    /// The tripod: three legs of one group swing, or all six are down; the swing groups
    /// alternate; the weight is carried throughout; feet continuous and reachable.
    #[test]
    fn the_tripod_swings_three_legs_at_a_time() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let p = tripod();
        let t0 = p.walk_start();
        let start = (t0 * 1000.0).round() as u64;
        let mut last = p.step(&PlannerInputs {
            cycle: start,
            terrain: None,
        });
        let mut groups_seen = [false; 2];
        for n in start + 1..start + 12_000 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
            });
            let swinging: Vec<usize> = (0..LEGS).filter(|&l| sp[l].phase == phase::SWING).collect();
            match swinging.as_slice() {
                [] => {}
                [a, b, c] => {
                    let g = TRIPODS
                        .iter()
                        .position(|t| t == &[*a, *b, *c])
                        .expect("a tripod");
                    groups_seen[g] = true;
                }
                other => panic!("cycle {n}: {other:?} swing"),
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{n}: {total}");
            for l in 0..LEGS {
                let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                assert!(d.norm() < 2e-3, "leg {l} jumps at {n}");
                let leg = &robot.legs[l];
                let q = leg.ik(&Vector3::from(sp[l].foot_pos)).unwrap();
                assert!(
                    (0..3).all(|k| q[k] >= leg.q_min[k] && q[k] <= leg.q_max[k]),
                    "{n} {l}"
                );
            }
            last = sp;
        }
        assert_eq!(groups_seen, [true, true]);
        // twice the speed of the four-leg gait's, nearly: fewer legs wait in support
        assert!(
            p.speed > 1.8 * planner().speed,
            "{} vs {}",
            p.speed,
            planner().speed
        );
    }

    #[test]
    fn walking_has_two_legs_in_swing_or_six_down() {
        let p = planner();
        let t0 = p.walk_start();
        for k in 0..9000 {
            let sp = p.step(&PlannerInputs {
                cycle: ((t0 + k as f64 * 1e-3) * 1000.0).round() as u64,
                terrain: None,
            });
            let swing = sp.iter().filter(|s| s.phase == phase::SWING).count();
            assert!(swing == 2 || swing == 0, "{k}: {swing}");
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{k}: {total}");
            assert!(sp.iter().all(|s| s.force_desired >= 0.0));
        }
    }

    #[test]
    fn feet_are_continuous_and_support_feet_move_back_at_body_speed() {
        let p = planner();
        let mut last = p.step(&PlannerInputs {
            cycle: 0,
            terrain: None,
        });
        for n in 1..30_000u64 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
            });
            for l in 0..LEGS {
                let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                assert!(d.norm() < 2e-3, "leg {l} jumps {} at cycle {n}", d.norm());
                if sp[l].phase == phase::SUPPORT && last[l].phase == phase::SUPPORT {
                    assert!((d.x / 1e-3 + p.speed).abs() < 1e-6);
                }
            }
            last = sp;
        }
    }

    #[test]
    fn every_foot_stays_reachable() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let p = planner();
        for n in (0..30_000u64).step_by(7) {
            for sp in p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
            }) {
                let leg = &robot.legs[sp.leg as usize];
                let q = leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
                for k in 0..3 {
                    assert!(
                        q[k] >= leg.q_min[k] && q[k] <= leg.q_max[k],
                        "cycle {n} leg {} q {q:?}",
                        sp.leg
                    );
                }
            }
        }
    }

    #[test]
    fn transition_legs_expect_the_constant_force() {
        let p = planner();
        let t = p.walk_start() + 2.7; // in step 0's co-support
        let sp = p.step(&PlannerInputs {
            cycle: (t * 1000.0) as u64,
            terrain: None,
        });
        for l in PAIRS[0] {
            assert_eq!(sp[l].phase, phase::TRANSITION);
            assert_eq!(sp[l].force_desired, 6000.0);
        }
    }

    #[test]
    fn the_rig_steps_one_leg_and_keeps_five_standing() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut c = cfg();
        (c.gait, c.rig_leg, c.step_time_s) = (GaitKind::SingleLeg, "RM".into(), 2.0);
        let p = Planner::new(&c, &robot);
        let t0 = p.walk_start();
        let mut phases = std::collections::BTreeSet::new();
        for k in 0..4000u64 {
            let sp = p.step(&PlannerInputs {
                cycle: (t0 * 1000.0) as u64 + k,
                terrain: None,
            });
            for (l, s) in sp.iter().enumerate() {
                if l == 4 {
                    phases.insert(s.phase);
                } else {
                    assert_eq!(s.phase, phase::SUPPORT);
                    assert_eq!(s.foot_pos[0], robot.stance[l][0]);
                }
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - robot.weight()).abs() < 1e-6, "{k}: {total}");
            if sp[4].phase == phase::TRANSITION {
                assert_eq!(sp[4].force_desired, 6000.0);
            }
        }
        assert_eq!(phases.len(), 3, "{phases:?}");
    }

    #[test]
    fn the_rig_ramp_profile_sets_the_support_force() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut c = cfg();
        (c.gait, c.step_time_s, c.rig_profile) = (GaitKind::SingleLeg, 2.0, RigProfile::Ramp);
        let p = Planner::new(&c, &robot);
        // support starts 0.75 + 0.5 s into the period; 0.5 s later: 6000 + 4000 x 0.5
        let t = p.walk_start() + 1.75;
        let sp = p.step(&PlannerInputs {
            cycle: (t * 1000.0).round() as u64,
            terrain: None,
        });
        assert_eq!(sp[1].phase, phase::SUPPORT);
        assert!(
            (sp[1].force_desired - 8000.0).abs() < 1e-6,
            "{}",
            sp[1].force_desired
        );
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - robot.weight()).abs() < 1e-6);
    }

    #[test]
    fn a_step_allocates_nothing() {
        let p = planner();
        let (n, ()) = alloc_count::count(|| {
            for c in 0..20_000 {
                std::hint::black_box(p.step(&PlannerInputs {
                    cycle: c,
                    terrain: None,
                }));
            }
        });
        assert_eq!(n, 0);
    }
}
