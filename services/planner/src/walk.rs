//! Walking by a body twist, one step at a time: the twist of each step (the goal or the
//! avoiding heading within the yaw-rate limit), the swing group's touch-down points, and each
//! foot at an instant of the step.

use crate::avoid::{self, Decision};
use crate::{trajectory, FootPlan, Planner};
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
}

impl Planner {
    /// The twist and swing group of step `next`, from pose (x, y, yaw): the goal or the avoiding
    /// heading within the yaw-rate limit, scaled down so that no foot travels more than the step
    /// length over its support; `None` to stop.
    pub(crate) fn choose(&mut self, pose: [f64; 3]) -> Option<Twist> {
        let v = self.speed;
        let Some(a) = &mut self.avoid else {
            return Some(Twist { v, w: 0.0 });
        };
        let heading = match a.decide(pose) {
            Decision::Heading(h) => h,
            Decision::Stop => return None,
        };
        let max = a.max_yaw_rate();
        let w = (avoid::wrap(heading - pose[2]) / self.cfg.step_time_s).clamp(-max, max);
        // below 1e-5 rad/s (0.03 deg a step) go straight: a centre of rotation kilometres away
        // would cost the flow its precision
        let w = if w.abs() < 1e-5 { 0.0 } else { w };
        // a ground point at p moves at |(v - w y, w x)| relative to the body
        let mid = self.x_hi - self.cfg.step_length / 2.0;
        let fastest = self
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
        let mid = self.x_hi - self.cfg.step_length / 2.0;
        let back = -(self.swing_time + self.support_time() / 2.0);
        for l in (0..LEGS).filter(|&l| self.pair_of[l] == g) {
            let st = self.stance[l];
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
        let twist = self.choose(pose);
        let mut w = Walk {
            k,
            twist: twist.unwrap_or_default(),
            anchor,
            target: anchor,
            swing: twist.map(|_| next),
            next,
            pose,
        };
        match w.swing {
            Some(g) => {
                self.targets(g, &w.twist, &mut w.target);
                w.next = (g + 1) % self.groups;
            }
            None => self.stopped_steps += 1,
        }
        w
    }

    /// The walk at step `k`, advanced from the current one (or begun at the walk's start).
    pub(crate) fn walk_at(&mut self, k: u64, yaw: Option<f64>) -> Walk {
        let current = self.walk.filter(|w| w.k <= k);
        let mut w = match current {
            Some(w) => w,
            None => {
                let anchor = core::array::from_fn(|l| {
                    let st = self.stance[l];
                    [st[0] + self.start_offset(self.pair_of[l]), st[1]]
                });
                let w = self.begin(0, anchor, 0, [0.0, 0.0, yaw.unwrap_or(0.0)]);
                self.walk = Some(w);
                w
            }
        };
        let t = self.cfg.step_time_s;
        while w.k < k {
            let anchor = core::array::from_fn(|l| {
                let from = if w.swing == Some(self.pair_of[l]) {
                    w.target[l]
                } else {
                    w.anchor[l]
                };
                w.twist.flow(from, t).0
            });
            let pose = Self::pose_at(&w, t, yaw);
            w = self.begin(w.k + 1, anchor, w.next, pose);
            self.walk = Some(w);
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

    /// One foot `s` into the walk's step.
    pub(crate) fn walk_plan(&self, w: &Walk, leg: usize, s: f64) -> FootPlan {
        let st_z = -self.cfg.body_height;
        let tw = &w.twist;
        if w.swing == Some(self.pair_of[leg]) {
            if s < self.swing_time {
                let u = s / self.swing_time;
                let (q0, q1) = (w.anchor[leg], w.target[leg]);
                let d = [q1[0] - q0[0], q1[1] - q0[1]];
                let (c, dc) = trajectory::cycloid(u);
                let (l, dl) = trajectory::lift(u);
                let (p, gv) = tw.flow([q0[0] + d[0] * c, q0[1] + d[1] * c], s);
                let rel = tw.turn(d, s);
                let k = dc / self.swing_time;
                return FootPlan {
                    pos: [p[0], p[1], st_z + self.cfg.lift_height * l],
                    vel: [
                        gv[0] + rel[0] * k,
                        gv[1] + rel[1] * k,
                        self.cfg.lift_height * dl / self.swing_time,
                    ],
                    phase: phase::SWING,
                    fixed: None,
                };
            }
            let (p, v) = tw.flow(w.target[leg], s);
            return FootPlan {
                pos: [p[0], p[1], st_z],
                vel: [v[0], v[1], 0.0],
                phase: phase::TRANSITION,
                fixed: None,
            };
        }
        let (p, v) = tw.flow(w.anchor[leg], s);
        FootPlan {
            pos: [p[0], p[1], st_z],
            vel: [v[0], v[1], 0.0],
            phase: phase::SUPPORT,
            fixed: None,
        }
    }
}
