//! Walking by a body twist, one step at a time: the twist of each step (the goal or the
//! avoiding heading within the yaw-rate limit), the swing group's touch-down points, and each
//! foot at an instant of the step.

use crate::avoid::{self, Avoidance, Decision};
use crate::gait::Gait;
use crate::{trajectory, FootPlan};
use hexmesh_config::{PlannerConfig, TouchdownConfig};
use hexmesh_robot::Cycle;
use ipc_types::{phase, LEGS};

/// Body twist over one step: forward speed (torso x) and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    pub v: f64,
    pub w: f64,
}

impl Twist {
    /// A ground point at body xy `p` at the step start, `s` later: its body xy and velocity.
    pub fn flow(&self, p: [f64; 2], s: f64) -> ([f64; 2], [f64; 2]) {
        if self.w.abs() < 1e-12 {
            return ([p[0] - self.v * s, p[1]], [-self.v, 0.0]);
        }
        // ground points turn about the instantaneous centre of rotation (0, v / w)
        let c = self.v / self.w;
        let (sn, cs) = (-self.w * s).sin_cos();
        let q = [p[0], p[1] - c];
        let r = [cs * q[0] - sn * q[1], sn * q[0] + cs * q[1]];
        ([r[0], r[1] + c], [self.w * r[1], -self.w * r[0]])
    }

    /// Body displacement over `s`, in the body frame at its start.
    pub fn displacement(&self, s: f64) -> [f64; 2] {
        if self.w.abs() < 1e-12 {
            return [self.v * s, 0.0];
        }
        let a = self.w * s;
        [self.v / self.w * a.sin(), self.v / self.w * (1.0 - a.cos())]
    }

    /// A body-frame vector `s` into the step, seen in the frame at its start turned back.
    pub(crate) fn turn(&self, d: [f64; 2], s: f64) -> [f64; 2] {
        let (sn, cs) = (-self.w * s).sin_cos();
        [cs * d[0] - sn * d[1], sn * d[0] + cs * d[1]]
    }
}

/// Where the planner stands in its walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WalkStatus {
    /// Not walking yet (repositioning, standing up, settling) or the rig.
    Preparing,
    Walking,
    /// No safe heading: all feet down until one opens.
    Stopped,
}

/// The walk of the current step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Walk {
    pub(crate) k: u64,
    pub(crate) twist: Twist,
    /// Every foot at the step start (body xy, a ground point when down).
    pub(crate) anchor: [[f64; 2]; LEGS],
    /// The swinging group's touch-down ground points, in the same frame.
    pub(crate) target: [[f64; 2]; LEGS],
    pub(crate) swing: Option<usize>,
    pub(crate) next: usize,
    /// Odometry at the step start: x, y, yaw (world axes).
    pub(crate) pose: [f64; 3],
    /// Where the swinging feet met the ground (the touch-down reaction).
    pub(crate) landed: [Option<Landed>; LEGS],
    /// Each foot's height above its planned one at the step start, m: where the feet that
    /// landed in the step before stand; it returns to zero over this step.
    pub(crate) height: [f64; LEGS],
    /// Time the step has waited at its planned touch-down for a foot searching down, s.
    pub(crate) searched: f64,
    /// Time the step has waited at its planned lift-off for the swing group to unload, s.
    pub(crate) lift_waited: f64,
    /// The step waits now for its swing group to unload (they stay in support).
    pub(crate) unloading: bool,
    /// The swing group has lifted off: the step went on from its lift-off.
    pub(crate) lifted: bool,
    /// How far the support feet had sunk at the step's start, m: the swing lands on the ground
    /// before it sinks, this much above the plane the feet stand on.
    pub(crate) sink: f64,
}

/// A swinging foot that met the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Landed {
    /// Time into the step, s.
    pub(crate) s: f64,
    /// The ground point, body xy at the step start.
    pub(crate) xy: [f64; 2],
    /// Height above the planned touch-down, m (negative: found below it).
    pub(crate) dz: f64,
}

/// The touch-down reaction's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Touchdowns {
    /// Swinging feet that met the ground before their planned touch-down.
    pub early: u64,
    /// Feet that met no ground at their planned touch-down and searched down for it.
    pub searched: u64,
    /// Searches that reached the depth limit without ground (the step then went on).
    pub exhausted: u64,
    /// Feet still loaded at their planned lift-off, for which the step waited.
    #[serde(default)]
    pub lift_waits: u64,
    /// Waits that reached `lift_wait_s` with the foot still loaded (it then swung).
    #[serde(default)]
    pub lift_exhausted: u64,
}

