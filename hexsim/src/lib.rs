//! The plant: a rigid 3.55 t torso (full inertia, semi-implicit integration with sub-steps) on
//! six legs whose joints are driven by valve-controlled cylinders fed by one load-sensing pump,
//! standing on terrain of known stiffness, slope and obstacles. Sensors carry seeded noise and
//! bias. Deterministic: same seed, terrain and commands, same frames, bit for bit.
//!
//! Legs: each joint has the inertia of its links and load reflected to it
//! (J theta'' = F_cyl r(theta) + J_leg^T F_leg - c theta'). The foot is a mass on the leg
//! structure's spring (`robot.toml` `[structure]`: the links' bending, torsion and stretch at
//! the foot, with the joints held) and meets the ground; the spring's force F_leg acts on the
//! leg tip and through it on the torso (the legs' own inertial reaction on the torso is
//! neglected; their mass but the feet's is in the torso's). The torso box has contact points at
//! its eight corners, so it can lie on the ground.

// leg and joint indices read clearer than iterator chains in the physics
#![allow(clippy::needless_range_loop)]

pub mod can;
pub mod feet;
pub mod hydraulics;
pub mod margin;
pub mod setup;
pub mod stats;
pub mod terrain;

use hexmesh_config::PlantConfig;
use hexmesh_protocol::{
    CommandFrame, LegFrame, Obstacle, ObstacleFrame, StateFrame, LEGS, MAX_OBSTACLES,
    TARGET_JOINT_ANGLES, TARGET_VALVES,
};
use hexmesh_robot::kinematics::{self, Trig};
use hexmesh_robot::{geometry, RobotModel, GRAVITY};
use hydraulics::{Cylinder, Pump};
use ipc_types::{budget, GroundTruth, Header};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use terrain::{Contact, Ruts, Terrain};

pub use terrain::MaterialKind;

pub use hexmesh_robot::Cycle;

/// A foot touches down for the energy meter's stride count after this long in the air, s, and
/// at least half its longest swing so far (a foot that lifts again briefly after landing, as on
/// sand, starts no stride).
const STRIDE_MIN_SWING_S: f64 = 0.2;

/// What the legs follow: joint angles (the robot's own valve loop) or the host's valve commands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Joints([[f64; 3]; LEGS]),
    Valves([[f64; 3]; LEGS]),
}

pub struct Plant {
    cfg: PlantConfig,
    /// The control cycle, `[mesh] cycle_us`.
    cycle: Cycle,
    robot: RobotModel,
    terrain: Terrain,
    rng: ChaCha8Rng,
    inertia_inv: Matrix3<f64>,
    // torso: COM position and velocity (world), attitude, body angular rate
    p: Vector3<f64>,
    v: Vector3<f64>,
    att: UnitQuaternion<f64>,
    w: Vector3<f64>,
    q: [[f64; 3]; LEGS],
    qd: [[f64; 3]; LEGS],
    cyl: [[Cylinder; 3]; LEGS],
    pump: Pump,
    target: Target,
    spool_cmd: [[f64; 3]; LEGS],
    /// Low-passed load pressure per cylinder (the valve loop's pressure feedback), Pa.
    load_lp: [[f64; 3]; LEGS],
    feet: [Contact; LEGS],
    corners: [Contact; 8],
    ruts: Ruts,
    /// Ground force on each foot, world.
    foot_force: [Vector3<f64>; LEGS],
    /// Each foot's position and velocity (world) on its leg's spring.
    foot: [(Vector3<f64>, Vector3<f64>); LEGS],
    /// The structure's stiffness and damping at each foot, torso frame, for this cycle.
    leg_spring: [(Matrix3<f64>, Matrix3<f64>); LEGS],
    /// Force of the foot on the leg tip through the structure, world.
    leg_force: [Vector3<f64>; LEGS],
    /// The torso's rigid body: the robot less its six feet, kg.
    body_mass: f64,
    /// sin and cos of each leg's mount yaw and of each cylinder's phi0: the sub-steps take
    /// the joints' sums by the addition theorem.
    yaw_trig: [(f64, f64); LEGS],
    phi0_trig: [(f64, f64); 3],
    contact_sum: Vector3<f64>,
    corner_force_z: f64,
    /// IMU biases drawn from the seed: attitude (3), gyro (3).
    bias: [f64; 6],
    seq: u64,
    // energy meter: strides are touch-downs of leg 0 after a swing
    air_cycles: u64,
    longest_air: u64,
    stride_start: Option<(f64, u64, Vector3<f64>)>,
    stride_energy: f64,
    stride_time: f64,
    stride_distance: f64,
    strides: u32,
    /// The pump's energy by where it went, J (`ipc_types::budget`).
    budget: [f64; 6],
    /// Where the pump pressure comes from, summed over sub-steps.
    pub pressure: PressureStats,
}

