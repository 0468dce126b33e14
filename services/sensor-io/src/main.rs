//! sensor-io: each state frame from the robot starts a cycle; it is published on
//! `robot/state`, then the six leg commands are gathered until all are in or the deadline
//! passes, and one command frame goes back. Waits only on the socket and the command event.
//! Legs on CAN: their frames of the cycle are gathered (waiting on the CAN ports) before the
//! state goes out, and their valve commands go out on their bus before the UDP command frame.
//! Every wait ends at an absolute deadline counted from the state frame's arrival, with
//! `ppoll` (an hrtimer; iceoryx2's own timed wait rounds up to the kernel tick).

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_can::port::{CanPort, Role};
use hexmesh_can::reject;
use hexmesh_can::robot::RobotCan;
use hexmesh_config::ClockMode;
use hexmesh_mesh::{
    drain, enable_rx_stamps, now_ns, poll_until, publish, recv_stamped, set_recv_buffer,
    wait_until, Histogram, Shell, ShellArgs,
};
use hexmesh_protocol::{encode_command, COMMAND_FRAME_LEN, MAX_FRAME_LEN};
use hexmesh_robot::RobotModel;
use ipc_types::{names, IoStats, LegCommand, Obstacles, RobotState, LEGS};
use sensor_io::can::CanLegs;
use sensor_io::{SensorIo, SessionRules};
use std::net::SocketAddr;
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
    let (sock, stale) =
        hexmesh_mesh::udp_socket(&cfg.bind).with_context(|| format!("binding {}", cfg.bind))?;
    if stale > 0 {
        tracing::info!(stale, "dropped the robot's frames queued before this start");
    }
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let rcvbuf = set_recv_buffer(&sock, RECV_BUFFER_BYTES).context("SO_RCVBUF")?;
    enable_rx_stamps(&sock).context("SO_TIMESTAMPNS")?;
    if rcvbuf < RECV_BUFFER_BYTES {
        tracing::warn!(rcvbuf, "the kernel caps the robot link's receive buffer (net.core.rmem_max): a burst of datagrams may be dropped uncounted");
    }

    let state_pub = shell.publisher::<RobotState>(names::ROBOT_STATE)?;
    let stats_pub = shell.publisher::<IoStats>(names::IO_STATS)?;
    let obstacles_pub = shell.publisher::<Obstacles>(names::OBSTACLES)?;
    let state_ev = shell.notifier(names::EV_STATE)?;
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
    let can_cfg = shell.launch.file.can.clone();
    let mut ports: Vec<CanPort> = Vec::new();
    let mut can = None;
    if let Some(c) = &can_cfg {
        let dbc = shell
            .launch
            .dbc_path
            .clone()
            .context("[can] without a dbc")?;
        let map = RobotCan::load(&dbc)?;
        let model = RobotModel::load(&shell.launch.robot_path)?;
        for b in &c.bus {
            ports.push(CanPort::open(
                &b.host,
                Role::Host,
                Duration::from_secs_f64(args.can_open_wait_s),
            )?);
        }
        let buses = c.leg_buses();
        let mask = (0..LEGS)
            .filter(|l| buses[*l].is_some())
            .fold(0, |m, l| m | 1 << l);
        io.set_can_legs(mask);
        can = Some(CanLegs::new(
            map,
            model.cylinders,
            buses,
            c.silent_after_cycles,
        ));
        // the socket is polled together with the CAN ports
        sock.set_nonblocking(true)?;
        tracing::info!(buses = c.bus.len(), legs = format!("{mask:06b}"), dbc = %dbc.display(), "legs on CAN");
    }
    let can_fds: Vec<i32> = ports.iter().map(|p| p.fd()).collect();
    let mut all_fds = vec![sock.as_raw_fd()];
    all_fds.extend(&can_fds);
    let (gather_ns, status_poll) = match (&can_cfg, shell.clock) {
        (Some(c), ClockMode::Realtime) => (c.gather_us * 1_000, c.status_poll_cycles),
        (Some(c), ClockMode::Lockstep) => (c.lockstep_gather_ms * 1_000_000, c.status_poll_cycles),
        (None, _) => (0, 0),
    };
    let mut buf = [0u8; MAX_FRAME_LEN + 1];
    let mut out = [0u8; COMMAND_FRAME_LEN];
    let mut steady = alloc_count::SteadyState::new(WARM_UP_CYCLES);
    // how late the gather wait ended past its deadline (cycles that ran into it), and how long
    // each cycle took from the state frame's arrival to its command frame leaving
    let mut late = Histogram::default();
    let mut answer = Histogram::default();
    let mut last_frame_ns: Option<u64> = None;
    let mut last_reopen = [0u64; 16];
    let mut reopens = 0u64;
    let mut silent = false;
    // lockstep's gather always completes: one that runs out is a bug (realtime's are misses)
    let lockstep = shell.clock == ClockMode::Lockstep;
    let mut command_waits = hexmesh_mesh::WaitStats::default();
    shell.ready();
    tracing::info!(bind = %cfg.bind, %robot, deadline_us = deadline_ns / 1000, "sensor-io running");

    while !shell.stopping() {
        if let Some(t) = last_frame_ns {
            // the socket's 100 ms timeout ends a wait with no frame: say so once per silence
            if !silent && now_ns().saturating_sub(t) > 100_000_000 {
                silent = true;
                tracing::warn!("robot silent for more than 100 ms");
            }
        }
        if let Some(cl) = &mut can {
            // service the CAN ports until a datagram is in
            read_ports(&mut ports, cl);
            let ready = poll_until(&all_fds, now_ns() + 100_000_000)?;
            if ready & 1 == 0 {
                continue;
            }
        }
        // the cycle counts from the frame's arrival in the kernel, not from this read
        let (len, peer, arrived) = match recv_stamped(&sock, &mut buf) {
            Ok(r) => r,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue
            }
            Err(e) => return Err(e.into()),
        };
        let (sessions, stopped) = (io.stats().sessions, io.robot_stopped());
        let cycle = io.on_datagram(&buf[..len], peer);
        if let Some(o) = io.take_obstacle_report(now_ns()) {
            publish(&obstacles_pub, o)?;
        }
        let Some(cycle) = cycle else {
            continue;
        };
        if let Some(t) = last_frame_ns.replace(arrived) {
            if silent {
                silent = false;
                tracing::warn!(silent_ms = (arrived - t) / 1_000_000, "robot sends again");
            }
        }
        if io.stats().sessions != sessions && cycle.new_session {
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
        if io.robot_stopped() != stopped {
            if io.robot_stopped() {
                tracing::warn!(
                    flags = cycle.frame.robot_flags,
                    "robot reports a stop: every leg held"
                );
            } else {
                tracing::warn!("robot stop cleared: every leg held where it stands");
            }
        }
        let mut frame = cycle.frame;
        let deadline = arrived + deadline_ns;
        let mut can_faults = 0;
        if let Some(cl) = &mut can {
            let gather_end = arrived + gather_ns;
            loop {
                read_ports(&mut ports, cl);
                if !cl.waiting(frame.seq) || now_ns() >= gather_end || shell.stopping() {
                    break;
                }
                poll_until(&can_fds, gather_end)?;
            }
            // an adapter that refused to open or refused a frame (closed, reset): open it
            // again, at most every 100 cycles per bus
            let reopen = cl.take_reopen();
            for (b, p) in ports.iter_mut().enumerate() {
                if reopen & (1 << b) != 0 && cycle.cycle >= last_reopen[b] + 100 {
                    last_reopen[b] = cycle.cycle;
                    if reopens == 0 {
                        tracing::warn!(
                            bus = b,
                            "the CAN adapter refused to open or refused a frame: opening it again"
                        );
                    }
                    reopens += 1;
                    let _ = p.reopen();
                }
            }
            can_faults = cl.fill(&mut frame);
            io.set_can_sensors(&frame, can_faults);
            if status_poll > 0 && frame.seq.is_multiple_of(status_poll as u64) {
                for p in &mut ports {
                    let _ = p.request_status();
                }
            }
        }
        // leftovers from earlier cycles are late
        for s in &commands {
            drain(s, |c| io.on_command(c));
        }
        let Some(mut state) = io.state(now_ns()) else {
            continue;
        };
        if let Some(cl) = &can {
            state.can_faults = can_faults;
            state.can_errors = cl.errors().min(u32::MAX as u64) as u32;
        }
        gather.open_cycle(state.header.seq);
        publish(&state_pub, state)?;
        state_ev
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        let mut ran_out = false;
        loop {
            for s in &commands {
                drain(s, |c| io.on_command(c));
            }
            let now = now_ns();
            if io.complete() || shell.stopping() {
                // complete only once the wait had run out: its wake-up was lost
                if ran_out && lockstep {
                    command_waits.timed_out += 1;
                    command_waits.lost_wakeups += 1;
                }
                break;
            }
            if now >= deadline {
                late.add(now - deadline);
                if lockstep {
                    command_waits.timed_out += 1;
                }
                break;
            }
            ran_out = !wait_until(&command_ev, deadline) && now_ns() >= deadline;
        }
        if let Some(c) = io.finish_cycle(now_ns() - arrived, now_ns()) {
            if let Some(cl) = &mut can {
                let mut failed = 0;
                cl.commands(&c, io.known(), |bus, f| {
                    if ports[bus].send(f).is_err() {
                        failed += 1;
                    }
                });
                for _ in 0..failed {
                    cl.count(reject::BUS_ERROR);
                }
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
            stats.can_frames = cl.frames();
            stats.can_rejected = *cl.rejected();
        }
        stats.header.publish_time_ns = now_ns();
        publish(&stats_pub, stats)?;
        steady.cycle(frame.seq);
    }
    io.close_outages(now_ns());
    let mut s = *io.stats();
    if let Some(cl) = &can {
        s.can_frames = cl.frames();
        s.can_rejected = *cl.rejected();
    }
    tracing::info!(frames = s.frames, held = ?s.held, rejected = ?s.rejected, can_rejected = ?s.can_rejected, "sensor-io stopping");
    let mut json = sensor_io::RunStats::from(&s);
    json.gather_late = late.summary();
    json.answer = answer.summary();
    json.outages = io
        .outages()
        .iter()
        .map(|o| sensor_io::OutageStats {
            leg: o.leg,
            first_cycle: o.first_cycle,
            cycles: o.cycles,
            wall_ms: o.wall_ns as f64 / 1e6,
        })
        .collect();
    json.outages_dropped = io.outages_dropped();
    json.can_reopens = reopens;
    json.robot_time_s = io.robot_time_span_ns() as f64 * 1e-9;
    json.last_robot_seq = io.last_robot_seq();
    json.robot_missed_commands = io.robot_missed_commands();
    json.steady = steady.result().into();
    shell.write_stats("sensor-io", &json)?;
    shell.write_waits(&[("hexmesh/ctrl/leg/*/command", command_waits)])?;
    Ok(())
}

/// Reads every CAN port without blocking into the gatherer; a port that fails counts as a bus
/// error (the legs on it then miss their frames and are held).
fn read_ports(ports: &mut [CanPort], cl: &mut CanLegs) {
    for (b, p) in ports.iter_mut().enumerate() {
        if p.read(&mut |e| cl.on_event(b, e)).is_err() {
            cl.count(reject::BUS_ERROR);
        }
    }
}
