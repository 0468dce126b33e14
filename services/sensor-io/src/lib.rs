//! sensor-io's logic: validate robot datagrams into `RobotState`, gather the six leg commands of
//! a cycle, and hold a leg at its last safe command when its worker is late, missing or sends
//! non-finite targets. Every rejection is counted by reason; nothing here panics or allocates.
//! Legs on CAN ([`can`]) get their sensors from their own frames and are held as well while
//! those are missing or faulty.
//!
//! The robot link is a session (docs/protocol.md, "Sessions"): the mesh counts its own cycles
//! from the first accepted frame, a frame outside the session's window is counted and dropped,
//! and `confirm_frames` consecutive frames of a new sequence start a new session, after which
//! every leg is held where it stands. So are they while the robot reports a stop, and after.

pub mod can;

use hexmesh_cycle::SteadyStats;
use hexmesh_protocol::{
    decode, CommandFrame, Frame, ObstacleFrame, StateFrame, WireError, TARGET_JOINT_ANGLES,
};
use hexmesh_stats::HistogramSummary;
use ipc_types::{
    reject, robot_flags, Header, Imu, IoStats, LegCommand, LegState, ObstacleReport, Obstacles,
    RobotState, LEGS,
};
use std::net::SocketAddr;

/// The session rule's parameters (`[sensor_io] session_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionRules {
    /// A frame continues the session when `seq` is ahead of the last by at most this...
    pub max_gap_frames: u64,
    /// ... and `robot_time_ns` ahead by more than 0 and at most this.
    pub max_gap_ns: u64,
    /// Consecutive frames of a new sequence that start a new session.
    pub confirm_frames: u32,
    /// After a link gap: walk on when the new state is the old one's (`None`: hold).
    pub resume: Option<ResumeRule>,
}

impl Default for SessionRules {
    fn default() -> Self {
        SessionRules {
            max_gap_frames: 50,
            max_gap_ns: 100_000_000,
            confirm_frames: 8,
            resume: None,
        }
    }
}

/// When a new session may walk on (`[sensor_io] after_link_gap = "resume"`): the robot kept
/// running (its `seq` and time went on), for at most `max_gap_ns`, and stands as it stood.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumeRule {
    pub max_joint_rad: f32,
    pub max_tilt_rad: f32,
    pub max_gap_ns: u64,
}

/// Why a new session holds every leg instead of walking on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// `after_link_gap = "hold"`.
    Rule,
    /// `seq` or robot time went back: the robot controller restarted.
    Restarted,
    /// The gap was longer than `resume_max_gap_ms`.
    LongGap,
    /// A joint moved more than `resume_max_joint_deg`.
    Moved,
    /// The torso tilted more than `resume_max_tilt_deg`.
    Tilted,
    /// Every leg was held already, or the robot reports a stop.
    Standing,
}

impl ResumeRule {
    /// Whether the session of `new` may walk on from the last accepted frame `last`.
    pub fn check(&self, last: &StateFrame, new: &StateFrame) -> Result<(), Hold> {
        if new.seq <= last.seq || new.robot_time_ns <= last.robot_time_ns {
            return Err(Hold::Restarted);
        }
        if new.robot_time_ns - last.robot_time_ns > self.max_gap_ns {
            return Err(Hold::LongGap);
        }
        let moved = last
            .legs
            .iter()
            .zip(&new.legs)
            .any(|(a, b)| (0..3).any(|i| (a.q[i] - b.q[i]).abs() > self.max_joint_rad));
        if moved {
            return Err(Hold::Moved);
        }
        // imu[0..2]: roll, pitch (docs/protocol.md)
        if (0..2).any(|i| (last.imu[i] - new.imu[i]).abs() > self.max_tilt_rad) {
            return Err(Hold::Tilted);
        }
        Ok(())
    }
}

impl SessionRules {
    /// The rules of `[sensor_io]`.
    pub fn of(cfg: &hexmesh_config::SensorIoConfig) -> Self {
        let resume = cfg.after_link_gap == hexmesh_config::AfterLinkGap::Resume;
        SessionRules {
            max_gap_frames: cfg.session_max_gap_frames,
            max_gap_ns: cfg.session_max_gap_ms * 1_000_000,
            confirm_frames: cfg.session_confirm_frames,
            resume: resume.then(|| ResumeRule {
                max_joint_rad: cfg.resume_max_joint_deg.to_radians() as f32,
                max_tilt_rad: cfg.resume_max_tilt_deg.to_radians() as f32,
                max_gap_ns: cfg.resume_max_gap_ms * 1_000_000,
            }),
        }
    }

    /// `(seq, t)` continues a sequence whose last frame was `(last_seq, last_t)`.
    fn continues(&self, last_seq: u64, last_t: u64, seq: u64, t: u64) -> bool {
        seq > last_seq
            && seq - last_seq <= self.max_gap_frames
            && t > last_t
            && t - last_t <= self.max_gap_ns
    }
}

/// A cycle's frame as the mesh sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The robot's frame (its own `seq` and `robot_time_ns`).
    pub frame: StateFrame,
    /// The mesh's cycle number: 0 at the first accepted frame, +robot gap within a session,
    /// +1 across a restart (never backwards).
    pub cycle: u64,
    /// Session number, 1 for the first.
    pub session: u32,
    /// The first frame of a session after the first (a restart taken).
    pub new_session: bool,
    /// A new session's rule: `None` when it walks on (`after_link_gap = "resume"` and the
    /// robot stands as before the gap), else why every leg is held.
    pub hold: Option<Hold>,
}

