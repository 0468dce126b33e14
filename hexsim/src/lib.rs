//! The plant: a rigid torso (full inertia, semi-implicit integration with sub-steps) on six
//! massless legs whose joints follow first-order position servos, with compliant feet on flat
//! ground (spring-damper normal force, stick-slip Coulomb friction) and gravity. The torso box
//! has contact points at its corners, so it can rest on the ground before it stands up.
//! Sensors carry seeded Gaussian noise. Deterministic: same seed and commands, same frames.

use hexmesh_config::PlantConfig;
use hexmesh_protocol::{CommandFrame, StateFrame, LEGS};
use hexmesh_robot::{RobotModel, GRAVITY};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const CYCLE_S: f64 = 0.001;
pub const CYCLE_NS: u64 = 1_000_000;

/// A compliant point contact on flat ground z = 0 with a tangential stick anchor.
#[derive(Debug, Clone, Copy, Default)]
struct Contact {
    anchor: Option<Vector2<f64>>,
}

impl Contact {
    fn force(
        &mut self,
        g: &hexmesh_config::GroundConfig,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
    ) -> Vector3<f64> {
        let pen = -p.z;
        if pen <= 0.0 {
            self.anchor = None;
            return Vector3::zeros();
        }
        let fn_ = (g.stiffness * pen - g.damping * v.z).max(0.0);
        let xy = Vector2::new(p.x, p.y);
        let anchor = *self.anchor.get_or_insert(xy);
        let mut ft =
            -g.tangential_stiffness * (xy - anchor) - g.tangential_damping * Vector2::new(v.x, v.y);
        let limit = g.friction * fn_;
        let n = ft.norm();
        if n > limit {
            // slip: Coulomb limit, anchor follows the foot
            ft *= if n > 0.0 { limit / n } else { 0.0 };
            self.anchor = Some(xy + ft / g.tangential_stiffness);
        }
        Vector3::new(ft.x, ft.y, fn_)
    }
}

/// Ground truth of the plant, for scoring and summaries.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Truth {
    pub position: [f64; 3],
    pub rpy: [f64; 3],
    pub foot_force: [[f64; 3]; LEGS],
    pub foot_pos: [[f64; 3]; LEGS],
    /// Lowest torso corner above the ground, m (negative: torso in the ground).
    pub torso_clearance: f64,
    /// Vertical force carried by the torso corners (resting on the ground), N.
    pub torso_ground_force: f64,
}

pub struct Plant {
    cfg: PlantConfig,
    robot: RobotModel,
    rng: ChaCha8Rng,
    inertia_inv: Matrix3<f64>,
    // torso state: COM position and velocity (world), attitude, body angular rate
    p: Vector3<f64>,
    v: Vector3<f64>,
    att: UnitQuaternion<f64>,
    w: Vector3<f64>,
    q: [[f64; 3]; LEGS],
    q_cmd: [[f64; 3]; LEGS],
    feet: [Contact; LEGS],
    corners: [Contact; 8],
    foot_force: [Vector3<f64>; LEGS],
    contact_sum: Vector3<f64>,
    seq: u64,
}

impl Plant {
    /// The robot resting on its torso, feet on the ground at the stance positions.
    pub fn new(cfg: PlantConfig, robot: RobotModel, seed: u64) -> Self {
        let rest = robot.size.z / 2.0;
        let q = core::array::from_fn(|i| {
            let s = robot.stance[i];
            let foot = Vector3::new(s[0], s[1], -rest);
            robot.legs[i]
                .ik(&(foot))
                .expect("stance reachable at rest height")
        });
        let inertia_inv = robot.inertia.try_inverse().expect("positive inertia");
        Plant {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            inertia_inv,
            p: Vector3::new(0.0, 0.0, rest) + robot.com,
            v: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            w: Vector3::zeros(),
            q,
            q_cmd: q,
            feet: Default::default(),
            corners: Default::default(),
            foot_force: [Vector3::zeros(); LEGS],
            contact_sum: Vector3::zeros(),
            seq: 0,
            robot,
        }
    }