/// Sums over sub-steps: which joint's cylinder set the pump's load pressure (hip, thigh, knee,
/// none: every valve closed), and the chamber pressures by joint (mean over legs), Pa.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PressureStats {
    pub sub_steps: u64,
    pub max_load_by_joint: [u64; 4],
    pub max_load: f64,
    pub p_a: [f64; 3],
    pub p_b: [f64; 3],
    /// Per cycle outside transients (the sensed load plus margin held within
    /// `TRACKING_BAND_PA` for five pump time constants): how far the pump pressure sat from
    /// it, in `TRACKING_BIN_PA` bins, the last one for all beyond.
    #[serde(skip)]
    pub tracking: [u64; TRACKING_BINS],
    /// The target and since when it has held (robot time, s).
    #[serde(skip)]
    steady_from: (f64, f64),
    /// The pump's target from the last sub-step's sensed load, Pa.
    #[serde(skip)]
    last_target: f64,
}

impl Default for PressureStats {
    fn default() -> Self {
        PressureStats {
            sub_steps: 0,
            max_load_by_joint: [0; 4],
            max_load: 0.0,
            p_a: [0.0; 3],
            p_b: [0.0; 3],
            tracking: [0; TRACKING_BINS],
            steady_from: (f64::NAN, 0.0),
            last_target: 0.0,
        }
    }
}

/// Bins of the pump pressure's distance from its target outside transients.
pub const TRACKING_BIN_PA: f64 = 1.0e4;
pub const TRACKING_BINS: usize = 501;
/// The target counts as steady while it stays within this of where it settled, Pa.
pub const TRACKING_BAND_PA: f64 = 1.0e5;

impl PressureStats {
    /// Books the cycle that ended at `t` s with pump pressure `p_s`.
    fn track(&mut self, h: &hexmesh_robot::HydraulicsModel, t: f64, p_s: f64) {
        let target = self.last_target;
        // NaN at the start: not steady
        let held = (target - self.steady_from.0).abs() <= TRACKING_BAND_PA;
        if !held {
            self.steady_from = (target, t);
        }
        if t - self.steady_from.1 >= 5.0 * h.pump_time_constant {
            let bin = ((p_s - target).abs() / TRACKING_BIN_PA) as usize;
            self.tracking[bin.min(TRACKING_BINS - 1)] += 1;
        }
    }

    /// The `q` quantile (0..1) of the pump pressure's distance from its target outside
    /// transients, Pa (the upper edge of its bin), and how many cycles were steady.
    pub fn tracking_quantile(&self, q: f64) -> Option<(f64, u64)> {
        let n: u64 = self.tracking.iter().sum();
        if n == 0 {
            return None;
        }
        let want = (q * n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, c) in self.tracking.iter().enumerate() {
            seen += c;
            if seen >= want {
                return Some(((i + 1) as f64 * TRACKING_BIN_PA, n));
            }
        }
        None
    }
}

fn corner(half: &Vector3<f64>, c: usize) -> Vector3<f64> {
    Vector3::new(
        if c & 1 == 0 { half.x } else { -half.x },
        if c & 2 == 0 { half.y } else { -half.y },
        if c & 4 == 0 { half.z } else { -half.z },
    )
}

