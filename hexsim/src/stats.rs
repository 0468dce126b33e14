//! The plant's statistics file, written by `hexsim` when it stops and read back by the
//! launcher's summary.

use crate::can::CanStats;
use crate::Plant;
use ipc_types::GroundTruth;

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
    /// The last complete stride's length, s, and the torso's horizontal travel in it, m.
    #[serde(default)]
    pub stride_time_s: f64,
    #[serde(default)]
    pub stride_distance_m: f64,
    /// The pump's energy by where it went, J (`ipc_types::budget`).
    #[serde(default)]
    pub energy_budget_j: [f64; 6],
    pub peak_supply_pressure_mpa: f64,
    /// The largest true ground force on one foot (its z component), N.
    #[serde(default)]
    pub max_foot_force_n: f64,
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
    /// Its voluntary context switches (wake-ups from a wait).
    #[serde(default)]
    pub wakeups: u64,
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
    let at = |q: f64| hexmesh_stats::quantile(v, q).unwrap_or(0);
    Percentiles {
        count: v.len(),
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: v.last().copied().unwrap_or(0),
    }
}

/// Energy as the paper measures it, from the last complete stride: the mean hydraulic power,
/// the energy of one step (paper Table 3: "energy in each step", a step being one group's swing
/// of `step_time_s`), and the cost of transport P / (m g v).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StrideEnergy {
    pub stride_s: f64,
    pub stride_j: f64,
    pub distance_m: f64,
    pub mean_power_w: f64,
    pub step_j: f64,
    pub cost_of_transport: f64,
}

/// The energy budget's terms as "name X kJ (Y %)" of `total`, J (`ipc_types::budget` order).
pub fn budget_parts(budget: &[f64; 6], total: f64) -> [String; 6] {
    core::array::from_fn(|i| {
        format!(
            "{} {:.1} kJ ({:.0} %)",
            ipc_types::budget::NAMES[i],
            budget[i] / 1e3,
            100.0 * budget[i] / total
        )
    })
}

impl StrideEnergy {
    /// From a stride of `stride_j` over `stride_s` and `distance_m`, a robot of weight
    /// `weight_n` stepping every `step_time_s`; none before a stride is complete.
    pub fn new(
        stride_j: f64,
        stride_s: f64,
        distance_m: f64,
        weight_n: f64,
        step_time_s: f64,
    ) -> Option<Self> {
        if !(stride_s > 0.0 && stride_j.is_finite()) {
            return None;
        }
        let p = stride_j / stride_s;
        let v = distance_m / stride_s;
        Some(StrideEnergy {
            stride_s,
            stride_j,
            distance_m,
            mean_power_w: p,
            step_j: p * step_time_s,
            cost_of_transport: if v > 0.0 {
                p / (weight_n * v)
            } else {
                f64::INFINITY
            },
        })
    }
}

/// The pump's load pressure and the cylinders' chamber pressures over the run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PressureSummary {
    /// Mean load pressure the pump followed, MPa.
    pub mean_max_load_mpa: f64,
    /// Share of the time a hip, thigh or knee cylinder set it, or none (every valve closed).
    pub max_load_share: [f64; 4],
    /// Outside transients, p50 and p99 of how far the pump pressure sat from the sensed load
    /// plus margin, MPa, and the share of cycles that were outside transients.
    #[serde(default)]
    pub tracking_p50_mpa: f64,
    #[serde(default)]
    pub tracking_p99_mpa: f64,
    #[serde(default)]
    pub steady_share: f64,
    /// Mean chamber pressures by joint, MPa.
    pub mean_p_a_mpa: [f64; 3],
    pub mean_p_b_mpa: [f64; 3],
}

/// The plant's run accounting, truth by truth: fed by `hexsim` (a process behind UDP) and by
/// `hexmesh sim` (in one process) alike, so both write the same statistics file.
#[derive(Debug)]
pub struct Meter {
    stats: RunStats,
    latencies: Vec<u64>,
    height_sum: f64,
    height_n: u64,
}

impl Meter {
    /// `start`: the truth before the first step; `cycles`: room for that many latencies.
    pub fn new(clock: &str, terrain: &str, start: &GroundTruth, cycles: u64) -> Self {
        Meter {
            stats: RunStats {
                clock: clock.into(),
                min_clearance_m: f64::INFINITY,
                terrain: terrain.into(),
                start: start.position,
                ..Default::default()
            },
            latencies: Vec::with_capacity(cycles.min(10_000_000) as usize),
            height_sum: 0.0,
            height_n: 0,
        }
    }

