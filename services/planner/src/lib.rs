//! The planner's logic: a function of the cycle, the terrain estimate, the torso yaw and the
//! obstacle reports. It keeps a low-passed slope (torso pitch), the obstacle map and the walk
//! of the current step.
//!
//! Timeline: while the torso still rests on the ground, the leg groups step to the gait's
//! starting offsets; then the robot stands up to `body_height`, settles, and walks: the
//! paper's four-leg-support gait (three steps a cycle, a pair of legs swings in each) or the
//! tripod gait (two steps a cycle, three legs swing in each), with a six-leg co-support
//! transition at the end of every step where the legs that just landed expect a constant
//! force. Desired forces come from the least-norm force distribution.
//!
//! Walking is planned step by step with the body twist (forward speed, yaw rate) chosen at the
//! step's start: support feet are ground points carried along by the twist, a swing foot moves
//! from its lift-off point to a touch-down point chosen so that, at the same twist, it passes
//! its stance point half-way through its support. With `[planner.avoid]` the yaw rate holds the
//! heading that obstacle avoidance picks (eq. 11), and a step with no safe heading keeps all six
//! feet down.
//!
//! The single-leg rig (paper Fig. 10) instead keeps five legs standing and steps `rig_leg` in
//! place once per `step_time_s`: swing, six-leg transition with the constant expected force,
//! then support with the distributed force.

pub mod avoid;
pub mod distribution;
mod gait;
mod online;
pub mod posture;
mod rig;
mod stats;
pub mod trajectory;
mod walk;

pub use gait::{PAIRS, TRIPODS};

/// The obstacle reports a planner takes its input from. A report arrives before the state of
/// its cycle, and the planner can run a few cycles behind sensor-io, so it keeps the last few
/// and plans cycle n's state with the newest report up to n: the same report in every run.
#[derive(Debug, Clone, Copy, Default)]
pub struct ObstacleReports {
    newest_first: [Option<ipc_types::Obstacles>; 4],
}

impl ObstacleReports {
    pub fn push(&mut self, o: ipc_types::Obstacles) {
        self.newest_first.rotate_right(1);
        self.newest_first[0] = Some(o);
    }

    /// The newest report of cycle `n` or before.
    pub fn up_to(&self, n: u64) -> Option<&ipc_types::Obstacles> {
        self.newest_first
            .iter()
            .flatten()
            .find(|o| o.header.seq <= n)
    }
}
use online::PostureState;
pub use online::{PostureReport, POSTURE_SEARCH_DT};
pub use stats::{PostureStats, PostureValue, RunStats};
use walk::Walk;
pub use walk::{Touchdowns, Twist, WalkStatus};

use avoid::Avoidance;
use hexmesh_config::{GaitKind, PlannerConfig, PostureConfig};
use hexmesh_cycle::Input;
use hexmesh_robot::{Cycle, RobotModel};
use ipc_types::{
    phase, Header, LegSetpoint, Obstacles, RobotState, TerrainEstimate, LEGS, PLAN_LEAD,
    TERRAIN_DELAY,
};
use nalgebra::{Matrix3, Rotation3, Vector3};

#[derive(Default)]
pub struct PlannerInputs<'a> {
    /// The cycle the setpoints are for.
    pub cycle: u64,
    pub terrain: Option<&'a TerrainEstimate>,
    /// Measured torso yaw (IMU), rad; without it the planner dead-reckons its own.
    pub yaw: Option<f64>,
    /// The newest obstacle report.
    pub obstacles: Option<&'a Obstacles>,
    /// Measured foot forces along the torso z axis, N (`LegState::foot_force` of the state
    /// the plan is computed on): the touch-down reaction's input; none, no reaction.
    pub foot_force: Option<[f64; LEGS]>,
    /// Measured foot forces, torso frame, N (`LegState::foot_force_xyz`), with the torso's
    /// measured roll, pitch and yaw (IMU): the friction cones' input; none, no cones.
    pub foot_force_xyz: Option<[[f64; 3]; LEGS]>,
    pub rpy: Option<[f64; 3]>,
}

impl<'a> PlannerInputs<'a> {
    /// What the planner plans on at `state` (cycle n): setpoints for n + [`PLAN_LEAD`], the
    /// terrain estimate taken by [`take_terrain`], the obstacle report, and the state's yaw,
    /// attitude and foot forces.
    pub fn on_state(
        state: &RobotState,
        terrain: Option<&'a TerrainEstimate>,
        obstacles: Option<&'a Obstacles>,
    ) -> Self {
        PlannerInputs {
            cycle: state.header.seq + PLAN_LEAD,
            terrain,
            yaw: Some(state.imu.rpy[2]),
            foot_force: Some(core::array::from_fn(|l| state.legs[l].foot_force)),
            foot_force_xyz: Some(core::array::from_fn(|l| state.legs[l].foot_force_xyz)),
            rpy: Some(state.imu.rpy),
            obstacles,
        }
    }
}

/// The cycle whose terrain estimate the planner takes at state `n` (n - [`TERRAIN_DELAY`]);
/// none is owed before.
pub fn terrain_cycle(n: u64) -> Option<u64> {
    n.checked_sub(TERRAIN_DELAY)
}

/// The estimate the planner plans on from what it found: exact, or stale (counted in
/// `stale`); none when missing.
pub fn take_terrain(found: Input<TerrainEstimate>, stale: &mut u64) -> Option<TerrainEstimate> {
    if let Input::Stale(_) = found {
        *stale += 1;
    }
    found.value()
}

/// The friction cones' counts (`[planner.friction]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ConeStats {
    /// Support foot-cycles planned more than the force floor to stay inside the cone.
    pub raised: u64,
    /// Cycles whose floors could not all be kept with equilibrium (plain least norm instead).
    pub unkept: u64,
}

/// The posture model of the gait of `planner` at `cycle` (one stride sampled every `dt` s).
pub fn energy_model(
    planner: &PlannerConfig,
    cycle: Cycle,
    cfg: &PostureConfig,
    robot: &RobotModel,
    dt: f64,
) -> posture::EnergyModel {
    posture::EnergyModel::new(
        Planner::stride(planner, cycle, robot, dt),
        planner,
        cfg,
        robot,
    )
}

pub struct Planner {
    cfg: PlannerConfig,
    /// The control cycle, `[mesh] cycle_us`.
    cycle: Cycle,
    stance: [[f64; 2]; LEGS],
    rest_height: f64,
    weight: f64,
    com: Vector3<f64>,
    /// Swing group of each leg, and the number of groups (steps per gait cycle).
    pair_of: [usize; LEGS],
    groups: usize,
    /// Body speed while walking, m/s.
    pub speed: f64,
    /// Body-frame x offset at touch-down.
    x_hi: f64,
    swing_time: f64,
    /// The rig's stepping leg, in `single-leg` mode.
    rig: Option<usize>,
    /// Low-passed estimated slope (pitch, roll), rad, once there is one.
    slope: Option<[f64; 2]>,
    /// The estimator's last torso clearance above the ground, m (eq. 7-10).
    clearance: Option<f64>,
    posture: Option<PostureState>,
    avoid: Option<Avoidance>,
    walk: Option<Walk>,
    /// Steps begun without a safe heading.
    pub stopped_steps: u64,
    /// Feet landed early, searched for, not found (`[planner.touchdown]`).
    pub touchdowns: Touchdowns,
    /// Cycles the walk's timeline has waited for feet searching down.
    held: u64,
    /// Feet that met the ground while repositioning.
    rested: [bool; LEGS],
    /// Stepping feet still loaded as they lift while repositioning.
    unloading: [bool; LEGS],
    /// The friction cones' counts.
    pub cones: ConeStats,
    /// Odometry (x, y, yaw; world axes from the walk's start) at the last planned cycle.
    pub pose: [f64; 3],
    /// The support feet's plane against their plan and its filtered rate ([`Self::pose_wrench`]).
    /// And the feet it was fitted to (bit per leg).
    pose_plane: Option<(Vector3<f64>, Vector3<f64>, u32)>,
}

/// Time constant of the filter on the support plane's rate, s.
pub const POSE_RATE_FILTER_S: f64 = 0.05;
/// A support foot further than this from the plane through all of them is left out of it, m
/// (on flat hard ground the estimator's support plane fits the feet within 0.6 mm RMS; the
/// foam patch puts one foot 6-8 cm off it).
pub const POSE_OUTLIER_M: f64 = 0.02;

