//! One leg worker's logic. The planner's foot setpoint X_r is corrected along z by the force
//! outer loop (`position`, `ic` eq. 24, `ad` eq. 32-33, `af` eq. 38-39) from the force error,
//! turned into joint targets by the leg's inverse kinematics, and refined per joint by the
//! inner loop (PD plus a feedback-error-learning network, eq. 19-23) before they go to the
//! robot's valve loop.
//! Phase-aware: swing relaxes the correction and freezes the adaptation, touch-down resets it,
//! transition and support track the force.

pub mod fel;
pub mod fuzzy;
pub mod impedance;
pub mod schedule;

pub use fel::Fel;
pub use impedance::Impedance;
pub use schedule::{ContactStiffness, Schedule};

use hexmesh_config::{ForceMethod, LegCtrlConfig};
use hexmesh_cycle::Input;
use hexmesh_robot::{Cycle, Leg, LEGS, LEG_NAMES};
use ipc_types::{phase, plan_owed, Header, LegCommand, LegSetpoint, RobotState};
use nalgebra::Vector3;

/// Time constant of the correction's return to zero in swing, s.
pub const SWING_RELAX_S: f64 = 0.1;
/// A swing foot carrying less than this is off the ground, N (ten times the foot force
/// sensor's noise). Until a lifted foot first gets there it keeps its correction and rises
/// with the plan. The inner loop acts only below it: faded in at lift-off while the foot
/// still touched, the network's learned swing correction pressed it back into the ground.
pub const SWING_FREE_N: f64 = 200.0;

/// Length of a bin of the inner loop's history, s.
pub const BIN_S: f64 = 5.0;
/// Bins kept (160 s).
pub const BINS: usize = 32;

/// Running tracking statistics of one leg, force scored in the support phase only.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct LegStats {
    pub cycles: u64,
    pub support_cycles: u64,
    pub force_err_sq_sum: f64,
    pub max_abs_force_err: f64,
    pub stale_setpoints: u64,
    pub missing_setpoints: u64,
    pub ik_failures: u64,
    /// Cycles whose joint targets lay past a joint's range and were clamped to it: the plan
    /// asked the foot where this leg cannot put it.
    #[serde(default)]
    pub limit_cycles: u64,
    /// Support cycles the foot yielded at the friction cone, and its largest yield, m.
    #[serde(default)]
    pub slip_cycles: u64,
    #[serde(default)]
    pub max_slip_m: f64,
    /// Per 5 s bin of the run, over its swing cycles: mean |u_f| (PD), mean |u_n| (network)
    /// and RMS joint error, rad, summed over the three joints.
    #[serde(with = "bins")]
    pub pd_mean: [f64; BINS],
    #[serde(with = "bins")]
    pub nn_mean: [f64; BINS],
    #[serde(with = "bins")]
    pub joint_err_rms: [f64; BINS],
}

mod bins {
    use super::BINS;
    pub fn serialize<S: serde::Serializer>(v: &[f64; BINS], s: S) -> Result<S::Ok, S::Error> {
        // only the bins the run reached
        let n = v.iter().rposition(|x| *x != 0.0).map_or(0, |i| i + 1);
        serde::Serialize::serialize(&v[..n], s)
    }
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; BINS], D::Error> {
        let v: Vec<f64> = serde::Deserialize::deserialize(d)?;
        if v.len() > BINS {
            return Err(serde::de::Error::invalid_length(
                v.len(),
                &"at most 32 bins",
            ));
        }
        let mut out = [0.0; BINS];
        out[..v.len()].copy_from_slice(&v);
        Ok(out)
    }
}

/// A leg worker's statistics file (`leg-ctrl-<leg>-<pid>.json`).
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    #[serde(flatten)]
    pub leg: LegStats,
    #[serde(flatten)]
    pub steady: hexmesh_cycle::SteadyStats,
}

