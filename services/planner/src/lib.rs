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
pub mod posture;
pub mod trajectory;

use avoid::{Avoidance, Decision};
use hexmesh_config::{GaitKind, PlannerConfig, RigProfile};
use hexmesh_robot::RobotModel;
use hexmesh_robot::{CYCLE_HZ, CYCLE_S};
use ipc_types::{phase, Header, LegSetpoint, Obstacles, TerrainEstimate, LEGS};
use nalgebra::{Rotation3, Vector3};

/// Leg pairs that swing together in the four-leg gait, in order: (LF, RM), (LR, RF), (LM, RR).
pub const PAIRS: [[usize; 2]; 3] = [[0, 4], [2, 3], [1, 5]];
/// The tripod gait's two groups: (LF, LR, RM), (LM, RF, RR).
pub const TRIPODS: [[usize; 3]; 2] = [[0, 2, 4], [1, 3, 5]];

#[derive(Default)]
pub struct PlannerInputs<'a> {
    /// The cycle the setpoints are for.
    pub cycle: u64,
    pub terrain: Option<&'a TerrainEstimate>,
    /// Measured torso yaw (IMU), rad; without it the planner dead-reckons its own.
    pub yaw: Option<f64>,
    /// The newest obstacle report.
    pub obstacles: Option<&'a Obstacles>,
}

/// Body twist over one step: forward speed (torso x) and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    pub v: f64,
    pub w: f64,
}

impl Twist {
    /// A ground point at body xy `p` at the step start, `s` later: its body xy and velocity.
    pub fn flow(&self, p: [f64; 2], s: f64) -> ([f64; 2], [f64; 2]) {
        if self.w.abs() < 1e-12 {
            return ([p[0] - self.v * s, p[1]], [-self.v, 0.0]);
        }
        // ground points turn about the instantaneous centre of rotation (0, v / w)
        let c = self.v / self.w;
        let (sn, cs) = (-self.w * s).sin_cos();
        let q = [p[0], p[1] - c];
        let r = [cs * q[0] - sn * q[1], sn * q[0] + cs * q[1]];
        ([r[0], r[1] + c], [self.w * r[1], -self.w * r[0]])
    }

    /// Body displacement over `s`, in the body frame at its start.
    pub fn displacement(&self, s: f64) -> [f64; 2] {
        if self.w.abs() < 1e-12 {
            return [self.v * s, 0.0];
        }
        let a = self.w * s;
        [self.v / self.w * a.sin(), self.v / self.w * (1.0 - a.cos())]
    }

    /// A body-frame vector `s` into the step, seen in the frame at its start turned back.
    fn turn(&self, d: [f64; 2], s: f64) -> [f64; 2] {
        let (sn, cs) = (-self.w * s).sin_cos();
        [cs * d[0] - sn * d[1], sn * d[0] + cs * d[1]]
    }
}

/// Where the planner stands in its walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WalkStatus {
    /// Not walking yet (repositioning, standing up, settling) or the rig.
    Preparing,
    Walking,
    /// No safe heading: all feet down until one opens.
    Stopped,
}

/// The walk of the current step.
#[derive(Debug, Clone, Copy)]
struct Walk {
    k: u64,
    twist: Twist,
    /// Every foot at the step start (body xy, a ground point when down).
    anchor: [[f64; 2]; LEGS],
    /// The swinging group's touch-down ground points, in the same frame.
    target: [[f64; 2]; LEGS],
    swing: Option<usize>,
    next: usize,
    /// Odometry at the step start: x, y, yaw (world axes).
    pose: [f64; 3],
}

pub struct Planner {
    cfg: PlannerConfig,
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
    /// Odometry (x, y, yaw; world axes from the walk's start) at the last planned cycle.
    pub pose: [f64; 3],
}

/// Time constant of the slope the torso posture is set against, s.
const SLOPE_FILTER_S: f64 = 0.5;

/// Stride sampling of the planner's own posture search (the fallback), s.
pub const POSTURE_SEARCH_DT: f64 = 0.25;

