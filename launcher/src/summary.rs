//! The end-of-run summary, gathered from the statistics files every process writes at exit.

use hexmesh_mesh::{read_stats, HistogramSummary, SteadyStats};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Written by `hexmesh launch --summary-json`; `hexmesh bench` reads it back.
/// One restart: s after the launch, the process, why it ended, the delay before it started.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Restart {
    pub at_s: f64,
    pub process: String,
    pub cause: String,
    pub delay_s: f64,
}

#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Summary {
    pub reason: String,
    pub wall_s: f64,
    pub robot_s: f64,
    pub clock: String,
    pub cycles: u64,
    /// Cycles whose command did not reach the robot in time (the plant's count).
    pub deadline_misses: u64,
    /// Realtime cycles the plant itself started late (host load), re-anchored, not bursted.
    pub plant_overruns: u64,
    /// Leg-cycles sensor-io held a leg at its last safe command.
    pub held_leg_cycles: u64,
    pub held_per_leg: Vec<u64>,
    pub rejected_datagrams: BTreeMap<String, u64>,
    pub restarts: BTreeMap<String, u32>,
    pub total_restarts: u32,
    /// Every restart: s after the launch, process, cause (exit code or signal), delay.
    pub restart_log: Vec<Restart>,
    pub distance_m: f64,
    pub stood_up: bool,
    pub mean_height_m: f64,
    pub min_clearance_m: f64,
    pub max_tilt_deg: f64,
    /// RMS of desired minus measured foot force over support-phase cycles, per leg, N.
    pub force_rms_per_leg: Vec<f64>,
    pub force_rms: f64,
    /// Per leg: cycles whose joint targets lay past a joint's range (clamped), and cycles with
    /// no inverse kinematics for the foot target (the last joints held).
    #[serde(default)]
    pub limit_cycles_per_leg: Vec<u64>,
    #[serde(default)]
    pub ik_failures_per_leg: Vec<u64>,
    pub latency_us: BTreeMap<String, f64>,
    pub recording: Option<String>,
    /// Why the recording stopped early and when (s after the recorder started): the file
    /// holds what came until about a second before (its closed chunks).
    pub recording_failed: Option<String>,
    pub recording_failed_at_s: Option<f64>,
    pub messages: BTreeMap<String, u64>,
    pub recorder_gaps: u64,
    pub dead_nodes_cleaned: u64,
    /// CPU seconds per process over the run (the plant's from its own accounting).
    pub cpu_s: BTreeMap<String, f64>,
    /// Voluntary context switches (wake-ups from a wait) per process over the run, start-up
    /// included (the plant's from its own accounting).
    pub wakeups: BTreeMap<String, u64>,
    /// Per 1 kHz loop after its warm-up: (cycles, own heap allocations, iceoryx2 loan allocations).
    pub steady_allocations: BTreeMap<String, (u64, u64, u64)>,
    pub leftover_shm: Vec<String>,
    /// The plant's own statistics as it wrote them (terrain, energy, final ground truth).
    pub plant: Option<hexsim::stats::RunStats>,
    /// Energy as the paper measures it, from the plant's last complete stride.
    #[serde(default)]
    pub stride_energy: Option<hexsim::stats::StrideEnergy>,
    /// The planner's statistics (obstacle reports, obstacles mapped, steps stopped).
    pub planner: Option<planner::RunStats>,
    /// sensor-io's CAN counters, when legs are on CAN: frames taken, problems by reason.
    pub can_frames: u64,
    pub can_rejected: BTreeMap<String, u64>,
    /// The learning inner loop's history, when it ran.
    pub inner_loop: Option<InnerLoop>,
    /// Runs of held cycles of a leg that had been controlled: leg, first cycle, cycles, and
    /// the wall time they lasted, ms (a stretched cycle shows as more ms than cycles).
    pub outages: Vec<sensor_io::OutageStats>,
    /// How late sensor-io's gather wait ended past its deadline, us (count, p50, p99, max).
    pub gather_late_us: HistogramSummary,
    /// The robot link from sensor-io's side (docs/protocol.md): frames answered, answer time
    /// (state in to command out, us), gaps, sessions, the robot's own missed commands.
    pub robot_link: RobotLink,
    /// How each process's input waits ended, by "process input" (every instance added):
    /// in lockstep both counts must stay 0 (docs/architecture.md, "Lockstep waits").
    pub waits: BTreeMap<String, hexmesh_mesh::WaitStats>,
    /// Sums of `waits`.
    pub wait_timeouts: u64,
    pub lost_wakeups: u64,
    /// Idle waits that ran out just before their notification came (a benign race).
    #[serde(default)]
    pub late_notifications: u64,
    /// Receives that failed, every process's (a sample lost to a broken connection).
    #[serde(default)]
    pub receive_errors: u64,
    /// The Zenoh tunnel's relay, when it ran (`hexmesh-tunnel`'s `tunnel.json`: per offered
    /// service the samples taken, offered and missed).
    pub tunnel: Option<serde_json::Value>,
}

