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

use crate::Planner;
use hexmesh_config::{GaitKind, PlannerConfig, PostureConfig};
use hexmesh_robot::geometry::{self, nesm};
use hexmesh_robot::{CylinderModel, RobotModel};
use hexmesh_robot::{CYCLE_HZ, CYCLE_S};
use ipc_types::{phase, LEGS};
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

/// Below this piston speed a cylinder is holding: its spool dithers both ways, m/s.
const HOLD_SPEED: f64 = 1e-3;

/// Chamber pressures of a cylinder pushing `push` N through a critical-centre valve at supply
/// `p_s`, extending or retracting: the steady state of the matched metering edges,
/// (p_s - p_in) / p_out = (A_in / A_out)^2, with a chamber that would go below zero at zero.
pub fn chambers(c: &CylinderModel, push: f64, extend: bool, p_s: f64) -> (f64, f64) {
    let (a, b) = (c.area_a, c.area_b);
    if extend {
        let r2 = (a / b).powi(2);
        let p_b = (p_s * a - push) / (r2 * a + b);
        if p_b < 0.0 {
            (push / a, 0.0)
        } else {
            (p_s - r2 * p_b, p_b)
        }
    } else {
        let rho = (b / a).powi(2);
        let p_a = (push + p_s * b) / (a + rho * b);
        if p_a < 0.0 {
            (0.0, -push / b)
        } else {
            (p_a, p_s - rho * p_a)
        }
    }
}

/// The supply pressure a cylinder alone makes a load-sensing pump settle at: the fixed point
/// of p_s = p_in(p_s) + margin, p_in the chamber the valve feeds (there the return chamber
/// never empties: it stays at margin D / (r^2 A_A) extending).
pub fn supply_for(c: &CylinderModel, push: f64, extend: bool, margin: f64) -> f64 {
    let (a, b) = (c.area_a, c.area_b);
    // p_in = alpha p_s + beta
    let (alpha, beta) = if extend {
        let d = (a / b).powi(2) * a + b;
        (b / d, (a / b).powi(2) * push / d)
    } else {
        let e = a + (b / a).powi(2) * b;
        (a / e, -(b / a).powi(2) * push / e)
    };
    (beta + margin) / (1.0 - alpha)
}

/// Weight of the nominal height in [`EnergyModel::cost`].
pub const HEIGHT_PREFERENCE: f64 = 0.01;

/// Most samples of one stride.
pub const MAX_SAMPLES: usize = 400;

#[derive(Debug, Clone, Copy, Default)]
struct Foot {
    /// Planned foot in the ground frame, height offset above -h (the swing's lift).
    xy: [f64; 2],
    lift: f64,
    vel: [f64; 3],
    force: f64,
    down: bool,
}

/// The stride's planned feet, sampled once; evaluating a posture allocates nothing.
#[derive(Debug, Clone)]
pub struct EnergyModel {
    robot: RobotModel,
    cfg: PostureConfig,
    samples: Box<[[Foot; LEGS]]>,
    /// Per leg, the inward horizontal foot force per unit vertical force (`contact_ratio`).
    inward: [[f64; 2]; LEGS],
    dt: f64,
    /// The launch file's `body_height`, m.
    nominal: f64,
}

/// The attitude of a torso at `roll`, `pitch` (eq. 2 without yaw).
pub fn attitude(roll: f64, pitch: f64) -> Rotation3<f64> {
    geometry::attitude(roll, pitch, 0.0)
}

