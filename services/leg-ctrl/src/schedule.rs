//! The damping scheduled on the ground under the foot (issue 33, items 1-2).
//!
//! - [`ContactStiffness`]: k_e of eq. 26 (the leg and the ground in series) estimated online, as
//!   the tangent of the measured foot force against the foot's measured height in the torso
//!   frame while the foot is down.
//! - [`damping_bound`]: the smallest damping that keeps the force loop stable on a spring k_e
//!   behind a position servo of lag tau (Routh-Hurwitz on the loop's characteristic polynomial).
//! - [`Schedule`]: b_0 = max(b_d0, margin x bound(k_e)), rising at once with k_e and falling
//!   with the time constant `fall_s`.

// `!(x > 0.0)` on purpose: a NaN must fail the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use hexmesh_config::ScheduleConfig;

/// The force loop's characteristic polynomial on a spring k_e behind a first-order servo
/// (tau x' + x = c), with the impedance (m s^2 + b s + k_d) C = E (1 + g / s), g = zeta / dt
/// the adaptation rate of eq. 32 (0: no adaptation):
/// m tau s^4 + (m + b tau) s^3 + (b + k_d tau) s^2 + (k_d + k_e) s + k_e g.
/// True when every root lies in the open left half-plane (Routh-Hurwitz).
pub fn hurwitz(m: f64, b: f64, k_d: f64, k_e: f64, tau: f64, g: f64) -> bool {
    let (a4, a3, a2, a1, a0) = (m * tau, m + b * tau, b + k_d * tau, k_d + k_e, k_e * g);
    if [a4, a3, a2, a1].iter().any(|a| !(*a > 0.0)) || a0 < 0.0 {
        return false;
    }
    if a0 == 0.0 {
        // the cubic left after dividing by s
        return a3 * a2 > a4 * a1;
    }
    a3 * a2 > a4 * a1 && a3 * a2 * a1 > a4 * a1 * a1 + a3 * a3 * a0
}

/// Largest damping searched, N s/m.
pub const B_SEARCH_MAX: f64 = 1e7;