/// One leg's plan at one instant, before forces.
#[derive(Debug, Clone, Copy)]
struct FootPlan {
    pos: [f64; 3],
    vel: [f64; 3],
    phase: u32,
    /// A desired force set by the plan (the rig's profiles), not by the distribution.
    fixed: Option<f64>,
    /// The leg's share in the distribution (below 1: handing its load over before lift-off).
    share: f64,
}

impl Planner {
    /// The planner of `cfg` for `robot`, planning once a `cycle`.
    pub fn new(cfg: &PlannerConfig, cycle: Cycle, robot: &RobotModel) -> Self {
        let t = cfg.step_time_s;
        let t_sw = t - cfg.transition_time_s;
        let mut pair_of = [0; LEGS];
        let groups = if cfg.gait == GaitKind::Tripod {
            for (p, legs) in TRIPODS.iter().enumerate() {
                legs.iter().for_each(|&l| pair_of[l] = p);
            }
            TRIPODS.len()
        } else {
            for (p, legs) in PAIRS.iter().enumerate() {
                legs.iter().for_each(|&l| pair_of[l] = p);
            }
            PAIRS.len()
        };
        let n = groups as f64;
        // a foot moves back by the step length over its support time n t - t_sw
        let speed = cfg.step_length / (n * t - t_sw);
        Planner {
            cfg: cfg.clone(),
            cycle,
            stance: robot.stance,
            rest_height: robot.size.z / 2.0,
            weight: robot.weight(),
            com: robot.com,
            pair_of,
            groups,
            speed,
            // the groups' starting offsets average to zero
            x_hi: (cfg.step_length + speed * (n - 1.0) * (n * t / 2.0 - t_sw)) / n,
            swing_time: t_sw,
            rig: (cfg.gait == GaitKind::SingleLeg).then(|| {
                hexmesh_robot::LEG_NAMES
                    .iter()
                    .position(|n| *n == cfg.rig_leg)
                    .unwrap_or(1)
            }),
            slope: None,
            clearance: None,
            posture: cfg.posture.as_ref().map(|pc| PostureState {
                model: energy_model(cfg, cycle, pc, robot, POSTURE_SEARCH_DT),
                net: None,
                search: None,
                target: None,
                current: None,
                rate: [
                    pc.height_rate_m_s * cycle.s(),
                    pc.tilt_rate_deg_s.to_radians() * cycle.s(),
                ],
                net_cycles: 0,
                searches: 0,
                infeasible: false,
                lift: 0.0,
            }),
            avoid: cfg.avoid.as_ref().map(Avoidance::new),
            walk: None,
            stopped_steps: 0,
            touchdowns: Touchdowns::default(),
            held: 0,
            rested: [false; LEGS],
            unloading: [false; LEGS],
            cones: ConeStats::default(),
            pose: [0.0; 3],
            pose_plane: None,
        }
    }

    /// Walking, stopped for want of a safe heading, or not walking yet.
    pub fn status(&self) -> WalkStatus {
        match self.walk {
            Some(w) if w.swing.is_none() => WalkStatus::Stopped,
            Some(_) => WalkStatus::Walking,
            None => WalkStatus::Preparing,
        }
    }

    /// The obstacle map (empty without `[planner.avoid]`).
    pub fn avoidance(&self) -> Option<&Avoidance> {
        self.avoid.as_ref()
    }

    /// One stride (every group swings once) of `cfg`'s straight walk, sampled every `dt` s:
    /// what the posture model evaluates.
    pub fn stride(
        cfg: &PlannerConfig,
        cycle: Cycle,
        robot: &RobotModel,
        dt: f64,
    ) -> posture::Stride {
        let mut pc = cfg.clone();
        (pc.avoid, pc.posture) = (None, None);
        (pc.torso_pitch_deg, pc.torso_roll_deg) = (None, None);
        let mut p = Planner::new(&pc, cycle, robot);
        let start = cycle.cycles(p.walk_start());
        let step = cycle.cycles(pc.step_time_s);
        // one gait cycle after the first, when every group has swung
        let from = start + p.groups as u64 * step;
        let stride = p.groups as u64 * step;
        let every = cycle.cycles(dt).max(1);
        let n = (stride / every).min(posture::MAX_SAMPLES as u64);
        let samples = (0..n)
            .map(|k| {
                let sp = p.step(&PlannerInputs {
                    cycle: from + k * every,
                    ..Default::default()
                });
                core::array::from_fn(|l| posture::Foot {
                    xy: [sp[l].foot_pos[0], sp[l].foot_pos[1]],
                    lift: sp[l].foot_pos[2] + pc.body_height,
                    vel: sp[l].foot_vel,
                    force: sp[l].force_desired,
                    down: sp[l].phase != phase::SWING,
                })
            })
            .collect();
        posture::Stride {
            samples,
            dt: cycle.time_s(every),
        }
    }

    /// Each leg's least planned force, N: the floor times its share and, for a leg at its
    /// full share with `[planner.friction]`, what keeps its measured tangential force inside
    /// the cone (divided by `carried`, the load share the distribution is scaled by).
    /// The support's rigid-body spring and damper (`pose_stiffness_n_m`,
    /// `pose_damping_n_s_m`): the plane theta = (a, b_x, b_y), d = a + b_x x + b_y y, fitted
    /// to the support feet's measured heights in the torso frame above their plan (least
    /// squares over the feet in contact), gives the force and moments A^T A (k theta + b
    /// theta'), A's rows (1, x_l, y_l). Only the rigid-body part of the offsets enters, and
    /// equilibrium spreads the change over the support as it spreads the weight: the force
    /// loops see the torso's height, pitch and roll against the plan, no foot's own unevenness.
    fn pose_wrench(
        &mut self,
        inp: &PlannerInputs,
        plans: &[FootPlan; LEGS],
        share: &[f64; LEGS],
        points: &[[f64; 2]; LEGS],
    ) -> [f64; 3] {
        let (k, b) = (self.cfg.pose_stiffness_n_m, self.cfg.pose_damping_n_s_m);
        let (Some(t), Some(rpy)) = (inp.terrain, &inp.rpy) else {
            return [0.0; 3];
        };
        if (k == 0.0 && b == 0.0) || t.plane_valid == 0 {
            return [0.0; 3];
        }
        let to_torso = hexmesh_robot::geometry::attitude_rpy(rpy).inverse();
        let mut rows = [(Vector3::zeros(), 0.0); LEGS];
        let mut feet = 0u32;
        for l in 0..LEGS {
            if share[l] <= 0.0 || t.contact_mask & (1 << l) == 0 {
                continue;
            }
            feet |= 1 << l;
            let f = t.foot_b[l];
            let d = (to_torso * Vector3::new(f.x, f.y, f.z)).z - plans[l].pos[2];
            rows[l] = (Vector3::new(1.0, points[l][0], points[l][1]), d);
        }
        let fit = |feet: u32| {
            let (mut ata, mut atd) = (Matrix3::zeros(), Vector3::zeros());
            for (l, (row, d)) in rows.iter().enumerate() {
                if feet & (1 << l) != 0 {
                    ata += row * row.transpose();
                    atd += row * *d;
                }
            }
            ata.try_inverse().map(|inv| (ata, inv * atd))
        };
        let Some((mut ata, mut theta)) = fit(feet) else {
            return [0.0; 3];
        };
        // a foot far off the others' plane is that foot's own ground (foam under one foot,
        // a stone), not the torso's: the plane is fitted again without it
        let worst = (0..LEGS)
            .filter(|l| feet & (1 << l) != 0)
            .map(|l| (l, (rows[l].1 - rows[l].0.dot(&theta)).abs()))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((l, r)) = worst {
            if r > POSE_OUTLIER_M && feet.count_ones() > 3 {
                if let Some(again) = fit(feet & !(1 << l)) {
                    feet &= !(1 << l);
                    (ata, theta) = again;
                }
            }
        }
        let dt = self.cycle.s();
        let rate = match self.pose_plane {
            // the same feet: the plane's rate; a foot come or gone moves the fitted plane at
            // once, which is no motion: the rate is kept
            Some((prev, rate, was)) if was == feet => {
                let raw = (theta - prev) / dt;
                rate + (raw - rate) * (dt / POSE_RATE_FILTER_S).min(1.0)
            }
            Some((_, rate, _)) => rate,
            None => Vector3::zeros(),
        };
        self.pose_plane = Some((theta, rate, feet));
        let w = ata * (theta * k + rate * b);
        // never more than half the weight either way
        let s = (0.5 * self.weight / w[0].abs()).min(1.0);
        [w[0], w[1], w[2]].map(|v| if (v * s).is_finite() { v * s } else { 0.0 })
    }