impl EnergyModel {
    /// Samples one stride (every group swings once) of the planner's straight walk, every
    /// `dt` s.
    pub fn new(planner: &PlannerConfig, cfg: &PostureConfig, robot: &RobotModel, dt: f64) -> Self {
        let mut pc = planner.clone();
        (pc.avoid, pc.posture) = (None, None);
        (pc.torso_pitch_deg, pc.torso_roll_deg) = (None, None);
        let mut p = Planner::new(&pc, robot);
        let start = Planner::cycles(p.walk_start());
        let step = Planner::cycles(pc.step_time_s);
        // one gait cycle after the first, when every group has swung
        let from = start + p.groups as u64 * step;
        let stride = p.groups as u64 * step;
        let every = ((dt * CYCLE_HZ).round() as u64).max(1);
        let n = (stride / every).min(MAX_SAMPLES as u64);
        let samples = (0..n)
            .map(|k| {
                let sp = p.step(&crate::PlannerInputs {
                    cycle: from + k * every,
                    ..Default::default()
                });
                core::array::from_fn(|l| Foot {
                    xy: [sp[l].foot_pos[0], sp[l].foot_pos[1]],
                    lift: sp[l].foot_pos[2] + pc.body_height,
                    vel: sp[l].foot_vel,
                    force: sp[l].force_desired,
                    down: sp[l].phase != phase::SWING,
                })
            })
            .collect();
        let [along, across] = cfg.contact_ratio;
        // the middle legs stand abreast of the centre: no force along the torso
        let sign = |v: f64| if v.abs() < 0.1 { 0.0 } else { v.signum() };
        let inward = robot
            .stance
            .map(|s| [-sign(s[0]) * along, -sign(s[1]) * across]);
        EnergyModel {
            robot: robot.clone(),
            cfg: cfg.clone(),
            samples,
            inward,
            dt: every as f64 * CYCLE_S,
            nominal: planner.body_height,
        }
    }

    pub fn config(&self) -> &PostureConfig {
        &self.cfg
    }

    /// Samples and their spacing, s.
    pub fn resolution(&self) -> (usize, f64) {
        (self.samples.len(), self.dt)
    }

    /// Torso clearance above the plane at `rel`, the torso's attitude against it (eq. 7-10 at
    /// every bottom corner).
    fn clearance(&self, h: f64, rel: &Rotation3<f64>) -> f64 {
        geometry::clearance(&self.robot.size, |c| h + (rel * c).z)
    }

    /// The stride at posture `p` on `slope`.
    pub fn evaluate(&self, p: &Posture, slope: &Slope) -> Evaluation {
        let hy = &self.robot.hydraulics;
        let ground = attitude(slope.roll, slope.pitch);
        let torso = attitude(p.roll, p.pitch);
        // feet planned in the ground frame, seen from the torso: R_t^T R_g p
        let rel = ground.inverse() * torso;
        let to_torso = rel.inverse();
        let to_torso_w = torso.inverse();
        let mut out = Evaluation {
            energy: 0.0,
            min_clearance: self.clearance(p.height, &rel),
            min_nesm: f64::INFINITY,
            peak_pressure: 0.0,
            mean_pressure: 0.0,
            mean_flow: 0.0,
            reachable: true,
        };
        let com_w = torso * self.robot.com;
        for s in self.samples.iter() {
            let mut p_need = 0.0f64;
            let mut cyl = [(0.0, 0.0, 0.0); 3 * LEGS];
            let mut support = [Vector3::zeros(); LEGS];
            let mut n = 0;
            for (l, f) in s.iter().enumerate() {
                let leg = &self.robot.legs[l];
                let pos = to_torso * Vector3::new(f.xy[0], f.xy[1], -p.height + f.lift);
                let vel = to_torso * Vector3::from(f.vel);
                let q = match leg.ik(&pos) {
                    Ok(q) if leg.in_range(&q) => q,
                    _ => {
                        out.reachable = false;
                        return out;
                    }
                };
                let (_, jac) = leg.fk_jacobian(&q);
                let qd = jac.try_inverse().unwrap_or_else(Matrix3::zeros) * vel;
                // the ground pushes the foot up with `force` and inward with its share of it
                let [ix, iy] = if f.down { self.inward[l] } else { [0.0; 2] };
                let tau = jac.transpose() * (to_torso_w * (Vector3::new(ix, iy, 1.0) * f.force));
                for k in 0..3 {
                    let c = &self.robot.cylinders[k];
                    let (_, lever) = c.length(q[k]);
                    let xd = lever * qd[k];
                    // the cylinder holds the joint against the foot's torque
                    let push = -tau[k] / lever;
                    let m = hy.load_sensing_margin;
                    // a holding spool dithers: half the time each way
                    let need = if xd.abs() < HOLD_SPEED {
                        0.5 * (supply_for(c, push, true, m) + supply_for(c, push, false, m))
                    } else {
                        supply_for(c, push, xd > 0.0, m)
                    };
                    cyl[l * 3 + k] = (push, xd, need);

                    p_need = p_need.max(need);
                }
                if f.down {
                    support[n] = torso * pos;
                    n += 1;
                }
            }
            out.peak_pressure = out.peak_pressure.max(p_need - hy.load_sensing_margin);

            let p_s = p_need.clamp(hy.standby_pressure, hy.supply_max);
            let mut flow = 0.0;
            for (i, &(push, xd, _)) in cyl.iter().enumerate() {
                let c = &self.robot.cylinders[i % 3];
                let (p_a, p_b) = chambers(c, push, xd >= 0.0, p_s);
                let q_in = if xd > 0.0 {
                    c.area_a * xd
                } else {
                    -c.area_b * xd
                };
                flow += q_in + hy.leakage * (p_a - p_b).abs();
            }
            out.energy += p_s * flow * self.dt;
            out.mean_pressure += p_s / self.samples.len() as f64;
            out.mean_flow += flow / self.samples.len() as f64;
            // the stability margin over the support feet, in the world's axes
            if let Some(m) = nesm::nesm(&support[..n], &com_w) {
                out.min_nesm = out.min_nesm.min(m.nesm);
            } else {
                out.min_nesm = f64::NEG_INFINITY;
            }
        }
        out
    }

