//! `hexsim`: the plant behind the robot's UDP protocol. Realtime: one step per 1 ms of wall
//! clock, a command that is not in by the next tick is a counted miss. Lockstep: the next step
//! waits for the command answering the last frame, or a timeout counted as a miss.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_config::{ClockMode, Launch};
use hexmesh_protocol::{decode, encode_state, Frame, MAX_FRAME_LEN, STATE_FRAME_LEN};
use hexmesh_robot::RobotModel;
use hexsim::{Plant, CYCLE_NS};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The robot counts as standing once its torso bottom is this far off the ground, m.
const STOOD_UP_CLEARANCE_M: f64 = 0.15;

#[derive(Parser)]
#[command(about = "HIL plant for hexmesh: a simulated hexapod behind the robot's UDP protocol")]
struct Args {
    #[arg(long, env = "HEXMESH_LAUNCH", default_value = "launch.toml")]
    launch: PathBuf,
    #[arg(long, env = "HEXMESH_CLOCK")]
    clock: Option<ClockMode>,
    #[arg(long, env = "HEXMESH_SEED")]
    seed: Option<u64>,
    #[arg(long, env = "HEXMESH_DURATION_S")]
    duration_s: Option<f64>,
    /// Where to write the run's statistics as JSON at exit.
    #[arg(long, env = "HEXMESH_RUN_DIR")]
    run_dir: Option<PathBuf>,
}

#[derive(serde::Serialize, Default)]
struct Stats {
    clock: String,
    cycles: u64,
    missed_commands: u64,
    late_commands: u64,
    /// Realtime cycles the plant itself started late by more than 2 ms (host load).
    overruns: u64,
    /// The first cycles whose command was missed.
    first_misses: Vec<u64>,
    latency_ns: Percentiles,
    wall_s: f64,
    robot_s: f64,
    start: [f64; 3],
    end: [f64; 3],
    distance_m: f64,
    stood_up: bool,
    max_tilt_deg: f64,
    min_clearance_m: f64,
    mean_height_m: f64,
    /// CPU seconds of this process.
    cpu_s: f64,
}

#[derive(serde::Serialize, Default)]
struct Percentiles {
    count: usize,
    p50: u64,
    p99: u64,
    p999: u64,
    max: u64,
}

fn percentiles(v: &mut [u64]) -> Percentiles {
    v.sort_unstable();
    let at = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    Percentiles {
        count: v.len(),
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: v.last().copied().unwrap_or(0),
    }
}

/// Lateness of the plant's own tick after which it re-anchors its schedule, ns.
const OVERRUN_NS: u64 = 2 * CYCLE_NS;

fn mono_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

