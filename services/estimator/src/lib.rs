//! The estimator's logic: foot positions from the joint angles (eq. 1), into frame B with the
//! IMU attitude (eq. 2-3), contact per leg by force threshold with hysteresis (lower for a
//! foot the plan has on the ground), the support
//! plane by least squares over the feet in contact (eq. 4-6), the ground under it corrected
//! for the feet's sinkage (`sinkage.rs`), and the stability margin NESM over the support
//! polygon (eq. 12-18).

pub mod sinkage;

use hexmesh_config::EstimatorConfig;
use hexmesh_cycle::Input;
use hexmesh_robot::geometry::{self, nesm, plane};
use hexmesh_robot::{Cycle, RobotModel};
use ipc_types::{phase, Header, LegSetpoint, RobotState, TerrainEstimate, LEGS};
use nalgebra::{Rotation3, Vector3};

/// A setpoint this many cycles old still gives its leg's phase; an older one (the planner
/// stopped or gone) does not, and contact goes by force alone.
pub const STALE_PLAN_CYCLES: u64 = 10;

/// The phases planned for cycle `n`, from each leg's setpoint found for it: exact, or stale by
/// at most [`STALE_PLAN_CYCLES`]; none otherwise.
pub fn planned_phases(n: u64, found: &[Input<LegSetpoint>; LEGS]) -> [Option<u32>; LEGS] {
    found.map(|p| match p {
        Input::Exact(p) => Some(p.phase),
        Input::Stale(p) if n.saturating_sub(p.header.seq) <= STALE_PLAN_CYCLES => Some(p.phase),
        _ => None,
    })
}

pub struct Estimator {
    cfg: EstimatorConfig,
    robot: RobotModel,
    contact: [bool; LEGS],
    ground: sinkage::Ground,
}

impl Estimator {
    /// The estimator stepping once a `cycle`.
    pub fn new(cfg: &EstimatorConfig, cycle: Cycle, robot: &RobotModel) -> Self {
        Estimator {
            cfg: cfg.clone(),
            robot: robot.clone(),
            contact: [false; LEGS],
            ground: sinkage::Ground::new(cfg.sinkage_memory_s, cycle.s()),
        }
    }

    /// Safety zone (eq. 7-10): the torso's lowest bottom corner above the plane.
    pub fn clearance(&self, r: &Rotation3<f64>, plane: &plane::Plane) -> f64 {
        geometry::clearance(&self.robot.size, |c| plane.height_of(&(r * c)))
    }

    /// Foot `l` in the torso frame: the joints' kinematics (eq. 1), plus the structure's
    /// deflection under the measured foot force (`robot.toml` `[structure]`; the 0.1 mm the
    /// hanging foot's weight sags is tared away with it).
    pub fn foot(&self, s: &RobotState, l: usize) -> Vector3<f64> {
        let leg = &self.robot.legs[l];
        let q = &s.legs[l].q;
        let f = Vector3::from(s.legs[l].foot_force_xyz);
        if !f.iter().all(|v| v.is_finite()) {
            return leg.fk(q);
        }
        leg.fk(q) + self.robot.structure.foot_compliance(leg, q) * f
    }

    /// Contact thresholds (on, off) of leg phase `planned`, N: a foot the plan has on the
    /// ground counts from `contact_planned_n`, so the support polygon follows the feet that
    /// carry the robot; the others (swing, no plan yet) by force alone.
    fn thresholds(&self, planned: Option<u32>) -> (f64, f64) {
        let down = matches!(
            planned,
            Some(phase::TRANSITION | phase::SUPPORT | phase::STAND)
        );
        match self.cfg.contact_planned_n {
            Some(on) if down => (on, 0.5 * on),
            _ => (self.cfg.contact_on_n, self.cfg.contact_off_n),
        }
    }

