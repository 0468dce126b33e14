//! The whole control stack and its plant stepped in one thread, in the mesh's order and with
//! the mesh's pipeline delays: what `hexmesh launch --clock lockstep` computes, without the
//! processes. The services are the same pure libraries the mesh's shells wire to iceoryx2;
//! the robot link is the same wire protocol, encoded and decoded, without the socket.
//!
//! One cycle n, as the lockstep mesh runs it (docs/architecture.md):
//! 1. the plant's obstacle frame (at `vision.rate_hz`) and state frame n go to
//!    sensor-io, which publishes the report and `robot/state` n;
//! 2. the estimator steps on state n with the phases planned for n (none before PLAN_LEAD);
//! 3. the planner steps on state n with the estimate of n - TERRAIN_DELAY (none before) and
//!    the newest obstacle report up to n, and plans cycle n + PLAN_LEAD;
//! 4. each leg worker steps on state n with the setpoint planned for n (none before PLAN_LEAD);
//! 5. sensor-io gathers the six commands, its command frame goes to the plant, which applies
//!    it and steps to state n + 1.
//!
//! Like the plant process, a run of N cycles sends N + 1 state frames and applies N commands:
//! the mesh still answers the last frame, the plant does not step on it.

use anyhow::{bail, Context, Result};
use estimator::Estimator;
use hexmesh_config::{ClockMode, Launch};
use hexmesh_cycle::{now_ns, Input};
use hexmesh_protocol::{
    decode, encode_command, encode_obstacles, encode_state, CommandFrame, Frame, COMMAND_FRAME_LEN,
    OBSTACLES_FRAME_LEN, STATE_FRAME_LEN,
};
use hexmesh_robot::RobotModel;
use hexsim::setup::Setup;
use hexsim::stats::Meter;
use hexsim::Plant;
use ipc_types::topics::at;
use ipc_types::{
    LegSetpoint, MeshSample, SampleRef, TerrainEstimate, LEGS, PLAN_LEAD, TERRAIN_DELAY, TOPICS,
};
use leg_ctrl::{LegController, LegInputs};
use planner::{ObstacleReports, Planner, PlannerInputs};
use recorder::recording::Recorded;
use sensor_io::{SensorIo, SessionRules};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Setpoints kept by the cycle they are for: the planner is PLAN_LEAD cycles ahead.
const PLAN_RING: usize = PLAN_LEAD as usize + 1;

/// What a run is: the launch file and the command line's overrides.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// Robot time, s (`None`: the file's `mesh.duration_s`; it must be finite).
    pub duration_s: Option<f64>,
    pub seed: Option<u64>,
    /// The plant's terrain (`None`: the file's `plant.terrain`).
    pub terrain: Option<PathBuf>,
}

/// One sample as a shell would publish it: on the service `topic` (its index in
/// [`ipc_types::TOPICS`], which is also its place in a recording).
#[derive(Debug, Clone, Copy)]
pub struct Published<'a> {
    pub topic: usize,
    pub sample: SampleRef<'a>,
}

impl<'a> Published<'a> {
    /// `v` on topic `topic` (of `v`'s type: asserted).
    pub fn on<T: MeshSample>(topic: usize, v: &'a T) -> Self {
        assert_eq!(
            TOPICS[topic].kind,
            T::KIND,
            "{} is not of this type",
            TOPICS[topic].name
        );
        Published {
            topic,
            sample: v.sample_ref(),
        }
    }

    /// The iceoryx2 service the mesh publishes this sample on.
    pub fn service(&self) -> &'static str {
        TOPICS[self.topic].name
    }
}

/// The mesh in one thread.
pub struct Sim {
    seed: u64,
    cycles: u64,
    n: u64,
    plant: Plant,
    meter: Option<Meter>,
    vision_period: u64,
    robot_addr: SocketAddr,
    io: SensorIo,
    estimator: Estimator,
    planner: Planner,
    legs: Vec<LegController>,
    frame: hexmesh_protocol::StateFrame,
    /// The estimate of the cycle before (the planner's input).
    last_estimate: Option<TerrainEstimate>,
    /// Setpoints by the cycle they are for, slot `cycle % PLAN_RING`.
    plans: [Option<[LegSetpoint; LEGS]>; PLAN_RING],
    /// The planner's obstacle reports (the rule its shell uses).
    reports: ObstacleReports,
    planner_stats: planner::RunStats,
    frame_sent_ns: u64,
    terrain_path: PathBuf,
    steady: alloc_count::SteadyState,
    /// State frame in to command frame out, in this thread.
    answer: hexmesh_stats::Histogram,
    state_buf: [u8; STATE_FRAME_LEN],
    obstacles_buf: [u8; OBSTACLES_FRAME_LEN],
    command_buf: [u8; COMMAND_FRAME_LEN],
}

