//! sensor-io: each state frame from the robot starts a cycle; it is published on
//! `robot/state`, then the six leg commands are gathered until all are in or the deadline
//! passes, and one command frame goes back. Waits only on the socket and the command event.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_config::ClockMode;
use hexmesh_mesh::{drain, now_ns, publish, wait, Shell, ShellArgs};
use hexmesh_protocol::{encode_command, COMMAND_FRAME_LEN, MAX_FRAME_LEN};
use ipc_types::{names, IoStats, LegCommand, Obstacles, RobotState, LEGS};
use sensor_io::{to_obstacles, to_robot_state, SensorIo};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

/// Cycles before allocations are counted (first-use set-up of sockets and shared memory).
const WARM_UP_CYCLES: u64 = 100;

#[derive(Parser)]
#[command(about = "hexmesh sensor-io: the robot's UDP link")]
struct Args {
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
    let mut buf = [0u8; MAX_FRAME_LEN + 1];
    let mut out = [0u8; COMMAND_FRAME_LEN];
    let mut steady = alloc_count::SteadyState::new(WARM_UP_CYCLES);
    shell.ready();
    tracing::info!(bind = %cfg.bind, %robot, ?deadline, "sensor-io running");

    while !shell.stopping() {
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
        let Some(frame) = frame else {
            continue;
        };
        let start = Instant::now();
        // leftovers from earlier cycles are late
        for s in &commands {
            drain(s, |c| io.on_command(c));
        }
        publish(&state_pub, to_robot_state(&frame, now_ns()))?;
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
            encode_command(&c, &mut out);
            let _ = sock.send_to(&out, robot);
        }
        let mut stats = *io.stats();
        stats.header.publish_time_ns = now_ns();
        publish(&stats_pub, stats)?;
        steady.cycle(frame.seq);
    }
    let s = io.stats();
    tracing::info!(frames = s.frames, held = ?s.held, rejected = ?s.rejected, "sensor-io stopping");
    let mut json = IoStatsJson::from(s);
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
            steady_cycles: 0,
            steady_allocations: 0,
            steady_iceoryx2_loan_allocations: 0,
        }
    }
}
