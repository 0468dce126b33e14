//! The ground before the feet sank into it.
//!
//! In soil a foot sinks along the loading curve, s = c F_max^e (Bekker's p = k z^n gives
//! e = 1/n: 2 in clay, n = 1/2, 0.9 in dry sand, n = 1.1; F_max the most the foot has carried
//! since touch-down, unloading is stiff). Feet carrying different loads sink by different
//! depths, so the support plane (eq. 4-5) tilts with the load pattern. [`Ground`] fits the
//! slope (a1, a2) and c together by recursive least squares over the last `memory` seconds of
//! support feet, one fit per exponent of [`EXPONENTS`], and takes the exponent whose fit leaves
//! the least residual; each cycle's feet are centred on their mean so that the torso's own
//! motion (a0) drops out; the ground is the support feet raised by their sinkage. A foot that lands in an earlier footprint (a rut) starts that deep: how
//! far below the ground it touched down is its sinkage until its load digs deeper. One foot
//! of at least four that stands far deeper than its load explains (a soft patch) is taken at
//! its depth and does not tilt the ground. c is taken only where it is significant: where the
//! sinkage explains at least [`SIGNIFICANT`] of what the slope alone leaves unexplained in the
//! feet's heights (soil 0.90-0.99, hard ground and foam under 0.2 in 20 s walks); elsewhere c
//! is 0 and the slope is the support plane's.

use hexmesh_robot::geometry::plane::{self, Plane};
use ipc_types::LEGS;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Loads enter the fit in units of 10 kN (conditioning).
const FORCE_UNIT_N: f64 = 1.0e4;
/// Exponents e of s = c F_max^e fitted side by side: 1/n for Bekker's n from 1.25 down to 1/2
/// (Wong's terrain values: dry sand 1.1, loams 0.7-1.0, clays 0.5).
pub const EXPONENTS: [f64; 5] = [0.8, 1.0, 1.25, 1.6, 2.0];
const BANK: usize = EXPONENTS.len();
/// The exponent is chosen by each fit's residual remembered this many times longer than the
/// fit's own memory: a soil's exponent changes slowly, one second of loads barely tells the
/// exponents apart.
const EXPONENT_MEMORY: f64 = 10.0;
/// Keeps c at zero while the loads are all alike (nothing tells it apart).
const RIDGE: f64 = 1e-9;
/// The sinkage is taken only where it explains at least this share of what the slope alone
/// leaves unexplained in the feet's heights (a significance test; on stiff ground c is 0).
pub const SIGNIFICANT: f64 = 0.5;
/// A foot that touches down deeper than this below the last ground is in a rut (an earlier
/// footprint), and one that sinks this much deeper than it touched down is not (it is fresh
/// ground giving under its load), m: over the estimate's noise on hard ground (p99 2 mm,
/// docs/results), under the 10-60 mm this robot's feet sink into soil. Without both, a c of 0
/// made every landing a rut and kept c at 0.
const RUT_M: f64 = 0.005;
/// A foot this much deeper below the ground than its load explains stands in something
/// softer (a patch of foam, a hole): its depth is its sinkage, and it does not tilt the fit, m.
const SOFT_M: f64 = 0.03;

#[derive(Debug, Clone)]
pub struct Ground {
    /// Forgetting factor per cycle, exp(-dt / memory); 0 = no sinkage fit.
    lambda: f64,
    /// Normal equations per exponent of [`EXPONENTS`].
    ata: [Matrix3<f64>; BANK],
    atz: [Vector3<f64>; BANK],
    /// Sum of the centred heights squared (the residual sums come from it).
    ztz: f64,
    /// Forgetting factor of the exponent's choice, and each exponent's remembered residual.
    lambda_e: f64,
    score: [f64; BANK],
    f_max: [f64; LEGS],
    /// Depth below the ground at touch-down, m (a rut), and the last fit.
    landed: [f64; LEGS],
    /// Sunk `RUT_M` deeper than it touched down since it did: fresh ground, not a rut.
    sinking: [bool; LEGS],
    contact: [bool; LEGS],
    last: Option<GroundFit>,
}