    /// What the search minimises: the energy of a feasible posture (infinity otherwise), plus
    /// 1 % of it per (0.25 m)^2 away from the nominal height, so that among postures of nearly
    /// the same energy (the energy hardly depends on height here) the nominal one is chosen.
    pub fn cost(&self, p: &Posture, slope: &Slope) -> f64 {
        let e = self.evaluate(p, slope);
        let hy = &self.robot.hydraulics;
        if e.feasible(&self.cfg, hy.supply_max, hy.load_sensing_margin) {
            e.energy * (1.0 + HEIGHT_PREFERENCE * ((p.height - self.nominal) / 0.25).powi(2))
        } else {
            f64::INFINITY
        }
    }

    /// `p` within the searched limits on `slope`.
    pub fn limit(&self, p: &Posture, slope: &Slope) -> Posture {
        Search::clamp(self, slope, *p)
    }

    /// Posture limits searched: height, and attitude relative to the slope, rad.
    fn bounds(&self) -> ([f64; 2], f64) {
        (
            [self.cfg.min_height_m, self.cfg.max_height_m],
            self.cfg.max_tilt_deg.to_radians(),
        )
    }
}

/// The direct optimisation, in steps: a coarse grid over height x pitch x roll, then a pattern
/// search that halves its steps down to 1 mm and 0.1 deg. Each [`Search::advance`] call makes at
/// most the evaluations it is given, so that the planner can spread it over its cycles.
#[derive(Debug, Clone)]
pub struct Search {
    slope: Slope,
    grid: usize,
    best: Option<(Posture, f64)>,
    step: [f64; 3],
    /// Pattern search: the next of its probes and whether this sweep improved.
    probe: usize,
    improved: bool,
}

const GRID: [usize; 3] = [7, 9, 5];

impl Search {
    pub fn new(slope: Slope) -> Self {
        Search {
            slope,
            grid: 0,
            best: None,
            step: [0.025, 2f64.to_radians(), 2f64.to_radians()],
            probe: 0,
            improved: false,
        }
    }

    pub fn slope(&self) -> Slope {
        self.slope
    }

    fn clamp(m: &EnergyModel, s: &Slope, mut p: Posture) -> Posture {
        let ([lo, hi], tilt) = m.bounds();
        p.height = p.height.clamp(lo, hi);
        p.pitch = p.pitch.clamp(s.pitch - tilt, s.pitch + tilt);
        p.roll = p.roll.clamp(s.roll - tilt, s.roll + tilt);
        p
    }

    fn try_point(&mut self, m: &EnergyModel, p: Posture) -> bool {
        let c = m.cost(&p, &self.slope);
        if c < self.best.map_or(f64::INFINITY, |b| b.1) {
            self.best = Some((p, c));
            true
        } else {
            false
        }
    }

