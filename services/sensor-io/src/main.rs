//! sensor-io: each state frame from the robot starts a cycle; it is published on
//! `robot/state`, then the six leg commands are gathered until all are in or the deadline
//! passes, and one command frame goes back. Waits only on the socket and the command event.
//! Legs on CAN: their frames of the cycle are gathered (waiting on the CAN ports) before the
//! state goes out, and their valve commands go out on their bus before the UDP command frame.
//! Every wait ends at an absolute deadline counted from the state frame's arrival, with
//! `ppoll` (an hrtimer; iceoryx2's own timed wait rounds up to the kernel tick).

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_can::robot::RobotCan;
use hexmesh_config::ClockMode;
use hexmesh_mesh::{
    drain, enable_rx_stamps, now_ns, poll_until, publish, recv_stamped, set_recv_buffer,
    wait_until, Histogram, Listen, Shell, ShellArgs, Sub, WaitStats,
};
use hexmesh_protocol::{encode_command, COMMAND_FRAME_LEN, MAX_FRAME_LEN};
use hexmesh_robot::RobotModel;
use iceoryx2::port::update_connections::UpdateConnections;
use ipc_types::{names, IoStats, LegCommand, Obstacles, RobotState};
use sensor_io::can::CanLink;
use sensor_io::{SensorIo, SessionRules};
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

/// A command frame that leaves this long after its deadline counts as an overrun (the
/// precision the gather wait promises, docs/architecture).
const OVERRUN_NS: u64 = 100_000;

/// Cycles before allocations are counted (first-use set-up of sockets and shared memory).
const WARM_UP_CYCLES: u64 = 100;

#[derive(Parser)]
#[command(about = "hexmesh sensor-io: the robot's UDP link")]
struct Args {
    /// Waits this long for a CAN port's tty to appear (a pty link being created), s.
    #[arg(long, default_value_t = 5.0)]
    can_open_wait_s: f64,
    #[command(flatten)]
    shell: ShellArgs,
}

