//! hexmesh-fanout: the mesh's fan-out and fan-in without its work, the same over two
//! transports, for `hexmesh bench --peers`. A hub publishes a state of the mesh's size
//! (`RobotState`, 624 B) every cycle to six workers and two consumers; each worker answers with
//! a command of the mesh's size (`LegCommand`, 168 B); the hub gathers the six until its
//! deadline. Nine processes, as the mesh's sensor-io, six leg workers, estimator and planner.
//!
//! - `iox2`: the mesh's own pattern ([`hexmesh_mesh`]): pub/sub, one state event every
//!   subscriber waits on, one command service per worker, the gather word so that the hub is
//!   woken once per cycle.
//! - `zenoh`: Zenoh 1.9 publish/subscribe (the transport of dora-rs and ROS 2's rmw_zenoh),
//!   peers over TCP on loopback, each connected to the hub's endpoint, its low-latency
//!   transport, express (unbatched) puts; the subscribers' callbacks run on Zenoh's own threads, the hub's counts the commands
//!   and unparks the hub's thread on the sixth.
//!
//! `run` starts the eight others, warms up, measures, and prints one JSON line.

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use hexmesh_config::{ClockMode, ServicesSection};
use hexmesh_mesh::gather::Gather;
use hexmesh_mesh::{now_ns, Histogram};
use ipc_types::{LegCommand, RobotState, LEGS};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The state a hub sends last: workers and consumers stop on it.
const STOP: u64 = u64::MAX;
/// Cycles before the measurement: every connection made, every thread warm.
const WARM_UP: u64 = 500;
const CONSUMERS: usize = 2;
const STATE_BYTES: usize = std::mem::size_of::<RobotState>();
const COMMAND_BYTES: usize = std::mem::size_of::<LegCommand>();

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Transport {
    Iox2,
    Zenoh,
}

#[derive(Parser)]
#[command(about = "The mesh's fan-out and fan-in over iceoryx2 or Zenoh, without its work")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The hub: starts six workers and two consumers, runs, prints one JSON line.
    Run {
        #[arg(long, value_enum)]
        transport: Transport,
        /// Measured time, s (after the warm-up).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long, default_value_t = 1000)]
        hz: u32,
        /// The gather's deadline after the state is published, us (the mesh's 800).
        #[arg(long, default_value_t = 800)]
        deadline_us: u64,
        /// iceoryx2 domain, or the Zenoh TCP port on 127.0.0.1.
        #[arg(long)]
        target: String,
    },
    /// One of the six: answers every state with a command.
    Worker(Peer),
    /// Takes every state and does nothing with it (the estimator's and planner's place).
    Consumer(Peer),
}

/// A process the hub starts.
#[derive(clap::Args)]
struct Peer {
    #[arg(long, value_enum)]
    transport: Transport,
    #[arg(long)]
    target: String,
    #[arg(long)]
    index: usize,
}

fn main() -> Result<()> {
    hexmesh_mesh::precise_timers();
    match Cli::parse().cmd {
        Cmd::Run {
            transport,
            seconds,
            hz,
            deadline_us,
            target,
        } => {
            if !(seconds > 0.0 && seconds <= 3600.0 && (1..=10_000).contains(&hz)) {
                bail!("--seconds must be in (0, 3600] and --hz in 1..=10000");
            }
            let period = 1_000_000_000 / hz as u64;
            if deadline_us * 1000 >= period {
                bail!(
                    "--deadline-us must end inside the cycle ({} us)",
                    period / 1000
                );
            }
            let out = hub(transport, &target, seconds, period, deadline_us * 1000)?;
            println!("{out}");
        }
        Cmd::Worker(p) => match p.transport {
            Transport::Iox2 => iox2::worker(&p.target, p.index)?,
            Transport::Zenoh => zen::worker(&p.target, p.index)?,
        },
        Cmd::Consumer(p) => match p.transport {
            Transport::Iox2 => iox2::consumer(&p.target, p.index)?,
            Transport::Zenoh => zen::consumer(&p.target, p.index)?,
        },
    }
    Ok(())
}

/// One side of the hub's cycle, whatever the transport.
trait HubPorts {
    /// Publishes the state of `seq` (the gather opened for it first).
    fn send(&mut self, seq: u64) -> Result<()>;
    /// Waits until the six commands of `seq` are in or `deadline_ns` passes; how many came.
    fn gather(&mut self, seq: u64, deadline_ns: u64) -> usize;
    /// Commands of measured cycles (from `WARM_UP` on) that came after their cycle's gather.
    fn late(&self) -> u64;
    /// After the last cycle `last`: waits `ns` for its late commands.
    fn settle(&mut self, last: u64, ns: u64);
}

