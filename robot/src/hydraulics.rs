//! The legs' hydraulics as the robot file gives them: per joint a differential cylinder on two
//! pivots (joint angle to cylinder length and lever arm), and the shared valve and pump figures.

use serde::Deserialize;

#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct HydraulicsModel {
    /// Effective bulk modulus of oil and hoses, Pa (literature 0.7-1.4 GPa).
    #[schemars(range(max = 1e11), extend("exclusiveMinimum" = 0, "x-unit" = "Pa"))]
    pub bulk_modulus: f64,
    /// Largest pump pressure, Pa (paper: Danfoss pump, 31 MPa).
    #[schemars(range(max = 1e8), extend("exclusiveMinimum" = 0, "x-unit" = "Pa"))]
    pub supply_max: f64,
    /// Pump pressure with no load, Pa.
    pub standby_pressure: f64,
    /// Load-sensing margin above the most loaded cylinder, Pa.
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "Pa"))]
    pub load_sensing_margin: f64,
    /// Pump pressure time constant, s.
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "s"))]
    pub pump_time_constant: f64,
    /// The pump's largest flow (full displacement at rated speed), m^3/s.
    #[schemars(range(max = 1), extend("exclusiveMinimum" = 0, "x-unit" = "m^3/s"))]
    pub pump_max_flow: f64,
    /// Spool opening (fraction of full travel) beyond which a valve's load-sensing port
    /// reports its load pressure to the pump's load sensing; ignored below it.
    #[schemars(range(min = 0, max = 0.5))]
    pub load_sensing_deadband: f64,
    #[schemars(range(min = 0, max = 1e7), extend("x-unit" = "Pa"))]
    pub tank_pressure: f64,
    /// Valve flow at full opening and the rated drop per metering edge, m^3/s and Pa.
    #[schemars(range(max = 1), extend("exclusiveMinimum" = 0, "x-unit" = "m^3/s"))]
    pub valve_rated_flow: f64,
    #[schemars(range(max = 1e8), extend("exclusiveMinimum" = 0, "x-unit" = "Pa"))]
    pub valve_rated_drop: f64,
    /// Spool bandwidth, Hz (servo valves 40-100 Hz).
    #[schemars(range(max = 1e4), extend("exclusiveMinimum" = 0, "x-unit" = "Hz"))]
    pub valve_bandwidth_hz: f64,
    /// Cross-piston leakage, m^3/s per Pa.
    #[schemars(range(min = 0, max = 1e-6), extend("x-unit" = "m^3/(s Pa)"))]
    pub leakage: f64,
    /// Viscous piston friction, N s/m.
    #[schemars(range(min = 0, max = 1e8), extend("x-unit" = "N s/m"))]
    pub piston_friction: f64,
    /// The robot's own position loop when commanded joint angles: spool per m of length error.
    #[schemars(range(max = 1e6), extend("exclusiveMinimum" = 0, "x-unit" = "1/m"))]
    pub servo_gain: f64,
    /// Its dynamic pressure feedback (damps the oil-column resonance): spool per Pa of
    /// high-passed load pressure, and the high-pass time constant, s.
    #[schemars(range(min = 0, max = 1), extend("x-unit" = "1/Pa"))]
    pub pressure_feedback: f64,
    #[schemars(range(max = 10), extend("exclusiveMinimum" = 0, "x-unit" = "s"))]
    pub pressure_feedback_tau: f64,
}

impl HydraulicsModel {
    /// The valve's orifice coefficient k of Q = k u sqrt(dp) per metering edge, m^3/s/sqrt(Pa).
    pub fn valve_coefficient(&self) -> f64 {
        self.valve_rated_flow / self.valve_rated_drop.sqrt()
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CylinderFile {
    pub name: String,
    /// Bore and rod diameters, m.
    #[schemars(range(max = 0.5), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub bore: f64,
    #[schemars(range(max = 0.5), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub rod: f64,
    /// Distances from the joint axis to the cylinder's base pivot and to its rod eye, m.
    #[schemars(range(max = 3), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub base: f64,
    #[schemars(range(max = 3), extend("exclusiveMinimum" = 0, "x-unit" = "m"))]
    pub eye: f64,
    /// Angle between the two pivot rays at theta = 0, degrees; it grows with theta.
    pub phi0_deg: f64,
    /// Dead volume of chamber A and B (hoses, end caps), m^3.
    #[schemars(extend("items" = {"type": "number", "exclusiveMinimum": 0.0, "x-unit": "m^3"}))]
    pub dead_volume: [f64; 2],
    /// Inertia of the links and load reflected to the joint, kg m^2.
    #[schemars(range(max = 1e5), extend("exclusiveMinimum" = 1e-3, "x-unit" = "kg m^2"))]
    pub joint_inertia: f64,
    /// Viscous joint damping, N m s/rad.
    #[schemars(range(min = 0), extend("x-unit" = "N m s/rad"))]
    pub joint_damping: f64,
}

/// One joint's cylinder: areas, stroke, chamber volumes and mounting geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderModel {
    pub area_a: f64,
    pub area_b: f64,
    pub stroke: f64,
    pub dead_volume: [f64; 2],
    pub base: f64,
    pub eye: f64,
    pub phi0: f64,
    /// Pin-to-pin length at the joint's lower limit (piston fully retracted), m.
    pub length_min: f64,
    pub joint_inertia: f64,
    pub joint_damping: f64,
}

impl CylinderModel {
    /// A cylinder without mounting geometry (test rigs).
    pub fn new(area_a: f64, area_b: f64, stroke: f64, dead_volume: [f64; 2]) -> Self {
        CylinderModel {
            area_a,
            area_b,
            stroke,
            dead_volume,
            base: 0.0,
            eye: 0.0,
            phi0: 0.0,
            length_min: 0.0,
            joint_inertia: 0.0,
            joint_damping: 0.0,
        }
    }