/// Why a launch file cannot run in one process.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(
        "{0}: no [plant] section: `hexmesh sim` steps the plant (a real robot runs only as a mesh)"
    )]
    NoPlant(String),
    #[error(
        "{0}: legs on CAN run only as a mesh (`hexmesh launch`): the CAN link is the point of it"
    )]
    Can(String),
    #[error("{0}: a run in one process needs a finite duration (mesh.duration_s or --duration)")]
    Endless(String),
    #[error("{path}: process `{name}` runs `{binary}`, which `hexmesh sim` does not know (it runs hexsim, sensor-io, estimator, planner, six leg-ctrl and the recorder)")]
    Unknown {
        path: String,
        name: String,
        binary: String,
    },
    #[error("{0}: the launch file runs {1} leg workers; `hexmesh sim` runs the six of the robot")]
    Legs(String, usize),
}

/// The binaries a launch file may run for `hexmesh sim` to stand in for them.
const KNOWN: [&str; 6] = [
    "hexsim",
    "sensor-io",
    "estimator",
    "planner",
    "leg-ctrl",
    "recorder",
];

fn check(launch: &Launch) -> Result<(), SimError> {
    let path = launch.path.display().to_string();
    if launch.file.plant.is_none() {
        return Err(SimError::NoPlant(path));
    }
    if launch.file.can.is_some() {
        return Err(SimError::Can(path));
    }
    for p in &launch.file.process {
        let binary = Path::new(p.binary.get_ref())
            .file_name()
            .map(|b| b.to_string_lossy().to_string())
            .unwrap_or_default();
        if !KNOWN.contains(&binary.as_str()) {
            return Err(SimError::Unknown {
                path,
                name: p.name.get_ref().clone(),
                binary,
            });
        }
        if binary == "leg-ctrl" && *p.instances.get_ref() != LEGS {
            return Err(SimError::Legs(path, *p.instances.get_ref()));
        }
    }
    Ok(())
}