    /// Joint targets for the next cycles; non-finite targets are ignored (held).
    pub fn apply(&mut self, cmd: &CommandFrame) {
        for (l, leg) in cmd.legs.iter().enumerate() {
            if leg.iter().all(|v| v.is_finite()) {
                let mut t = [leg[0] as f64, leg[1] as f64, leg[2] as f64];
                self.robot.legs[l].clamp(&mut t);
                self.q_cmd[l] = t;
            }
        }
    }

    fn substep(&mut self, dt: f64) {
        let r = self.att.to_rotation_matrix();
        let w_world = r * self.w;
        let mut force = Vector3::new(0.0, 0.0, -self.robot.mass * GRAVITY);
        let mut torque = Vector3::zeros();
        let mut contact_sum = Vector3::zeros();
        let tau = self.cfg.servo_tau_s;
        for l in 0..LEGS {
            let leg = &self.robot.legs[l];
            // first-order joint servo with a rate limit
            let qd: [f64; 3] = core::array::from_fn(|k| {
                ((self.q_cmd[l][k] - self.q[l][k]) / tau)
                    .clamp(-leg.q_rate_max[k], leg.q_rate_max[k])
            });
            for (q, rate) in self.q[l].iter_mut().zip(qd) {
                *q += rate * dt;
            }
            let arm = r * (leg.fk(&self.q[l]) - self.robot.com);
            let pf = self.p + arm;
            let vf =
                self.v + w_world.cross(&arm) + r * (leg.jacobian(&self.q[l]) * Vector3::from(qd));
            let f = self.feet[l].force(&self.cfg.ground, &pf, &vf);
            self.foot_force[l] = f;
            contact_sum += f;
            torque += arm.cross(&f);
        }
        let half = self.robot.size / 2.0;
        for c in 0..8 {
            let corner = Vector3::new(
                if c & 1 == 0 { half.x } else { -half.x },
                if c & 2 == 0 { half.y } else { -half.y },
                if c & 4 == 0 { half.z } else { -half.z },
            );
            let arm = r * (corner - self.robot.com);
            let f = self.corners[c].force(
                &self.cfg.ground,
                &(self.p + arm),
                &(self.v + w_world.cross(&arm)),
            );
            contact_sum += f;
            torque += arm.cross(&f);
        }
        force += contact_sum;
        self.contact_sum = contact_sum;
        // semi-implicit Euler: velocities first, then positions with the new velocities
        self.v += force / self.robot.mass * dt;
        let torque_b = r.transpose() * torque;
        let iw = self.robot.inertia * self.w;
        self.w += self.inertia_inv * (torque_b - self.w.cross(&iw)) * dt;
        self.p += self.v * dt;
        self.att *= UnitQuaternion::from_scaled_axis(self.w * dt);
    }

    /// Advances one 1 ms cycle and returns the state frame that ends it.
    pub fn step(&mut self) -> StateFrame {
        let n = self.cfg.substeps.max(1);
        let dt = CYCLE_S / n as f64;
        for _ in 0..n {
            self.substep(dt);
        }
        self.seq += 1;
        self.sense()
    }

    /// The state frame of the current instant (sequence `seq`).
    pub fn sense(&mut self) -> StateFrame {
        let nz = self.cfg.noise.clone();
        let (roll, pitch, yaw) = self.att.euler_angles();
        let r = self.att.to_rotation_matrix();
        let accel = r.transpose() * (self.contact_sum / self.robot.mass);
        let mut f = StateFrame {
            seq: self.seq,
            robot_time_ns: self.seq * CYCLE_NS,
            ..Default::default()
        };
        let imu = [
            roll + self.gauss(nz.imu_angle),
            pitch + self.gauss(nz.imu_angle),
            yaw + self.gauss(nz.imu_angle),
            self.w.x + self.gauss(nz.gyro),
            self.w.y + self.gauss(nz.gyro),
            self.w.z + self.gauss(nz.gyro),
            accel.x + self.gauss(nz.accel),
            accel.y + self.gauss(nz.accel),
            accel.z + self.gauss(nz.accel),
        ];
        for (d, s) in f.imu.iter_mut().zip(imu) {
            *d = s as f32;
        }
        for l in 0..LEGS {
            let q = self.q[l];
            let mut leg = [0f32; 4];
            for (d, q) in leg.iter_mut().zip(q) {
                *d = (q + self.gauss(nz.joint)) as f32;
            }
            leg[3] = (self.foot_force[l].z + self.gauss(nz.foot_force)) as f32;
            f.legs[l] = leg;
        }
        f
    }

