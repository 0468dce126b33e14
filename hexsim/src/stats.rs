//! The plant's statistics file, written by `hexsim` when it stops and read back by the
//! launcher's summary.

use crate::can::CanStats;

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
/// The plant's statistics file (`plant.json`).
pub struct RunStats {
    pub clock: String,
    pub cycles: u64,
    pub missed_commands: u64,
    pub late_commands: u64,
    /// Realtime cycles the plant itself started late by more than 2 ms (host load).
    pub overruns: u64,
    /// The first cycles whose command was missed.
    pub first_misses: Vec<u64>,
    pub latency_ns: Percentiles,
    pub wall_s: f64,
    pub robot_s: f64,
    pub start: [f64; 3],
    pub end: [f64; 3],
    pub distance_m: f64,
    pub stood_up: bool,
    pub terrain: String,
    pub max_tilt_deg: f64,
    pub min_clearance_m: f64,
    pub mean_height_m: f64,
    /// Hydraulic energy delivered by the pump, J, and in the last complete stride.
    pub energy_j: f64,
    pub stride_energy_j: f64,
    pub strides: u32,
    pub peak_supply_pressure_mpa: f64,
    /// Over the whole run: mean load pressure the pump followed, the share of time a hip,
    /// thigh or knee cylinder set it, and mean chamber pressures by joint, MPa.
    pub pressure: PressureSummary,
    pub obstacle_frames: u64,
    /// The CAN side, if some legs are on CAN.
    pub can: Option<CanStats>,
    /// Ground truth at the end of the run.
    pub end_truth: EndTruth,
    /// CPU seconds of this process.
    pub cpu_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EndTruth {
    /// Sum of the feet's vertical forces over m g.
    pub foot_load_ratio: f64,
    pub torso_ground_force_n: f64,
    pub torso_clearance_m: f64,
    pub rpy_deg: [f64; 3],
    /// Roll and pitch of a torso lying on the true plane under the feet, degrees.
    pub ground_roll_deg: f64,
    pub ground_pitch_deg: f64,
    pub sinkage_m: [f64; 6],
    pub speed_m_s: f64,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub count: usize,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

pub fn percentiles(v: &mut [u64]) -> Percentiles {
    v.sort_unstable();
    let at = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    Percentiles {
        count: v.len(),
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: v.last().copied().unwrap_or(0),
    }
}

/// The pump's load pressure and the cylinders' chamber pressures over the run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PressureSummary {
    /// Mean load pressure the pump followed, MPa.
    pub mean_max_load_mpa: f64,
    /// Share of the time a hip, thigh or knee cylinder set it.
    pub max_load_share: [f64; 3],
    /// Mean chamber pressures by joint, MPa.
    pub mean_p_a_mpa: [f64; 3],
    pub mean_p_b_mpa: [f64; 3],
}
