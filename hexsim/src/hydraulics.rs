//! Valve-controlled differential cylinders, one load-sensing pump and the energy meter.
//!
//! Per cylinder: a critical-centre servo valve (first-order spool, orifice flow
//! Q = K u sqrt(dp)), chamber pressures from the continuity equation
//! dp/dt = beta / V (Q - A dx/dt - leakage), and the force p_A A_A - p_B A_B. Pump pressure
//! follows the highest load pressure of the open valves plus a margin (paper section 2.2.3); the
//! meter integrates supply pressure times supply flow, which is never negative (check valve).
//! The pump's flow is limited: where the valves would draw more, the supply line's pressure
//! falls until they draw what the pump delivers.

use hexmesh_robot::{CylinderModel, HydraulicsModel};

/// Linearised below this pressure drop so the orifice law stays smooth at zero, Pa.
pub(crate) const ORIFICE_LINEAR_PA: f64 = 2.0e5;
/// Chambers cavitate at zero gauge pressure and are relieved above this, Pa.
const RELIEF_PA: f64 = 35.0e6;

/// Signed orifice flow factor sqrt(|dp|) with a linear core.
fn orifice(dp: f64) -> f64 {
    let a = dp.abs();
    let s = if a < ORIFICE_LINEAR_PA {
        a / ORIFICE_LINEAR_PA.sqrt()
    } else {
        a.sqrt()
    };
    s.copysign(dp)
}

/// Hydraulic state of one cylinder and its valve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cylinder {
    pub p_a: f64,
    pub p_b: f64,
    /// Spool position, -1..1.
    pub spool: f64,
    /// Flow drawn from the supply in the last sub-step, m^3/s.
    pub supply_flow: f64,
}

/// Time derivatives and flows of one cylinder at an instant.
#[derive(Debug, Clone, Copy)]
pub struct Rates {
    pub dp_a: f64,
    pub dp_b: f64,
    pub supply_flow: f64,
}

impl Cylinder {
    /// Pressures that hold `force` with the chambers balanced around `p_mid`.
    pub fn holding(c: &CylinderModel, force: f64, p_mid: f64) -> Self {
        // p_a A_a - p_b A_b = F with p_a + p_b = 2 p_mid
        let p_b = ((2.0 * p_mid * c.area_a - force) / (c.area_a + c.area_b)).max(0.0);
        let p_a = ((force + p_b * c.area_b) / c.area_a).max(0.0);
        Cylinder {
            p_a,
            p_b,
            ..Default::default()
        }
    }

    /// Piston force (before friction), N.
    pub fn force(&self, c: &CylinderModel) -> f64 {
        self.p_a * c.area_a - self.p_b * c.area_b
    }

    /// The load pressure this valve reports to the pump's electronic load sensing, Pa: the
    /// piston force (both chambers' pressures) over the area of the chamber that works against
    /// it (paper 2.2.3: "the force on the side with the higher force"), when the spool is open
    /// beyond `deadband` towards that chamber; 0 when the valve is closed or meters an
    /// overrunning load. The level both chambers float at does not enter it, as it would the
    /// working port's own pressure that a hydraulic shuttle network passes on.
    pub fn load_pressure(&self, c: &CylinderModel, deadband: f64) -> f64 {
        let f = self.force(c);
        let (p_load, towards) = if f >= 0.0 {
            (f / c.area_a, self.spool)
        } else {
            (-f / c.area_b, -self.spool)
        };
        if towards > deadband {
            p_load
        } else {
            0.0
        }
    }

    /// Flow the valve draws from a supply at `p_s` (never negative: check valve on P), m^3/s.
    pub fn supply_flow_at(&self, h: &HydraulicsModel, p_s: f64) -> f64 {
        let chamber = if self.spool >= 0.0 {
            self.p_a
        } else {
            self.p_b
        };
        (h.valve_coefficient() * self.spool.abs() * orifice(p_s - chamber)).max(0.0)
    }