/// One run of cycles in which a leg that had been commanded was held.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Outage {
    pub leg: u32,
    /// Mesh cycle of its first held cycle.
    pub first_cycle: u64,
    pub cycles: u64,
    /// Wall time from its first held cycle's end to the end of the first cycle the leg was
    /// controlled again (or the run's end), ns.
    pub wall_ns: u64,
}

/// Most outages kept for the statistics (the rest are counted).
pub const MAX_OUTAGES: usize = 64;

pub struct SensorIo {
    robot: SocketAddr,
    rules: SessionRules,
    stats: IoStats,
    /// The last accepted frame's robot seq and time, and its mesh cycle.
    last: Option<(u64, u64, u64)>,
    /// The last accepted frame itself (what a resumed session is compared with).
    last_frame: StateFrame,
    session: u32,
    /// A possible new sequence: its last frame's seq and time, and how many in a row.
    candidate: Option<(u64, u64, u32)>,
    /// Every leg held where it stands (after a restart or a robot stop).
    standing: bool,
    stopped: bool,
    cycle: Option<Cycle>,
    /// Legs that were controlled (not held) at least once, and open outages.
    commanded: u32,
    open: [Option<Outage>; LEGS],
    outages: [Outage; MAX_OUTAGES],
    n_outages: usize,
    outages_dropped: u64,
    missed: u32,
    /// Robot time of the session's first frame, and the spans of the sessions before, ns.
    session_t0: u64,
    span_ns: u64,
    received: [bool; LEGS],
    targets: [[f32; 3]; LEGS],
    safe: [[f32; 3]; LEGS],
    /// Legs whose safe command is known (their sensors were seen once).
    known: u32,
    /// Legs whose sensors come over CAN, and those without good values this cycle.
    can_legs: u32,
    faults: u32,
    obstacles: Option<ObstacleFrame>,
}

fn reason(e: WireError) -> usize {
    match e {
        WireError::Short(_) => reject::SHORT,
        WireError::Long(_) => reject::LONG,
        WireError::Magic => reject::MAGIC,
        WireError::Version(_) => reject::VERSION,
        WireError::Kind(_) => reject::KIND,
        WireError::Length => reject::LENGTH,
        WireError::Crc => reject::CRC,
        WireError::NonFinite => reject::NON_FINITE,
        WireError::Count(_) => reject::LENGTH,
    }
}

/// The robot state sample of cycle `c` (robot time as the robot sent it).
pub fn to_robot_state(c: &Cycle, session_hold: bool, publish_time_ns: u64) -> RobotState {
    let f = &c.frame;
    let i = |k: usize| f.imu[k] as f64;
    RobotState {
        header: Header {
            seq: c.cycle,
            robot_time_ns: f.robot_time_ns,
            publish_time_ns,
        },
        imu: Imu {
            rpy: [i(0), i(1), i(2)],
            gyro: [i(3), i(4), i(5)],
            accel: [i(6), i(7), i(8)],
        },
        legs: core::array::from_fn(|l| {
            let g = &f.legs[l];
            LegState {
                q: g.q.map(f64::from),
                foot_force: g.force[2] as f64,
                foot_force_xyz: g.force.map(f64::from),
                cylinder: g.cylinder.map(f64::from),
            }
        }),
        robot_flags: f.robot_flags,
        robot_missed_commands: f.missed_commands,
        can_faults: 0,
        can_errors: 0,
        supply_pressure: f.supply_pressure as f64,
        pump_flow: f.pump_flow as f64,
        robot_seq: f.seq,
        session: c.session,
        session_hold: session_hold as u32,
    }
}

/// The obstacle sample of frame `f`, stamped with the mesh cycle `cycle` its `seq` maps to.
pub fn to_obstacles(f: &ObstacleFrame, cycle: u64, publish_time_ns: u64) -> Obstacles {
    Obstacles {
        header: Header {
            seq: cycle,
            robot_time_ns: f.robot_time_ns,
            publish_time_ns,
        },
        count: f.count,
        reserved: 0,
        obstacles: f.obstacles.map(|o| ObstacleReport {
            class: o.class as u32,
            reserved: 0,
            position: o.position.map(f64::from),
            size: o.size.map(f64::from),
        }),
    }
}

impl SensorIo {
    pub fn new(robot: SocketAddr) -> Self {
        Self::with_rules(robot, SessionRules::default())
    }

    pub fn with_rules(robot: SocketAddr, rules: SessionRules) -> Self {
        SensorIo {
            robot,
            rules,
            stats: IoStats::default(),
            last: None,
            last_frame: StateFrame::default(),
            session: 0,
            candidate: None,
            standing: false,
            stopped: false,
            cycle: None,
            commanded: 0,
            open: [None; LEGS],
            outages: [Outage::default(); MAX_OUTAGES],
            n_outages: 0,
            outages_dropped: 0,
            missed: 0,
            session_t0: 0,
            span_ns: 0,
            received: [false; LEGS],
            targets: [[0.0; 3]; LEGS],
            safe: [[0.0; 3]; LEGS],
            known: 0,
            can_legs: 0,
            faults: 0,
            obstacles: None,
        }
    }

