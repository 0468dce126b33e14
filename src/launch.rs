//! `hexmesh launch`: validate the launch file, create every service with the mesh's
//! capacities, start the processes in file order (each waits until the previous is ready),
//! reap and restart them by policy, and stop them in reverse order with a timeout.

use crate::summary::Summary;
use anyhow::{bail, Context, Result};
use hexmesh_config::{ClockMode, Launch, ProcessConfig, RestartPolicy};
use hexmesh_mesh::{domain_config, open_event, open_pubsub, Event, PubSub};
use hexmesh_robot::{ConfigError, RobotModel};
use iceoryx2::prelude::*;
use ipc_types::{
    names, GroundTruth, IoStats, LegCommand, LegSetpoint, Obstacles, RobotState, TerrainEstimate,
};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, clap::Args)]
pub struct LaunchArgs {
    /// Launch file.
    #[arg(default_value = "launch.toml")]
    pub file: PathBuf,
    /// Validate the launch file and the binaries it names, start nothing.
    #[arg(long)]
    pub check: bool,
    /// Run length in s of robot time (overrides the file; 0 runs until stopped).
    #[arg(long)]
    pub duration: Option<f64>,
    #[arg(long)]
    pub clock: Option<ClockMode>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Record to this file (overrides the file's `mesh.record`).
    #[arg(long, conflicts_with = "no_record")]
    pub record: Option<PathBuf>,
    /// Start no recorder.
    #[arg(long)]
    pub no_record: bool,
    /// Write the summary as JSON here.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// iceoryx2 domain (overrides the file's `mesh.domain`).
    #[arg(long)]
    pub domain: Option<String>,
    /// The plant's terrain file (overrides the file's `plant.terrain`).
    #[arg(long)]
    pub terrain: Option<PathBuf>,
}

impl LaunchArgs {
    /// `hexmesh` without arguments: the default launch file.
    pub fn parse_default() -> Self {
        #[derive(clap::Parser)]
        struct Wrap {
            #[command(flatten)]
            a: LaunchArgs,
        }
        <Wrap as clap::Parser>::parse_from(["hexmesh"]).a
    }
}

const RUN_FAILED: &str = "run ended by a failed process";
/// Exit code of a process that failed for good (not restarted), and of `hexmesh launch` when
/// the run went on but its recording failed.
pub const PERMANENT_FAILURE: i32 = 3;
const WALL_CAP: &str = "wall-clock cap";

/// A configuration problem: exit code 2, nothing started.
#[derive(Debug)]
pub struct BadConfig(pub String);
impl std::fmt::Display for BadConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for BadConfig {}

fn bad(e: ConfigError) -> anyhow::Error {
    BadConfig(e.to_string()).into()
}

/// One process to run (an instance of a `[[process]]`).
struct Proc {
    name: String,
    cfg: ProcessConfig,
    exe: PathBuf,
    instance: Option<usize>,
    child: Option<Child>,
    ready: Arc<AtomicBool>,
    restarts: u32,
    last_exit: Option<ExitStatus>,
    /// When it was last started, restarts in a row (since it last ran `restart_window_s`),
    /// and when a restart is due (the backoff running).
    started: Instant,
    in_a_row: u32,
    restart_at: Option<Instant>,
}

/// One restart: s after the launch, the process, why it ended, the delay before it started.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Restart {
    pub at_s: f64,
    pub process: String,
    pub cause: String,
    pub delay_s: f64,
}

/// The child gets SIGTERM when this process dies, even by SIGKILL; one whose parent died
/// before the `prctl` never starts. The signal follows the thread that forks.
pub fn die_with_parent(cmd: &mut Command) {
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid, _exit).
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM, 0, 0, 0);
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// "exit code N" or "signal N (NAME)".
fn cause(st: &ExitStatus) -> String {
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(sig)) => {
            let name = match sig {
                libc::SIGKILL => "SIGKILL",
                libc::SIGTERM => "SIGTERM",
                libc::SIGSEGV => "SIGSEGV",
                libc::SIGABRT => "SIGABRT",
                libc::SIGINT => "SIGINT",
                libc::SIGBUS => "SIGBUS",
                libc::SIGFPE => "SIGFPE",
                _ => "",
            };
            format!("signal {sig} {name}").trim_end().to_string()
        }
        _ => st.to_string(),
    }
}

/// The k-th restart in a row waits `base * 2^(k-1)`, at most `max`.
pub fn backoff(base: f64, max: f64, k: u32) -> f64 {
    (base * 2f64.powi(k.saturating_sub(1).min(60) as i32)).min(max)
}

