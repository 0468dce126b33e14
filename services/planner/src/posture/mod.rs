//! Energy-optimal torso posture (paper section 2.2.3 and Table 3).
//!
//! [`EnergyModel`] is a quasi-static model of the plant's hydraulics over one stride of the
//! gait: for a torso height h and attitude (pitch, roll) on a support plane of slope
//! (pitch, roll), every sampled instant takes the planned feet into the torso frame, joint
//! angles and rates by inverse kinematics, the planned foot forces (vertical, in the world) as
//! joint torques J^T f, and per cylinder the force, the pressure of the chamber that holds it and
//! the meter-in flow plus leakage. The load-sensing pump runs at the highest load pressure plus
//! its margin, so the stride's energy is the sum of p_s Q dt. A posture is feasible when every
//! joint stays in range, the torso keeps `min_clearance_m` above the plane (safety zone,
//! eq. 7-10), the NESM stays above `min_nesm_m` and no cylinder needs more than the pump gives.
//!
//! [`optimise`] minimises that energy directly (a coarse grid, then a pattern search); [`Net`]
//! is a small network trained on such optimisations (`hexmesh posture-train`) so that the online
//! choice is one cheap evaluation; outside its trained slopes the planner falls back to
//! [`Search`], the same optimisation spread over cycles.

mod model;
mod net;
mod search;
mod train;

pub use model::*;
pub use net::*;
pub use search::*;
pub use train::*;

use hexmesh_config::{GaitKind, PlannerConfig, PostureConfig};
use hexmesh_robot::geometry::{self, nesm};
use hexmesh_robot::{CylinderModel, RobotModel};
use ipc_types::LEGS;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// A torso posture: height above the support plane (along its normal), m, and attitude in
/// the world as roll and pitch (eq. 2 convention, pitch positive nose down), rad.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Posture {
    pub height: f64,
    pub pitch: f64,
    pub roll: f64,
}

/// A slope as the estimator reports it: the pitch and roll of a torso parallel to the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Slope {
    pub pitch: f64,
    pub roll: f64,
}

/// What a posture costs and how close it comes to its limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Hydraulic energy of one stride, J.
    pub energy: f64,
    pub min_clearance: f64,
    pub min_nesm: f64,
    /// Highest load pressure, Pa.
    pub peak_pressure: f64,
    /// Mean pump pressure, Pa, and flow, m^3/s, over the stride.
    pub mean_pressure: f64,
    pub mean_flow: f64,
    pub reachable: bool,
}

impl Evaluation {
    pub fn feasible(&self, c: &PostureConfig, supply_max: f64, margin: f64) -> bool {
        self.reachable
            && self.min_clearance >= c.min_clearance_m
            && self.min_nesm >= c.min_nesm_m
            && self.peak_pressure + margin <= supply_max
    }
}