    /// A datagram from the network: the state frame that starts a cycle, or a counted rejection.
    /// Malformed datagrams count by what is wrong with them; a valid frame from a stranger as `peer`.
    pub fn on_datagram(&mut self, bytes: &[u8], peer: SocketAddr) -> Option<Cycle> {
        let f = match decode(bytes) {
            Ok(Frame::State(_)) if peer != self.robot => {
                self.stats.rejected[reject::PEER] += 1;
                return None;
            }
            Ok(Frame::State(f)) => f,
            Ok(Frame::Obstacles(_)) if peer != self.robot => {
                self.stats.rejected[reject::PEER] += 1;
                return None;
            }
            Ok(Frame::Obstacles(o)) => {
                self.on_obstacles(o);
                return None;
            }
            Ok(Frame::Command(_)) => {
                self.stats.rejected[reject::KIND] += 1;
                return None;
            }
            Err(e) => {
                self.stats.rejected[reason(e)] += 1;
                return None;
            }
        };
        let (t, seq) = (f.robot_time_ns, f.seq);
        let (cycle, new_session) = match self.last {
            None => (0, false),
            Some((ls, lt, lc)) if self.rules.continues(ls, lt, seq, t) => {
                self.stats.seq_gaps += seq - ls - 1;
                (lc + (seq - ls), false)
            }
            Some((ls, _, lc)) => {
                self.stats.rejected[if seq <= ls {
                    reject::STALE
                } else {
                    reject::JUMP
                }] += 1;
                let run = match self.candidate {
                    Some((cs, ct, n)) if self.rules.continues(cs, ct, seq, t) => n + 1,
                    _ => 1,
                };
                if run < self.rules.confirm_frames {
                    self.candidate = Some((seq, t, run));
                    return None;
                }
                // the new sequence held for `confirm_frames` frames: a restart
                self.stats.rejected[if seq <= ls {
                    reject::STALE
                } else {
                    reject::JUMP
                }] -= 1;
                (lc + 1, true)
            }
        };
        self.candidate = None;
        if self.last.is_none() || new_session {
            self.span_ns = self.robot_time_span_ns();
            self.session_t0 = t;
            self.session += 1;
            self.stats.sessions += 1;
        }
        let mut hold = None;
        if new_session {
            // hold every leg where it stands (the plan was made for the old session), unless
            // the rule lets a robot that stands as it stood walk on
            let stop = f.robot_flags & robot_flags::STOP != 0;
            hold = match self.rules.resume {
                None => Some(Hold::Rule),
                Some(_) if self.standing || stop => Some(Hold::Standing),
                Some(r) => r.check(&self.last_frame, &f).err(),
            };
            if hold.is_some() {
                self.standing = true;
                self.known = 0;
            }
        }
        self.last = Some((seq, t, cycle));
        self.last_frame = f;
        let stop = f.robot_flags & robot_flags::STOP != 0;
        if self.stopped && !stop {
            // a robot stop cleared: stand where it is, do not walk on
            self.standing = true;
            self.known = 0;
        }
        self.stopped = stop;
        self.missed = f.missed_commands;
        self.stats.frames += 1;
        let c = Cycle {
            frame: f,
            cycle,
            session: self.session,
            new_session,
            hold,
        };
        self.cycle = Some(c);
        self.received = [false; LEGS];
        self.faults = 0;
        self.learn_safe(&f, self.can_legs);
        Some(c)
    }

    /// An obstacle frame: refused when older than the last accepted state (or before any),
    /// far ahead of it, or with a class outside 1..=6.
    fn on_obstacles(&mut self, o: ObstacleFrame) {
        let Some((ls, _, _)) = self.last else {
            self.stats.rejected[reject::OBSTACLE_STALE] += 1;
            return;
        };
        if o.seq < ls {
            self.stats.rejected[reject::OBSTACLE_STALE] += 1;
        } else if o.seq - ls > self.rules.max_gap_frames {
            self.stats.rejected[reject::JUMP] += 1;
        } else if o.obstacles[..(o.count as usize).min(o.obstacles.len())]
            .iter()
            .any(|b| !(1..=6).contains(&b.class))
        {
            self.stats.rejected[reject::CLASS] += 1;
        } else {
            self.stats.obstacle_frames += 1;
            self.obstacles = Some(o);
        }
    }

    /// The mesh cycle an obstacle frame's robot `seq` maps to (it is never older than the
    /// last accepted state).
    pub fn obstacle_cycle(&self, o: &ObstacleFrame) -> u64 {
        self.last
            .map_or(0, |(ls, _, lc)| lc + o.seq.saturating_sub(ls))
    }

    /// The robot's `seq` of the last accepted frame.
    pub fn last_robot_seq(&self) -> u64 {
        self.last.map_or(0, |l| l.0)
    }

    /// Robot time the accepted frames spanned, summed over the sessions, ns.
    pub fn robot_time_span_ns(&self) -> u64 {
        self.span_ns + self.last.map_or(0, |l| l.1.saturating_sub(self.session_t0))
    }

    /// The robot's own count of missed commands, from the last accepted frame.
    pub fn robot_missed_commands(&self) -> u32 {
        self.missed
    }

    /// True while every leg is held where it stands (after a restart or a robot stop).
    pub fn standing(&self) -> bool {
        self.standing
    }

    /// True while the robot reports an emergency stop or a fault.
    pub fn robot_stopped(&self) -> bool {
        self.stopped
    }