    fn gauss(&mut self, sigma: f64) -> f64 {
        // Box-Muller; consumes two uniforms per sample so the stream is fixed per frame
        let u1: f64 = self.rng.random::<f64>().max(1e-300);
        let u2: f64 = self.rng.random::<f64>();
        sigma * (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    pub fn truth(&self) -> Truth {
        let (roll, pitch, yaw) = self.att.euler_angles();
        let r: Rotation3<f64> = self.att.to_rotation_matrix();
        let half = self.robot.size / 2.0;
        let mut lowest = f64::INFINITY;
        for c in 0..8 {
            let corner = Vector3::new(
                if c & 1 == 0 { half.x } else { -half.x },
                if c & 2 == 0 { half.y } else { -half.y },
                -half.z,
            );
            lowest = lowest.min((self.p + r * (corner - self.robot.com)).z);
        }
        let mut t = Truth {
            position: self.p.into(),
            rpy: [roll, pitch, yaw],
            torso_clearance: lowest,
            torso_ground_force: self.contact_sum.z
                - self.foot_force.iter().map(|f| f.z).sum::<f64>(),
            ..Default::default()
        };
        for l in 0..LEGS {
            t.foot_force[l] = self.foot_force[l].into();
            t.foot_pos[l] =
                (self.p + r * (self.robot.legs[l].fk(&self.q[l]) - self.robot.com)).into();
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_config::{GroundConfig, NoiseConfig};

    pub fn config() -> PlantConfig {
        PlantConfig {
            bind: "127.0.0.1:0".into(),
            host: "127.0.0.1:0".into(),
            lockstep_timeout_ms: 100,
            substeps: 10,
            servo_tau_s: 0.02,
            ground: GroundConfig {
                stiffness: 2e6,
                damping: 3e4,
                tangential_stiffness: 1e6,
                tangential_damping: 2e4,
                friction: 0.6,
            },
            noise: NoiseConfig {
                imu_angle: 5e-4,
                gyro: 2e-3,
                accel: 0.02,
                joint: 1e-4,
                foot_force: 20.0,
            },
        }
    }

    fn robot() -> RobotModel {
        RobotModel::from_str("robot.toml", hexmesh_robot::DEFAULT_ROBOT_TOML).unwrap()
    }

    fn stand_command(plant: &Plant, height: f64) -> CommandFrame {
        let mut c = CommandFrame::default();
        for l in 0..LEGS {
            let s = plant.robot.stance[l];
            let q = plant.robot.legs[l]
                .ik(&Vector3::new(s[0], s[1], -height))
                .unwrap();
            c.legs[l] = [q[0] as f32, q[1] as f32, q[2] as f32];
        }
        c
    }

    #[test]
    fn resting_torso_carries_the_weight() {
        let mut p = Plant::new(config(), robot(), 1);
        for _ in 0..2000 {
            p.step();
        }
        let t = p.truth();
        let total: f64 = t.torso_ground_force + t.foot_force.iter().map(|f| f[2]).sum::<f64>();
        assert!((total / p.robot.weight() - 1.0).abs() < 0.005, "{total}");
    }

    #[test]
    fn standing_up_lifts_the_torso_onto_the_feet() {
        let mut p = Plant::new(config(), robot(), 1);
        let cmd = stand_command(&p, 0.4);
        p.apply(&cmd);
        for _ in 0..4000 {
            p.step();
        }
        let t = p.truth();
        assert!((t.position[2] - 0.4).abs() < 0.02, "{:?}", t.position);
        assert!(t.torso_ground_force.abs() < 1.0);
        let feet: f64 = t.foot_force.iter().map(|f| f[2]).sum();
        assert!((feet / p.robot.weight() - 1.0).abs() < 0.005, "{feet}");
        assert!(t.rpy[0].abs() < 0.01 && t.rpy[1].abs() < 0.01);
    }

    #[test]
    fn same_seed_same_frames() {
        let run = |seed| {
            let mut p = Plant::new(config(), robot(), seed);
            let cmd = stand_command(&p, 0.3);
            p.apply(&cmd);
            (0..300).map(|_| p.step()).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }
}