/// A new search starts when the slope has moved this far from the last one's, rad.
const RESEARCH_SLOPE: f64 = 0.5 * core::f64::consts::PI / 180.0;

/// The energy-optimal posture online: the network inside its trained slopes, else the direct
/// search, one evaluation per cycle; the torso moves to the target at limited rates.
#[derive(Debug, Clone)]
struct PostureState {
    model: posture::EnergyModel,
    net: Option<posture::Net>,
    search: Option<posture::Search>,
    target: Option<posture::Posture>,
    current: Option<posture::Posture>,
    /// Largest change per cycle: m, rad.
    rate: [f64; 2],
    net_cycles: u64,
    searches: u64,
    /// The last search found no feasible posture (the target is kept).
    infeasible: bool,
    /// Height added to the target to keep the safety zone against the estimated ground, m.
    lift: f64,
}

/// How fast the safety-zone lift answers a clearance deficit, and gives way again once the
/// torso clears: m/s per m of deficit or surplus, 1 / s.
const LIFT_RISE: f64 = 5.0;
const LIFT_FALL: f64 = 0.2;

/// What the posture chooser did, for the planner's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PostureReport {
    pub current: Option<posture::Posture>,
    pub target: Option<posture::Posture>,
    pub net_cycles: u64,
    pub searches: u64,
    pub infeasible: bool,
    /// Height added for the safety zone against the estimated ground, m.
    pub lift: f64,
}

/// The planner's statistics file (`planner.json`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    pub cycles: u64,
    pub stale_terrain: u64,
    pub obstacle_reports: u64,
    /// Steps begun with no safe heading (all feet kept down).
    pub stopped_steps: u64,
    pub mapped_obstacles: usize,
    /// The energy-optimal posture at the end, its target, and how it was chosen.
    pub posture: Option<PostureStats>,
}

/// A posture in a statistics file: height m, pitch (nose up) and roll deg.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureValue {
    pub height_m: f64,
    pub pitch_up_deg: f64,
    pub roll_deg: f64,
}

/// [`PostureReport`] in a statistics file.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PostureStats {
    pub current: Option<PostureValue>,
    pub target: Option<PostureValue>,
    pub net_cycles: u64,
    pub searches: u64,
    pub infeasible: bool,
    pub lift_m: f64,
}

impl From<PostureReport> for PostureStats {
    fn from(r: PostureReport) -> Self {
        let show = |p: Option<posture::Posture>| {
            p.map(|p| PostureValue {
                height_m: p.height,
                pitch_up_deg: -p.pitch.to_degrees(),
                roll_deg: p.roll.to_degrees(),
            })
        };
        PostureStats {
            current: show(r.current),
            target: show(r.target),
            net_cycles: r.net_cycles,
            searches: r.searches,
            infeasible: r.infeasible,
            lift_m: r.lift,
        }
    }
}

/// One leg's plan at one instant, before forces.
#[derive(Debug, Clone, Copy)]
struct FootPlan {
    pos: [f64; 3],
    vel: [f64; 3],
    phase: u32,
    /// A desired force set by the plan (the rig's profiles), not by the distribution.
    fixed: Option<f64>,
}

impl PostureState {
    /// The safety zone (eq. 7-10) against the ground the estimator sees: a soft patch under
    /// one foot or a bump the stride model does not know can bring the torso nearer than
    /// `min_clearance_m`; then the target height rises (integral action) until it clears, and
    /// sinks back once it is not needed.
    fn guard(&mut self, clearance: Option<f64>) {
        let c = self.model.config();
        if let Some(clear) = clearance.filter(|c| c.is_finite()) {
            let most = c.max_height_m - c.min_height_m;
            let deficit = c.min_clearance_m - clear;
            let gain = if deficit > 0.0 { LIFT_RISE } else { LIFT_FALL };
            self.lift = (self.lift + gain * deficit * CYCLE_S).clamp(0.0, most);
        }
    }

