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
    pub imu_angle: f64,
    pub imu_angle_bias: f64,
    /// Gyro noise and bias, rad/s.
    pub gyro: f64,
    pub gyro_bias: f64,
    /// Accelerometer noise, m/s^2.
    pub accel: f64,
    /// Cylinder displacement sensors, m.
    pub cylinder: f64,
    /// Foot force sensors, per axis, N.
    pub foot_force: f64,
    /// Supply pressure sensor, Pa.
    pub pressure: f64,
}

/// The obstacle detector standing in for the paper's vision module.
#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Obstacles closer than this and inside the field of view ahead are reported, m.
    pub range_m: f64,
    /// Full horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Position error, standard deviation per axis, m (paper: under 8 mm).
    pub error_m: f64,
    /// Obstacle frames per s (one every `round(cycle rate / rate_hz)` cycles).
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
    pub lockstep_timeout_ms: u64,
    /// Physics sub-steps per 1 ms cycle.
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
        c.within(&[(
            "plant.lockstep_timeout_ms",
            self.lockstep_timeout_ms as f64,
            1.0,
            600_000.0,
            "ms",
        )])?;
        let n = &self.noise;
        c.within(&[
            ("plant.noise.imu_angle", n.imu_angle, 0.0, 0.1, "rad"),
            (
                "plant.noise.imu_angle_bias",
                n.imu_angle_bias,
                0.0,
                0.1,
                "rad",
            ),
            ("plant.noise.gyro", n.gyro, 0.0, 1.0, "rad/s"),
            ("plant.noise.gyro_bias", n.gyro_bias, 0.0, 1.0, "rad/s"),
            ("plant.noise.accel", n.accel, 0.0, 10.0, "m/s^2"),
            ("plant.noise.cylinder", n.cylinder, 0.0, 0.01, "m"),
            ("plant.noise.foot_force", n.foot_force, 0.0, 1e4, "N"),
            ("plant.noise.pressure", n.pressure, 0.0, 1e7, "Pa"),
            ("plant.vision.error_m", self.vision.error_m, 0.0, 1.0, "m"),
        ])?;
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(c.key("plant.substeps", "must be 1 to 1000"));
        }
        let v = &self.vision;
        c.above(&[
            ("plant.vision.range_m", v.range_m, 0.0, 1000.0, "m"),
            ("plant.vision.fov_deg", v.fov_deg, 0.0, 360.0, "deg"),
            ("plant.vision.rate_hz", v.rate_hz, 0.0, 100.0, "Hz"),
        ])?;
        Ok(())
    }
}
