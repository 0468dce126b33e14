//! The legs on CAN: each cycle's cylinder and foot-force frames are gathered into that
//! cycle's state by their cycle counter (seq mod 256); a frame of another cycle is counted
//! late, never merged. A leg whose frames are missing or faulty, whose node is silent or in
//! fault, or whose bus reports errors, is flagged in the state and held like a missing worker.
//! Nothing here allocates after `new`.

use hexmesh_can::port::{CanPort, Role, RxEvent};
use hexmesh_can::robot::{node_state, Decoded, RobotCan, LEGS};
use hexmesh_can::slcan::status;
use hexmesh_can::{reject, CanError, CanFrame};
use hexmesh_config::{CanConfig, ClockMode};
use hexmesh_cycle::{now_ns, poll_until};
use hexmesh_protocol::{CommandFrame, StateFrame};
use hexmesh_robot::hydraulics::CylinderModel;
use ipc_types::{IoStats, RobotState};
use std::os::fd::RawFd;
use std::time::Duration;

/// Most buses.
pub const MAX_BUSES: usize = 8;
/// Cycles of frames kept per leg: frames of the next cycles may come before the current one
/// is gathered (a host running behind), and must not push it out.
const RING: usize = 4;

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    counter: u8,
    v: [f64; 3],
    fault: u8,
    full: bool,
}

/// Puts a frame's values in its cycle's slot; 1 when that slot still held a frame of another
/// cycle that no cycle took (it came too late), else 0.
fn store(ring: &mut [Slot; RING], counter: u8, v: [f64; 3], fault: u8) -> u64 {
    let s = &mut ring[counter as usize % RING];
    let late = (s.full && s.counter != counter) as u64;
    *s = Slot {
        counter,
        v,
        fault,
        full: true,
    };
    late
}

pub struct CanLegs {
    map: RobotCan,
    cylinders: [CylinderModel; 3],
    /// Bus of each leg on CAN.
    bus_of: [Option<usize>; LEGS],
    /// [leg][counter % RING]
    cyl: [[Slot; RING]; LEGS],
    force: [[Slot; RING]; LEGS],
    /// Last good values: piston positions, joint angles, foot force.
    last: [([f32; 3], [f32; 3], [f32; 3]); LEGS],
    missed_run: [u32; LEGS],
    silent: [bool; LEGS],
    node_fault: [bool; LEGS],
    node_warn: [bool; LEGS],
    /// SLCAN status flags or SocketCAN error state per bus: legs on it are held meanwhile.
    bus_trouble: [bool; MAX_BUSES],
    silent_after: u32,
    rejected: [u64; reject::COUNT],
    frames: u64,
    /// Buses whose adapter refused to open or refused a frame: to be opened again.
    reopen: u32,
}

impl CanLegs {
    pub fn new(
        map: RobotCan,
        cylinders: [CylinderModel; 3],
        bus_of: [Option<usize>; LEGS],
        silent_after: u32,
    ) -> Self {
        CanLegs {
            map,
            cylinders,
            bus_of,
            cyl: [[Slot::default(); RING]; LEGS],
            force: [[Slot::default(); RING]; LEGS],
            last: [([0.0; 3], [0.0; 3], [0.0; 3]); LEGS],
            missed_run: [0; LEGS],
            silent: [false; LEGS],
            node_fault: [false; LEGS],
            node_warn: [false; LEGS],
            bus_trouble: [false; MAX_BUSES],
            silent_after,
            rejected: [0; reject::COUNT],
            frames: 0,
            reopen: 0,
        }
    }

    pub fn on_can(&self, leg: usize) -> bool {
        self.bus_of[leg].is_some()
    }

    /// An event read from bus `bus`.
    pub fn on_event(&mut self, bus: usize, e: RxEvent) {
        match e {
            RxEvent::Reject(r) => {
                self.rejected[r] += 1;
                if r == reject::BUS_OFF {
                    self.bus_trouble[bus] = true;
                }
            }
            RxEvent::Status(flags) => {
                let bad = flags & (status::BUS_ERROR | status::ERROR_PASSIVE) != 0;
                if bad && !self.bus_trouble[bus] {
                    self.rejected[reject::BUS_ERROR] += 1;
                }
                self.bus_trouble[bus] = bad;
            }
            RxEvent::Frame(f) => self.on_frame(bus, &f),
            RxEvent::SetupRefused(_) | RxEvent::FrameRefused => self.reopen |= 1 << bus,
            RxEvent::StatusRequest => {}
        }
    }

