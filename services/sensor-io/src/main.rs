//! sensor-io: each state frame from the robot starts a cycle; it is published on
//! `robot/state`, then the six leg commands are gathered until all are in or the deadline
//! passes, and one command frame goes back. Waits only on the socket and the command event.
//! Legs on CAN: their frames of the cycle are gathered (waiting on the CAN ports) before the
//! state goes out, and their valve commands go out on their bus before the UDP command frame.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_can::port::{poll_readable, CanPort, Role};
use hexmesh_can::reject;
use hexmesh_can::robot::RobotCan;
use hexmesh_config::ClockMode;
use hexmesh_mesh::{drain, now_ns, publish, wait, Shell, ShellArgs};
use hexmesh_protocol::{encode_command, COMMAND_FRAME_LEN, MAX_FRAME_LEN};
use hexmesh_robot::RobotModel;
use ipc_types::{names, IoStats, LegCommand, Obstacles, RobotState, LEGS};
use sensor_io::can::CanLegs;
use sensor_io::{to_obstacles, to_robot_state, SensorIo};
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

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

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "sensor-io")?;
    let cfg = shell.launch.file.sensor_io.clone();
    let robot: SocketAddr = cfg.robot.parse()?;
    let sock = UdpSocket::bind(&cfg.bind).with_context(|| format!("binding {}", cfg.bind))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;

    let state_pub = shell.publisher::<RobotState>(names::ROBOT_STATE)?;
    let stats_pub = shell.publisher::<IoStats>(names::IO_STATS)?;
    let obstacles_pub = shell.publisher::<Obstacles>(names::OBSTACLES)?;
    let state_ev = shell.notifier(names::EV_STATE)?;
    let command_ev = shell.listener(names::EV_COMMAND)?;
    let commands = names::LEG_COMMAND
        .iter()
        .map(|n| shell.subscriber::<LegCommand>(n, 8))
        .collect::<Result<Vec<_>>>()?;
    let deadline = match shell.clock {
        ClockMode::Realtime => Duration::from_micros(cfg.deadline_us),
        ClockMode::Lockstep => Duration::from_millis(cfg.lockstep_deadline_ms),
    };
    let mut io = SensorIo::new(robot);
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
    let (gather, status_poll) = match (&can_cfg, shell.clock) {
        (Some(c), ClockMode::Realtime) => {
            (Duration::from_micros(c.gather_us), c.status_poll_cycles)
        }
        (Some(c), ClockMode::Lockstep) => (
            Duration::from_millis(c.lockstep_gather_ms),
            c.status_poll_cycles,
        ),
        (None, _) => (Duration::ZERO, 0),
    };
    let mut buf = [0u8; MAX_FRAME_LEN + 1];
    let mut out = [0u8; COMMAND_FRAME_LEN];
    let mut steady = alloc_count::SteadyState::new(WARM_UP_CYCLES);
    shell.ready();
    tracing::info!(bind = %cfg.bind, %robot, ?deadline, "sensor-io running");

    while !shell.stopping() {
        if let Some(cl) = &mut can {
            // service the CAN ports until a datagram is in
            read_ports(&mut ports, cl);
            let ready = poll_readable(&all_fds, Duration::from_millis(100))?;
            if ready & 1 == 0 {
                continue;
            }
        }
        let (len, peer) = match sock.recv_from(&mut buf) {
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
        let frame = io.on_datagram(&buf[..len], peer);
        if let Some(o) = io.take_obstacles() {
            publish(&obstacles_pub, to_obstacles(&o, now_ns()))?;
        }
        let Some(mut frame) = frame else {
            continue;
        };
        let start = Instant::now();
        let mut can_faults = 0;
        if let Some(cl) = &mut can {
            loop {
                read_ports(&mut ports, cl);
                let waited = start.elapsed();
                if !cl.waiting(frame.seq) || waited >= gather || shell.stopping() {
                    break;
                }
                poll_readable(&can_fds, gather - waited)?;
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
        let mut state = to_robot_state(&frame, now_ns());
        if let Some(cl) = &can {
            state.can_faults = can_faults;
            state.can_errors = cl.errors().min(u32::MAX as u64) as u32;
        }
        publish(&state_pub, state)?;
        state_ev
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
        loop {
            for s in &commands {
                drain(s, |c| io.on_command(c));
            }
            let waited = start.elapsed();
            if io.complete() || waited >= deadline || shell.stopping() {
                break;
            }
            wait(&command_ev, deadline - waited);
        }
        if let Some(c) = io.finish_cycle(start.elapsed().as_nanos() as u64) {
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
    let mut s = *io.stats();
    if let Some(cl) = &can {
        s.can_frames = cl.frames();
        s.can_rejected = *cl.rejected();
    }
    tracing::info!(frames = s.frames, held = ?s.held, rejected = ?s.rejected, can_rejected = ?s.can_rejected, "sensor-io stopping");
    let mut json = IoStatsJson::from(&s);
    let r = steady.result();
    (
        json.steady_cycles,
        json.steady_allocations,
        json.steady_iceoryx2_loan_allocations,
    ) = (r.cycles, r.own, r.excluded);
    shell.write_stats("sensor-io", &json)?;
    Ok(())
}

#[derive(serde::Serialize)]
struct IoStatsJson {
    frames: u64,
    commands_sent: u64,
    rejected: std::collections::BTreeMap<&'static str, u64>,
    held: [u64; LEGS],
    late: [u64; LEGS],
    bad_commands: [u64; LEGS],
    seq_gaps: u64,
    obstacle_frames: u64,
    can_frames: u64,
    can_rejected: std::collections::BTreeMap<&'static str, u64>,
    /// Cycles and heap allocations of the loop after its warm-up (proof of no allocation).
    steady_cycles: u64,
    steady_allocations: usize,
    steady_iceoryx2_loan_allocations: usize,
}

impl From<&IoStats> for IoStatsJson {
    fn from(s: &IoStats) -> Self {
        IoStatsJson {
            frames: s.frames,
            commands_sent: s.commands_sent,
            rejected: ipc_types::reject::NAMES
                .iter()
                .copied()
                .zip(s.rejected)
                .collect(),
            held: s.held,
            late: s.late,
            bad_commands: s.bad_commands,
            seq_gaps: s.seq_gaps,
            obstacle_frames: s.obstacle_frames,
            can_frames: s.can_frames,
            can_rejected: reject::NAMES.iter().copied().zip(s.can_rejected).collect(),
            steady_cycles: 0,
            steady_allocations: 0,
            steady_iceoryx2_loan_allocations: 0,
        }
    }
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