/// The six workers and the consumers, each started and ready (its first line).
fn start_peers(
    exe: &std::path::Path,
    name: &str,
    target: &str,
) -> Result<Vec<(&'static str, Child)>> {
    let mut children = Vec::new();
    let spawn = |role: &str, i: usize| -> Result<Child> {
        Command::new(exe)
            .args([role, "--transport", name, "--target", target])
            .args(["--index", &i.to_string()])
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {role} {i}"))
    };
    for i in 0..LEGS {
        children.push(("worker", spawn("worker", i)?));
    }
    for i in 0..CONSUMERS {
        children.push(("consumer", spawn("consumer", i)?));
    }
    for (role, c) in &mut children {
        let mut line = String::new();
        let out = c.stdout.take().context("child stdout")?;
        BufReader::new(out).read_line(&mut line)?;
        if line.trim() != "ready" {
            bail!("a {role} did not start: {line:?}");
        }
    }
    Ok(children)
}

fn hub(t: Transport, target: &str, seconds: f64, period: u64, deadline: u64) -> Result<String> {
    let mut ports: Box<dyn HubPorts> = match t {
        Transport::Iox2 => Box::new(iox2::Hub::open(target)?),
        Transport::Zenoh => Box::new(zen::Hub::open(target)?),
    };
    let exe = std::env::current_exe()?;
    let name = match t {
        Transport::Iox2 => "iox2",
        Transport::Zenoh => "zenoh",
    };
    let children = start_peers(&exe, name, target)?;
    let pids: Vec<(&str, i32)> = children.iter().map(|(r, c)| (*r, c.id() as i32)).collect();
    let me = std::process::id() as i32;

    let measured = (seconds * 1e9 / period as f64).round() as u64;
    let mut hist = Histogram::default();
    let (mut misses, mut short) = (0u64, 0u64);
    let mut tick = now_ns() + period;
    let mut before = None;
    for seq in 0..WARM_UP + measured {
        if seq == WARM_UP {
            before = Some(usage(me, &pids));
        }
        hexmesh_mesh::sleep_until(tick);
        ports.send(seq)?;
        let t0 = now_ns();
        let got = ports.gather(seq, t0 + deadline);
        if seq >= WARM_UP {
            // every complete gather's time; a miss is one not complete by the deadline
            let took = now_ns() - t0;
            if got == LEGS {
                hist.add(took);
            }
            if got < LEGS || took > deadline {
                misses += 1;
                short += (LEGS - got) as u64;
            }
        }
        tick += period;
        let now = now_ns();
        if now > tick + period {
            tick = now; // descheduled: re-anchor rather than burst
        }
    }
    let after = usage(me, &pids);
    ports.settle(WARM_UP + measured - 1, 200_000_000);
    let late = ports.late();
    ports.send(STOP)?;
    for (role, mut c) in children {
        let status = c.wait()?;
        if !status.success() {
            bail!("a {role} failed: {status}");
        }
    }
    let before = before.context("no measured cycle")?;
    let per_s = |role: &str| -> f64 {
        after
            .iter()
            .zip(&before)
            .filter(|(a, _)| a.0 == role)
            .map(|(a, b)| a.1 - b.1)
            .sum::<f64>()
            / seconds
            * 1000.0
    };
    let wakeups = |role: &str| -> f64 {
        after
            .iter()
            .zip(&before)
            .filter(|(a, _)| a.0 == role)
            .map(|(a, b)| (a.2 - b.2) as f64)
            .sum::<f64>()
            / measured as f64
    };
    let q = |x: f64| hist.quantile_us(x);
    Ok(serde_json::json!({
        "transport": name,
        "hz": 1_000_000_000 / period,
        "cycles": measured,
        "misses": misses,
        "missing_commands": short,
        // the missing ones that came after their deadline; the rest never came
        "late_commands": late,
        "lost_commands": short.saturating_sub(late),
        "gather_us": {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": q(1.0)},
        "cpu_ms_per_s": {
            "hub": per_s("hub"),
            "workers": per_s("worker"),
            "consumers": per_s("consumer"),
            "all": per_s("hub") + per_s("worker") + per_s("consumer"),
        },
        "wakeups_per_cycle": {
            "hub": wakeups("hub"),
            "workers": wakeups("worker"),
            "consumers": wakeups("consumer"),
            "all": wakeups("hub") + wakeups("worker") + wakeups("consumer"),
        },
    })
    .to_string())
}

/// Per process (role, CPU s, voluntary context switches of all its threads).
fn usage(me: i32, pids: &[(&'static str, i32)]) -> Vec<(&'static str, f64, u64)> {
    std::iter::once(("hub", me))
        .chain(pids.iter().copied())
        .map(|(role, pid)| (role, cpu_s(pid), switches(pid)))
        .collect()
}

fn cpu_s(pid: i32) -> f64 {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    // fields after the command's closing parenthesis: utime and stime are 12 and 13
    let rest = s.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // SAFETY: sysconf with a valid name.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz
}

fn switches(pid: i32) -> u64 {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return 0;
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("status")).ok())
        .filter_map(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
                .and_then(|v| v.trim().parse::<u64>().ok())
        })
        .sum()
}