/// The smallest damping b for which the loop of [`hurwitz`] is stable, N s/m; `None` when no
/// damping up to [`B_SEARCH_MAX`] is (an adaptation too fast for the servo: tau g >= 1).
pub fn damping_bound(m: f64, k_d: f64, k_e: f64, tau: f64, g: f64) -> Option<f64> {
    if !hurwitz(m, B_SEARCH_MAX, k_d, k_e, tau, g) {
        return None;
    }
    if hurwitz(m, 0.0, k_d, k_e, tau, g) {
        return Some(0.0);
    }
    // stable above the bound: bisect on the boundary, to 0.1 %
    let (mut lo, mut hi) = (0.0, B_SEARCH_MAX);
    while hi - lo > 1e-3 * hi.max(1.0) {
        let mid = 0.5 * (lo + hi);
        if hurwitz(m, mid, k_d, k_e, tau, g) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// Time constant of the low-pass both inputs of the fit pass, s.
pub const PREFILTER_S: f64 = 0.005;

/// Exponentially weighted least squares of F on z over one window.
#[derive(Debug, Clone, Copy)]
struct Fit {
    alpha: f64,
    n: u32,
    z: f64,
    f: f64,
    var_z: f64,
    cov_zf: f64,
}

impl Fit {
    fn new(window_s: f64, dt: f64) -> Self {
        Fit {
            alpha: (dt / window_s).min(1.0),
            n: 0,
            z: 0.0,
            f: 0.0,
            var_z: 0.0,
            cov_zf: 0.0,
        }
    }

    fn update(&mut self, z: f64, f: f64) {
        if self.n == 0 {
            self.z = z;
            self.f = f;
        }
        self.n = self.n.saturating_add(1);
        let a = self.alpha;
        let (dz, df) = (z - self.z, f - self.f);
        self.z += a * dz;
        self.f += a * df;
        self.var_z = (1.0 - a) * (self.var_z + a * dz * dz);
        self.cov_zf = (1.0 - a) * (self.cov_zf + a * dz * df);
    }

    /// The slope, once the window is full and spans `min_var` of height.
    fn slope(&self, min_var: f64) -> Option<f64> {
        let k = -self.cov_zf / self.var_z;
        (self.n as f64 * self.alpha >= 1.0 && self.var_z >= min_var && k > 0.0).then_some(k)
    }
}

/// k_e of one foot, estimated from its force against its height while it loads.
///
/// Exponentially weighted least squares of F on z (z up) over two windows,
/// k_e = -cov(z, F) / var(z), taken from the shorter window whose height spread reaches
/// `min_travel_m`: on soft ground the short one follows the tangent of a curved law, on hard
/// ground (a few mm in all) only the long one spans more than the sensors' noise. Between such
/// cycles the last estimate holds. The caller feeds only the cycles of a foot loaded past
/// `min_force_n`.
#[derive(Debug, Clone, Copy)]
pub struct ContactStiffness {
    fits: [Fit; 2],
    /// Both inputs low-passed alike first (the slope keeps, the noise drops).
    smooth: f64,
    zf: Option<(f64, f64)>,
    min_var: f64,
    min_force: f64,
    k_e: Option<f64>,
}

impl ContactStiffness {
    pub fn new(window_s: [f64; 2], min_travel_m: f64, min_force_n: f64, dt: f64) -> Self {
        ContactStiffness {
            fits: window_s.map(|w| Fit::new(w, dt)),
            smooth: (dt / PREFILTER_S).min(1.0),
            zf: None,
            min_var: min_travel_m * min_travel_m,
            min_force: min_force_n,
            k_e: None,
        }
    }

    /// The foot touched down: a new ground.
    pub fn reset(&mut self) {
        for f in &mut self.fits {
            *f = Fit {
                n: 0,
                var_z: 0.0,
                cov_zf: 0.0,
                ..*f
            };
        }
        self.k_e = None;
        self.zf = None;
    }

    /// One cycle of a loading foot: its height `z` (m) and force `f` (N); returns the
    /// estimate, N/m, once there is one.
    pub fn update(&mut self, z: f64, f: f64) -> Option<f64> {
        if !(z.is_finite() && f.is_finite()) {
            return self.k_e;
        }
        let a = self.smooth;
        let (z, f) = match self.zf {
            Some((zs, fs)) => (zs + a * (z - zs), fs + a * (f - fs)),
            None => (z, f),
        };
        self.zf = Some((z, f));
        for fit in &mut self.fits {
            fit.update(z, f);
        }
        if let Some(k) = self.fits.iter().find_map(|fit| fit.slope(self.min_var)) {
            self.k_e = Some(k);
        }
        self.k_e
    }

    pub fn k_e(&self) -> Option<f64> {
        self.k_e
    }

    /// The foot force from which the fit runs, N.
    pub fn min_force(&self) -> f64 {
        self.min_force
    }
}

/// The base damping b_0 of one leg from its contact stiffness.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    cfg: ScheduleConfig,
    m_d: f64,
    k_d: f64,
    /// Adaptation rate g = zeta / dt (0 under IC).
    g: f64,
    b_d0: f64,
    dt: f64,
    /// The stiffness the damping is set for: up at once, down with `fall_s`.
    k_e: f64,
    bound: f64,
}

impl Schedule {
    pub fn new(cfg: ScheduleConfig, m_d: f64, k_d: f64, g: f64, b_d0: f64, dt: f64) -> Self {
        let mut s = Schedule {
            cfg,
            m_d,
            k_d,
            g,
            b_d0,
            dt,
            k_e: cfg.touchdown_k_e,
            bound: 0.0,
        };
        s.bound = s.bound_for(s.k_e);
        s
    }

    fn bound_for(&self, k_e: f64) -> f64 {
        // the loader refuses an adaptation no damping stabilises (tau g >= 1)
        damping_bound(self.m_d, self.k_d, k_e, self.cfg.servo_lag_s, self.g).unwrap_or(B_SEARCH_MAX)
    }

    /// Touch-down: the ground is unknown, so the damping is the stiffest ground's.
    pub fn touch_down(&mut self) {
        self.k_e = self.k_e.max(self.cfg.touchdown_k_e);
        self.bound = self.bound_for(self.k_e);
    }

    /// One cycle with the foot's estimate (if any); returns (b_0, bound), N s/m.
    pub fn step(&mut self, estimate: Option<f64>) -> (f64, f64) {
        if let Some(k) = estimate {
            let was = self.k_e;
            if k >= self.k_e {
                self.k_e = k;
            } else {
                self.k_e += (k - self.k_e) * (self.dt / self.cfg.fall_s).min(1.0);
            }
            // the bisection only when k_e moved (held through most of the support)
            if self.k_e != was {
                self.bound = self.bound_for(self.k_e);
            }
        }
        (self.base(), self.bound)
    }

    /// b_0 = max(b_d0, margin x bound), N s/m.
    pub fn base(&self) -> f64 {
        self.b_d0.max(self.cfg.margin * self.bound)
    }

    /// The stiffness the damping is set for, N/m.
    pub fn k_e(&self) -> f64 {
        self.k_e
    }

    pub fn bound(&self) -> f64 {
        self.bound
    }

    /// The stiffest ground's k_e, assumed at touch-down, N/m.
    pub fn touchdown_k_e(&self) -> f64 {
        self.cfg.touchdown_k_e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form for IC (the cubic): (m + b tau)(b + k tau) > m tau (k + k_e);
    /// with k = 0 the figures (m 100, tau 0.18): about 1.2e3 on 2e4 N/m, 2.9e3 on 1e5,
    /// 4.7e3 on 2.5e5, 1.4e4 on 2e6.
    #[test]
    fn the_bound_solves_the_routh_condition() {
        let (m, tau) = (100.0, 0.18);
        for k in [0.0, 1e4] {
            for k_e in [2e4, 1e5, 2.5e5, 2e6] {
                let b = damping_bound(m, k, k_e, tau, 0.0).unwrap();
                let lhs = |b: f64| (m + b * tau) * (b + k * tau) - m * tau * (k + k_e);
                assert!(lhs(b * 1.002) > 0.0 && lhs(b * 0.998) < 0.0, "{k_e}: {b}");
            }
        }
        for (k_e, want) in [(2e4, 1.2e3), (1e5, 2.9e3), (2.5e5, 4.7e3), (2e6, 1.4e4)] {
            let b = damping_bound(m, 0.0, k_e, tau, 0.0).unwrap();
            assert!((b / want - 1.0).abs() < 0.05, "{k_e}: {b} vs {want}");
        }
    }

    /// Adaptation costs damping, and past tau g = 1 no damping stabilises the loop (for large
    /// b the quartic's second condition tends to 1 > tau g).
    #[test]
    fn an_adaptation_too_fast_for_the_servo_has_no_bound() {
        let (m, tau, k_e) = (100.0, 0.18, 2e6);
        let b0 = damping_bound(m, 0.0, k_e, tau, 0.0).unwrap();
        let b2 = damping_bound(m, 0.0, k_e, tau, 2.0).unwrap();
        let b4 = damping_bound(m, 0.0, k_e, tau, 4.0).unwrap();
        assert!(b0 < b2 && b2 < b4, "{b0} {b2} {b4}");
        assert!(damping_bound(m, 0.0, k_e, tau, 0.99 / tau).is_some());
        assert_eq!(damping_bound(m, 0.0, k_e, tau, 1.01 / tau), None);
        // eq. 37 (no lag) calls zeta = 0.01 safe at b = 2000; with the lag it is not
        let zeta: f64 = 0.01;
        assert!(zeta < 1e-3 * 2000.0 / (m + 1e-3 * 2000.0));
        assert_eq!(damping_bound(m, 0.0, k_e, tau, zeta / 1e-3), None);
    }

    /// A ramp of force against height gives its slope; noise alone gives nothing; a
    /// non-finite reading is skipped.
    #[test]
    fn the_estimate_is_the_force_height_slope() {
        let dt = 1e-3;
        let mut e = ContactStiffness::new([0.03, 0.15], 3e-4, 1000.0, dt);
        let k = 2.0e6;
        let mut out = None;
        for i in 0..400 {
            let z = -1e-5 * i as f64; // 10 mm/s down
            let f = k * -z;
            out = e.update(z, f);
            if i == 200 {
                e.update(f64::NAN, 1.0);
            }
        }
        let got = out.unwrap();
        assert!((got - k).abs() < 1e-6 * k, "{got}");
        let mut still = ContactStiffness::new([0.03, 0.15], 3e-4, 1000.0, dt);
        let mut rng = 1u64;
        for _ in 0..400 {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1);
            let n = (rng >> 33) as f64 / (1u64 << 31) as f64 - 0.5;
            assert_eq!(still.update(1e-4 * n, 5000.0 + 20.0 * n), None);
        }
    }

    /// Up at once, down slowly; touch-down goes back to the stiffest ground.
    #[test]
    fn the_schedule_rises_at_once_and_falls_slowly() {
        let cfg = ScheduleConfig::default();
        let mut s = Schedule::new(cfg, 100.0, 0.0, 2.0, 2000.0, 1e-3);
        let (stiff, _) = s.step(None);
        for _ in 0..1000 {
            s.step(Some(2e4));
        }
        let (soft, bound) = s.step(Some(2e4));
        assert!(soft < 0.3 * stiff, "{soft} {stiff}");
        assert_eq!(soft, 2000f64.max(cfg.margin * bound));
        let mut one = s;
        one.step(Some(1e5));
        assert!((one.k_e() - 1e5).abs() < 1e-9);
        let mut down = one;
        down.step(Some(2e4));
        assert!(down.k_e() > 0.9e5);
        s.touch_down();
        assert_eq!(s.k_e(), cfg.touchdown_k_e);
    }
}