#[derive(Debug, Default, Serialize, Deserialize)]
pub struct RobotLink {
    pub frames_answered: u64,
    pub answer_us: HistogramSummary,
    pub deadline_overruns: u64,
    pub seq_gaps: u64,
    pub sessions: u64,
    pub robot_stop_cycles: u64,
    pub session_hold_cycles: u64,
    pub robot_missed_commands: u64,
    pub last_robot_seq: u64,
}

/// Mean over the six legs, per 5 s bin of swing cycles (see `leg_ctrl::LegStats`).
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct InnerLoop {
    pub bin_s: f64,
    /// Mean |PD output| and |network output|, rad, summed over the three joints.
    pub pd_mean: Vec<f64>,
    pub nn_mean: Vec<f64>,
    /// RMS joint tracking error in swing, rad.
    pub joint_err_rms: Vec<f64>,
}

impl InnerLoop {
    /// (first, last) bin that holds swing cycles.
    fn span(&self) -> Option<(usize, usize)> {
        let first = self.pd_mean.iter().position(|v| *v > 0.0)?;
        let last = self.pd_mean.iter().rposition(|v| *v > 0.0)?;
        Some((first, last))
    }

    /// |u_f| / (|u_f| + |u_n|) in bin `k`.
    pub fn pd_share(&self, k: usize) -> f64 {
        let pd = self.pd_mean.get(k).copied().unwrap_or(0.0);
        let nn = self.nn_mean.get(k).copied().unwrap_or(0.0);
        if pd + nn > 0.0 {
            pd / (pd + nn)
        } else {
            0.0
        }
    }
}

/// A loop's steady-state counts: cycles, own allocations, those inside iceoryx2's loan.
fn steady(v: &SteadyStats) -> (u64, u64, u64) {
    (
        v.steady_cycles,
        v.steady_allocations as u64,
        v.steady_iceoryx2_loan_allocations as u64,
    )
}

impl Summary {
    pub fn collect(
        dir: &Path,
        recording: Option<&Path>,
        restarts: &[(String, u32)],
        wall_s: f64,
        reason: &str,
        dead_nodes_cleaned: u64,
        leftover_shm: Vec<String>,
    ) -> Self {
        let mut s = Summary {
            reason: reason.into(),
            wall_s,
            recording: recording.map(|p| p.display().to_string()),
            dead_nodes_cleaned,
            leftover_shm,
            ..Default::default()
        };
        for (n, r) in restarts {
            if *r > 0 {
                s.restarts.insert(n.clone(), *r);
            }
            s.total_restarts += r;
        }
        if let Some(p) = read_stats::<hexsim::stats::RunStats>(dir, "plant.json") {
            s.add_plant(p);
        }
        if let Some(v) = read_stats::<SteadyStats>(dir, "estimator.json") {
            s.steady_allocations.insert("estimator".into(), steady(&v));
        }
        s.planner = read_stats(dir, "planner.json");
        s.tunnel = read_stats(dir, "tunnel.json");
        if let Some(io) = read_stats::<sensor_io::RunStats>(dir, "sensor-io.json") {
            s.add_sensor_io(io);
        }
        // in name order: the sums over legs are then the same in every run
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .map(|rd| {
                rd.flatten()
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .collect()
            })
            .unwrap_or_default();
        names.sort();
        s.add_waits(dir, &names);
        s.add_leg_workers(dir, &names);
        if let Some(r) = read_stats::<recorder::RunStats>(dir, "recorder.json") {
            s.recording_failed = r.failed;
            s.recording_failed_at_s = r.failed_at_s;
            for (k, v) in r.stats.topics {
                s.messages.insert(k, v.messages);
                s.recorder_gaps += v.missing;
            }
        }
        s
    }

