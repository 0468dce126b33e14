//! Leg kinematics: forward (paper eq. 1, with the mount's yaw), inverse and Jacobian.

use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum IkError {
    #[error("foot target out of reach")]
    OutOfReach,
    #[error("non-finite foot target")]
    NonFinite,
}

/// One leg: hip yaw theta1, thigh theta2, shin theta3 (D-H of paper Table 1, alpha1 = pi/2).
/// theta2 > 0 turns the thigh down; theta3 > 0 folds the shin down from the thigh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    pub mount: Vector3<f64>,
    pub yaw: f64,
    pub l1: f64,
    pub l2: f64,
    pub l3: f64,
    pub q_min: [f64; 3],
    pub q_max: [f64; 3],
}

/// Sines and cosines of a leg's yaw + theta1, theta2 and theta2 + theta3, the angles of
/// [`Leg::fk_jacobian`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trig(pub [(f64, f64); 3]);

impl Trig {
    pub fn of_leg(leg: &Leg, q: &[f64; 3]) -> Self {
        Trig([
            (leg.yaw + q[0]).sin_cos(),
            q[1].sin_cos(),
            (q[1] + q[2]).sin_cos(),
        ])
    }

    /// From the joints' own sines and cosines and the yaw's: the sums by the addition
    /// theorem, with no further call of the sine (the plant's sub-steps).
    pub fn of_joints(yaw: (f64, f64), q: &[(f64, f64); 3]) -> Self {
        Trig([sum(yaw, q[0]), q[1], sum(q[1], q[2])])
    }
}

/// sin and cos of a + b from those of a and b.
pub fn sum((sa, ca): (f64, f64), (sb, cb): (f64, f64)) -> (f64, f64) {
    (sa * cb + ca * sb, ca * cb - sa * sb)
}

impl Leg {
    /// Foot position in the torso frame (eq. 1, leg plane turned by the mount yaw).
    pub fn fk(&self, q: &[f64; 3]) -> Vector3<f64> {
        let (s1, c1) = (self.yaw + q[0]).sin_cos();
        let reach = self.l1 + self.l2 * q[1].cos() + self.l3 * (q[1] + q[2]).cos();
        Vector3::new(
            self.mount.x + c1 * reach,
            self.mount.y + s1 * reach,
            self.mount.z - self.l2 * q[1].sin() - self.l3 * (q[1] + q[2]).sin(),
        )
    }

    /// Hip, thigh joint, knee and foot in the torso frame (the links run between them).
    pub fn joint_points(&self, q: &[f64; 3]) -> [Vector3<f64>; 4] {
        let (s1, c1) = (self.yaw + q[0]).sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let thigh = self.mount + Vector3::new(c1, s1, 0.0) * self.l1;
        let knee = thigh + Vector3::new(c1 * c2, s1 * c2, -s2) * self.l2;
        let foot = knee + Vector3::new(c1 * c23, s1 * c23, -s23) * self.l3;
        [self.mount, thigh, knee, foot]
    }

    /// d(foot)/dq in the torso frame.
    pub fn jacobian(&self, q: &[f64; 3]) -> Matrix3<f64> {
        self.fk_jacobian(q).1
    }

    /// [`Self::fk`] and [`Self::jacobian`] together, sharing their trigonometry.
    pub fn fk_jacobian(&self, q: &[f64; 3]) -> (Vector3<f64>, Matrix3<f64>) {
        self.fk_jacobian_trig(&Trig::of_leg(self, q))
    }

    /// [`Self::fk_jacobian`] from the angles' sines and cosines (see [`Trig`]).
    pub fn fk_jacobian_trig(&self, t: &Trig) -> (Vector3<f64>, Matrix3<f64>) {
        let [(s1, c1), (s2, c2), (s23, c23)] = t.0;
        let reach = self.l1 + self.l2 * c2 + self.l3 * c23;
        let dreach2 = -self.l2 * s2 - self.l3 * s23;
        let dreach3 = -self.l3 * s23;
        let p = Vector3::new(
            self.mount.x + c1 * reach,
            self.mount.y + s1 * reach,
            self.mount.z - self.l2 * s2 - self.l3 * s23,
        );
        let j = Matrix3::new(
            -s1 * reach,
            c1 * dreach2,
            c1 * dreach3,
            c1 * reach,
            s1 * dreach2,
            s1 * dreach3,
            0.0,
            -self.l2 * c2 - self.l3 * c23,
            -self.l3 * c23,
        );
        (p, j)
    }