/// The launcher's claim on a domain: an exclusive `flock` on a file holding its pid, released
/// by the kernel whenever the launcher ends, even by SIGKILL.
pub struct DomainLock {
    _file: std::fs::File,
}

impl DomainLock {
    pub fn path(domain: &str) -> PathBuf {
        let name = if domain.is_empty() { "default" } else { domain };
        std::env::temp_dir().join(format!("hexmesh-domain-{name}.lock"))
    }

    /// Claims `domain`, or says which launcher holds it (a configuration error: exit code 2).
    pub fn acquire(domain: &str) -> Result<Self> {
        use std::os::fd::AsRawFd;
        let path = Self::path(domain);
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut pid = String::new();
            let _ = std::io::Read::read_to_string(&mut f, &mut pid);
            let shown = if domain.is_empty() {
                "(default)"
            } else {
                domain
            };
            return Err(BadConfig(format!(
                "domain {shown} is in use by a running mesh (hexmesh launch, pid {});                  start this one with another --domain, or attach to that one with hexmesh record / hexmesh nodes",
                pid.trim()
            ))
            .into());
        }
        f.set_len(0)?;
        write!(f, "{}", std::process::id())?;
        f.flush()?;
        Ok(DomainLock { _file: f })
    }
}

/// Finds a binary: a path relative to the launch file, or a bare name beside this executable,
/// then on PATH.
pub fn resolve(binary: &str, launch_dir: &Path) -> Option<PathBuf> {
    if binary.contains('/') {
        let p = launch_dir.join(binary);
        return p.is_file().then_some(p);
    }
    let mine = std::env::current_exe().ok()?;
    let beside = mine.parent()?.join(binary);
    if beside.is_file() {
        return Some(beside);
    }
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(binary))
        .find(|p| p.is_file())
}

/// Services the launcher creates (and so owns) before any process starts.
pub struct Services {
    _pubsub_state: PubSub<RobotState>,
    _pubsub_stats: PubSub<IoStats>,
    _pubsub_terrain: PubSub<TerrainEstimate>,
    _pubsub_obstacles: PubSub<Obstacles>,
    _pubsub_truth: PubSub<GroundTruth>,
    _pubsub_log: PubSub<ipc_types::LogLine>,
    _plans: Vec<PubSub<LegSetpoint>>,
    _commands: Vec<PubSub<LegCommand>>,
    _events: Vec<Event>,
}

pub fn create_services(
    node: &Node<ipc::Service>,
    launch: &Launch,
    clock: ClockMode,
) -> Result<Services> {
    let s = &launch.file.services;
    Ok(Services {
        _pubsub_state: open_pubsub(node, names::ROBOT_STATE, s, clock)?,
        _pubsub_stats: open_pubsub(node, names::IO_STATS, s, clock)?,
        _pubsub_terrain: open_pubsub(node, names::EST_TERRAIN, s, clock)?,
        _pubsub_obstacles: open_pubsub(node, names::OBSTACLES, s, clock)?,
        _pubsub_truth: open_pubsub(node, names::TRUTH, s, clock)?,
        _pubsub_log: open_pubsub(node, names::LOG, s, clock)?,
        _plans: names::PLAN_LEG
            .iter()
            .map(|n| open_pubsub(node, n, s, clock))
            .collect::<Result<_>>()?,
        _commands: names::LEG_COMMAND
            .iter()
            .map(|n| open_pubsub(node, n, s, clock))
            .collect::<Result<_>>()?,
        _events: [
            names::EV_STATE,
            names::EV_TERRAIN,
            names::EV_PLAN,
            names::EV_COMMAND,
        ]
        .iter()
        .map(|n| open_event(node, n, s))
        .collect::<Result<_>>()?,
    })
}

/// UTC timestamp for file names, without a date crate.
pub fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (H. Hinnant)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

fn record_path(args: &LaunchArgs, launch: &Launch) -> Option<PathBuf> {
    if args.no_record {
        return None;
    }
    if let Some(p) = &args.record {
        return Some(p.clone());
    }
    let r = &launch.file.mesh.record;
    if r.is_empty() {
        None
    } else if r.ends_with(".mcap") {
        Some(PathBuf::from(r))
    } else {
        Some(Path::new(r).join(format!(
            "hexmesh-{}-{}.mcap",
            utc_stamp(),
            std::process::id()
        )))
    }
}