    /// The plant's statistics: the run's clock, cycles, robot time and walk, its latency.
    fn add_plant(&mut self, p: hexsim::stats::RunStats) {
        let s = self;
        s.clock = p.clock.clone();
        s.cycles = p.cycles;
        s.robot_s = p.robot_s;
        s.deadline_misses = p.missed_commands;
        s.plant_overruns = p.overruns;
        s.distance_m = p.distance_m;
        s.stood_up = p.stood_up;
        s.mean_height_m = p.mean_height_m;
        s.min_clearance_m = p.min_clearance_m;
        s.max_tilt_deg = p.max_tilt_deg;
        s.cpu_s.insert("plant".into(), p.cpu_s);
        s.wakeups.insert("plant".into(), p.wakeups);
        let l = &p.latency_ns;
        for (k, v) in [
            ("p50", l.p50),
            ("p99", l.p99),
            ("p999", l.p999),
            ("max", l.max),
        ] {
            s.latency_us.insert(k.into(), v as f64 / 1000.0);
        }
        s.plant = Some(p);
    }

    /// sensor-io's statistics: the robot link, held legs, CAN and rejected frames; without a
    /// plant, the run's cycles and robot time too.
    fn add_sensor_io(&mut self, io: sensor_io::RunStats) {
        let s = self;
        s.steady_allocations
            .insert("sensor-io".into(), steady(&io.steady));
        s.held_per_leg = io.held.to_vec();
        s.held_leg_cycles = s.held_per_leg.iter().sum();
        s.gather_late_us = io.gather_late;
        s.robot_link = RobotLink {
            frames_answered: io.commands_sent,
            answer_us: io.answer,
            deadline_overruns: io.deadline_overruns,
            seq_gaps: io.seq_gaps,
            sessions: io.sessions,
            robot_stop_cycles: io.robot_stop_cycles,
            session_hold_cycles: io.session_hold_cycles,
            robot_missed_commands: io.robot_missed_commands as u64,
            last_robot_seq: io.last_robot_seq,
        };
        if s.plant.is_none() {
            // a real robot, or a plant that died: cycles are the frames answered, misses
            // the robot's own count, robot time from its frames
            s.cycles = s.robot_link.frames_answered;
            s.deadline_misses = s.robot_link.robot_missed_commands;
            s.robot_s = io.robot_time_s;
        }
        s.can_frames = io.can_frames;
        s.can_rejected = io.can_rejected;
        s.rejected_datagrams = io.rejected;
        s.outages = io.outages;
    }

    /// Every process's input waits (`waits-NODE-PID.json`), summed by node and input.
    fn add_waits(&mut self, dir: &Path, names: &[String]) {
        for name in names {
            let Some(rest) = name
                .strip_prefix(hexmesh_mesh::WAITS_PREFIX)
                .and_then(|r| r.strip_suffix(".json"))
            else {
                continue;
            };
            // the node's name, without the instance's pid
            let node = rest.rsplit_once('-').map_or(rest, |(n, _)| n);
            let Some(m) = read_stats::<BTreeMap<String, hexmesh_mesh::WaitStats>>(dir, name) else {
                continue;
            };
            for (input, w) in m {
                self.waits
                    .entry(format!("{node} {input}"))
                    .or_default()
                    .add(&w);
                self.wait_timeouts += w.timed_out;
                self.lost_wakeups += w.lost_wakeups;
                self.late_notifications += w.late_notifications;
                self.receive_errors += w.receive_errors;
            }
        }
    }

