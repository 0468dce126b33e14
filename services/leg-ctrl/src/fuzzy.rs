//! Fuzzy adjustment of the target damping (paper eq. 38-39, Fig. 9).
//!
//! Inputs: the force error E_f = F_r - F and its rate Ec_f, each normalised to [-1, 1] from its
//! range (eq. 39). Seven Gaussian levels NB, NM, NS, ZE, PS, PM, PB centred at -1, -2/3, ..., 1
//! (sigma 1/6, neighbours cross at 0.61). A 7x7 rule base, parallel (max-min, Mamdani)
//! inference and centre-of-gravity defuzzification give the normalised increment Delta b~,
//! scaled back by eq. 39.
//!
//! The rule base (row E_f, column Ec_f, both NB..PB as -3..3; entry = output level, -3 NB ..
//! +3 PB) acts on the error predicted a moment ahead, E + Ec:
//! out = -clamp(round(3 (E + Ec) / 4), -3, 3), rounded away from zero at halves.
//! - a deficit ahead (the foot carries too little: touch-down, soft or sinking ground): less
//!   damping, a faster push (the paper: large error and rate, small damping);
//! - an overshoot ahead (too much force, or a deficit closing faster than it is large): more
//!   damping, to stop it and suppress oscillation (the paper: damping large near the target);
//! - zero error and rate: no change. The table is odd: out(-E, -Ec) = -out(E, Ec), so the
//!   damping moves symmetrically about b_d0.
//!
//! ```text
//!            Ec: NB  NM  NS  ZE  PS  PM  PB
//!   E = NB       PB  PB  PB  PM  PM  PS  ZE
//!       NM       PB  PB  PM  PM  PS  ZE  NS
//!       NS       PB  PM  PM  PS  ZE  NS  NM
//!       ZE       PM  PM  PS  ZE  NS  NM  NM
//!       PS       PM  PS  ZE  NS  NM  NM  NB
//!       PM       PS  ZE  NS  NM  NM  NB  NB
//!       PB       ZE  NS  NM  NM  NB  NB  NB
//! ```

/// Output level of rule (e, ec), levels -3..3.
pub const fn rule(e: i32, ec: i32) -> i32 {
    let s = 3 * (e + ec);
    // round(s / 4) away from zero at halves, clamp, negate
    let r = if s >= 0 { (s + 2) / 4 } else { -((-s + 2) / 4) };
    let r = if r > 3 {
        3
    } else if r < -3 {
        -3
    } else {
        r
    };
    -r
}

const LEVELS: usize = 7;
const SIGMA: f64 = 1.0 / 6.0;
/// Points of the output universe [-1, 1] for the centroid (odd count: symmetric about zero).
const GRID: usize = 81;

fn centre(level: usize) -> f64 {
    (level as f64 - 3.0) / 3.0
}

fn gauss(x: f64, c: f64) -> f64 {
    let d = (x - c) / SIGMA;
    (-0.5 * d * d).exp()
}

/// The fuzzy controller with its output membership values tabulated once.
#[derive(Debug, Clone)]
pub struct Fuzzy {
    out_mf: [[f64; GRID]; LEVELS],
    grid: [f64; GRID],
}

impl Default for Fuzzy {
    fn default() -> Self {
        let grid = core::array::from_fn(|k| -1.0 + 2.0 * k as f64 / (GRID - 1) as f64);
        let out_mf = core::array::from_fn(|l| core::array::from_fn(|k| gauss(grid[k], centre(l))));
        Fuzzy { out_mf, grid }
    }
}

/// Maps x from [min, max] onto [-1, 1] (eq. 39), clamped.
pub fn normalise(x: f64, range: [f64; 2]) -> f64 {
    (2.0 / (range[1] - range[0]) * (x - (range[1] + range[0]) / 2.0)).clamp(-1.0, 1.0)
}

/// Maps y from [-1, 1] back onto [min, max] (eq. 39).
pub fn denormalise(y: f64, range: [f64; 2]) -> f64 {
    y * (range[1] - range[0]) / 2.0 + (range[1] + range[0]) / 2.0
}

impl Fuzzy {
    /// The normalised damping increment for normalised inputs in [-1, 1].
    pub fn infer(&self, e: f64, ec: f64) -> f64 {
        let mu_e: [f64; LEVELS] = core::array::from_fn(|l| gauss(e, centre(l)));
        let mu_ec: [f64; LEVELS] = core::array::from_fn(|l| gauss(ec, centre(l)));
        // max-min: the firing strength of each output level is the max over its rules
        let mut fire = [0.0f64; LEVELS];
        for (i, me) in mu_e.iter().enumerate() {
            for (j, mc) in mu_ec.iter().enumerate() {
                let out = (rule(i as i32 - 3, j as i32 - 3) + 3) as usize;
                fire[out] = fire[out].max(me.min(*mc));
            }
        }
        // centre of gravity of the clipped, aggregated output sets
        let (mut num, mut den) = (0.0, 0.0);
        for k in 0..GRID {
            let mut mu = 0.0f64;
            for (l, f) in fire.iter().enumerate() {
                mu = mu.max(f.min(self.out_mf[l][k]));
            }
            num += mu * self.grid[k];
            den += mu;
        }
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_base_is_odd_and_signed_as_documented() {
        for e in -3..=3 {
            for ec in -3..=3 {
                assert_eq!(rule(-e, -ec), -rule(e, ec));
                assert!((-3..=3).contains(&rule(e, ec)));
            }
        }
        assert_eq!(rule(0, 0), 0);
        assert_eq!(rule(3, 3), -3); // big deficit, growing: least damping
        assert_eq!(rule(-3, -3), 3); // big overshoot, growing: most damping
        assert!(rule(1, -3) > 0); // deficit closing fast: damp the coming overshoot
                                  // the table in the module documentation
        let names = ["NB", "NM", "NS", "ZE", "PS", "PM", "PB"];
        let row = |e: i32| {
            (-3..=3)
                .map(|ec| names[(rule(e, ec) + 3) as usize])
                .collect::<Vec<_>>()
                .join("  ")
        };
        assert_eq!(row(-3), "PB  PB  PB  PM  PM  PS  ZE");
        assert_eq!(row(0), "PM  PM  PS  ZE  NS  NM  NM");
        assert_eq!(row(3), "ZE  NS  NM  NM  NB  NB  NB");
    }

    #[test]
    fn zero_at_zero_odd_and_bounded() {
        let f = Fuzzy::default();
        assert!(f.infer(0.0, 0.0).abs() < 1e-12);
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..2000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let e = (x % 2001) as f64 / 1000.0 - 1.0;
            let ec = ((x >> 20) % 2001) as f64 / 1000.0 - 1.0;
            let y = f.infer(e, ec);
            assert!((f.infer(-e, -ec) + y).abs() < 1e-9, "odd at {e} {ec}");
            let db = denormalise(y, [-5000.0, 5000.0]);
            assert!(db.abs() <= 5000.0);
        }
        // a large deficit lowers the damping, a large overshoot raises it
        assert!(f.infer(1.0, 0.0) < -0.3);
        assert!(f.infer(-1.0, 0.0) > 0.3);
    }

    #[test]
    fn normalisation_is_eq_39() {
        assert_eq!(normalise(2500.0, [-5000.0, 5000.0]), 0.5);
        assert_eq!(normalise(9000.0, [-5000.0, 5000.0]), 1.0);
        assert_eq!(normalise(0.0, [0.0, 1000.0]), -1.0);
        assert_eq!(denormalise(-0.5, [-5000.0, 5000.0]), -2500.0);
    }
}