/// Under `cargo run`, only `hexmesh` itself is built: build the workspace's other binaries with
/// the same profile before looking for them, so that `cargo run --release` is the whole job.
fn build_missing_binaries(launch: &Launch, launch_dir: &Path) -> Result<()> {
    let (Some(cargo), Some(manifest)) = (
        std::env::var_os("CARGO"),
        std::env::var_os("CARGO_MANIFEST_DIR"),
    ) else {
        return Ok(());
    };
    if Path::new(&manifest) != Path::new(env!("CARGO_MANIFEST_DIR")) {
        return Ok(());
    }
    let missing: Vec<&str> = launch
        .file
        .process
        .iter()
        .map(|p| p.binary.get_ref().as_str())
        .filter(|b| !b.contains('/') && resolve(b, launch_dir).is_none())
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let exe = std::env::current_exe()?;
    let profile = exe
        .parent()
        .and_then(|d| d.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("debug");
    let profile = if profile == "debug" { "dev" } else { profile };
    eprintln!(
        "hexmesh: building the mesh's binaries ({}) with cargo --profile {profile}",
        missing.join(", ")
    );
    let status = Command::new(cargo)
        .args([
            "build",
            "--workspace",
            "--bins",
            "--profile",
            profile,
            "--manifest-path",
        ])
        .arg(Path::new(&manifest).join("Cargo.toml"))
        .status()
        .context("running cargo build")?;
    if !status.success() {
        bail!("cargo build of the mesh's binaries failed ({status})");
    }
    Ok(())
}

pub fn run(args: LaunchArgs) -> Result<i32> {
    let launch = Launch::load(&args.file).map_err(bad)?;
    RobotModel::load(&launch.robot_path).map_err(bad)?;
    if let Some(d) = &launch.dbc_path {
        hexmesh_can::robot::RobotCan::load(d).map_err(|e| BadConfig(e.to_string()))?;
    }
    if let Some(n) = &launch.posture_net_path {
        planner::posture::Net::load(n).map_err(|e| BadConfig(e.to_string()))?;
    }
    let terrain = args.terrain.clone().or(launch.terrain_path.clone());
    if let Some(t) = &terrain {
        if launch.file.plant.is_none() {
            return Err(BadConfig(format!(
                "--terrain {}: the launch file has no [plant]",
                t.display()
            ))
            .into());
        }
        hexsim::terrain::Terrain::load(t).map_err(bad)?;
    }
    let name = args.file.display().to_string();
    let launch_dir = args
        .file
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let launch_dir = if launch_dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        launch_dir
    };
    build_missing_binaries(&launch, &launch_dir)?;
    let mut procs = Vec::new();
    for p in &launch.file.process {
        let Some(exe) = resolve(p.binary.get_ref(), &launch_dir) else {
            let e = ConfigError::at(
                &name,
                &launch.text,
                p.binary.span().start,
                "process.binary",
                format!(
                    "binary `{}` not found (beside hexmesh or on PATH)",
                    p.binary.get_ref()
                ),
            );
            return Err(bad(e));
        };
        let n = *p.instances.get_ref();
        for i in 0..n {
            let pname = if n > 1 {
                format!("{}-{i}", p.name.get_ref())
            } else {
                p.name.get_ref().clone()
            };
            procs.push(Proc {
                name: pname,
                cfg: p.clone(),
                exe: exe.clone(),
                instance: (n > 1).then_some(i),
                child: None,
                ready: Arc::new(AtomicBool::new(false)),
                restarts: 0,
                last_exit: None,
                started: Instant::now(),
                in_a_row: 0,
                restart_at: None,
            });
        }
    }
    if args.check {
        println!("{name}: ok ({} processes)", procs.len());
        return Ok(0);
    }
    if let Some(d) = args.duration {
        if !(0.0..=hexmesh_config::MAX_DURATION_S).contains(&d) {
            return Err(BadConfig(format!(
                "--duration {d}: must be a number in 0..={} s (0 runs until stopped)",
                hexmesh_config::MAX_DURATION_S
            ))
            .into());
        }
    }
    let (clock, seed, domain) = launch.resolve(args.clock, args.seed, args.domain.as_deref());
    let duration = args.duration.unwrap_or(launch.file.mesh.duration_s);
    // one mesh per domain, refused before anything of it is created
    let _domain_lock = DomainLock::acquire(&domain)?;
    let sim_ports = udp_ports(&launch)?;
    let record = record_path(&args, &launch);
    if record.is_none() {
        procs.retain(|p| !p.cfg.records);
    }
    let run_dir = std::env::temp_dir().join(format!(
        "hexmesh-run-{}-{}",
        std::process::id(),
        utc_stamp()
    ));
    std::fs::create_dir_all(&run_dir)?;

    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))?;

    set_log_level(LogLevel::Error);
    let iox = domain_config(&domain)?;
    let node = hexmesh_mesh::create_node("hexmesh-launcher", &iox)
        .context("creating the launcher's iceoryx2 node")?;
    let locked = lock_global_mgmt(&domain);
    if locked > 0 {
        tracing::debug!(
            files = locked,
            "the domain's global management segment made owner-only"
        );
    }
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 {
        tracing::info!(nodes = cleaned.cleanups, "cleaned dead iceoryx2 nodes");
    }
    let services =
        create_services(&node, &launch, clock).context("creating the mesh's services")?;

    let log_forwarder = LogForwarder::start(&domain, &launch.file.services, clock)?;
    let abs_launch = std::fs::canonicalize(&args.file)?;
    let env: Vec<(&str, String)> = vec![
        ("HEXMESH_LAUNCH", abs_launch.display().to_string()),
        ("HEXMESH_CLOCK", format!("{clock:?}").to_lowercase()),
        ("HEXMESH_SEED", seed.to_string()),
        ("HEXMESH_DOMAIN", domain.clone()),
        ("HEXMESH_RUN_DIR", run_dir.display().to_string()),
        ("HEXMESH_DURATION_S", duration.to_string()),
    ];
    let mut env = env;
    if let Some((plant, io)) = sim_ports {
        env.push(("HEXMESH_SIM_PORTS", format!("{plant},{io}")));
    }
    if let Some(t) = &terrain {
        env.push((
            "HEXMESH_TERRAIN",
            std::fs::canonicalize(t)?.display().to_string(),
        ));
    }
    // children inherit the timer slack: 1 ns instead of 50 us keeps wake-ups on time
    // SAFETY: prctl with integer arguments.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) };
    // held for the run: the kernel drops the request when the file is closed
    let _wakeup_latency = launch
        .file
        .mesh
        .cpu_wakeup_latency_us
        .filter(|_| clock == ClockMode::Realtime)
        .and_then(cpu_wakeup_latency);
    let started = Instant::now();
    tracing::info!(file = %name, ?clock, seed, duration, processes = procs.len(), "launching");

    let outcome = procs
        .iter_mut()
        .try_for_each(|p| spawn(p, &env, record.as_deref()).and_then(|()| wait_ready(p, &stop)));
    let wall_cap = if duration > 0.0 {
        Some(Duration::from_secs_f64(duration * 5.0 + 60.0))
    } else {
        None
    };
    let has_end = procs.iter().any(|p| p.cfg.ends_run);
    let mut reason = "stopped";
    let mut restart_log = Vec::new();
    if outcome.is_ok() {
        reason = supervise(
            &mut procs,
            &env,
            record.as_deref(),
            &stop,
            duration,
            has_end,
            wall_cap,
            started,
            &mut restart_log,
        );
    }
    let mut cpu = cpu_times(&procs);
    stop_all(
        &mut procs,
        Duration::from_secs_f64(launch.file.mesh.stop_timeout_s),
    );
    cpu.insert("hexmesh launcher".into(), self_cpu());
    let restarts: Vec<(String, u32)> = procs.iter().map(|p| (p.name.clone(), p.restarts)).collect();
    log_forwarder.stop();
    let cleaned = node.blocking_cleanup_dead_nodes(Duration::from_millis(500));
    drop(services);
    drop(node);
    let leftover = leftover_shm(&domain);
    let wall_s = started.elapsed().as_secs_f64();
    let mut summary = Summary::collect(
        &run_dir,
        record.as_deref(),
        &restarts,
        wall_s,
        reason,
        cleaned.cleanups,
        leftover,
    );
    summary.add_cpu(cpu);
    summary.restart_log = restart_log
        .iter()
        .map(|r| serde_json::to_value(r).unwrap_or_default())
        .collect();
    print!("{}", summary.human());
    if let Some(p) = &args.summary_json {
        std::fs::write(p, serde_json::to_vec_pretty(&summary)?)?;
    }
    let _ = std::fs::remove_dir_all(&run_dir);
    outcome?;
    // a run cut short by a failure is not a success, even though everything stopped cleanly
    Ok(if matches!(reason, RUN_FAILED | WALL_CAP) {
        1
    } else if summary.recording_failed.is_some() {
        PERMANENT_FAILURE
    } else {
        0
    })
}