/// The walk: its gait, the step under way, the obstacle map that steers it, and the time
/// its timeline has waited for feet.
#[derive(Debug, Clone)]
pub(crate) struct Walker {
    pub gait: Gait,
    cycle: Cycle,
    body_height: f64,
    lift_height: f64,
    touchdown: Option<TouchdownConfig>,
    pub avoid: Option<Avoidance>,
    /// The step under way, once walking.
    pub current: Option<Walk>,
    /// Steps begun without a safe heading.
    pub stopped_steps: u64,
    /// The support plane is steeper than `max_slope`: steps begin with every foot down.
    pub steep: bool,
    max_slope: f64,
    /// Steps begun with every foot down on a plane too steep.
    pub steep_steps: u64,
    /// Cycles the walk's timeline has waited for feet (lifting off or searching down).
    pub held: u64,
}

impl Walker {
    pub fn new(cfg: &PlannerConfig, cycle: Cycle, gait: Gait) -> Self {
        Walker {
            gait,
            cycle,
            body_height: cfg.body_height,
            lift_height: cfg.lift_height,
            touchdown: cfg.touchdown.clone(),
            avoid: cfg.avoid.as_ref().map(Avoidance::new),
            current: None,
            stopped_steps: 0,
            steep: false,
            max_slope: cfg.max_slope_deg.to_radians(),
            steep_steps: 0,
            held: 0,
        }
    }

    /// Takes the support plane's steepest slope, rad: steep above `max_slope`, again walkable a
    /// degree below it.
    pub(crate) fn slope(&mut self, slope: f64) {
        if slope > self.max_slope {
            self.steep = true;
        } else if slope < self.max_slope - 1f64.to_radians() {
            self.steep = false;
        }
    }

    /// The twist and swing group of step `next`, from pose (x, y, yaw): the goal or the avoiding
    /// heading within the yaw-rate limit, scaled down so that no foot travels more than the step
    /// length over its support; `None` to stop.
    pub(crate) fn choose(&mut self, pose: [f64; 3]) -> Option<Twist> {
        let v = self.gait.speed;
        let Some(a) = &mut self.avoid else {
            return Some(Twist { v, w: 0.0 });
        };
        let heading = match a.decide(pose) {
            Decision::Heading(h) => h,
            Decision::Stop => return None,
        };
        let max = a.max_yaw_rate();
        let w = (avoid::wrap(heading - pose[2]) / self.gait.step_time).clamp(-max, max);
        // below 1e-5 rad/s (0.03 deg a step) go straight: a centre of rotation kilometres away
        // would cost the flow its precision
        let w = if w.abs() < 1e-5 { 0.0 } else { w };
        // a ground point at p moves at |(v - w y, w x)| relative to the body
        let mid = self.gait.x_hi - self.gait.step_length / 2.0;
        let fastest = self
            .gait
            .stance
            .iter()
            .map(|st| (v - w * st[1]).hypot(w * (st[0] + mid)))
            .fold(0.0, f64::max);
        let k = if fastest > v { v / fastest } else { 1.0 };
        Some(Twist { v: k * v, w: k * w })
    }

    /// Touch-down points of group `g` under `twist`: passing the stance point half-way through
    /// support.
    pub(crate) fn targets(&self, g: usize, twist: &Twist, target: &mut [[f64; 2]; LEGS]) {
        let mid = self.gait.x_hi - self.gait.step_length / 2.0;
        let back = -(self.gait.swing_time + self.gait.support_time() / 2.0);
        for l in (0..LEGS).filter(|&l| self.gait.pair_of[l] == g) {
            let st = self.gait.stance[l];
            target[l] = twist.flow([st[0] + mid, st[1]], back).0;
        }
    }

    /// Starts step `k` of a walk from `anchor` at `pose`.
    pub(crate) fn begin(
        &mut self,
        k: u64,
        anchor: [[f64; 2]; LEGS],
        next: usize,
        pose: [f64; 3],
    ) -> Walk {
        let twist = if self.steep { None } else { self.choose(pose) };
        let mut w = Walk {
            k,
            twist: twist.unwrap_or_default(),
            anchor,
            target: anchor,
            swing: twist.map(|_| next),
            next,
            pose,
            landed: [None; LEGS],
            height: [0.0; LEGS],
            searched: 0.0,
            lift_waited: 0.0,
            unloading: false,
            lifted: false,
            sink: 0.0,
        };
        match w.swing {
            Some(g) => {
                self.targets(g, &w.twist, &mut w.target);
                w.next = (g + 1) % self.gait.groups;
            }
            None if self.steep => self.steep_steps += 1,
            None => self.stopped_steps += 1,
        }
        w
    }