pub struct LegController {
    leg: Leg,
    /// Every leg's kinematics: the other feet give the ground the foot's height is taken on.
    legs: [Leg; LEGS],
    index: u32,
    /// The control cycle, s.
    dt: f64,
    /// Cycles per history bin.
    bin_cycles: u64,
    imp: Impedance,
    inner: Option<[Fel; 3]>,
    last_q: Option<[f64; 3]>,
    last_phase: u32,
    stats: LegStats,
    /// Sums of the current bin: |u_f|, |u_n|, joint error^2, swing cycles.
    bin: [f64; 4],
    inner_gain: f64,
    /// The inner loop acts in transition and support too.
    inner_in_contact: bool,
    slip: Option<hexmesh_config::SlipConfig>,
    /// The support foot's horizontal yield (torso x, y), m.
    yield_xy: [f64; 2],
    /// Lifted off and still carrying load.
    lifting: bool,
    /// The foot's contact stiffness and the damping scheduled on it (`[leg_ctrl.schedule]`).
    schedule: Option<(ContactStiffness, Schedule)>,
}

/// Fade time of the inner loop's correction at touch-down and lift-off, s.
pub const INNER_FADE_S: f64 = 0.05;

/// What one step consumes: this cycle's state and the setpoint meant for it (if any).
pub struct LegInputs<'a> {
    pub state: &'a RobotState,
    pub setpoint: Option<&'a LegSetpoint>,
    /// The setpoint is older than the cycle it is used for.
    pub stale: bool,
}

/// The setpoint a worker at cycle `n` steps on, from what it found for `n`, and whether it is
/// stale: an older one is flagged stale once one is owed ([`plan_owed`]); none, none.
pub fn take_setpoint(n: u64, found: Input<LegSetpoint>) -> (Option<LegSetpoint>, bool) {
    match found {
        Input::Exact(s) => (Some(s), false),
        Input::Stale(s) => (Some(s), plan_owed(n)),
        Input::Missing => (None, false),
    }
}

impl LegController {
    /// The controller of leg `index` of `legs`, stepping once a `cycle`; `seed` seeds the
    /// inner loop's networks.
    pub fn new(
        cfg: &LegCtrlConfig,
        cycle: Cycle,
        legs: &[Leg; LEGS],
        index: u32,
        seed: u64,
    ) -> Self {
        let leg = legs[index as usize];
        let method = cfg.method_of(LEG_NAMES[index as usize]);
        let i = &cfg.inner;
        let dt = cycle.s();
        let schedule = cfg.schedule.filter(|s| s.enabled).map(|sc| {
            let (k_d, g) = match method {
                ForceMethod::Ad | ForceMethod::Af => (0.0, cfg.zeta / dt),
                _ => (cfg.k_d, 0.0),
            };
            (
                ContactStiffness::new(sc.window_s, sc.min_travel_m, sc.min_force_n, dt),
                Schedule::new(sc, cfg.m_d, k_d, g, cfg.b_d, dt),
            )
        });
        let base = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (index as u64) << 8;
        LegController {
            leg,
            legs: *legs,
            index,
            dt,
            bin_cycles: cycle.cycles(BIN_S),
            imp: Impedance::new(
                method,
                cfg.m_d,
                cfg.b_d,
                cfg.k_d,
                cfg.zeta,
                cfg.max_correction,
                cfg.fuzzy.clone(),
            ),
            inner: i
                .enabled
                .then(|| core::array::from_fn(|k| Fel::new(i, base + k as u64))),
            last_q: None,
            last_phase: phase::HOLD,
            stats: LegStats::default(),
            bin: [0.0; 4],
            inner_gain: 0.0,
            inner_in_contact: i.enabled && i.in_contact,
            slip: cfg.slip.clone(),
            yield_xy: [0.0; 2],
            lifting: false,
            schedule,
        }
    }