    /// One state, with each leg's planned phase for its cycle (`None`: no setpoint yet).
    pub fn step(&mut self, s: &RobotState, planned: &[Option<u32>; LEGS]) -> TerrainEstimate {
        let r = geometry::attitude_rpy(&s.imu.rpy);
        let mut out = TerrainEstimate {
            header: Header {
                seq: s.header.seq,
                robot_time_ns: s.header.robot_time_ns,
                publish_time_ns: 0,
            },
            ..Default::default()
        };
        let mut support = [Vector3::zeros(); LEGS];
        let mut support_leg = [0u32; LEGS];
        let feet: [Vector3<f64>; LEGS] = core::array::from_fn(|l| r * self.foot(s, l)); // eq. 1, 3
        let mut n = 0;
        for (l, &p) in feet.iter().enumerate() {
            let f = s.legs[l].foot_force;
            // hysteresis: on above the upper threshold, off below the lower one
            let (on, off) = self.thresholds(planned[l]);
            if f > on {
                self.contact[l] = true;
            } else if f < off {
                self.contact[l] = false;
            }
            out.foot_b[l] = p.into();
            if self.contact[l] {
                out.contact_mask |= 1 << l;
                support[n] = p;
                support_leg[n] = l as u32;
                n += 1;
            }
        }
        let fit = plane::fit(&support[..n]);
        let force = s.legs.map(|l| l.foot_force);
        let ground = self
            .ground
            .update(&feet, &force, &self.contact, fit.as_ref());
        if let (Some(p), Some(g)) = (fit, ground) {
            out.plane = p.a;
            out.residual = p.residual;
            out.ground = g.plane.a;
            (out.sinkage, out.sinkage_coeff, out.sinkage_explained) =
                (g.sinkage, g.coeff, g.explained);
            out.sinkage_exponent = g.exponent;
            (out.slope_pitch, out.slope_roll) = g.plane.slope();
            out.plane_valid = 1;
            out.clearance = self.clearance(&r, &g.plane);
        }
        let com = r * self.robot.com;
        if let Some(m) = nesm::nesm(&support[..n], &com) {
            out.nesm = m.nesm;
            out.nesm_edge = [support_leg[m.edge.0], support_leg[m.edge.1]];
            out.nesm_valid = 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    fn setpoint(seq: u64, phase: u32) -> LegSetpoint {
        let mut p = LegSetpoint::default();
        p.header.seq = seq;
        p.phase = phase;
        p
    }

    /// Exact phases are taken; a stale one while it is at most STALE_PLAN_CYCLES old; a
    /// missing one, or an older one, is none (contact by force alone).
    #[test]
    fn planned_phases_take_exact_and_recent_stale_setpoints_only() {
        let n = 100;
        let found = [
            Input::Exact(setpoint(n, phase::SWING)),
            Input::Stale(setpoint(n - STALE_PLAN_CYCLES, phase::SUPPORT)),
            Input::Stale(setpoint(n - STALE_PLAN_CYCLES - 1, phase::SWING)),
            Input::Missing,
            Input::Exact(setpoint(n, phase::SUPPORT)),
            Input::Stale(setpoint(n - 1, phase::SWING)),
        ];
        assert_eq!(
            planned_phases(n, &found),
            [
                Some(phase::SWING),
                Some(phase::SUPPORT),
                None,
                None,
                Some(phase::SUPPORT),
                Some(phase::SWING)
            ]
        );
    }

    const NO_PLAN: [Option<u32>; LEGS] = [None; LEGS];

    fn robot() -> RobotModel {
        RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap()
    }

    /// Feet on a plane through the torso frame, seen with the torso rolled and pitched.
    fn standing(robot: &RobotModel, rpy: [f64; 3], height: f64) -> RobotState {
        let mut s = RobotState::default();
        s.imu.rpy = rpy;
        let r = geometry::attitude_rpy(&rpy);
        for l in 0..LEGS {
            let st = robot.stance[l];
            // choose the foot in frame B on z = -height, then express it in the torso frame
            let b = Vector3::new(st[0], st[1], -height);
            let body = r.inverse() * b;
            s.legs[l].q = robot.legs[l].ik(&body).unwrap();
            s.legs[l].foot_force = 6000.0;
        }
        s
    }

    fn cfg() -> EstimatorConfig {
        EstimatorConfig {
            contact_on_n: 1500.0,
            contact_off_n: 800.0,
            contact_planned_n: Some(600.0),
            sinkage_memory_s: 1.0,
        }
    }

    #[test]
    fn level_ground_under_a_tilted_torso_is_level() {
        let robot = robot();
        // yaw must not change the slope; roll and pitch of the torso must be undone by eq. 2-3
        for rpy in [[0.05, -0.08, 0.0], [0.05, -0.08, 1.2]] {
            let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
            let t = e.step(&standing(&robot, rpy, 0.4), &NO_PLAN);
            assert_eq!(t.plane_valid, 1);
            assert!((t.plane[0] + 0.4).abs() < 1e-9, "{:?}", t.plane);
            assert!(t.slope_pitch.abs() < 1e-9 && t.slope_roll.abs() < 1e-9);
            assert_eq!(t.contact_mask, 0b111111);
            // COM 0.4 m above level ground; the nearest hull edges (LF-LM and its mirror images)
            // pass 3.24 / sqrt(3.4) m from it: h = sqrt(d^2 + 0.4^2) - 0.4
            let d: f64 = 3.24 / 3.4f64.sqrt();
            assert_eq!(t.nesm_valid, 1);
            assert!(
                (t.nesm - ((d * d + 0.16).sqrt() - 0.4)).abs() < 1e-9,
                "{}",
                t.nesm
            );
        }
    }

    #[test]
    fn clearance_follows_the_lowest_corner() {
        let robot = robot();
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        // level torso 0.4 m above level ground, box 0.3 m high: 0.25 m
        let t = e.step(&standing(&robot, [0.0; 3], 0.4), &NO_PLAN);
        assert!((t.clearance - 0.25).abs() < 1e-9, "{}", t.clearance);
        // pitched 10 deg nose down (R = Ry(10 deg)): the front corner drops to
        // -(1.2 sin 10 + 0.15 cos 10)
        let a = 10f64.to_radians();
        let t = e.step(&standing(&robot, [0.0, a, 0.0], 0.4), &NO_PLAN);
        let expect = 0.4 - (1.2 * a.sin() + 0.15 * a.cos());
        assert!(
            (t.clearance - expect).abs() < 1e-9,
            "{} vs {expect}",
            t.clearance
        );
    }

    #[test]
    fn contact_has_hysteresis_and_two_feet_give_no_plane() {
        let robot = robot();
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        let mut s = standing(&robot, [0.0; 3], 0.4);
        e.step(&s, &NO_PLAN);
        for l in 0..LEGS {
            s.legs[l].foot_force = 1000.0; // between thresholds: stays on
        }
        assert_eq!(e.step(&s, &NO_PLAN).contact_mask, 0b111111);
        for l in 2..LEGS {
            s.legs[l].foot_force = 100.0;
        }
        let t = e.step(&s, &NO_PLAN);
        assert_eq!(t.contact_mask, 0b11);
        assert_eq!(t.plane_valid, 0);
        assert!(t.plane.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_foot_planned_down_counts_from_a_lower_force() {
        let robot = robot();
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        let mut s = standing(&robot, [0.0; 3], 0.4);
        let six = Estimator::new(&cfg(), Cycle::default(), &robot)
            .step(&s, &NO_PLAN)
            .nesm;
        let mut plan = [Some(phase::SUPPORT); LEGS];
        plan[0] = Some(phase::SWING);
        // LF and LM touching with 1 kN, LF still swung by the plan: only LM counts
        for l in 0..2 {
            s.legs[l].foot_force = 1000.0;
        }
        let t = e.step(&s, &plan);
        assert_eq!(t.contact_mask, 0b111110);
        // the margin is over the five feet that count: LF's corner is cut off
        assert_eq!(t.nesm_valid, 1);
        assert!(t.nesm < six && !t.nesm_edge.contains(&0), "{t:?}");
        // without the plan, neither counts until 1.5 kN
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        assert_eq!(e.step(&s, &NO_PLAN).contact_mask, 0b111100);
        // a foot planned down stays in contact down to half the threshold
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        e.step(&s, &plan);
        s.legs[1].foot_force = 350.0;
        assert_eq!(e.step(&s, &plan).contact_mask & 0b10, 0b10);
        s.legs[1].foot_force = 250.0;
        assert_eq!(e.step(&s, &plan).contact_mask & 0b10, 0);
        // off by default: the force thresholds alone, whatever the plan says
        let mut e = Estimator::new(
            &EstimatorConfig {
                contact_planned_n: None,
                ..cfg()
            },
            Cycle::default(),
            &robot,
        );
        s.legs[1].foot_force = 1000.0;
        assert_eq!(e.step(&s, &plan).contact_mask, 0b111100);
    }

    #[test]
    fn a_step_allocates_nothing() {
        let robot = robot();
        let mut e = Estimator::new(&cfg(), Cycle::default(), &robot);
        let s = standing(&robot, [0.01, 0.02, 0.3], 0.4);
        let (n, ()) = alloc_count::count(|| {
            for _ in 0..10_000 {
                std::hint::black_box(e.step(&s, &NO_PLAN));
            }
        });
        assert_eq!(n, 0);
    }
}
