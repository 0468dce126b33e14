//! sensor-io's logic: validate robot datagrams into `RobotState`, gather the six leg commands of
//! a cycle, and hold a leg at its last safe command when its worker is late, missing or sends
//! non-finite targets. Every rejection is counted by reason; nothing here panics or allocates.
//! Legs on CAN ([`can`]) get their sensors from their own frames and are held as well while
//! those are missing or faulty.

pub mod can;

use hexmesh_protocol::{
    decode, CommandFrame, Frame, ObstacleFrame, StateFrame, WireError, TARGET_JOINT_ANGLES,
};
use ipc_types::{
    reject, Header, Imu, IoStats, LegCommand, LegState, ObstacleReport, Obstacles, RobotState, LEGS,
};
use std::net::SocketAddr;

pub struct SensorIo {
    robot: SocketAddr,
    stats: IoStats,
    last_seq: Option<u64>,
    cycle: Option<StateFrame>,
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

pub fn to_robot_state(f: &StateFrame, publish_time_ns: u64) -> RobotState {
    let i = |k: usize| f.imu[k] as f64;
    RobotState {
        header: Header {
            seq: f.seq,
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
    }
}

pub fn to_obstacles(f: &ObstacleFrame, publish_time_ns: u64) -> Obstacles {
    Obstacles {
        header: Header {
            seq: f.seq,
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
        SensorIo {
            robot,
            stats: IoStats::default(),
            last_seq: None,
            cycle: None,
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
    pub fn on_datagram(&mut self, bytes: &[u8], peer: SocketAddr) -> Option<StateFrame> {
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
                self.stats.obstacle_frames += 1;
                self.obstacles = Some(o);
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
        if let Some(last) = self.last_seq {
            if f.seq <= last {
                self.stats.rejected[reject::STALE] += 1;
                return None;
            }
            self.stats.seq_gaps += f.seq - last - 1;
        }
        self.last_seq = Some(f.seq);
        self.stats.frames += 1;
        self.cycle = Some(f);
        self.received = [false; LEGS];
        self.faults = 0;
        self.learn_safe(&f, self.can_legs);
        Some(f)
    }

    /// The legs whose sensors come over CAN (bit l: leg l).
    pub fn set_can_legs(&mut self, mask: u32) {
        self.can_legs = mask;
    }

    /// The cycle's state with the CAN legs' values filled in, and the legs without good values.
    pub fn set_can_sensors(&mut self, f: &StateFrame, faults: u32) {
        if let Some(c) = &mut self.cycle {
            c.legs = f.legs;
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
            Some(f) if c.header.seq == f.seq && !self.received[leg] => {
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
            Some(f) if c.header.seq == f.seq => {}
            _ => self.stats.late[leg] += 1,
        }
    }

    /// The obstacle frame received since the last call, if any.
    pub fn take_obstacles(&mut self) -> Option<ObstacleFrame> {
        self.obstacles.take()
    }

    pub fn complete(&self) -> bool {
        self.received.iter().all(|&r| r)
    }

    /// Ends the cycle: the command frame to send, with missing legs held at their safe command.
    pub fn finish_cycle(&mut self, collect_ns: u64) -> Option<CommandFrame> {
        let f = self.cycle.take()?;
        let mut c = CommandFrame {
            seq: f.seq,
            robot_time_ns: f.robot_time_ns,
            target_kind: TARGET_JOINT_ANGLES,
            ..Default::default()
        };
        for l in 0..LEGS {
            if self.received[l] && self.faults & (1 << l) == 0 {
                self.safe[l] = self.targets[l];
            } else {
                self.stats.held[l] += 1;
                c.held_mask |= 1 << l;
            }
            c.legs[l] = self.safe[l];
        }
        self.stats.commands_sent += 1;
        self.stats.collect_ns = collect_ns;
        self.stats.header = Header {
            seq: f.seq,
            robot_time_ns: f.robot_time_ns,
            publish_time_ns: 0,
        };
        Some(c)
    }

    pub fn stats(&self) -> &IoStats {
        &self.stats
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
        io.on_datagram(&frame(1), robot()).unwrap();
        for l in 0..LEGS {
            io.on_command(&cmd(1, l, 0.5));
        }
        assert!(io.complete());
        let c = io.finish_cycle(0).unwrap();
        assert_eq!(c.held_mask, 0);
        assert_eq!(c.legs[3], [0.5; 3]);
        // cycle 2: leg 3 silent, leg 4 sends NaN -> both held at their last safe command
        io.on_datagram(&frame(2), robot()).unwrap();
        for l in [0, 1, 2, 5] {
            io.on_command(&cmd(2, l, 0.7));
        }
        io.on_command(&cmd(2, 4, f64::NAN));
        io.on_command(&cmd(1, 3, 0.9)); // late
        let c = io.finish_cycle(0).unwrap();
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

    #[test]
    fn before_any_command_a_leg_holds_its_measured_joints() {
        let mut io = SensorIo::new(robot());
        io.on_datagram(&frame(1), robot()).unwrap();
        let c = io.finish_cycle(0).unwrap();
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
                let _ = to_robot_state(&st, 0);
                for l in 0..LEGS {
                    io.on_command(&cmd(i as u64 + 1, l, 0.1));
                }
                io.on_datagram(&f[..7], robot());
                io.finish_cycle(0).unwrap();
            }
        });
        assert_eq!(allocs, 0);
    }
}