    pub fn method(&self) -> ForceMethod {
        self.imp.method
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
        let down = matches!(sp.phase, phase::TRANSITION | phase::SUPPORT);
        if down && self.last_phase == phase::SWING {
            self.imp.touch_down();
            if let Some((est, sched)) = &mut self.schedule {
                est.reset();
                sched.touch_down();
            }
        }
        // lift-off: the foot leaves the ground once it has handed over its load
        if sp.phase == phase::SWING && self.last_phase != phase::SWING {
            self.lifting = true;
        }
        if sp.phase != phase::SWING || measured < SWING_FREE_N {
            self.lifting = false;
        }
        self.last_phase = sp.phase;
        let e_f = sp.force_desired - measured;
        self.schedule_damping(sp, inp.state, &mut cmd);
        let c = match sp.phase {
            phase::SWING => self.imp.relax(
                SWING_RELAX_S,
                self.dt,
                sp.foot_vel[2] * self.dt,
                self.lifting,
            ),
            _ => self.imp.step(e_f, self.dt),
        };
        if sp.phase == phase::SUPPORT {
            let e = sp.force_desired - measured;
            self.stats.support_cycles += 1;
            self.stats.force_err_sq_sum += e * e;
            self.stats.max_abs_force_err = self.stats.max_abs_force_err.max(e.abs());
        }
        self.yield_at_the_cone(
            sp.phase,
            &me.foot_force_xyz,
            sp.foot_vel[2] * self.dt,
            inp.state,
        );
        let [yx, yy] = self.yield_xy;
        let foot = Vector3::from(sp.foot_pos) + Vector3::new(yx, yy, -c);
        let q = match self.leg.ik(&foot) {
            Ok(mut q) => {
                if !self.leg.in_range(&q) {
                    self.stats.limit_cycles += 1;
                    self.leg.clamp(&mut q);
                }
                q
            }
            Err(_) => {
                self.stats.ik_failures += 1;
                self.last_q.unwrap_or(me.q)
            }
        };
        // the inner loop acts in free motion; in contact the joint error is the ground's,
        // which the force loop answers (learning there would wind up against it), so its
        // correction fades out after touch-down and back in once the foot is off the ground
        let free = sp.phase == phase::SWING && measured < SWING_FREE_N;
        // `in_contact`: the paper's, under the impedance in every phase
        let acts = free || (self.inner_in_contact && down);
        let target = self.inner_loop(q, me.q, free, acts, &mut cmd);
        let n = self.stats.cycles;
        if n.is_multiple_of(self.bin_cycles) {
            let b = (n / self.bin_cycles) as usize;
            if (1..=BINS).contains(&b) && self.bin[3] > 0.0 {
                let m = self.bin[3];
                self.stats.pd_mean[b - 1] = self.bin[0] / m;
                self.stats.nn_mean[b - 1] = self.bin[1] / m;
                self.stats.joint_err_rms[b - 1] = (self.bin[2] / m).sqrt();
            }
            self.bin = [0.0; 4];
        }
        self.last_q = Some(q);
        cmd.q_target = target;
        cmd.correction_z = c;
        cmd.force_error = e_f;
        cmd.damping = self.imp.damping();
        cmd.gamma = self.imp.gamma();
        cmd.method = self.imp.method as u32;
        cmd.force_desired = sp.force_desired;
        cmd.setpoint_seq = sp.header.seq;
        cmd.phase = sp.phase;
        cmd
    }

    /// `[leg_ctrl.schedule]`: eq. 26's k_e from this cycle's force and height while the foot
    /// loads, the base damping and its bound set on it.
    fn schedule_damping(&mut self, sp: &LegSetpoint, state: &RobotState, cmd: &mut LegCommand) {
        let Some((est, sched)) = &mut self.schedule else {
            return;
        };
        let measured = state.legs[self.index as usize].foot_force;
        // the others taken on the stiffest ground: on softer ground under them k_e comes
        // out low by up to their share of the load change
        let k_others = sched.touchdown_k_e();
        let loading = sp.phase == phase::TRANSITION && measured >= est.min_force();
        let rel = loading
            .then(|| height_over_the_others(&self.legs, self.index as usize, state, k_others))
            .flatten();
        let k = match rel {
            Some(z) => est.update(z, measured),
            None => est.k_e(),
        };
        let (b0, bound) = sched.step(k);
        self.imp.set_base(b0, bound);
        cmd.stiffness = est.k_e().unwrap_or(0.0);
        cmd.damping_bound = bound;
    }

