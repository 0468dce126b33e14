//! `hexmesh bench`: the figures of the benchmark pages in docs/results/, from one run on this machine.
//!
//! 1. The floor: a bare two-process ping-pong, paced at 1 kHz like the mesh, over UDP loopback
//!    and over an iceoryx2 event pair (each round trip is two cross-process wake-ups).
//! 2. The mesh in realtime: plant-to-plant loop latency (state frame out, command frame back).
//! 3. The mesh in lockstep: cycles per second of wall time.
//! 4. The same lockstep work in one process (`hexmesh sim`): the floor of the mesh's cost, with
//!    and without the recording; the isolation overhead is the mesh's wall time over it.
//! 5. CPU time per process per second of robot time, from the runs.

use crate::summary::Summary;
use anyhow::{anyhow, bail, Context, Result};
use hexmesh_mesh::domain_config;
use hexsim::stats::RunStats as PlantStats;
use iceoryx2::prelude::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Launch file to benchmark.
    #[arg(default_value = "launch.toml")]
    pub file: PathBuf,
    /// Robot time of each mesh run, s.
    #[arg(long, default_value_t = 20.0, value_parser = crate::args::duration_s)]
    pub duration: f64,
    /// Ping-pong round trips per transport.
    #[arg(long, default_value_t = 5000)]
    pub rounds: usize,
    /// Write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Only the plant alone (physics step cost and the plant process in lockstep).
    #[arg(long)]
    pub plant_only: bool,
    /// Only the recorder's throughput at these multiples of the mesh's message rate.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    pub recorder: Vec<u32>,
    /// Control rates, Hz, at which the mesh also runs in realtime without the recorder (the
    /// launch file's deadline and physics step scaled to each; empty: none).
    #[arg(long, num_args = 0.., value_delimiter = ',', default_values_t = [1000, 2000])]
    pub rates: Vec<u32>,
    /// Also the mesh's fan-out and fan-in without its work over iceoryx2 and over Zenoh
    /// (`hexmesh-fanout`, built on demand: Zenoh is large to compile).
    #[arg(long)]
    pub peers: bool,
    /// Only that comparison.
    #[arg(long)]
    pub only_peers: bool,
}

/// The `hexmesh-fanout` binary beside this one, built first when missing and run under cargo.
fn fanout_binary() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let bin = exe.with_file_name("hexmesh-fanout");
    if bin.exists() {
        return Ok(bin);
    }
    let Ok(cargo) = std::env::var("CARGO") else {
        bail!(
            "{} is missing: build it with `cargo build --release -p hexmesh-fanout` (Zenoh: several minutes)",
            bin.display()
        );
    };
    println!("building hexmesh-fanout (Zenoh; several minutes the first time) ...");
    let status = Command::new(cargo)
        .args(["build", "--release", "-p", "hexmesh-fanout"])
        .status()
        .context("running cargo")?;
    if !status.success() || !bin.exists() {
        bail!("building hexmesh-fanout failed: {status}");
    }
    Ok(bin)
}

