//! The force outer loop along the torso z axis. `c` is the position correction that pushes the
//! foot down (Delta X = -c along z), e_f = F_r - F the force error.
//!
//! - `position`: c = 0, pure position control.
//! - `ic`: classic impedance, eq. 24: m_d c'' + b_d c' + k_d c = e_f.
//! - `ad`: eq. 33 with the adaptive term of eq. 32: m_d c'' + b_d c' = e_f + Gamma,
//!   Gamma(t) = Gamma(t - k) + zeta e_f(t - k).
//! - `af`: `ad` with b_d = b_d0 + Delta b from the fuzzy rules (eq. 38-39), kept above a floor.
//!
//! Semi-implicit Euler at the 1 ms cycle; the correction is clamped, and while it is, Gamma stops
//! integrating (anti-windup).

use crate::fuzzy::{denormalise, normalise, Fuzzy};
use hexmesh_config::{ForceMethod, FuzzyConfig};

#[derive(Debug, Clone)]
pub struct Impedance {
    pub method: ForceMethod,
    pub m_d: f64,
    /// Base damping b_d0, the reference of AF's Delta b range.
    pub b_d: f64,
    pub k_d: f64,
    pub zeta: f64,
    pub max_correction: f64,
    fuzzy: Fuzzy,
    fz: FuzzyConfig,
    c: f64,
    c_dot: f64,
    gamma: f64,
    e_prev: f64,
    /// Low-passed dE_f/dt, N/s.
    e_rate: f64,
    /// Damping used in the last step.
    damping: f64,
    /// This cycle's base damping b_0 (the schedule's, else b_d0) and the stability bound the
    /// damping never goes below, N s/m.
    base: f64,
    bound: f64,
}

impl Impedance {
    pub fn new(
        method: ForceMethod,
        m_d: f64,
        b_d: f64,
        k_d: f64,
        zeta: f64,
        max_correction: f64,
        fz: FuzzyConfig,
    ) -> Self {
        Impedance {
            method,
            m_d,
            b_d,
            k_d,
            zeta,
            max_correction,
            fuzzy: Fuzzy::default(),
            fz,
            c: 0.0,
            c_dot: 0.0,
            gamma: 0.0,
            e_prev: 0.0,
            e_rate: 0.0,
            damping: b_d,
            base: b_d,
            bound: 0.0,
        }
    }

    /// The scheduled base damping b_0 and the bound under it, N s/m (`schedule::Schedule`).
    pub fn set_base(&mut self, base: f64, bound: f64) {
        self.base = base;
        self.bound = bound;
    }

    /// Classic impedance with the given figures (tests and benches).
    pub fn classic(m_d: f64, b_d: f64, k_d: f64, max_correction: f64) -> Self {
        Self::new(
            ForceMethod::Ic,
            m_d,
            b_d,
            k_d,
            0.0,
            max_correction,
            FuzzyConfig::default(),
        )
    }

    /// One control step with force error `e_f`; returns the correction c.
    pub fn step(&mut self, e_f: f64, dt: f64) -> f64 {
        // error rate for the fuzzy input (eq. 38), low-passed against sensor noise
        let raw = (e_f - self.e_prev) / dt;
        let a = if self.fz.ec_filter_s > 0.0 {
            (dt / self.fz.ec_filter_s).min(1.0)
        } else {
            1.0
        };
        self.e_rate += (raw - self.e_rate) * a;
        let (k, drive) = match self.method {
            ForceMethod::Position => {
                self.e_prev = e_f;
                self.damping = self.base;
                return 0.0;
            }
            ForceMethod::Ic => {
                self.damping = self.base;
                (self.k_d, e_f) // eq. 24
            }
            ForceMethod::Ad | ForceMethod::Af => {
                self.damping = if self.method == ForceMethod::Af {
                    let e = normalise(e_f, self.fz.e_range);
                    let ec = normalise(self.e_rate / self.fz.kappa, self.fz.ec_range);
                    let db = denormalise(self.fuzzy.infer(e, ec), self.fz.db_range); // eq. 39
                                                                                     // the range is the paper's on b_d0: scaled to the scheduled base
                    (self.base + db * (self.base / self.b_d))
                        .max(self.bound)
                        .max(self.fz.b_floor)
                } else {
                    self.base
                };
                (0.0, e_f + self.gamma) // eq. 33, k_d = 0
            }
        };
        let c_ddot = (drive - self.damping * self.c_dot - k * self.c) / self.m_d;
        self.c_dot += c_ddot * dt;
        self.c += self.c_dot * dt;
        let saturated = self.c.abs() > self.max_correction;
        if saturated {
            self.c = self.c.clamp(-self.max_correction, self.max_correction);
            self.c_dot = 0.0;
        }
        if matches!(self.method, ForceMethod::Ad | ForceMethod::Af) {
            // eq. 32 for the next cycle: Gamma(t + k) = Gamma(t) + zeta e_f(t); frozen while the
            // correction is saturated in the direction the error pushes
            if !(saturated && e_f.signum() == self.c.signum()) {
                self.gamma += self.zeta * e_f;
            }
        }
        self.e_prev = e_f;
        self.c
    }