    pub fn stats_mut(&mut self) -> &mut RunStats {
        &mut self.stats
    }

    /// A command answered the state frame `ns` after it left.
    pub fn answered(&mut self, ns: u64) {
        if self.latencies.len() < self.latencies.capacity() {
            self.latencies.push(ns);
        }
    }

    /// A command missed its cycle `n`.
    pub fn missed(&mut self, n: u64) {
        self.stats.missed_commands += 1;
        if self.stats.first_misses.len() < 32 {
            self.stats.first_misses.push(n);
        }
    }

    /// The truth after a step.
    pub fn observe(&mut self, t: &GroundTruth) {
        let s = &mut self.stats;
        s.peak_supply_pressure_mpa = s.peak_supply_pressure_mpa.max(t.supply_pressure / 1e6);
        for f in &t.foot_force {
            s.max_foot_force_n = s.max_foot_force_n.max(f.z);
        }
        s.stood_up |= t.standing();
        if s.stood_up {
            s.max_tilt_deg = s.max_tilt_deg.max(t.tilt_deg());
            s.min_clearance_m = s.min_clearance_m.min(t.torso_clearance);
            self.height_sum += t.position[2];
            self.height_n += 1;
        }
    }

    /// The statistics after `cycles` steps (`cpu_s`, `can` and `wall_s` are the caller's).
    pub fn finish(mut self, plant: &Plant, cycles: u64) -> RunStats {
        let end = plant.truth();
        let mut stats = self.stats;
        stats.end_truth = EndTruth {
            foot_load_ratio: end.foot_force.iter().map(|f| f.z).sum::<f64>()
                / plant.robot().weight(),
            torso_ground_force_n: end.torso_ground_force,
            torso_clearance_m: end.torso_clearance,
            rpy_deg: end.rpy.map(f64::to_degrees),
            ground_roll_deg: end.slope_roll.to_degrees(),
            ground_pitch_deg: end.slope_pitch.to_degrees(),
            sinkage_m: end.sinkage,
            speed_m_s: end.velocity.iter().map(|v| v * v).sum::<f64>().sqrt(),
        };
        stats.cycles = cycles;
        stats.robot_s = plant.cycle().time_s(cycles);
        stats.end = end.position;
        stats.distance_m = end.position[0] - stats.start[0];
        stats.mean_height_m = if self.height_n > 0 {
            self.height_sum / self.height_n as f64
        } else {
            0.0
        };
        if !stats.min_clearance_m.is_finite() {
            stats.min_clearance_m = end.torso_clearance;
        }
        stats.latency_ns = percentiles(&mut self.latencies);
        (stats.energy_j, stats.stride_energy_j, stats.strides) =
            (end.energy, end.stride_energy, end.strides);
        (stats.stride_time_s, stats.stride_distance_m) = (end.stride_time, end.stride_distance);
        stats.energy_budget_j = end.energy_budget;
        let ps = plant.pressure;
        let n = ps.sub_steps.max(1) as f64;
        let mpa = |v: f64| (v / n / 1e4).round() / 1e2;
        stats.pressure = PressureSummary {
            mean_max_load_mpa: mpa(ps.max_load),
            max_load_share: ps
                .max_load_by_joint
                .map(|c| (c as f64 / n * 1e3).round() / 1e3),
            mean_p_a_mpa: ps.p_a.map(mpa),
            mean_p_b_mpa: ps.p_b.map(mpa),
            ..Default::default()
        };
        if let (Some((p50, n)), Some((p99, _))) =
            (ps.tracking_quantile(0.5), ps.tracking_quantile(0.99))
        {
            stats.pressure.tracking_p50_mpa = p50 / 1e6;
            stats.pressure.tracking_p99_mpa = p99 / 1e6;
            stats.pressure.steady_share = (n as f64 / cycles.max(1) as f64 * 1e3).round() / 1e3;
        }
        stats
    }
}

/// Voluntary context switches of this process so far.
pub fn process_wakeups() -> u64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid out-pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    u.ru_nvcsw as u64
}

/// CPU seconds (user and system) of this process so far.
pub fn process_cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid out-pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    u.ru_utime.tv_sec as f64
        + u.ru_utime.tv_usec as f64 * 1e-6
        + u.ru_stime.tv_sec as f64
        + u.ru_stime.tv_usec as f64 * 1e-6
}
