//! Obstacle avoidance (paper section 2.2.1, eq. 11).
//!
//! The vision module's detections are kept in a small map in the odometry frame (world axes:
//! the detector reports boxes with world-aligned sides). A heading is safe when the straight
//! path along it for R (`safe_distance_m`) keeps the robot's zone, a disc of w_2 / 2, off every
//! mapped obstacle. The planner walks the goal heading when it is safe, else the safe eq. 11
//! deflection nearest to it, and stops when none is safe.
//!
//! Eq. 11 as printed, delta = arccos(c / d) - arctan(y / (x + l)) with c = b_r / 2 + w_2 / 2, is
//! the angle between the new heading and the torso's lateral axis: the heading that passes the
//! obstacle at distance c on its left is pi/2 - delta from the current one (asin(c / d) plus the
//! obstacle's bearing), and its mirror image passes it on the right. Positions here are from
//! the torso centre (the plant's detector reports them so), so l = 0; b_r is the box's
//! diagonal, which bounds its width seen from any side.

use core::f64::consts::FRAC_PI_2;
use hexmesh_config::AvoidConfig;
use ipc_types::Obstacles;

/// Most obstacles remembered.
pub const MAP_SIZE: usize = 16;

/// One remembered obstacle: a box with world-aligned sides, odometry frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Mapped {
    pub class: u32,
    pub center: [f64; 2],
    pub half: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Walk this heading (odometry/world yaw, rad).
    Heading(f64),
    /// No safe heading within reach: stop.
    Stop,
}

#[derive(Debug, Clone)]
pub struct Avoidance {
    cfg: AvoidConfig,
    map: [Mapped; MAP_SIZE],
    len: usize,
    last_seq: Option<u64>,
    /// The heading last chosen (for a steady choice between equally good sides).
    last: Option<f64>,
}

/// Angle wrapped to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let t = core::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > t / 2.0 {
        r - t
    } else {
        r
    }
}

/// eq. 11: delta for an obstacle at (x, y) from the torso centre (l = 0), clearance c; `None`
/// when the obstacle is behind or nearer than c (no tangent heading exists).
pub fn eq11(x: f64, y: f64, c: f64) -> Option<f64> {
    let d = x.hypot(y);
    (x > 0.0 && d > c).then(|| (c / d).acos() - (y / x).atan())
}

fn point_rect(p: [f64; 2], r: &Mapped) -> f64 {
    let dx = ((p[0] - r.center[0]).abs() - r.half[0]).max(0.0);
    let dy = ((p[1] - r.center[1]).abs() - r.half[1]).max(0.0);
    dx.hypot(dy)
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let u = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (ap[0] - u * ab[0]).hypot(ap[1] - u * ab[1])
}