    /// Swing: no force tracking; the correction returns to zero with time constant `tau`,
    /// the adaptation is frozen. A foot the force loop left above its plan (c < 0) is let down
    /// at half the rate the plan lifts it (`rise`, m this cycle): lift-off never presses the
    /// ground again. A foot still on the ground after lift-off (`loaded`) keeps its
    /// correction and rises with the plan; it is never let down, whichever way the plan moves
    /// (in the torso frame a pitched torso's plan can dip).
    pub fn relax(&mut self, tau: f64, dt: f64, rise: f64, loaded: bool) -> f64 {
        let relaxed = self.c * (1.0 - (dt / tau).min(1.0));
        self.c = if loaded {
            self.c.min(relaxed) + rise.min(0.0)
        } else if self.c < 0.0 {
            // half the plan's rise goes to the correction: the foot still rises, clear of
            // a ground the torso's own motion may press it back onto
            relaxed.min(self.c + 0.5 * rise.max(0.0))
        } else {
            relaxed
        }
        .clamp(-self.max_correction, self.max_correction);
        self.c_dot = 0.0;
        self.e_prev = 0.0;
        self.e_rate = 0.0;
        self.c
    }

    /// Touch-down: the adaptation starts afresh.
    pub fn touch_down(&mut self) {
        self.gamma = 0.0;
    }