    /// The buses whose adapter should be opened again (bit b: bus b), cleared by the call.
    pub fn take_reopen(&mut self) -> u32 {
        std::mem::take(&mut self.reopen)
    }

    fn on_frame(&mut self, bus: usize, f: &CanFrame) {
        let d = match self.map.decode(f) {
            Ok(d) => d,
            Err(r) => {
                self.rejected[r] += 1;
                return;
            }
        };
        let leg = match d {
            Decoded::Cylinders { leg, .. }
            | Decoded::Force { leg, .. }
            | Decoded::Command { leg, .. }
            | Decoded::Status { leg, .. } => leg,
        };
        // a frame of a leg that is not on this bus, or a command (ours, echoed): not for us
        if self.bus_of[leg] != Some(bus) || matches!(d, Decoded::Command { .. }) {
            self.rejected[reject::UNKNOWN_ID] += 1;
            return;
        }
        if self.silent[leg] && matches!(d, Decoded::Cylinders { .. } | Decoded::Force { .. }) {
            // it sends again: wait for it from the next cycle on
            self.silent[leg] = false;
            self.missed_run[leg] = 0;
        }
        match d {
            Decoded::Cylinders {
                counter, x, fault, ..
            } => self.rejected[reject::LATE] += store(&mut self.cyl[leg], counter, x, fault),
            Decoded::Force {
                counter, f, fault, ..
            } => self.rejected[reject::LATE] += store(&mut self.force[leg], counter, f, fault),
            Decoded::Status { state, .. } => {
                let fault = state == node_state::FAULT;
                if fault && !self.node_fault[leg] {
                    self.rejected[reject::NODE_FAULT] += 1;
                }
                let warn = state == node_state::ERROR_WARNING || state == node_state::ERROR_PASSIVE;
                if warn && !self.node_warn[leg] {
                    self.rejected[reject::BUS_ERROR] += 1;
                }
                (self.node_fault[leg], self.node_warn[leg]) = (fault, warn);
            }
            Decoded::Command { .. } => {}
        }
        // a valid frame on the bus: it is up again
        self.bus_trouble[bus] = false;
    }

    /// True while a leg on CAN that is not silent still lacks a frame of cycle `seq`.
    pub fn waiting(&self, seq: u64) -> bool {
        let c = seq as u8;
        let has = |s: &Slot| s.full && s.counter == c;
        let i = c as usize % RING;
        (0..LEGS).any(|l| {
            self.on_can(l) && !self.silent[l] && !(has(&self.cyl[l][i]) && has(&self.force[l][i]))
        })
    }

    /// Takes cycle `f.seq`'s frames into `f`; returns the mask of legs on CAN without good
    /// values this cycle (their last good values are kept, and they must be held).
    pub fn fill(&mut self, f: &mut StateFrame) -> u32 {
        let c = f.seq as u8;
        let mut faults = 0;
        for l in 0..LEGS {
            let Some(bus) = self.bus_of[l] else { continue };
            let i = c as usize % RING;
            let mut ok = true;
            let mut any = false;
            for ring in [&mut self.cyl[l], &mut self.force[l]] {
                let s = ring[i];
                if s.full && s.counter == c {
                    any = true;
                    if s.fault != 0 {
                        self.rejected[reject::NODE_FAULT] += 1;
                        ok = false;
                    }
                } else {
                    self.rejected[reject::MISSED] += 1;
                    ok = false;
                }
                // frames of earlier cycles that came after their cycle closed
                for s in ring.iter_mut() {
                    let age = c.wrapping_sub(s.counter);
                    if s.full && (1..128).contains(&age) {
                        self.rejected[reject::LATE] += 1;
                        s.full = false;
                    }
                }
            }
            ok &= !self.node_fault[l] && !self.bus_trouble[bus];
            if ok {
                let (cyl, force) = (self.cyl[l][i].v, self.force[l][i].v);
                let last = &mut self.last[l];
                for k in 0..3 {
                    let cm = &self.cylinders[k];
                    last.0[k] = cyl[k] as f32;
                    last.1[k] = cm.angle(cyl[k] + cm.length_min) as f32;
                    last.2[k] = force[k] as f32;
                }
                self.frames += 2;
                self.missed_run[l] = 0;
                self.silent[l] = false;
            } else {
                faults |= 1 << l;
                if !any {
                    self.missed_run[l] += 1;
                    if self.missed_run[l] == self.silent_after {
                        self.silent[l] = true;
                        self.rejected[reject::SILENT_NODE] += 1;
                    }
                }
            }
            self.cyl[l][i].full = false;
            self.force[l][i].full = false;
            let g = &mut f.legs[l];
            (g.cylinder, g.q, g.force) = self.last[l];
        }
        faults
    }