    /// The leg workers' statistics, one file per process instance (a restarted worker writes
    /// its own): allocations, force tracking and the inner loop.
    fn add_leg_workers(&mut self, dir: &Path, names: &[String]) {
        let mut sums = [(0.0f64, 0u64); 6];
        let (mut limits, mut ik) = ([0u64; 6], [0u64; 6]);
        let mut inner = InnerLoop {
            bin_s: 5.0,
            ..Default::default()
        };
        let add = |to: &mut Vec<f64>, v: &[f64]| {
            let n = v.iter().rposition(|x| *x != 0.0).map_or(0, |i| i + 1);
            if to.len() < n {
                to.resize(n, 0.0);
            }
            for (t, x) in to.iter_mut().zip(&v[..n]) {
                *t += x / 6.0;
            }
        };
        for name in names {
            let Some(rest) = name.strip_prefix("leg-ctrl-") else {
                continue;
            };
            let Some(leg) = rest.split('-').next().and_then(|l| l.parse::<usize>().ok()) else {
                continue;
            };
            if let (Some(v), true) = (read_stats::<leg_ctrl::RunStats>(dir, name), leg < 6) {
                let e = self
                    .steady_allocations
                    .entry(format!("leg-ctrl-{leg}"))
                    .or_default();
                let (c, a, x) = steady(&v.steady);
                *e = (e.0 + c, e.1 + a, e.2 + x);
                sums[leg].0 += v.leg.force_err_sq_sum;
                sums[leg].1 += v.leg.support_cycles;
                limits[leg] += v.leg.limit_cycles;
                ik[leg] += v.leg.ik_failures;
                add(&mut inner.pd_mean, &v.leg.pd_mean);
                add(&mut inner.nn_mean, &v.leg.nn_mean);
                add(&mut inner.joint_err_rms, &v.leg.joint_err_rms);
            }
        }
        self.limit_cycles_per_leg = limits.to_vec();
        self.ik_failures_per_leg = ik.to_vec();
        self.force_rms_per_leg = sums
            .iter()
            .map(|(e, n)| if *n > 0 { (e / *n as f64).sqrt() } else { 0.0 })
            .collect();
        let (e, n) = sums.iter().fold((0.0, 0u64), |a, b| (a.0 + b.0, a.1 + b.1));
        self.force_rms = if n > 0 { (e / n as f64).sqrt() } else { 0.0 };
        if inner.span().is_some() {
            self.inner_loop = Some(inner);
        }
    }

    /// The energy per step and cost of transport of the plant's last stride, for the robot and
    /// the gait of `launch`.
    pub fn add_stride_energy(&mut self, launch: &hexmesh_config::Launch) {
        let (Some(p), Ok(robot)) = (
            &self.plant,
            hexmesh_robot::RobotModel::load(&launch.robot_path),
        ) else {
            return;
        };
        self.stride_energy = hexsim::stats::StrideEnergy::new(
            p.stride_energy_j,
            p.stride_time_s,
            p.stride_distance_m,
            robot.weight(),
            launch.file.planner.step_time_s,
        );
    }

    pub fn add_cpu(&mut self, cpu: BTreeMap<String, f64>) {
        self.cpu_s.extend(cpu);
    }

    pub fn human(&self) -> String {
        let mut o = String::new();
        let mut line = |l: String| {
            o.push_str(&l);
            o.push('\n');
        };
        self.human_link(&mut line);
        self.human_robot(&mut line);
        self.human_control(&mut line);
        self.human_run(&mut line);
        o
    }