    /// Makes up to `budget` evaluations; the optimum once the search has converged (`None` for
    /// a slope where no posture is feasible, once searched).
    pub fn advance(&mut self, m: &EnergyModel, budget: usize) -> Option<Option<Posture>> {
        let ([lo, hi], tilt) = m.bounds();
        let total = GRID[0] * GRID[1] * GRID[2];
        for _ in 0..budget {
            if self.grid < total {
                let (i, j, k) = (
                    self.grid % GRID[0],
                    self.grid / GRID[0] % GRID[1],
                    self.grid / (GRID[0] * GRID[1]),
                );
                let f = |n: usize, of: usize| n as f64 / (of - 1) as f64;
                let p = Posture {
                    height: lo + (hi - lo) * f(i, GRID[0]),
                    pitch: self.slope.pitch - tilt + 2.0 * tilt * f(j, GRID[1]),
                    roll: self.slope.roll - tilt * 0.5 + tilt * f(k, GRID[2]),
                };
                self.try_point(m, p);
                self.grid += 1;
                continue;
            }
            let Some((best, _)) = self.best else {
                return Some(None);
            };
            if self.step[0] < 1e-3 && self.step[1] < 0.1f64.to_radians() {
                return Some(Some(best));
            }
            // the three axes both ways, then the diagonals of height and pitch: the safety
            // zone is a diagonal boundary in that plane, where axis probes stall
            const PROBES: [[f64; 3]; 10] = [
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
                [1.0, 1.0, 0.0],
                [1.0, -1.0, 0.0],
                [-1.0, 1.0, 0.0],
                [-1.0, -1.0, 0.0],
            ];
            let d = PROBES[self.probe];
            let mut p = best;
            p.height += d[0] * self.step[0];
            p.pitch += d[1] * self.step[1];
            p.roll += d[2] * self.step[2];
            let p = Self::clamp(m, &self.slope, p);
            self.improved |= p != best && self.try_point(m, p);
            self.probe += 1;
            if self.probe == PROBES.len() {
                if !self.improved {
                    self.step = self.step.map(|s| s / 2.0);
                }
                (self.probe, self.improved) = (0, false);
            }
        }
        None
    }

    /// The whole optimisation at once.
    pub fn run(mut self, m: &EnergyModel) -> Option<Posture> {
        loop {
            if let Some(r) = self.advance(m, 64) {
                return r;
            }
        }
    }
}

/// The energy-optimal posture on `slope` by direct optimisation.
pub fn optimise(m: &EnergyModel, slope: Slope) -> Option<Posture> {
    Search::new(slope).run(m)
}

/// Hidden units the network may have.
pub const MAX_HIDDEN: usize = 32;

/// A 2 x H x 3 network, tanh hidden layer, linear output: (slope pitch, slope roll) scaled to
/// [-1, 1] over its trained range -> (height, pitch - slope pitch, roll - slope roll) scaled
/// likewise. The weights file is TOML, written by `hexmesh posture-train`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetFile {
    /// What the network was trained on (for the reader; checked: the ranges and the gait).
    pub trained: String,
    /// The gait whose strides it was trained on: `four-leg` or `tripod`.
    pub gait: String,
    /// Trained slope range: pitch and roll, deg (symmetric).
    pub pitch_range_deg: f64,
    pub roll_range_deg: f64,
    /// Output scaling: height centre and half range, m; attitude half range, deg.
    pub height_mid: f64,
    pub height_half: f64,
    pub tilt_half_deg: f64,
    pub hidden: usize,
    /// w1[hidden][2], b1[hidden], w2[3][hidden], b2[3], rows flattened.
    pub w1: Vec<f64>,
    pub b1: Vec<f64>,
    pub w2: Vec<f64>,
    pub b2: Vec<f64>,
    /// Training and test fit (RMS over the samples): height m, attitude deg.
    pub fit_height_m: f64,
    pub fit_tilt_deg: f64,
}

/// The network ready to evaluate, without allocation.
#[derive(Debug, Clone, Copy)]
pub struct Net {
    pub gait: GaitKind,
    pub pitch_range: f64,
    pub roll_range: f64,
    height_mid: f64,
    height_half: f64,
    tilt_half: f64,
    hidden: usize,
    w1: [[f64; 2]; MAX_HIDDEN],
    b1: [f64; MAX_HIDDEN],
    w2: [[f64; MAX_HIDDEN]; 3],
    b2: [f64; 3],
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("{path}: {msg}")]
    Bad { path: String, msg: String },
}