    /// The foot's yield at the friction cone: in contact, a tangential force past the margin
    /// moves the target along it (the ground pushes the foot that way; the leg stops pushing
    /// back), bounded per stance. In swing the yield is kept while the foot still touches,
    /// then fades like the correction, by at most half the plan's `rise` (m this cycle): a
    /// foot just off a slope is not swept back along it.
    /// The inner loop's joint targets for the impedance's `q` (eq. 19 per joint on the
    /// measured `q_m`), faded in while it `acts`; its statistics count free motion only.
    fn inner_loop(
        &mut self,
        q: [f64; 3],
        q_m: [f64; 3],
        free: bool,
        acts: bool,
        cmd: &mut LegCommand,
    ) -> [f64; 3] {
        let mut target = q;
        let Some(inner) = &mut self.inner else {
            return target;
        };
        let goal = if acts { 1.0 } else { 0.0 };
        self.inner_gain += (goal - self.inner_gain) * (self.dt / INNER_FADE_S);
        let learn = acts && self.inner_gain > 0.9;
        let mut err_sq = 0.0;
        for k in 0..3 {
            let u = inner[k].step(q[k], q_m[k], self.dt, learn);
            target[k] = q[k] + self.inner_gain * u;
            cmd.u_pd[k] = self.inner_gain * inner[k].u_f;
            cmd.u_nn[k] = self.inner_gain * inner[k].u_n;
            if free {
                self.bin[0] += inner[k].u_f.abs();
                self.bin[1] += inner[k].u_n.abs();
                err_sq += (q[k] - q_m[k]).powi(2);
            }
        }
        if free {
            self.bin[2] += err_sq;
            self.bin[3] += 1.0;
        }
        self.leg.clamp(&mut target);
        target
    }

    fn yield_at_the_cone(&mut self, ph: u32, f: &[f64; 3], rise: f64, state: &RobotState) {
        let Some(sl) = &self.slip else {
            return;
        };
        if ph == phase::SWING {
            let n = self.yield_xy[0].hypot(self.yield_xy[1]);
            if self.lifting || n == 0.0 {
                return;
            }
            let back = (n * (self.dt / SWING_RELAX_S).min(1.0)).min(0.5 * rise.max(0.0));
            let k = (n - back) / n;
            self.yield_xy = self.yield_xy.map(|v| v * k);
            return;
        }
        // a foot under SWING_FREE_N carries nothing to yield for: its reading is the
        // sensor's noise, which would walk the target along the ground
        let f_t = f[0].hypot(f[1]);
        // the feet's common ratio only where it can decide
        let mut ratio = sl.margin * sl.mu_min;
        if sl.common > 0.0 {
            ratio = ratio.max(sl.common * common_ratio(state));
        }
        let excess = f_t - ratio * f[2].max(0.0);
        if f[2] < SWING_FREE_N || excess <= 0.0 || !excess.is_finite() {
            return;
        }
        let step = excess / sl.damping * self.dt / f_t;
        let mut y = [
            self.yield_xy[0] + f[0] * step,
            self.yield_xy[1] + f[1] * step,
        ];
        let n = y[0].hypot(y[1]);
        if n > sl.max_m {
            y = y.map(|v| v * sl.max_m / n);
        }
        self.yield_xy = y;
        self.stats.slip_cycles += 1;
        self.stats.max_slip_m = self.stats.max_slip_m.max(n.min(sl.max_m));
    }

    pub fn stats(&self) -> &LegStats {
        &self.stats
    }
}

/// A foot carrying less than this does not hold the plane the others' heights give, N.
pub const PLANE_FOOT_N: f64 = 1000.0;

/// The support feet's common friction ratio |sum F_t| / sum F_n (torso frame) over the feet
/// carrying [`PLANE_FOOT_N`] or more: the share of the load that the slope asks of every
/// foot alike (the feet's squeeze on one another cancels); 0 with fewer than two.
pub fn common_ratio(state: &RobotState) -> f64 {
    let (mut t, mut n, mut k) = ([0.0; 2], 0.0, 0);
    for s in &state.legs {
        let f = s.foot_force_xyz;
        if f[2] >= PLANE_FOOT_N && f.iter().all(|v| v.is_finite()) {
            t[0] += f[0];
            t[1] += f[1];
            n += f[2];
            k += 1;
        }
    }
    if k < 2 {
        0.0
    } else {
        t[0].hypot(t[1]) / n
    }
}