/// The attitude of a torso at `roll`, `pitch` (eq. 2 without yaw).
pub fn attitude(roll: f64, pitch: f64) -> Rotation3<f64> {
    geometry::attitude(roll, pitch, 0.0)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    pub(crate) fn model(dt: f64) -> EnergyModel {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch.toml");
        let launch = hexmesh_config::Launch::load(std::path::Path::new(path)).unwrap();
        crate::energy_model(
            &launch.file.planner,
            launch.file.mesh.cycle(),
            &cfg(),
            &robot,
            dt,
        )
    }

    pub(crate) fn cfg() -> PostureConfig {
        PostureConfig {
            net: None,
            min_height_m: 0.25,
            max_height_m: 0.5,
            max_tilt_deg: 16.0,
            min_clearance_m: 0.08,
            min_nesm_m: 0.2,
            height_rate_m_s: 0.02,
            tilt_rate_deg_s: 2.0,
            contact_ratio: [0.08, 0.12],
        }
    }

    /// The legs' inward foot forces are what makes a high torso dear: the shank stands
    /// steeper there, so the knee feels more of a horizontal force. With vertical forces only
    /// the stride costs about the same at 0.3 and 0.5 m; with launch.toml's ratios it costs
    /// clearly more high up (on the plant: 242 against 255 kJ, docs/results/2026-12-13-posture.md).
    #[test]
    fn inward_foot_forces_make_a_high_torso_dear() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch.toml");
        let launch = hexmesh_config::Launch::load(std::path::Path::new(path)).unwrap();
        let slope = Slope {
            pitch: -10f64.to_radians(),
            roll: 0.0,
        };
        let rise = |ratio: [f64; 2]| {
            let c = PostureConfig {
                contact_ratio: ratio,
                ..cfg()
            };
            let m = crate::energy_model(
                &launch.file.planner,
                launch.file.mesh.cycle(),
                &c,
                &robot,
                0.05,
            );
            let e = |h: f64| {
                let p = Posture {
                    height: h,
                    pitch: slope.pitch,
                    roll: 0.0,
                };
                m.evaluate(&p, &slope).energy
            };
            e(0.5) / e(0.3) - 1.0
        };
        let (vertical, inward) = (rise([0.0; 2]), rise(cfg().contact_ratio));
        assert!(vertical.abs() < 0.01, "{vertical}");
        assert!(inward > 0.03, "{inward}");
    }

    /// A cylinder with no load: extending it the pump settles at margin / (1 - A_B / D),
    /// retracting at margin / (1 - A_A / E) (the critical-centre null pressures); pushing hard
    /// enough empties the rod side, and then p_s is the plain load pressure plus the margin.
    #[test]
    fn supply_pressure_by_hand() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = robot.cylinders[0];
        let (a, b) = (c.area_a, c.area_b);
        let m = 2.5e6;
        let d = (a / b).powi(2) * a + b;
        let e = a + (b / a).powi(2) * b;
        assert!((supply_for(&c, 0.0, true, m) - m / (1.0 - b / d)).abs() < 1e-6);
        assert!((supply_for(&c, 0.0, false, m) - m / (1.0 - a / e)).abs() < 1e-6);
        // a load adds its plain pressure F / A_A; the rod side stays at m D / (r^2 A_A)
        let f = 60_000.0;
        let p_s = supply_for(&c, f, true, m);
        assert!((p_s - (f / a + m * d / ((a / b).powi(2) * a))).abs() < 1e-3);
        let (pa, pb) = chambers(&c, f, true, p_s);
        assert!((pa + m - p_s).abs() < 1e-3 && pb > 0.0);
        // the force balance holds in every regime
        for (push, ext) in [(0.0, true), (5e3, true), (-5e3, false), (2e4, false)] {
            let (pa, pb) = chambers(&c, push, ext, 12e6);
            assert!((pa * a - pb * b - push).abs() < 1e-6, "{push} {ext}");
            assert!(pa >= 0.0 && pb >= 0.0);
        }
    }

    /// The optimum is feasible, no sampled posture is cheaper, and the torso keeps its safety
    /// zone and stability margin; a slope too steep for any posture gets none.
    #[test]
    fn the_optimum_is_feasible_and_no_grid_point_beats_it() {
        let m = model(0.1);
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        for (pitch, roll) in [(-10.0f64, 0.0f64), (6.0, -4.0)] {
            let s = Slope {
                pitch: pitch.to_radians(),
                roll: roll.to_radians(),
            };
            let best = optimise(&m, s).expect("a posture");
            let e = m.evaluate(&best, &s);
            let hy = &robot.hydraulics;
            assert!(
                e.feasible(&cfg(), hy.supply_max, hy.load_sensing_margin),
                "{e:?}"
            );
            assert!(e.min_clearance >= 0.08 && e.min_nesm >= 0.2);
            let c = m.cost(&best, &s);
            for h in [0.25, 0.3, 0.35, 0.4, 0.45, 0.5] {
                for dp in (-16..=16).step_by(4) {
                    for dr in (-8..=8).step_by(4) {
                        let p = Posture {
                            height: h,
                            pitch: s.pitch + (dp as f64).to_radians(),
                            roll: s.roll + (dr as f64).to_radians(),
                        };
                        assert!(m.cost(&p, &s) >= c - 1e-6, "{p:?} beats {best:?}");
                    }
                }
            }
        }
        assert!(optimise(
            &m,
            Slope {
                pitch: 60f64.to_radians(),
                roll: 0.0
            }
        )
        .is_none());
    }

    /// The shipped network gives the direct optimisation's posture within 30 mm and 2.5 deg
    /// over its trained range (retrain with `hexmesh posture-train` when this fails), and says
    /// when a slope is outside it.
    #[test]
    fn the_shipped_network_agrees_with_the_optimisation() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../posture-net.toml");
        let net = Net::load(std::path::Path::new(path)).unwrap();
        let m = model(0.05);
        let mut worst = (0.0f64, 0.0f64);
        for (p, r) in [
            (-10.0f64, 0.0f64),
            (-14.0, 0.0),
            (-5.0, 3.0),
            (7.0, -2.0),
            (13.0, 5.0),
            (-17.0, -7.0),
            (0.0, 0.0),
        ] {
            let s = Slope {
                pitch: p.to_radians(),
                roll: r.to_radians(),
            };
            assert!(net.in_range(&s));
            let (a, b) = (optimise(&m, s).unwrap(), net.eval(&s));
            worst.0 = worst.0.max((a.height - b.height).abs());
            worst.1 = worst.1.max(
                (a.pitch - b.pitch)
                    .abs()
                    .max((a.roll - b.roll).abs())
                    .to_degrees(),
            );
        }
        assert!(worst.0 < 0.03 && worst.1 < 2.5, "worst {worst:?}");
        assert!(!net.in_range(&Slope {
            pitch: 25f64.to_radians(),
            roll: 0.0
        }));
    }
}