impl Net {
    pub fn from_file(f: &NetFile, path: &str) -> Result<Self, NetError> {
        let bad = |msg: String| NetError::Bad {
            path: path.into(),
            msg,
        };
        let h = f.hidden;
        if h == 0 || h > MAX_HIDDEN {
            return Err(bad(format!("hidden = {h}: 1 to {MAX_HIDDEN}")));
        }
        for (name, v, n) in [
            ("w1", &f.w1, 2 * h),
            ("b1", &f.b1, h),
            ("w2", &f.w2, 3 * h),
            ("b2", &f.b2, 3),
        ] {
            if v.len() != n {
                return Err(bad(format!(
                    "{name} has {} values, hidden = {h} needs {n}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!("{name} holds a value that is not finite")));
            }
        }
        let pos = [
            f.pitch_range_deg,
            f.roll_range_deg,
            f.height_half,
            f.tilt_half_deg,
        ];
        if pos.iter().any(|v| !(*v > 0.0 && v.is_finite())) || !f.height_mid.is_finite() {
            return Err(bad("ranges and scales must be positive".into()));
        }
        let gait = match f.gait.as_str() {
            "four-leg" => GaitKind::FourLeg,
            "tripod" => GaitKind::Tripod,
            g => return Err(bad(format!("gait = {g:?}: four-leg or tripod"))),
        };
        let mut n = Net {
            gait,
            pitch_range: f.pitch_range_deg.to_radians(),
            roll_range: f.roll_range_deg.to_radians(),
            height_mid: f.height_mid,
            height_half: f.height_half,
            tilt_half: f.tilt_half_deg.to_radians(),
            hidden: h,
            w1: [[0.0; 2]; MAX_HIDDEN],
            b1: [0.0; MAX_HIDDEN],
            w2: [[0.0; MAX_HIDDEN]; 3],
            b2: [0.0; 3],
        };
        for i in 0..h {
            n.w1[i] = [f.w1[2 * i], f.w1[2 * i + 1]];
            n.b1[i] = f.b1[i];
            for o in 0..3 {
                n.w2[o][i] = f.w2[o * h + i];
            }
        }
        n.b2 = [f.b2[0], f.b2[1], f.b2[2]];
        Ok(n)
    }

    pub fn load(path: &std::path::Path) -> Result<Self, NetError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| NetError::Bad {
            path: name.clone(),
            msg: e.to_string(),
        })?;
        let f: NetFile = toml::from_str(&text).map_err(|e| NetError::Bad {
            path: name.clone(),
            msg: e.to_string(),
        })?;
        Self::from_file(&f, &name)
    }

    pub fn in_range(&self, s: &Slope) -> bool {
        s.pitch.abs() <= self.pitch_range && s.roll.abs() <= self.roll_range
    }

    /// Scaled inputs.
    pub fn inputs(&self, s: &Slope) -> [f64; 2] {
        [s.pitch / self.pitch_range, s.roll / self.roll_range]
    }

    /// Raw outputs for scaled inputs, and the hidden activations.
    pub fn forward(&self, x: [f64; 2], hidden: &mut [f64; MAX_HIDDEN]) -> [f64; 3] {
        let mut y = self.b2;
        for i in 0..self.hidden {
            let a = (self.w1[i][0] * x[0] + self.w1[i][1] * x[1] + self.b1[i]).tanh();
            hidden[i] = a;
            for (o, yo) in y.iter_mut().enumerate() {
                *yo += self.w2[o][i] * a;
            }
        }
        y
    }

    /// The posture for `slope` (inside the trained range), within the trained limits.
    pub fn eval(&self, s: &Slope) -> Posture {
        let y = self.forward(self.inputs(s), &mut [0.0; MAX_HIDDEN]);
        let y = y.map(|v| v.clamp(-1.0, 1.0));
        Posture {
            height: self.height_mid + self.height_half * y[0],
            pitch: s.pitch + self.tilt_half * y[1],
            roll: s.roll + self.tilt_half * y[2],
        }
    }
}

/// Trains a network on (slope, optimum) pairs by full-batch Adam on the squared error of the
/// scaled outputs; deterministic for a seed.
/// What [`train`] fits: the trained slope range and output scales (rad, m), the network's size
/// and the optimiser's epochs and seed.
#[derive(Debug, Clone, Copy)]
pub struct TrainSpec {
    pub pitch_range: f64,
    pub roll_range: f64,
    pub height: [f64; 2],
    pub tilt_half: f64,
    pub hidden: usize,
    pub epochs: usize,
    pub seed: u64,
}

pub fn train(data: &[(Slope, Posture)], spec: &TrainSpec, gait: GaitKind) -> Net {
    let TrainSpec {
        pitch_range,
        roll_range,
        height,
        tilt_half,
        hidden,
        epochs,
        seed,
    } = *spec;
    let hidden = hidden.clamp(1, MAX_HIDDEN);
    let mut rng = seed.max(1);
    let mut uniform = || {
        // xorshift64*
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        (rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut net = Net {
        gait,
        pitch_range,
        roll_range,
        height_mid: (height[0] + height[1]) / 2.0,
        height_half: (height[1] - height[0]) / 2.0,
        tilt_half,
        hidden,
        w1: [[0.0; 2]; MAX_HIDDEN],
        b1: [0.0; MAX_HIDDEN],
        w2: [[0.0; MAX_HIDDEN]; 3],
        b2: [0.0; 3],
    };
    for i in 0..hidden {
        net.w1[i] = [uniform() * 1.5, uniform() * 1.5];
        net.b1[i] = uniform();
        for o in 0..3 {
            net.w2[o][i] = uniform() * 0.3;
        }
    }
    let target = |s: &Slope, p: &Posture| {
        [
            (p.height - net.height_mid) / net.height_half,
            (p.pitch - s.pitch) / tilt_half,
            (p.roll - s.roll) / tilt_half,
        ]
    };
    let n_par = hidden * 3 + hidden * 3 + 3;
    let (mut m1, mut m2) = (vec![0.0; n_par], vec![0.0; n_par]);
    let (b1, b2, lr) = (0.9, 0.999, 0.01);
    for epoch in 1..=epochs {
        let mut g = vec![0.0; n_par];
        for (s, p) in data {
            let x = net.inputs(s);
            let mut a = [0.0; MAX_HIDDEN];
            let y = net.forward(x, &mut a);
            let t = target(s, p);
            let e: [f64; 3] = core::array::from_fn(|o| (y[o] - t[o]) / data.len() as f64);
            for i in 0..hidden {
                let mut back = 0.0;
                for o in 0..3 {
                    g[hidden * 3 + o * hidden + i] += e[o] * a[i];
                    back += e[o] * net.w2[o][i];
                }
                let d = back * (1.0 - a[i] * a[i]);
                g[i * 3] += d * x[0];
                g[i * 3 + 1] += d * x[1];
                g[i * 3 + 2] += d;
            }
            for o in 0..3 {
                g[hidden * 6 + o] += e[o];
            }
        }
        let (c1, c2) = (1.0 - b1f(b1, epoch), 1.0 - b1f(b2, epoch));
        let mut step = |k: usize, w: &mut f64| {
            m1[k] = b1 * m1[k] + (1.0 - b1) * g[k];
            m2[k] = b2 * m2[k] + (1.0 - b2) * g[k] * g[k];
            *w -= lr * (m1[k] / c1) / ((m2[k] / c2).sqrt() + 1e-12);
        };
        for i in 0..hidden {
            step(i * 3, &mut net.w1[i][0]);
            step(i * 3 + 1, &mut net.w1[i][1]);
            step(i * 3 + 2, &mut net.b1[i]);
            for o in 0..3 {
                step(hidden * 3 + o * hidden + i, &mut net.w2[o][i]);
            }
        }
        for o in 0..3 {
            step(hidden * 6 + o, &mut net.b2[o]);
        }
    }
    net
}

fn b1f(b: f64, epoch: usize) -> f64 {
    b.powi(epoch as i32)
}

impl Net {
    /// The weights file for this network.
    pub fn to_file(&self, trained: String, fit_height_m: f64, fit_tilt_deg: f64) -> NetFile {
        let h = self.hidden;
        NetFile {
            trained,
            gait: match self.gait {
                GaitKind::Tripod => "tripod",
                _ => "four-leg",
            }
            .into(),
            pitch_range_deg: self.pitch_range.to_degrees(),
            roll_range_deg: self.roll_range.to_degrees(),
            height_mid: self.height_mid,
            height_half: self.height_half,
            tilt_half_deg: self.tilt_half.to_degrees(),
            hidden: h,
            w1: (0..h).flat_map(|i| self.w1[i]).collect(),
            b1: self.b1[..h].to_vec(),
            w2: (0..3).flat_map(|o| self.w2[o][..h].to_vec()).collect(),
            b2: self.b2.to_vec(),
            fit_height_m,
            fit_tilt_deg,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use hexmesh_robot::DEFAULT_ROBOT_TOML;

    pub(crate) fn model(dt: f64) -> EnergyModel {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch.toml");
        let launch = hexmesh_config::Launch::load(std::path::Path::new(path)).unwrap();
        EnergyModel::new(&launch.file.planner, &cfg(), &robot, dt)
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
            let m = EnergyModel::new(&launch.file.planner, &c, &robot, 0.05);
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
