//! `hexsim`: the plant behind the robot's UDP protocol. Realtime: one step per cycle
//! (`mesh.cycle_us`) of wall clock, a command that is not in by the next tick is a counted miss. Lockstep: the next step
//! waits for the command answering the last frame, or a timeout counted as a miss. Obstacle
//! frames go out at the vision rate; the ground truth is published on iceoryx2 every cycle.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_can::port::{CanPort, Role};
use hexmesh_can::robot::RobotCan;
use hexmesh_config::ClockMode;
use hexmesh_mesh::{now_ns, poll_until, publish, Shell, ShellArgs};
use hexmesh_protocol::{
    decode, encode_obstacles, encode_state, Frame, MAX_FRAME_LEN, OBSTACLES_FRAME_LEN,
    STATE_FRAME_LEN,
};
use hexsim::can::PlantCan;
use hexsim::setup::Setup;
use hexsim::stats::{process_cpu_s, process_wakeups};
use ipc_types::{names, GroundTruth};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "HIL plant for hexmesh: a simulated hexapod behind the robot's UDP protocol")]
struct Args {
    #[command(flatten)]
    shell: ShellArgs,
    #[arg(long, env = "HEXMESH_DURATION_S")]
    duration_s: Option<f64>,
    /// Terrain file (overrides the launch file's `plant.terrain`).
    #[arg(long, env = "HEXMESH_TERRAIN")]
    terrain: Option<std::path::PathBuf>,
}

/// `SIOCGSTAMPNS` of linux/sockios.h (the libc crate does not name it for Linux): the
/// arrival time of the last datagram read. Its first call turns the stamping on (and finds
/// no datagram yet); `SO_TIMESTAMPNS` would instead move the stamp into a control message.
const SIOCGSTAMPNS: libc::c_ulong = 0x8907;

/// Has the kernel stamp every datagram of `fd` as it arrives.
fn stamp_arrivals(fd: i32) {
    let _ = rx_stamp(fd);
}

/// When the last datagram read from `fd` arrived, as host monotonic ns (the kernel stamps
/// CLOCK_REALTIME; the offset to CLOCK_MONOTONIC is read now).
fn rx_stamp(fd: i32) -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: SIOCGSTAMPNS writes one timespec.
    if unsafe { libc::ioctl(fd, SIOCGSTAMPNS as _, &mut ts) } != 0 {
        return None;
    }
    let mut rt = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut rt) };
    let ns = |t: libc::timespec| t.tv_sec as i128 * 1_000_000_000 + t.tv_nsec as i128;
    let age = ns(rt) - ns(ts);
    (age >= 0).then(|| now_ns().saturating_sub(age as u64))
}

/// The truth sample stamped with the host clock.
fn stamped(mut t: GroundTruth) -> GroundTruth {
    t.header.publish_time_ns = now_ns();
    t
}

/// The plant's end of the robot link: its UDP socket and, with legs on CAN, the adapter's
/// end of each bus.
struct Link {
    sock: std::net::UdpSocket,
    fd: i32,
    can: Option<PlantCan>,
    can_fds: Vec<i32>,
    clock: ClockMode,
    out: [u8; STATE_FRAME_LEN],
    inb: [u8; MAX_FRAME_LEN + 1],
    obstacles_out: [u8; OBSTACLES_FRAME_LEN],
}