/// The robot link's receive buffer, bytes: a burst of about 900 small datagrams (the kernel books
/// about 1 KiB for each) waits while the loop is elsewhere, to be read and counted, instead of
/// being dropped by the kernel, which the default 208 KiB does after about 180.
const RECV_BUFFER_BYTES: libc::c_int = 1 << 20;

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "sensor-io")?;
    let cfg = shell.launch.file.sensor_io.clone();
    let robot: SocketAddr = cfg.robot.parse()?;
    let sock = robot_socket(&cfg.bind)?;

    let state_pub = shell.publisher::<RobotState>(names::ROBOT_STATE)?;
    let stats_pub = shell.publisher::<IoStats>(names::IO_STATS)?;
    let obstacles_pub = shell.publisher::<Obstacles>(names::OBSTACLES)?;
    let state_ev = shell.notifier(names::EV_STATE)?;
    // the state's listeners start before sensor-io (launch order): connect to them now, not
    // in the first state's notify, which would then take milliseconds after its publish
    state_ev
        .update_connections()
        .map_err(|e| anyhow::anyhow!("connecting to the state's listeners: {e:?}"))?;
    let command_ev = shell.listener(names::EV_COMMAND)?;
    // the leg workers count their commands here; the one completing a cycle notifies
    let gather = hexmesh_mesh::Gather::open(&shell.domain)?;
    let commands = names::LEG_COMMAND
        .iter()
        .map(|n| shell.subscriber::<LegCommand>(n, 8))
        .collect::<Result<Vec<_>>>()?;
    let deadline_ns = match shell.clock {
        ClockMode::Realtime => cfg.deadline_us * 1_000,
        ClockMode::Lockstep => cfg.lockstep_deadline_ms * 1_000_000,
    };
    let mut io = SensorIo::with_rules(robot, SessionRules::of(&cfg));
    let mut can = open_can(&shell, &args, &mut io, &sock)?;
    let mut all_fds = vec![sock.as_raw_fd()];
    all_fds.extend(can.as_ref().map_or(&[][..], |c| c.fds()));
    let mut buf = [0u8; MAX_FRAME_LEN + 1];
    let mut out = [0u8; COMMAND_FRAME_LEN];
    let mut steady = alloc_count::SteadyState::new(WARM_UP_CYCLES);
    // how late the gather wait ended past its deadline (cycles that ran into it), and how long
    // each cycle took from the state frame's arrival to its command frame leaving
    let mut late = Histogram::default();
    let mut answer = Histogram::default();
    let mut silence = Silence::default();
    // lockstep's gather always completes: one that runs out is a bug (realtime's are misses)
    let lockstep = shell.clock == ClockMode::Lockstep;
    let mut command_waits = WaitStats::default();
    shell.ready();
    tracing::info!(bind = %cfg.bind, %robot, deadline_us = deadline_ns / 1000, "sensor-io running");

    while !shell.stopping() {
        silence.check(now_ns());
        let Some((len, peer, arrived)) = receive(&sock, &mut buf, can.as_mut(), &all_fds)? else {
            continue;
        };
        let (sessions, stopped) = (io.stats().sessions, io.robot_stopped());
        let cycle = io.on_datagram(&buf[..len], peer);
        if let Some(o) = io.take_obstacle_report(now_ns()) {
            publish(&obstacles_pub, o)?;
        }
        let Some(cycle) = cycle else {
            continue;
        };
        silence.frame(arrived);
        io.log_link_changes(&cycle, sessions, stopped);
        let mut frame = cycle.frame;
        let deadline = arrived + deadline_ns;
        let mut can_faults = 0;
        if let Some(cl) = &mut can {
            can_faults = cl.gather(cycle.cycle, &mut frame, arrived, || shell.stopping())?;
            io.set_can_sensors(&frame, can_faults);
        }
        // leftovers from earlier cycles are late
        for s in &commands {
            drain(s, |c| io.on_command(c));
        }
        let Some(mut state) = io.state(now_ns()) else {
            continue;
        };
        if let Some(cl) = &can {
            cl.mark_state(&mut state, can_faults);
        }
        gather.open_cycle(state.header.seq);
        publish(&state_pub, state)?;
        state_ev
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        gather_commands(&mut io, &commands, &command_ev, deadline, || {
            shell.stopping()
        })
        .book(lockstep, &mut command_waits, &mut late);
        if let Some(c) = io.finish_cycle(now_ns() - arrived, now_ns()) {
            if let Some(cl) = &mut can {
                cl.send(&c, io.known());
            }
            encode_command(&c, &mut out);
            let _ = sock.send_to(&out, robot);
            let sent = now_ns();
            answer.add(sent - arrived);
            if sent > deadline + OVERRUN_NS {
                io.count_overrun();
            }
        }
        let mut stats = *io.stats();
        if let Some(cl) = &can {
            cl.mark_stats(&mut stats);
        }
        stats.header.publish_time_ns = now_ns();
        publish(&stats_pub, stats)?;
        steady.cycle(frame.seq);
    }
    io.close_outages(now_ns());
    let mut s = *io.stats();
    if let Some(cl) = &can {
        cl.mark_stats(&mut s);
    }
    tracing::info!(frames = s.frames, held = ?s.held, rejected = ?s.rejected, can_rejected = ?s.can_rejected, "sensor-io stopping");
    let mut json = io.run_stats(&s);
    json.gather_late = late.summary();
    json.answer = answer.summary();
    json.can_reopens = can.as_ref().map_or(0, |c| c.reopens());
    json.steady = steady.result().into();
    shell.write_stats("sensor-io", &json)?;
    shell.write_waits(&[("hexmesh/ctrl/leg/*/command", command_waits)])?;
    Ok(())
}

/// The robot link's socket, bound to `bind` (or handed down by the launcher), stamping each
/// datagram's arrival, with a receive buffer for a burst.
fn robot_socket(bind: &str) -> Result<UdpSocket> {
    let (sock, stale) =
        hexmesh_mesh::udp_socket(bind).with_context(|| format!("binding {bind}"))?;
    if stale > 0 {
        tracing::info!(stale, "dropped the robot's frames queued before this start");
    }
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let rcvbuf = set_recv_buffer(&sock, RECV_BUFFER_BYTES).context("SO_RCVBUF")?;
    enable_rx_stamps(&sock).context("SO_TIMESTAMPNS")?;
    if rcvbuf < RECV_BUFFER_BYTES {
        tracing::warn!(rcvbuf, "the kernel caps the robot link's receive buffer (net.core.rmem_max): a burst of datagrams may be dropped uncounted");
    }
    Ok(sock)
}