    /// Continuity equation at piston position `x` (from the retracted end) and speed `xd`.
    pub fn rates(
        &self,
        c: &CylinderModel,
        h: &HydraulicsModel,
        p_s: f64,
        x: f64,
        xd: f64,
    ) -> Rates {
        let k = h.valve_coefficient();
        let u = self.spool;
        let p_t = h.tank_pressure;
        let q_s = self.supply_flow_at(h, p_s);
        let (q_a, q_b) = if u >= 0.0 {
            (q_s, -k * u * orifice(self.p_b - p_t))
        } else {
            (-k * -u * orifice(self.p_a - p_t), q_s)
        };
        let (v_a, v_b) = c.volumes(x);
        let leak = h.leakage * (self.p_a - self.p_b);
        Rates {
            dp_a: h.bulk_modulus / v_a * (q_a - c.area_a * xd - leak),
            dp_b: h.bulk_modulus / v_b * (q_b + c.area_b * xd + leak),
            supply_flow: q_s,
        }
    }

    /// One explicit step of spool and pressures at piston position and speed `(x, xd)`.
    pub fn advance(
        &mut self,
        c: &CylinderModel,
        h: &HydraulicsModel,
        u_cmd: f64,
        p_s: f64,
        (x, xd): (f64, f64),
        dt: f64,
    ) {
        let r = self.rates(c, h, p_s, x, xd);
        self.p_a = (self.p_a + r.dp_a * dt).clamp(0.0, RELIEF_PA);
        self.p_b = (self.p_b + r.dp_b * dt).clamp(0.0, RELIEF_PA);
        self.supply_flow = r.supply_flow;
        let tau = 1.0 / (std::f64::consts::TAU * h.valve_bandwidth_hz);
        self.spool += (u_cmd.clamp(-1.0, 1.0) - self.spool) * (dt / tau).min(1.0);
    }
}

/// The load-sensing pump and the hydraulic energy meter.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pump {
    /// Supply pressure, Pa.
    pub pressure: f64,
    /// Total supply flow of the last sub-step, m^3/s.
    pub flow: f64,
    /// Hydraulic energy delivered since start, J (never decreases).
    pub energy: f64,
}

impl Pump {
    pub fn new(h: &HydraulicsModel) -> Self {
        Pump {
            pressure: h.standby_pressure,
            ..Default::default()
        }
    }

    /// Pressure the pump heads for: the highest load pressure plus the margin (section 2.2.3).
    pub fn target(h: &HydraulicsModel, max_load: f64) -> f64 {
        (max_load + h.load_sensing_margin).clamp(h.standby_pressure, h.supply_max)
    }