    /// Updates the target for `slope`: the network when it covers the slope, else one step of
    /// the direct search (restarted when the slope has moved on).
    fn choose(&mut self, slope: &posture::Slope) {
        if let Some(net) = self.net.filter(|n| n.in_range(slope)) {
            self.target = Some(self.model.limit(&net.eval(slope), slope));
            self.net_cycles += 1;
            self.search = None;
            return;
        }
        let moved = |s: &posture::Search| {
            let o = s.slope();
            (o.pitch - slope.pitch)
                .abs()
                .max((o.roll - slope.roll).abs())
                > RESEARCH_SLOPE
        };
        if self.search.as_ref().is_none_or(moved) {
            self.search = Some(posture::Search::new(*slope));
            self.searches += 1;
        }
        if let Some(s) = &mut self.search {
            if let Some(done) = s.advance(&self.model, 1) {
                match done {
                    Some(p) => (self.target, self.infeasible) = (Some(p), false),
                    None => self.infeasible = true,
                }
            }
        }
    }
}

impl Planner {
    pub fn new(cfg: &PlannerConfig, robot: &RobotModel) -> Self {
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
                model: posture::EnergyModel::new(cfg, pc, robot, POSTURE_SEARCH_DT),
                net: None,
                search: None,
                target: None,
                current: None,
                rate: [
                    pc.height_rate_m_s * CYCLE_S,
                    pc.tilt_rate_deg_s.to_radians() * CYCLE_S,
                ],
                net_cycles: 0,
                searches: 0,
                infeasible: false,
                lift: 0.0,
            }),
            avoid: cfg.avoid.as_ref().map(Avoidance::new),
            walk: None,
            stopped_steps: 0,
            pose: [0.0; 3],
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

    fn cycles(t: f64) -> u64 {
        (t * CYCLE_HZ).round() as u64
    }

    /// Support time of each foot per gait cycle, s.
    fn support_time(&self) -> f64 {
        self.groups as f64 * self.cfg.step_time_s - self.swing_time
    }

    /// The twist and swing group of step `next`, from pose (x, y, yaw): the goal or the avoiding
    /// heading within the yaw-rate limit, scaled down so that no foot travels more than the step
    /// length over its support; `None` to stop.
    fn choose(&mut self, pose: [f64; 3]) -> Option<Twist> {
        let v = self.speed;
        let Some(a) = &mut self.avoid else {
            return Some(Twist { v, w: 0.0 });
        };
        let heading = match a.decide(pose) {
            Decision::Heading(h) => h,
            Decision::Stop => return None,
        };
        let max = a.max_yaw_rate();
        let w = (avoid::wrap(heading - pose[2]) / self.cfg.step_time_s).clamp(-max, max);
        // below 1e-5 rad/s (0.03 deg a step) go straight: a centre of rotation kilometres away
        // would cost the flow its precision
        let w = if w.abs() < 1e-5 { 0.0 } else { w };
        // a ground point at p moves at |(v - w y, w x)| relative to the body
        let mid = self.x_hi - self.cfg.step_length / 2.0;
        let fastest = self
            .stance
            .iter()
            .map(|st| (v - w * st[1]).hypot(w * (st[0] + mid)))
            .fold(0.0, f64::max);
        let k = if fastest > v { v / fastest } else { 1.0 };
        Some(Twist { v: k * v, w: k * w })
    }

    /// Touch-down points of group `g` under `twist`: passing the stance point half-way through
    /// support.
    fn targets(&self, g: usize, twist: &Twist, target: &mut [[f64; 2]; LEGS]) {
        let mid = self.x_hi - self.cfg.step_length / 2.0;
        let back = -(self.swing_time + self.support_time() / 2.0);
        for l in (0..LEGS).filter(|&l| self.pair_of[l] == g) {
            let st = self.stance[l];
            target[l] = twist.flow([st[0] + mid, st[1]], back).0;
        }
    }

    /// Starts step `k` of a walk from `anchor` at `pose`.
    fn begin(&mut self, k: u64, anchor: [[f64; 2]; LEGS], next: usize, pose: [f64; 3]) -> Walk {
        let twist = self.choose(pose);
        let mut w = Walk {
            k,
            twist: twist.unwrap_or_default(),
            anchor,
            target: anchor,
            swing: twist.map(|_| next),
            next,
            pose,
        };
        match w.swing {
            Some(g) => {
                self.targets(g, &w.twist, &mut w.target);
                w.next = (g + 1) % self.groups;
            }
            None => self.stopped_steps += 1,
        }
        w
    }

    /// The walk at step `k`, advanced from the current one (or begun at the walk's start).
    fn walk_at(&mut self, k: u64, yaw: Option<f64>) -> Walk {
        let current = self.walk.filter(|w| w.k <= k);
        let mut w = match current {
            Some(w) => w,
            None => {
                let anchor = core::array::from_fn(|l| {
                    let st = self.stance[l];
                    [st[0] + self.start_offset(self.pair_of[l]), st[1]]
                });
                let w = self.begin(0, anchor, 0, [0.0, 0.0, yaw.unwrap_or(0.0)]);
                self.walk = Some(w);
                w
            }
        };
        let t = self.cfg.step_time_s;
        while w.k < k {
            let anchor = core::array::from_fn(|l| {
                let from = if w.swing == Some(self.pair_of[l]) {
                    w.target[l]
                } else {
                    w.anchor[l]
                };
                w.twist.flow(from, t).0
            });
            let pose = Self::pose_at(&w, t, yaw);
            w = self.begin(w.k + 1, anchor, w.next, pose);
            self.walk = Some(w);
        }
        w
    }

    /// Odometry pose `s` into the walk's step.
    fn pose_at(w: &Walk, s: f64, yaw: Option<f64>) -> [f64; 3] {
        let d = w.twist.displacement(s);
        let (sn, cs) = w.pose[2].sin_cos();
        [
            w.pose[0] + cs * d[0] - sn * d[1],
            w.pose[1] + sn * d[0] + cs * d[1],
            yaw.unwrap_or(w.pose[2] + w.twist.w * s),
        ]
    }

    /// One foot `s` into the walk's step.
    fn walk_plan(&self, w: &Walk, leg: usize, s: f64) -> FootPlan {
        let st_z = -self.cfg.body_height;
        let tw = &w.twist;
        if w.swing == Some(self.pair_of[leg]) {
            if s < self.swing_time {
                let u = s / self.swing_time;
                let (q0, q1) = (w.anchor[leg], w.target[leg]);
                let d = [q1[0] - q0[0], q1[1] - q0[1]];
                let (c, dc) = trajectory::cycloid(u);
                let (l, dl) = trajectory::lift(u);
                let (p, gv) = tw.flow([q0[0] + d[0] * c, q0[1] + d[1] * c], s);
                let rel = tw.turn(d, s);
                let k = dc / self.swing_time;
                return FootPlan {
                    pos: [p[0], p[1], st_z + self.cfg.lift_height * l],
                    vel: [
                        gv[0] + rel[0] * k,
                        gv[1] + rel[1] * k,
                        self.cfg.lift_height * dl / self.swing_time,
                    ],
                    phase: phase::SWING,
                    fixed: None,
                };
            }
            let (p, v) = tw.flow(w.target[leg], s);
            return FootPlan {
                pos: [p[0], p[1], st_z],
                vel: [v[0], v[1], 0.0],
                phase: phase::TRANSITION,
                fixed: None,
            };
        }
        let (p, v) = tw.flow(w.anchor[leg], s);
        FootPlan {
            pos: [p[0], p[1], st_z],
            vel: [v[0], v[1], 0.0],
            phase: phase::SUPPORT,
            fixed: None,
        }
    }

    /// Takes the cycle's support plane into the low-passed slope. The feet are planned on the
    /// plane they stand on (eq. 4-5), not on the ground before they sank (`slope_pitch`): the
    /// torso's attitude against its feet is what the legs set.
    fn filter_slope(&mut self, terrain: Option<&TerrainEstimate>) {
        if let Some(t) = terrain.filter(|t| t.plane_valid == 1) {
            let k = CYCLE_S / SLOPE_FILTER_S;
            let (pitch, roll) = hexmesh_robot::geometry::Plane {
                a: t.plane,
                residual: t.residual,
            }
            .slope();
            let now = [pitch, roll];
            self.clearance = Some(t.clearance);
            self.slope = Some(match self.slope {
                Some(f) => [f[0] + k * (now[0] - f[0]), f[1] + k * (now[1] - f[1])],
                None => now,
            });
        }
    }

    /// The torso's attitude against the ground frame the feet are planned in (rel = R_g^T R_t)
    /// and its height, once standing: the energy-optimal posture, or `torso_pitch_deg` and
    /// `torso_roll_deg` taken on over the settle phase, or parallel at `body_height`.
    fn torso_pose(&mut self, time: f64) -> (Rotation3<f64>, f64) {
        let level = (Rotation3::identity(), self.cfg.body_height);
        let Some(slope) = self.slope else {
            return level;
        };
        if time <= self.stand_end() {
            return level;
        }
        if let Some(ps) = &mut self.posture {
            let s = posture::Slope {
                pitch: slope[0],
                roll: slope[1],
            };
            ps.choose(&s);
            ps.guard(self.clearance);
            let parallel = posture::Posture {
                height: self.cfg.body_height,
                pitch: s.pitch,
                roll: s.roll,
            };
            let mut target = ps.target.unwrap_or(parallel);
            let top = ps.model.config().max_height_m;
            target.height = (target.height + ps.lift).min(top);
            let cur = ps.current.get_or_insert(parallel);
            let step = |v: &mut f64, to: f64, max: f64| *v += (to - *v).clamp(-max, max);
            step(&mut cur.height, target.height, ps.rate[0]);
            step(&mut cur.pitch, target.pitch, ps.rate[1]);
            step(&mut cur.roll, target.roll, ps.rate[1]);
            let rel = posture::attitude(s.roll, s.pitch).inverse()
                * posture::attitude(cur.roll, cur.pitch);
            return (rel, cur.height);
        }
        let (pitch, roll) = (self.cfg.torso_pitch_deg, self.cfg.torso_roll_deg);
        if pitch.is_none() && roll.is_none() {
            return level;
        }
        let w =
            trajectory::cycloid(((time - self.stand_end()) / self.cfg.settle_time_s).min(1.0)).0;
        // from parallel to the ground towards the targets; rpy pitch is positive nose down
        let to = |target: Option<f64>, ground: f64| {
            target.map_or(ground, |t| ground + w * (t.to_radians() - ground))
        };
        let torso = posture::attitude(to(roll, slope[1]), to(pitch.map(|p| -p), slope[0]));
        (
            posture::attitude(slope[1], slope[0]).inverse() * torso,
            self.cfg.body_height,
        )
    }

    /// The posture chooser's state.
    pub fn posture_report(&self) -> Option<PostureReport> {
        self.posture.as_ref().map(|p| PostureReport {
            current: p.current,
            target: p.target,
            net_cycles: p.net_cycles,
            searches: p.searches,
            infeasible: p.infeasible,
            lift: p.lift,
        })
    }

    /// The network that replaces the posture search inside its trained slopes; refused when
    /// it was trained for another gait (the search is used instead).
    pub fn set_posture_net(&mut self, net: posture::Net) -> Result<(), String> {
        if net.gait != self.cfg.gait {
            return Err(format!(
                "the posture network was trained for the {:?} gait, this walk is {:?}: \
                 using the direct search (retrain with hexmesh posture-train)",
                net.gait, self.cfg.gait
            ));
        }
        if let Some(p) = &mut self.posture {
            p.net = Some(net);
        }
        Ok(())
    }

    /// The rig leg in `single-leg` mode at rig time `tau`: swing in place for the first half of
    /// the step without the transition, then transition, then support.
    fn rig_step(&self, st: [f64; 2], tau: f64) -> FootPlan {
        let t = self.cfg.step_time_s;
        let t_sw = (t - self.cfg.transition_time_s) / 2.0;
        let s = tau.rem_euclid(t);
        let h = self.cfg.body_height;
        if s < t_sw {
            let (l, dl) = trajectory::lift(s / t_sw);
            FootPlan {
                pos: [st[0], st[1], -h + self.cfg.lift_height * l],
                vel: [0.0, 0.0, self.cfg.lift_height * dl / t_sw],
                phase: phase::SWING,
                fixed: None,
            }
        } else {
            let support = s - t_sw - self.cfg.transition_time_s;
            let f0 = self.cfg.transition_force;
            FootPlan {
                pos: [st[0], st[1], -h],
                vel: [0.0; 3],
                phase: if support < 0.0 {
                    phase::TRANSITION
                } else {
                    phase::SUPPORT
                },
                fixed: match self.cfg.rig_profile {
                    _ if support < 0.0 => None,
                    RigProfile::Distribution => None,
                    RigProfile::Ramp => Some(f0 + self.cfg.rig_ramp * support),
                    RigProfile::Accelerating => Some(f0 + self.cfg.rig_accel * support * support),
                },
            }
        }
    }

    /// Starting x offset of group `p` (zero on the rig: nothing walks): group 0 lifts off at
    /// x_hi - a, group p has been down for (n - p) t - t_sw, moving back at the body speed.
    fn start_offset(&self, p: usize) -> f64 {
        if self.rig.is_some() {
            0.0
        } else if p == 0 {
            self.x_hi - self.cfg.step_length
        } else {
            let down = (self.groups - p) as f64 * self.cfg.step_time_s - self.swing_time;
            self.x_hi - self.speed * down
        }
    }

    fn reposition_end(&self) -> f64 {
        self.swing_time
    }

    fn stand_end(&self) -> f64 {
        self.reposition_end() + self.cfg.stand_time_s
    }

    /// Time walking starts, s.
    pub fn walk_start(&self) -> f64 {
        self.stand_end() + self.cfg.settle_time_s
    }

    fn foot_plan(&self, leg: usize, time: f64) -> FootPlan {
        let st = self.stance[leg];
        let p = self.pair_of[leg];
        let h = self.cfg.body_height;
        let rest = self.rest_height;
        if time < self.reposition_end() {
            // torso on the ground: the groups step to their starting offsets
            let x0 = self.start_offset(p);
            if x0.abs() < 1e-9 {
                return FootPlan {
                    pos: [st[0], st[1], -rest],
                    vel: [0.0; 3],
                    phase: phase::STAND,
                    fixed: None,
                };
            }
            let u = time / self.swing_time;
            let (c, dc) = trajectory::cycloid(u);
            let (l, dl) = trajectory::lift(u);
            let lift = self.cfg.lift_height / 2.0;
            return FootPlan {
                pos: [st[0] + x0 * c, st[1], -rest + lift * l],
                vel: [x0 * dc / self.swing_time, 0.0, lift * dl / self.swing_time],
                phase: phase::SWING,
                fixed: None,
            };
        }
        let x0 = self.start_offset(p);
        // past the settle phase only the rig comes here (walking feet come from walk_plan)
        if time < self.walk_start() || self.rig.is_none() {
            let u = ((time - self.reposition_end()) / self.cfg.stand_time_s).min(1.0);
            let (c, dc) = trajectory::cycloid(u);
            let z = -rest - (h - rest) * c;
            let vz = if time < self.stand_end() {
                -(h - rest) * dc / self.cfg.stand_time_s
            } else {
                0.0
            };
            return FootPlan {
                pos: [st[0] + x0, st[1], z],
                vel: [0.0, 0.0, vz],
                phase: phase::STAND,
                fixed: None,
            };
        }
        if self.rig == Some(leg) {
            return self.rig_step(st, time - self.walk_start());
        }
        FootPlan {
            pos: [st[0], st[1], -h],
            vel: [0.0; 3],
            phase: phase::SUPPORT,
            fixed: None,
        }
    }

    /// Fraction of the weight the feet carry while standing up (the torso rests on the ground).
    fn load_share(&self, time: f64) -> f64 {
        if time < self.reposition_end() {
            0.0
        } else {
            trajectory::cycloid((time - self.reposition_end()) / self.cfg.stand_time_s).0
        }
    }

    /// The six setpoints for `inp.cycle` (cycles come in order; a cycle before the current
    /// step restarts the walk).
    pub fn step(&mut self, inp: &PlannerInputs) -> [LegSetpoint; LEGS] {
        let time = inp.cycle as f64 * CYCLE_S;
        let start = Self::cycles(self.walk_start());
        let mut plans: [FootPlan; LEGS] = if self.rig.is_some() || inp.cycle < start {
            // the torso stands where the walk will start: obstacles seen meanwhile count
            self.pose = [0.0, 0.0, inp.yaw.unwrap_or(0.0)];
            if let (Some(a), Some(o)) = (&mut self.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            core::array::from_fn(|l| self.foot_plan(l, time))
        } else {
            let step = Self::cycles(self.cfg.step_time_s).max(1);
            let tau = inp.cycle - start;
            let w = self.walk_at(tau / step, inp.yaw);
            let s = (tau % step) as f64 * CYCLE_S;
            self.pose = Self::pose_at(&w, s, inp.yaw);
            if let (Some(a), Some(o)) = (&mut self.avoid, inp.obstacles) {
                a.observe(o, self.pose);
            }
            core::array::from_fn(|l| self.walk_plan(&w, l, s))
        };
        // the torso pitched by `rel` against the ground: feet in the torso frame, R_y(rel)^T p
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
        // foot positions for the distribution: measured (frame B) when known, else planned
        let points: [[f64; 2]; LEGS] = core::array::from_fn(|l| match inp.terrain {
            Some(t) => [t.foot_b[l][0], t.foot_b[l][1]],
            None => [plans[l].pos[0], plans[l].pos[1]],
        });
        let mut force = [0.0; LEGS];
        let mut free = [false; LEGS];
        let mut down = 0;
        for l in 0..LEGS {
            match (plans[l].fixed, plans[l].phase) {
                (Some(f), _) => force[l] = f,
                (None, phase::TRANSITION) => force[l] = self.cfg.transition_force,
                (None, phase::SUPPORT | phase::STAND) => {
                    free[l] = true;
                    down += 1;
                }
                _ => {}
            }
        }
        let share = if plans.iter().any(|p| p.phase == phase::STAND) {
            self.load_share(time)
        } else {
            1.0
        };
        if down >= 3 && share > 0.0 {
            // the floor cannot be kept (centre of mass at the support's edge): least-norm,
            // clamped below at zero; no solution at all (collinear feet): nothing asked
            if distribution::distribute_with_floor(
                &points,
                &free,
                &mut force,
                [self.com.x, self.com.y],
                self.weight,
                self.cfg.force_floor_n,
            ) == distribution::Floor::NoSolution
            {
                force = [0.0; LEGS];
            }
            for f in force.iter_mut() {
                *f = (*f * share).max(0.0);
            }
        }
        core::array::from_fn(|l| LegSetpoint {
            header: Header {
                seq: inp.cycle,
                robot_time_ns: inp.cycle * 1_000_000,
                publish_time_ns: 0,
            },
            foot_pos: plans[l].pos,
            foot_vel: plans[l].vel,
            force_desired: force[l],
            phase: plans[l].phase,
            leg: l as u32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
        }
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
        let mut p = Planner::new(&c, &robot);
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
        let mut p = Planner::new(&cfg, &robot);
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
            let mut p = Planner::new(&c, &robot);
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
                let m = posture::EnergyModel::new(&c, &posture_cfg(), &robot, POSTURE_SEARCH_DT);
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
        Planner::new(&cfg(), &robot)
    }

    fn tripod() -> Planner {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        Planner::new(
            &PlannerConfig {
                gait: GaitKind::Tripod,
                ..cfg()
            },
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
        let mut p = Planner::new(&c, &robot);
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
        let mut p = Planner::new(&c, &robot);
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
        let mut p = planner();
        let (n, ()) = alloc_count::count(|| {
            for c in 0..20_000 {
                std::hint::black_box(p.step(&PlannerInputs {
                    cycle: c,
                    terrain: None,
                    ..Default::default()
                }));
            }
        });
        assert_eq!(n, 0);
    }
}
