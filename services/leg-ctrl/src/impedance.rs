//! Position-based impedance (paper eq. 24) along the torso z axis:
//! m_d dd(c) + b_d d(c) + k_d c = e_f with e_f = F_r - F, where c is the position correction
//! that pushes the foot down (Delta X = -c along z).

#[derive(Debug, Clone, Copy)]
pub struct Impedance {
    pub m_d: f64,
    pub b_d: f64,
    pub k_d: f64,
    pub max_correction: f64,
    c: f64,
    c_dot: f64,
}

impl Impedance {
    pub fn new(m_d: f64, b_d: f64, k_d: f64, max_correction: f64) -> Self {
        Impedance {
            m_d,
            b_d,
            k_d,
            max_correction,
            c: 0.0,
            c_dot: 0.0,
        }
    }

    /// One step of eq. 24, semi-implicit Euler; the correction is clamped (anti-windup).
    pub fn step(&mut self, e_f: f64, dt: f64) -> f64 {
        let c_ddot = (e_f - self.b_d * self.c_dot - self.k_d * self.c) / self.m_d; // eq. 24
        self.c_dot += c_ddot * dt;
        self.c += self.c_dot * dt;
        if self.c.abs() > self.max_correction {
            self.c = self.c.clamp(-self.max_correction, self.max_correction);
            self.c_dot = 0.0;
        }
        self.c
    }

    /// Swing: no force tracking; the correction returns to zero with time constant `tau`.
    pub fn relax(&mut self, tau: f64, dt: f64) -> f64 {
        self.c *= 1.0 - (dt / tau).min(1.0);
        self.c_dot = 0.0;
        self.c
    }

    pub fn correction(&self) -> f64 {
        self.c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed loop on the spring environment of eq. 26, F = k_e (x - x_e), x measured into
    /// the surface, foot at x = x_r + c.
    fn settle(k_d: f64, f_r: f64) -> f64 {
        let (k_e, x_e, x_r) = (1e5, 0.0, 0.05);
        let mut imp = Impedance::new(100.0, 5000.0, k_d, 1.0);
        let mut f = 0.0;
        for _ in 0..200_000 {
            let c = imp.step(f_r - f, 1e-4);
            f = (k_e * (x_r + c - x_e)).max(0.0);
        }
        f_r - f
    }

    #[test]
    fn classic_impedance_steady_state_error_matches_eq31() {
        // known answer 3: k_d 1e4, k_e 1e5, f_r 1e4, x_e 0, x_r 0.05 -> 454.545 N
        let e = settle(1e4, 1e4);
        assert!((e - 454.545).abs() < 0.01, "{e}");
    }

    #[test]
    fn zero_target_stiffness_removes_the_constant_force_error() {
        assert!(settle(0.0, 1e4).abs() < 1e-6);
    }

    #[test]
    fn correction_is_clamped_and_relaxes() {
        let mut imp = Impedance::new(100.0, 1000.0, 0.0, 0.1);
        for _ in 0..10_000 {
            imp.step(1e5, 1e-3);
        }
        assert_eq!(imp.correction(), 0.1);
        for _ in 0..2000 {
            imp.relax(0.1, 1e-3);
        }
        assert!(imp.correction().abs() < 1e-6);
    }
}
