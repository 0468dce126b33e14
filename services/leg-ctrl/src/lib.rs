//! One leg worker's logic. The planner's foot setpoint X_r is corrected along z by the
//! impedance outer loop (eq. 24) from the force error, then turned into joint targets by the
//! leg's inverse kinematics; the plant's joint servos are the inner position loop.
//! Phase-aware: swing relaxes the correction, support and transition track the force.

pub mod impedance;

pub use impedance::Impedance;

use hexmesh_config::LegCtrlConfig;
use hexmesh_robot::Leg;
use ipc_types::{phase, Header, LegCommand, LegSetpoint, RobotState};
use nalgebra::Vector3;

pub const DT: f64 = 0.001;
/// Time constant of the correction's return to zero in swing, s.
pub const SWING_RELAX_S: f64 = 0.1;

/// Running tracking statistics of one leg, scored in the support phase only.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct LegStats {
    pub cycles: u64,
    pub support_cycles: u64,
    pub force_err_sq_sum: f64,
    pub max_abs_force_err: f64,
    pub stale_setpoints: u64,
    pub missing_setpoints: u64,
    pub ik_failures: u64,
}

pub struct LegController {
    leg: Leg,
    index: u32,
    imp: Impedance,
    last_q: Option<[f64; 3]>,
    stats: LegStats,
}

/// What one step consumes: this cycle's state and the setpoint meant for it (if any).
pub struct LegInputs<'a> {
    pub state: &'a RobotState,
    pub setpoint: Option<&'a LegSetpoint>,
    /// The setpoint is older than the cycle it is used for.
    pub stale: bool,
}

impl LegController {
    pub fn new(cfg: &LegCtrlConfig, leg: Leg, index: u32) -> Self {
        LegController {
            leg,
            index,
            imp: Impedance::new(cfg.m_d, cfg.b_d, cfg.k_d, cfg.max_correction),
            last_q: None,
            stats: LegStats::default(),
        }
    }

    pub fn step(&mut self, inp: &LegInputs) -> LegCommand {
        let me = &inp.state.legs[self.index as usize];
        let measured = me.foot_force;
        self.stats.cycles += 1;
        if inp.stale {
            self.stats.stale_setpoints += 1;
        }
        let mut cmd = LegCommand {
            header: Header {
                seq: inp.state.header.seq,
                robot_time_ns: inp.state.header.robot_time_ns,
                publish_time_ns: 0,
            },
            force_measured: measured,
            leg: self.index,
            phase: phase::HOLD,
            ..Default::default()
        };
        let Some(sp) = inp.setpoint.filter(|s| s.phase != phase::HOLD) else {
            self.stats.missing_setpoints += 1;
            let q = *self.last_q.get_or_insert(me.q);
            cmd.q_target = q;
            return cmd;
        };
        let c = match sp.phase {
            phase::SWING => self.imp.relax(SWING_RELAX_S, DT),
            _ => self.imp.step(sp.force_desired - measured, DT),
        };
        if sp.phase == phase::SUPPORT {
            let e = sp.force_desired - measured;
            self.stats.support_cycles += 1;
            self.stats.force_err_sq_sum += e * e;
            self.stats.max_abs_force_err = self.stats.max_abs_force_err.max(e.abs());
        }
        let foot = Vector3::from(sp.foot_pos) - Vector3::new(0.0, 0.0, c);
        let q = match self.leg.ik(&foot) {
            Ok(mut q) => {
                self.leg.clamp(&mut q);
                q
            }
            Err(_) => {
                self.stats.ik_failures += 1;
                self.last_q.unwrap_or(me.q)
            }
        };
        self.last_q = Some(q);
        cmd.q_target = q;
        cmd.correction_z = c;
        cmd.force_desired = sp.force_desired;
        cmd.setpoint_seq = sp.header.seq;
        cmd.phase = sp.phase;
        cmd
    }

    pub fn stats(&self) -> &LegStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::{RobotModel, DEFAULT_ROBOT_TOML};

    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    fn cfg() -> LegCtrlConfig {
        LegCtrlConfig {
            m_d: 100.0,
            b_d: 3e4,
            k_d: 1e4,
            max_correction: 0.15,
            lockstep_plan_timeout_ms: 100,
        }
    }

    fn setup() -> (LegController, RobotState, LegSetpoint) {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let leg = robot.legs[2];
        let foot = Vector3::new(-1.8, 1.4, -0.4);
        let mut state = RobotState::default();
        state.legs[2].q = leg.ik(&foot).unwrap();
        let sp = LegSetpoint {
            foot_pos: foot.into(),
            force_desired: 6000.0,
            phase: phase::SUPPORT,
            leg: 2,
            ..Default::default()
        };
        (LegController::new(&cfg(), leg, 2), state, sp)
    }

    #[test]
    fn too_little_force_pushes_the_foot_down() {
        let (mut ctrl, mut state, sp) = setup();
        state.legs[2].foot_force = 3000.0;
        let mut cmd = LegCommand::default();
        for n in 0..200 {
            state.header.seq = n;
            cmd = ctrl.step(&LegInputs {
                state: &state,
                setpoint: Some(&sp),
                stale: false,
            });
        }
        assert!(cmd.correction_z > 0.0);
        let leg = ctrl.leg;
        assert!(leg.fk(&cmd.q_target).z < -0.4);
        assert!(ctrl.stats().force_err_sq_sum > 0.0);
    }

    #[test]
    fn no_setpoint_holds_the_measured_joints() {
        let (mut ctrl, state, _) = setup();
        let cmd = ctrl.step(&LegInputs {
            state: &state,
            setpoint: None,
            stale: false,
        });
        assert_eq!(cmd.q_target, state.legs[2].q);
        assert_eq!(cmd.phase, phase::HOLD);
    }

    #[test]
    fn a_step_allocates_nothing() {
        let (mut ctrl, mut state, sp) = setup();
        let (n, ()) = alloc_count::count(|| {
            for i in 0..10_000u64 {
                state.header.seq = i;
                state.legs[2].foot_force = (i % 100) as f64 * 100.0;
                let c = ctrl.step(&LegInputs {
                    state: &state,
                    setpoint: Some(&sp),
                    stale: false,
                });
                std::hint::black_box(c);
            }
        });
        assert_eq!(n, 0);
    }
}
