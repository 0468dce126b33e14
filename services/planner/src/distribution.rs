//! Vertical foot-force distribution: force and moment equilibrium about the centre of mass
//! with the smallest forces (least-norm solution); legs with a fixed expected force (the
//! transition phase) are taken out first. A leg's share can be scaled down (weighted least
//! norm, min sum f_i^2 / s_i): a leg about to lift off hands its load to the others. A leg's
//! floor can come from its friction cone ([`cone_floor`]).

use nalgebra::{Matrix3, Vector3};

/// Forces for the legs with `free[i]`; fixed legs keep `f[i]`. Points are (x, y) in frame B,
/// `com` the centre of mass projection, `weight` m g. Returns false when there is no solution.
pub fn distribute(
    points: &[[f64; 2]],
    free: &[bool],
    f: &mut [f64],
    com: [f64; 2],
    weight: f64,
) -> bool {
    let n = points.len().min(MAX_LEGS);
    let mut scale = [0.0; MAX_LEGS];
    for i in 0..n {
        scale[i] = if free[i] { 1.0 } else { 0.0 };
    }
    distribute_scaled(&points[..n], &scale[..n], &mut f[..n], com, weight)
}

/// As [`distribute`] with a share `scale[i]` >= 0 per leg (0: fixed at `f[i]`): the forces
/// minimising sum f_i^2 / s_i under equilibrium, f_i = s_i a_i . lambda.
pub fn distribute_scaled(
    points: &[[f64; 2]],
    scale: &[f64],
    f: &mut [f64],
    com: [f64; 2],
    weight: f64,
) -> bool {
    let mut b = Vector3::new(weight, weight * com[0], weight * com[1]);
    let mut aat = Matrix3::zeros();
    for i in 0..points.len() {
        let row = Vector3::new(1.0, points[i][0], points[i][1]);
        if scale[i] > 0.0 {
            aat += row * row.transpose() * scale[i];
        } else {
            b -= row * f[i];
        }
    }
    let Some(lambda) = aat.lu().solve(&b) else {
        return false;
    };
    for i in 0..points.len() {
        if scale[i] > 0.0 {
            f[i] = scale[i] * lambda.dot(&Vector3::new(1.0, points[i][0], points[i][1]));
        }
    }
    true
}

/// Most legs [`distribute_with_floors`] handles.
pub const MAX_LEGS: usize = 8;

/// What [`distribute_with_floors`] could do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Floor {
    /// Equilibrium with every free leg at or above the floor.
    Kept,
    /// The floor cannot be kept with equilibrium: the plain least-norm forces.
    Plain,
    /// No equilibrium at all (collinear feet); `f` is left as given.
    NoSolution,
}

/// As [`distribute_scaled`], with every free leg's force at least `floors[i]`: legs the
/// solution puts below theirs are fixed there and the rest solved again (an active set; at
/// most one pass per leg). Falls back to the plain solution when the floors cannot be kept
/// (fewer than three legs left free, or one of them still below).
pub fn distribute_with_floors(
    points: &[[f64; 2]],
    scale: &[f64],
    f: &mut [f64],
    com: [f64; 2],
    weight: f64,
    floors: &[f64],
) -> Floor {
    let n = points.len().min(MAX_LEGS);
    let mut active = [0.0; MAX_LEGS];
    active[..n].copy_from_slice(&scale[..n]);
    let mut fixed = [0.0; MAX_LEGS];
    fixed[..n].copy_from_slice(&f[..n]);
    for _ in 0..=n {
        if !distribute_scaled(&points[..n], &active[..n], &mut f[..n], com, weight) {
            break;
        }
        let mut low = false;
        for i in 0..n {
            if active[i] > 0.0 && f[i] < floors[i] {
                (f[i], active[i], low) = (floors[i], 0.0, true);
            }
        }
        if !low {
            return Floor::Kept;
        }
        if active[..n].iter().filter(|a| **a > 0.0).count() < 3 {
            break;
        }
    }
    f[..n].copy_from_slice(&fixed[..n]);
    if distribute_scaled(&points[..n], &scale[..n], &mut f[..n], com, weight) {
        Floor::Plain
    } else {
        f[..n].copy_from_slice(&fixed[..n]);
        Floor::NoSolution
    }
}