    /// Joint angles for a foot position in the torso frame, knee-up solution.
    pub fn ik(&self, p: &Vector3<f64>) -> Result<[f64; 3], IkError> {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(IkError::NonFinite);
        }
        let d = p - self.mount;
        let heading = d.y.atan2(d.x);
        let q1 = wrap(heading - self.yaw);
        let rho = d.x.hypot(d.y) - self.l1;
        let down = -d.z;
        let r2 = rho * rho + down * down;
        let c3 = (r2 - self.l2 * self.l2 - self.l3 * self.l3) / (2.0 * self.l2 * self.l3);
        if !(-1.0..=1.0).contains(&c3) {
            return Err(IkError::OutOfReach);
        }
        let q3 = c3.acos();
        let q2 = down.atan2(rho) - (self.l3 * q3.sin()).atan2(self.l2 + self.l3 * q3.cos());
        Ok([q1, q2, q3])
    }

    /// Every joint within its range.
    pub fn in_range(&self, q: &[f64; 3]) -> bool {
        (0..3).all(|k| q[k] >= self.q_min[k] && q[k] <= self.q_max[k])
    }

    pub fn clamp(&self, q: &mut [f64; 3]) {
        for (i, v) in q.iter_mut().enumerate() {
            *v = v.clamp(self.q_min[i], self.q_max[i]);
        }
    }
}

fn wrap(a: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    (a + core::f64::consts::PI).rem_euclid(two_pi) - core::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_joint_points_end_at_the_foot() {
        let leg = Leg {
            mount: Vector3::new(1.0, 0.5, 0.1),
            yaw: 0.7,
            l1: 0.3,
            l2: 1.1,
            l3: 1.3,
            q_min: [-1.0; 3],
            q_max: [1.0; 3],
        };
        let q = [0.2, 0.4, 1.1];
        let j = leg.joint_points(&q);
        assert!((j[3] - leg.fk(&q)).norm() < 1e-12);
        for (k, l) in [0.3, 1.1, 1.3].into_iter().enumerate() {
            assert!(((j[k + 1] - j[k]).norm() - l).abs() < 1e-12);
        }
    }

    #[test]
    fn fk_jacobian_matches_fk_and_jacobian() {
        let l = leg(45.0);
        let q = [0.3, -0.8, 2.1];
        let (p, j) = l.fk_jacobian(&q);
        assert_eq!(p, l.fk(&q));
        assert_eq!(j, l.jacobian(&q));
    }

    fn leg(yaw_deg: f64) -> Leg {
        Leg {
            mount: Vector3::new(1.0, 0.45, 0.0),
            yaw: yaw_deg.to_radians(),
            l1: 0.3,
            l2: 1.1,
            l3: 1.3,
            q_min: [-1.0; 3],
            q_max: [3.0; 3],
        }
    }

    #[test]
    fn fk_matches_eq1_by_hand() {
        // yaw 0, theta = (0, 0, pi/2): reach l1 + l2, foot l3 below the mount
        let p = leg(0.0).fk(&[0.0, 0.0, core::f64::consts::FRAC_PI_2]);
        assert!((p - Vector3::new(1.0 + 1.4, 0.45, -1.3)).norm() < 1e-12);
    }

    #[test]
    fn ik_inverts_fk() {
        for yaw in [45.0, 90.0, -135.0] {
            let l = leg(yaw);
            let q = [0.2, -0.6, 1.7];
            let back = l.ik(&l.fk(&q)).unwrap();
            for i in 0..3 {
                assert!((back[i] - q[i]).abs() < 1e-9, "{yaw} {back:?}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let l = leg(30.0);
        let q = [0.1, -0.5, 1.6];
        let j = l.jacobian(&q);
        for k in 0..3 {
            let mut qp = q;
            qp[k] += 1e-7;
            let fd = (l.fk(&qp) - l.fk(&q)) / 1e-7;
            assert!((fd - j.column(k)).norm() < 1e-5);
        }
    }

    #[test]
    fn out_of_reach_is_an_error() {
        assert_eq!(
            leg(0.0).ik(&Vector3::new(9.0, 0.0, 0.0)),
            Err(IkError::OutOfReach)
        );
        assert_eq!(
            leg(0.0).ik(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(IkError::NonFinite)
        );
    }
}