impl Sim {
    /// The mesh of `launch` with the overrides of `opt`.
    pub fn new(launch: &Launch, opt: &SimOptions) -> Result<Self> {
        check(launch)?;
        let (_, seed, _) = launch.resolve(Some(ClockMode::Lockstep), opt.seed, None);
        let duration = opt.duration_s.unwrap_or(launch.file.mesh.duration_s);
        if !(duration > 0.0 && duration.is_finite()) {
            bail!(SimError::Endless(launch.path.display().to_string()));
        }
        let cycle = launch.file.mesh.cycle();
        let cycles = cycle.cycles(duration);
        let Setup {
            robot,
            mut plant,
            meter,
            terrain_path,
            vision_period,
            ..
        } = Setup::of(
            launch,
            opt.terrain.as_deref(),
            seed,
            ClockMode::Lockstep,
            cycles,
        )?;
        let io_cfg = &launch.file.sensor_io;
        let robot_addr: SocketAddr = io_cfg
            .robot
            .parse()
            .with_context(|| format!("sensor_io.robot `{}`", io_cfg.robot))?;
        let io = SensorIo::with_rules(robot_addr, SessionRules::of(io_cfg));
        let mut planner = Planner::new(&launch.file.planner, cycle, &robot);
        if let Some(path) = &launch.posture_net_path {
            if let Err(e) = planner.set_posture_net(planner::posture::Net::load(path)?) {
                tracing::warn!("{}: {e}", path.display());
            }
        }
        let legs = (0..LEGS)
            .map(|l| LegController::new(&launch.file.leg_ctrl, cycle, &robot.legs, l as u32, seed))
            .collect();
        let estimator = Estimator::new(&launch.file.estimator, cycle, &robot);
        let frame = plant.sense();
        Ok(Sim {
            seed,
            cycles,
            n: 0,
            plant,
            meter: Some(meter),
            vision_period,
            robot_addr,
            io,
            estimator,
            planner,
            legs,
            frame,
            last_estimate: None,
            plans: [None; PLAN_RING],
            reports: ObstacleReports::default(),
            planner_stats: planner::RunStats::default(),
            frame_sent_ns: now_ns(),
            terrain_path,
            steady: alloc_count::SteadyState::new(100),
            answer: hexmesh_stats::Histogram::default(),
            state_buf: [0; STATE_FRAME_LEN],
            obstacles_buf: [0; OBSTACLES_FRAME_LEN],
            command_buf: [0; COMMAND_FRAME_LEN],
        })
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn cycles(&self) -> u64 {
        self.cycles
    }
    /// Cycles stepped so far.
    pub fn cycle(&self) -> u64 {
        self.n
    }
    pub fn terrain_path(&self) -> &Path {
        &self.terrain_path
    }
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    /// True once every cycle of the run is done.
    pub fn done(&self) -> bool {
        self.n > self.cycles
    }

    /// One cycle: the state frame of cycle n through the whole stack and, except for the last
    /// frame of the run, the command back into the plant and its step to n + 1. Every sample
    /// the mesh would publish goes to `out`, in the mesh's order. No allocation (apart from
    /// what `out` does), no lock, no system call but the clock.
    pub fn step(&mut self, out: &mut impl FnMut(Published)) -> Result<()> {
        let n = self.n;
        if n == 0 {
            encode_state(&self.frame, &mut self.state_buf);
        }
        // 1. sensor-io: the report sent before the frame, then the frame
        if let Some(report) = self.io.take_obstacle_report(now_ns()) {
            self.reports.push(report);
            self.planner_stats.obstacle_reports += 1;
            emit(out, Published::on(at::OBSTACLES, &report));
        }
        let Some(_) = self.io.on_datagram(&self.state_buf, self.robot_addr) else {
            bail!("cycle {n}: sensor-io refused the plant's state frame");
        };
        let state = self.io.state(now_ns()).context("sensor-io has no state")?;
        emit(out, Published::on(at::ROBOT_STATE, &state));
        // 2. estimator, with the phases planned for n (none before PLAN_LEAD)
        let slot = (n % PLAN_RING as u64) as usize;
        let planned_n = self.plans[slot].filter(|p| p[0].header.seq == n);
        let found: [Input<LegSetpoint>; LEGS] =
            core::array::from_fn(|l| Input::exact_or_missing(planned_n.map(|p| p[l])));
        let mut est = self
            .estimator
            .step(&state, &estimator::planned_phases(n, &found));
        est.header.publish_time_ns = now_ns();
        emit(out, Published::on(at::EST_TERRAIN, &est));
        // 3. planner: the estimate of n - TERRAIN_DELAY, none before
        const { assert!(TERRAIN_DELAY == 1, "one estimate is kept") };
        let terrain = planner::terrain_cycle(n).and_then(|_| {
            let found = Input::exact_or_missing(self.last_estimate);
            planner::take_terrain(found, &mut self.planner_stats.stale_terrain)
        });
        let mut plan = self.planner.step(&PlannerInputs::on_state(
            &state,
            terrain.as_ref(),
            self.reports.up_to(n),
        ));
        self.planner_stats.cycles += 1;
        let now = now_ns();
        for (l, sp) in plan.iter_mut().enumerate() {
            sp.header.publish_time_ns = now;
            emit(out, Published::on(at::PLAN_LEG[l], sp));
        }
        self.last_estimate = Some(est);
        // 4. legs: the setpoint planned for n, none before PLAN_LEAD
        self.plans[((n + PLAN_LEAD) % PLAN_RING as u64) as usize] = Some(plan);
        for (l, ctrl) in self.legs.iter_mut().enumerate() {
            let (setpoint, stale) = leg_ctrl::take_setpoint(n, found[l]);
            let mut cmd = ctrl.step(&LegInputs {
                state: &state,
                setpoint: setpoint.as_ref(),
                stale,
            });
            cmd.header.publish_time_ns = now_ns();
            emit(out, Published::on(at::LEG_COMMAND[l], &cmd));
            self.io.on_command(&cmd);
        }
        // 5. sensor-io's command frame
        let arrived = self.frame_sent_ns;
        if let Some(c) = self.io.finish_cycle(now_ns() - arrived, now_ns()) {
            encode_command(&c, &mut self.command_buf);
            self.answer.add(now_ns() - arrived);
        }
        let mut stats = *self.io.stats();
        stats.header.publish_time_ns = now_ns();
        emit(out, Published::on(at::IO_STATS, &stats));
        self.steady.cycle(n);
        self.n += 1;
        if n == self.cycles {
            return Ok(()); // the plant ends the run without stepping on the last frame
        }
        // the plant: the command answering frame n, then the step to n + 1
        match decode(&self.command_buf) {
            Ok(Frame::Command(c)) if c.seq == self.frame.seq => self.apply(&c, out, n),
            _ => {
                if let Some(m) = &mut self.meter {
                    m.missed(n);
                }
            }
        }
        self.frame = self.plant.step();
        if let Some(m) = &mut self.meter {
            self.frame.missed_commands = m.stats_mut().missed_commands as u32;
        }
        if self.frame.seq.is_multiple_of(self.vision_period) {
            encode_obstacles(&self.plant.detect(), &mut self.obstacles_buf);
            if let Some(m) = &mut self.meter {
                m.stats_mut().obstacle_frames += 1;
            }
            // a report the link refuses is counted there, as over UDP
            let _ = self.io.on_datagram(&self.obstacles_buf, self.robot_addr);
        }
        encode_state(&self.frame, &mut self.state_buf);
        self.frame_sent_ns = now_ns();
        let t = self.plant.truth();
        if let Some(m) = &mut self.meter {
            m.observe(&t);
        }
        emit(out, Published::on(at::TRUTH, &t));
        Ok(())
    }

    fn apply(&mut self, c: &CommandFrame, out: &mut impl FnMut(Published), n: u64) {
        if let Some(m) = &mut self.meter {
            m.answered(now_ns() - self.frame_sent_ns);
        }
        self.plant.apply(c);
        if n == 0 {
            // the truth of cycle 0, once the mesh has answered its first frame
            emit(out, Published::on(at::TRUTH, &self.plant.truth()));
        }
    }

    /// Runs every remaining cycle.
    pub fn run(&mut self, out: &mut impl FnMut(Published)) -> Result<()> {
        while !self.done() {
            self.step(out)?;
        }
        Ok(())
    }

    /// The statistics files the mesh's processes write at exit, into `dir` (what
    /// `hexmesh launch`'s summary reads): plant, sensor-io, estimator, planner, the legs.
    /// `wall_s` and `cpu_s`: the run's, all of it counted as the plant's.
    pub fn write_stats(&mut self, dir: &Path, wall_s: f64, cpu_s: f64) -> Result<()> {
        use hexmesh_cycle::{write_json, SteadyStats};
        let meter = self.meter.take().context("statistics already written")?;
        let mut plant = meter.finish(&self.plant, self.n.min(self.cycles));
        plant.wall_s = wall_s;
        plant.cpu_s = cpu_s;
        write_json(dir, "plant", &plant)?;
        // one loop for all of it, booked as sensor-io's (the cycle's start and end); what the
        // caller allocated for the samples (a recording) is not the loop's and not iceoryx2's
        let steady = SteadyStats {
            steady_iceoryx2_loan_allocations: 0,
            ..SteadyStats::from(self.steady.result())
        };
        let mut io = sensor_io::RunStats::from(self.io.stats());
        io.steady = steady;
        io.robot_time_s = self.io.robot_time_span_ns() as f64 * 1e-9;
        io.last_robot_seq = self.io.last_robot_seq();
        io.robot_missed_commands = self.io.robot_missed_commands();
        io.answer = self.answer.summary();
        write_json(dir, "sensor-io", &io)?;
        write_json(dir, "estimator", &SteadyStats::default())?;
        let mut p = self.planner_stats.clone();
        p.stopped_steps = self.planner.stopped_steps();
        p.steep_steps = self.planner.steep_steps();
        p.touchdowns = self.planner.touchdowns;
        p.cones = self.planner.cones;
        p.mapped_obstacles = self.planner.avoidance().map_or(0, |a| a.mapped().len());
        p.posture = self
            .planner
            .posture_report()
            .map(planner::PostureStats::from);
        write_json(dir, "planner", &p)?;
        for (l, c) in self.legs.iter().enumerate() {
            let s = leg_ctrl::RunStats {
                leg: *c.stats(),
                steady: SteadyStats::default(),
            };
            write_json(dir, &format!("leg-ctrl-{l}-sim"), &s)?;
        }
        Ok(())
    }
}

/// A sample to the caller; what the caller allocates for it (a recording) is counted apart
/// from the cycle's own allocations.
fn emit(out: &mut impl FnMut(Published), p: Published) {
    alloc_count::excluded(|| out(p));
}

/// Records a run like the launched recorder: the same channels, the same payloads, robot
/// time on the timeline.
pub struct RecordingTap {
    rec: recorder::recording::Recording,
    /// Each topic's publisher's sample count, by [`Published::topic`].
    counts: Vec<u64>,
    samples: u64,
}

impl RecordingTap {
    /// A new recording at `path` of the run `launch`, `opt`, seed `seed`.
    pub fn create(path: &Path, launch: &Launch, sim: &Sim) -> Result<Self> {
        use recorder::recording::{mesh_services, spec_for, Clock, Recording};
        let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
        let meta = vec![
            ("launch_file", launch.path.display().to_string()),
            ("launch", launch.text.clone()),
            ("robot", read(&launch.robot_path)),
            ("terrain_file", sim.terrain_path().display().to_string()),
            ("terrain", read(sim.terrain_path())),
            ("seed", sim.seed().to_string()),
            ("clock", "lockstep".to_string()),
            ("runner", "hexmesh sim (one process)".to_string()),
            ("version", env!("CARGO_PKG_VERSION").to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let services = mesh_services();
        let specs = services.iter().filter_map(|s| spec_for(s)).collect();
        let robot = RobotModel::load(&launch.robot_path)?;
        let rec = Recording::create(
            path,
            meta,
            specs,
            Clock::new(true),
            Some(robot),
            recorder::Rotation::new(0.0, 0.0),
        )?;
        Ok(RecordingTap {
            rec,
            counts: vec![0; services.len()],
            samples: 0,
        })
    }

    /// One sample; every 20 samples a pass ends (the 3D view, the counters once a second).
    pub fn record(&mut self, p: Published) -> Result<()> {
        let i = p.topic;
        self.counts[i] += 1;
        let count = self.counts[i];
        ipc_types::with_sample!(p.sample, v => Recorded::write_to(v, &mut self.rec, i, count))?;
        self.samples += 1;
        if self.samples.is_multiple_of(20) {
            self.rec.end_pass(false)?;
        }
        Ok(())
    }

    /// The counters, for the recorder's statistics file.
    pub fn stats(&self) -> recorder::RecorderStats {
        self.rec.stats()
    }

    /// Closes the recording: every file written.
    pub fn finish(self) -> Result<Vec<PathBuf>> {
        self.rec.finish()
    }
}

/// A whole run: `launch` with `opt`, recorded to `record` if given, the statistics files
/// written into `stats_dir`. Returns the recording's files.
pub fn run(
    launch: &Launch,
    opt: &SimOptions,
    record: Option<&Path>,
    stats_dir: &Path,
) -> Result<Vec<PathBuf>> {
    let wall0 = std::time::Instant::now();
    let cpu0 = hexsim::stats::process_cpu_s();
    let mut sim = Sim::new(launch, opt)?;
    let mut tap = record
        .map(|p| RecordingTap::create(p, launch, &sim))
        .transpose()?;
    let mut failed: Option<anyhow::Error> = None;
    sim.run(&mut |p| {
        if let (Some(t), None) = (&mut tap, &failed) {
            if let Err(e) = t.record(p) {
                failed = Some(e);
            }
        }
    })?;
    let mut files = Vec::new();
    if let Some(t) = tap {
        let stats = t.stats();
        let failure = match failed {
            Some(e) => Some(format!("{e:#}")),
            None => match t.finish() {
                Ok(f) => {
                    files = f;
                    None
                }
                Err(e) => Some(format!("{e:#}")),
            },
        };
        let r = recorder::RunStats {
            stats,
            failed_at_s: failure.as_ref().map(|_| wall0.elapsed().as_secs_f64()),
            failed: failure,
        };
        hexmesh_cycle::write_json(stats_dir, "recorder", &r)?;
    }
    sim.write_stats(
        stats_dir,
        wall0.elapsed().as_secs_f64(),
        hexsim::stats::process_cpu_s() - cpu0,
    )?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{LegCommand, RobotState};

    /// A sample's topic index is the place of its service in the recording's topic list.
    #[test]
    fn a_samples_topic_is_its_place_in_the_recording() {
        let services = recorder::recording::mesh_services();
        let c = LegCommand::default();
        for l in 0..LEGS {
            let p = Published::on(at::LEG_COMMAND[l], &c);
            assert_eq!(services[p.topic], p.service());
            assert_eq!(p.service(), ipc_types::names::LEG_COMMAND[l]);
        }
        let s = RobotState::default();
        assert_eq!(Published::on(at::ROBOT_STATE, &s).service(), services[0]);
    }

    #[test]
    #[should_panic(expected = "is not of this type")]
    fn a_sample_on_another_types_topic_is_refused() {
        let c = LegCommand::default();
        Published::on(at::PLAN_LEG[0], &c);
    }
}