    /// The walk at step `k`, advanced from the current one (or begun at the walk's start).
    pub(crate) fn walk_at(&mut self, k: u64, yaw: Option<f64>) -> Walk {
        let current = self.current.filter(|w| w.k <= k);
        let mut w = match current {
            Some(w) => w,
            None => {
                let anchor = core::array::from_fn(|l| {
                    let st = self.gait.stance[l];
                    [st[0] + self.gait.start_offset(self.gait.pair_of[l]), st[1]]
                });
                let w = self.begin(0, anchor, 0, [0.0, 0.0, yaw.unwrap_or(0.0)]);
                self.current = Some(w);
                w
            }
        };
        let t = self.gait.step_time;
        while w.k < k {
            let anchor = core::array::from_fn(|l| {
                let from = match w.landed[l] {
                    Some(d) => d.xy,
                    None if w.swing == Some(self.gait.pair_of[l]) => w.target[l],
                    None => w.anchor[l],
                };
                w.twist.flow(from, t).0
            });
            let pose = Self::pose_at(&w, t, yaw);
            let landed = w.landed;
            w = self.begin(w.k + 1, anchor, w.next, pose);
            w.height = core::array::from_fn(|l| landed[l].map_or(0.0, |d| d.dz));
            self.current = Some(w);
        }
        w
    }

    /// Odometry pose `s` into the walk's step.
    pub(crate) fn pose_at(w: &Walk, s: f64, yaw: Option<f64>) -> [f64; 3] {
        let d = w.twist.displacement(s);
        let (sn, cs) = w.pose[2].sin_cos();
        [
            w.pose[0] + cs * d[0] - sn * d[1],
            w.pose[1] + sn * d[0] + cs * d[1],
            yaw.unwrap_or(w.pose[2] + w.twist.w * s),
        ]
    }

    /// One foot `s` into the walk's step; `reacting`: the touch-down reaction runs (a foot
    /// in the air past its planned touch-down is searching).
    pub(crate) fn walk_plan(&self, w: &Walk, leg: usize, s: f64, reacting: bool) -> FootPlan {
        let st_z = -self.body_height;
        let tw = &w.twist;
        let t = self.gait.step_time;
        // the end of the co-support: the group that swings next hands its load over and the
        // feet that landed share it (no fixed force)
        let handover = w.swing.and(self.handover(t - s));
        let search = self.touchdown.as_ref().map_or(0.0, |t| t.search_speed_m_s);
        let risen = self.risen(w);
        if w.swing == Some(self.gait.pair_of[leg]) && w.unloading {
            // still loaded at its lift-off: in support, planned no force, rising at the search
            // speed while the step waits
            let (p, _) = tw.flow(w.anchor[leg], s);
            return FootPlan {
                pos: [p[0], p[1], st_z + risen],
                vel: [0.0, 0.0, search],
                phase: phase::SUPPORT,
                fixed: None,
                share: 0.0,
            };
        }
        if w.swing == Some(self.gait.pair_of[leg]) {
            let landed = w.landed[leg].filter(|d| s >= d.s);
            if landed.is_none() && s < self.gait.swing_time {
                let u = s / self.gait.swing_time;
                let (q0, q1) = (w.anchor[leg], w.target[leg]);
                let d = [q1[0] - q0[0], q1[1] - q0[1]];
                let (c, dc) = trajectory::cycloid(u);
                let (l, dl) = trajectory::lift(u);
                let (p, gv) = tw.flow([q0[0] + d[0] * c, q0[1] + d[1] * c], s);
                let rel = tw.turn(d, s);
                let k = dc / self.gait.swing_time;
                return FootPlan {
                    // from where the lift-off wait left it, down to the planned touch-down
                    // down to the ground before it sinks
                    pos: [
                        p[0],
                        p[1],
                        st_z + self.lift_height * l + risen * (1.0 - c) + w.sink * c,
                    ],
                    vel: [
                        gv[0] + rel[0] * k,
                        gv[1] + rel[1] * k,
                        (self.lift_height * dl + (w.sink - risen) * dc) / self.gait.swing_time,
                    ],
                    phase: phase::SWING,
                    fixed: None,
                    share: 1.0,
                };
            }
            // landed where it met the ground, or down at the planned touch-down (searching
            // below it while the step waits)
            let (xy, dz) = match landed {
                Some(d) => (d.xy, d.dz),
                None => (w.target[leg], w.sink - self.search_depth(w.searched)),
            };
            let (p, v) = tw.flow(xy, s);
            // still in the air: searching, position-controlled, carrying nothing, while the
            // step waits (the torso still)
            let searching = landed.is_none() && reacting;
            return FootPlan {
                pos: [p[0], p[1], st_z + dz],
                vel: if searching {
                    [
                        0.0,
                        0.0,
                        -self.touchdown.as_ref().map_or(0.0, |t| t.search_speed_m_s),
                    ]
                } else {
                    [v[0], v[1], 0.0]
                },
                phase: match (searching, handover) {
                    (true, _) => phase::SWING,
                    (_, Some(_)) => phase::SUPPORT,
                    _ => phase::TRANSITION,
                },
                fixed: None,
                share: 1.0,
            };
        }
        let (p, v) = tw.flow(w.anchor[leg], s);
        // where it landed, returning to the planned height over the step
        let (c, dc) = trajectory::cycloid(s / t);
        let h = w.height[leg];
        FootPlan {
            pos: [p[0], p[1], st_z + h * (1.0 - c)],
            vel: [v[0], v[1], -h * dc / t],
            phase: phase::SUPPORT,
            fixed: None,
            share: match handover {
                Some(r) if self.gait.pair_of[leg] == w.next => r,
                _ => 1.0,
            },
        }
    }