    /// The current cycle's robot state, if a cycle is open.
    pub fn state(&self, publish_time_ns: u64) -> Option<RobotState> {
        self.cycle
            .map(|c| to_robot_state(&c, self.standing, publish_time_ns))
    }

    /// The longest outages so far (at most [`MAX_OUTAGES`]; the others are counted by
    /// [`Self::outages_dropped`]).
    pub fn outages(&self) -> &[Outage] {
        &self.outages[..self.n_outages]
    }

    pub fn outages_dropped(&self) -> u64 {
        self.outages_dropped
    }

    /// Keeps the longest [`MAX_OUTAGES`] outages; the shorter rest are counted.
    fn push_outage(&mut self, o: Outage) {
        if self.n_outages < MAX_OUTAGES {
            self.outages[self.n_outages] = o;
            self.n_outages += 1;
            return;
        }
        self.outages_dropped += 1;
        let (i, shortest) = self
            .outages
            .iter()
            .enumerate()
            .min_by_key(|(_, x)| x.cycles)
            .map(|(i, x)| (i, x.cycles))
            .unwrap_or((0, 0));
        if o.cycles > shortest {
            self.outages[i] = o;
        }
    }

    /// Closes the outages still open at the end of a run (`now_ns`: its wall time).
    pub fn close_outages(&mut self, now_ns: u64) {
        for l in 0..LEGS {
            if let Some(mut o) = self.open[l].take() {
                o.wall_ns = now_ns.saturating_sub(o.wall_ns);
                self.push_outage(o);
            }
        }
    }

    /// The legs whose sensors come over CAN (bit l: leg l).
    pub fn set_can_legs(&mut self, mask: u32) {
        self.can_legs = mask;
    }

    /// The cycle's state with the CAN legs' values filled in, and the legs without good values.
    pub fn set_can_sensors(&mut self, f: &StateFrame, faults: u32) {
        if let Some(c) = &mut self.cycle {
            c.frame.legs = f.legs;
        }
        self.faults = faults;
        self.learn_safe(f, self.can_legs & !faults);
    }

    /// Until a worker commands a leg, it holds where it stands: its first good joint angles.
    fn learn_safe(&mut self, f: &StateFrame, legs: u32) {
        for l in 0..LEGS {
            let bit = 1 << l;
            if self.known & bit == 0 && (self.can_legs & bit == 0 || legs & bit != 0) {
                self.safe[l] = f.legs[l].q;
                self.known |= bit;
            }
        }
    }

    /// Legs whose safe command is known.
    pub fn known(&self) -> u32 {
        self.known
    }

    /// A leg worker's command; only the current cycle's counts, others are late.
    pub fn on_command(&mut self, c: &LegCommand) {
        let leg = c.leg as usize;
        if leg >= LEGS {
            return;
        }
        match self.cycle {
            Some(f) if c.header.seq == f.cycle && !self.received[leg] => {
                if c.q_target.iter().all(|v| v.is_finite()) {
                    self.targets[leg] = [
                        c.q_target[0] as f32,
                        c.q_target[1] as f32,
                        c.q_target[2] as f32,
                    ];
                    self.received[leg] = true;
                } else {
                    self.stats.bad_commands[leg] += 1;
                }
            }
            Some(f) if c.header.seq == f.cycle => {}
            _ => self.stats.late[leg] += 1,
        }
    }

    /// The obstacle frame received since the last call, if any.
    pub fn take_obstacles(&mut self) -> Option<ObstacleFrame> {
        self.obstacles.take()
    }

    /// The obstacle report received since the last call, as the sample to publish (stamped
    /// with the mesh cycle its frame maps to).
    pub fn take_obstacle_report(&mut self, publish_time_ns: u64) -> Option<Obstacles> {
        let o = self.obstacles.take()?;
        Some(to_obstacles(&o, self.obstacle_cycle(&o), publish_time_ns))
    }

    pub fn complete(&self) -> bool {
        self.received.iter().all(|&r| r)
    }

    /// Ends the cycle: the command frame to send, with missing legs held at their safe command
    /// (every leg, while the robot reports a stop or after a restart). `collect_ns`: the
    /// cycle's wait; `now_ns`: host wall time, for the outages.
    pub fn finish_cycle(&mut self, collect_ns: u64, now_ns: u64) -> Option<CommandFrame> {
        let cy = self.cycle.take()?;
        let f = cy.frame;
        let mut c = CommandFrame {
            seq: f.seq,
            robot_time_ns: f.robot_time_ns,
            target_kind: TARGET_JOINT_ANGLES,
            ..Default::default()
        };
        let hold_all = self.standing || self.stopped;
        if self.stopped {
            self.stats.robot_stop_cycles += 1;
        } else if self.standing {
            self.stats.session_hold_cycles += 1;
        }
        for l in 0..LEGS {
            let bit = 1 << l;
            if !hold_all && self.received[l] && self.faults & bit == 0 {
                self.safe[l] = self.targets[l];
                self.commanded |= bit;
                if let Some(mut o) = self.open[l].take() {
                    o.wall_ns = now_ns.saturating_sub(o.wall_ns);
                    self.push_outage(o);
                }
            } else {
                self.stats.held[l] += 1;
                c.held_mask |= bit;
                if self.commanded & bit != 0 {
                    let o = self.open[l].get_or_insert(Outage {
                        leg: l as u32,
                        first_cycle: cy.cycle,
                        cycles: 0,
                        wall_ns: now_ns,
                    });
                    o.cycles += 1;
                }
            }
            c.legs[l] = self.safe[l];
        }
        self.stats.commands_sent += 1;
        self.stats.collect_ns = collect_ns;
        self.stats.header = Header {
            seq: cy.cycle,
            robot_time_ns: f.robot_time_ns,
            publish_time_ns: 0,
        };
        Some(c)
    }