/// Liang-Barsky: does segment a-b cross the box?
fn segment_hits(a: [f64; 2], b: [f64; 2], r: &Mapped) -> bool {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        let d = b[k] - a[k];
        let (lo, hi) = (r.center[k] - r.half[k], r.center[k] + r.half[k]);
        if d.abs() < 1e-15 {
            if a[k] < lo || a[k] > hi {
                return false;
            }
        } else {
            let (mut u0, mut u1) = ((lo - a[k]) / d, (hi - a[k]) / d);
            if u0 > u1 {
                core::mem::swap(&mut u0, &mut u1);
            }
            t0 = t0.max(u0);
            t1 = t1.min(u1);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Shortest distance between segment a-b and a box.
pub fn segment_rect(a: [f64; 2], b: [f64; 2], r: &Mapped) -> f64 {
    if segment_hits(a, b, r) {
        return 0.0;
    }
    let mut d = point_rect(a, r).min(point_rect(b, r));
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        let c = [r.center[0] + sx * r.half[0], r.center[1] + sy * r.half[1]];
        d = d.min(point_segment(c, a, b));
    }
    d
}

impl Avoidance {
    pub fn new(cfg: &AvoidConfig) -> Self {
        Avoidance {
            cfg: cfg.clone(),
            map: [Mapped::default(); MAP_SIZE],
            len: 0,
            last_seq: None,
            last: None,
        }
    }

    /// Largest yaw rate, rad/s.
    pub fn max_yaw_rate(&self) -> f64 {
        self.cfg.max_yaw_rate_deg_s.to_radians()
    }

    pub fn goal(&self) -> f64 {
        self.cfg.heading_deg.to_radians()
    }

    pub fn mapped(&self) -> &[Mapped] {
        &self.map[..self.len]
    }

    /// Takes a detection report made at odometry pose (x, y, yaw), once. Obstacles low enough
    /// to step onto are left out.
    pub fn observe(&mut self, o: &Obstacles, pose: [f64; 3]) {
        if self.last_seq.is_some_and(|s| o.header.seq <= s) {
            return;
        }
        self.last_seq = Some(o.header.seq);
        let (s, c) = pose[2].sin_cos();
        for r in o
            .obstacles
            .iter()
            .take((o.count as usize).min(o.obstacles.len()))
        {
            let ok = r.position.iter().chain(&r.size).all(|v| v.is_finite())
                && r.size.iter().all(|v| *v >= 0.0);
            if !ok || r.size[2] <= self.cfg.step_height_m {
                continue;
            }
            let (x, y) = (r.position[0], r.position[1]);
            let m = Mapped {
                class: r.class,
                center: [pose[0] + c * x - s * y, pose[1] + s * x + c * y],
                half: [r.size[0] / 2.0, r.size[1] / 2.0],
            };
            self.remember(m, [pose[0], pose[1]]);
        }
    }

    /// A box of the same class overlapping a remembered one replaces it; a full map forgets
    /// the obstacle farthest away.
    fn remember(&mut self, m: Mapped, here: [f64; 2]) {
        let same = self.map[..self.len].iter().position(|e| {
            e.class == m.class
                && (e.center[0] - m.center[0]).abs() < e.half[0].max(m.half[0]).max(0.25)
                && (e.center[1] - m.center[1]).abs() < e.half[1].max(m.half[1]).max(0.25)
        });
        let slot = match same {
            Some(i) => i,
            None if self.len < MAP_SIZE => {
                self.len += 1;
                self.len - 1
            }
            None => {
                let far = |e: &Mapped| point_rect(here, e);
                let (i, _) =
                    self.map
                        .iter()
                        .enumerate()
                        .fold((0, f64::NEG_INFINITY), |(bi, bd), (i, e)| {
                            if far(e) > bd {
                                (i, far(e))
                            } else {
                                (bi, bd)
                            }
                        });
                i
            }
        };
        self.map[slot] = m;
    }

    /// Is walking straight along `heading` from `p` for R safe? An obstacle already inside the
    /// zone only forbids getting nearer to it.
    pub fn safe(&self, p: [f64; 2], heading: f64) -> bool {
        let r = self.cfg.safe_distance_m;
        let end = [p[0] + r * heading.cos(), p[1] + r * heading.sin()];
        let zone = self.cfg.zone_width_m / 2.0;
        self.mapped().iter().all(|o| {
            let d = segment_rect(p, end, o);
            d >= zone || d >= point_rect(p, o) - 1e-9
        })
    }

    /// The heading to walk from odometry pose (x, y, yaw): the goal if safe, else the safe eq. 11
    /// deflection closest to the goal (and to the current heading, so that the side once
    /// chosen is kept), else stop.
    pub fn decide(&mut self, pose: [f64; 3]) -> Decision {
        let p = [pose[0], pose[1]];
        let goal = self.goal();
        let max = self.cfg.max_deflection_deg.to_radians();
        let cost =
            |h: f64| wrap(h - goal).abs() + 0.5 * wrap(h - self.last.unwrap_or(pose[2])).abs();
        let mut best: Option<(f64, f64)> = None;
        let mut consider = |h: f64, this: &Self| {
            if wrap(h - goal).abs() <= max + 1e-12 && this.safe(p, h) {
                let c = cost(h);
                if best.is_none_or(|(_, bc)| c < bc) {
                    best = Some((h, c));
                }
            }
        };
        if self.safe(p, goal) {
            best = Some((goal, f64::NEG_INFINITY));
        } else {
            let zone = self.cfg.zone_width_m / 2.0 + self.cfg.margin_m;
            // tangents in the frame of the goal heading
            let (s, c) = goal.sin_cos();
            for o in self.mapped() {
                let (dx, dy) = (o.center[0] - p[0], o.center[1] - p[1]);
                let (x, y) = (c * dx + s * dy, -s * dx + c * dy);
                let cl = o.half[0].hypot(o.half[1]) + zone;
                if let Some(d) = eq11(x, y, cl) {
                    consider(goal + FRAC_PI_2 - d, self); // pass on its left
                }
                if let Some(d) = eq11(x, -y, cl) {
                    consider(goal - (FRAC_PI_2 - d), self); // on its right
                }
            }
        }
        match best {
            Some((h, _)) => {
                self.last = Some(h);
                Decision::Heading(h)
            }
            None => Decision::Stop,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ipc_types::{ObstacleReport, MAX_OBSTACLES};

    pub(crate) fn cfg() -> AvoidConfig {
        AvoidConfig {
            heading_deg: 0.0,
            safe_distance_m: 8.0,
            zone_width_m: 4.2,
            margin_m: 0.3,
            max_yaw_rate_deg_s: 2.0,
            max_deflection_deg: 60.0,
            step_height_m: 0.2,
        }
    }

    fn report(seq: u64, items: &[([f64; 3], [f64; 3])]) -> Obstacles {
        let mut o = Obstacles {
            count: items.len() as u32,
            ..Default::default()
        };
        o.header.seq = seq;
        for (slot, (p, s)) in o.obstacles.iter_mut().zip(items) {
            *slot = ObstacleReport {
                class: 2,
                reserved: 0,
                position: *p,
                size: *s,
            };
        }
        o
    }

    #[test]
    fn eq11_is_the_tangent_heading_from_the_lateral_axis() {
        // obstacle dead ahead at 5 m, clearance 3 m: pass at asin(3/5) = 36.87 deg
        let d = eq11(5.0, 0.0, 3.0).unwrap();
        assert!((FRAC_PI_2 - d - (0.6f64).asin()).abs() < 1e-12);
        // 20 deg to the right: the left pass turns 20 deg less
        let (x, y) = (
            5.0 * 20f64.to_radians().cos(),
            -5.0 * 20f64.to_radians().sin(),
        );
        let d = eq11(x, y, 3.0).unwrap();
        assert!((FRAC_PI_2 - d - (0.6f64.asin() - 20f64.to_radians())).abs() < 1e-12);
        // inside the clearance or behind: no tangent
        assert!(eq11(2.0, 0.0, 3.0).is_none() && eq11(-5.0, 0.0, 3.0).is_none());
    }

    #[test]
    fn a_path_that_passes_at_the_zone_is_safe_and_through_it_is_not() {
        let b = Mapped {
            class: 2,
            center: [5.0, 0.0],
            half: [0.25, 0.25],
        };
        assert_eq!(segment_rect([0.0, 0.0], [8.0, 0.0], &b), 0.0);
        assert!((segment_rect([0.0, 3.0], [8.0, 3.0], &b) - 2.75).abs() < 1e-12);
        assert!((segment_rect([0.0, 0.0], [4.0, 0.0], &b) - 0.75).abs() < 1e-12);
        // corner nearest
        let d = segment_rect([0.0, 1.0], [4.0, 1.0], &b);
        assert!((d - 0.75f64.hypot(0.75)).abs() < 1e-12, "{d}");
    }

    #[test]
    fn a_trunk_ahead_is_passed_on_the_freer_side_and_the_goal_resumes() {
        let mut a = Avoidance::new(&cfg());
        // trunk 6 m ahead, 0.4 m to the right: pass on its left
        a.observe(
            &report(100, &[([6.0, -0.4, 0.0], [0.5, 0.5, 3.0])]),
            [0.0; 3],
        );
        let Decision::Heading(h) = a.decide([0.0; 3]) else {
            panic!("stopped")
        };
        assert!(h > 0.0 && h < 60f64.to_radians(), "{}", h.to_degrees());
        // the chosen heading keeps w_2/2 + margin from the trunk's centre, less its half diagonal
        let c = 2.1 + 0.3 + 0.25f64.hypot(0.25);
        let clear = (6.0 * h.sin() + 0.4 * h.cos()).abs();
        assert!((clear - c).abs() < 1e-9, "{clear} vs {c}");
        // a report again from the same place changes nothing; once beside it, back to the goal
        a.observe(
            &report(100, &[([1.0, 1.0, 0.0], [9.0, 9.0, 3.0])]),
            [0.0; 3],
        );
        assert_eq!(a.mapped().len(), 1);
        assert_eq!(a.decide([6.0, 2.8, h]), Decision::Heading(0.0));
        // behind it, with the trunk out of sight, the goal too
        assert_eq!(a.decide([9.0, 0.0, 0.0]), Decision::Heading(0.0));
    }

    #[test]
    fn a_wall_across_the_way_stops_the_robot_and_low_boxes_are_stepped_onto() {
        let mut a = Avoidance::new(&cfg());
        a.observe(
            &report(
                1,
                &[
                    ([7.0, 0.0, 0.0], [0.4, 16.0, 2.0]),
                    ([3.0, 0.0, 0.0], [1.0, 1.0, 0.15]),
                ],
            ),
            [0.0; 3],
        );
        assert_eq!(a.mapped().len(), 1, "the 0.15 m box is stepped onto");
        assert_eq!(a.decide([0.0; 3]), Decision::Stop);
        // a wall farther than R + w_2 / 2 does not stop it yet
        let mut a = Avoidance::new(&cfg());
        a.observe(
            &report(1, &[([10.5, 0.0, 0.0], [0.4, 16.0, 2.0])]),
            [0.0; 3],
        );
        assert_eq!(a.decide([0.0; 3]), Decision::Heading(0.0));
    }

    #[test]
    fn reports_go_into_the_odometry_frame_and_bad_ones_are_dropped() {
        let mut a = Avoidance::new(&cfg());
        let yaw = 30f64.to_radians();
        let mut o = report(
            5,
            &[
                ([4.0, 0.0, 0.0], [0.5, 0.5, 3.0]),
                ([f64::NAN, 0.0, 0.0], [0.5, 0.5, 3.0]),
            ],
        );
        o.count = MAX_OBSTACLES as u32 + 9; // a count past the array is cut, not trusted
        a.observe(&o, [1.0, 2.0, yaw]);
        assert_eq!(a.mapped().len(), 1);
        let m = a.mapped()[0];
        assert!((m.center[0] - (1.0 + 4.0 * yaw.cos())).abs() < 1e-12);
        assert!((m.center[1] - (2.0 + 4.0 * yaw.sin())).abs() < 1e-12);
    }

    #[test]
    fn the_map_keeps_the_nearest_when_full() {
        let mut a = Avoidance::new(&cfg());
        for i in 0..(MAP_SIZE as u64 + 4) {
            let x = 3.0 + i as f64;
            a.observe(&report(i, &[([x, 0.0, 0.0], [0.5, 0.5, 3.0])]), [0.0; 3]);
        }
        assert_eq!(a.mapped().len(), MAP_SIZE);
        assert!(a.mapped().iter().any(|m| m.center[0] == 3.0));
    }
}
