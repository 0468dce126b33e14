//! Low-impact swing profiles: sinusoidal acceleration, so velocity and acceleration are zero
//! at lift-off and touch-down (the paper's foot trajectory, section 4).

use core::f64::consts::TAU;

/// Cycloid 0 -> 1 over u in [0, 1]: position, and d/du.
pub fn cycloid(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    (u - (TAU * u).sin() / TAU, 1.0 - (TAU * u).cos())
}

/// Lift 0 -> 1 -> 0 over u in [0, 1] (a cycloid up and one down): height, and d/du.
pub fn lift(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    if u < 0.5 {
        let (p, d) = cycloid(2.0 * u);
        (p, 2.0 * d)
    } else {
        let (p, d) = cycloid(2.0 * (1.0 - u));
        (p, -2.0 * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycloid_known_answer() {
        // known answer 5: S = 0.4 m, T = 1 s: x(T/2) = 0.2, peak speed 0.8, peak accel 2.513
        let (s, t) = (0.4, 1.0);
        assert!((s * cycloid(0.5).0 - 0.2).abs() < 1e-12);
        assert!((s / t * cycloid(0.5).1 - 0.8).abs() < 1e-12);
        let h = 1e-6;
        let acc = |u: f64| s / (t * t) * (cycloid(u + h).1 - cycloid(u - h).1) / (2.0 * h);
        assert!((acc(0.25) - 2.513).abs() < 1e-3);
        assert!(acc(h).abs() < 1e-3 && cycloid(0.0).1 == 0.0 && cycloid(1.0).1.abs() < 1e-12);
    }

    #[test]
    fn lift_starts_and_ends_at_rest() {
        assert_eq!(lift(0.0), (0.0, 0.0));
        assert!((lift(0.5).0 - 1.0).abs() < 1e-12);
        assert!(lift(1.0).0.abs() < 1e-12 && lift(1.0).1.abs() < 1e-12);
    }
}