    pub fn correction(&self) -> f64 {
        self.c
    }

    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    pub fn damping(&self) -> f64 {
        self.damping
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn law(method: ForceMethod, b_d: f64, k_d: f64, zeta: f64) -> Impedance {
        Impedance::new(method, 100.0, b_d, k_d, zeta, 10.0, FuzzyConfig::default())
    }

    /// Closed loop on the spring environment of eq. 26, F = k_e (x - x_e), x measured into the
    /// surface, foot at x = x_r + c (an ideal inner loop); returns the force error over time.
    fn run(
        imp: &mut Impedance,
        k_e: f64,
        x_r: f64,
        f_r: impl Fn(f64) -> f64,
        t_end: f64,
    ) -> Vec<f64> {
        let x_e = 0.0;
        let mut f = 0.0;
        let mut errs = Vec::new();
        let n = (t_end / DT) as usize;
        for i in 0..n {
            let t = i as f64 * DT;
            let e = f_r(t) - f;
            errs.push(e);
            let c = imp.step(e, DT);
            f = k_e * (x_r + c - x_e);
        }
        errs
    }

    #[test]
    fn classic_impedance_constant_force_error_is_eq_31() {
        // known answer 3: k_d 1e4, k_e 1e5, f_r 1e4, x_e 0, x_r 0.05 -> 454.545 N
        let mut imp = law(ForceMethod::Ic, 5000.0, 1e4, 0.0);
        let e = *run(&mut imp, 1e5, 0.05, |_| 1e4, 30.0).last().unwrap();
        assert!((e - 454.545).abs() < 0.01, "{e}");
        // k_d A / (k_e + k_d) with x_r = x_e: 1e4 x 1e4 / 1.1e5 = 909.09 N
        let mut imp = law(ForceMethod::Ic, 5000.0, 1e4, 0.0);
        let e = *run(&mut imp, 1e5, 0.0, |_| 1e4, 30.0).last().unwrap();
        assert!((e - 909.091).abs() < 0.01, "{e}");
    }

    #[test]
    fn zero_target_stiffness_removes_the_constant_error_not_the_ramp_error() {
        let mut imp = law(ForceMethod::Ic, 5000.0, 0.0, 0.0);
        let e = *run(&mut imp, 1e5, 0.0, |_| 1e4, 30.0).last().unwrap();
        assert!(e.abs() < 1e-6, "{e}");
        // ramp f_r = B t with k_d = 0: b_d B / k_e = 5000 x 2000 / 1e5 = 100 N
        let mut imp = law(ForceMethod::Ic, 5000.0, 0.0, 0.0);
        let e = *run(&mut imp, 1e5, 0.0, |t| 2000.0 * t, 30.0)
            .last()
            .unwrap();
        assert!((e - 100.0).abs() < 0.01, "{e}");
    }

    #[test]
    fn adaptation_removes_both() {
        for f_r in [
            Box::new(|_: f64| 1e4) as Box<dyn Fn(f64) -> f64>,
            Box::new(|t: f64| 2000.0 * t),
        ] {
            let mut imp = law(ForceMethod::Ad, 5000.0, 0.0, 0.01);
            let e = *run(&mut imp, 1e5, 0.0, f_r, 30.0).last().unwrap();
            assert!(e.abs() < 0.5, "{e}");
        }
    }

    #[test]
    fn eq_37_bound_separates_stable_from_diverging() {
        let (m, b, k) = (100.0, 2000.0, DT);
        let bound = k * b / (m + k * b); // 0.019608
        let peak = |zeta: f64| {
            let mut imp = law(ForceMethod::Ad, b, 0.0, zeta);
            let e = run(&mut imp, 1e5, 0.0, |_| 1e4, 60.0);
            e[e.len() - 5000..]
                .iter()
                .fold(0.0f64, |a, x| a.max(x.abs()))
        };
        assert!(
            peak(0.9 * bound) < 1.0,
            "inside the bound the error dies out"
        );
        assert!(peak(1.2 * bound) > 1e4, "outside it grows");
    }

    #[test]
    fn af_damping_stays_above_its_floor_and_errors_vanish() {
        let mut imp = law(ForceMethod::Af, 2000.0, 0.0, 0.005);
        let e = run(
            &mut imp,
            1e5,
            0.0,
            |t| if t < 1.0 { 0.0 } else { 6000.0 },
            30.0,
        );
        assert!(e.last().unwrap().abs() < 0.5);
        assert!(imp.damping() >= 500.0);
    }

    /// The loop of `run` behind a first-order position servo, tau x' + x = x_r + c (the
    /// robot's own valve loop in stance, docs/plant.md), on the spring k_e from 1000 N short
    /// of f_r; returns the largest |e_f| of the last second, N.
    fn lagged_peak(imp: &mut Impedance, k_e: f64, tau: f64, t_end: f64) -> f64 {
        let f_r = 5000.0;
        let x_r = 4000.0 / k_e;
        let mut x = x_r;
        let mut peak = 0.0f64;
        let n = (t_end / DT) as usize;
        for i in 0..n {
            let e = f_r - k_e * x;
            let c = imp.step(e, DT);
            x += (x_r + c - x) * DT / tau;
            if !x.is_finite() {
                return f64::INFINITY;
            }
            if i >= n - 1000 {
                peak = peak.max(e.abs());
            }
        }
        peak
    }

    /// Each law with the servo's lag (tau 0.18 s), on hard ground (2e6 N/m) and on foam
    /// (2e4): stable with the damping at 1.5 x the Routh bound (AF: its base there and its
    /// floor at the bound), diverging at 0.4 x the bound. The bound is computed, not set.
    #[test]
    fn every_law_is_stable_above_the_routh_bound_and_not_well_under_it() {
        use crate::schedule::damping_bound;
        let tau = 0.18;
        let zeta = 0.002;
        for k_e in [2e6, 2e4] {
            for method in [ForceMethod::Ic, ForceMethod::Ad, ForceMethod::Af] {
                let (k_d, g) = match method {
                    ForceMethod::Ic => (1e4, 0.0),
                    _ => (0.0, zeta / DT),
                };
                let bound = damping_bound(100.0, k_d, k_e, tau, g).unwrap();
                let peak = |scale: f64, floor: f64| {
                    let mut imp = law(method, 2000.0, k_d, zeta);
                    imp.set_base(scale * bound, floor * bound);
                    lagged_peak(&mut imp, k_e, tau, 40.0)
                };
                let stable = peak(1.5, 1.0);
                let unstable = peak(0.4, 0.4);
                // IC keeps eq. 31's bias k_d e / (k_d + k_e); the others converge to zero
                let rest = if method == ForceMethod::Ic {
                    1000.0 * k_d / (k_d + k_e) + 1.0
                } else {
                    1.0
                };
                assert!(
                    stable < rest,
                    "{method:?} {k_e}: {stable} at 1.5 x {bound:.0}"
                );
                assert!(
                    unstable > 1e4,
                    "{method:?} {k_e}: {unstable} at 0.4 x {bound:.0}"
                );
            }
        }
    }

    #[test]
    fn correction_is_clamped_and_relaxes() {
        let mut imp = Impedance::classic(100.0, 1000.0, 0.0, 0.1);
        for _ in 0..10_000 {
            imp.step(1e5, 1e-3);
        }
        assert_eq!(imp.correction(), 0.1);
        for _ in 0..2000 {
            imp.relax(0.1, 1e-3, 1.0, false);
        }
        assert!(imp.correction().abs() < 1e-6);
    }

    #[test]
    fn position_control_never_corrects() {
        let mut imp = law(ForceMethod::Position, 2000.0, 0.0, 0.0);
        assert_eq!(imp.step(5000.0, DT), 0.0);
    }
}