/// The square root of a symmetric positive semi-definite 3x3 matrix (negative eigenvalues
/// taken as 0): the eigenvalues in closed form (Smith, "Eigenvalues of a symmetric 3 x 3
/// matrix", CACM 4(4), 1961), then U = (-C^2 + (I^2 - II) C + I III 1) / (I II - III) with
/// I, II, III the invariants of U (Hoger and Carlson, "Determination of the stretch and
/// rotation in the polar decomposition of the deformation gradient", Q. Appl. Math. 42, 1984).
/// Below rank two the formula's divisor vanishes: an eigen-decomposition then.
fn spd_sqrt(c: &Matrix3<f64>) -> Matrix3<f64> {
    let p1 = c[(0, 1)].powi(2) + c[(0, 2)].powi(2) + c[(1, 2)].powi(2);
    let q = c.trace() / 3.0;
    let p2 = (c[(0, 0)] - q).powi(2) + (c[(1, 1)] - q).powi(2) + (c[(2, 2)] - q).powi(2) + 2.0 * p1;
    let lambda = if p2 <= 0.0 {
        [q; 3]
    } else {
        let p = (p2 / 6.0).sqrt();
        let r = ((c - Matrix3::identity() * q) / p).determinant() / 2.0;
        let phi = r.clamp(-1.0, 1.0).acos() / 3.0;
        let l1 = q + 2.0 * p * phi.cos();
        let l3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
        [l1, 3.0 * q - l1 - l3, l3]
    };
    let [a, b, d] = lambda.map(|l| l.max(0.0).sqrt());
    let den = (a + b) * (a + d) * (b + d);
    if den <= 1e-6 * a.max(b).max(d).powi(3) {
        let eig = c.symmetric_eigen();
        let s = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
        return eig.eigenvectors * Matrix3::from_diagonal(&s) * eig.eigenvectors.transpose();
    }
    let (i1, i2, i3) = (a + b + d, a * b + a * d + b * d, a * b * d);
    (-(c * c) + c * (i1 * i1 - i2) + Matrix3::identity() * (i1 * i3)) / den
}

impl Plant {
    /// The robot lying on its torso at the origin, aligned with the ground there, feet on the
    /// ground at the stance positions.
    /// The plant of `cfg`, stepping once a `cycle`, seeded with `seed`.
    pub fn new(
        cfg: PlantConfig,
        cycle: Cycle,
        robot: RobotModel,
        terrain: Terrain,
        seed: u64,
    ) -> Self {
        let rest = robot.size.z / 2.0;
        let q = core::array::from_fn(|i| {
            let s = robot.stance[i];
            let foot = Vector3::new(s[0], s[1], -rest);
            robot.legs[i]
                .ik(&foot)
                .expect("stance reachable at rest height")
        });
        let att = UnitQuaternion::rotation_between(&Vector3::z(), &terrain.normal)
            .unwrap_or_else(UnitQuaternion::identity);
        let ground = Vector3::new(0.0, 0.0, terrain.plane_height(0.0, 0.0));
        let p = ground + terrain.normal * rest + att * robot.com;
        let inertia_inv = robot.inertia.try_inverse().expect("positive inertia");
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = &cfg.noise;
        let sigma = [
            n.imu_angle_bias,
            n.imu_angle_bias,
            n.imu_angle_bias,
            n.gyro_bias,
            n.gyro_bias,
            n.gyro_bias,
        ];
        let bias = sigma.map(|s| gauss(&mut rng, s));
        let h = robot.hydraulics;
        let cyl =
            [[Cylinder::holding(&robot.cylinders[0], 0.0, h.standby_pressure / 2.0); 3]; LEGS];
        let r = att.to_rotation_matrix();
        let foot = core::array::from_fn(|l| {
            let tip = p + r * (robot.legs[l].fk(&q[l]) - robot.com);
            (tip, Vector3::zeros())
        });
        let body_mass = robot.mass - LEGS as f64 * robot.structure.foot_mass;
        Plant {
            cycle,
            yaw_trig: robot.legs.map(|leg| leg.yaw.sin_cos()),
            phi0_trig: robot.cylinders.map(|c| c.phi0.sin_cos()),
            foot,
            leg_spring: [(Matrix3::zeros(), Matrix3::zeros()); LEGS],
            // the feet hang on their springs (the load cells are tared so)
            leg_force: [Vector3::new(0.0, 0.0, -robot.structure.foot_mass * GRAVITY); LEGS],
            body_mass,
            cfg,
            rng,
            inertia_inv,
            p,
            v: Vector3::zeros(),
            att,
            w: Vector3::zeros(),
            q,
            qd: [[0.0; 3]; LEGS],
            cyl,
            pump: Pump::new(&h),
            target: Target::Joints(q),
            spool_cmd: [[0.0; 3]; LEGS],
            load_lp: [[0.0; 3]; LEGS],
            feet: Default::default(),
            corners: Default::default(),
            ruts: Ruts::default(),
            foot_force: [Vector3::zeros(); LEGS],
            contact_sum: Vector3::zeros(),
            corner_force_z: 0.0,
            bias,
            seq: 0,
            air_cycles: 0,
            longest_air: 0,
            stride_start: None,
            stride_energy: 0.0,
            stride_time: 0.0,
            stride_distance: 0.0,
            budget: [0.0; 6],
            pressure: PressureStats::default(),
            strides: 0,
            robot,
            terrain,
        }
    }

