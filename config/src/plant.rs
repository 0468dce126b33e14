//! `[plant]`: the hardware-in-the-loop stand-in for the robot (its link, physics sub-steps,
//! terrain, sensor noise and the vision stand-in).
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// IMU attitude noise and the standard deviation of its constant bias, rad.
    #[schemars(range(min = 0.0, max = 0.1), extend("x-unit" = "rad"))]
    pub imu_angle: f64,
    #[schemars(range(min = 0.0, max = 0.1), extend("x-unit" = "rad"))]
    pub imu_angle_bias: f64,
    /// Gyro noise and bias, rad/s.
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "rad/s"))]
    pub gyro: f64,
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "rad/s"))]
    pub gyro_bias: f64,
    /// Accelerometer noise, m/s^2.
    #[schemars(range(min = 0.0, max = 10.0), extend("x-unit" = "m/s^2"))]
    pub accel: f64,
    /// Cylinder displacement sensors, m.
    #[schemars(range(min = 0.0, max = 0.01), extend("x-unit" = "m"))]
    pub cylinder: f64,
    /// Foot force sensors, per axis, N.
    #[schemars(range(min = 0.0, max = 10000.0), extend("x-unit" = "N"))]
    pub foot_force: f64,
    /// Supply pressure sensor, Pa.
    #[schemars(range(min = 0.0, max = 10000000.0), extend("x-unit" = "Pa"))]
    pub pressure: f64,
}

/// The obstacle detector standing in for the paper's vision module.
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Obstacles closer than this and inside the field of view ahead are reported, m.
    #[schemars(range(max = 1000.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
    pub range_m: f64,
    /// Full horizontal field of view, degrees.
    #[schemars(range(max = 360.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "deg"))]
    pub fov_deg: f64,
    /// Position error, standard deviation per axis, m (paper: under 8 mm).
    #[schemars(range(min = 0.0, max = 1.0), extend("x-unit" = "m"))]
    pub error_m: f64,
    /// Obstacle frames per s (one every `round(cycle rate / rate_hz)` cycles).
    #[schemars(range(max = 100.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "Hz"))]
    pub rate_hz: f64,
}

impl VisionConfig {
    /// One obstacle frame every so many cycles of `cycle`.
    pub fn period_cycles(&self, cycle: hexmesh_robot::Cycle) -> u64 {
        ((cycle.hz() / self.rate_hz).round() as u64).max(1)
    }
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// The plant's UDP address (the robot control host's).
    pub bind: String,
    /// Where state frames go (sensor-io).
    pub host: String,
    /// Lockstep: longest wait for a command before the step goes ahead as a counted miss.
    #[schemars(range(min = 1, max = 600000), extend("x-unit" = "ms"))]
    pub lockstep_timeout_ms: u64,
    /// Physics sub-steps per 1 ms cycle.
    #[schemars(range(min = 1, max = 1000))]
    pub substeps: u32,
    /// Terrain file, relative to the launch file.
    pub terrain: String,
    pub noise: NoiseConfig,
    pub vision: VisionConfig,
}

impl PlantConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        for (key, addr) in [("plant.bind", &self.bind), ("plant.host", &self.host)] {
            if addr.parse::<std::net::SocketAddr>().is_err() {
                return Err(c.key(key, "not an address of the form ip:port"));
            }
        }
        Ok(())
    }
}