/// The ground plane and what the feet sank, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFit {
    pub plane: Plane,
    pub sinkage: [f64; LEGS],
    /// c of s = c F_max^e, m/N^e, and e.
    pub coeff: f64,
    pub exponent: f64,
    /// Share of the slope-only fit's residual sum of squares that the sinkage term removes.
    pub explained: f64,
}

impl Ground {
    /// `memory_s` of support feet at one sample every `dt_s`; 0: the support plane as it is.
    pub fn new(memory_s: f64, dt_s: f64) -> Self {
        Ground {
            lambda: if memory_s > 0.0 {
                (-dt_s / memory_s).exp()
            } else {
                0.0
            },
            ata: [Matrix3::zeros(); BANK],
            atz: [Vector3::zeros(); BANK],
            ztz: 0.0,
            lambda_e: if memory_s > 0.0 {
                (-dt_s / (EXPONENT_MEMORY * memory_s)).exp()
            } else {
                0.0
            },
            score: [0.0; BANK],
            f_max: [0.0; LEGS],
            landed: [0.0; LEGS],
            sinking: [false; LEGS],
            contact: [false; LEGS],
            last: None,
        }
    }

    /// One cycle: the feet in frame B, their vertical loads, N, and which are in contact.
    /// `support` is this cycle's eq. 4-5 plane over the same feet, `None` when degenerate
    /// (then the fit keeps its memory and only the loads are tracked).
    pub fn update(
        &mut self,
        feet: &[Vector3<f64>; LEGS],
        force: &[f64; LEGS],
        contact: &[bool; LEGS],
        support: Option<&Plane>,
    ) -> Option<GroundFit> {
        // per foot: the regressor -F_max^e (10 kN units), or a known depth in a rut
        let (c_last, e_last) = self.last.map_or((0.0, 2.0), |f| {
            (f.coeff * FORCE_UNIT_N.powf(f.exponent), f.exponent)
        });
        let mut g = [0.0; LEGS];
        let mut rut = [None; LEGS];
        for l in 0..LEGS {
            self.f_max[l] = if contact[l] && force[l].is_finite() {
                self.f_max[l].max(force[l])
            } else {
                0.0
            };
            let below = self
                .last
                .map(|f| plane::z_at(&f.plane.a, feet[l].x, feet[l].y) - feet[l].z);
            if contact[l] && !self.contact[l] {
                self.landed[l] = below.map_or(0.0, |d| d.max(0.0));
                self.sinking[l] = false;
            }
            if below.is_some_and(|d| d > self.landed[l] + RUT_M) {
                self.sinking[l] = true;
            }
            g[l] = (self.f_max[l] / FORCE_UNIT_N).powf(e_last);
            if self.landed[l] > RUT_M && !self.sinking[l] && self.landed[l] > c_last * g[l] {
                rut[l] = Some(self.landed[l]);
            }
        }
        // the one foot deepest below the last ground beyond what explains it
        let n = contact.iter().filter(|&&c| c).count();
        if let (Some(last), true) = (self.last, n >= 4) {
            let a = last.plane.a;
            let unexplained = |l: usize| {
                let below = plane::z_at(&a, feet[l].x, feet[l].y) - feet[l].z;
                (below - rut[l].unwrap_or(c_last * g[l]), below)
            };
            let deepest = (0..LEGS)
                .filter(|&l| contact[l])
                .map(|l| (l, unexplained(l)))
                .max_by(|x, y| x.1 .0.total_cmp(&y.1 .0));
            if let Some((l, (_, below))) = deepest.filter(|d| d.1 .0 > SOFT_M) {
                rut[l] = Some(below);
            }
        }
        self.contact = *contact;
        let g: [[f64; LEGS]; BANK] = core::array::from_fn(|k| {
            core::array::from_fn(|l| (self.f_max[l] / FORCE_UNIT_N).powf(EXPONENTS[k]))
        });
        let fit = self.fit(feet, contact, &g, &rut, support?);
        if fit.is_some() {
            self.last = fit;
        }
        fit
    }