    /// The touch-down reaction `sc` cycles into the walk's step, on the measured foot forces
    /// `f`: at the step's start, a foot of the swing group still carrying more than the
    /// threshold stays in support while the step waits, up to `lift_wait_s`; a descending
    /// swing foot carrying more than it lands where it is planned now; past the planned
    /// touch-down a foot without it searches downward while the step waits, down to the depth
    /// limit. While the step waits, the time it is held at (lift-off or touch-down), s.
    pub(crate) fn touch_down(
        &mut self,
        w: &mut Walk,
        sc: u64,
        f: &[f64; LEGS],
        counts: &mut Touchdowns,
    ) -> Option<f64> {
        let (Some(td), Some(g)) = (self.touchdown.as_ref(), w.swing) else {
            return None;
        };
        let (force_n, depth) = (td.force_n, td.search_depth_m);
        if !w.lifted {
            let loaded = (0..LEGS).filter(|&l| self.gait.pair_of[l] == g && f[l] > td.lift_force_n);
            let n = loaded.count() as u64;
            let waited_out = w.lift_waited >= td.lift_wait_s;
            if n > 0 && !waited_out {
                if !w.unloading {
                    counts.lift_waits += n;
                }
                w.unloading = true;
                self.held += sc;
                w.lift_waited += self.cycle.time_s(sc);
                return Some(0.0);
            }
            if n > 0 && w.unloading {
                counts.lift_exhausted += n;
            }
            w.unloading = false;
            w.lifted = true;
            return None;
        }
        let at = self.cycle.cycles(self.gait.swing_time);
        let swinging = |w: &Walk, l: usize| self.gait.pair_of[l] == g && w.landed[l].is_none();
        let pending = (0..LEGS).filter(|&l| swinging(w, l)).count() as u64;
        let waiting = sc > at && pending > 0;
        let s = if waiting {
            if w.searched == 0.0 {
                counts.searched += pending;
            }
            self.held += sc - at;
            w.searched += self.cycle.time_s(sc - at);
            self.gait.swing_time
        } else {
            self.cycle.time_s(sc)
        };
        for (l, &f) in f.iter().enumerate() {
            if !swinging(w, l) || s <= self.gait.swing_time / 2.0 {
                continue;
            }
            let found = f > force_n;
            let given_up = s >= self.gait.swing_time && self.search_depth(w.searched) >= depth;
            if !(found || given_up) {
                continue;
            }
            let (xy, dz) = if s < self.gait.swing_time {
                counts.early += 1;
                let u = s / self.gait.swing_time;
                let (q0, q1) = (w.anchor[l], w.target[l]);
                let c = trajectory::cycloid(u).0;
                let xy = [q0[0] + (q1[0] - q0[0]) * c, q0[1] + (q1[1] - q0[1]) * c];
                (
                    xy,
                    self.lift_height * trajectory::lift(u).0
                        + self.risen(w) * (1.0 - c)
                        + w.sink * c,
                )
            } else {
                if !found {
                    counts.exhausted += 1;
                }
                (w.target[l], w.sink - self.search_depth(w.searched))
            };
            w.landed[l] = Some(Landed { s, xy, dz });
        }
        waiting.then_some(self.gait.swing_time)
    }