    /// The supply line's pressure this instant: the pump's, or, where the valves would draw
    /// more than the pump's largest flow at it, the lower pressure at which they draw exactly
    /// that (`demand` is their total flow at a supply pressure, rising with it).
    pub fn line_pressure(&self, h: &HydraulicsModel, demand: impl Fn(f64) -> f64) -> f64 {
        if demand(self.pressure) <= h.pump_max_flow {
            return self.pressure;
        }
        let (mut lo, mut hi) = (h.tank_pressure, self.pressure);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if demand(mid) > h.pump_max_flow {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        lo
    }

    /// Meters `flow` at the current pressure, then moves the pressure towards its target.
    pub fn advance(&mut self, h: &HydraulicsModel, max_load: f64, flow: f64, dt: f64) {
        self.flow = flow;
        self.energy += self.pressure * flow.max(0.0) * dt;
        let target = Self::target(h, max_load);
        self.pressure += (target - self.pressure) * (dt / h.pump_time_constant).min(1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::{CylinderModel, HydraulicsModel, RobotModel, DEFAULT_ROBOT_TOML};

    fn hydraulics() -> HydraulicsModel {
        RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML)
            .unwrap()
            .hydraulics
    }

    /// The reference's example cylinder: bore 80 mm, rod 45 mm, V_A 2.0 L, V_B 1.7 L.
    fn example() -> (CylinderModel, f64) {
        let area_a = std::f64::consts::PI * 0.04f64.powi(2);
        let area_b = area_a - std::f64::consts::PI * 0.0225f64.powi(2);
        let c = CylinderModel::new(area_a, area_b, 0.5, [2.0e-3, 1.7e-3 - area_b * 0.5]);
        (c, 0.0) // piston at the retracted end: V_A = 2.0 L, V_B = 1.7 L
    }

    #[test]
    fn natural_frequency_by_hand() {
        let (c, x) = example();
        // A_A = 5.02655e-3, A_B = 3.43612e-3 m^2;
        // k_h = beta (A_A^2 / V_A + A_B^2 / V_B) = 1e9 (0.0126331 + 0.0069452) = 1.95783e7 N/m
        let k = c.oil_stiffness(1.0e9, x);
        assert!((k / 1.957_83e7 - 1.0).abs() < 1e-4, "{k}");
        // w_h = sqrt(k / 1200 kg) = 127.73 rad/s (reference: ~128 rad/s, 20 Hz)
        assert!((c.natural_frequency(1.0e9, x, 1200.0) - 127.73).abs() < 0.05);
    }

    /// Valve step on the example cylinder carrying 1.2 t: the piston speed rings at w_h.
    #[test]
    fn step_response_rings_at_the_natural_frequency() {
        let (c, x0) = example();
        ring(&c, x0, 1200.0);
    }

    /// The same for the robot's thigh cylinder at mid-stroke with a 3 t load.
    #[test]
    fn the_robots_thigh_cylinder_rings_at_its_natural_frequency() {
        let robot = RobotModel::from_str("robot.toml", DEFAULT_ROBOT_TOML).unwrap();
        let c = robot.cylinders[1];
        ring(&c, c.stroke / 2.0, 3000.0);
    }

    fn ring(c: &CylinderModel, x0: f64, mass: f64) {
        let c = *c;
        let mut h = hydraulics();
        h.leakage = 0.0;
        let load = 20_000.0; // N against the extension
        let p_s = 20.0e6;
        let mut cyl = Cylinder::holding(&c, load, 8.0e6);
        let (mut x, mut xd) = (x0, 0.0);
        let dt = 1e-6;
        let mut speeds = Vec::new();
        for i in 0..300_000 {
            let u = if i >= 10_000 { 0.05 } else { 0.0 };
            cyl.advance(&c, &h, u, p_s, (x, xd), dt);
            xd += (cyl.force(&c) - load) / mass * dt;
            x += xd * dt;
            speeds.push(xd);
        }
        // oscillation of the speed around its running mean: time between downward crossings
        let w = 2000; // 2 ms moving mean
        let mut crossings = Vec::new();
        for i in (20_000 + w)..(speeds.len() - w) {
            let mean = |j: usize| speeds[j - w..j + w].iter().sum::<f64>() / (2 * w) as f64;
            if i % 10 == 0 {
                let (a, b) = (speeds[i - 10] - mean(i - 10), speeds[i] - mean(i));
                if a > 0.0 && b <= 0.0 {
                    crossings.push(i as f64 * dt);
                }
            }
        }
        assert!(crossings.len() >= 4, "{crossings:?}");
        let periods: Vec<f64> = crossings.windows(2).map(|p| p[1] - p[0]).collect();
        let period = periods[..3].iter().sum::<f64>() / 3.0;
        let measured = std::f64::consts::TAU / period;
        let predicted = c.natural_frequency(h.bulk_modulus, x0, mass);
        assert!(
            (measured / predicted - 1.0).abs() < 0.05,
            "measured {measured:.1} rad/s, predicted {predicted:.1} rad/s"
        );
    }

    #[test]
    fn pump_follows_the_most_loaded_cylinder_and_never_meters_negative_energy() {
        let h = hydraulics();
        let mut p = Pump::new(&h);
        for _ in 0..1000 {
            p.advance(&h, 12.0e6, 1e-3, 1e-3);
        }
        assert!((p.pressure - (12.0e6 + h.load_sensing_margin)).abs() < 1e3);
        let e = p.energy;
        p.advance(&h, 0.0, -5e-3, 1e-3);
        assert_eq!(p.energy, e);
        assert_eq!(Pump::target(&h, 40.0e6), h.supply_max);
        assert_eq!(
            Pump::target(&h, 0.0),
            h.load_sensing_margin.max(h.standby_pressure)
        );
    }

    /// The load signal: a closed valve, or one inside the deadband, reports nothing;
    /// an open one reports its force over the working chamber's area whatever level both
    /// chambers float at; one metering an overrunning load passes nothing.
    #[test]
    fn load_sensing_takes_the_working_chamber_of_open_valves_only() {
        let (c, _) = example();
        let h = hydraulics();
        let db = h.load_sensing_deadband;
        // 30 kN pushing the rod in, chambers at 5 or 15 MPa mean: A works against the load
        for p_mid in [5.0e6, 15.0e6] {
            let mut cyl = Cylinder::holding(&c, 30_000.0, p_mid);
            for u in [0.0, 0.5 * db, db] {
                cyl.spool = u;
                assert_eq!(cyl.load_pressure(&c, db), 0.0, "spool {u}");
            }
            cyl.spool = 0.3;
            // 30 kN / 5.02655e-3 m^2 = 5.96831 MPa
            let p = cyl.load_pressure(&c, db);
            assert!((p - 5.968_31e6).abs() < 10.0, "{p}");
            cyl.spool = -0.3; // retracting with the load: the meter-out edge holds it
            assert_eq!(cyl.load_pressure(&c, db), 0.0);
        }
        // 20 kN pulling the rod out: B works, 20 kN / 3.43612e-3 m^2 = 5.82052 MPa
        let mut cyl = Cylinder::holding(&c, -20_000.0, 8.0e6);
        cyl.spool = -0.3;
        let p = cyl.load_pressure(&c, db);
        assert!((p - 5.820_52e6).abs() < 10.0, "{p}");
        cyl.spool = 0.3;
        assert_eq!(cyl.load_pressure(&c, db), 0.0);
    }

    /// Valves asking for more than the pump's largest flow: the line falls to the pressure at
    /// which they draw exactly that; below it, the pump's pressure stands.
    #[test]
    fn the_pump_s_largest_flow_caps_what_the_valves_draw() {
        let (c, _) = example();
        let h = hydraulics();
        let mut p = Pump::new(&h);
        p.pressure = 20.0e6;
        let mut cyls = [Cylinder::holding(&c, 0.0, 2.0e6); 6];
        let demand = |cyls: &[Cylinder], p_s: f64| {
            cyls.iter().map(|c| c.supply_flow_at(&h, p_s)).sum::<f64>()
        };
        for cyl in &mut cyls[..1] {
            cyl.spool = 0.5;
        }
        assert!(demand(&cyls, 20.0e6) < h.pump_max_flow);
        assert_eq!(p.line_pressure(&h, |x| demand(&cyls, x)), 20.0e6);
        for cyl in &mut cyls {
            cyl.spool = 1.0;
        }
        assert!(demand(&cyls, 20.0e6) > h.pump_max_flow);
        let line = p.line_pressure(&h, |x| demand(&cyls, x));
        assert!(line < 20.0e6);
        assert!((demand(&cyls, line) / h.pump_max_flow - 1.0).abs() < 1e-6);
        // by hand: six valves at full opening into chamber A, k sqrt(p - p_A) each = Q_max / 6
        let k = h.valve_coefficient();
        let by_hand = cyls[0].p_a + (h.pump_max_flow / 6.0 / k).powi(2);
        assert!((line / by_hand - 1.0).abs() < 1e-6, "{line} vs {by_hand}");
    }

    #[test]
    fn holding_pressures_balance_the_force() {
        let (c, _) = example();
        let cyl = Cylinder::holding(&c, 30_000.0, 8.0e6);
        assert!((cyl.force(&c) - 30_000.0).abs() < 1e-6);
    }
}