    /// The input waits that ran out and the receives that failed, when any did.
    fn human_waits(&self, line: &mut impl FnMut(String)) {
        if self.wait_timeouts > 0 || self.lost_wakeups > 0 {
            let w: Vec<String> = self
                .waits
                .iter()
                .filter(|(_, v)| v.timed_out > 0 || v.lost_wakeups > 0)
                .map(|(k, v)| format!("{k} {}/{}", v.timed_out, v.lost_wakeups))
                .collect();
            line(format!(
                "input waits:      {} ran to their limit, {} of them with the input there (a lost wake-up): {}",
                self.wait_timeouts,
                self.lost_wakeups,
                w.join(", ")
            ));
        }
        if self.receive_errors > 0 {
            let w: Vec<String> = self
                .waits
                .iter()
                .filter(|(_, v)| v.receive_errors > 0)
                .map(|(k, v)| format!("{k} {}", v.receive_errors))
                .collect();
            line(format!(
                "receive errors:   {} receives failed (a broken connection; those samples were not taken): {}",
                self.receive_errors,
                w.join(", ")
            ));
        }
    }

    /// The summary's first lines: how the run ended, the cycles, the robot link and its faults.
    fn human_link(&self, line: &mut impl FnMut(String)) {
        line("── hexmesh run summary ──".into());
        line(format!(
            "ended:            {} after {:.1} s wall, {:.1} s robot time ({})",
            self.reason, self.wall_s, self.robot_s, self.clock
        ));
        line(format!(
            "cycles:           {}   deadline misses: {}   held leg-cycles: {}   plant overruns: {}",
            self.cycles, self.deadline_misses, self.held_leg_cycles, self.plant_overruns
        ));
        let rejected: u64 = self.rejected_datagrams.values().sum();
        let nonzero: Vec<String> = self
            .rejected_datagrams
            .iter()
            .filter(|(_, v)| **v > 0)
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        line(format!(
            "rejected frames:  {rejected} {}",
            if nonzero.is_empty() {
                String::new()
            } else {
                format!("({})", nonzero.join(", "))
            }
        ));
        if self.can_frames > 0 || self.can_rejected.values().any(|v| *v > 0) {
            let nonzero: Vec<String> = self
                .can_rejected
                .iter()
                .filter(|(_, v)| **v > 0)
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            let can = self
                .plant
                .as_ref()
                .and_then(|p| p.can.clone())
                .unwrap_or_default();
            line(format!(
                "CAN:              {} sensor frames taken, problems: {}   plant: {} valve commands taken, {} missed",
                self.can_frames,
                if nonzero.is_empty() { "none".into() } else { nonzero.join(", ") },
                can.commands_taken,
                can.missed_commands,
            ));
        }
        let rl = &self.robot_link;

        line(format!(
            "robot link:       {} frames answered (answer p50 {:.0} us, p99 {:.0} us, max {:.0} us, {} after the deadline), {} frames lost, {} session{}, robot reports {} missed commands",
            rl.frames_answered,
            rl.answer_us.p50_us,
            rl.answer_us.p99_us,
            rl.answer_us.max_us,
            rl.deadline_overruns,
            rl.seq_gaps,
            rl.sessions,
            if rl.sessions == 1 { "" } else { "s" },
            rl.robot_missed_commands,
        ));
        if rl.robot_stop_cycles > 0 || rl.session_hold_cycles > 0 {
            line(format!(
                "robot held:       {} cycles in a robot stop, {} cycles standing after a restart or stop (the mesh does not walk on)",
                rl.robot_stop_cycles, rl.session_hold_cycles
            ));
        }
        self.human_waits(line);
        let late = &self.gather_late_us;
        if late.count > 0 {
            line(format!(
                "gather deadline:  reached in {} cycles, ended late by p50 {:.0} us, p99 {:.0} us, max {:.0} us",
                late.count, late.p50_us, late.p99_us, late.max_us
            ));
        }
        if !self.outages.is_empty() {
            let mut longest: Vec<_> = self.outages.iter().collect();
            longest.sort_by_key(|o| std::cmp::Reverse(o.cycles));
            let o: Vec<String> = longest
                .iter()
                .take(12)
                .map(|o| {
                    format!(
                        "{} {} cycles/{:.0} ms at {}",
                        hexmesh_robot::LEG_NAMES.get(o.leg as usize).unwrap_or(&"?"),
                        o.cycles,
                        o.wall_ms,
                        o.first_cycle
                    )
                })
                .collect();
            line(format!(
                "outages (longest): {}{}",
                o.join(", "),
                if self.outages.len() > 12 {
                    format!(" and {} more", self.outages.len() - 12)
                } else {
                    String::new()
                }
            ));
        }
    }