fn ready() {
    println!("ready");
}

/// The mesh's pattern on iceoryx2.
mod iox2 {
    use super::*;
    use hexmesh_mesh::{
        create_node, domain_config, drain, open_event, publish, wait_until, Listen, Notify, Pub,
        Sub,
    };
    use iceoryx2::prelude::*;

    fn services() -> ServicesSection {
        ServicesSection {
            max_subscribers: 12,
            max_publishers: 2,
            max_nodes: 24,
            subscriber_max_buffer_size: 16,
            max_listeners: 16,
            max_notifiers: 8,
        }
    }

    fn err(e: impl std::fmt::Debug) -> anyhow::Error {
        anyhow!("{e:?}")
    }

    fn command_name(i: usize) -> String {
        format!("fanout/cmd/{i}")
    }

    pub struct Hub {
        _node: Node<ipc::Service>,
        state: Pub<RobotState>,
        state_ev: Notify,
        commands: Vec<Sub<LegCommand>>,
        cmd_ev: Listen,
        gather: Gather,
        domain: String,
        late: u64,
    }

    impl Hub {
        pub fn open(domain: &str) -> Result<Self> {
            set_log_level(LogLevel::Error);
            let cfg = domain_config(domain)?;
            let node = create_node("fanout-hub", &cfg)?;
            let s = services();
            let state = hexmesh_mesh::publisher(&node, "fanout/state", &s, ClockMode::Realtime)?;
            let state_ev = open_event(&node, "fanout/state", &s)?
                .notifier_builder()
                .create()
                .map_err(err)?;
            let commands = (0..LEGS)
                .map(|i| {
                    hexmesh_mesh::open_pubsub::<LegCommand>(
                        &node,
                        &command_name(i),
                        &s,
                        ClockMode::Realtime,
                    )?
                    .subscriber_builder()
                    .create()
                    .map_err(err)
                })
                .collect::<Result<_>>()?;
            let cmd_ev = open_event(&node, "fanout/cmd", &s)?
                .listener_builder()
                .create()
                .map_err(err)?;
            Ok(Hub {
                _node: node,
                state,
                state_ev,
                commands,
                cmd_ev,
                gather: Gather::open(&format!("fanout_{domain}"))?,
                domain: domain.to_string(),
                late: 0,
            })
        }
    }

    impl HubPorts for Hub {
        fn send(&mut self, seq: u64) -> Result<()> {
            self.gather.open_cycle(seq);
            let mut s = RobotState::default();
            s.header.seq = seq;
            publish(&self.state, s)?;
            self.state_ev.notify().map_err(err)?;
            Ok(())
        }

        fn gather(&mut self, seq: u64, deadline_ns: u64) -> usize {
            let (mut got, mut late) = (0, 0);
            loop {
                take(&self.commands, seq, &mut got, &mut late);
                if got >= LEGS || !wait_until(&self.cmd_ev, deadline_ns) {
                    take(&self.commands, seq, &mut got, &mut late);
                    self.late += late;
                    return got.min(LEGS);
                }
            }
        }

        fn late(&self) -> u64 {
            self.late
        }

        fn settle(&mut self, last: u64, ns: u64) {
            self.gather(last + 1, now_ns() + ns);
        }
    }

    /// Every command in: those of cycle `seq` into `got`, those of measured earlier cycles (late)
    /// into `late`.
    fn take(commands: &[Sub<LegCommand>], seq: u64, got: &mut usize, late: &mut u64) {
        for c in commands {
            drain(c, |v| {
                *got += usize::from(v.header.seq == seq);
                *late += u64::from(v.header.seq < seq && v.header.seq >= WARM_UP);
            });
        }
    }

    impl Drop for Hub {
        fn drop(&mut self) {
            Gather::remove(&format!("fanout_{}", self.domain));
        }
    }

