//! The leg structure's compliance: each link an elastic beam (Euler-Bernoulli bending, torsion,
//! axial), so a force at the foot deflects it by C F with the joints held (paper section 1:
//! "flexible deformation of the legs").

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::kinematics::Leg;

/// Material and section of the three links (hip, thigh, shin) and the foot, from `robot.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StructureModel {
    /// Young's modulus E of the links, Pa.
    #[schemars(range(max = 1e12), extend("exclusiveMinimum" = 0, "x-unit" = "Pa"))]
    pub youngs_modulus: f64,
    /// Shear modulus G, Pa.
    #[schemars(range(max = 1e12), extend("exclusiveMinimum" = 0, "x-unit" = "Pa"))]
    pub shear_modulus: f64,
    /// Cross-section area per link, m^2.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 1.0, "x-unit": "m^2"}))]
    pub area: [f64; 3],
    /// Second moment of area per link (round section: the same about both axes), m^4.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 0.01, "x-unit": "m^4"}))]
    pub second_moment: [f64; 3],
    /// Torsion constant per link (a round tube: twice the second moment), m^4.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "maximum": 0.01, "x-unit": "m^4"}))]
    pub torsion_constant: [f64; 3],
    /// Mass that moves with the foot against the structure's spring, kg.
    #[schemars(range(max = 1e3), extend("exclusiveMinimum" = 0, "x-unit" = "kg"))]
    pub foot_mass: f64,
    /// Damping ratio of the structure's first mode.
    #[schemars(range(min = 0, max = 1))]
    pub damping_ratio: f64,
}