    fn floors(&mut self, inp: &PlannerInputs, share: &[f64; LEGS], carried: f64) -> [f64; LEGS] {
        let mut floors = share.map(|s| self.cfg.force_floor_n * s);
        let (Some(fc), Some(t), Some(xyz), Some(rpy)) = (
            &self.cfg.friction,
            inp.terrain,
            &inp.foot_force_xyz,
            &inp.rpy,
        ) else {
            return floors;
        };
        if t.plane_valid == 0 {
            return floors;
        }
        let r = hexmesh_robot::geometry::attitude_rpy(rpy);
        let z = r * Vector3::z();
        let n = Vector3::new(-t.ground[1], -t.ground[2], 1.0).normalize();
        for l in 0..LEGS {
            if share[l] < 1.0 {
                continue;
            }
            let f = xyz[l];
            let h = r * Vector3::new(f[0], f[1], 0.0);
            if let Some(cone) = distribution::cone_floor(&h, &z, &n, fc.mu_min, fc.margin) {
                let cone = cone / carried;
                if cone > floors[l] {
                    floors[l] = cone;
                    self.cones.raised += 1;
                }
            }
        }
        floors
    }

    /// The mean estimated sinkage of the feet that stay down in step `w`, m (0 without an
    /// estimate; at most 0.1 m).
    fn support_sinkage(&self, w: &Walk, terrain: Option<&TerrainEstimate>) -> f64 {
        let Some(t) = terrain.filter(|t| t.plane_valid == 1) else {
            return 0.0;
        };
        let (mut sum, mut n) = (0.0, 0.0);
        for l in (0..LEGS).filter(|&l| w.swing != Some(self.pair_of[l])) {
            if t.sinkage[l].is_finite() {
                sum += t.sinkage[l];
                n += 1.0;
            }
        }
        if n > 0.0 {
            (sum / n).clamp(0.0, 0.1)
        } else {
            0.0
        }
    }

    /// Support time of each foot per gait cycle, s.
    fn support_time(&self) -> f64 {
        self.groups as f64 * self.cfg.step_time_s - self.swing_time
    }

    /// The six setpoints for `inp.cycle` (cycles come in order; a cycle before the current
    /// step restarts the walk).
    pub fn step(&mut self, inp: &PlannerInputs) -> [LegSetpoint; LEGS] {
        let time = self.cycle.time_s(inp.cycle);
        let mut plans = self.foot_plans(inp, time);
        self.plans_in_torso_frame(inp, time, &mut plans);
        let force = self.foot_forces(inp, time, &plans);
        core::array::from_fn(|l| LegSetpoint {
            header: Header {
                seq: inp.cycle,
                robot_time_ns: self.cycle.time_ns(inp.cycle),
                publish_time_ns: 0,
            },
            foot_pos: plans[l].pos,
            foot_vel: plans[l].vel,
            force_desired: force[l],
            phase: plans[l].phase,
            leg: l as u32,
        })
    }