    /// State subscriber and its event, for workers and consumers.
    fn state_input(node: &Node<ipc::Service>) -> Result<(Sub<RobotState>, Listen)> {
        let s = services();
        let sub =
            hexmesh_mesh::open_pubsub::<RobotState>(node, "fanout/state", &s, ClockMode::Realtime)?
                .subscriber_builder()
                .create()
                .map_err(err)?;
        let ev = open_event(node, "fanout/state", &s)?
            .listener_builder()
            .create()
            .map_err(err)?;
        Ok((sub, ev))
    }

    pub fn worker(domain: &str, index: usize) -> Result<()> {
        set_log_level(LogLevel::Error);
        let cfg = domain_config(domain)?;
        let node = create_node(&format!("fanout-worker-{index}"), &cfg)?;
        let s = services();
        let (state, state_ev) = state_input(&node)?;
        let cmd = hexmesh_mesh::publisher::<LegCommand>(
            &node,
            &command_name(index),
            &s,
            ClockMode::Realtime,
        )?;
        let cmd_ev = open_event(&node, "fanout/cmd", &s)?
            .notifier_builder()
            .create()
            .map_err(err)?;
        let gather = Gather::open(&format!("fanout_{domain}"))?;
        ready();
        let mut last = now_ns();
        loop {
            wait_until(&state_ev, now_ns() + 100_000_000);
            let mut stop = false;
            let mut seqs = [0u64; 16];
            let mut n = 0;
            drain(&state, |v| {
                stop |= v.header.seq == STOP;
                if n < seqs.len() {
                    seqs[n] = v.header.seq;
                    n += 1;
                }
            });
            if stop {
                return Ok(());
            }
            for &seq in &seqs[..n] {
                let mut c = LegCommand::default();
                c.header.seq = seq;
                c.leg = index as u32;
                publish(&cmd, c)?;
                if gather.report(seq, LEGS as u64) {
                    cmd_ev.notify().map_err(err)?;
                }
            }
            if n > 0 {
                last = now_ns();
            } else if now_ns() - last > 10_000_000_000 {
                bail!("worker {index}: no state for 10 s");
            }
        }
    }

    pub fn consumer(domain: &str, index: usize) -> Result<()> {
        set_log_level(LogLevel::Error);
        let cfg = domain_config(domain)?;
        let node = create_node(&format!("fanout-consumer-{index}"), &cfg)?;
        let (state, state_ev) = state_input(&node)?;
        ready();
        let mut last = now_ns();
        loop {
            wait_until(&state_ev, now_ns() + 100_000_000);
            let mut stop = false;
            if drain(&state, |v| stop |= v.header.seq == STOP) > 0 {
                last = now_ns();
            } else if now_ns() - last > 10_000_000_000 {
                bail!("consumer {index}: no state for 10 s");
            }
            if stop {
                return Ok(());
            }
        }
    }
}

/// The same over Zenoh publish/subscribe.
mod zen {
    use super::*;
    use std::sync::mpsc;
    use zenoh::qos::{CongestionControl, Priority};
    use zenoh::Wait;

    fn err(e: impl std::fmt::Display) -> anyhow::Error {
        anyhow!("zenoh: {e}")
    }

    /// A peer on loopback without scouting: the hub listens on `port`, the others connect.
    fn session(port: &str, listen: bool) -> Result<zenoh::Session> {
        let mut c = zenoh::Config::default();
        let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
        let set = |c: &mut zenoh::Config, k: &str, v: &str| {
            c.insert_json5(k, v)
                .map_err(|e| anyhow!("zenoh config {k}: {e}"))
        };
        set(&mut c, "mode", "\"peer\"")?;
        set(&mut c, "scouting/multicast/enabled", "false")?;
        set(&mut c, "scouting/gossip/enabled", "false")?;
        // Zenoh's low-latency unicast transport (no QoS lanes): 15-25 % lower gather time and a
        // third of the misses of its default here
        set(&mut c, "transport/unicast/lowlatency", "true")?;
        set(&mut c, "transport/unicast/qos/enabled", "false")?;
        if listen {
            set(&mut c, "listen/endpoints", &endpoint)?;
        } else {
            set(&mut c, "connect/endpoints", &endpoint)?;
        }
        zenoh::open(c).wait().map_err(err)
    }