    fn fit(
        &mut self,
        feet: &[Vector3<f64>; LEGS],
        contact: &[bool; LEGS],
        g: &[[f64; LEGS]; BANK],
        rut: &[Option<f64>; LEGS],
        support: &Plane,
    ) -> Option<GroundFit> {
        if self.lambda == 0.0 {
            return Some(GroundFit {
                plane: *support,
                sinkage: [0.0; LEGS],
                coeff: 0.0,
                exponent: 2.0,
                explained: 0.0,
            });
        }
        let legs = || (0..LEGS).filter(|&l| contact[l]);
        let n = legs().count() as f64;
        // feet raised by a known rut depth; regressor -F_max^e for the others
        let point = |l: usize| feet[l] + Vector3::z() * rut[l].unwrap_or(0.0);
        let mean = legs().fold(Vector3::zeros(), |s, l| s + point(l)) / n;
        self.ztz *= self.lambda;
        for l in legs() {
            let d = point(l) - mean;
            self.ztz += d.z * d.z;
        }
        for (k, g) in g.iter().enumerate() {
            let q = |l: usize| if rut[l].is_some() { 0.0 } else { -g[l] };
            let q_mean = legs().map(q).sum::<f64>() / n;
            self.ata[k] *= self.lambda;
            self.atz[k] *= self.lambda;
            for l in legs() {
                let d = point(l) - mean;
                let row = Vector3::new(d.x, d.y, q(l) - q_mean);
                self.ata[k] += row * row.transpose();
                self.atz[k] += row * d.z;
            }
        }
        // residual sums of the memory; the slope alone is the same for every exponent
        let rss = |k: usize, b: &Vector3<f64>| {
            (self.ztz - 2.0 * b.dot(&self.atz[k]) + b.dot(&(self.ata[k] * b))).max(0.0)
        };
        let a = &self.ata[0];
        let slope = Matrix2::new(a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)])
            .cholesky()?
            .solve(&Vector2::new(self.atz[0][0], self.atz[0][1]));
        let slope = Vector3::new(slope[0], slope[1], 0.0);
        let rss0 = rss(0, &slope);
        // each exponent's fit and residual, the unphysical (the ground rebounds) scored as the
        // slope alone; the exponent of least remembered residual
        let fits: [(Option<Vector3<f64>>, f64); BANK] = core::array::from_fn(|k| {
            let mut m = self.ata[k];
            m[(2, 2)] += RIDGE * (1.0 + m.trace());
            match m.cholesky().map(|ch| ch.solve(&self.atz[k])) {
                Some(b) if b[2] >= 0.0 => (Some(b), rss(k, &b)),
                _ => (None, rss0),
            }
        });
        for (score, fit) in self.score.iter_mut().zip(&fits) {
            *score = self.lambda_e * *score + (1.0 - self.lambda_e) * fit.1;
        }
        let k = (0..BANK)
            .min_by(|&x, &y| self.score[x].total_cmp(&self.score[y]))
            .unwrap_or(BANK - 1);
        let best = fits[k].0.map(|b| (k, b, fits[k].1));
        let explained = match best {
            Some((_, _, r)) if rss0 > 0.0 => 1.0 - r / rss0,
            _ => 0.0,
        };
        // not significant: the slope alone
        let (k, b) = match best {
            Some((k, b, _)) if explained >= SIGNIFICANT => (k, b),
            _ => (BANK - 1, slope),
        };
        let (a1, a2, c) = (b[0], b[1], b[2]);
        let mut sinkage = [0.0; LEGS];
        for l in legs() {
            sinkage[l] = rut[l].unwrap_or(c * g[k][l]);
        }
        // a0 from this cycle's feet, raised by their sinkage
        let a0 = legs()
            .map(|l| feet[l].z + sinkage[l] - a1 * feet[l].x - a2 * feet[l].y)
            .sum::<f64>()
            / n;
        let rss: f64 = legs()
            .map(|l| (a0 + a1 * feet[l].x + a2 * feet[l].y - feet[l].z - sinkage[l]).powi(2))
            .sum();
        Some(GroundFit {
            plane: Plane {
                a: [a0, a1, a2],
                residual: (rss / n).sqrt(),
            },
            sinkage,
            coeff: c / FORCE_UNIT_N.powf(EXPONENTS[k]),
            exponent: EXPONENTS[k],
            explained,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::geometry::plane;

    const STANCE: [(f64, f64); LEGS] = [
        (1.8, 1.4),
        (0.0, 1.8),
        (-1.8, 1.4),
        (1.8, -1.4),
        (0.0, -1.8),
        (-1.8, -1.4),
    ];

    /// `cycles` ms of six feet on a slope of `slope` rising along +x under loads that change from
    /// cycle to cycle (heavier at the rear, a slow wave across the legs: the gait shifting
    /// weight), each sunk by `sink` of the most it has carried, the torso bobbing. The last
    /// fit, and the support plane's largest slope error.
    fn walk(slope: f64, cycles: usize, sink: impl Fn(f64) -> f64) -> (GroundFit, f64) {
        let mut ground = Ground::new(1.0, 1e-3);
        let (mut peak, mut worst_support) = ([0.0f64; LEGS], 0.0f64);
        let mut last = None;
        for k in 0..cycles {
            let t = k as f64 * 1e-3;
            let force: [f64; LEGS] = core::array::from_fn(|l| {
                6000.0 - 1500.0 * STANCE[l].0 + 2000.0 * (t * 2.0 + l as f64).sin()
            });
            let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
                peak[l] = peak[l].max(force[l]);
                let (x, y) = STANCE[l];
                let z = -0.4 + 0.02 * (t * 5.0).sin() + slope * x - sink(peak[l]);
                Vector3::new(x, y, z)
            });
            let support = plane::fit(&feet).unwrap();
            worst_support = worst_support.max((support.a[1] - slope).abs());
            last = ground.update(&feet, &force, &[true; LEGS], Some(&support));
        }
        (last.unwrap(), worst_support)
    }

    /// Feet on a 10 deg slope rising along +x, sunk by c F^2 under loads that change from
    /// cycle to cycle (the gait shifting weight), with the torso bobbing: the support plane is
    /// off the slope, the ground fit finds it and c.
    #[test]
    fn sunk_feet_give_the_slope_and_the_soil() {
        let (c, slope) = (3.3e-10, 10f64.to_radians().tan());
        let (fit, worst_support) = walk(slope, 3000, |f| c * f * f);
        assert!(
            worst_support > 0.005,
            "the loads must tilt the support plane"
        );
        assert!((fit.plane.a[1] - slope).abs() < 1e-6, "{:?}", fit.plane);
        assert!(fit.plane.a[2].abs() < 1e-6);
        assert!((fit.coeff / c - 1.0).abs() < 1e-3, "{}", fit.coeff);
        assert!(fit.explained > 0.99, "{}", fit.explained);
        assert!(fit.plane.residual < 1e-6);
    }

    /// Fresh soil, the feet repositioned one by one after the stand-up (as the gait's start
    /// does), each touching down 2 mm below the depth its sunk foot stood at (a gently uneven
    /// field), then the
    /// walk's changing loads: no landing is a rut, and the fit finds c. (With the c of 0 the
    /// uniform stand-up leaves, every landing below the ground read as a rut: six ruts, no
    /// regressor, c kept at 0.)
    #[test]
    fn fresh_soil_landings_are_not_ruts() {
        let c = 3.3e-10;
        let mut ground = Ground::new(1.0, 1e-3);
        let (mut peak, mut base) = ([0.0f64; LEGS], [0.0f64; LEGS]);
        let mut contact = [true; LEGS];
        let mut last = None;
        for k in 0..5000 {
            let t = k as f64 * 1e-3;
            // 1 s standing; from 1 s to 2.2 s each foot in turn is lifted for 0.1 s of 0.2 s
            let lifted = |l: usize| {
                (1.0..2.2).contains(&t) && {
                    let i = ((t - 1.0) / 0.2) as usize;
                    i == l && (t - 1.0) - 0.2 * (i as f64) < 0.1
                }
            };
            let n = (0..LEGS).filter(|&l| !lifted(l)).count() as f64;
            let force: [f64; LEGS] = core::array::from_fn(|l| match () {
                _ if lifted(l) => 0.0,
                _ if t < 2.2 => 34_800.0 / n,
                // the walk: heavier at the rear, a slow wave across the legs
                _ => 6000.0 - 1500.0 * STANCE[l].0 + 2000.0 * (t * 2.0 + l as f64).sin(),
            });
            let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
                if lifted(l) {
                    if contact[l] {
                        base[l] -= c * peak[l].powi(2) + 0.002;
                    }
                    contact[l] = false;
                    peak[l] = 0.0;
                    return Vector3::new(STANCE[l].0, STANCE[l].1, -0.3);
                }
                contact[l] = true;
                peak[l] = peak[l].max(force[l]);
                Vector3::new(
                    STANCE[l].0,
                    STANCE[l].1,
                    -0.4 + base[l] - c * peak[l].powi(2),
                )
            });
            let pts: Vec<_> = (0..LEGS).filter(|&l| contact[l]).map(|l| feet[l]).collect();
            let support = plane::fit(&pts);
            last = ground
                .update(&feet, &force, &contact, support.as_ref())
                .or(last);
        }
        // the ground under each relanded foot lies lower than the loads alone put it, which no
        // c explains exactly: c within 20 %, and significant
        let fit: GroundFit = last.unwrap();
        assert!((fit.coeff / c - 1.0).abs() < 0.2, "{fit:?}");
        assert!(fit.explained > SIGNIFICANT, "{fit:?}");
    }

    /// The same walk on a sand-like soil (Bekker n = 1, so s = c F_max): the fit takes the
    /// exponent 1 over the clay's 2, and its c.
    #[test]
    fn sand_takes_its_own_exponent() {
        let (c, slope) = (5e-6, 10f64.to_radians().tan()); // 30 mm at 6 kN
        let (fit, _) = walk(slope, 5000, |f| c * f);
        assert_eq!(fit.exponent, 1.0, "{fit:?}");
        assert!((fit.coeff / c - 1.0).abs() < 1e-3, "{fit:?}");
        assert!((fit.plane.a[1] - slope).abs() < 1e-6, "{fit:?}");
    }

    /// Hard ground under the same changing loads: the feet sink F / k_e (1e7 N/m, a linear
    /// spring, 0.6 mm at 6 kN) and their heights carry 1 mm of measurement noise. Whatever the
    /// noise's draw, the sinkage is not significant: c is 0 and so is every foot's sinkage.
    #[test]
    fn stiff_ground_with_noisy_feet_shows_no_sinkage() {
        let slope = 14f64.to_radians().tan();
        for seed in 1..=10u64 {
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            let mut noise = || hexsim::gauss(&mut rng, 1e-3);
            let mut ground = Ground::new(1.0, 1e-3);
            let mut last = None;
            let mut explained = 0.0f64;
            for k in 0..3000 {
                let t = k as f64 * 1e-3;
                let force: [f64; LEGS] = core::array::from_fn(|l| {
                    6000.0 - 1500.0 * STANCE[l].0 + 2000.0 * (t * 2.0 + l as f64).sin()
                });
                let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
                    let (x, y) = STANCE[l];
                    Vector3::new(x, y, -0.4 + slope * x - force[l] / 1e7 + noise())
                });
                let support = plane::fit(&feet).unwrap();
                last = ground.update(&feet, &force, &[true; LEGS], Some(&support));
                if k >= 1000 {
                    // once the memory (1 s) is full
                    explained = explained.max(last.unwrap().explained);
                    assert_eq!(last.unwrap().coeff, 0.0, "seed {seed}, cycle {k}");
                }
            }
            let fit = last.unwrap();
            assert_eq!(fit.coeff, 0.0, "seed {seed}: explained {}", fit.explained);
            assert_eq!(fit.sinkage, [0.0; LEGS], "seed {seed}");
            assert!((fit.plane.a[1] - slope).abs() < 1e-3, "{:?}", fit.plane);
            println!("seed {seed}: at most {explained:.3} explained by the sinkage after 1 s");
        }
    }

    /// A foot that lands in a rut 40 mm deep, under less load than dug it, is that deep: the
    /// fit takes the landing depth for its sinkage and keeps the slope.
    #[test]
    fn a_foot_in_a_rut_keeps_the_slope() {
        let (c, slope) = (3.3e-10, 10f64.to_radians().tan());
        let mut ground = Ground::new(1.0, 1e-3);
        let mut contact = [true; LEGS];
        let mut peak = [0.0f64; LEGS];
        let mut last = None;
        for k in 0..4000 {
            let t = k as f64 * 1e-3;
            let mut force: [f64; LEGS] = core::array::from_fn(|l| {
                6000.0 - 1500.0 * STANCE[l].0 + 2000.0 * (t * 2.0 + l as f64).sin()
            });
            // LR lifts at 2 s and lands at 2.5 s in a rut, carrying 4 kN (9 mm in virgin soil)
            contact[2] = !(2000..2500).contains(&k);
            if !contact[2] {
                (force[2], peak[2]) = (0.0, 0.0);
            } else if k >= 2500 {
                force[2] = 4000.0;
            }
            let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
                peak[l] = peak[l].max(force[l]);
                let (x, y) = STANCE[l];
                let sunk = if l == 2 && k >= 2500 {
                    0.04
                } else {
                    c * peak[l].powi(2)
                };
                Vector3::new(x, y, -0.4 + slope * x - sunk)
            });
            let pts: Vec<_> = (0..LEGS).filter(|&l| contact[l]).map(|l| feet[l]).collect();
            let support = plane::fit(&pts).unwrap();
            last = ground.update(&feet, &force, &contact, Some(&support));
        }
        let fit = last.unwrap();
        assert!((fit.sinkage[2] - 0.04).abs() < 1e-4, "{:?}", fit.sinkage);
        assert!((fit.plane.a[1] - slope).abs() < 1e-5, "{:?}", fit.plane);
        assert!((fit.coeff / c - 1.0).abs() < 1e-2, "{}", fit.coeff);
    }

    /// One foot sinking 0.2 m into a soft patch under an ordinary load: the ground stays the
    /// plane of the others and that foot's sinkage is its depth.
    #[test]
    fn a_foot_in_a_soft_patch_does_not_tilt_the_ground() {
        let slope = 5f64.to_radians().tan();
        let mut ground = Ground::new(1.0, 1e-3);
        let force = [6000.0; LEGS];
        let mut last = None;
        for k in 0..3000 {
            let soft = 0.2 * (k as f64 / 1000.0).min(1.0);
            let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
                let (x, y) = STANCE[l];
                Vector3::new(x, y, -0.4 + slope * x - if l == 1 { soft } else { 0.0 })
            });
            let support = plane::fit(&feet).unwrap();
            last = ground.update(&feet, &force, &[true; LEGS], Some(&support));
        }
        let fit = last.unwrap();
        assert!((fit.plane.a[1] - slope).abs() < 1e-3, "{:?}", fit.plane);
        assert!(fit.plane.a[2].abs() < 1e-3, "{:?}", fit.plane);
        assert!((fit.sinkage[1] - 0.2).abs() < 0.01, "{:?}", fit.sinkage);
    }

    /// Equal loads tell nothing about the soil: c stays zero and the slope is the plane's.
    #[test]
    fn equal_loads_leave_the_support_plane() {
        let mut ground = Ground::new(1.0, 1e-3);
        let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| {
            let (x, y) = STANCE[l];
            Vector3::new(x, y, -0.4 + 0.1 * x - 0.05 * y)
        });
        let support = plane::fit(&feet).unwrap();
        let fit = ground
            .update(&feet, &[6000.0; LEGS], &[true; LEGS], Some(&support))
            .unwrap();
        assert_eq!(fit.coeff, 0.0);
        for k in 0..3 {
            assert!(
                (fit.plane.a[k] - support.a[k]).abs() < 1e-9,
                "{:?}",
                fit.plane
            );
        }
        // no memory: the support plane itself
        let mut off = Ground::new(0.0, 1e-3);
        let fit = off
            .update(&feet, &[6000.0; LEGS], &[true; LEGS], Some(&support))
            .unwrap();
        assert_eq!(fit.plane, support);
        // a degenerate support set gives nothing, and NaN loads count as no load
        assert!(ground
            .update(&feet, &[f64::NAN; LEGS], &[true; LEGS], None)
            .is_none());
        assert_eq!(ground.f_max, [0.0; LEGS]);
    }
}