    /// The control cycle the plant steps by.
    pub fn cycle(&self) -> Cycle {
        self.cycle
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// Targets for the next cycles. Joint targets are clamped to the joint range; non-finite
    /// values and unknown target kinds leave the previous target in place.
    pub fn apply(&mut self, cmd: &CommandFrame) {
        match cmd.target_kind {
            TARGET_JOINT_ANGLES => {
                let mut t = match self.target {
                    Target::Joints(t) => t,
                    Target::Valves(_) => self.q,
                };
                for (l, leg) in cmd.legs.iter().enumerate() {
                    if leg.iter().all(|v| v.is_finite()) {
                        let mut q = leg.map(f64::from);
                        self.robot.legs[l].clamp(&mut q);
                        t[l] = q;
                    }
                }
                self.target = Target::Joints(t);
            }
            TARGET_VALVES => {
                let mut t = match self.target {
                    Target::Valves(t) => t,
                    Target::Joints(_) => [[0.0; 3]; LEGS],
                };
                for (l, leg) in cmd.legs.iter().enumerate() {
                    if leg.iter().all(|v| v.is_finite()) {
                        t[l] = leg.map(|u| (u as f64).clamp(-1.0, 1.0));
                    }
                }
                self.target = Target::Valves(t);
            }
            _ => {}
        }
    }

    /// The structure's stiffness at each foot for this cycle's joint angles, and its damping:
    /// per principal direction c_i = 2 zeta sqrt(m_f k_i).
    fn leg_springs(&mut self) {
        let s = self.robot.structure;
        for l in 0..LEGS {
            let k = s.foot_stiffness(&self.robot.legs[l], &self.q[l]);
            // c_i = 2 zeta sqrt(m_f) sqrt(k_i): D = 2 zeta sqrt(m_f) K^(1/2)
            let d = spd_sqrt(&k) * (2.0 * s.damping_ratio * s.foot_mass.sqrt());
            self.leg_spring[l] = (k, d);
        }
    }

    /// The robot's valve drivers, once per cycle: spool commands from the targets.
    fn valve_loop(&mut self) {
        match self.target {
            Target::Valves(u) => self.spool_cmd = u,
            Target::Joints(t) => {
                let h = self.robot.hydraulics;
                let a = (self.cycle.s() / h.pressure_feedback_tau).min(1.0);
                for l in 0..LEGS {
                    for k in 0..3 {
                        let c = &self.robot.cylinders[k];
                        let err = c.length(t[l][k]).0 - c.length(self.q[l][k]).0;
                        // load pressure, high-passed: no static stiffness is lost
                        let p_load = self.cyl[l][k].force(c) / c.area_a;
                        self.load_lp[l][k] += (p_load - self.load_lp[l][k]) * a;
                        let p_hp = p_load - self.load_lp[l][k];
                        let u = h.servo_gain * err - h.pressure_feedback * p_hp;
                        self.spool_cmd[l][k] = u.clamp(-1.0, 1.0);
                    }
                }
            }
        }
    }

    /// Joint `k` of leg `l` over one sub-step: its cylinder on the supply `p_s`, the energy
    /// booked by where the oil went, the joint driven by the cylinder and `tau_ext` (the
    /// structure's force reflected through the leg), stopped at its end of stroke. Returns
    /// the cylinder's load pressure and supply flow.
    #[allow(clippy::too_many_arguments)]
    fn joint(
        &mut self,
        l: usize,
        k: usize,
        joint_trig: &[(f64, f64); 3],
        tau_ext: f64,
        in_air: bool,
        p_s: f64,
        dt: f64,
    ) -> (f64, f64) {
        let h = self.robot.hydraulics;
        let leg = self.robot.legs[l];
        let (q, qd) = (self.q[l][k], self.qd[l][k]);
        let c = &self.robot.cylinders[k];
        let (len, lever) = c.length_trig(kinematics::sum(self.phi0_trig[k], joint_trig[k]));
        let x = len - c.length_min;
        let xd = lever * qd;
        let cyl = &mut self.cyl[l][k];
        let spool = cyl.spool; // the one its supply flow is metered with
        cyl.advance(c, &h, self.spool_cmd[l][k], p_s, (x, xd), dt);
        // the supplied oil that went into piston travel; the rest leaked or compressed
        let displaced = if spool >= 0.0 {
            c.area_a * xd
        } else {
            -c.area_b * xd
        };
        let moved = displaced.clamp(0.0, cyl.supply_flow.max(0.0));
        let e_moved = p_s * moved * dt;
        self.budget[if in_air {
            budget::SWING_MOTION
        } else {
            budget::STANCE_MOTION
        }] += e_moved;
        self.budget[budget::LEAKAGE_COMPRESSION] += p_s * cyl.supply_flow.max(0.0) * dt - e_moved;
        let p_load = cyl.load_pressure(c, h.load_sensing_deadband);
        self.pressure.p_a[k] += cyl.p_a / LEGS as f64;
        self.pressure.p_b[k] += cyl.p_b / LEGS as f64;
        let supply = cyl.supply_flow;
        let f_cyl = cyl.force(c) - h.piston_friction * xd;
        let qdd = (f_cyl * lever + tau_ext - c.joint_damping * qd) / c.joint_inertia;
        let mut v = qd + qdd * dt;
        let mut a = q + v * dt;
        // end of stroke: the stop takes the load
        if a < leg.q_min[k] || a > leg.q_max[k] {
            a = a.clamp(leg.q_min[k], leg.q_max[k]);
            v = 0.0;
        }
        self.q[l][k] = a;
        self.qd[l][k] = v;
        (p_load, supply)
    }

    fn substep(&mut self, dt: f64) {
        let r = self.att.to_rotation_matrix();
        let w_world = r * self.w;
        let h = self.robot.hydraulics;
        let mut force = Vector3::new(0.0, 0.0, -self.body_mass * GRAVITY);
        let m_f = self.robot.structure.foot_mass;
        let mut torque = Vector3::zeros();
        let mut contact_sum = Vector3::zeros();
        let mut max_load = 0.0f64;
        let mut max_joint = None;
        let mut flow = 0.0;
        let cyl = &self.cyl;
        let demand = |p: f64| {
            cyl.iter()
                .flatten()
                .map(|c| c.supply_flow_at(&h, p))
                .sum::<f64>()
        };
        let p_s = self.pump.line_pressure(&h, demand);
        self.pump.pressure = p_s;
        for l in 0..LEGS {
            let leg = self.robot.legs[l];
            let q = self.q[l];
            let qd = Vector3::from(self.qd[l]);
            let joint_trig = q.map(f64::sin_cos);
            let (tip, jac) = leg.fk_jacobian_trig(&Trig::of_joints(self.yaw_trig[l], &joint_trig));
            let arm = r * (tip - self.robot.com);
            let p_tip = self.p + arm;
            let v_tip = self.v + w_world.cross(&arm) + r * (jac * qd);
            // the foot on the structure's spring, on the ground
            let (pf, vf) = self.foot[l];
            let f_ground = self.feet[l].force(&self.terrain, &mut self.ruts, &pf, &vf);
            let (k_leg, d_leg) = self.leg_spring[l];
            let f_leg = r
                * (k_leg * (r.transpose() * (pf - p_tip)) + d_leg * (r.transpose() * (vf - v_tip)));
            let acc = (f_ground - f_leg) / m_f - Vector3::new(0.0, 0.0, GRAVITY);
            let vf = vf + acc * dt;
            self.foot[l] = (pf + vf * dt, vf);
            self.foot_force[l] = f_ground;
            self.leg_force[l] = f_leg;
            contact_sum += f_leg;
            torque += arm.cross(&f_leg);
            // joints: cylinder torque and the structure's force reflected through the leg
            let tau_ext = jac.transpose() * (r.transpose() * f_leg);
            let in_air = f_ground == Vector3::zeros();
            for k in 0..3 {
                let (p_load, supply) = self.joint(l, k, &joint_trig, tau_ext[k], in_air, p_s, dt);
                // the pump follows the highest load pressure of the open valves
                if p_load > max_load {
                    max_load = p_load;
                    max_joint = Some(k);
                }
                flow += supply;
            }
        }
        // the same energy by what the pump pressure was made of: load, margin, the rest
        let e = flow.max(0.0) * dt;
        let load = max_load.min(p_s);
        let margin = h.load_sensing_margin.min(p_s - load);
        self.budget[budget::LOAD] += load * e;
        self.budget[budget::MARGIN] += margin * e;
        self.budget[budget::EXCESS] += (p_s - load - margin) * e;
        self.pump.advance(&h, max_load, flow, dt);
        self.pressure.last_target = Pump::target(&h, max_load);
        self.pressure.sub_steps += 1;
        self.pressure.max_load += max_load;
        self.pressure.max_load_by_joint[max_joint.unwrap_or(3)] += 1;
        let half = self.robot.size / 2.0;
        let mut corner_z = 0.0;
        for c in 0..8 {
            let arm = r * (corner(&half, c) - self.robot.com);
            let f = self.corners[c].force(
                &self.terrain,
                &mut self.ruts,
                &(self.p + arm),
                &(self.v + w_world.cross(&arm)),
            );
            corner_z += f.z;
            contact_sum += f;
            torque += arm.cross(&f);
        }
        force += contact_sum;
        self.contact_sum = contact_sum;
        self.corner_force_z = corner_z;
        // semi-implicit Euler: velocities first, then positions with the new velocities
        self.v += force / self.body_mass * dt;
        let torque_b = r.transpose() * torque;
        let iw = self.robot.inertia * self.w;
        self.w += self.inertia_inv * (torque_b - self.w.cross(&iw)) * dt;
        self.p += self.v * dt;
        self.att *= UnitQuaternion::from_scaled_axis(self.w * dt);
    }

    /// Advances one cycle and returns the state frame that ends it.
    pub fn step(&mut self) -> StateFrame {
        self.valve_loop();
        self.leg_springs();
        let n = self.cfg.substeps.max(1);
        let dt = self.cycle.s() / n as f64;
        for _ in 0..n {
            self.substep(dt);
        }
        self.seq += 1;
        let t = self.cycle.time_s(self.seq);
        self.pressure
            .track(&self.robot.hydraulics, t, self.pump.pressure);
        self.meter();
        self.sense()
    }

    fn meter(&mut self) {
        if self.foot_force[0].norm() > 0.0 {
            self.longest_air = self.longest_air.max(self.air_cycles);
            let swung = self.air_cycles >= self.cycle.cycles(STRIDE_MIN_SWING_S)
                && 2 * self.air_cycles >= self.longest_air;
            if swung {
                if let Some((energy, seq, p)) = self.stride_start {
                    self.stride_energy = self.pump.energy - energy;
                    self.stride_time = self.cycle.time_s(self.seq - seq);
                    self.stride_distance = (self.p - p).xy().norm();
                    self.strides += 1;
                }
                self.stride_start = Some((self.pump.energy, self.seq, self.p));
            }
            self.air_cycles = 0;
        } else {
            self.air_cycles += 1;
        }
    }

    /// The state frame of the current instant (sequence `seq`).
    pub fn sense(&mut self) -> StateFrame {
        let nz = self.cfg.noise.clone();
        let (roll, pitch, yaw) = self.att.euler_angles();
        let r = self.att.to_rotation_matrix();
        let accel = r.transpose() * (self.contact_sum / self.body_mass);
        let mut f = StateFrame {
            seq: self.seq,
            robot_time_ns: self.cycle.time_ns(self.seq),
            ..Default::default()
        };
        let b = self.bias;
        let imu = [
            roll + b[0] + self.gauss(nz.imu_angle),
            pitch + b[1] + self.gauss(nz.imu_angle),
            yaw + b[2] + self.gauss(nz.imu_angle),
            self.w.x + b[3] + self.gauss(nz.gyro),
            self.w.y + b[4] + self.gauss(nz.gyro),
            self.w.z + b[5] + self.gauss(nz.gyro),
            accel.x + self.gauss(nz.accel),
            accel.y + self.gauss(nz.accel),
            accel.z + self.gauss(nz.accel),
        ];
        for (d, s) in f.imu.iter_mut().zip(imu) {
            *d = s as f32;
        }
        f.supply_pressure = (self.pump.pressure + self.gauss(nz.pressure)) as f32;
        f.pump_flow = self.pump.flow as f32;
        for l in 0..LEGS {
            let mut leg = LegFrame::default();
            for k in 0..3 {
                // joint angles as the robot computes them from the displacement sensors
                let c = self.robot.cylinders[k];
                let x = c.position(self.q[l][k]) + self.gauss(nz.cylinder);
                leg.cylinder[k] = x as f32;
                leg.q[k] = c.angle(x + c.length_min) as f32;
            }
            // the foot's load cell, between shin and foot, tared with the foot hanging and
            // the torso level
            let tare = Vector3::new(0.0, 0.0, self.robot.structure.foot_mass * GRAVITY);
            let fb = r.transpose() * self.leg_force[l] + tare;
            for k in 0..3 {
                leg.force[k] = (fb[k] + self.gauss(nz.foot_force)) as f32;
            }
            f.legs[l] = leg;
        }
        f
    }

    fn gauss(&mut self, sigma: f64) -> f64 {
        gauss(&mut self.rng, sigma)
    }

    /// The vision module: obstacles ahead within range and field of view, nearest first, in
    /// the torso frame with seeded position error.
    pub fn detect(&mut self) -> ObstacleFrame {
        let v = self.cfg.vision.clone();
        let r = self.att.to_rotation_matrix();
        let mut found: [(f64, usize); MAX_OBSTACLES] = [(f64::INFINITY, 0); MAX_OBSTACLES];
        let mut count = 0;
        for (i, b) in self.terrain.blocks.iter().enumerate() {
            let c = b.center();
            let ground = self.terrain.plane_height(c.x, c.y);
            let rel = r.transpose() * (Vector3::new(c.x, c.y, ground) - self.p);
            let dist = rel.xy().norm();
            let bearing = rel.y.atan2(rel.x).abs().to_degrees();
            if dist > v.range_m || bearing > v.fov_deg / 2.0 {
                continue;
            }
            // insertion into the nearest MAX_OBSTACLES, no allocation
            let mut j = count.min(MAX_OBSTACLES - 1);
            if count == MAX_OBSTACLES && dist >= found[j].0 {
                continue;
            }
            while j > 0 && found[j - 1].0 > dist {
                found[j] = found[j - 1];
                j -= 1;
            }
            found[j] = (dist, i);
            count = (count + 1).min(MAX_OBSTACLES);
        }
        let mut f = ObstacleFrame {
            seq: self.seq,
            robot_time_ns: self.cycle.time_ns(self.seq),
            count: count as u32,
            ..Default::default()
        };
        for (slot, &(_, i)) in f.obstacles.iter_mut().zip(&found[..count]) {
            let b = self.terrain.blocks[i];
            let c = b.center();
            let ground = self.terrain.plane_height(c.x, c.y);
            let rel = r.transpose() * (Vector3::new(c.x, c.y, ground) - self.p);
            let e = [
                self.gauss(v.error_m),
                self.gauss(v.error_m),
                self.gauss(v.error_m),
            ];
            let size = b.max - b.min;
            *slot = Obstacle {
                class: b.class.code(),
                position: [
                    (rel.x + e[0]) as f32,
                    (rel.y + e[1]) as f32,
                    (rel.z + e[2]) as f32,
                ],
                size: [size.x as f32, size.y as f32, (b.top - ground) as f32],
            };
        }
        f
    }

    /// The ground truth of the current instant, as published on `hexmesh/plant/truth`
    /// (`publish_time_ns` is the publisher's to set).
    pub fn truth(&self) -> GroundTruth {
        let (roll, pitch, yaw) = self.att.euler_angles();
        let r: Rotation3<f64> = self.att.to_rotation_matrix();
        let lowest = geometry::clearance(&self.robot.size, |c| {
            let p = self.p + r * (c - self.robot.com);
            (p.z - self.terrain.height(p.x, p.y)) * self.terrain.normal.z
        });
        let mut t = GroundTruth {
            header: Header {
                seq: self.seq,
                robot_time_ns: self.cycle.time_ns(self.seq),
                publish_time_ns: 0,
            },
            position: self.p.into(),
            velocity: self.v.into(),
            rpy: [roll, pitch, yaw],
            rate: self.w.into(),
            torso_clearance: lowest,
            torso_ground_force: self.corner_force_z,
            torso_contact: (self.corner_force_z > 0.0) as u32,
            supply_pressure: self.pump.pressure,
            pump_flow: self.pump.flow,
            energy: self.pump.energy,
            stride_energy: self.stride_energy,
            strides: self.strides,
            stride_time: self.stride_time,
            stride_distance: self.stride_distance,
            energy_budget: self.budget,
            ..Default::default()
        };
        let mut surface = [Vector3::zeros(); LEGS];
        for l in 0..LEGS {
            let pf = self.foot[l].0;
            t.foot_force[l] = self.foot_force[l].into();
            t.foot_pos[l] = pf.into();
            let contact = self.foot_force[l].norm() > 0.0;
            t.contact_mask |= (contact as u32) << l;
            t.sinkage[l] = if contact { self.feet[l].depth } else { 0.0 };
            surface[l] = Vector3::new(pf.x, pf.y, self.terrain.height(pf.x, pf.y));
        }
        // eq. 4-5 applied to the ground under the feet; flat when they are collinear
        let plane = geometry::plane::fit(&surface).unwrap_or(geometry::Plane {
            a: [0.0; 3],
            residual: 0.0,
        });
        t.plane = plane.a;
        (t.slope_pitch, t.slope_roll) = plane.slope();
        t
    }
}

/// A normal draw of standard deviation `sigma` (Box-Muller; two uniforms per sample, so the
/// stream is fixed per frame).
pub fn gauss(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    sigma * (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests;