    /// Restarts, the robot's walk and the plant's figures.
    fn human_robot(&self, line: &mut impl FnMut(String)) {
        let r: Vec<String> = self
            .restarts
            .iter()
            .map(|(k, v)| format!("{k} x{v}"))
            .collect();
        line(format!(
            "restarts:         {} {}",
            self.total_restarts,
            r.join(", ")
        ));
        for x in self.restart_log.iter().take(20) {
            line(format!(
                "                  at {:.2} s: {} after {}, restarted {:.2} s later",
                x.at_s, x.process, x.cause, x.delay_s
            ));
        }
        if self.plant.is_none() {
            line("robot:            no plant statistics: no plant in this launch file, or it did not finish (its log says why); the figures above come from sensor-io".into());
        } else {
            line(format!(
            "robot:            stood up: {}   walked {:.2} m   mean height {:.3} m   min torso clearance {:.3} m   max tilt {:.2} deg",
            if self.stood_up { "yes" } else { "no" },
            self.distance_m,
            self.mean_height_m,
            self.min_clearance_m,
            self.max_tilt_deg
        ));
        }
        if let Some(p) = &self.plant {
            line(format!(
                "plant:            terrain {}   hydraulic energy {:.1} kJ ({} strides, last {:.1} kJ)   peak pump pressure {:.1} MPa   largest foot force {:.1} kN",
                p.terrain,
                p.energy_j / 1e3,
                p.strides,
                p.stride_energy_j / 1e3,
                p.peak_supply_pressure_mpa,
                p.max_foot_force_n / 1e3,
            ));
            if let Some(e) = &self.stride_energy {
                line(format!(
                    "energy:           last stride {:.1} kJ in {:.2} s over {:.2} m: {:.1} kW, {:.1} kJ per step, cost of transport {:.2}",
                    e.stride_j / 1e3,
                    e.stride_s,
                    e.distance_m,
                    e.mean_power_w / 1e3,
                    e.step_j / 1e3,
                    e.cost_of_transport
                ));
            }
            if p.energy_j > 0.0 {
                let b = hexsim::stats::budget_parts(&p.energy_budget_j, p.energy_j);
                line(format!(
                    "energy budget:    by flow: {}; by pressure: {}",
                    b[..3].join(", "),
                    b[3..].join(", ")
                ));
            }
            let ps = &p.pressure;
            if ps.steady_share > 0.0 {
                let share = ps.max_load_share.map(|s| format!("{:.0} %", s * 1e2));
                line(format!(
                    "load sensing:     mean load {:.2} MPa set by hip {}, thigh {}, knee {}, none {}; pump off load + margin outside transients ({:.0} % of cycles) p50 {:.2}, p99 {:.2} MPa",
                    ps.mean_max_load_mpa,
                    share[0],
                    share[1],
                    share[2],
                    share[3],
                    ps.steady_share * 1e2,
                    ps.tracking_p50_mpa,
                    ps.tracking_p99_mpa
                ));
            }
        }
    }