/// Foot `me`'s height (torso frame) above the plane through the other feet that carry at
/// least [`PLANE_FOOT_N`], with the others' own compression taken out at stiffness `k_others`,
/// m; `None` with fewer than three of them.
///
/// The torso's heave, pitch and roll move every foot alike and drop out. The others give up
/// the load this foot takes, and rise as they do by dF / k_others: that rise is added back
/// (the plane of the others' forces over `k_others` is taken off), so what is left is this foot's own
/// sinking and its leg's deflection.
pub fn height_over_the_others(
    legs: &[Leg; LEGS],
    me: usize,
    state: &RobotState,
    k_others: f64,
) -> Option<f64> {
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut rz = Vector3::<f64>::zeros();
    let mut rf = Vector3::<f64>::zeros();
    let mut n = 0;
    for (l, leg) in legs.iter().enumerate() {
        let s = &state.legs[l];
        if l == me || s.foot_force.is_nan() || s.foot_force < PLANE_FOOT_N {
            continue;
        }
        let p = leg.fk(&s.q);
        let row = Vector3::new(1.0, p.x, p.y);
        a += row * row.transpose();
        rz += row * p.z;
        rf += row * s.foot_force;
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let lu = a.lu();
    let (pz, pf) = (lu.solve(&rz)?, lu.solve(&rf)?); // z = p0 + p1 x + p2 y
    let p = legs[me].fk(&state.legs[me].q);
    let at = Vector3::new(1.0, p.x, p.y);
    Some(p.z - pz.dot(&at) - pf.dot(&at) / k_others)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::{RobotModel, DEFAULT_ROBOT_TOML};

    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    /// Exact is on time; an older setpoint is stale once one is owed (from PLAN_LEAD on), not
    /// before; none is none.
    #[test]
    fn a_setpoint_is_stale_only_once_one_is_owed() {
        let mut sp = LegSetpoint::default();
        sp.header.seq = 7;
        let lead = ipc_types::PLAN_LEAD;
        assert_eq!(take_setpoint(9, Input::Exact(sp)), (Some(sp), false));
        assert_eq!(take_setpoint(9, Input::Stale(sp)), (Some(sp), true));
        assert_eq!(take_setpoint(lead, Input::Stale(sp)), (Some(sp), true));
        assert_eq!(take_setpoint(lead - 1, Input::Stale(sp)), (Some(sp), false));
        assert_eq!(take_setpoint(9, Input::Missing), (None, false));
    }

    fn cfg() -> LegCtrlConfig {
        LegCtrlConfig {
            m_d: 100.0,
            b_d: 3e4,
            k_d: 1e4,
            max_correction: 0.15,
            lockstep_plan_timeout_ms: 100,
            method: ForceMethod::Af,
            methods: Default::default(),
            zeta: 0.01,
            fuzzy: Default::default(),
            inner: Default::default(),
            slip: None,
            schedule: None,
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
        (
            LegController::new(&cfg(), Cycle::default(), &robot.legs, 2, 1),
            state,
            sp,
        )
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

    /// The force loop lifted the foot to unload it before lift-off (too much force measured):
    /// in swing, while the foot still carries load, the correction is kept and the foot rises
    /// with the plan; once unloaded the correction goes no faster than the plan rises, so the
    /// commanded foot never moves down; by the top of the lift it is gone.
    #[test]
    fn lift_off_never_presses_the_foot_back_down() {
        let (mut ctrl, mut state, mut sp) = setup();
        state.legs[2].foot_force = 9000.0;
        for n in 0..300 {
            state.header.seq = n;
            ctrl.step(&LegInputs {
                state: &state,
                setpoint: Some(&sp),
                stale: false,
            });
        }
        let c0 = ctrl.imp.correction();
        assert!(c0 < -1e-3, "{c0}");
        let z0 = sp.foot_pos[2];
        let mut last = ctrl.leg.fk(&ctrl.last_q.unwrap()).z;
        sp.phase = phase::SWING;
        for n in 0..1250u64 {
            if n == 300 {
                // loaded so far: the correction kept, the foot risen with the plan
                assert_eq!(ctrl.imp.correction(), c0);
                state.legs[2].foot_force = 0.0;
            }
            // the swing's lift: slow at first (a cycloid), 0.3 m over 1.25 s
            let u = n as f64 / 1250.0;
            let (l, dl) = crate::tests::cycloid(u);
            sp.foot_pos[2] = z0 + 0.3 * l;
            sp.foot_vel[2] = 0.3 * dl / 1.25;
            state.header.seq = 300 + n;
            ctrl.step(&LegInputs {
                state: &state,
                setpoint: Some(&sp),
                stale: false,
            });
            let z = ctrl.leg.fk(&ctrl.last_q.unwrap()).z;
            // within a micrometre: the bound uses the plan's velocity, not its exact step
            assert!(z >= last - 1e-6, "{n}: {z} below {last}");
            last = z;
        }
        let c = ctrl.imp.correction();
        assert!(c.abs() < 1e-4, "{c} left of {c0}");
    }

    /// The inner loop's correction fades in only once the lifted foot is off the ground:
    /// while it still carries load in swing the joints get the force loop's targets alone.
    #[test]
    fn the_inner_loop_waits_for_the_foot_to_leave_the_ground() {
        let (_, mut state, mut sp) = setup();
        let mut c = cfg();
        c.inner.enabled = true;
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut ctrl = LegController::new(&c, Cycle::default(), &robot.legs, 2, 1);
        sp.phase = phase::SWING;
        sp.force_desired = 0.0;
        // the joints lag their targets: a joint error the PD answers in free motion
        state.legs[2].q[1] += 0.05;
        let mut run = |ctrl: &mut LegController, force: f64, n: u64| {
            state.legs[2].foot_force = force;
            let mut cmd = LegCommand::default();
            for k in 0..n {
                state.header.seq = k;
                cmd = ctrl.step(&LegInputs {
                    state: &state,
                    setpoint: Some(&sp),
                    stale: false,
                });
            }
            cmd
        };
        let on = run(&mut ctrl, 400.0, 200);
        assert_eq!((on.u_pd, on.u_nn), ([0.0; 3], [0.0; 3]));
        let off = run(&mut ctrl, 0.0, 200);
        assert!(off.u_pd[1].abs() > 1e-3, "{:?}", off.u_pd);
    }

    /// With `in_contact` the inner loop also answers a joint error in support (the paper's,
    /// under the impedance), and learns there; without it, in support it stays out.
    #[test]
    fn the_inner_loop_in_contact_acts_in_support() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let run = |in_contact: bool| {
            let (_, mut state, sp) = setup();
            let mut c = cfg();
            c.inner.enabled = true;
            c.inner.in_contact = in_contact;
            c.inner.pause_threshold = 0.0;
            let mut ctrl = LegController::new(&c, Cycle::default(), &robot.legs, 2, 1);
            state.legs[2].q[1] += 0.05;
            state.legs[2].foot_force = sp.force_desired;
            let mut cmd = LegCommand::default();
            for k in 0..300 {
                state.header.seq = k;
                cmd = ctrl.step(&LegInputs {
                    state: &state,
                    setpoint: Some(&sp),
                    stale: false,
                });
            }
            cmd
        };
        let off = run(false);
        assert_eq!((off.u_pd, off.u_nn), ([0.0; 3], [0.0; 3]));
        let on = run(true);
        assert!(on.u_pd[1].abs() > 1e-3, "{:?}", on.u_pd);
        assert!(on.u_nn[1] != 0.0, "{:?}", on.u_nn);
    }

    /// A support foot pushed sideways past the cone's margin yields along the ground's force,
    /// at the admittance's rate and no further than its bound; inside the cone it holds; in
    /// swing the yield fades.
    #[test]
    fn a_foot_at_the_friction_limit_yields_along_the_ground_force() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = LegCtrlConfig {
            slip: Some(hexmesh_config::SlipConfig {
                mu_min: 0.5,
                margin: 0.8,
                damping: 1e5,
                max_m: 0.01,
                common: 0.0,
            }),
            method: ForceMethod::Position,
            ..cfg()
        };
        let (_, mut state, mut sp) = setup();
        let mut ctrl = LegController::new(&c, Cycle::default(), &robot.legs, 2, 1);
        let foot = |ctrl: &LegController| ctrl.leg.fk(&ctrl.last_q.unwrap());
        let mut run = |ctrl: &mut LegController, sp: &LegSetpoint, f: [f64; 3], n: u64| {
            state.legs[2].foot_force_xyz = f;
            state.legs[2].foot_force = f[2];
            for _ in 0..n {
                state.header.seq += 1;
                ctrl.step(&LegInputs {
                    state: &state,
                    setpoint: Some(sp),
                    stale: false,
                });
            }
        };
        // inside the cone (0.3 < 0.4): held
        run(&mut ctrl, &sp, [1500.0, 0.0, 5000.0], 100);
        let x0 = foot(&ctrl).x;
        assert!((x0 - sp.foot_pos[0]).abs() < 1e-9);
        // a foot touching with the sensor's noise (under 200 N) is past the cone, and held
        run(&mut ctrl, &sp, [80.0, -60.0, 50.0], 1000);
        assert!((foot(&ctrl).x - x0).abs() < 1e-9 && ctrl.stats().slip_cycles == 0);
        // 1 kN past the margin along -y: 1000 / 1e5 = 0.01 m/s, 1 mm in 0.1 s
        run(&mut ctrl, &sp, [0.0, -3000.0, 5000.0], 100);
        let p = foot(&ctrl);
        assert!((p.y - (sp.foot_pos[1] - 1e-3)).abs() < 1e-6, "{p:?}");
        assert!((p.x - x0).abs() < 1e-9);
        // no further than the bound
        run(&mut ctrl, &sp, [0.0, -3000.0, 5000.0], 5000);
        assert!((foot(&ctrl).y - (sp.foot_pos[1] - 0.01)).abs() < 1e-6);
        assert_eq!(ctrl.stats().slip_cycles, 5100);
        // swing, the foot still on the ground: kept
        sp.phase = phase::SWING;
        let y = |ctrl: &LegController| foot(ctrl).y - sp.foot_pos[1];
        run(&mut ctrl, &sp, [0.0, -300.0, 1000.0], 200);
        assert!((y(&ctrl) + 0.01).abs() < 1e-6, "{}", y(&ctrl));
        // off the ground, the plan not rising: kept (never swept along the ground)
        run(&mut ctrl, &sp, [0.0; 3], 200);
        assert!((y(&ctrl) + 0.01).abs() < 1e-6, "{}", y(&ctrl));
        // the plan rising at 0.1 m/s: back at half that, 1 cm in 0.2 s
        sp.foot_vel[2] = 0.1;
        run(&mut ctrl, &sp, [0.0; 3], 100);
        assert!((y(&ctrl) + 0.005).abs() < 1e-6, "{}", y(&ctrl));
        run(&mut ctrl, &sp, [0.0; 3], 1000);
        assert!(y(&ctrl).abs() < 1e-6, "{}", y(&ctrl));
    }

    /// On a slope every support foot carries the slope's share of its load: with `common` on,
    /// a foot at the feet's common ratio |sum F_t| / sum F_n holds although it is past the
    /// cone's margin, and one past it yields by its excess over that ratio only; the feet's
    /// squeeze on one another (opposite forces) does not raise the ratio.
    #[test]
    fn a_foot_past_the_slope_s_common_ratio_yields() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let slip = |common| LegCtrlConfig {
            slip: Some(hexmesh_config::SlipConfig {
                mu_min: 0.5,
                margin: 0.2,
                damping: 1e5,
                max_m: 0.05,
                common,
            }),
            method: ForceMethod::Position,
            ..cfg()
        };
        let (_, mut state, sp) = setup();
        let run = |common: f64, state: &RobotState| {
            let mut ctrl = LegController::new(&slip(common), Cycle::default(), &robot.legs, 2, 1);
            for n in 0..100 {
                let mut s = *state;
                s.header.seq = n;
                ctrl.step(&LegInputs {
                    state: &s,
                    setpoint: Some(&sp),
                    stale: false,
                });
            }
            ctrl.leg.fk(&ctrl.last_q.unwrap()).x - sp.foot_pos[0]
        };
        // six feet at 5 kN, each pushed 1 kN along +x: the common ratio is 0.2
        for l in 0..LEGS {
            state.legs[l].foot_force_xyz = [1000.0, 0.0, 5000.0];
            state.legs[l].foot_force = 5000.0;
        }
        assert!((common_ratio(&state) - 0.2).abs() < 1e-12);
        // past 0.2 x 0.5 = 0.1 of F_n without it: 500 N over, 5 mm/s, 0.5 mm in 0.1 s
        assert!(
            (run(0.0, &state) - 5e-4).abs() < 1e-6,
            "{}",
            run(0.0, &state)
        );
        // at the common ratio: held
        assert!(run(1.0, &state).abs() < 1e-12);
        // 1.6 kN: ratio (5 + 1.6) / 30 = 0.22, 500 N over it, 0.5 mm in 0.1 s
        state.legs[2].foot_force_xyz[0] = 1600.0;
        assert!((common_ratio(&state) - 0.22).abs() < 1e-12);
        assert!(
            (run(1.0, &state) - 5e-4).abs() < 1e-6,
            "{}",
            run(1.0, &state)
        );
        // a squeeze: the others pull the other way, the sum is small, the cone's margin rules
        for l in [0, 1, 3, 4, 5] {
            state.legs[l].foot_force_xyz[0] = -320.0;
        }
        assert!(common_ratio(&state) < 1e-12);
        assert!((run(1.0, &state) - run(0.0, &state)).abs() < 1e-12);
        // unloaded or non-finite feet do not count
        state.legs[0].foot_force_xyz = [f64::NAN, 0.0, 5000.0];
        state.legs[1].foot_force_xyz = [9000.0, 0.0, 500.0];
        // (1600 - 3 x 320) / 20 000
        assert!(
            (common_ratio(&state) - 0.032).abs() < 1e-12,
            "{}",
            common_ratio(&state)
        );
    }

    fn cycloid(u: f64) -> (f64, f64) {
        let tau = core::f64::consts::TAU;
        (u - (tau * u).sin() / tau, 1.0 - (tau * u).cos())
    }

    /// A foot target the inverse kinematics reaches only past a joint's range (0.5 m above the
    /// hip: the thigh would turn up past its stop) is clamped to the range and counted; a
    /// reachable one is not.
    #[test]
    fn a_target_past_a_joint_range_is_clamped_and_counted() {
        let (mut ctrl, state, mut sp) = setup();
        let step = |ctrl: &mut LegController, sp: &LegSetpoint| {
            ctrl.step(&LegInputs {
                state: &state,
                setpoint: Some(sp),
                stale: false,
            })
        };
        step(&mut ctrl, &sp);
        assert_eq!(ctrl.stats().limit_cycles, 0);
        sp.foot_pos[2] = 0.5;
        let q = ctrl.leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
        assert!(!ctrl.leg.in_range(&q), "{q:?}");
        let cmd = step(&mut ctrl, &sp);
        assert_eq!(ctrl.stats().limit_cycles, 1);
        assert!(ctrl.leg.in_range(&cmd.q_target), "{:?}", cmd.q_target);
        assert_eq!(ctrl.stats().ik_failures, 0);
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
    fn diagnostics_are_filled() {
        let (mut ctrl, mut state, sp) = setup();
        state.legs[2].foot_force = 3000.0;
        let cmd = ctrl.step(&LegInputs {
            state: &state,
            setpoint: Some(&sp),
            stale: false,
        });
        assert_eq!(cmd.force_error, 3000.0);
        assert_eq!(cmd.method, ForceMethod::Af as u32);
        assert!(
            cmd.damping > 0.0 && cmd.damping < 3e4,
            "a large deficit lowers the damping"
        );
        assert!(cmd.gamma > 0.0);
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

    /// The same with the damping schedule on, in the transition, the other five feet loaded:
    /// the plane fit, the estimate and the bound's bisection run every cycle and allocate
    /// nothing.
    #[test]
    fn a_scheduled_step_allocates_nothing() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut c = cfg();
        c.b_d = 2000.0;
        c.zeta = 0.002;
        c.schedule = Some(Default::default());
        let mut ctrl = LegController::new(&c, Cycle::default(), &robot.legs, 2, 1);
        let mut state = RobotState::default();
        for l in 0..LEGS {
            let s = robot.stance[l];
            state.legs[l].q = robot.legs[l].ik(&Vector3::new(s[0], s[1], -0.4)).unwrap();
            state.legs[l].foot_force = 5000.0;
        }
        let s = robot.stance[2];
        let sp = LegSetpoint {
            foot_pos: [s[0], s[1], -0.4],
            force_desired: 6000.0,
            phase: phase::TRANSITION,
            leg: 2,
            ..Default::default()
        };
        let mut last = LegCommand::default();
        let (n, ()) = alloc_count::count(|| {
            for i in 0..10_000u64 {
                state.header.seq = i;
                // the foot sinks 1 mm per 2 kN, up and down
                let f = 1000.0 + (i % 400) as f64 * 20.0;
                let foot = Vector3::new(s[0], s[1], -0.4 - f / 2e6);
                state.legs[2].q = robot.legs[2].ik(&foot).unwrap();
                state.legs[2].foot_force = f;
                last = ctrl.step(&LegInputs {
                    state: &state,
                    setpoint: Some(&sp),
                    stale: false,
                });
                std::hint::black_box(last);
            }
        });
        assert_eq!(n, 0);
        assert!(last.stiffness > 1e6 && last.damping_bound > 0.0, "{last:?}");
    }
}