    fn seq_of(bytes: &[u8]) -> Option<u64> {
        Some(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?))
    }

    fn payload(seq: u64, len: usize) -> Vec<u8> {
        let mut v = vec![0u8; len];
        v[..8].copy_from_slice(&seq.to_le_bytes());
        v
    }

    pub struct Hub {
        session: zenoh::Session,
        state: zenoh::pubsub::Publisher<'static>,
        _commands: zenoh::pubsub::Subscriber<()>,
        /// `seq << 3 | count`, as the iceoryx2 side's gather word.
        word: Arc<AtomicU64>,
        late: Arc<AtomicU64>,
    }

    impl Hub {
        pub fn open(port: &str) -> Result<Self> {
            let session = session(port, true)?;
            let state = session
                .declare_publisher("fanout/state")
                .express(true)
                .priority(Priority::RealTime)
                .congestion_control(CongestionControl::Drop)
                .wait()
                .map_err(err)?;
            let word = Arc::new(AtomicU64::new(u64::MAX));
            let late = Arc::new(AtomicU64::new(0));
            let (w, l, hub) = (word.clone(), late.clone(), std::thread::current());
            let commands = session
                .declare_subscriber("fanout/cmd/*")
                .callback(move |s| {
                    let Some(seq) = seq_of(&s.payload().to_bytes()) else {
                        return;
                    };
                    let old = w.load(Ordering::Acquire);
                    if seq < old >> 3 && seq >= WARM_UP {
                        l.fetch_add(1, Ordering::Relaxed);
                    }
                    if old >> 3 == seq
                        && w.compare_exchange(old, old + 1, Ordering::AcqRel, Ordering::Acquire)
                            .is_ok()
                        && (old + 1) & 7 == LEGS as u64
                    {
                        hub.unpark();
                    }
                })
                .wait()
                .map_err(err)?;
            Ok(Hub {
                session,
                state,
                _commands: commands,
                word,
                late,
            })
        }
    }

    impl HubPorts for Hub {
        fn send(&mut self, seq: u64) -> Result<()> {
            self.word.store(seq << 3, Ordering::Release);
            self.state
                .put(payload(seq, STATE_BYTES))
                .wait()
                .map_err(err)
        }

        fn gather(&mut self, seq: u64, deadline_ns: u64) -> usize {
            let count = |w: u64| if w >> 3 == seq { (w & 7) as usize } else { 0 };
            loop {
                let got = count(self.word.load(Ordering::Acquire));
                let now = now_ns();
                if got >= LEGS {
                    return LEGS;
                }
                if now >= deadline_ns {
                    // close the cycle in one step: a command of it from now on is late
                    let w = self.word.swap((seq + 1) << 3, Ordering::AcqRel);
                    return count(w).min(LEGS);
                }
                std::thread::park_timeout(Duration::from_nanos(deadline_ns - now));
            }
        }

        fn late(&self) -> u64 {
            self.late.load(Ordering::Relaxed)
        }

        fn settle(&mut self, last: u64, ns: u64) {
            self.word.store((last + 1) << 3, Ordering::Release);
            std::thread::sleep(Duration::from_nanos(ns));
        }
    }

    impl Drop for Hub {
        fn drop(&mut self) {
            let _ = self.session.close().wait();
        }
    }

    /// Runs `on_state` for every state until the hub's stop (or 10 s without a state).
    fn serve(
        session: zenoh::Session,
        name: &str,
        on_state: impl Fn(u64) + Send + Sync + 'static,
    ) -> Result<()> {
        let (stop_tx, stop_rx) = mpsc::sync_channel::<()>(1);
        let _sub = session
            .declare_subscriber("fanout/state")
            .callback(move |s| match seq_of(&s.payload().to_bytes()) {
                Some(STOP) => {
                    let _ = stop_tx.try_send(());
                }
                Some(seq) => on_state(seq),
                None => {}
            })
            .wait()
            .map_err(err)?;
        // the hub's first states wait for this subscriber to be known: the warm-up covers it
        ready();
        let r = stop_rx
            .recv_timeout(Duration::from_secs(120))
            .map_err(|_| anyhow!("{name}: no stop from the hub"));
        let _ = session.close().wait();
        r
    }

    pub fn worker(port: &str, index: usize) -> Result<()> {
        let session = session(port, false)?;
        let cmd = session
            .declare_publisher(format!("fanout/cmd/{index}"))
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(err)?;
        serve(session, &format!("worker {index}"), move |seq| {
            let _ = cmd.put(payload(seq, COMMAND_BYTES)).wait();
        })
    }

    pub fn consumer(port: &str, index: usize) -> Result<()> {
        let seen = Arc::new(AtomicU64::new(0));
        let s = seen.clone();
        serve(
            session(port, false)?,
            &format!("consumer {index}"),
            move |_| {
                s.fetch_add(1, Ordering::Relaxed);
            },
        )
    }
}