    /// The planner, the force tracking, the inner loop, latency and wake-ups.
    fn human_control(&self, line: &mut impl FnMut(String)) {
        let per: Vec<String> = self
            .force_rms_per_leg
            .iter()
            .map(|v| format!("{v:.0}"))
            .collect();
        if let Some(p) = &self.planner {
            if p.obstacle_reports > 0 {
                line(format!(
                    "planner:          {} obstacle reports, {} obstacles mapped, {} steps stopped for want of a safe heading",
                    p.obstacle_reports, p.mapped_obstacles, p.stopped_steps
                ));
            }
            if p.steep_steps > 0 {
                line(format!(
                    "planner:          {} steps held with every foot down: the ground steeper than max_slope_deg",
                    p.steep_steps
                ));
            }
        }
        line(format!(
            "force tracking:   RMS error {:.0} N in support (per leg {})",
            self.force_rms,
            per.join(" ")
        ));
        let (limits, ik): (u64, u64) = (
            self.limit_cycles_per_leg.iter().sum(),
            self.ik_failures_per_leg.iter().sum(),
        );
        if limits + ik > 0 {
            let each = |v: &[u64]| v.iter().map(u64::to_string).collect::<Vec<_>>().join(" ");
            line(format!(
                "joint limits:     {limits} leg-cycles asked past a joint's range (per leg {}), {ik} with no inverse kinematics (per leg {})",
                each(&self.limit_cycles_per_leg),
                each(&self.ik_failures_per_leg)
            ));
        }
        if let Some((i, (a, b))) = self.inner_loop.as_ref().and_then(|i| Some((i, i.span()?))) {
            let bin = |k: usize| {
                format!(
                    "{:.0}-{:.0} s",
                    k as f64 * i.bin_s,
                    (k + 1) as f64 * i.bin_s
                )
            };
            let at = |v: &[f64], k: usize| v.get(k).copied().unwrap_or(0.0) * 1e3;
            let (pd, nn, err) = (&i.pd_mean, &i.nn_mean, &i.joint_err_rms);
            line(format!(
                "inner loop:       PD |u_f| {:.2} -> {:.2} mrad, network |u_n| {:.2} -> {:.2} mrad, PD share {:.0} % -> {:.0} %, swing joint error {:.2} -> {:.2} mrad ({} vs {})",
                at(pd, a),
                at(pd, b),
                at(nn, a),
                at(nn, b),
                100.0 * i.pd_share(a),
                100.0 * i.pd_share(b),
                at(err, a),
                at(err, b),
                bin(a),
                bin(b)
            ));
        }
        let l = |k: &str| self.latency_us.get(k).copied().unwrap_or(0.0);
        line(format!("loop latency:     p50 {:.0} us  p99 {:.0} us  p99.9 {:.0} us  max {:.0} us (state out -> command back)", l("p50"), l("p99"), l("p999"), l("max")));
        if self.cycles > 0 && !self.wakeups.is_empty() {
            let per = |w: u64| w as f64 / self.cycles as f64;
            let total: u64 = self.wakeups.values().sum();
            let top: Vec<String> = self
                .wakeups
                .iter()
                .filter(|(n, _)| n.as_str() == "sensor-io" || n.as_str() == "plant")
                .map(|(n, w)| format!("{n} {:.1}", per(*w)))
                .collect();
            line(format!(
                "wake-ups:         {:.1} per cycle for the mesh ({}; start-up included)",
                per(total),
                top.join(", ")
            ));
        }
    }

    /// The recording and the control loops' allocations.
    fn human_run(&self, line: &mut impl FnMut(String)) {
        match &self.recording {
            Some(p) => {
                let total: u64 = self.messages.values().sum();
                line(format!(
                    "recording:        {p}: {total} messages on {} topics, {} samples lost on the way (gaps in the publishers' counts)",
                    self.messages.len(),
                    self.recorder_gaps
                ));
            }
            None => line("recording:        none".into()),
        }
        if let Some(cause) = &self.recording_failed {
            line(format!(
                "recording FAILED: {:.1} s after it started: {cause}; the mesh went on (exit code 3). The file is cut short: `hexmesh review --recover {}` makes it whole, with what was written until about 1 s before",
                self.recording_failed_at_s.unwrap_or(0.0),
                self.recording.as_deref().unwrap_or("FILE")
            ));
        }
        let allocs: u64 = self.steady_allocations.values().map(|v| v.1).sum();
        let loans: u64 = self.steady_allocations.values().map(|v| v.2).sum();
        let cycles: u64 = self.steady_allocations.values().map(|v| v.0).sum();
        let loans = if loans > 0 {
            format!(" (+{loans} inside iceoryx2 0.10's loan, one per published sample)")
        } else {
            String::new()
        };
        line(format!(
            "control loops:    {allocs} own heap allocations in {cycles} process-cycles after warm-up{loans}"
        ));
        if !self.leftover_shm.is_empty() {
            line(format!(
                "warning: shared memory left behind: {}",
                self.leftover_shm.join(" ")
            ));
        }
    }
}