fn sleep_until(ns: u64) {
    let t = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as _,
    };
    // SAFETY: plain syscall on a valid timespec; EINTR is retried.
    while unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &t,
            std::ptr::null_mut(),
        )
    } == libc::EINTR
    {}
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let args = Args::parse();
    let launch = Launch::load(&args.launch)?;
    let cfg = launch
        .file
        .plant
        .clone()
        .context("the launch file has no [plant] section")?;
    let robot = RobotModel::load(&launch.robot_path)?;
    let clock = args.clock.unwrap_or(launch.file.mesh.clock);
    let seed = args.seed.unwrap_or(launch.file.mesh.seed);
    let duration = args.duration_s.unwrap_or(launch.file.mesh.duration_s);
    let cycles = if duration > 0.0 {
        (duration * 1000.0).round() as u64
    } else {
        u64::MAX
    };

    let sock = UdpSocket::bind(&cfg.bind).with_context(|| format!("binding {}", cfg.bind))?;
    sock.connect(&cfg.host)
        .with_context(|| format!("connecting to {}", cfg.host))?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))?;
    // SAFETY: prctl with an integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) };

    let mut plant = Plant::new(cfg.clone(), robot, seed);
    let mut latencies: Vec<u64> = Vec::with_capacity(cycles.min(10_000_000) as usize);
    let mut stats = Stats {
        clock: format!("{clock:?}").to_lowercase(),
        min_clearance_m: f64::INFINITY,
        ..Default::default()
    };
    let start_truth = plant.truth();
    stats.start = start_truth.position;
    let mut height_sum = 0.0;
    let mut height_n = 0u64;
    let mut out = [0u8; STATE_FRAME_LEN];
    let mut inb = [0u8; MAX_FRAME_LEN + 1];
    let lockstep_timeout_ns = cfg.lockstep_timeout_ms * 1_000_000;
    println!("hexmesh:ready");
    tracing::info!(?clock, seed, cycles, "plant running");

    let wall0 = Instant::now();
    let mut frame = plant.sense();
    encode_state(&frame, &mut out);
    let _ = sock.send(&out);
    let mut sent = mono_ns();
    // realtime schedule: state frame n goes out at `tick`; its command is due by `tick + 1 ms`
    let mut tick = sent;
    let mut n: u64 = 0;
    let mut nonblocking = false;
    while n < cycles && !stop.load(Ordering::Relaxed) {
        let due = tick + CYCLE_NS;
        let deadline = match clock {
            ClockMode::Realtime => due,
            ClockMode::Lockstep => sent + lockstep_timeout_ns,
        };
        let mut answered = false;
        loop {
            let now = mono_ns();
            // past the deadline, take only what is already queued (the plant itself may be late)
            let wait = deadline.saturating_sub(now);
            if (wait < 2_000) != nonblocking {
                nonblocking = !nonblocking;
                sock.set_nonblocking(nonblocking)?;
            }
            if !nonblocking {
                sock.set_read_timeout(Some(Duration::from_nanos(wait)))?;
            }
            match sock.recv(&mut inb) {
                Ok(len) => match decode(&inb[..len]) {
                    Ok(Frame::Command(c)) if c.seq == frame.seq => {
                        latencies.push(mono_ns() - sent);
                        plant.apply(&c);
                        answered = true;
                        break;
                    }
                    Ok(Frame::Command(c)) if c.seq < frame.seq => stats.late_commands += 1,
                    _ => {}
                },
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {} // host not up yet
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if wait < 2_000 {
                        break;
                    }
                }
                Err(e) => return Err(e.into()),
            }
        }
        if !answered {
            stats.missed_commands += 1;
            if stats.first_misses.len() < 32 {
                stats.first_misses.push(n);
            }
        }
        if clock == ClockMode::Realtime {
            let now = mono_ns();
            if now > due + OVERRUN_NS {
                // the plant itself was descheduled: count it and re-anchor instead of bursting
                stats.overruns += 1;
                tick = now;
            } else {
                sleep_until(due);
                tick = due;
            }
        }
        frame = plant.step();
        frame.missed_commands = stats.missed_commands as u32;
        encode_state(&frame, &mut out);
        let _ = sock.send(&out);
        sent = mono_ns();
        n += 1;

        let t = plant.truth();
        if !stats.stood_up
            && t.torso_clearance > STOOD_UP_CLEARANCE_M
            && t.torso_ground_force.abs() < 1.0
        {
            stats.stood_up = true;
        }
        if stats.stood_up {
            let tilt = (t.rpy[0].cos() * t.rpy[1].cos())
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            stats.max_tilt_deg = stats.max_tilt_deg.max(tilt);
            stats.min_clearance_m = stats.min_clearance_m.min(t.torso_clearance);
            height_sum += t.position[2];
            height_n += 1;
        }
    }
    let end = plant.truth();
    stats.cycles = n;
    stats.wall_s = wall0.elapsed().as_secs_f64();
    stats.robot_s = n as f64 * 1e-3;
    stats.end = end.position;
    stats.distance_m = end.position[0] - stats.start[0];
    stats.mean_height_m = if height_n > 0 {
        height_sum / height_n as f64
    } else {
        0.0
    };
    if !stats.min_clearance_m.is_finite() {
        stats.min_clearance_m = end.torso_clearance;
    }
    stats.latency_ns = percentiles(&mut latencies);
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid out-pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    stats.cpu_s = u.ru_utime.tv_sec as f64
        + u.ru_utime.tv_usec as f64 * 1e-6
        + u.ru_stime.tv_sec as f64
        + u.ru_stime.tv_usec as f64 * 1e-6;
    tracing::info!(
        cycles = n,
        missed = stats.missed_commands,
        distance = stats.distance_m,
        "plant done"
    );
    if let Some(dir) = args.run_dir {
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("plant.json"), serde_json::to_vec_pretty(&stats)?)?;
    }
    Ok(())
}