    /// Counts a cycle whose command frame left after its deadline.
    pub fn count_overrun(&mut self) {
        self.stats.deadline_overruns += 1;
    }

    pub fn stats(&self) -> &IoStats {
        &self.stats
    }
}

/// One leg outage in the statistics file.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct OutageStats {
    pub leg: u32,
    pub first_cycle: u64,
    pub cycles: u64,
    pub wall_ms: f64,
}

/// sensor-io's statistics file (`sensor-io.json`): the last [`IoStats`] and what only the
/// shell measures.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    pub frames: u64,
    pub commands_sent: u64,
    pub rejected: std::collections::BTreeMap<String, u64>,
    pub held: [u64; LEGS],
    pub late: [u64; LEGS],
    pub bad_commands: [u64; LEGS],
    pub seq_gaps: u64,
    pub obstacle_frames: u64,
    pub can_frames: u64,
    pub can_rejected: std::collections::BTreeMap<String, u64>,
    /// Robot sessions taken (docs/protocol.md), cycles the robot reported a stop, cycles
    /// every leg was held where it stands, cycles whose command left after the deadline.
    pub sessions: u64,
    pub robot_stop_cycles: u64,
    pub session_hold_cycles: u64,
    pub deadline_overruns: u64,
    /// The robot's last `seq` and its own count of missed commands.
    pub last_robot_seq: u64,
    pub robot_missed_commands: u32,
    /// How late the gather wait ended past its deadline, us (cycles that ran into it).
    pub gather_late: HistogramSummary,
    /// State frame in to command frame out, us.
    pub answer: HistogramSummary,
    /// Runs of held cycles of a leg that had been controlled.
    pub outages: Vec<OutageStats>,
    pub outages_dropped: u64,
    /// Times a CAN adapter was opened again after it refused (docs/can.md).
    pub can_reopens: u64,
    /// Robot time from the first to the last accepted frame, summed over sessions, s.
    pub robot_time_s: f64,
    #[serde(flatten)]
    pub steady: SteadyStats,
}

impl SensorIo {
    /// The statistics file of the run so far, from its last counts `s` (with the CAN link's).
    pub fn run_stats(&self, s: &IoStats) -> RunStats {
        RunStats {
            outages: self
                .outages()
                .iter()
                .map(|o| OutageStats {
                    leg: o.leg,
                    first_cycle: o.first_cycle,
                    cycles: o.cycles,
                    wall_ms: o.wall_ns as f64 / 1e6,
                })
                .collect(),
            outages_dropped: self.outages_dropped(),
            robot_time_s: self.robot_time_span_ns() as f64 * 1e-9,
            last_robot_seq: self.last_robot_seq(),
            robot_missed_commands: self.robot_missed_commands(),
            ..RunStats::from(s)
        }
    }

    /// Logs what the frame of `cycle` changed in the link: a new session (held or resumed),
    /// a robot stop reported or cleared. `sessions` and `stopped` are from before the frame.
    pub fn log_link_changes(&self, cycle: &Cycle, sessions: u64, stopped: bool) {
        if self.stats().sessions != sessions && cycle.new_session {
            match cycle.hold {
                Some(why) => tracing::warn!(
                    session = cycle.session,
                    robot_seq = cycle.frame.seq,
                    cycle = cycle.cycle,
                    ?why,
                    "a new session: every leg held where it stands"
                ),
                None => tracing::warn!(
                    session = cycle.session,
                    robot_seq = cycle.frame.seq,
                    cycle = cycle.cycle,
                    "a new session after a link gap, the robot as it stood: the walk resumes"
                ),
            }
        }
        if self.robot_stopped() != stopped {
            if self.robot_stopped() {
                tracing::warn!(
                    flags = cycle.frame.robot_flags,
                    "robot reports a stop: every leg held"
                );
            } else {
                tracing::warn!("robot stop cleared: every leg held where it stands");
            }
        }
    }
}