fn spawn(p: &mut Proc, env: &[(&str, String)], record: Option<&Path>) -> Result<()> {
    let realtime = env
        .iter()
        .any(|(k, v)| *k == "HEXMESH_CLOCK" && v == "realtime");
    for r in &p.cfg.ready_paths {
        let _ = std::fs::remove_file(r);
    }
    let mut cmd = Command::new(&p.exe);
    if let Some(i) = p.instance {
        cmd.arg(&p.cfg.instance_flag).arg(i.to_string());
    }
    cmd.args(&p.cfg.args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    if p.cfg.records {
        if let Some(r) = record {
            cmd.env("HEXMESH_RECORD", r);
        }
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // own process group: a terminal's Ctrl-C reaches only the launcher, which stops in order
    cmd.process_group(0);
    // the launcher owns its children for life: when it dies (even by SIGKILL) each gets
    // SIGTERM and stops as on Ctrl-C. The signal follows the thread that forked: every spawn
    // runs on the launcher's main thread, which lives as long as the launcher.
    die_with_parent(&mut cmd);
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {} ({})", p.name, p.exe.display()))?;
    let out = child.stdout.take().expect("piped");
    let err = child.stderr.take().expect("piped");
    let name = p.name.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = writeln!(std::io::stderr(), "{line}");
            if let Some(tx) = LOG_TX.get() {
                let _ = tx.lock().map(|tx| tx.send(Some((name.clone(), line))));
            }
        }
    });
    let ready = Arc::new(AtomicBool::new(false));
    p.ready = ready.clone();
    let name = p.name.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if line == "hexmesh:ready" {
                ready.store(true, Ordering::Relaxed);
            } else {
                // a closed stdout (`hexmesh launch | head`) must not kill the forwarder
                let _ = writeln!(std::io::stdout(), "[{name}] {line}");
            }
        }
    });
    let pid = child.id() as i32;
    // SAFETY: plain syscalls on our child's pid.
    unsafe {
        if p.cfg.nice != 0
            && libc::setpriority(libc::PRIO_PROCESS, pid as libc::id_t, p.cfg.nice) != 0
        {
            tracing::warn!(name = %p.name, "cannot set nice {}", p.cfg.nice);
        }
        // lockstep has no deadline: real-time priorities would only starve the other stages
        if p.cfg.rt_priority > 0 && realtime {
            let param = libc::sched_param {
                sched_priority: p.cfg.rt_priority,
            };
            if libc::sched_setscheduler(pid, libc::SCHED_FIFO, &param) != 0 {
                tracing::warn!(name = %p.name, "cannot set SCHED_FIFO {} (needs root or CAP_SYS_NICE)", p.cfg.rt_priority);
            }
        }
    }
    tracing::debug!(name = %p.name, pid, "started");
    p.child = Some(child);
    p.started = Instant::now();
    Ok(())
}