    /// Each foot's plan at `time`: standing (the rig, or before the walk starts) or walking.
    fn foot_plans(&mut self, inp: &PlannerInputs, time: f64) -> [FootPlan; LEGS] {
        let start = self.cycle.cycles(self.walk_start());
        if self.rig.is_some() || inp.cycle < start {
            // the torso stands where the walk will start: obstacles seen meanwhile count
            self.pose = [0.0, 0.0, inp.yaw.unwrap_or(0.0)];
            if let (Some(a), Some(o)) = (&mut self.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            if let Some(f) = &inp.foot_force {
                self.rest_feet(time, f);
            }
            core::array::from_fn(|l| self.foot_plan(l, time))
        } else {
            let step = self.cycle.cycles(self.cfg.step_time_s).max(1);
            let tau = inp.cycle.saturating_sub(start + self.held);
            let mut w = self.walk_at(tau / step, inp.yaw);
            if tau.is_multiple_of(step) {
                w.sink = self.support_sinkage(&w, inp.terrain);
            }
            let mut s = self.cycle.time_s(tau % step);
            let held = inp
                .foot_force
                .and_then(|f| self.touch_down(&mut w, tau % step, &f));
            let waiting = held.is_some();
            if let Some(h) = held {
                s = h;
            }
            self.walk = Some(w);
            self.pose = Self::pose_at(&w, s, inp.yaw);
            if let (Some(a), Some(o)) = (&mut self.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            let reacting = self.cfg.touchdown.is_some() && inp.foot_force.is_some();
            let mut plans: [FootPlan; LEGS] =
                core::array::from_fn(|l| self.walk_plan(&w, l, s, reacting));
            if waiting {
                // the torso waits: every foot down holds still
                for p in plans.iter_mut().filter(|p| p.phase != phase::SWING) {
                    p.vel = [0.0; 3];
                }
            }
            plans
        }
    }

    /// The plans, made at body_height in the ground frame, moved into the torso frame: the
    /// torso pitched by `rel` against the ground and at its height.
    fn plans_in_torso_frame(
        &mut self,
        inp: &PlannerInputs,
        time: f64,
        plans: &mut [FootPlan; LEGS],
    ) {
        self.filter_slope(inp.terrain);
        let (rel, height) = self.torso_pose(time);
        let lower = self.cfg.body_height - height;
        if rel != Rotation3::identity() || lower != 0.0 {
            // feet planned at body_height in the ground frame, in the torso frame: rel^T p
            let to_torso = rel.inverse();
            for p in plans.iter_mut() {
                p.pos[2] += lower;
                let (pos, vel) = (
                    to_torso * Vector3::from(p.pos),
                    to_torso * Vector3::from(p.vel),
                );
                (p.pos, p.vel) = (pos.into(), vel.into());
            }
        }
    }

    /// The feet's desired forces: fixed ones, the transition force, and the support's share
    /// of the weight by the distribution with its floors (eq. 11-16).
    fn foot_forces(
        &mut self,
        inp: &PlannerInputs,
        time: f64,
        plans: &[FootPlan; LEGS],
    ) -> [f64; LEGS] {
        // foot positions for the distribution: measured (frame B) when known, else planned
        let points: [[f64; 2]; LEGS] = core::array::from_fn(|l| match inp.terrain {
            Some(t) => [t.foot_b[l].x, t.foot_b[l].y],
            None => [plans[l].pos[0], plans[l].pos[1]],
        });
        let mut force = [0.0; LEGS];
        let mut share = [0.0; LEGS];
        let mut down = 0;
        for l in 0..LEGS {
            match (plans[l].fixed, plans[l].phase) {
                (Some(f), _) => force[l] = f,
                (None, phase::TRANSITION) => force[l] = self.cfg.transition_force,
                (None, phase::SUPPORT | phase::STAND) => {
                    share[l] = plans[l].share;
                    down += 1;
                }
                _ => {}
            }
        }
        let carried = if plans.iter().any(|p| p.phase == phase::STAND) {
            self.load_share(time)
        } else {
            1.0
        };
        if down >= 3 && carried > 0.0 {
            let floors = self.floors(inp, &share, carried);
            // the support asked less (more) force where it stands low (high) as a whole
            let [dw, dmx, dmy] = self.pose_wrench(inp, plans, &share, &points);
            // the feet measure along the torso's z axis: the weight's part along it
            let along = inp
                .rpy
                .map_or(1.0, |[r, p, _]| r.cos() * p.cos())
                .clamp(0.5, 1.0);
            let w0 = self.weight * along;
            let weight = w0 + dw;
            let com = [
                (w0 * self.com.x + dmx) / weight,
                (w0 * self.com.y + dmy) / weight,
            ];
            // the floors cannot be kept (centre of mass at the support's edge): least-norm,
            // clamped below at zero; no solution at all (collinear feet): nothing asked
            match distribution::distribute_with_floors(
                &points, &share, &mut force, com, weight, &floors,
            ) {
                distribution::Floor::NoSolution => force = [0.0; LEGS],
                distribution::Floor::Plain if self.cfg.friction.is_some() => self.cones.unkept += 1,
                _ => {}
            }
            for f in force.iter_mut() {
                *f = (*f * carried).max(0.0);
            }
        }
        force
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_config::RigProfile;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    fn cfg() -> PlannerConfig {
        PlannerConfig {
            stand_time_s: 4.0,
            settle_time_s: 1.0,
            body_height: 0.4,
            step_length: 0.8,
            step_time_s: 3.0,
            transition_time_s: 0.5,
            lift_height: 0.3,
            transition_force: 6000.0,
            lockstep_input_timeout_ms: 100,
            gait: GaitKind::FourLeg,
            rig_leg: "LM".into(),
            rig_profile: RigProfile::Distribution,
            rig_ramp: 4000.0,
            rig_accel: 8000.0,
            torso_pitch_deg: None,
            torso_roll_deg: None,
            avoid: None,
            posture: None,
            force_floor_n: 500.0,
            pose_stiffness_n_m: 0.0,
            pose_damping_n_s_m: 0.0,
            touchdown: None,
            friction: None,
        }
    }

    /// The estimate of n - TERRAIN_DELAY, none owed before; a stale one is used and counted;
    /// the rest of the inputs is the state's, for n + PLAN_LEAD.
    #[test]
    fn the_planner_takes_the_delayed_estimate_and_plans_ahead_on_the_state() {
        assert_eq!(terrain_cycle(TERRAIN_DELAY - 1), None);
        assert_eq!(terrain_cycle(10), Some(10 - TERRAIN_DELAY));
        let e = sloped(0.1);
        let mut stale = 0;
        assert_eq!(take_terrain(Input::Exact(e), &mut stale), Some(e));
        assert_eq!(take_terrain(Input::Missing, &mut stale), None);
        assert_eq!(stale, 0);
        assert_eq!(take_terrain(Input::Stale(e), &mut stale), Some(e));
        assert_eq!(stale, 1);

        let mut state = RobotState::default();
        state.header.seq = 40;
        state.imu.rpy = [0.01, -0.02, 0.3];
        state.legs[2].foot_force = 5000.0;
        state.legs[4].foot_force_xyz = [1.0, 2.0, 3.0];
        let i = PlannerInputs::on_state(&state, Some(&e), None);
        assert_eq!(i.cycle, 40 + PLAN_LEAD);
        assert_eq!(i.yaw, Some(0.3));
        assert_eq!(i.rpy, Some(state.imu.rpy));
        assert_eq!(i.foot_force.unwrap()[2], 5000.0);
        assert_eq!(i.foot_force_xyz.unwrap()[4], [1.0, 2.0, 3.0]);
        assert!(i.terrain.is_some() && i.obstacles.is_none());
    }

    /// An estimate of feet and ground on a slope of `pitch` (eq. 2 convention, negative uphill).
    pub(crate) fn sloped(pitch: f64) -> TerrainEstimate {
        TerrainEstimate {
            plane_valid: 1,
            plane: [-0.4, -pitch.tan(), 0.0],
            ground: [-0.4, -pitch.tan(), 0.0],
            slope_pitch: pitch,
            clearance: 0.2,
            ..Default::default()
        }
    }

    /// The estimated torso clearance under the safety zone lifts the target height until it
    /// clears; a clear torso lets the lift go again, slowly.
    #[test]
    fn a_torso_too_near_the_ground_is_lifted() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = PlannerConfig {
            posture: Some(posture_cfg()),
            ..cfg()
        };
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        let mut est = sloped(0.0);
        let start = (p.walk_start() * 1000.0) as u64;
        let run = |p: &mut Planner, est: &TerrainEstimate, from: u64, n: u64| {
            for k in from..from + n {
                p.step(&PlannerInputs {
                    cycle: k,
                    terrain: Some(est),
                    ..Default::default()
                });
            }
        };
        run(&mut p, &est, 0, start + 1000);
        assert_eq!(p.posture_report().unwrap().lift, 0.0);
        // 3 cm short of the zone for 0.2 s: 5 / s x 0.03 m x 0.2 s = 0.03 m
        est.clearance = posture_cfg().min_clearance_m - 0.03;
        run(&mut p, &est, start + 1000, 200);
        let lift = p.posture_report().unwrap().lift;
        assert!((lift - 0.03).abs() < 1e-3, "{lift}");
        // clear by 0.1 m: it gives way at 0.2 / s x 0.1 m = 0.02 m/s
        est.clearance = posture_cfg().min_clearance_m + 0.1;
        run(&mut p, &est, start + 1200, 1000);
        let after = p.posture_report().unwrap().lift;
        assert!((after - 0.01).abs() < 1e-3, "{after}");
        run(&mut p, &est, start + 2200, 1000);
        assert_eq!(p.posture_report().unwrap().lift, 0.0);
    }

    /// The setpoints when walking starts, the torso set by `cfg` against `est`.
    fn at_walk_start(cfg: PlannerConfig, est: &TerrainEstimate) -> [LegSetpoint; LEGS] {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut p = Planner::new(&cfg, Cycle::default(), &robot);
        let n = (p.walk_start() * 1000.0) as u64;
        let mut sp = None;
        for k in 0..=n {
            sp = Some(p.step(&PlannerInputs {
                cycle: k,
                terrain: Some(est),
                ..Default::default()
            }));
        }
        sp.unwrap()
    }

    /// A level torso (pitch 0) on a 10 deg uphill slope: the feet planned in the torso frame
    /// rise towards the front with the slope; parallel (pitch 10) they lie level. A roll alone
    /// keeps them level along the slope and tilts them across.
    #[test]
    fn the_torso_pitch_is_set_against_the_estimated_slope() {
        let slope = 10f64.to_radians();
        let est = sloped(-slope);
        for (pitch, rise) in [(0.0, slope.tan()), (10.0, 0.0), (5.0, (slope / 2.0).tan())] {
            let cfg = PlannerConfig {
                torso_pitch_deg: Some(pitch),
                ..cfg()
            };
            let sp = at_walk_start(cfg, &est);
            // LF (front) and LR (rear), both down at the start of walking
            let (f, r) = (sp[0].foot_pos, sp[2].foot_pos);
            let measured = (f[2] - r[2]) / (f[0] - r[0]);
            assert!(
                (measured - rise).abs() < 1e-3,
                "pitch {pitch}: {measured} vs {rise}"
            );
        }
        // left side up 4 deg: the left feet lower in the torso frame
        let cfg = PlannerConfig {
            torso_roll_deg: Some(4.0),
            ..cfg()
        };
        let sp = at_walk_start(cfg, &est);
        let (f, r, lm, rm) = (
            sp[0].foot_pos,
            sp[2].foot_pos,
            sp[1].foot_pos,
            sp[4].foot_pos,
        );
        assert!(((f[2] - r[2]) / (f[0] - r[0])).abs() < 1e-3);
        let across = (lm[2] - rm[2]) / (lm[1] - rm[1]);
        assert!((across + 4f64.to_radians().tan()).abs() < 1e-3, "{across}");
    }

    fn avoiding(heading_deg: f64, gait: GaitKind) -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(
            &PlannerConfig {
                gait,
                avoid: Some(hexmesh_config::AvoidConfig {
                    heading_deg,
                    ..avoid::tests::cfg()
                }),
                ..cfg()
            },
            Cycle::default(),
            &robot,
        )
    }

    /// Turning to a goal heading 30 deg left at the yaw-rate limit: every support foot stays
    /// put on the ground (its world position from the odometry is constant), feet are
    /// continuous and reachable, the weight is carried, and the heading is reached.
    #[test]
    fn turning_keeps_support_feet_on_their_ground_points() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        for gait in [GaitKind::FourLeg, GaitKind::Tripod] {
            let mut p = avoiding(30.0, gait);
            let start = (p.walk_start() * 1000.0).round() as u64;
            let world = |pose: [f64; 3], f: [f64; 3]| {
                let (s, c) = pose[2].sin_cos();
                [pose[0] + c * f[0] - s * f[1], pose[1] + s * f[0] + c * f[1]]
            };
            let mut last = p.step(&PlannerInputs {
                cycle: start,
                ..Default::default()
            });
            let mut last_pose = p.pose;
            let mut max_rate: f64 = 0.0;
            for n in start + 1..start + 40_000 {
                let sp = p.step(&PlannerInputs {
                    cycle: n,
                    ..Default::default()
                });
                max_rate = max_rate.max((p.pose[2] - last_pose[2]).abs() / 1e-3);
                for l in 0..LEGS {
                    let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                    assert!(d.norm() < 2e-3, "{gait:?} leg {l} jumps at {n}");
                    let leg = &robot.legs[l];
                    let q = leg.ik(&Vector3::from(sp[l].foot_pos)).unwrap();
                    assert!(
                        leg.in_range(&q),
                        "{gait:?} cycle {n} leg {l} unreachable: {q:?}"
                    );
                    if sp[l].phase != phase::SWING && last[l].phase != phase::SWING {
                        let (a, b) = (
                            world(last_pose, last[l].foot_pos),
                            world(p.pose, sp[l].foot_pos),
                        );
                        assert!(
                            (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9,
                            "{gait:?} support foot {l} slides at {n}"
                        );
                    }
                }
                let total: f64 = sp.iter().map(|s| s.force_desired).sum();
                assert!((total - robot.weight()).abs() < 1e-6);
                (last, last_pose) = (sp, p.pose);
            }
            assert!(max_rate <= 2f64.to_radians() + 1e-9, "{max_rate}");
            assert!(
                (p.pose[2].to_degrees() - 30.0).abs() < 0.5,
                "{gait:?} heading {}",
                p.pose[2].to_degrees()
            );
            assert_eq!(p.status(), WalkStatus::Walking);
        }
    }

    /// A wall across the way: the step under way ends, then all six feet stay down and still.
    #[test]
    fn a_wall_ahead_stops_the_walk_with_all_feet_down() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut p = avoiding(0.0, GaitKind::FourLeg);
        let start = (p.walk_start() * 1000.0).round() as u64;
        let mut wall = Obstacles {
            count: 1,
            ..Default::default()
        };
        wall.obstacles[0] = ipc_types::ObstacleReport {
            class: 5,
            reserved: 0,
            position: [7.0, 0.0, 0.0],
            size: [0.4, 16.0, 2.0],
        };
        for n in start..start + 4000 {
            wall.header.seq = n;
            p.step(&PlannerInputs {
                cycle: n,
                obstacles: Some(&wall),
                ..Default::default()
            });
        }
        assert_eq!(p.status(), WalkStatus::Stopped);
        let first = p.step(&PlannerInputs {
            cycle: start + 4000,
            ..Default::default()
        });
        for n in start + 4001..start + 12_000 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                ..Default::default()
            });
            assert!(sp.iter().all(|s| s.phase == phase::SUPPORT));
            assert!(sp.iter().zip(&first).all(|(a, b)| a.foot_pos == b.foot_pos));
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - robot.weight()).abs() < 1e-6);
        }
        assert!(p.stopped_steps >= 3);
    }

    fn posture_cfg() -> hexmesh_config::PostureConfig {
        hexmesh_config::PostureConfig {
            tilt_rate_deg_s: 1.0,
            ..posture::tests::cfg()
        }
    }

    /// The energy-optimal posture on a 10 deg slope: without a network the direct search runs
    /// over the cycles and lands on the same posture as the whole optimisation; with the shipped
    /// network the target is its answer. The torso moves there at the set rates, the feet stay
    /// continuous and reachable, and no step allocates.
    #[test]
    fn the_posture_moves_to_the_energy_optimum() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = PlannerConfig {
            posture: Some(posture_cfg()),
            ..cfg()
        };
        let slope = -10f64.to_radians();
        let est = sloped(slope);
        let net_path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../posture-net.toml");
        let net = posture::Net::load(std::path::Path::new(net_path)).unwrap();
        for with_net in [false, true] {
            let mut p = Planner::new(&c, Cycle::default(), &robot);
            if with_net {
                p.set_posture_net(net).unwrap();
            }
            let mut last = p.step(&PlannerInputs {
                cycle: 0,
                terrain: Some(&est),
                ..Default::default()
            });
            let end = (p.walk_start() * 1000.0) as u64 + 15_000;
            let (n, ()) = alloc_count::count(|| {
                for k in 1..end {
                    let sp = p.step(&PlannerInputs {
                        cycle: k,
                        terrain: Some(&est),
                        ..Default::default()
                    });
                    for l in 0..LEGS {
                        let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                        assert!(d.norm() < 2e-3, "leg {l} jumps at {k}");
                    }
                    last = sp;
                }
            });
            assert_eq!(n, 0, "allocations");
            let r = p.posture_report().unwrap();
            let want = if with_net {
                net.eval(&posture::Slope {
                    pitch: slope,
                    roll: 0.0,
                })
            } else {
                let m = energy_model(
                    &c,
                    Cycle::default(),
                    &posture_cfg(),
                    &robot,
                    POSTURE_SEARCH_DT,
                );
                posture::optimise(
                    &m,
                    posture::Slope {
                        pitch: slope,
                        roll: 0.0,
                    },
                )
                .unwrap()
            };
            assert_eq!(r.target, Some(want), "with_net {with_net}");
            assert_eq!(r.current, Some(want), "reached within 15 s");
            assert_eq!((r.searches > 0, r.net_cycles > 0), (!with_net, with_net));
            for sp in last {
                let leg = &robot.legs[sp.leg as usize];
                let q = leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
                assert!(leg.in_range(&q));
            }
        }
    }

    fn planner() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(&cfg(), Cycle::default(), &robot)
    }

    fn tripod() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(
            &PlannerConfig {
                gait: GaitKind::Tripod,
                ..cfg()
            },
            Cycle::default(),
            &robot,
        )
    }

    /// The tripod: three legs of one group swing, or all six are down; the swing groups
    /// alternate; the weight is carried throughout; feet continuous and reachable.
    #[test]
    fn the_tripod_swings_three_legs_at_a_time() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut p = tripod();
        let t0 = p.walk_start();
        let start = (t0 * 1000.0).round() as u64;
        let mut last = p.step(&PlannerInputs {
            cycle: start,
            terrain: None,
            ..Default::default()
        });
        let mut groups_seen = [false; 2];
        for n in start + 1..start + 12_000 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
                ..Default::default()
            });
            let swinging: Vec<usize> = (0..LEGS).filter(|&l| sp[l].phase == phase::SWING).collect();
            match swinging.as_slice() {
                [] => {}
                [a, b, c] => {
                    let g = TRIPODS
                        .iter()
                        .position(|t| t == &[*a, *b, *c])
                        .expect("a tripod");
                    groups_seen[g] = true;
                }
                other => panic!("cycle {n}: {other:?} swing"),
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{n}: {total}");
            for l in 0..LEGS {
                let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                assert!(d.norm() < 2e-3, "leg {l} jumps at {n}");
                let leg = &robot.legs[l];
                let q = leg.ik(&Vector3::from(sp[l].foot_pos)).unwrap();
                assert!(leg.in_range(&q), "{n} {l}");
            }
            last = sp;
        }
        assert_eq!(groups_seen, [true, true]);
        // twice the speed of the four-leg gait's, nearly: fewer legs wait in support
        assert!(
            p.speed > 1.8 * planner().speed,
            "{} vs {}",
            p.speed,
            planner().speed
        );
    }

    #[test]
    fn walking_has_two_legs_in_swing_or_six_down() {
        let mut p = planner();
        let t0 = p.walk_start();
        for k in 0..9000 {
            let sp = p.step(&PlannerInputs {
                cycle: ((t0 + k as f64 * 1e-3) * 1000.0).round() as u64,
                terrain: None,
                ..Default::default()
            });
            let swing = sp.iter().filter(|s| s.phase == phase::SWING).count();
            assert!(swing == 2 || swing == 0, "{k}: {swing}");
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - 3550.0 * 9.81).abs() < 1e-6, "{k}: {total}");
            assert!(sp.iter().all(|s| s.force_desired >= 0.0));
        }
    }

    #[test]
    fn feet_are_continuous_and_support_feet_move_back_at_body_speed() {
        let mut p = planner();
        let mut last = p.step(&PlannerInputs {
            cycle: 0,
            terrain: None,
            ..Default::default()
        });
        for n in 1..30_000u64 {
            let sp = p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
                ..Default::default()
            });
            for l in 0..LEGS {
                let d = Vector3::from(sp[l].foot_pos) - Vector3::from(last[l].foot_pos);
                assert!(d.norm() < 2e-3, "leg {l} jumps {} at cycle {n}", d.norm());
                if sp[l].phase == phase::SUPPORT && last[l].phase == phase::SUPPORT {
                    assert!((d.x / 1e-3 + p.speed).abs() < 1e-6);
                }
            }
            last = sp;
        }
    }

    #[test]
    fn every_foot_stays_reachable() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut p = planner();
        for n in (0..30_000u64).step_by(7) {
            for sp in p.step(&PlannerInputs {
                cycle: n,
                terrain: None,
                ..Default::default()
            }) {
                let leg = &robot.legs[sp.leg as usize];
                let q = leg.ik(&Vector3::from(sp.foot_pos)).unwrap();
                assert!(leg.in_range(&q), "cycle {n} leg {} q {q:?}", sp.leg);
            }
        }
    }

    #[test]
    fn transition_legs_expect_the_constant_force() {
        let mut p = planner();
        let t = p.walk_start() + 2.7; // in step 0's co-support
        let sp = p.step(&PlannerInputs {
            cycle: (t * 1000.0) as u64,
            terrain: None,
            ..Default::default()
        });
        for l in PAIRS[0] {
            assert_eq!(sp[l].phase, phase::TRANSITION);
            assert_eq!(sp[l].force_desired, 6000.0);
        }
    }

    #[test]
    fn the_rig_steps_one_leg_and_keeps_five_standing() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut c = cfg();
        (c.gait, c.rig_leg, c.step_time_s) = (GaitKind::SingleLeg, "RM".into(), 2.0);
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        let t0 = p.walk_start();
        let mut phases = std::collections::BTreeSet::new();
        for k in 0..4000u64 {
            let sp = p.step(&PlannerInputs {
                cycle: (t0 * 1000.0) as u64 + k,
                terrain: None,
                ..Default::default()
            });
            for (l, s) in sp.iter().enumerate() {
                if l == 4 {
                    phases.insert(s.phase);
                } else {
                    assert_eq!(s.phase, phase::SUPPORT);
                    assert_eq!(s.foot_pos[0], robot.stance[l][0]);
                }
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            assert!((total - robot.weight()).abs() < 1e-6, "{k}: {total}");
            if sp[4].phase == phase::TRANSITION {
                assert_eq!(sp[4].force_desired, 6000.0);
            }
        }
        assert_eq!(phases.len(), 3, "{phases:?}");
    }

    #[test]
    fn the_rig_ramp_profile_sets_the_support_force() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let mut c = cfg();
        (c.gait, c.step_time_s, c.rig_profile) = (GaitKind::SingleLeg, 2.0, RigProfile::Ramp);
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        // support starts 0.75 + 0.5 s into the period; 0.5 s later: 6000 + 4000 x 0.5
        let t = p.walk_start() + 1.75;
        let sp = p.step(&PlannerInputs {
            cycle: (t * 1000.0).round() as u64,
            terrain: None,
            ..Default::default()
        });
        assert_eq!(sp[1].phase, phase::SUPPORT);
        assert!(
            (sp[1].force_desired - 8000.0).abs() < 1e-6,
            "{}",
            sp[1].force_desired
        );
        let total: f64 = sp.iter().map(|s| s.force_desired).sum();
        assert!((total - robot.weight()).abs() < 1e-6);
    }

    #[test]
    fn a_step_allocates_nothing() {
        for mut p in [planner(), reacting()] {
            let (n, ()) = alloc_count::count(|| {
                for c in 0..20_000 {
                    std::hint::black_box(p.step(&PlannerInputs {
                        cycle: c,
                        terrain: None,
                        foot_force: Some([(c % 3000) as f64; LEGS]),
                        ..Default::default()
                    }));
                }
            });
            assert_eq!(n, 0);
        }
        // the friction cones' path: a terrain estimate and measured forces every cycle
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = PlannerConfig {
            friction: Some(hexmesh_config::FrictionConfig {
                mu_min: 0.5,
                margin: 0.6,
            }),
            ..cfg()
        };
        let mut p = Planner::new(&c, Cycle::default(), &robot);
        let mut est = sloped(0.05);
        for (l, b) in est.foot_b.iter_mut().enumerate() {
            *b = ipc_types::Vec3 {
                x: [1.2, 0.0, -1.2][l % 3],
                y: if l < 3 { 0.9 } else { -0.9 },
                z: -0.4,
            };
        }
        let (n, ()) = alloc_count::count(|| {
            for c in 0..20_000 {
                std::hint::black_box(p.step(&PlannerInputs {
                    cycle: c,
                    terrain: Some(&est),
                    foot_force_xyz: Some([[900.0, -400.0, 5800.0]; LEGS]),
                    rpy: Some([0.0, 0.05, 0.0]),
                    ..Default::default()
                }));
            }
        });
        assert_eq!(n, 0);
        assert!(p.cones.raised > 0, "the cones' path ran: {:?}", p.cones);
    }

    fn reacting() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = PlannerConfig {
            touchdown: Some(hexmesh_config::TouchdownConfig {
                force_n: 1000.0,
                search_speed_m_s: 0.05,
                search_depth_m: 0.1,
                unload_time_s: 0.25,
                lift_wait_s: 1.0,
                lift_force_n: 500.0,
            }),
            ..cfg()
        };
        Planner::new(&c, Cycle::default(), &robot)
    }

    /// The first group's feet measure their asked force through a first-order lag `tau` s
    /// (slow soft ground; infinite: they never unload), the others what they were asked: at
    /// the walk's first lift-off the group stays in support, planned nothing, and every foot
    /// holds still while the step waits; it lifts off once both carry less than 500 N, or
    /// after the 1 s limit. Returns the cycle of lift-off past the planned one, the counts.
    fn lift_off_over(tau: f64) -> (u64, Touchdowns) {
        let mut p = reacting();
        let start = p.cycle.cycles(p.walk_start());
        let g = PAIRS[0];
        let mut f = [0.0; LEGS];
        let mut last: Option<[LegSetpoint; LEGS]> = None;
        let mut lifted = None;
        for k in 0..start + 2000 {
            let sp = p.step(&PlannerInputs {
                cycle: k,
                foot_force: Some(f),
                ..Default::default()
            });
            let loaded = g.iter().any(|&l| f[l] > 500.0);
            if k >= start && lifted.is_none() {
                if g.iter().all(|&l| sp[l].phase == phase::SWING) {
                    lifted = Some(k - start);
                } else {
                    assert!(loaded, "{k}: waits only for a loaded foot");
                    for l in g {
                        assert_eq!(sp[l].phase, phase::SUPPORT, "{k}");
                        assert_eq!(sp[l].force_desired, 0.0, "{k}");
                    }
                    // the others hold still, the group rises at the search speed
                    let l = last.unwrap();
                    for j in 0..LEGS {
                        let mut want = l[j].foot_pos;
                        if g.contains(&j) && k > start {
                            want[2] += 0.05e-3;
                        }
                        for (got, want) in sp[j].foot_pos.iter().zip(want) {
                            assert!((got - want).abs() < 1e-9, "{k} leg {j}");
                        }
                    }
                }
            }
            if lifted == Some(k - start) {
                // the swing starts from where the wait left the foot
                let l = last.unwrap();
                for j in g {
                    assert!((sp[j].foot_pos[2] - l[j].foot_pos[2]).abs() < 1e-4, "{k}");
                }
            }
            for l in 0..LEGS {
                let asked = sp[l].force_desired;
                f[l] = if sp[l].phase == phase::SWING {
                    0.0
                } else if !g.contains(&l) {
                    asked
                } else if k < start - 250 {
                    3000.0
                } else {
                    // the handover and after: the force follows the asked one, lagging
                    f[l] + (asked - f[l]) * (1e-3 / tau)
                };
            }
            last = Some(sp);
        }
        (lifted.expect("lifted off"), p.touchdowns)
    }

    #[test]
    fn a_foot_still_loaded_at_lift_off_stays_in_support_while_the_step_waits() {
        // 3 kN from the handover's start, lagging 0.5 s: below 500 N after about 0.5 ln 6
        // = 0.9 s, 0.65 s past the planned lift-off, within the 1 s limit
        let (waited, n) = lift_off_over(0.5);
        assert!((600..1000).contains(&waited), "waited {waited}");
        assert_eq!((n.lift_waits, n.lift_exhausted), (2, 0));
        // never unloading: the step goes on after the limit
        let (waited, n) = lift_off_over(f64::INFINITY);
        assert!(waited.abs_diff(1000) <= 2, "waited {waited}");
        assert_eq!((n.lift_waits, n.lift_exhausted), (2, 2));
        // unloaded in time: no wait
        let (waited, n) = lift_off_over(0.005);
        assert!(waited <= 1, "waited {waited}");
        assert_eq!((n.lift_waits, n.lift_exhausted), (0, 0));
    }

    /// The walk's first `n` cycles over ground of 1e6 N/m: a swinging LF meets it at torso z
    /// `lf_ground`, the other swinging feet 2 mm above their planned touch-down (the torso's
    /// sag); feet down measure what they were asked. `each` sees every cycle's setpoints.
    fn walk_over(
        p: &mut Planner,
        lf_ground: f64,
        n: u64,
        mut each: impl FnMut(u64, &[LegSetpoint; LEGS]),
    ) {
        let mut f = [0.0; LEGS];
        for k in 0..n {
            let sp = p.step(&PlannerInputs {
                cycle: k,
                foot_force: Some(f),
                ..Default::default()
            });
            for l in 0..LEGS {
                let ground = if l == 0 { lf_ground } else { -0.398 };
                f[l] = if sp[l].phase == phase::SWING {
                    (1e6 * (ground - sp[l].foot_pos[2])).max(0.0)
                } else {
                    sp[l].force_desired
                };
            }
            let total: f64 = sp.iter().map(|s| s.force_desired).sum();
            if k > p.cycle.cycles(p.stand_end()) {
                assert!((total - p.weight).abs() < 1e-6, "{k}: {total}");
            }
            each(k, &sp);
        }
    }

    /// LF meets a 0.1 m block on its way down: it lands there, stops descending and moving
    /// along the ground (a ground point from then on), expects the transition force, and the
    /// next step goes on from where it stands; its height returns to the plan over that step.
    #[test]
    fn a_foot_meeting_the_ground_early_is_taken_into_support() {
        let mut p = reacting();
        let start = p.cycle.cycles(p.walk_start());
        let planned = start + p.cycle.cycles(p.swing_time);
        let step = p.cycle.cycles(p.cfg.step_time_s);
        let (mut landed, mut held, mut prev) = (None, None::<[f64; 3]>, None::<LegSetpoint>);
        walk_over(&mut p, -0.3, start + 2 * step, |k, sp| {
            let lf = sp[0];
            if k >= start && landed.is_none() && lf.phase == phase::TRANSITION {
                landed = Some(k);
                assert!(
                    (-0.305..=-0.3).contains(&lf.foot_pos[2]),
                    "{:?}",
                    lf.foot_pos
                );
            }
            if landed.is_some() && k < start + step {
                // the transition, then the handover (the last 0.25 s) in support
                let want = if k < start + step - 250 {
                    phase::TRANSITION
                } else {
                    phase::SUPPORT
                };
                assert_eq!(lf.phase, want, "{k}");
                if want == phase::TRANSITION {
                    assert_eq!(lf.force_desired, 6000.0);
                }
                // a ground point: it moves back at the body speed, at the height it landed
                if let Some(h) = held {
                    let dx = lf.foot_pos[0] - h[0];
                    assert!((dx + 1e-3 * 0.8 / 6.5).abs() < 1e-9, "{k}: {dx}");
                    assert_eq!(lf.foot_pos[2], h[2]);
                }
                held = Some(lf.foot_pos);
            }
            if let Some(q) = prev {
                let d = Vector3::from(lf.foot_pos) - Vector3::from(q.foot_pos);
                assert!(d.norm() < 2e-3, "LF jumps at {k}");
            }
            prev = Some(lf);
        });
        let landed = landed.expect("LF landed");
        assert!(landed + 200 < planned, "{landed} vs {planned}");
        assert_eq!(p.touchdowns.searched, 0);
        assert!(p.touchdowns.early >= 1);
        // one step later it stands at the planned height again
        assert!((prev.unwrap().foot_pos[2] + 0.4).abs() < 1e-9);
    }

    /// LF finds no ground at its planned touch-down: the step waits with every other foot
    /// still while LF searches down at the set speed; found 5 cm lower, it lands there and the
    /// walk goes on a second later. A hole deeper than the search depth: the step goes on
    /// after the search, the foot held at the limit.
    #[test]
    fn a_foot_finding_no_ground_searches_down_while_the_step_waits() {
        for (ground, depth, exhausted) in [(-0.45, 0.05, 0), (-0.7, 0.1, 1)] {
            let mut p = reacting();
            let start = p.cycle.cycles(p.walk_start());
            let planned = start + p.cycle.cycles(p.swing_time);
            let step = p.cycle.cycles(p.cfg.step_time_s);
            let (mut found, mut lr_lifts, mut last) = (None, None, None::<[LegSetpoint; LEGS]>);
            walk_over(&mut p, ground, start + 2 * step + 2500, |k, sp| {
                if k > planned && found.is_none() {
                    if sp[0].phase == phase::SWING {
                        // searching: LF descends at 0.05 m/s, every other foot holds still
                        let l = last.unwrap();
                        let dz = sp[0].foot_pos[2] - l[0].foot_pos[2];
                        assert!((dz + 0.05e-3).abs() < 1e-9, "{k}: {dz}");
                        for j in 1..LEGS {
                            assert_eq!(sp[j].foot_pos, l[j].foot_pos, "{k} leg {j}");
                            assert_eq!(sp[j].foot_vel, [0.0; 3]);
                        }
                    } else {
                        found = Some(k);
                        let z = sp[0].foot_pos[2];
                        let want = (ground - 1e-3).max(-0.5);
                        assert!((z - want).abs() < 2e-4, "{k}: {z} vs {want}");
                    }
                }
                if lr_lifts.is_none() && k > start && sp[2].phase == phase::SWING {
                    lr_lifts = Some(k);
                }
                last = Some(*sp);
            });
            let waited = found.unwrap() - planned;
            let want = (depth / 0.05 * 1000.0) as u64;
            assert!(
                waited.abs_diff(want) <= 25,
                "waited {waited} cycles, {want}"
            );
            // the next group lifts off a transition after LF's landing
            let lifts = lr_lifts.unwrap();
            assert!(lifts.abs_diff(found.unwrap() + 500) <= 2, "{lifts}");
            assert_eq!(
                (p.touchdowns.searched, p.touchdowns.exhausted),
                (1, exhausted)
            );
        }
    }

    /// The swing lands on the ground before it sinks: with the support feet estimated 3 cm
    /// sunk, the first group's planned touch-down is 3 cm above the plane they stand on, and
    /// its plan stays continuous.
    #[test]
    fn the_swing_lands_above_the_sunk_support_feet() {
        let touchdown_z = |sink: f64| {
            let mut p = reacting();
            let mut est = sloped(0.0);
            est.sinkage = [sink; LEGS];
            let start = p.cycle.cycles(p.walk_start());
            let planned = start + p.cycle.cycles(p.swing_time);
            let (mut last, mut z) = (None::<[f64; 3]>, 0.0);
            for k in 0..planned {
                let sp = p.step(&PlannerInputs {
                    cycle: k,
                    terrain: Some(&est),
                    ..Default::default()
                });
                let lf = sp[PAIRS[0][0]].foot_pos;
                if let Some(q) = last.filter(|_| k > start) {
                    let d = Vector3::from(lf) - Vector3::from(q);
                    assert!(d.norm() < 2e-3, "{k}: jumps {d:?}");
                }
                (last, z) = (Some(lf), lf[2]);
            }
            z
        };
        let dz = touchdown_z(0.03) - touchdown_z(0.0);
        assert!((dz - 0.03).abs() < 1e-4, "{dz}");
    }

    /// Repositioning on soft ground: a stepping foot loaded by the torso settling onto it as
    /// it lifts stands, planned nothing, until it carries under 500 N; then it steps on.
    #[test]
    fn a_stepping_foot_loaded_while_repositioning_stands_until_unloaded() {
        let mut p = reacting();
        let (stepping, unloads) = (0, 300);
        let mut phases = Vec::new();
        for k in 0..600u64 {
            let mut f = [0.0; LEGS];
            f[stepping] = if (20..unloads).contains(&k) {
                3000.0
            } else {
                0.0
            };
            let sp = p.step(&PlannerInputs {
                cycle: k,
                foot_force: Some(f),
                ..Default::default()
            });
            phases.push((sp[stepping].phase, sp[stepping].force_desired));
        }
        assert!(phases[..20].iter().all(|&(ph, _)| ph == phase::SWING));
        assert!(phases[20..unloads as usize]
            .iter()
            .all(|&(ph, f)| ph == phase::STAND && f == 0.0));
        assert!(phases[unloads as usize..]
            .iter()
            .all(|&(ph, _)| ph == phase::SWING));
        assert_eq!(p.touchdowns.lift_waits, 1);
    }

    /// The last quarter second of the co-support hands the next group's load to the other
    /// legs: its forces fall to nearly nothing by lift-off while the weight stays carried.
    #[test]
    fn the_group_about_to_swing_hands_its_load_over() {
        let mut p = reacting();
        let start = p.cycle.cycles(p.walk_start());
        let step = p.cycle.cycles(p.cfg.step_time_s);
        let window = start + step - 250..start + step;
        let mut last = [f64::INFINITY; 2];
        walk_over(&mut p, -0.398, start + step + 10, |k, sp| {
            // the first group's share before the walk, the second's at step 0's end
            let g = if k < start { 0 } else { 1 };
            if (start - 250..start).contains(&k) || window.contains(&k) {
                for (i, &l) in PAIRS[g].iter().enumerate() {
                    assert!(sp[l].force_desired < last[i], "{k} leg {l}");
                    last[i] = sp[l].force_desired;
                }
            } else {
                last = [f64::INFINITY; 2];
            }
            if k == start - 1 || k == start + step - 1 {
                for l in PAIRS[g] {
                    assert!(
                        sp[l].force_desired < 60.0,
                        "{k} leg {l}: {}",
                        sp[l].force_desired
                    );
                }
            }
        });
    }

    /// A support foot pushed sideways is planned the normal force its friction cone needs
    /// (`[planner.friction]`); the other feet carry the rest of the weight.
    #[test]
    fn a_foot_pushed_sideways_is_planned_inside_its_cone() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = PlannerConfig {
            friction: Some(hexmesh_config::FrictionConfig {
                mu_min: 0.5,
                margin: 0.6,
            }),
            ..cfg()
        };
        let k = (Planner::new(&c, Cycle::default(), &robot).walk_start() * 1000.0) as u64 - 500;
        let feet = Planner::new(&c, Cycle::default(), &robot).step(&PlannerInputs {
            cycle: k,
            ..Default::default()
        });
        let mut est = sloped(0.0);
        for (b, sp) in est.foot_b.iter_mut().zip(&feet) {
            *b = sp.foot_pos.into();
        }
        let plan = |xyz: [[f64; 3]; LEGS]| {
            let mut p = Planner::new(&c, Cycle::default(), &robot);
            let sp = p.step(&PlannerInputs {
                cycle: k,
                terrain: Some(&est),
                foot_force_xyz: Some(xyz),
                rpy: Some([0.0; 3]),
                ..Default::default()
            });
            (sp.map(|s| s.force_desired), p.cones)
        };
        let mut xyz = [[0.0, 0.0, 5800.0]; LEGS];
        let (plain, cones) = plan(xyz);
        assert_eq!(cones.raised, 0);
        // 2 kN sideways at mu 0.5, margin 0.6: 2000 / 0.3 N along the normal
        xyz[1][1] = 2000.0;
        let (coned, cones) = plan(xyz);
        let need = 2000.0 / 0.3;
        assert!(plain[1] < need - 500.0, "{plain:?}");
        assert!((coned[1] - need).abs() < 1e-6, "{coned:?}");
        assert_eq!((cones.raised, cones.unkept), (1, 0));
        let total: f64 = coned.iter().sum();
        assert!((total - robot.weight()).abs() < 1e-6, "{total}");
        assert!(coned.iter().all(|f| *f >= 500.0 - 1e-9), "{coned:?}");
    }

    /// The support's rigid-body spring: six feet standing 1 cm below their plan (the torso
    /// 1 cm high) ask k n d less force and no moment; a pattern no plane explains (a saddle,
    /// d ~ x y) asks nothing; a foot off the ground does not count; the damper answers the
    /// plane's rate; fewer than three feet, nothing.
    #[test]
    fn the_pose_spring_sees_the_support_plane_only() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let k = 1e4;
        let mut p = Planner::new(
            &PlannerConfig {
                pose_stiffness_n_m: k,
                ..cfg()
            },
            Cycle::default(),
            &robot,
        );
        let xy = [
            [1.6, 1.2],
            [0.0, 1.4],
            [-1.6, 1.2],
            [1.6, -1.2],
            [0.0, -1.4],
            [-1.6, -1.2],
        ];
        let plans: [FootPlan; LEGS] = core::array::from_fn(|l| FootPlan {
            pos: [xy[l][0], xy[l][1], -0.4],
            vel: [0.0; 3],
            phase: phase::SUPPORT,
            fixed: None,
            share: 1.0,
        });
        let share = [1.0; LEGS];
        let wrench = |p: &mut Planner, d: &dyn Fn(usize) -> f64, mask: u32| {
            let t = TerrainEstimate {
                foot_b: core::array::from_fn(|l| ipc_types::Vec3 {
                    x: xy[l][0],
                    y: xy[l][1],
                    z: -0.4 + d(l),
                }),
                contact_mask: mask,
                plane_valid: 1,
                ..Default::default()
            };
            let inp = PlannerInputs {
                cycle: 0,
                terrain: Some(&t),
                yaw: None,
                obstacles: None,
                foot_force: None,
                foot_force_xyz: None,
                rpy: Some([0.0; 3]),
            };
            p.pose_wrench(&inp, &plans, &share, &xy)
        };
        let w = wrench(&mut p, &|_| -0.01, 0b111111);
        assert!((w[0] + k * 6.0 * 0.01).abs() < 1e-9, "{w:?}");
        assert!(w[1].abs() < 1e-9 && w[2].abs() < 1e-9, "{w:?}");
        // a saddle: every foot off its plan, no plane through them
        let w = wrench(&mut p, &|l| 0.01 * xy[l][0] * xy[l][1], 0b111111);
        assert!(w.iter().all(|v| v.abs() < 1e-9), "{w:?}");
        // pitched 0.01 rad nose down in the support plane: the front feet high, a moment only
        let w = wrench(&mut p, &|l| 0.01 * xy[l][0], 0b111111);
        let sxx: f64 = xy.iter().map(|q| q[0] * q[0]).sum();
        assert!(
            w[0].abs() < 1e-9 && (w[1] - k * 0.01 * sxx).abs() < 1e-9,
            "{w:?}"
        );
        // LF in the air and 5 cm below its plan: only the five feet down count
        let w = wrench(&mut p, &|l| if l == 0 { -0.05 } else { 0.0 }, 0b111110);
        assert!(w.iter().all(|v| v.abs() < 1e-9), "{w:?}");
        // LF 10 cm below the others' plane (its own soft ground): left out of the plane
        let w = wrench(&mut p, &|l| if l == 0 { -0.1 } else { -0.01 }, 0b111111);
        assert!((w[0] + k * 5.0 * 0.01).abs() < 1e-6, "{w:?}");
        // two feet down: no plane, nothing asked
        let w = wrench(&mut p, &|_| -0.01, 0b000011);
        assert_eq!(w, [0.0; 3]);

        // the damper alone: the plane rising by 1 mm per cycle (1 m/s) asks b n 1 m/s, filtered
        let b = 1e3;
        let mut p = Planner::new(
            &PlannerConfig {
                pose_stiffness_n_m: 0.0,
                pose_damping_n_s_m: b,
                ..cfg()
            },
            Cycle::default(),
            &robot,
        );
        let mut w = [0.0; 3];
        for n in 0..1000 {
            w = wrench(&mut p, &|_| 1e-3 * n as f64, 0b111111);
        }
        assert!((w[0] - b * 6.0).abs() < 1e-3, "{w:?}");
        // LF lands 2 cm off the others' plane: the fitted plane jumps, its rate does not
        let before = wrench(&mut p, &|_| 1e-3 * 1000.0, 0b111110);
        let after = wrench(&mut p, &|l| 1.0 + if l == 0 { 0.02 } else { 0.0 }, 0b111111);
        assert!((before[0] - b * 5.0).abs() < 1e-3, "{before:?}");
        assert!((after[0] - b * 6.0).abs() < 1.0, "{after:?}");
    }
}
