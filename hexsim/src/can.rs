//! The plant's CAN side: it stands in for the leg nodes and the USB-CAN adapter at the far end
//! of an SLCAN link. Per cycle it sends each CAN leg's cylinder and foot-force frames (before
//! the UDP state frame), takes the valve command frames answering that cycle, and sends a
//! heartbeat per node at 10 Hz.

use hexmesh_can::port::{CanPort, RxEvent};
use hexmesh_can::robot::{node_state, Decoded, RobotCan, LEGS};
use hexmesh_can::{reject, CanFrame};
use hexmesh_protocol::{CommandFrame, StateFrame};

/// Heartbeat period, cycles.
pub const HEARTBEAT_CYCLES: u64 = 100;

#[derive(Debug, Default, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CanStats {
    pub frames_sent: u64,
    pub commands_taken: u64,
    /// Cycles a leg on CAN had no valve command of its cycle (it kept its last one).
    pub missed_commands: u64,
    /// Sensor values clamped to their DBC range (a saturating sensor).
    pub clamped: u64,
    pub send_errors: u64,
    /// `F` requests the adapter stand-in answered.
    pub status_requests: u64,
    pub rejected: [u64; reject::COUNT],
}

pub struct PlantCan {
    map: RobotCan,
    ports: Vec<CanPort>,
    bus_of: [Option<usize>; LEGS],
    /// Valve command of each leg on CAN for the cycle: (counter, q, held).
    cmd: [Option<(u8, [f32; 3], bool)>; LEGS],
    /// Each CAN leg's target: kept when its command is missing.
    target: [[f32; 3]; LEGS],
    pub stats: CanStats,
}

impl PlantCan {
    pub fn new(map: RobotCan, ports: Vec<CanPort>, bus_of: [Option<usize>; LEGS]) -> Self {
        PlantCan {
            map,
            ports,
            bus_of,
            cmd: [None; LEGS],
            target: [[0.0; 3]; LEGS],
            stats: CanStats::default(),
        }
    }

    /// Every bus's adapter channel is open (the host sent `O`).
    pub fn all_open(&self) -> bool {
        self.ports.iter().all(|p| p.is_open())
    }

    pub fn fds(&self) -> Vec<i32> {
        self.ports.iter().map(|p| p.fd()).collect()
    }

    fn send(&mut self, bus: usize, d: &Decoded) {
        let (f, ok) = self.map.encode(d);
        if !ok {
            self.stats.clamped += 1;
        }
        match self.ports[bus].send(&f) {
            Ok(()) => self.stats.frames_sent += 1,
            Err(_) => self.stats.send_errors += 1,
        }
    }

    /// Sends the CAN legs' sensor frames of `f` and zeroes them in the UDP frame.
    pub fn send_sensors(&mut self, f: &mut StateFrame) {
        let counter = f.seq as u8;
        for l in 0..LEGS {
            let Some(bus) = self.bus_of[l] else { continue };
            let g = f.legs[l];
            if f.seq == 0 {
                self.target[l] = g.q;
            }
            self.send(
                bus,
                &Decoded::Cylinders {
                    leg: l,
                    counter,
                    x: g.cylinder.map(f64::from),
                    fault: 0,
                },
            );
            self.send(
                bus,
                &Decoded::Force {
                    leg: l,
                    counter,
                    f: g.force.map(f64::from),
                    fault: 0,
                },
            );
            if f.seq.is_multiple_of(HEARTBEAT_CYCLES) {
                self.send(
                    bus,
                    &Decoded::Status {
                        leg: l,
                        heartbeat: (f.seq / HEARTBEAT_CYCLES) as u8,
                        state: node_state::OPERATIONAL,
                        tx_errors: 0,
                        rx_errors: 0,
                    },
                );
            }
            f.legs[l] = Default::default();
        }
    }

    /// Reads the ports: valve commands, and status requests (the adapter stand-in answers
    /// them in line, "all clear").
    pub fn read(&mut self) {
        for b in 0..self.ports.len() {
            let mut frames = [CanFrame::new(0, &[]); 64];
            let mut n = 0;
            let stats = &mut self.stats;
            let _ = self.ports[b].read(&mut |e| match e {
                RxEvent::Frame(f) if n < frames.len() => {
                    frames[n] = f;
                    n += 1;
                }
                RxEvent::Frame(_) => stats.rejected[reject::LATE] += 1,
                RxEvent::Reject(r) => stats.rejected[r] += 1,
                RxEvent::StatusRequest => stats.status_requests += 1,
                RxEvent::Status(_) | RxEvent::SetupRefused(_) | RxEvent::FrameRefused => {}
            });
            for f in &frames[..n] {
                match self.map.decode(f) {
                    Ok(Decoded::Command {
                        leg,
                        counter,
                        q,
                        held,
                    }) if self.bus_of[leg] == Some(b) => {
                        self.cmd[leg] = Some((counter, q.map(|v| v as f32), held));
                    }
                    Ok(_) => self.stats.rejected[reject::UNKNOWN_ID] += 1,
                    Err(r) => self.stats.rejected[r] += 1,
                }
            }
        }
    }

    /// True while a CAN leg has no command of cycle `seq` yet.
    pub fn waiting(&self, seq: u64) -> bool {
        (0..LEGS).any(|l| {
            self.bus_of[l].is_some() && !matches!(self.cmd[l], Some((c, ..)) if c == seq as u8)
        })
    }

    /// Puts the CAN legs' commands of cycle `c.seq` into `c`; a held or missing one keeps the
    /// leg's last setpoint (the valve driver's hold).
    pub fn apply(&mut self, c: &mut CommandFrame) {
        for l in 0..LEGS {
            if self.bus_of[l].is_none() {
                continue;
            }
            match self.cmd[l].take() {
                Some((counter, q, held)) if counter == c.seq as u8 => {
                    if !held {
                        self.target[l] = q;
                    }
                    self.stats.commands_taken += 1;
                }
                Some(_) => {
                    self.stats.rejected[reject::LATE] += 1;
                    self.stats.missed_commands += 1;
                }
                None => self.stats.missed_commands += 1,
            }
            c.legs[l] = self.target[l];
        }
    }
}
