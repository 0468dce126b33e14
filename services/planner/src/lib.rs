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
pub use online::{PostureReport, POSTURE_SEARCH_DT};
pub use stats::{PostureStats, PostureValue, RunStats};
use walk::Walk;
pub use walk::{Touchdowns, Twist, WalkStatus};

use avoid::Avoidance;
use hexmesh_config::{PlannerConfig, PostureConfig};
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
    rest_height: f64,
    weight: f64,
    com: Vector3<f64>,
    timeline: gait::Timeline,
    /// The rig's stepping leg, in `single-leg` mode.
    rig: Option<rig::Rig>,
    posture: online::TorsoPosture,
    walk: walk::Walker,
    /// Feet landed early, searched for, not found (`[planner.touchdown]`).
    pub touchdowns: Touchdowns,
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
        let gait = gait::Gait::new(cfg, robot.stance);
        Planner {
            cfg: cfg.clone(),
            cycle,
            rest_height: robot.size.z / 2.0,
            weight: robot.weight(),
            com: robot.com,
            timeline: gait::Timeline::new(gait.swing_time, cfg.stand_time_s, cfg.settle_time_s),
            rig: rig::Rig::new(cfg),
            posture: online::TorsoPosture::new(cfg, cycle, robot),
            walk: walk::Walker::new(cfg, cycle, gait),
            touchdowns: Touchdowns::default(),
            rested: [false; LEGS],
            unloading: [false; LEGS],
            cones: ConeStats::default(),
            pose: [0.0; 3],
            pose_plane: None,
        }
    }

    /// Walking, stopped (for want of a safe heading, or on a plane too steep), or not walking
    /// yet.
    pub fn status(&self) -> WalkStatus {
        match self.walk.current {
            Some(w) if w.swing.is_none() => WalkStatus::Stopped,
            Some(_) => WalkStatus::Walking,
            None => WalkStatus::Preparing,
        }
    }

    /// Body speed while walking, m/s.
    pub fn speed(&self) -> f64 {
        self.walk.gait.speed
    }

    /// Steps begun without a safe heading.
    pub fn stopped_steps(&self) -> u64 {
        self.walk.stopped_steps
    }

    /// Steps begun with every foot down because the support plane was steeper than
    /// `max_slope_deg`.
    pub fn steep_steps(&self) -> u64 {
        self.walk.steep_steps
    }

    /// The support plane is steeper than `max_slope_deg` now: the walk holds.
    pub fn too_steep(&self) -> bool {
        self.walk.steep
    }

    /// The posture chooser's state.
    pub fn posture_report(&self) -> Option<PostureReport> {
        self.posture.report()
    }

    /// The network that replaces the posture search inside its trained slopes; refused when
    /// it was trained for another gait (the search is used instead).
    pub fn set_posture_net(&mut self, net: posture::Net) -> Result<(), String> {
        self.posture.set_net(net)
    }

    /// The obstacle map (empty without `[planner.avoid]`).
    pub fn avoidance(&self) -> Option<&Avoidance> {
        self.walk.avoid.as_ref()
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
        let from = start + p.walk.gait.groups as u64 * step;
        let stride = p.walk.gait.groups as u64 * step;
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
        // never more than half the weight either way, and never moments that move the
        // centre of pressure more than half-way to the farthest support foot (a torso far off
        // its plan, as under position control, asked one foot for meganewtons)
        let reach = |axis: usize, c: f64| {
            (0..LEGS)
                .filter(|l| feet & (1 << l) != 0)
                .map(|l| (points[l][axis] - c).abs())
                .fold(0.0, f64::max)
        };
        let s = [
            0.5 * self.weight / w[0].abs(),
            0.25 * self.weight * reach(0, self.com.x) / w[1].abs(),
            0.25 * self.weight * reach(1, self.com.y) / w[2].abs(),
        ]
        .into_iter()
        .fold(1.0, f64::min);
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
        for l in (0..LEGS).filter(|&l| w.swing != Some(self.walk.gait.pair_of[l])) {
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
            if let (Some(a), Some(o)) = (&mut self.walk.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            if let Some(f) = &inp.foot_force {
                self.rest_feet(time, f);
            }
            core::array::from_fn(|l| self.foot_plan(l, time))
        } else {
            if let Some(t) = inp.terrain.filter(|t| t.plane_valid != 0) {
                // the ground's steepest slope (eq. 6, from its normal)
                let n_z = t.slope_pitch.cos() * t.slope_roll.cos();
                self.walk.slope(n_z.clamp(-1.0, 1.0).acos());
            }
            let step = self.cycle.cycles(self.cfg.step_time_s).max(1);
            let tau = inp.cycle.saturating_sub(start + self.walk.held);
            let mut w = self.walk.walk_at(tau / step, inp.yaw);
            if tau.is_multiple_of(step) {
                w.sink = self.support_sinkage(&w, inp.terrain);
            }
            let mut s = self.cycle.time_s(tau % step);
            let held = inp.foot_force.and_then(|f| {
                self.walk
                    .touch_down(&mut w, tau % step, &f, &mut self.touchdowns)
            });
            let waiting = held.is_some();
            if let Some(h) = held {
                s = h;
            }
            self.walk.current = Some(w);
            self.pose = walk::Walker::pose_at(&w, s, inp.yaw);
            if let (Some(a), Some(o)) = (&mut self.walk.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            let reacting = self.cfg.touchdown.is_some() && inp.foot_force.is_some();
            let mut plans: [FootPlan; LEGS] =
                core::array::from_fn(|l| self.walk.walk_plan(&w, l, s, reacting));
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
        self.posture.take(inp.terrain);
        let standing = time > self.stand_end();
        let (rel, height) = self.posture.pose(standing, self.timeline.settled(time));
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
            self.timeline.load_share(time)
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
mod tests;