impl Link {
    /// Binds `plant.bind` (or takes the launcher's socket), connects to `plant.host`, opens
    /// the robot's end of every CAN bus.
    fn open(shell: &Shell, cfg: &hexmesh_config::PlantConfig) -> Result<Self> {
        let launch = &shell.launch;
        let (sock, stale) =
            hexmesh_mesh::udp_socket(&cfg.bind).with_context(|| format!("binding {}", cfg.bind))?;
        if stale > 0 {
            tracing::info!(stale, "dropped the commands queued before this start");
        }
        sock.connect(&cfg.host)
            .with_context(|| format!("connecting to {}", cfg.host))?;
        let can = match &launch.file.can {
            Some(c) => {
                let dbc = launch.dbc_path.clone().context("[can] without a dbc")?;
                let map = RobotCan::load(&dbc)?;
                let mut ports = Vec::new();
                for b in &c.bus {
                    let spec = b.robot.as_deref().with_context(|| {
                        format!("[[can.bus]] {}: no `robot` end for the plant", b.name)
                    })?;
                    ports.push(CanPort::open(spec, Role::Device, Duration::from_secs(5))?);
                }
                Some(PlantCan::new(map, ports, c.leg_buses()))
            }
            None => None,
        };
        let fd = std::os::fd::AsRawFd::as_raw_fd(&sock);
        Ok(Link {
            can_fds: can.as_ref().map(|c| c.fds()).unwrap_or_default(),
            sock,
            fd,
            can,
            clock: shell.clock,
            out: [0; STATE_FRAME_LEN],
            inb: [0; MAX_FRAME_LEN + 1],
            obstacles_out: [0; OBSTACLES_FRAME_LEN],
        })
    }

    /// Waits up to 5 s for sensor-io to open each CAN adapter's channel (it opened its end
    /// first).
    fn wait_for_can(&mut self, stopping: impl Fn() -> bool) -> Result<()> {
        if let Some(c) = &mut self.can {
            let t0 = Instant::now();
            while !c.all_open() && t0.elapsed() < Duration::from_secs(5) && !stopping() {
                c.read();
                poll_until(&self.can_fds, now_ns() + 10_000_000)?;
            }
        }
        Ok(())
    }

    /// Sends state frame `frame`, the CAN legs' sensors on their buses first.
    fn send_state(&mut self, frame: &hexmesh_protocol::StateFrame) {
        let mut udp_frame = *frame;
        if let Some(c) = &mut self.can {
            c.read();
            c.send_sensors(&mut udp_frame);
        }
        encode_state(&udp_frame, &mut self.out);
        let _ = self.sock.send(&self.out);
    }

    fn send_obstacles(&mut self, o: &hexmesh_protocol::ObstacleFrame) {
        encode_obstacles(o, &mut self.obstacles_out);
        let _ = self.sock.send(&self.obstacles_out);
    }