fn wait_ready(p: &mut Proc, stop: &AtomicBool) -> Result<()> {
    let t0 = Instant::now();
    let timeout = Duration::from_secs_f64(p.cfg.ready_timeout_s);
    let paths = &p.cfg.ready_paths;
    loop {
        if p.ready.load(Ordering::Relaxed)
            || !paths.is_empty() && paths.iter().all(|r| Path::new(r).exists())
        {
            return Ok(());
        }
        if let Some(status) = p.child.as_mut().and_then(|c| c.try_wait().ok().flatten()) {
            p.child = None;
            bail!("{} exited during start-up ({status})", p.name);
        }
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted while starting {}", p.name);
        }
        if t0.elapsed() > timeout {
            bail!("{} not ready within {:.1} s", p.name, timeout.as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    procs: &mut [Proc],
    env: &[(&str, String)],
    record: Option<&Path>,
    stop: &AtomicBool,
    duration: f64,
    has_end: bool,
    wall_cap: Option<Duration>,
    started: Instant,
    log: &mut Vec<Restart>,
) -> &'static str {
    loop {
        if stop.load(Ordering::Relaxed) {
            return "interrupted";
        }
        if !has_end && duration > 0.0 && started.elapsed().as_secs_f64() >= duration {
            return "duration reached";
        }
        if wall_cap.is_some_and(|c| started.elapsed() > c) {
            tracing::error!("run exceeded its wall-clock cap; stopping");
            return WALL_CAP;
        }
        for p in procs.iter_mut() {
            if p.restart_at.is_some_and(|t| Instant::now() >= t) {
                p.restart_at = None;
                if let Err(e) = spawn(p, env, record) {
                    tracing::error!(name = %p.name, "restart failed: {e:#}");
                    p.in_a_row = p.cfg.max_restarts + 1;
                }
            }
            let Some(child) = p.child.as_mut() else {
                continue;
            };
            let Ok(Some(status)) = child.try_wait() else {
                continue;
            };
            p.child = None;
            p.last_exit = Some(status);
            if p.cfg.ends_run && status.success() {
                return "run complete";
            }
            let failed = !status.success();
            // exit code 3: a permanent failure the process reported itself (the recorder on a
            // full disk), never restarted (systemd's RestartPreventExitStatus)
            let restart = status.code() != Some(PERMANENT_FAILURE)
                && match p.cfg.restart {
                    RestartPolicy::Always => true,
                    RestartPolicy::OnFailure => failed,
                    RestartPolicy::Never => false,
                };
            // a process that ran its window since its last start is healthy again
            if p.started.elapsed().as_secs_f64() >= p.cfg.restart_window_s {
                p.in_a_row = 0;
            }
            if restart && p.in_a_row < p.cfg.max_restarts {
                p.in_a_row += 1;
                p.restarts += 1;
                let delay = backoff(
                    p.cfg.restart_backoff_s,
                    p.cfg.restart_backoff_max_s,
                    p.in_a_row,
                );
                tracing::warn!(name = %p.name, cause = %cause(&status), restart = p.restarts, delay_s = delay, "restarting");
                log.push(Restart {
                    at_s: started.elapsed().as_secs_f64(),
                    process: p.name.clone(),
                    cause: cause(&status),
                    delay_s: delay,
                });
                p.restart_at = Some(Instant::now() + Duration::from_secs_f64(delay));
            } else {
                if restart {
                    tracing::error!(name = %p.name, cause = %cause(&status), "exited; not restarted: {} restarts in a row within {} s", p.in_a_row, p.cfg.restart_window_s);
                } else {
                    tracing::error!(name = %p.name, cause = %cause(&status), "exited; not restarted");
                }
                if p.cfg.ends_run {
                    return RUN_FAILED;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid, which is not reaped yet.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// Reverse start order, one `[[process]]` group per stage: SIGTERM, wait, SIGKILL.
fn stop_all(procs: &mut [Proc], stage_timeout: Duration) {
    let budget_end = Instant::now() + Duration::from_millis(2500);
    let mut groups: Vec<String> = Vec::new();
    for p in procs.iter() {
        if !groups.contains(p.cfg.name.get_ref()) {
            groups.push(p.cfg.name.get_ref().clone());
        }
    }
    for g in groups.iter().rev() {
        let members: Vec<usize> = (0..procs.len())
            .filter(|&i| procs[i].cfg.name.get_ref() == g)
            .collect();
        for &i in &members {
            if let Some(c) = &procs[i].child {
                signal(c, libc::SIGTERM);
            }
        }
        let deadline = (Instant::now() + stage_timeout).min(budget_end);
        loop {
            let mut alive = false;
            for &i in &members {
                if let Some(c) = procs[i].child.as_mut() {
                    match c.try_wait() {
                        Ok(Some(st)) => {
                            procs[i].last_exit = Some(st);
                            procs[i].child = None;
                        }
                        _ => alive = true,
                    }
                }
            }
            if !alive {
                break;
            }
            if Instant::now() >= deadline {
                for &i in &members {
                    if let Some(mut c) = procs[i].child.take() {
                        tracing::warn!(name = %procs[i].name, "did not stop in time; SIGKILL");
                        let _ = c.kill();
                        procs[i].last_exit = c.wait().ok();
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    for p in procs.iter() {
        if let Some(st) = p.last_exit {
            // every service exits 0 on SIGTERM; anything else deserves a look
            if !st.success() && st.signal() != Some(libc::SIGTERM) {
                tracing::warn!(name = %p.name, %st, "did not stop cleanly");
            }
        }
    }
}

/// CPU seconds (user + system) of every running child, from /proc.
/// CPU seconds (user + system) a live process has used so far, from `/proc/PID/stat`.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    // SAFETY: sysconf has no preconditions.
    let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // fields after the parenthesised command name: state is field 3, utime 14, stime 15
    let rest = stat.rsplit(')').next()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s) = (f.get(11)?, f.get(12)?);
    Some((u.parse::<f64>().unwrap_or(0.0) + s.parse::<f64>().unwrap_or(0.0)) / tick)
}

fn cpu_times(procs: &[Proc]) -> std::collections::BTreeMap<String, f64> {
    procs
        .iter()
        .filter_map(|p| Some((p.name.clone(), cpu_seconds(p.child.as_ref()?.id())?)))
        .collect()
}

fn self_cpu() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid out-pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// iceoryx2 shared-memory files of this domain still in /dev/shm.
pub fn leftover_shm(domain: &str) -> Vec<String> {
    let prefix = if domain.is_empty() {
        "iox2_".to_string()
    } else {
        format!("iox2_{domain}_")
    };
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return vec![];
    };
    let mut v: Vec<String> = rd
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(&prefix))
        // iceoryx2's default domain names its files `iox2_<40 hex digits>_...`; another
        // domain's are `iox2_<domain>_<40 hex digits>_...`: those are not this run's
        .filter(|n| !domain.is_empty() || is_default_domain_file(n))
        // the domain's 16-byte global management file outlives every run by design
        .filter(|n| !n.ends_with(".global_mgmt"))
        .collect();
    v.sort();
    v
}

/// iceoryx2 0.10 creates a domain's global management segment (`*.global_mgmt`, its node
/// counter) world-writable, by design (`enable_global_access(true)`, no setting changes it):
/// a local user who writes into it makes every later node creation fail, so a crashed worker
/// could not be restarted. The launcher makes it owner-only (0600) once it exists; the file
/// outlives the run, so only the first launch after a boot has a window. Returns how many
/// files it changed.
fn lock_global_mgmt(domain: &str) -> usize {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = if domain.is_empty() {
        "iox2_".to_string()
    } else {
        format!("iox2_{domain}_")
    };
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    let mut n = 0;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let ours = name.starts_with(&prefix)
            && name.ends_with(".global_mgmt")
            && (!domain.is_empty() || is_default_domain_file(&name));
        let Ok(meta) = e.metadata() else { continue };
        if ours && meta.uid() == me && meta.mode() & 0o077 != 0 {
            let p = e.path();
            if std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).is_ok() {
                n += 1;
            }
        }
    }
    n
}

/// A shared-memory file of iceoryx2's default domain (`iox2_<40 hex digits>_...`).
pub fn is_default_domain_file(name: &str) -> bool {
    let Some(rest) = name.strip_prefix("iox2_") else {
        return false;
    };
    let b = rest.as_bytes();
    b.len() > 40 && b[..40].iter().all(u8::is_ascii_hexdigit) && b[40] == b'_'
}

/// Where the child processes' stderr lines go to be published on `hexmesh/log`.
/// A process's name and one of its lines; `None` stops the forwarder.
type LogMsg = Option<(String, String)>;
static LOG_TX: std::sync::OnceLock<std::sync::Mutex<std::sync::mpsc::Sender<LogMsg>>> =
    std::sync::OnceLock::new();

/// Publishes every line the mesh's processes write to stderr on `hexmesh/log` (the recorder
/// writes them as Foxglove log messages), from its own thread and iceoryx2 node.
struct LogForwarder {
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Foxglove's level of a `tracing` line (the level follows the timestamp); a line without
/// one (a panic, a backtrace) is an error if it says "panicked", otherwise info.
pub fn log_level(line: &str) -> u32 {
    for (word, level) in [
        ("TRACE", 1),
        ("DEBUG", 1),
        ("INFO", 2),
        ("WARN", 3),
        ("ERROR", 4),
    ] {
        if line.split_whitespace().take(3).any(|w| w == word) {
            return level;
        }
    }
    if line.contains("panicked") {
        4
    } else {
        2
    }
}

/// The line without terminal colour codes (ESC [ ... letter).
pub fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut it = line.chars().peekable();
    while let Some(c) = it.next() {
        if c == '\u{1b}' && it.peek() == Some(&'[') {
            for d in it.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

impl LogForwarder {
    fn start(
        domain: &str,
        services: &hexmesh_config::ServicesSection,
        clock: ClockMode,
    ) -> Result<Self> {
        let (tx, rx) = std::sync::mpsc::channel::<LogMsg>();
        // one launch per process, but a second would get the new channel
        let slot = LOG_TX.get_or_init(|| std::sync::Mutex::new(tx.clone()));
        *slot.lock().unwrap_or_else(|e| e.into_inner()) = tx;
        let cfg = domain_config(domain)?;
        let services = services.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let made = hexmesh_mesh::create_node("hexmesh-launcher-log", &cfg).and_then(|node| {
                let p = hexmesh_mesh::publisher::<ipc_types::LogLine>(
                    &node,
                    names::LOG,
                    &services,
                    clock,
                )?;
                Ok((node, p))
            });
            let (node, publisher) = match made {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut seq = 0;
            while let Ok(Some((name, line))) = rx.recv() {
                seq += 1;
                let line = strip_ansi(&line);
                let l = ipc_types::LogLine::new(
                    seq,
                    hexmesh_mesh::now_ns(),
                    log_level(&line),
                    &name,
                    &line,
                );
                let _ = hexmesh_mesh::publish(&publisher, l);
            }
            drop(publisher);
            drop(node);
        });
        ready_rx
            .recv()
            .map_err(|_| anyhow::anyhow!("log forwarder died"))?
            .context("starting the log forwarder")?;
        Ok(LogForwarder {
            thread: Some(thread),
        })
    }

    fn stop(mut self) {
        if let Some(tx) = LOG_TX.get() {
            let _ = tx.lock().map(|tx| tx.send(None));
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// True when a UDP socket can bind `addr` now.
fn udp_free(addr: &str) -> bool {
    std::net::UdpSocket::bind(addr).is_ok()
}

/// The UDP ports of the run. A real robot's address stays as configured: sensor-io's in use
/// is refused (exit code 2). The simulated robot's two ports are the run's own: when another
/// mesh holds them, the run takes two free ones (`Some((plant, sensor_io))`) and says so.
fn udp_ports(launch: &Launch) -> Result<Option<(u16, u16)>> {
    let f = &launch.file;
    let name = launch.path.display();
    let Some(p) = &f.plant else {
        if !udp_free(&f.sensor_io.bind) {
            return Err(BadConfig(format!(
                "{name}: sensor_io.bind: {} is in use (another mesh, or another program on it)",
                f.sensor_io.bind
            ))
            .into());
        }
        return Ok(None);
    };
    if udp_free(&p.bind) && udp_free(&f.sensor_io.bind) {
        return Ok(None);
    }
    let free_port = |addr: &str| -> Result<(std::net::UdpSocket, u16)> {
        let mut a: std::net::SocketAddr = addr.parse()?;
        a.set_port(0);
        let s = std::net::UdpSocket::bind(a)?;
        let port = s.local_addr()?.port();
        Ok((s, port))
    };
    // both held while the second is chosen, so that they differ
    let (a, plant) = free_port(&p.bind)?;
    let (b, io) = free_port(&f.sensor_io.bind)?;
    drop((a, b));
    let mut probe = launch.clone();
    if !probe.set_sim_ports(plant, io) {
        return Err(BadConfig(format!(
            "{name}: plant.bind {} or sensor_io.bind {} is in use, and the plant and sensor-io do not point at each other, so no other ports can be chosen",
            p.bind, f.sensor_io.bind
        ))
        .into());
    }
    tracing::warn!(
        configured = format!("{} / {}", p.bind, f.sensor_io.bind),
        plant,
        sensor_io = io,
        "the simulated robot's ports are in use (another mesh?): this run uses others"
    );
    Ok(Some((plant, io)))
}

/// Asks Linux PM QoS for CPU wake-ups within `us` while the returned file stays open (an idle
/// vCPU here woke an hrtimer 41 us late at p50 and 229 us at p99, 22 and 56 us with 0).
fn cpu_wakeup_latency(us: u32) -> Option<std::fs::File> {
    let r = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&(us as i32).to_ne_bytes()).map(|()| f));
    match r {
        Ok(f) => {
            tracing::info!(us, "CPU wake-up latency requested (PM QoS)");
            Some(f)
        }
        Err(e) => {
            tracing::warn!(us, "cannot request a CPU wake-up latency (/dev/cpu_dma_latency: {e}); wake-ups may be late");
            None
        }
    }
}

#[cfg(test)]
mod shm_tests {
    #[test]
    fn a_default_domain_run_counts_only_its_own_files() {
        let h = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(super::is_default_domain_file(&format!(
            "iox2_{h}_node.0_10_0.x"
        )));
        assert!(!super::is_default_domain_file(&format!(
            "iox2_bench30670_{h}_node.0_10_0.x"
        )));
        assert!(!super::is_default_domain_file(&format!(
            "iox2_e2e_burst_1_{h}_x"
        )));
        assert!(!super::is_default_domain_file("iox2_short"));
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;

    #[test]
    fn log_lines_keep_their_level_and_lose_their_colours() {
        let l =
            "\u{1b}[2m2026-12-13T15:07:01.454059Z\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m did not stop";
        let s = strip_ansi(l);
        assert_eq!(s, "2026-12-13T15:07:01.454059Z  WARN did not stop");
        assert_eq!(log_level(&s), 3);
        assert_eq!(log_level("2026-12-13T15:07:01Z ERROR boom"), 4);
        assert_eq!(log_level("thread 'main' panicked at src/x.rs:1:1:"), 4);
        assert_eq!(log_level("   0: backtrace frame"), 2);
    }
}