/// How the wait for a cycle's six commands ended.
enum Gathered {
    Complete,
    /// Complete, but only once the wait had run to its deadline.
    AfterItsDeadline,
    /// Incomplete at the deadline, this late past it, ns.
    Late(u64),
}

impl Gathered {
    /// Books the wait: lockstep's gather always completes, so one that ran out is a bug
    /// (a timeout, and a lost wake-up when all were in); realtime's are misses, `late`.
    fn book(self, lockstep: bool, waits: &mut WaitStats, late: &mut Histogram) {
        match self {
            Gathered::Complete => {}
            Gathered::AfterItsDeadline => {
                if lockstep {
                    waits.timed_out += 1;
                    waits.lost_wakeups += 1;
                }
            }
            Gathered::Late(ns) => {
                late.add(ns);
                if lockstep {
                    waits.timed_out += 1;
                }
            }
        }
    }
}

/// Takes the leg commands until all of the cycle are in, `deadline` passes or `stopping()`.
fn gather_commands(
    io: &mut SensorIo,
    commands: &[Sub<LegCommand>],
    command_ev: &Listen,
    deadline: u64,
    stopping: impl Fn() -> bool,
) -> Gathered {
    let mut ran_out = false;
    loop {
        for s in commands {
            drain(s, |c| io.on_command(c));
        }
        let now = now_ns();
        if io.complete() || stopping() {
            return if ran_out {
                Gathered::AfterItsDeadline
            } else {
                Gathered::Complete
            };
        }
        if now >= deadline {
            return Gathered::Late(now - deadline);
        }
        ran_out = !wait_until(command_ev, deadline) && now_ns() >= deadline;
    }
}

/// The legs' CAN link of the launch file's `[can]`, if any: `io` told which legs are on it,
/// the socket made non-blocking (it is polled together with the ports).
fn open_can(
    shell: &Shell,
    args: &Args,
    io: &mut SensorIo,
    sock: &UdpSocket,
) -> Result<Option<CanLink>> {
    Ok(match &shell.launch.file.can {
        Some(c) => {
            let dbc = shell
                .launch
                .dbc_path
                .clone()
                .context("[can] without a dbc")?;
            let model = RobotModel::load(&shell.launch.robot_path)?;
            let wait = Duration::from_secs_f64(args.can_open_wait_s);
            let link = CanLink::open(c, RobotCan::load(&dbc)?, model.cylinders, shell.clock, wait)?;
            io.set_can_legs(link.mask());
            sock.set_nonblocking(true)?;
            tracing::info!(buses = c.bus.len(), legs = format!("{:06b}", link.mask()), dbc = %dbc.display(), "legs on CAN");
            Some(link)
        }
        None => None,
    })
}

/// The next datagram with its arrival time, after at most about 100 ms (the socket's timeout,
/// or the poll with the CAN ports, which are read meanwhile); none when none came.
fn receive(
    sock: &UdpSocket,
    buf: &mut [u8],
    can: Option<&mut CanLink>,
    all_fds: &[i32],
) -> Result<Option<(usize, SocketAddr, u64)>> {
    if let Some(cl) = can {
        // service the CAN ports until a datagram is in
        cl.read();
        if poll_until(all_fds, now_ns() + 100_000_000)? & 1 == 0 {
            return Ok(None);
        }
    }
    // the cycle counts from the frame's arrival in the kernel, not from this read
    match recv_stamped(sock, buf) {
        Ok(r) => Ok(Some(r)),
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock
                    | std::io::ErrorKind::TimedOut
                    | std::io::ErrorKind::Interrupted
            ) =>
        {
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

/// The robot's silences, each said once when it passes 100 ms and once when it ends.
#[derive(Default)]
struct Silence {
    last_frame_ns: Option<u64>,
    silent: bool,
}

impl Silence {
    fn check(&mut self, now: u64) {
        if let Some(t) = self.last_frame_ns {
            if !self.silent && now.saturating_sub(t) > 100_000_000 {
                self.silent = true;
                tracing::warn!("robot silent for more than 100 ms");
            }
        }
    }

    fn frame(&mut self, arrived: u64) {
        if let Some(t) = self.last_frame_ns.replace(arrived) {
            if self.silent {
                self.silent = false;
                tracing::warn!(silent_ms = (arrived - t) / 1_000_000, "robot sends again");
            }
        }
    }
}