/// Skew matrix: `skew(r) * f == r.cross(&f)` (the tests' reference integration).
#[cfg(test)]
fn skew(r: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

impl StructureModel {
    /// Compliance of one straight link from `a` to `b` to a force at `p`, m/N: the strain
    /// energy U = 1/2 int (|M_perp|^2 / EI + M_t^2 / GJ) ds + 1/2 N^2 L / EA with the moment
    /// M(s) = (p - x(s)) x F, so C = d^2 U / dF^2, integrated in closed form (M is linear in s).
    fn link_compliance(
        &self,
        k: usize,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
        p: &Vector3<f64>,
    ) -> Matrix3<f64> {
        let d = b - a;
        let len = d.norm();
        if len <= 0.0 {
            return Matrix3::zeros();
        }
        let e = d / len;
        let eet = e * e.transpose();
        let id = Matrix3::identity();
        // w = alpha (1 - e e') + beta e e'; M(s) = (B0 + s B1) F, B0 = [r]x, B1 = -[e]x,
        // r = p - a; the products of C = int B' w B ds in closed form (w [e]x = alpha [e]x)
        let (alpha, beta) = (
            1.0 / (self.youngs_modulus * self.second_moment[k]),
            1.0 / (self.shear_modulus * self.torsion_constant[k]),
        );
        let r = p - a;
        let u = e.cross(&r);
        let b0wb0 = (id * r.norm_squared() - r * r.transpose()) * alpha
            + u * u.transpose() * (beta - alpha);
        let b0wb1 = (e * r.transpose() + r * e.transpose() - id * (2.0 * r.dot(&e))) * alpha;
        let b1wb1 = (id - eet) * alpha;
        b0wb0 * len
            + b0wb1 * (len * len / 2.0)
            + b1wb1 * (len * len * len / 3.0)
            + eet * (len / (self.youngs_modulus * self.area[k]))
    }

    /// The leg's compliance at the foot with the joints held, torso frame, m/N: the links'
    /// compliances in series (their deflections add).
    pub fn foot_compliance(&self, leg: &Leg, q: &[f64; 3]) -> Matrix3<f64> {
        let j = leg.joint_points(q);
        (0..3).fold(Matrix3::zeros(), |c, k| {
            c + self.link_compliance(k, &j[k], &j[k + 1], &j[3])
        })
    }

    /// The structure's stiffness at the foot, N/m (the compliance's inverse).
    pub fn foot_stiffness(&self, leg: &Leg, q: &[f64; 3]) -> Matrix3<f64> {
        self.foot_compliance(leg, q)
            .try_inverse()
            .unwrap_or_else(Matrix3::zeros)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steel_tube() -> StructureModel {
        // 168.3 x 8.0 mm: A 40.3 cm^2, I 1297 cm^4, J = 2 I
        StructureModel {
            youngs_modulus: 207e9,
            shear_modulus: 79.3e9,
            area: [4.03e-3; 3],
            second_moment: [1.297e-5; 3],
            torsion_constant: [2.594e-5; 3],
            foot_mass: 20.0,
            damping_ratio: 0.005,
        }
    }

    /// A cantilever: tip deflection F L^3 / (3 E I) across, F L / (E A) along, and a sideways
    /// force at the end of an L-shaped arm twists the first leg (Roark, Table 8.1 case 1a).
    #[test]
    fn one_link_is_a_cantilever() {
        let s = steel_tube();
        let (l, ei, ea) = (1.3, 207e9 * 1.297e-5, 207e9 * 4.03e-3);
        let a = Vector3::zeros();
        let b = Vector3::new(l, 0.0, 0.0);
        let c = s.link_compliance(0, &a, &b, &b);
        let across = l.powi(3) / (3.0 * ei);
        assert!((c[(2, 2)] / across - 1.0).abs() < 1e-12, "{}", c[(2, 2)]);
        assert!((c[(1, 1)] / across - 1.0).abs() < 1e-12);
        assert!((c[(0, 0)] / (l / ea) - 1.0).abs() < 1e-12);
        assert!(c[(0, 2)].abs() < 1e-18 && c[(1, 2)].abs() < 1e-18);
        // force at p = b + 0.5 y, along z: bending L^3/3EI plus torsion 0.5^2 L / GJ
        let p = b + Vector3::new(0.0, 0.5, 0.0);
        let c = s.link_compliance(0, &a, &b, &p);
        let by_hand = across + 0.25 * l / (79.3e9 * 2.594e-5);
        assert!((c[(2, 2)] / by_hand - 1.0).abs() < 1e-12);
    }

    /// The closed form against the strain energy integrated numerically (Simpson, 2000
    /// panels) for a skew link and a load point off its axis.
    #[test]
    fn link_compliance_equals_the_integrated_strain_energy() {
        let s = steel_tube();
        let a = Vector3::new(0.1, -0.2, 0.3);
        let b = Vector3::new(0.9, 0.4, -0.5);
        let p = Vector3::new(1.7, 0.1, -1.2);
        let c = s.link_compliance(1, &a, &b, &p);
        let d = b - a;
        let len = d.norm();
        let e = d / len;
        let eet = e * e.transpose();
        let w = (Matrix3::identity() - eet) / (s.youngs_modulus * s.second_moment[1])
            + eet / (s.shear_modulus * s.torsion_constant[1]);
        let n = 2000;
        let h = len / n as f64;
        let mut num = Matrix3::zeros();
        for i in 0..=n {
            let x = a + e * (i as f64 * h);
            let m = skew(&(p - x));
            let wt = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            num += m.transpose() * w * m * (wt * h / 3.0);
        }
        num += eet * (len / (s.youngs_modulus * s.area[1]));
        let err = (c - num).abs().max() / num.abs().max();
        assert!(err < 1e-12, "relative error {err}");
    }

    /// A standing leg under a vertical foot load: the deflection from the compliance equals
    /// the sum over links worked by hand (vertical shin: axial only; thigh: bending at the
    /// shin's horizontal offset, here zero; hip link: bending by the reach).
    #[test]
    fn a_leg_with_a_vertical_shin_under_a_vertical_load() {
        let s = steel_tube();
        let leg = Leg {
            mount: Vector3::zeros(),
            yaw: 0.0,
            l1: 0.3,
            l2: 1.1,
            l3: 1.3,
            q_min: [-1.0, -1.5, 0.0],
            q_max: [1.0, 1.5, 3.0],
        };
        // thigh horizontal, shin straight down
        let q = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        let c = s.foot_compliance(&leg, &q);
        let (e, i, a) = (207e9, 1.297e-5, 4.03e-3);
        // foot 1.4 m out from the hip, 1.3 m down. A vertical F: the shin is compressed (axial);
        // the thigh is a cantilever with the load at its end (shin vertical); the hip link
        // carries the load at 1.1 m beyond its end: moment (1.4 - s) F over 0..0.3 m.
        let shin = 1.3 / (e * a);
        let thigh = 1.1f64.powi(3) / (3.0 * e * i);
        let hip = (1.4f64.powi(3) - 1.1f64.powi(3)) / (3.0 * e * i);
        let by_hand = shin + thigh + hip;
        assert!(
            (c[(2, 2)] / by_hand - 1.0).abs() < 1e-9,
            "{} vs {by_hand}",
            c[(2, 2)]
        );
        let k = s.foot_stiffness(&leg, &q);
        let f = Vector3::new(0.0, 0.0, 10_000.0);
        let d = c * f;
        assert!(((k * d - f).norm()) < 1e-6);
    }
}