impl From<&IoStats> for RunStats {
    fn from(s: &IoStats) -> Self {
        RunStats {
            frames: s.frames,
            commands_sent: s.commands_sent,
            rejected: ipc_types::reject::NAMES
                .iter()
                .map(|n| n.to_string())
                .zip(s.rejected)
                .collect(),
            held: s.held,
            late: s.late,
            bad_commands: s.bad_commands,
            seq_gaps: s.seq_gaps,
            obstacle_frames: s.obstacle_frames,
            can_frames: s.can_frames,
            can_rejected: hexmesh_can::reject::NAMES
                .iter()
                .map(|n| n.to_string())
                .zip(s.can_rejected)
                .collect(),
            sessions: s.sessions,
            robot_stop_cycles: s.robot_stop_cycles,
            session_hold_cycles: s.session_hold_cycles,
            deadline_overruns: s.deadline_overruns,
            last_robot_seq: 0,
            robot_missed_commands: 0,
            gather_late: HistogramSummary::default(),
            answer: HistogramSummary::default(),
            outages: Vec::new(),
            outages_dropped: 0,
            can_reopens: 0,
            robot_time_s: 0.0,
            steady: SteadyStats::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_protocol::{encode_state, STATE_FRAME_LEN};
    #[global_allocator]
    static A: alloc_count::Counting = alloc_count::Counting;

    fn robot() -> SocketAddr {
        "127.0.0.1:47100".parse().unwrap()
    }

    fn frame(seq: u64) -> [u8; STATE_FRAME_LEN] {
        let mut f = StateFrame {
            seq,
            robot_time_ns: seq * 1_000_000,
            ..Default::default()
        };
        for l in 0..LEGS {
            f.legs[l].q = [0.1 * l as f32, -0.9, 2.3];
            f.legs[l].force[2] = 5000.0;
        }
        let mut b = [0u8; STATE_FRAME_LEN];
        encode_state(&f, &mut b);
        b
    }

    fn cmd(seq: u64, leg: usize, v: f64) -> LegCommand {
        LegCommand {
            header: Header {
                seq,
                ..Default::default()
            },
            leg: leg as u32,
            q_target: [v; 3],
            ..Default::default()
        }
    }

    #[test]
    fn collects_six_commands_and_holds_a_missing_leg() {
        let mut io = SensorIo::new(robot());
        // robot seq 1 is the mesh's cycle 0: commands carry the mesh's cycle
        assert_eq!(io.on_datagram(&frame(1), robot()).unwrap().cycle, 0);
        for l in 0..LEGS {
            io.on_command(&cmd(0, l, 0.5));
        }
        assert!(io.complete());
        let c = io.finish_cycle(0, 0).unwrap();
        assert_eq!(c.held_mask, 0);
        assert_eq!(c.legs[3], [0.5; 3]);
        // cycle 2: leg 3 silent, leg 4 sends NaN -> both held at their last safe command
        io.on_datagram(&frame(2), robot()).unwrap();
        for l in [0, 1, 2, 5] {
            io.on_command(&cmd(1, l, 0.7));
        }
        io.on_command(&cmd(1, 4, f64::NAN));
        io.on_command(&cmd(0, 3, 0.9)); // late
        let c = io.finish_cycle(0, 0).unwrap();
        assert_eq!(c.held_mask, 0b11000);
        assert_eq!(c.legs[3], [0.5; 3]);
        assert_eq!(c.legs[4], [0.5; 3]);
        assert_eq!(c.legs[0], [0.7; 3]);
        let s = io.stats();
        assert_eq!(
            (s.held[3], s.held[4], s.late[3], s.bad_commands[4]),
            (1, 1, 1, 1)
        );
    }

    fn frame_at(seq: u64, t_ns: u64, flags: u32) -> [u8; STATE_FRAME_LEN] {
        let mut f = StateFrame {
            seq,
            robot_time_ns: t_ns,
            robot_flags: flags,
            ..Default::default()
        };
        for l in 0..LEGS {
            f.legs[l].q = [0.1 * l as f32, -0.9, 2.3 + (seq % 1000) as f32 * 1e-3];
        }
        let mut b = [0u8; STATE_FRAME_LEN];
        encode_state(&f, &mut b);
        b
    }

    /// One full cycle at robot `seq`, every leg commanded 0.5.
    fn cycle(io: &mut SensorIo, seq: u64) -> Option<CommandFrame> {
        let c = io.on_datagram(&frame(seq), robot())?;
        for l in 0..LEGS {
            io.on_command(&cmd(c.cycle, l, 0.5));
        }
        io.finish_cycle(0, 0)
    }

    #[test]
    fn the_mesh_counts_its_cycles_from_the_first_accepted_frame() {
        // a robot controller up for an hour
        let mut io = SensorIo::new(robot());
        let c = io.on_datagram(&frame(3_600_000), robot()).unwrap();
        assert_eq!((c.cycle, c.session, c.new_session), (0, 1, false));
        io.finish_cycle(0, 0);
        let c = io.on_datagram(&frame(3_600_003), robot()).unwrap();
        assert_eq!(c.cycle, 3, "a gap advances the mesh's cycle too");
        let st = io.state(7).unwrap();
        assert_eq!((st.header.seq, st.robot_seq, st.session), (3, 3_600_003, 1));
        assert_eq!(
            io.finish_cycle(0, 0).unwrap().seq,
            3_600_003,
            "commands echo the robot's seq"
        );
        assert_eq!(io.stats().seq_gaps, 2);
    }

    #[test]
    fn a_robot_restart_is_taken_after_confirm_frames_and_every_leg_stands() {
        let mut io = SensorIo::new(robot());
        for seq in 500..1000 {
            cycle(&mut io, seq).unwrap();
        }
        // the robot controller restarts: seq and robot time from 0 again
        let confirm = SessionRules::default().confirm_frames as u64;
        for seq in 0..confirm - 1 {
            assert!(io.on_datagram(&frame(seq), robot()).is_none());
        }
        let c = io.on_datagram(&frame(confirm - 1), robot()).unwrap();
        assert_eq!((c.cycle, c.session, c.new_session), (500, 2, true));
        assert_eq!(io.stats().rejected[reject::STALE], confirm - 1);
        assert_eq!(io.stats().sessions, 2);
        assert!(io.standing() && io.state(0).unwrap().session_hold == 1);
        // the workers' commands are not taken: every leg holds its measured joints
        for l in 0..LEGS {
            io.on_command(&cmd(c.cycle, l, 0.9));
        }
        let out = io.finish_cycle(0, 0).unwrap();
        assert_eq!(out.held_mask, 0b111111);
        assert_eq!(out.legs[1], c.frame.legs[1].q);
        // and keep holding them on the next cycles
        let out = cycle(&mut io, confirm).unwrap();
        assert_eq!((out.held_mask, out.legs[1]), (0b111111, c.frame.legs[1].q));
        assert_eq!(io.stats().session_hold_cycles, 2);
    }

    #[test]
    fn an_isolated_forged_or_replayed_frame_is_dropped_without_a_lockout() {
        let mut io = SensorIo::new(robot());
        for seq in 100..200 {
            cycle(&mut io, seq).unwrap();
        }
        // far future with a valid CRC, then an old replay, then a robot time jump
        assert!(io.on_datagram(&frame(u64::MAX), robot()).is_none());
        assert!(
            cycle(&mut io, 200).is_some(),
            "the genuine sequence goes on"
        );
        assert!(io.on_datagram(&frame(150), robot()).is_none());
        assert!(io
            .on_datagram(&frame_at(201, 9_000_000_000_000, 0), robot())
            .is_none());
        let out = cycle(&mut io, 201).unwrap();
        assert_eq!(out.held_mask, 0, "still walking: no new session");
        let s = io.stats();
        assert_eq!(
            (s.rejected[reject::JUMP], s.rejected[reject::STALE]),
            (2, 1)
        );
        assert_eq!((s.sessions, s.frames), (1, 102));
    }

    #[test]
    fn a_forward_jump_of_1000_frames_is_a_new_session() {
        let mut io = SensorIo::new(robot());
        for seq in 0..100 {
            cycle(&mut io, seq).unwrap();
        }
        let confirm = SessionRules::default().confirm_frames as u64;
        let taken = (1099..1200)
            .find(|&seq| io.on_datagram(&frame(seq), robot()).is_some())
            .unwrap();
        assert_eq!(taken, 1099 + confirm - 1);
        assert_eq!(io.stats().rejected[reject::JUMP], confirm - 1);
        assert_eq!(
            io.stats().seq_gaps,
            0,
            "the jump is a session, not lost frames"
        );
        let out = io.finish_cycle(0, 0).unwrap();
        assert_eq!(out.held_mask, 0b111111);
    }

    /// A state frame of `seq` whose joints are `frame`'s plus `dq` and whose pitch is `pitch`.
    fn moved(seq: u64, dq: f32, pitch: f32) -> [u8; STATE_FRAME_LEN] {
        let mut f = match decode(&frame(seq)).unwrap() {
            Frame::State(f) => f,
            _ => unreachable!(),
        };
        f.legs[4].q[1] += dq;
        f.imu[1] = pitch;
        let mut b = [0u8; STATE_FRAME_LEN];
        encode_state(&f, &mut b);
        b
    }

    /// After a 1000-frame gap of a robot that kept running: with `resume`, the walk goes on
    /// when feet and torso are as they were; a moved joint, a tilted torso, a gap over the
    /// limit and a controller restart hold every leg; without `resume` the gap holds.
    #[test]
    fn after_a_link_gap_the_walk_resumes_only_for_a_robot_as_it_stood() {
        let rule = ResumeRule {
            max_joint_rad: 0.5f32.to_radians(),
            max_tilt_rad: 1f32.to_radians(),
            max_gap_ns: 5_000_000_000,
        };
        let resume = SessionRules {
            resume: Some(rule),
            ..SessionRules::default()
        };
        let cases: [(SessionRules, u64, f32, f32, Option<Hold>); 6] = [
            (resume, 1099, 0.0, 0.0, None),
            (resume, 1099, 0.02, 0.0, Some(Hold::Moved)),
            (resume, 1099, 0.0, 0.03, Some(Hold::Tilted)),
            (resume, 10_099, 0.0, 0.0, Some(Hold::LongGap)),
            (resume, 0, 0.0, 0.0, Some(Hold::Restarted)),
            (SessionRules::default(), 1099, 0.0, 0.0, Some(Hold::Rule)),
        ];
        for (rules, from, dq, pitch, want) in cases {
            let mut io = SensorIo::with_rules(robot(), rules);
            for seq in 100..200 {
                cycle(&mut io, seq).unwrap();
            }
            let c = (from..from + 20)
                .find_map(|seq| io.on_datagram(&moved(seq, dq, pitch), robot()))
                .unwrap();
            assert!(c.new_session && c.session == 2);
            assert_eq!(c.hold, want, "from {from}, dq {dq}, pitch {pitch}");
            for l in 0..LEGS {
                io.on_command(&cmd(c.cycle, l, 0.7));
            }
            let out = io.finish_cycle(0, 0).unwrap();
            let held = if want.is_none() { 0 } else { 0b111111 };
            assert_eq!(out.held_mask, held, "{want:?}");
            assert_eq!(io.standing(), want.is_some());
        }
    }

    #[test]
    fn a_robot_stop_holds_every_leg_and_after_it_the_robot_stands() {
        let mut io = SensorIo::new(robot());
        for seq in 0..10 {
            cycle(&mut io, seq).unwrap();
        }
        let c = io
            .on_datagram(&frame_at(10, 10_000_000, robot_flags::ESTOP), robot())
            .unwrap();
        for l in 0..LEGS {
            io.on_command(&cmd(c.cycle, l, 0.9));
        }
        let out = io.finish_cycle(0, 0).unwrap();
        assert_eq!(
            (out.held_mask, out.legs[0]),
            (0b111111, [0.5; 3]),
            "last safe command"
        );
        // cleared: hold where it stands (its measured joints), not the old plan
        let c = io
            .on_datagram(&frame_at(11, 11_000_000, 0), robot())
            .unwrap();
        for l in 0..LEGS {
            io.on_command(&cmd(c.cycle, l, 0.9));
        }
        let out = io.finish_cycle(0, 0).unwrap();
        assert_eq!((out.held_mask, out.legs[2]), (0b111111, c.frame.legs[2].q));
        assert_eq!(io.stats().robot_stop_cycles, 1);
        assert_eq!(io.stats().sessions, 1);
    }

    #[test]
    fn obstacle_frames_older_than_the_state_or_of_unknown_class_are_refused() {
        use hexmesh_protocol::{encode_obstacles, ObstacleFrame, OBSTACLES_FRAME_LEN};
        let obstacles = |seq: u64, class: u8| {
            let mut o = ObstacleFrame {
                seq,
                robot_time_ns: seq * 1_000_000,
                count: 1,
                ..Default::default()
            };
            o.obstacles[0].class = class;
            let mut b = [0u8; OBSTACLES_FRAME_LEN];
            encode_obstacles(&o, &mut b);
            b
        };
        let mut io = SensorIo::new(robot());
        io.on_datagram(&obstacles(5, 1), robot());
        for seq in 1000..1010 {
            cycle(&mut io, seq).unwrap();
        }
        io.on_datagram(&obstacles(1005, 1), robot()); // older than the state
        io.on_datagram(&obstacles(1010, 7), robot()); // no such class
        io.on_datagram(&obstacles(5000, 2), robot()); // far ahead
        io.on_datagram(&obstacles(1010, 2), robot());
        let o = io.take_obstacles().unwrap();
        assert_eq!(io.obstacle_cycle(&o), 10, "stamped with the mesh's cycle");
        let s = io.stats();
        assert_eq!(s.rejected[reject::OBSTACLE_STALE], 2);
        assert_eq!(
            (s.rejected[reject::CLASS], s.rejected[reject::JUMP]),
            (1, 1)
        );
        assert_eq!(s.obstacle_frames, 1);
    }

    #[test]
    fn an_outage_is_told_in_cycles_and_wall_time() {
        let mut io = SensorIo::new(robot());
        // cycle 0 has no command yet: a start-up hold, not an outage
        io.on_datagram(&frame(0), robot()).unwrap();
        io.finish_cycle(0, 0);
        for seq in 1..5 {
            let c = io.on_datagram(&frame(seq), robot()).unwrap();
            for l in 0..LEGS {
                // leg 3 silent in cycles 2 to 4, which stretch to 5 ms each
                if !(l == 3 && seq >= 2) {
                    io.on_command(&cmd(c.cycle, l, 0.5));
                }
            }
            io.finish_cycle(0, seq * 5_000_000);
        }
        io.close_outages(30_000_000);
        assert_eq!(
            io.outages(),
            &[Outage {
                leg: 3,
                first_cycle: 2,
                cycles: 3,
                wall_ns: 20_000_000
            }]
        );
    }

    #[test]
    fn before_any_command_a_leg_holds_its_measured_joints() {
        let mut io = SensorIo::new(robot());
        io.on_datagram(&frame(1), robot()).unwrap();
        let c = io.finish_cycle(0, 0).unwrap();
        assert_eq!(c.held_mask, 0b111111);
        assert_eq!(c.legs[2], [0.2, -0.9, 2.3]);
    }

    #[test]
    fn rejections_are_counted_by_reason() {
        let mut io = SensorIo::new(robot());
        let good = frame(5);
        let stranger: SocketAddr = "127.0.0.1:9".parse().unwrap();
        assert!(io.on_datagram(&good, stranger).is_none());
        assert!(io.on_datagram(&good[..20], robot()).is_none());
        let mut bad = good;
        bad[30] ^= 1;
        assert!(io.on_datagram(&bad, robot()).is_none());
        assert!(io.on_datagram(&good, robot()).is_some());
        assert!(io.on_datagram(&good, robot()).is_none()); // replay
        assert!(io.on_datagram(&frame(9), robot()).is_some());
        let s = io.stats();
        assert_eq!(s.rejected[reject::PEER], 1);
        assert_eq!(s.rejected[reject::SHORT], 1);
        assert_eq!(s.rejected[reject::CRC], 1);
        assert_eq!(s.rejected[reject::STALE], 1);
        assert_eq!(s.seq_gaps, 3);
        assert_eq!(s.frames, 2);
    }

    #[test]
    fn a_cycle_allocates_nothing() {
        let mut io = SensorIo::new(robot());
        let frames: Vec<_> = (1..=1000).map(frame).collect();
        let (allocs, ()) = alloc_count::count(|| {
            for (i, f) in frames.iter().enumerate() {
                let st = io.on_datagram(f, robot()).unwrap();
                let _ = to_robot_state(&st, false, 0);
                for l in 0..LEGS {
                    io.on_command(&cmd(i as u64, l, 0.1));
                }
                io.on_datagram(&f[..7], robot());
                io.finish_cycle(0, 0).unwrap();
            }
        });
        assert_eq!(allocs, 0);
    }
}
