//! The geometry every part of hexmesh shares, in one place: the torso's attitude (eq. 2), the
//! least-squares support plane (eq. 4-6), the torso's safety zone (eq. 7-10) and the stability
//! margin NESM (eq. 12-18). The estimator, the planner's posture model, the plant and the
//! recorder all call these; none keeps a copy.

pub mod nesm;
pub mod plane;

pub use nesm::{nesm, Margin};
pub use plane::Plane;

use nalgebra::{Rotation3, Vector3};

/// eq. 2: torso to frame B, R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn attitude(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_euler_angles(roll, pitch, yaw)
}

/// eq. 2 from an IMU's `[roll, pitch, yaw]`.
pub fn attitude_rpy(rpy: &[f64; 3]) -> Rotation3<f64> {
    attitude(rpy[0], rpy[1], rpy[2])
}

/// The torso box's four bottom corners in the torso frame, about its geometric centre: eq. 7's
/// corner D and its mirror images front/back and left/right.
pub fn bottom_corners(size: &Vector3<f64>) -> [Vector3<f64>; 4] {
    let half = size / 2.0;
    [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
        .map(|(sx, sy)| Vector3::new(sx * half.x, sy * half.y, -half.z))
}

/// Safety zone (eq. 7-10): the least height of the torso's bottom corners, `height` giving a
/// corner's (torso frame) height above the ground. Checking every corner, not only eq. 7's D,
/// covers pitch and roll both ways.
pub fn clearance(size: &Vector3<f64>, height: impl Fn(&Vector3<f64>) -> f64) -> f64 {
    bottom_corners(size)
        .iter()
        .map(height)
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_span_the_bottom_face() {
        let c = bottom_corners(&Vector3::new(4.0, 2.0, 1.0));
        assert!(c
            .iter()
            .all(|v| v.z == -0.5 && v.x.abs() == 2.0 && v.y.abs() == 1.0));
        let sum: Vector3<f64> = c.iter().sum();
        assert_eq!(sum, Vector3::new(0.0, 0.0, -2.0));
    }

    #[test]
    fn clearance_is_the_lowest_corner_after_a_pitch() {
        // pitch by +a (nose down): the front corners drop by half.x sin a
        let size = Vector3::new(4.0, 2.0, 1.0);
        let a = 0.1f64;
        let r = attitude(0.0, a, 0.0);
        let c = clearance(&size, |p| 1.0 + (r * p).z);
        let expect = 1.0 - 2.0 * a.sin() - 0.5 * a.cos();
        assert!((c - expect).abs() < 1e-12, "{c} vs {expect}");
    }
}