/// The least force along the torso z axis that keeps a foot's force inside `margin` of its
/// friction cone: `h` the measured force less its torso-z part, `z` the torso z axis and `n`
/// the ground normal (unit vectors, one frame). |t(h)| + F |t(z)| <= mu (n.h + F n.z), t the
/// part tangential to the ground (the triangle inequality: a bound, never short). None when
/// no force along z can (the torso tilted past the cone).
pub fn cone_floor(
    h: &Vector3<f64>,
    z: &Vector3<f64>,
    n: &Vector3<f64>,
    mu: f64,
    margin: f64,
) -> Option<f64> {
    let m = mu * margin;
    let tangential = |v: &Vector3<f64>| (v - n * v.dot(n)).norm();
    let per_newton = m * z.dot(n) - tangential(z);
    if per_newton <= 0.0 {
        return None;
    }
    Some(((tangential(h) - m * h.dot(n)) / per_newton).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`distribute_with_floors`] with every free leg's floor `floor` times its share.
    fn distribute_with_floor(
        points: &[[f64; 2]],
        scale: &[f64],
        f: &mut [f64],
        com: [f64; 2],
        weight: f64,
        floor: f64,
    ) -> Floor {
        let floors: Vec<f64> = scale.iter().map(|s| floor * s).collect();
        distribute_with_floors(points, scale, f, com, weight, &floors)
    }

    const W: f64 = 34825.5;
    /// Six feet on a 2.4 x 1.8 m rectangle.
    const SIX: [[f64; 2]; 6] = [
        [1.2, 0.9],
        [0.0, 0.9],
        [-1.2, 0.9],
        [1.2, -0.9],
        [0.0, -0.9],
        [-1.2, -0.9],
    ];

    #[test]
    fn known_answers_four_and_six_feet() {
        // known answer 4
        let four = [[1.0, 0.5], [1.0, -0.5], [-1.0, 0.5], [-1.0, -0.5]];
        let mut f = [0.0; 4];
        assert!(distribute(&four, &[true; 4], &mut f, [0.0, 0.0], W));
        assert!(f.iter().all(|v| (v - 8706.375).abs() < 1e-6));
        assert!(distribute(&four, &[true; 4], &mut f, [0.2, 0.0], W));
        assert!((f[0] - 10447.65).abs() < 1e-6 && (f[3] - 6965.10).abs() < 1e-6);
        let mut f = [0.0; 6];
        assert!(distribute(&SIX, &[true; 6], &mut f, [0.0, 0.0], W));
        assert!(f.iter().all(|v| (v - 5804.25).abs() < 1e-6));
    }

    #[test]
    fn fixed_legs_keep_their_force_and_equilibrium_holds() {
        let mut f = [6000.0, 0.0, 0.0, 0.0, 6000.0, 0.0];
        let free = [false, true, true, true, false, true];
        assert!(distribute(&SIX, &free, &mut f, [0.1, 0.0], W));
        assert_eq!((f[0], f[4]), (6000.0, 6000.0));
        let sum: f64 = f.iter().sum();
        let mx: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[0]).sum();
        let my: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[1]).sum();
        assert!((sum - W).abs() < 1e-6 && (mx - 0.1 * W).abs() < 1e-6 && my.abs() < 1e-6);
    }

    /// The centre of mass near the front edge of a four-foot support: least-norm asks a pull
    /// of a rear leg; with the floor every leg pushes at least the floor and equilibrium holds.
    #[test]
    fn the_floor_keeps_every_support_leg_pushing() {
        let four = [[1.0, 0.8], [1.2, -0.8], [-1.0, 0.5], [-1.2, -0.6]];
        let com = [0.9, 0.1];
        let mut f = [0.0; 4];
        assert!(distribute(&four, &[true; 4], &mut f, com, W));
        assert!(f.iter().any(|v| *v < 500.0), "{f:?}");
        assert_eq!(
            distribute_with_floor(&four, &[1.0; 4], &mut f, com, W, 500.0),
            Floor::Kept
        );
        assert!(f.iter().all(|v| *v >= 500.0 - 1e-9), "{f:?}");
        let sum: f64 = f.iter().sum();
        let mx: f64 = f.iter().zip(&four).map(|(f, p)| f * p[0]).sum();
        let my: f64 = f.iter().zip(&four).map(|(f, p)| f * p[1]).sum();
        assert!((sum - W).abs() < 1e-6 && (mx - com[0] * W).abs() < 1e-6);
        assert!((my - com[1] * W).abs() < 1e-6);
        // outside the support: no floor can hold it, and the plain solution is left
        let out = [3.0, 0.0];
        assert_eq!(
            distribute_with_floor(&four, &[1.0; 4], &mut f, out, W, 500.0),
            Floor::Plain
        );
        let mut plain = [0.0; 4];
        distribute(&four, &[true; 4], &mut plain, out, W);
        assert_eq!(f, plain);
    }

    #[test]
    fn collinear_support_has_no_solution() {
        let line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        let mut f = [0.0; 3];
        assert!(!distribute(&line, &[true; 3], &mut f, [0.0, 0.5], W));
        assert_eq!(
            distribute_with_floor(&line, &[1.0; 3], &mut f, [0.0, 0.5], W, 500.0),
            Floor::NoSolution
        );
    }

    /// A leg whose share falls to zero hands its load to the others: its force falls with
    /// the share, equilibrium holds throughout, and at zero it carries nothing.
    #[test]
    fn a_scaled_share_hands_the_load_over() {
        let mut last = f64::INFINITY;
        for k in 0..=10 {
            let s = 1.0 - k as f64 / 10.0;
            let scale = [1.0, 1.0, s, s, 1.0, 1.0];
            let mut f = [0.0; 6];
            assert!(distribute_scaled(&SIX, &scale, &mut f, [0.1, 0.05], W));
            let sum: f64 = f.iter().sum();
            let mx: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[0]).sum();
            let my: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[1]).sum();
            assert!((sum - W).abs() < 1e-6 && (mx - 0.1 * W).abs() < 1e-6);
            assert!((my - 0.05 * W).abs() < 1e-6);
            assert!(f[2] < last, "{k}: {f:?}");
            last = f[2];
            // the floor scales with the share
            assert_eq!(
                distribute_with_floor(&SIX, &scale, &mut f, [0.1, 0.05], W, 500.0),
                Floor::Kept
            );
            assert!(f[3] >= 500.0 * s - 1e-9);
        }
        assert_eq!(last, 0.0);
    }

    /// Known answers of the cone's floor: flat ground, a slope under a level torso, a torso
    /// tilted past the cone.
    #[test]
    fn the_cone_floor_carries_the_tangential_force() {
        let z = Vector3::z();
        // flat: 300 N sideways at mu 0.5, margin 0.6 needs 300 / 0.3 = 1000 N
        let h = Vector3::new(300.0, 0.0, 0.0);
        let f = cone_floor(&h, &z, &z, 0.5, 0.6).unwrap();
        assert!((f - 1000.0).abs() < 1e-9, "{f}");
        assert_eq!(cone_floor(&Vector3::zeros(), &z, &z, 0.5, 0.6), Some(0.0));
        // 14 deg slope, level torso: a vertical force alone is inside 0.3's cone
        // (tan 14 deg = 0.249), needs nothing more; 300 N uphill needs more than on the flat
        let a = 14f64.to_radians();
        let n = Vector3::new(-a.sin(), 0.0, a.cos());
        assert_eq!(cone_floor(&Vector3::zeros(), &z, &n, 0.5, 0.6), Some(0.0));
        let up = cone_floor(&h, &z, &n, 0.5, 0.6).unwrap();
        // |t(h)| = 300 cos a, n.h = -300 sin a; per newton 0.3 cos a - sin a
        let want = (300.0 * a.cos() + 0.3 * 300.0 * a.sin()) / (0.3 * a.cos() - a.sin());
        assert!((up - want).abs() < 1e-9 && up > 1000.0, "{up} {want}");
        // a cone narrower than the tilt: no force along z keeps the foot inside
        assert_eq!(cone_floor(&h, &z, &n, 0.5, 0.4), None);
    }

    /// A leg's own floor is kept with equilibrium; the others carry less.
    #[test]
    fn per_leg_floors_are_kept_with_equilibrium() {
        let mut plain = [0.0; 6];
        distribute(&SIX, &[true; 6], &mut plain, [0.1, 0.05], W);
        let mut floors = [500.0; 6];
        floors[1] = plain[1] + 3000.0;
        let mut f = [0.0; 6];
        assert_eq!(
            distribute_with_floors(&SIX, &[1.0; 6], &mut f, [0.1, 0.05], W, &floors),
            Floor::Kept
        );
        assert!((f[1] - floors[1]).abs() < 1e-9, "{f:?}");
        let sum: f64 = f.iter().sum();
        let mx: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[0]).sum();
        let my: f64 = f.iter().zip(&SIX).map(|(f, p)| f * p[1]).sum();
        assert!((sum - W).abs() < 1e-6 && (mx - 0.1 * W).abs() < 1e-6);
        assert!((my - 0.05 * W).abs() < 1e-6);
        assert!(f.iter().zip(&floors).all(|(f, m)| *f >= m - 1e-9), "{f:?}");
        // more than the robot weighs: not kept, the plain solution instead
        floors[1] = 2.0 * W;
        assert_eq!(
            distribute_with_floors(&SIX, &[1.0; 6], &mut f, [0.1, 0.05], W, &floors),
            Floor::Plain
        );
        assert_eq!(f, plain);
    }
}
