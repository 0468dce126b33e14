//! The stride energy model: a posture's hydraulic energy over one sampled stride, and its
//! limits (joint range, safety zone, NESM, pump pressure).

use super::*;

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

/// One planned foot of a stride sample, in the ground frame.
#[derive(Debug, Clone, Copy, Default)]
pub struct Foot {
    /// Position and its height offset above -h (the swing's lift), m.
    pub xy: [f64; 2],
    pub lift: f64,
    pub vel: [f64; 3],
    /// The planned vertical force, N.
    pub force: f64,
    pub down: bool,
}

/// One stride of the gait (every group swings once), sampled every `dt` s: what the model
/// evaluates (`Planner::stride` samples it).
#[derive(Debug, Clone)]
pub struct Stride {
    pub samples: Box<[[Foot; LEGS]]>,
    pub dt: f64,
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

impl EnergyModel {
    /// The model of `stride`; `planner` gives the nominal height.
    pub fn new(
        stride: Stride,
        planner: &PlannerConfig,
        cfg: &PostureConfig,
        robot: &RobotModel,
    ) -> Self {
        let [along, across] = cfg.contact_ratio;
        // the middle legs stand abreast of the centre: no force along the torso
        let sign = |v: f64| if v.abs() < 0.1 { 0.0 } else { v.signum() };
        let inward = robot
            .stance
            .map(|s| [-sign(s[0]) * along, -sign(s[1]) * across]);
        EnergyModel {
            robot: robot.clone(),
            cfg: cfg.clone(),
            samples: stride.samples,
            inward,
            dt: stride.dt,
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
    pub(crate) fn bounds(&self) -> ([f64; 2], f64) {
        (
            [self.cfg.min_height_m, self.cfg.max_height_m],
            self.cfg.max_tilt_deg.to_radians(),
        )
    }
}