    /// The command answering state frame `seq` (sent at `sent`), taken until `deadline`
    /// (past it, only what was queued) and applied with the CAN legs' valve commands; false
    /// when none came.
    fn take_command(
        &mut self,
        seq: u64,
        sent: u64,
        deadline: u64,
        plant: &mut hexsim::Plant,
        meter: &mut hexsim::stats::Meter,
        stopping: impl Fn() -> bool,
    ) -> Result<bool> {
        loop {
            match self.sock.recv(&mut self.inb) {
                Ok(len) => match decode(&self.inb[..len]) {
                    Ok(Frame::Command(mut c)) if c.seq == seq => {
                        if let Some(pc) = &mut self.can {
                            // the CAN legs' valve commands were sent before the UDP frame
                            loop {
                                pc.read();
                                let now = now_ns();
                                if !pc.waiting(c.seq) || now >= deadline {
                                    break;
                                }
                                poll_until(&self.can_fds, deadline)?;
                            }
                            pc.apply(&mut c);
                        }
                        let arrived = match self.clock {
                            ClockMode::Realtime => rx_stamp(self.fd).unwrap_or_else(now_ns),
                            ClockMode::Lockstep => now_ns(),
                        };
                        meter.answered(arrived.saturating_sub(sent));
                        plant.apply(&c);
                        return Ok(true);
                    }
                    Ok(Frame::Command(c)) if c.seq < seq => meter.stats_mut().late_commands += 1,
                    _ => {}
                },
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {} // host not up yet
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    // past the deadline, take only what was already queued
                    if now_ns() >= deadline || stopping() {
                        return Ok(false);
                    }
                    poll_until(&[self.fd], deadline)?;
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let shell = Shell::open(&args.shell, "hexsim")?;
    let launch = &shell.launch;
    let (clock, seed) = (shell.clock, shell.seed);
    let duration = args.duration_s.unwrap_or(launch.file.mesh.duration_s);
    let cycles = match &launch.file.plant {
        Some(_) if duration > 0.0 => launch.file.mesh.cycle().cycles(duration),
        _ => u64::MAX,
    };
    let Setup {
        cfg,
        mut plant,
        mut meter,
        terrain_path,
        vision_period,
        ..
    } = Setup::of(launch, args.terrain.as_deref(), seed, clock, cycles)?;
    let mut link = Link::open(&shell, &cfg)?;
    let truth_pub = shell.publisher::<GroundTruth>(names::TRUTH)?;
    // SAFETY: prctl with an integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) };
    let lockstep_timeout_ns = cfg.lockstep_timeout_ms * 1_000_000;
    // lateness of its own tick after which the plant re-anchors its schedule
    let overrun_ns = 2 * plant.cycle().ns();
    shell.ready();
    tracing::info!(?clock, seed, cycles, terrain = %terrain_path.display(), "plant running");

    let wall0 = Instant::now();
    let mut frame = plant.sense();
    link.wait_for_can(|| shell.stopping())?;
    link.send_state(&frame);
    let mut sent = now_ns();
    // realtime schedule: state frame n goes out at `tick`; its command is due a cycle later
    let mut tick = sent;
    let mut n: u64 = 0;
    // every wait ends at an absolute deadline with ppoll (an hrtimer): a socket timeout would
    // be rounded up to the kernel tick (a 700 us SO_RCVTIMEO blocked 8-12 ms here)
    link.sock.set_nonblocking(true)?;
    stamp_arrivals(link.fd);
    while n < cycles && !shell.stopping() {
        let due = tick + plant.cycle().ns();
        let deadline = match clock {
            ClockMode::Realtime => due,
            ClockMode::Lockstep => sent + lockstep_timeout_ns,
        };
        if clock == ClockMode::Realtime {
            // the command is due by the tick: sleep until then and take what arrived (one
            // wake-up a cycle, not two); its arrival time is the kernel's receive stamp
            hexmesh_mesh::sleep_until(due);
        }
        let answered =
            link.take_command(frame.seq, sent, deadline, &mut plant, &mut meter, || {
                shell.stopping()
            })?;
        if !answered {
            meter.missed(n);
        }
        if clock == ClockMode::Realtime {
            let now = now_ns();
            if now > due + overrun_ns {
                // the plant itself was descheduled: count it and re-anchor instead of bursting
                meter.stats_mut().overruns += 1;
                tick = now;
            } else {
                hexmesh_mesh::sleep_until(due);
                tick = due;
            }
        }
        if n == 0 {
            // the truth of cycle 0, once the mesh has answered its first frame
            publish(&truth_pub, stamped(plant.truth()))?;
        }
        frame = plant.step();
        frame.missed_commands = meter.stats_mut().missed_commands as u32;
        if frame.seq % vision_period == 0 {
            link.send_obstacles(&plant.detect());
            meter.stats_mut().obstacle_frames += 1;
        }
        link.send_state(&frame);
        sent = now_ns();
        n += 1;

        let t = plant.truth();
        publish(&truth_pub, stamped(t))?;
        meter.observe(&t);
    }
    let mut stats = meter.finish(&plant, n);
    stats.can = link.can.map(|c| c.stats);
    stats.wall_s = wall0.elapsed().as_secs_f64();
    stats.cpu_s = process_cpu_s();
    stats.wakeups = process_wakeups();
    tracing::info!(
        cycles = n,
        missed = stats.missed_commands,
        distance = stats.distance_m,
        "plant done"
    );
    shell.write_stats("plant", &stats)?;
    Ok(())
}