    /// The valve command frames of `cmd` for the legs on CAN, with their bus. A held leg, or one
    /// whose safe command is not known yet (bit clear in `known`), gets held = 1: its valve
    /// driver keeps its last setpoint.
    pub fn commands(&self, cmd: &CommandFrame, known: u32, mut send: impl FnMut(usize, &CanFrame)) {
        for l in 0..LEGS {
            let Some(bus) = self.bus_of[l] else { continue };
            let (f, _) = self.map.encode(&Decoded::Command {
                leg: l,
                counter: cmd.seq as u8,
                q: cmd.legs[l].map(f64::from),
                held: cmd.held_mask & (1 << l) != 0 || known & (1 << l) == 0,
            });
            send(bus, &f);
        }
    }

    /// Counts a problem the caller found (a frame it could not send).
    pub fn count(&mut self, reason: usize) {
        self.rejected[reason] += 1;
    }

    pub fn rejected(&self) -> &[u64; reject::COUNT] {
        &self.rejected
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn errors(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// sensor-io's CAN link: one port per bus and the gatherer of the legs' frames. It gathers a
/// cycle's frames until all are in or its gather time passes, opens again an adapter that
/// refused (at most every [`REOPEN_CYCLES`] per bus), asks the adapters for their status every
/// `status_poll_cycles`, and sends the legs' valve commands on their bus.
pub struct CanLink {
    ports: Vec<CanPort>,
    legs: CanLegs,
    fds: Vec<RawFd>,
    /// Legs on CAN, a bit each.
    mask: u32,
    gather_ns: u64,
    status_poll: u32,
    last_reopen: [u64; MAX_BUSES],
    reopens: u64,
}

/// Cycles between two attempts to open one bus's adapter again.
pub const REOPEN_CYCLES: u64 = 100;

impl CanLink {
    /// Opens the host end of every bus of `cfg` (waiting up to `open_wait` for each tty) with
    /// the map `map` and the robot's cylinders; gathers for `gather_us` (realtime) or
    /// `lockstep_gather_ms`.
    pub fn open(
        cfg: &CanConfig,
        map: RobotCan,
        cylinders: [CylinderModel; 3],
        clock: ClockMode,
        open_wait: Duration,
    ) -> Result<Self, CanError> {
        let ports = cfg
            .bus
            .iter()
            .map(|b| CanPort::open(&b.host, Role::Host, open_wait))
            .collect::<Result<Vec<_>, _>>()?;
        let buses = cfg.leg_buses();
        let mask = (0..LEGS)
            .filter(|l| buses[*l].is_some())
            .fold(0, |m, l| m | 1 << l);
        Ok(CanLink {
            fds: ports.iter().map(|p| p.fd()).collect(),
            ports,
            legs: CanLegs::new(map, cylinders, buses, cfg.silent_after_cycles),
            mask,
            gather_ns: match clock {
                ClockMode::Realtime => cfg.gather_us * 1_000,
                ClockMode::Lockstep => cfg.lockstep_gather_ms * 1_000_000,
            },
            status_poll: cfg.status_poll_cycles,
            last_reopen: [0; MAX_BUSES],
            reopens: 0,
        })
    }

    /// The legs on CAN, a bit each.
    pub fn mask(&self) -> u32 {
        self.mask
    }

    /// The ports' descriptors, by bus.
    pub fn fds(&self) -> &[RawFd] {
        &self.fds
    }

    /// Reads every port without blocking into the gatherer; a port that fails counts as a bus
    /// error (the legs on it then miss their frames and are held).
    pub fn read(&mut self) {
        for (b, p) in self.ports.iter_mut().enumerate() {
            if p.read(&mut |e| self.legs.on_event(b, e)).is_err() {
                self.legs.count(reject::BUS_ERROR);
            }
        }
    }

    /// Gathers the frames of state frame `frame` (arrived at `arrived_ns`) until all are in,
    /// its gather time passes or `stopping()`; then fills them into `frame` and returns the
    /// legs in fault, a bit each.
    pub fn gather(
        &mut self,
        cycle: u64,
        frame: &mut StateFrame,
        arrived_ns: u64,
        stopping: impl Fn() -> bool,
    ) -> std::io::Result<u32> {
        let end = arrived_ns + self.gather_ns;
        loop {
            self.read();
            if !self.legs.waiting(frame.seq) || now_ns() >= end || stopping() {
                break;
            }
            poll_until(&self.fds, end)?;
        }
        self.reopen_refused(cycle);
        let faults = self.legs.fill(frame);
        if self.status_poll > 0 && frame.seq.is_multiple_of(self.status_poll as u64) {
            for p in &mut self.ports {
                let _ = p.request_status();
            }
        }
        Ok(faults)
    }

    /// Opens again an adapter that refused to open or refused a frame (closed, reset).
    fn reopen_refused(&mut self, cycle: u64) {
        let reopen = self.legs.take_reopen();
        for (b, p) in self.ports.iter_mut().enumerate() {
            if reopen & (1 << b) != 0 && cycle >= self.last_reopen[b] + REOPEN_CYCLES {
                self.last_reopen[b] = cycle;
                if self.reopens == 0 {
                    tracing::warn!(
                        bus = b,
                        "the CAN adapter refused to open or refused a frame: opening it again"
                    );
                }
                self.reopens += 1;
                let _ = p.reopen();
            }
        }
    }

    /// Sends the valve commands of the CAN legs in `cmd` (`known`: the legs whose command is
    /// in) on their buses; a frame a port refuses counts as a bus error.
    pub fn send(&mut self, cmd: &CommandFrame, known: u32) {
        let mut failed = 0;
        let ports = &mut self.ports;
        self.legs.commands(cmd, known, |bus, f| {
            if ports[bus].send(f).is_err() {
                failed += 1;
            }
        });
        for _ in 0..failed {
            self.legs.count(reject::BUS_ERROR);
        }
    }

    /// Puts the link's counts into the state (`can_errors`) it is about to publish.
    pub fn mark_state(&self, state: &mut RobotState, faults: u32) {
        state.can_faults = faults;
        state.can_errors = self.legs.errors().min(u32::MAX as u64) as u32;
    }

    /// Puts the link's frame and rejection counts into `stats`.
    pub fn mark_stats(&self, stats: &mut IoStats) {
        stats.can_frames = self.legs.frames();
        stats.can_rejected = *self.legs.rejected();
    }

    /// Adapters opened again so far.
    pub fn reopens(&self) -> u64 {
        self.reopens
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexmesh_robot::RobotModel;
    use std::path::Path;

    fn legs() -> CanLegs {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let map = RobotCan::load(&root.join("robot.dbc")).unwrap();
        let robot = RobotModel::load(&root.join("robot.toml")).unwrap();
        // LF and RF on bus 0
        let mut bus = [None; LEGS];
        bus[0] = Some(0);
        bus[3] = Some(0);
        CanLegs::new(map, robot.cylinders, bus, 3)
    }

    fn sensors(c: &CanLegs, leg: usize, seq: u64, fz: f64) -> [CanFrame; 2] {
        let counter = seq as u8;
        [
            c.map
                .encode(&Decoded::Cylinders {
                    leg,
                    counter,
                    x: [0.1, 0.2, 0.3],
                    fault: 0,
                })
                .0,
            c.map
                .encode(&Decoded::Force {
                    leg,
                    counter,
                    f: [0.0, 0.0, fz],
                    fault: 0,
                })
                .0,
        ]
    }

    fn feed(c: &mut CanLegs, frames: &[CanFrame]) {
        for f in frames {
            c.on_event(0, RxEvent::Frame(*f));
        }
    }

    fn state(seq: u64) -> StateFrame {
        StateFrame {
            seq,
            ..Default::default()
        }
    }

    #[test]
    fn a_cycle_takes_its_own_frames_and_converts_them() {
        let mut c = legs();
        for l in [0, 3] {
            let f = sensors(&c, l, 7, 5000.0);
            feed(&mut c, &f);
        }
        assert!(!c.waiting(7));
        let mut s = state(7);
        assert_eq!(c.fill(&mut s), 0);
        assert_eq!(s.legs[3].force[2], 5000.0);
        assert!((s.legs[0].cylinder[1] - 0.2).abs() < 1e-5);
        // joint angles from the piston positions, as the robot computes them
        let robot =
            RobotModel::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robot.toml"))
                .unwrap();
        let k = &robot.cylinders[2];
        assert!((s.legs[0].q[2] as f64 - k.angle(0.3 + k.length_min)).abs() < 1e-5);
        assert_eq!(c.errors(), 0);
    }

    #[test]
    fn a_frame_of_another_cycle_is_counted_late_never_merged() {
        let mut c = legs();
        let f0 = sensors(&c, 0, 7, 1000.0);
        let f3 = sensors(&c, 3, 7, 1000.0);
        feed(&mut c, &f3);
        feed(&mut c, &f0[..1]);
        // LF's force frame of cycle 6 arrives after its cycle closed
        let old = sensors(&c, 0, 6, 9999.0);
        feed(&mut c, &old[1..]);
        assert!(c.waiting(7));
        let mut s = state(7);
        s.legs[0].force[2] = -1.0;
        let faults = c.fill(&mut s);
        assert_eq!(faults, 0b1);
        assert_ne!(s.legs[0].force[2], 9999.0, "not merged");
        assert_eq!(c.rejected()[reject::LATE], 1);
        assert_eq!(c.rejected()[reject::MISSED], 1);
    }

    #[test]
    fn a_silent_node_is_held_not_waited_for_and_recovers() {
        let mut c = legs();
        for seq in 1..=5u64 {
            let f = sensors(&c, 3, seq, 1000.0);
            feed(&mut c, &f);
            if seq <= 3 {
                assert!(c.waiting(seq), "LF owes its frames");
            }
            let faults = c.fill(&mut state(seq));
            assert_eq!(faults, 0b1);
        }
        assert!(c.silent[0]);
        assert_eq!(c.rejected()[reject::SILENT_NODE], 1);
        assert_eq!(c.rejected()[reject::MISSED], 10);
        // it sends again
        for l in [0, 3] {
            let f = sensors(&c, l, 6, 1000.0);
            feed(&mut c, &f);
        }
        assert_eq!(c.fill(&mut state(6)), 0);
    }

    #[test]
    fn gathering_allocates_nothing() {
        let mut c = legs();
        let frames: Vec<_> = (0..1000u64)
            .map(|seq| [sensors(&c, 0, seq, 1.0), sensors(&c, 3, seq, 2.0)])
            .collect();
        let mut faults = 0;
        let (allocs, ()) = alloc_count::count(|| {
            for (seq, f) in frames.iter().enumerate() {
                for leg in f {
                    feed(&mut c, leg);
                }
                faults |= c.fill(&mut state(seq as u64));
            }
        });
        assert_eq!((allocs, faults), (0, 0));
    }

    #[test]
    fn garbage_foreign_legs_faults_and_bus_errors_count_by_reason() {
        let mut c = legs();
        c.on_event(0, RxEvent::Reject(reject::GARBAGE));
        // LM is not on CAN: its frame is unknown here
        let lm = sensors(&c, 1, 1, 1000.0);
        feed(&mut c, &lm);
        let st = c
            .map
            .encode(&Decoded::Status {
                leg: 3,
                heartbeat: 1,
                state: node_state::FAULT,
                tx_errors: 0,
                rx_errors: 0,
            })
            .0;
        feed(&mut c, &[st]);
        for l in [0, 3] {
            let f = sensors(&c, l, 1, 1000.0);
            feed(&mut c, &f);
        }
        c.on_event(0, RxEvent::Status(status::BUS_ERROR));
        assert_eq!(
            c.fill(&mut state(1)),
            0b1001,
            "RF in fault, the bus in trouble"
        );
        let r = c.rejected();
        assert_eq!(
            (
                r[reject::GARBAGE],
                r[reject::UNKNOWN_ID],
                r[reject::NODE_FAULT],
                r[reject::BUS_ERROR]
            ),
            (1, 2, 1, 1)
        );
    }

    /// The adapter's side of a pty by hand: what the host wrote to it so far.
    fn adapter_reads(m: &std::os::fd::OwnedFd) -> String {
        use std::io::Read;
        std::thread::sleep(Duration::from_millis(20));
        let mut f = std::fs::File::from(m.try_clone().unwrap());
        let mut buf = [0u8; 4096];
        let mut got = String::new();
        while let Ok(n) = f.read(&mut buf) {
            if n == 0 {
                break;
            }
            got.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
        got
    }

    fn adapter_writes(m: &std::os::fd::OwnedFd, bytes: &[u8]) {
        use std::io::Write;
        std::fs::File::from(m.try_clone().unwrap())
            .write_all(bytes)
            .unwrap();
    }

    /// An adapter that refuses a frame (BEL) is opened again (C, S8, O) on the next gather,
    /// then not again within REOPEN_CYCLES, and again after them; each counted.
    #[test]
    fn a_refusing_adapter_is_opened_again_at_most_every_reopen_cycles() {
        use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
        let (mut m, mut sl) = (0, 0);
        // SAFETY: out-pointers to two ints; no name, termios or window size.
        let r = unsafe {
            libc::openpty(
                &mut m,
                &mut sl,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty");
        // SAFETY: fresh descriptors this test owns.
        let (m, sl) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(sl)) };
        // SAFETY: fcntl on a valid descriptor; ttyname of a valid tty.
        let name = unsafe {
            let fl = libc::fcntl(m.as_raw_fd(), libc::F_GETFL);
            libc::fcntl(m.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK);
            std::ffi::CStr::from_ptr(libc::ttyname(sl.as_raw_fd()))
                .to_string_lossy()
                .into_owned()
        };
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let cfg = CanConfig {
            dbc: "robot.dbc".into(),
            gather_us: 500,
            lockstep_gather_ms: 1,
            silent_after_cycles: 3,
            status_poll_cycles: 0,
            bus: vec![hexmesh_config::CanBusConfig {
                name: "front".into(),
                host: format!("slcan:{name}"),
                robot: None,
                legs: vec!["LF".into()],
            }],
        };
        let map = RobotCan::load(&root.join("robot.dbc")).unwrap();
        let robot = RobotModel::load(&root.join("robot.toml")).unwrap();
        let mut link = CanLink::open(
            &cfg,
            map,
            robot.cylinders,
            ClockMode::Realtime,
            Duration::from_secs(1),
        )
        .unwrap();
        assert_eq!(link.mask(), 0b1);
        let opening = "C\rS8\rO\r";
        assert_eq!(adapter_reads(&m), opening);
        adapter_writes(&m, b"\r\r\r");

        // a command frame for LF; the adapter refuses it
        let refuse_and_gather = |link: &mut CanLink, cycle: u64| {
            link.send(&CommandFrame::default(), 0b1);
            let sent = adapter_reads(&m);
            assert!(sent.starts_with('t'), "a frame line: {sent:?}");
            adapter_writes(&m, b"\x07");
            link.gather(cycle, &mut state(cycle), now_ns(), || false)
                .unwrap();
            adapter_reads(&m)
        };
        assert_eq!(refuse_and_gather(&mut link, 200), opening);
        assert_eq!(link.reopens(), 1);
        adapter_writes(&m, b"\r\r\r");
        assert_eq!(refuse_and_gather(&mut link, 200 + REOPEN_CYCLES - 1), "");
        assert_eq!(link.reopens(), 1, "not again within REOPEN_CYCLES");
        assert_eq!(refuse_and_gather(&mut link, 200 + REOPEN_CYCLES), opening);
        assert_eq!(link.reopens(), 2);
        let mut stats = IoStats::default();
        link.mark_stats(&mut stats);
        assert_eq!(
            stats.can_rejected[reject::BUS_ERROR],
            3,
            "each refusal a bus error"
        );
        drop(sl);
    }
}