    /// Pin-to-pin length L and lever arm dL/dtheta at joint angle theta (law of cosines).
    pub fn length(&self, theta: f64) -> (f64, f64) {
        self.length_trig((self.phi0 + theta).sin_cos())
    }

    /// [`Self::length`] from sin and cos of phi0 + theta.
    pub fn length_trig(&self, (s, c): (f64, f64)) -> (f64, f64) {
        let l =
            (self.base * self.base + self.eye * self.eye - 2.0 * self.base * self.eye * c).sqrt();
        (l, self.base * self.eye * s / l)
    }

    /// Joint angle at pin-to-pin length `l` (inverse of [`Self::length`]).
    pub fn angle(&self, l: f64) -> f64 {
        let c =
            (self.base * self.base + self.eye * self.eye - l * l) / (2.0 * self.base * self.eye);
        c.clamp(-1.0, 1.0).acos() - self.phi0
    }

    /// Piston position from the retracted end, m.
    pub fn position(&self, theta: f64) -> f64 {
        self.length(theta).0 - self.length_min
    }

    /// Chamber volumes V_A, V_B at piston position x, m^3.
    pub fn volumes(&self, x: f64) -> (f64, f64) {
        let x = x.clamp(0.0, self.stroke);
        (
            self.dead_volume[0] + self.area_a * x,
            self.dead_volume[1] + self.area_b * (self.stroke - x),
        )
    }

    /// Oil-column stiffness k_h = beta (A_A^2 / V_A + A_B^2 / V_B), N/m.
    pub fn oil_stiffness(&self, beta: f64, x: f64) -> f64 {
        let (v_a, v_b) = self.volumes(x);
        beta * (self.area_a * self.area_a / v_a + self.area_b * self.area_b / v_b)
    }

    /// Hydraulic natural frequency w_h = sqrt(k_h / m) with load mass m, rad/s (for a
    /// symmetric cylinder at mid stroke this is sqrt(4 beta A^2 / (V_t m))).
    pub fn natural_frequency(&self, beta: f64, x: f64, mass: f64) -> f64 {
        (self.oil_stiffness(beta, x) / mass).sqrt()
    }
}

pub(crate) fn cylinder(f: &CylinderFile, q_min: f64, q_max: f64) -> Result<CylinderModel, String> {
    // the ranges of each value are declared on CylinderFile
    if !(f.rod < f.bore) {
        return Err("rod: must be thinner than the bore".into());
    }
    let phi0 = f.phi0_deg.to_radians();
    let margin = 5f64.to_radians();
    if !(phi0 + q_min > margin && phi0 + q_max < std::f64::consts::PI - margin) {
        return Err(format!(
            "phi0_deg: the pivot angle phi0 + theta must stay within 5..175 degrees over the \
             joint range, it spans {:.1}..{:.1}",
            (phi0 + q_min).to_degrees(),
            (phi0 + q_max).to_degrees()
        ));
    }
    let area_a = std::f64::consts::PI * f.bore * f.bore / 4.0;
    let area_b = area_a - std::f64::consts::PI * f.rod * f.rod / 4.0;
    let mut c = CylinderModel {
        area_a,
        area_b,
        stroke: 0.0,
        dead_volume: f.dead_volume,
        base: f.base,
        eye: f.eye,
        phi0,
        length_min: 0.0,
        joint_inertia: f.joint_inertia,
        joint_damping: f.joint_damping,
    };
    c.length_min = c.length(q_min).0;
    c.stroke = c.length(q_max).0 - c.length_min;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn length_and_lever_by_hand() {
        let mut c = CylinderModel::new(1.0, 0.5, 1.0, [1e-3; 2]);
        c.base = 0.9;
        c.eye = 0.25;
        c.phi0 = std::f64::consts::FRAC_PI_2;
        // at 90 degrees: L = sqrt(0.81 + 0.0625) = 0.934077, r = 0.225 / L = 0.240879
        let (l, r) = c.length(0.0);
        assert!((l - 0.934_077).abs() < 1e-6 && (r - 0.240_879).abs() < 1e-6);
        // lever arm is dL/dtheta
        let h = 1e-6;
        let num = (c.length(0.3 + h).0 - c.length(0.3 - h).0) / (2.0 * h);
        assert!((num - c.length(0.3).1).abs() < 1e-8);
        assert!((c.angle(c.length(0.4).0) - 0.4).abs() < 1e-12);
    }
}