    /// The share a leg handing its load over keeps `to_end` s before the end of the handover
    /// window (the last `unload_time_s` of a co-support or of settling); `None` outside it.
    pub(crate) fn handover(&self, to_end: f64) -> Option<f64> {
        let unload = self.touchdown.as_ref().map_or(0.0, |t| t.unload_time_s);
        (unload > 0.0 && to_end <= unload).then(|| (to_end / unload).clamp(0.0, 1.0))
    }

    /// How far the swing group rose while the step waited for it to unload, m.
    pub(crate) fn risen(&self, w: &Walk) -> f64 {
        self.touchdown
            .as_ref()
            .map_or(0.0, |td| td.search_speed_m_s * w.lift_waited)
    }

    /// How far a foot searching for the ground has gone below its planned touch-down after
    /// `searched` s, m.
    pub(crate) fn search_depth(&self, searched: f64) -> f64 {
        self.touchdown.as_ref().map_or(0.0, |td| {
            (td.search_speed_m_s * searched).min(td.search_depth_m)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::{RobotModel, DEFAULT_ROBOT_TOML};

    fn walker() -> Walker {
        let cfg = crate::tests::cfg();
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Walker::new(&cfg, Cycle::default(), Gait::new(&cfg, robot.stance))
    }

    /// Straight ahead without avoidance: the groups swing in turn, each step the body goes
    /// speed x step time along x, and the feet a step leaves down are where the last one
    /// put them, carried back by the body's motion.
    #[test]
    fn steps_swing_the_groups_in_turn_and_carry_the_body_forward() {
        let mut wk = walker();
        let (g, t) = (wk.gait, wk.gait.step_time);
        let w0 = wk.walk_at(0, None);
        assert_eq!((w0.swing, w0.next, w0.twist.w), (Some(0), 1, 0.0));
        assert!((w0.twist.v - g.speed).abs() < 1e-15);
        let w3 = wk.walk_at(3, None);
        assert_eq!((w3.k, w3.swing, w3.next), (3, Some(0), 1));
        let pose = Walker::pose_at(&w3, 0.0, None);
        assert!((pose[0] - 3.0 * g.speed * t).abs() < 1e-9 && pose[1].abs() < 1e-12);
        // a foot of a group that did not swing in step 2 moved back by speed x t
        let w2 = {
            let mut again = walker();
            again.walk_at(2, None)
        };
        let stayed = (0..LEGS).find(|&l| Some(g.pair_of[l]) != w2.swing).unwrap();
        assert!((w3.anchor[stayed][0] - (w2.anchor[stayed][0] - g.speed * t)).abs() < 1e-9);
        assert_eq!(wk.stopped_steps, 0);
    }

    /// Within a step: the swing group lifts and lands on its touch-down point at the end of
    /// the swing; the support feet move back at the body speed.
    #[test]
    fn a_swinging_foot_lands_on_its_target_and_support_feet_move_back() {
        let mut wk = walker();
        let w = wk.walk_at(1, None);
        let g = wk.gait;
        let swinging = (0..LEGS).find(|&l| Some(g.pair_of[l]) == w.swing).unwrap();
        let support = (0..LEGS).find(|&l| Some(g.pair_of[l]) != w.swing).unwrap();
        let mid = wk.walk_plan(&w, swinging, g.swing_time / 2.0, false);
        assert_eq!(mid.phase, phase::SWING);
        assert!(
            mid.pos[2] > -wk.body_height + 0.5 * wk.lift_height,
            "{mid:?}"
        );
        let down = wk.walk_plan(&w, swinging, g.swing_time, false);
        let (target, _) = w.twist.flow(w.target[swinging], g.swing_time);
        assert_ne!(down.phase, phase::SWING);
        assert!((down.pos[0] - target[0]).abs() < 1e-9 && (down.pos[1] - target[1]).abs() < 1e-9);
        assert!((down.pos[2] + wk.body_height).abs() < 1e-9, "{down:?}");
        let s = wk.walk_plan(&w, support, 1.0, false);
        assert_eq!(s.phase, phase::SUPPORT);
        assert!(
            (s.vel[0] + g.speed).abs() < 1e-12 && s.vel[1] == 0.0,
            "{s:?}"
        );
    }
}