/// One `hexmesh-fanout run` per transport, `seconds` each at 1 kHz with the mesh's deadline.
fn peers_run(seconds: f64) -> Result<Vec<Value>> {
    let bin = fanout_binary()?;
    let mut out = Vec::new();
    for transport in ["iox2", "zenoh"] {
        let target = match transport {
            "iox2" => format!("fanout_bench_{}", std::process::id()),
            _ => UdpSocket::bind("127.0.0.1:0")
                .and_then(|s| s.local_addr())
                .map(|a| a.port().to_string())?,
        };
        println!("fan-out and fan-in over {transport} for {seconds} s ...");
        let o = Command::new(&bin)
            .args(["run", "--transport", transport, "--target", &target])
            .args(["--seconds", &seconds.to_string()])
            .stderr(Stdio::inherit())
            .output()
            .context("running hexmesh-fanout")?;
        if !o.status.success() {
            bail!("hexmesh-fanout over {transport} failed: {}", o.status);
        }
        if transport == "iox2" {
            // the bench's private domain: its files, the global management one included
            let prefix = format!("iox2_{target}_");
            for e in std::fs::read_dir("/dev/shm")?.flatten() {
                if e.file_name().to_string_lossy().starts_with(&prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let line = String::from_utf8_lossy(&o.stdout);
        out.push(serde_json::from_str(line.trim()).context("hexmesh-fanout's figures")?);
    }
    Ok(out)
}

fn print_peers(rows: &[Value]) {
    println!("\nfan-out and fan-in without the work (1 state of 624 B to 6 workers and 2 consumers, 6 commands of 168 B back, 1 kHz, 800 us deadline):");
    println!("  transport   gather p50    p99  p99.9    max us   misses   CPU ms/s (hub workers consumers all)   wake-ups per cycle");
    for r in rows {
        let g = |k: &str| r["gather_us"][k].as_f64().unwrap_or(f64::NAN);
        let c = |k: &str| r["cpu_ms_per_s"][k].as_f64().unwrap_or(f64::NAN);
        println!(
            "  {:<9} {:>10.0} {:>6.0} {:>6.0} {:>9.0} {:>8} {:>8.0} {:>6.0} {:>6.0} {:>6.0} {:>12.1}",
            r["transport"].as_str().unwrap_or("?"),
            g("p50"),
            g("p99"),
            g("p999"),
            g("max"),
            r["misses"],
            c("hub"),
            c("workers"),
            c("consumers"),
            c("all"),
            r["wakeups_per_cycle"]["all"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if let [a, b] = rows {
        let r = |k: &str, j: &str| {
            b[k][j].as_f64().unwrap_or(f64::NAN) / a[k][j].as_f64().unwrap_or(f64::NAN)
        };
        println!(
            "  zenoh over iceoryx2: gather p50 {:.1}x, p99 {:.1}x, CPU {:.1}x",
            r("gather_us", "p50"),
            r("gather_us", "p99"),
            r("cpu_ms_per_s", "all")
        );
    }
}

/// The launch text of `file` run at `hz`: `mesh.cycle_us` set, and the settings that are a
/// share of the cycle scaled with it (sensor-io's deadline, the plant's substeps, so that the
/// physics step stays the file's).
pub fn at_rate(file: &std::path::Path, hz: u32) -> Result<String> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let launch = hexmesh_config::Launch::load(file)?;
    let from = launch.file.mesh.cycle();
    if hz == 0 || 1_000_000 % hz != 0 {
        bail!("{hz} Hz is not a whole number of microseconds per cycle");
    }
    let to = hexmesh_robot::Cycle::from_us(1_000_000 / hz).map_err(anyhow::Error::msg)?;
    let scale = to.s() / from.s();
    let mut t: toml::Table = toml::from_str(&text)?;
    let set = |t: &mut toml::Table, section: &str, key: &str, v: toml::Value| {
        if let Some(toml::Value::Table(s)) = t.get_mut(section) {
            s.insert(key.into(), v);
        }
    };
    set(&mut t, "mesh", "cycle_us", (to.us() as i64).into());
    let deadline = (launch.file.sensor_io.deadline_us as f64 * scale).round() as i64;
    set(&mut t, "sensor_io", "deadline_us", deadline.into());
    if let Some(p) = &launch.file.plant {
        let substeps = ((p.substeps as f64 * scale).round() as i64).max(1);
        set(&mut t, "plant", "substeps", substeps.into());
    }
    Ok(toml::to_string(&t)?)
}

/// A realtime run without the recorder at `hz` ([`at_rate`]); the launch file beside `a.file`
/// for its relative paths.
fn rate_run(a: &BenchArgs, hz: u32) -> Result<Summary> {
    let text = at_rate(&a.file, hz)?;
    let dir = a.file.parent().unwrap_or(std::path::Path::new("."));
    let tmp = dir.join(format!(".hexmesh-bench-{}-{hz}hz.toml", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    let summary =
        std::env::temp_dir().join(format!("hexmesh-bench-{}-{hz}.json", std::process::id()));
    let status = Command::new(std::env::current_exe()?)
        .arg("launch")
        .arg(&tmp)
        .args(["--clock", "realtime", "--duration", &a.duration.to_string()])
        .arg("--no-record")
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null())
        .status()
        .context("running the mesh");
    let _ = std::fs::remove_file(&tmp);
    if !status?.success() {
        bail!("realtime run at {hz} Hz failed");
    }
    let s: Summary = serde_json::from_slice(&std::fs::read(&summary)?)?;
    let _ = std::fs::remove_file(&summary);
    Ok(s)
}

#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// `udp` or `iox2`.
    pub transport: String,
    /// UDP: the port to echo on. iceoryx2: the domain.
    pub target: String,
}

fn pct(v: &mut [u64]) -> Value {
    v.sort_unstable();
    let at = |q: f64| hexmesh_stats::quantile(v, q).unwrap_or(0) as f64 / 1000.0;
    serde_json::json!({ "p50": at(0.5), "p99": at(0.99), "p999": at(0.999), "max": at(1.0) })
}

fn pace(start: Instant, i: usize) {
    let next = start + Duration::from_millis(i as u64 + 1);
    if let Some(d) = next.checked_duration_since(Instant::now()) {
        std::thread::sleep(d);
    }
}

/// The echo side of a ping-pong.
pub fn peer(a: PeerArgs) -> Result<i32> {
    match a.transport.as_str() {
        "udp" => {
            let s = UdpSocket::bind(format!("127.0.0.1:{}", a.target))?;
            s.set_read_timeout(Some(Duration::from_secs(5)))?;
            let mut buf = [0u8; 64];
            println!("ready");
            while let Ok((n, from)) = s.recv_from(&mut buf) {
                if n == 1 {
                    break;
                }
                s.send_to(&buf[..n], from)?;
            }
        }
        "iox2" => {
            let (node, ping, pong) = iox2_pair(&a.target, "pong")?;
            let (n, l) = ports(&ping, &pong)?;
            println!("ready");
            loop {
                let mut quit = false;
                let got = l
                    .timed_wait(|e| quit |= e.id.as_value() == 1, Duration::from_secs(5))
                    .map_err(|e| anyhow!("{e:?}"))?;
                if got == 0 || quit {
                    break;
                }
                n.notify().map_err(|e| anyhow!("{e:?}"))?;
            }
            drop(node);
        }
        t => bail!("unknown transport {t}"),
    }
    Ok(0)
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Node plus (my outgoing, my incoming) event services; `role` "ping" or "pong".
fn iox2_pair(domain: &str, role: &str) -> Result<(Node<ipc::Service>, EventFactory, EventFactory)> {
    set_log_level(LogLevel::Error);
    let cfg = domain_config(domain)?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("{e:?}"))?;
    let open = |n: &str| -> Result<EventFactory> {
        node.service_builder(&ServiceName::new(n).map_err(|e| anyhow!("{e:?}"))?)
            .event()
            .open_or_create()
            .map_err(|e| anyhow!("{e:?}"))
    };
    let (a, b) = (open("bench/a")?, open("bench/b")?);
    Ok(if role == "ping" {
        (node, a, b)
    } else {
        (node, b, a)
    })
}

type Ports = (
    iceoryx2::port::notifier::Notifier<ipc::Service>,
    iceoryx2::port::listener::Listener<ipc::Service>,
);

/// Notifier on the outgoing service, listener on the incoming one.
fn ports(out: &EventFactory, inc: &EventFactory) -> Result<Ports> {
    let n = out
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let l = inc
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    Ok((n, l))
}

fn spawn_peer(transport: &str, target: &str) -> Result<std::process::Child> {
    let mut c = Command::new(std::env::current_exe()?)
        .args(["bench-peer", transport, target])
        .stdout(Stdio::piped())
        .spawn()?;
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(c.stdout.as_mut().unwrap()),
        &mut line,
    )?;
    if line.trim() != "ready" {
        bail!("ping-pong peer did not start");
    }
    Ok(c)
}

fn udp_pingpong(rounds: usize) -> Result<Value> {
    let port = 47190;
    let mut peer = spawn_peer("udp", &port.to_string())?;
    let s = UdpSocket::bind("127.0.0.1:0")?;
    s.connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(1)))?;
    let mut buf = [0u8; 64];
    let mut rtt = Vec::with_capacity(rounds);
    let start = Instant::now();
    for i in 0..rounds {
        pace(start, i);
        let t = Instant::now();
        s.send(&(i as u64).to_le_bytes())?;
        s.recv(&mut buf)?;
        rtt.push(t.elapsed().as_nanos() as u64);
    }
    s.send(&[0])?;
    peer.wait()?;
    Ok(pct(&mut rtt))
}

fn iox2_pingpong(rounds: usize) -> Result<Value> {
    let domain = format!("bench{}", std::process::id());
    let (_node, ping, pong) = iox2_pair(&domain, "ping")?;
    let (n, l) = ports(&ping, &pong)?;
    let mut peer = spawn_peer("iox2", &domain)?;
    let mut rtt = Vec::with_capacity(rounds);
    let start = Instant::now();
    for i in 0..rounds {
        pace(start, i);
        let t = Instant::now();
        n.notify().map_err(|e| anyhow!("{e:?}"))?;
        l.timed_wait(|_| {}, Duration::from_secs(1))
            .map_err(|e| anyhow!("{e:?}"))?;
        rtt.push(t.elapsed().as_nanos() as u64);
    }
    n.notify_with_custom_event_id(EventId::new(1))
        .map_err(|e| anyhow!("{e:?}"))?;
    peer.wait()?;
    Ok(pct(&mut rtt))
}

/// The plant process alone in lockstep: this process answers every state frame at once with a
/// command that holds the robot's joints where they are (no mesh), for `duration` s of robot
/// time on each shipped terrain.
fn plant_alone(a: &BenchArgs, one_core: bool) -> Result<Vec<(String, PlantStats)>> {
    // pinned: this process and the plant share CPU 0 (the plant inherits the mask), so each
    // cycle's two wake-ups are local switches, not this VM's 30-80 us cross-core wake-ups
    let all = affinity();
    if one_core {
        set_affinity(&[0]);
    }
    let r = plant_alone_runs(a);
    set_affinity(&all);
    r
}

fn affinity() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is valid; the call only writes it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

fn set_affinity(cpus: &[usize]) {
    // SAFETY: as above; an invalid mask only makes the call fail.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
}

fn plant_alone_runs(a: &BenchArgs) -> Result<Vec<(String, PlantStats)>> {
    use hexmesh_protocol::{decode, encode_command, CommandFrame, Frame, COMMAND_FRAME_LEN};
    let launch = hexmesh_config::Launch::load(&a.file)?;
    let Some(plant) = &launch.file.plant else {
        return Ok(Vec::new());
    };
    let dir = launch
        .path
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .to_path_buf();
    let exe = std::env::current_exe()?
        .parent()
        .map(|d| d.join("hexsim"))
        .filter(|p| p.is_file())
        .context("hexsim binary not found beside hexmesh (cargo build --workspace)")?;
    let mut terrains: Vec<PathBuf> = std::fs::read_dir(dir.join("terrain"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    terrains.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    terrains.sort();
    let mut out = Vec::new();
    for terrain in terrains {
        let run = std::env::temp_dir().join(format!("hexmesh-bench-plant-{}", std::process::id()));
        std::fs::create_dir_all(&run)?;
        let sock =
            UdpSocket::bind(&plant.host).with_context(|| format!("binding {}", plant.host))?;
        sock.set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut child = Command::new(&exe)
            .env("HEXMESH_LAUNCH", &launch.path)
            .env("HEXMESH_TERRAIN", &terrain)
            .env("HEXMESH_CLOCK", "lockstep")
            .env("HEXMESH_DURATION_S", a.duration.to_string())
            .env(
                "HEXMESH_DOMAIN",
                format!("benchplant{}", std::process::id()),
            )
            .env("HEXMESH_RUN_DIR", &run)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .context("starting hexsim")?;
        let mut buf = [0u8; 512];
        let mut cmd = [0u8; COMMAND_FRAME_LEN];
        let mut hold: Option<CommandFrame> = None;
        while let Ok((len, from)) = sock.recv_from(&mut buf) {
            if let Ok(Frame::State(f)) = decode(&buf[..len]) {
                let c = hold.get_or_insert_with(|| {
                    let mut c = CommandFrame::default();
                    for l in 0..6 {
                        c.legs[l] = f.legs[l].q;
                    }
                    c
                });
                c.seq = f.seq;
                c.robot_time_ns = f.robot_time_ns;
                encode_command(c, &mut cmd);
                sock.send_to(&cmd, from)?;
            }
            if child.try_wait()?.is_some() {
                break;
            }
        }
        child.wait()?;
        let stats: PlantStats = hexmesh_mesh::read_stats(&run, "plant.json")
            .context("the plant wrote no statistics")?;
        let _ = std::fs::remove_dir_all(&run);
        let name = terrain
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        out.push((name, stats));
    }
    Ok(out)
}

fn mesh_run(a: &BenchArgs, clock: &str) -> Result<(Summary, u64)> {
    let dir = std::env::temp_dir().join(format!("hexmesh-bench-{}-{clock}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let summary = dir.join("summary.json");
    let status = Command::new(std::env::current_exe()?)
        .arg("launch")
        .arg(&a.file)
        .args(["--clock", clock, "--duration", &a.duration.to_string()])
        .arg("--record")
        .arg(dir.join("bench.mcap"))
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null())
        .status()
        .context("running the mesh")?;
    if !status.success() {
        bail!("{clock} run failed: {status}");
    }
    let s: Summary = serde_json::from_slice(&std::fs::read(&summary)?)?;
    let bytes = std::fs::metadata(dir.join("bench.mcap"))
        .map(|m| m.len())
        .unwrap_or(0);
    let _ = std::fs::remove_dir_all(&dir);
    Ok((s, bytes))
}

/// `hexmesh sim` of the launch file: the lockstep mesh's work in one process.
fn sim_run(a: &BenchArgs, record: bool) -> Result<Summary> {
    let dir = std::env::temp_dir().join(format!("hexmesh-bench-{}-sim", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let summary = dir.join("summary.json");
    let mut c = Command::new(std::env::current_exe()?);
    c.arg("sim")
        .arg(&a.file)
        .args(["--duration", &a.duration.to_string()])
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null());
    if record {
        c.arg("--record").arg(dir.join("sim.mcap"));
    }
    let status = c.status().context("running hexmesh sim")?;
    if !status.success() {
        bail!("hexmesh sim failed: {status}");
    }
    let s: Summary = serde_json::from_slice(&std::fs::read(&summary)?)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(s)
}

/// A realtime run (no recorder) in which leg worker 2 is stopped (SIGSTOP) from 40 % to 80 %
/// of the run: how precisely sensor-io's gather wait ends at its deadline.
fn mesh_run_stalled(a: &BenchArgs) -> Result<Summary> {
    let dir = std::env::temp_dir().join(format!("hexmesh-bench-{}-stall", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let summary = dir.join("summary.json");
    let launch = hexmesh_config::Launch::load(&a.file)?;
    let (_, _, domain) = launch.resolve(None, None, None);
    let mut child = Command::new(std::env::current_exe()?)
        .arg("launch")
        .arg(&a.file)
        .args(["--clock", "realtime", "--duration", &a.duration.to_string()])
        .arg("--no-record")
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null())
        .spawn()
        .context("running the mesh")?;
    let t0 = Instant::now();
    let pid = loop {
        let found = crate::nodes::list(&domain)?
            .into_iter()
            .find(|n| n.0 == "leg-ctrl-2" && n.2 == "alive")
            .and_then(|n| n.1.parse::<i32>().ok());
        let sensor_io = crate::nodes::list(&domain)?
            .iter()
            .any(|n| n.0 == "sensor-io" && n.2 == "alive");
        match found {
            Some(p) if sensor_io => break p,
            _ if t0.elapsed() > Duration::from_secs(60) => bail!("the mesh did not come up"),
            _ => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    let up = t0.elapsed();
    std::thread::sleep(Duration::from_secs_f64(a.duration * 0.4));
    // SAFETY: signals to our own mesh's leg worker.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs_f64(a.duration * 0.4));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let status = child.wait()?;
    if !status.success() {
        bail!("stalled run failed: {status}");
    }
    tracing::debug!(?up, "stalled run");
    let s: Summary = serde_json::from_slice(&std::fs::read(&summary)?)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(s)
}

pub fn run(a: BenchArgs) -> Result<i32> {
    println!(
        "hexmesh bench on {} ({} cores)",
        machine(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    if !a.recorder.is_empty() {
        let rows = crate::recbench::run(&a.file, 5.0, &a.recorder)?;
        crate::recbench::print(&rows);
        return Ok(0);
    }
    if a.only_peers {
        let rows = peers_run(a.duration)?;
        print_peers(&rows);
        if let Some(p) = &a.json {
            std::fs::write(
                p,
                serde_json::to_vec_pretty(&serde_json::json!({ "peers": rows }))?,
            )?;
        }
        return Ok(0);
    }
    // stages: steps, plant alone x2, ping-pongs x2, realtime, lockstep, sim x2, stalled,
    // the peers, each rate
    let stages = if a.plant_only {
        3
    } else {
        10 + usize::from(a.peers) + a.rates.len()
    };
    let progress = crate::progress::Progress::new("bench", stages);
    let steps = crate::stepbench::run(&a.file)?;
    progress.tick();
    println!(
        "plant alone in lockstep, {} s of robot time per terrain ...",
        a.duration
    );
    let plant = plant_alone(&a, false)?;
    progress.tick();
    let pinned = plant_alone(&a, true)?;
    progress.tick();
    if a.plant_only {
        print_steps(&steps);
        print_plant(&steps, &plant, &pinned);
        return Ok(0);
    }
    let m = measure_mesh(&a, &progress)?;
    print_latencies(&m);
    print_cpu(&m);
    let ratios = ratios(&m);
    let rate_rows = rate_rows(&m.rates);
    let MeshRuns {
        udp,
        iox,
        rt,
        rt_bytes,
        ls,
        sim,
        sim_bare,
        stalled,
        peers,
        ..
    } = m;
    if !peers.is_empty() {
        print_peers(&peers);
    }
    print_steps(&steps);
    print_plant(&steps, &plant, &pinned);
    println!(
        "\nrecording: {:.2} MB per s of robot time (zstd MCAP, protobuf messages)",
        rt_bytes as f64 / rt.robot_s / 1e6
    );
    if let Some(p) = &a.json {
        let steps: Vec<Value> = steps
            .iter()
            .map(|c| serde_json::json!({"name": c.name, "median_ns": c.median_ns, "worst_batch_ns": c.worst_batch_ns, "allocs_per_step": c.allocs_per_step}))
            .collect();
        let plant: BTreeMap<String, PlantStats> = plant.into_iter().collect();
        let pinned: BTreeMap<String, PlantStats> = pinned.into_iter().collect();
        let out = serde_json::json!({ "udp_pingpong_us": udp, "iox2_pingpong_us": iox, "realtime": rt, "lockstep": ls, "realtime_stalled_worker": stalled, "step_cost": steps, "plant_alone": plant, "plant_alone_one_core": pinned, "in_process": sim, "in_process_unrecorded": sim_bare, "by_rate": rate_rows, "peers": peers, "ratios": ratios });
        std::fs::write(p, serde_json::to_vec_pretty(&out)?)?;
    }
    Ok(0)
}

/// The mesh's runs of `hexmesh bench`, each a stage of `progress`.
struct MeshRuns {
    udp: Value,
    iox: Value,
    rt: Summary,
    rt_bytes: u64,
    ls: Summary,
    sim: Summary,
    sim_bare: Summary,
    stalled: Summary,
    peers: Vec<Value>,
    rates: Vec<(u32, Summary)>,
}

/// The ping-pong floors, the mesh in realtime, lockstep and one process, with a stalled
/// worker, the peers and each rate.
fn measure_mesh(a: &BenchArgs, progress: &crate::progress::Progress) -> Result<MeshRuns> {
    println!(
        "ping-pong floor, {} round trips each at 1 kHz ...",
        a.rounds
    );
    let udp = udp_pingpong(a.rounds)?;
    progress.tick();
    let iox = iox2_pingpong(a.rounds)?;
    progress.tick();
    println!("mesh in realtime for {} s ...", a.duration);
    let (rt, rt_bytes) = mesh_run(a, "realtime")?;
    progress.tick();
    println!("mesh in lockstep for {} s of robot time ...", a.duration);
    let (ls, _) = mesh_run(a, "lockstep")?;
    progress.tick();
    println!("the same in one process (hexmesh sim), with and without the recording ...");
    let sim = sim_run(a, true)?;
    progress.tick();
    let sim_bare = sim_run(a, false)?;
    progress.tick();
    println!(
        "mesh in realtime for {} s, leg worker 2 stopped for 40 % of it ...",
        a.duration
    );
    let stalled = mesh_run_stalled(a)?;
    progress.tick();
    let peers = if a.peers {
        let p = peers_run(a.duration)?;
        progress.tick();
        p
    } else {
        Vec::new()
    };
    let mut rates = Vec::new();
    for &hz in &a.rates {
        println!(
            "mesh in realtime at {hz} Hz for {} s, no recorder ...",
            a.duration
        );
        rates.push((hz, rate_run(a, hz)?));
        progress.tick();
    }

    Ok(MeshRuns {
        udp,
        iox,
        rt,
        rt_bytes,
        ls,
        sim,
        sim_bare,
        stalled,
        peers,
        rates,
    })
}

/// Round trips against the floors; realtime's misses; the stalled worker; lockstep and the
/// one process against real time.
fn print_latencies(m: &MeshRuns) {
    let MeshRuns {
        udp,
        iox,
        rt,
        ls,
        sim,
        sim_bare,
        stalled,
        ..
    } = m;
    let row = |name: &str, v: &Value| {
        let g = |k: &str| v[k].as_f64().unwrap_or(0.0);
        println!(
            "  {name:<34} {:>8.0} {:>8.0} {:>8.0} {:>8.0}",
            g("p50"),
            g("p99"),
            g("p999"),
            g("max")
        );
    };
    println!("\nround trip, us                         p50      p99    p99.9      max");
    row("UDP ping-pong, 2 processes", udp);
    row("iceoryx2 event ping-pong, 2 proc.", iox);
    row(
        "mesh loop, realtime (plant->plant)",
        &serde_json::to_value(&rt.latency_us).unwrap_or_default(),
    );
    let cycles = rt.cycles;
    println!(
        "\nrealtime: {cycles} cycles, {} deadline misses ({:.3} %), {} held leg-cycles, {} plant overruns",
        rt.deadline_misses,
        100.0 * rt.deadline_misses as f64 / cycles.max(1) as f64,
        rt.held_leg_cycles,
        rt.plant_overruns
    );
    let late = &stalled.gather_late_us;
    println!(
        "gather deadline with a stalled worker: {} cycles reached it; ended late by p50 {:.0} us, p99 {:.0} us, max {:.0} us; {} deadline misses; held per leg {:?}",
        late.count,
        late.p50_us,
        late.p99_us,
        late.max_us,
        stalled.deadline_misses,
        stalled.held_per_leg
    );
    let x = |v: &Summary| v.robot_s / v.wall_s;
    let ls_rate = ls.cycles as f64 / ls.wall_s;
    println!(
        "lockstep: {} cycles in {:.2} s wall = {:.0} cycles/s ({:.1}x real time), {} misses",
        ls.cycles,
        ls.wall_s,
        ls_rate,
        x(ls),
        ls.deadline_misses
    );
    let isolation = ls.wall_s / sim.wall_s;
    println!(
        "one process: {:.1}x real time recorded, {:.1}x without the recording; the mesh in lockstep takes {isolation:.1}x the one process's wall time (isolation overhead)",
        x(sim),
        x(sim_bare)
    );
}

/// The processes' CPU time per second of robot time, realtime and lockstep, and their
/// wake-ups per cycle.
fn print_cpu(m: &MeshRuns) {
    let MeshRuns { rt, ls, sim, .. } = m;
    println!("\nCPU time per second of robot time (ms/s):      realtime   lockstep   realtime wake-ups per cycle");
    let per =
        |v: &Summary, n: &str| v.cpu_s.get(n).copied().unwrap_or(f64::NAN) / v.robot_s * 1000.0;
    let woken = |n: &str| {
        rt.wakeups
            .get(n)
            .map_or(f64::NAN, |w| *w as f64 / rt.cycles.max(1) as f64)
    };
    for n in rt.cpu_s.keys() {
        println!(
            "  {n:<44} {:>8.1} {:>10.1} {:>10.2}",
            per(rt, n),
            per(ls, n),
            woken(n)
        );
    }
    let total = |v: &Summary| v.cpu_s.values().sum::<f64>() / v.robot_s * 1000.0;
    let mesh_wakeups = rt
        .wakeups
        .iter()
        .filter(|(n, _)| !n.contains("launcher"))
        .map(|(_, w)| *w)
        .sum::<u64>() as f64
        / rt.cycles.max(1) as f64;
    println!(
        "  {:<44} {:>8.1} {:>10.1} {:>10.2}",
        "all",
        total(rt),
        total(ls),
        mesh_wakeups
    );
    println!(
        "  {:<44} {:>8} {:>10.1}",
        "one process (hexmesh sim), recorded",
        "",
        total(sim)
    );
}

fn cpu_ms_per_robot_s(v: &Summary) -> f64 {
    v.cpu_s.values().sum::<f64>() / v.robot_s * 1000.0
}

fn realtime_wakeups_per_cycle(rt: &Summary) -> f64 {
    rt.wakeups
        .iter()
        .filter(|(n, _)| !n.contains("launcher"))
        .map(|(_, w)| *w)
        .sum::<u64>() as f64
        / rt.cycles.max(1) as f64
}

/// The figures against their floors (the JSON's `ratios`), the first ones printed.
fn ratios(m: &MeshRuns) -> Value {
    let MeshRuns {
        udp,
        rt,
        ls,
        sim,
        sim_bare,
        ..
    } = m;
    let x = |v: &Summary| v.robot_s / v.wall_s;
    let total = cpu_ms_per_robot_s;
    let isolation = ls.wall_s / sim.wall_s;
    let mesh_wakeups = realtime_wakeups_per_cycle(rt);
    let no_rec = |v: &Summary| {
        v.cpu_s
            .iter()
            .filter(|(k, _)| k.as_str() != "recorder")
            .map(|(_, c)| c)
            .sum::<f64>()
            / v.robot_s
            * 1000.0
    };
    let udp_p50 = udp["p50"].as_f64().unwrap_or(f64::NAN);
    let loop_us = |k: &str| rt.latency_us.get(k).copied().unwrap_or(f64::NAN);
    let ratios = serde_json::json!({
        "loop_p50_over_udp_p50": loop_us("p50") / udp_p50,
        "loop_p99_over_udp_p50": loop_us("p99") / udp_p50,
        "loop_p99_over_udp_p99": loop_us("p99") / udp["p99"].as_f64().unwrap_or(f64::NAN),
        "realtime_cpu_ms_per_robot_s": total(rt),
        "realtime_cpu_ms_per_robot_s_without_recorder": no_rec(rt),
        "lockstep_x_realtime": x(ls),
        "in_process_x_realtime_recorded": x(sim),
        "in_process_x_realtime": x(sim_bare),
        "isolation_overhead": isolation,
        "realtime_wakeups_per_cycle": mesh_wakeups,
        "realtime_wakeups_per_cycle_by_process": rt.wakeups.iter().map(|(n, w)| (n.clone(), *w as f64 / rt.cycles.max(1) as f64)).collect::<BTreeMap<_, _>>(),
    });
    println!(
        "\nratios: loop p50 {:.1}x and p99 {:.1}x the UDP ping-pong's p50; realtime CPU without the recorder {:.0} ms per robot-s",
        ratios["loop_p50_over_udp_p50"].as_f64().unwrap_or(f64::NAN),
        ratios["loop_p99_over_udp_p50"].as_f64().unwrap_or(f64::NAN),
        no_rec(rt)
    );
    ratios
}

/// The runs by rate, printed and as the JSON's `by_rate`.
fn rate_rows(rates: &[(u32, Summary)]) -> Vec<Value> {
    let rate_rows: Vec<Value> = rates
        .iter()
        .map(|(hz, v)| {
            let lat = |k: &str| v.latency_us.get(k).copied().unwrap_or(f64::NAN);
            let cpu = v.cpu_s.values().sum::<f64>();
            serde_json::json!({
                "hz": hz,
                "cycles": v.cycles,
                "deadline_misses": v.deadline_misses,
                "miss_pct": 100.0 * v.deadline_misses as f64 / v.cycles.max(1) as f64,
                "loop_p50_us": lat("p50"),
                "loop_p99_us": lat("p99"),
                "loop_p999_us": lat("p999"),
                "cpu_ms_per_robot_s": cpu / v.robot_s * 1000.0,
                "cpu_us_per_cycle": cpu / v.cycles.max(1) as f64 * 1e6,
                "plant_overruns": v.plant_overruns,
            })
        })
        .collect();
    if !rate_rows.is_empty() {
        println!("\nrealtime by rate, no recorder:  cycles   misses        loop p50/p99/p99.9 us    CPU ms/robot-s  us/cycle");
        for r in &rate_rows {
            let g = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "  {:>5} Hz {:>18} {:>6} ({:.3} %) {:>7.0} {:>6.0} {:>6.0} {:>12.0} {:>10.1}",
                g("hz"),
                g("cycles"),
                g("deadline_misses"),
                g("miss_pct"),
                g("loop_p50_us"),
                g("loop_p99_us"),
                g("loop_p999_us"),
                g("cpu_ms_per_robot_s"),
                g("cpu_us_per_cycle")
            );
        }
    }
    rate_rows
}

fn print_steps(steps: &[crate::stepbench::StepCost]) {
    println!("\nstep cost, in process (median of 200 batches; worst batch)   ns/step   worst  allocs/step");
    for c in steps {
        println!(
            "  {:<58} {:>7.0} {:>7.0} {:>8}",
            c.name, c.median_ns, c.worst_batch_ns, c.allocs_per_step
        );
    }
}

fn print_plant(
    steps: &[crate::stepbench::StepCost],
    plant: &[(String, PlantStats)],
    pinned: &[(String, PlantStats)],
) {
    if let Some(c) = steps.iter().find(|c| c.name.starts_with("plant")) {
        println!(
            "\nplant physics alone, in process: {:.1} us per 1 ms cycle = {:.0}x real time",
            c.median_ns / 1e3,
            1e6 / c.median_ns
        );
    }
    println!("plant process alone, lockstep, x real time        two cores   one core   misses");
    let rate = |p: &PlantStats| p.robot_s / p.wall_s;
    for ((name, p), (_, q)) in plant.iter().zip(pinned) {
        println!(
            "  {:<46} {:>10.1} {:>10.1} {:>8}",
            name,
            rate(p),
            rate(q),
            p.missed_commands + q.missed_commands
        );
    }
}

fn machine() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}
