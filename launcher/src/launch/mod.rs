//! `hexmesh launch`: validate the launch file, create every service with the mesh's
//! capacities, start the processes in file order (each waits until the previous is ready),
//! reap and restart them by policy, and stop them in reverse order with a timeout.

mod accounting;
mod domain;
mod logs;
mod supervise;
mod systemd;

pub use accounting::cpu_seconds;
use accounting::{cpu_times, self_cpu, wakeups};
pub use domain::cpu_wakeup_latency;
pub use domain::{create_services, leftover_shm, DomainLock};
use domain::{lock_global_mgmt, udp_sockets};
use logs::{LogForwarder, LOG_TX};
use std::os::fd::AsRawFd;
pub use supervise::{allowed_cpus, die_with_parent, resolve};
use supervise::{spawn, stop_all, supervise, wait_ready, Proc};

use crate::summary::Summary;
use anyhow::{bail, Context, Result};
use hexmesh_config::{ClockMode, Launch, ProcessConfig, RestartPolicy};
use hexmesh_mesh::{domain_config, open_event, open_pubsub, Event};
use hexmesh_robot::{ConfigError, RobotModel};
use iceoryx2::prelude::*;
use ipc_types::names;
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
    #[arg(long, value_parser = crate::args::duration_or_zero_s)]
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
    /// Serve the mesh live to the Foxglove app on ADDR:PORT (`hexmesh view` started with the
    /// mesh, supervised like its other processes).
    #[arg(long, value_name = "ADDR:PORT")]
    pub foxglove: Option<String>,
    /// Print the launch file's JSON Schema (generated from the configuration types) and exit.
    #[arg(long)]
    pub schema: bool,
    /// Override a launch-file key, checked as the file is (repeatable):
    /// `--set planner.step_time_s=2.5`, `--set process.3.nice=5` (an entry of a list).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<hexmesh_config::overrides::Set>,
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

/// The package and binary of the `hexmesh` command, at the workspace root (this crate's parent).
const COMMAND_PACKAGE: &str = "hexmesh";

/// Under `cargo run`, only `hexmesh` itself is built: build the workspace binaries the launch
/// file names (and only those: never the Zenoh peers unless a process names them) with the same
/// profile before looking for them, so that `cargo run --release` is the whole job and a
/// changed service is rebuilt, not run stale. `hexmesh` is in the same build, so the packages
/// resolve the features `cargo run` built them with and nothing compiles twice. Only under
/// cargo; an installed `hexmesh` never runs cargo.
fn build_named_binaries(launch: &Launch) -> Result<()> {
    let (Some(cargo), Some(manifest)) = (
        std::env::var_os("CARGO"),
        std::env::var_os("CARGO_MANIFEST_DIR"),
    ) else {
        return Ok(());
    };
    // `hexmesh`'s package is the workspace root, this crate's parent
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent();
    if Some(Path::new(&manifest)) != root {
        return Ok(());
    }
    let manifest = Path::new(&manifest).join("Cargo.toml");
    let named: Vec<&str> = launch
        .file
        .process
        .iter()
        .map(|p| p.binary.get_ref().as_str())
        .filter(|b| !b.contains('/'))
        .collect();
    let packages = workspace_binaries(Path::new(&cargo), &manifest)?;
    let mut build: Vec<(&str, &str)> = Vec::new();
    for b in named {
        if let Some(pkg) = packages.get(b) {
            if !build.iter().any(|(x, _)| *x == b) {
                build.push((b, pkg));
            }
        }
    }
    if build.is_empty() {
        return Ok(());
    }
    let exe = std::env::current_exe()?;
    let profile = exe
        .parent()
        .and_then(|d| d.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("debug");
    let profile = if profile == "debug" { "dev" } else { profile };
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--profile", profile, "--manifest-path"])
        .arg(&manifest)
        .args(["-p", COMMAND_PACKAGE, "--bin", COMMAND_PACKAGE]);
    for (b, pkg) in &build {
        cmd.args(["-p", pkg, "--bin", b]);
    }
    let names: Vec<&str> = build.iter().map(|(b, _)| *b).collect();
    eprintln!(
        "hexmesh: building the mesh's binaries ({}) with cargo --profile {profile}",
        names.join(", ")
    );
    let status = cmd.status().context("running cargo build")?;
    if !status.success() {
        bail!("cargo build of the mesh's binaries failed ({status})");
    }
    Ok(())
}

/// Every binary of the workspace and its package, from `cargo metadata`.
fn workspace_binaries(
    cargo: &Path,
    manifest: &Path,
) -> Result<std::collections::BTreeMap<String, String>> {
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--no-deps",
            "--format-version",
            "1",
            "--manifest-path",
        ])
        .arg(manifest)
        .stderr(std::process::Stdio::inherit())
        .output()
        .context("running cargo metadata")?;
    if !out.status.success() {
        bail!("cargo metadata failed ({})", out.status);
    }
    let meta: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("reading cargo metadata")?;
    let mut bins = std::collections::BTreeMap::new();
    for p in meta["packages"].as_array().into_iter().flatten() {
        let Some(pkg) = p["name"].as_str() else {
            continue;
        };
        for t in p["targets"].as_array().into_iter().flatten() {
            let is_bin = t["kind"]
                .as_array()
                .is_some_and(|k| k.iter().any(|k| k == "bin"));
            if let (true, Some(name)) = (is_bin, t["name"].as_str()) {
                bins.insert(name.to_string(), pkg.to_string());
            }
        }
    }
    Ok(bins)
}

/// The live view of `--foxglove ADDR:PORT`: the recorder binary serving instead of recording,
/// started first (before anything publishes) and restarted on failure like the recorder.
fn view_process(bind: &str, launch_dir: &Path, mesh_cpus: &[usize]) -> Result<Proc> {
    use std::net::ToSocketAddrs;
    if bind
        .to_socket_addrs()
        .map_or(true, |mut a| a.next().is_none())
    {
        return Err(BadConfig(format!(
            "--foxglove {bind}: expected ADDR:PORT, e.g. 127.0.0.1:8765"
        ))
        .into());
    }
    let cfg: ProcessConfig = toml::from_str(&format!(
        "name = \"view\"\nbinary = \"recorder\"\nargs = [\"--view\", {bind:?}]\n\
         nice = 10\nrestart = \"on-failure\"\n"
    ))
    .context("the view's process entry")?;
    let exe = resolve("recorder", launch_dir)
        .ok_or_else(|| BadConfig("--foxglove: the recorder binary is not beside hexmesh".into()))?;
    let cpus = cfg.cpus_of(0, mesh_cpus);
    Ok(Proc::new("view".into(), cfg, exe, None, cpus))
}

pub fn run(args: LaunchArgs) -> Result<i32> {
    if args.schema {
        let schema = hexmesh_config::LaunchFile::json_schema();
        println!("{}", serde_json::to_string_pretty(&schema)?);
        return Ok(0);
    }
    let launch = Launch::load_with(&args.file, &args.set).map_err(bad)?;
    let terrain = check_files(&args, &launch)?;
    let name = args.file.display().to_string();
    let launch_dir = launch_dir(&args.file);
    build_named_binaries(&launch)?;
    let mut procs = processes(&launch, &name, &launch_dir)?;
    if let Some(bind) = &args.foxglove {
        procs.insert(0, view_process(bind, &launch_dir, &launch.file.mesh.cpus)?);
    }
    if args.check {
        println!("{name}: ok ({} processes)", procs.len());
        return Ok(0);
    }
    let (clock, seed, domain) = launch.resolve(args.clock, args.seed, args.domain.as_deref());
    let duration = args.duration.unwrap_or(launch.file.mesh.duration_s);
    // one mesh per domain, refused before anything of it is created
    let _domain_lock = DomainLock::acquire(&domain)?;
    let link = udp_sockets(&launch)?;
    link.hand_to(&mut procs);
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

    let (node, services) = open_domain(&domain, &launch, clock)?;

    let log_forwarder = LogForwarder::start(&domain, &launch.file.services, clock)?;
    let env = child_env(
        &args,
        clock,
        seed,
        &domain,
        &run_dir,
        duration,
        link.moved,
        terrain.as_deref(),
    )?;
    // held for the run: the kernel drops the latency request when the file is closed
    let _wakeup_latency = precise_wakeups(&launch, clock);
    let started = Instant::now();
    tracing::info!(file = %name, ?clock, seed, duration, processes = procs.len(), "launching");

    let outcome = procs
        .iter_mut()
        .try_for_each(|p| spawn(p, &env, record.as_deref()).and_then(|()| wait_ready(p, &stop)));
    // a run that cannot end by itself is cut at five times its duration and a minute
    let wall_cap = (duration > 0.0).then(|| Duration::from_secs_f64(duration * 5.0 + 60.0));
    let has_end = procs.iter().any(|p| p.cfg.ends_run);
    let mut reason = "stopped";
    let mut restart_log = Vec::new();
    let mut notify = systemd::Notify::from_env();
    if outcome.is_ok() {
        notify.ready(procs.len());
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
            &mut notify,
        );
    }
    notify.stopping(reason);
    let stopped = stop_mesh(&mut procs, &launch, log_forwarder, node, services, &domain);
    let wall_s = started.elapsed().as_secs_f64();
    let mut summary = Summary::collect(
        &run_dir,
        record.as_deref(),
        &stopped.restarts,
        wall_s,
        reason,
        stopped.cleaned,
        stopped.leftover,
    );
    summary.add_stride_energy(&launch);
    summary.add_cpu(stopped.cpu);
    summary.wakeups.extend(stopped.woken);
    summary.restart_log = restart_log;
    // a closed stdout (the caller went away) must not turn a clean stop into a panic
    let _ = std::io::Write::write_all(&mut std::io::stdout(), summary.human().as_bytes());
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

/// The files a launch file names, each parsed before anything starts (a bad one is refused
/// with its own error, exit code 2); the plant's terrain, `--terrain` or the file's.
fn check_files(args: &LaunchArgs, launch: &Launch) -> Result<Option<PathBuf>> {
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
    Ok(terrain)
}

/// The launch file's directory, where its binaries are looked for first.
fn launch_dir(file: &Path) -> PathBuf {
    let launch_dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let launch_dir = if launch_dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        launch_dir
    };
    launch_dir
}

/// Every instance of every `[[process]]`, its binary found and its cpus checked against the
/// ones this machine allows.
fn processes(launch: &Launch, name: &str, launch_dir: &Path) -> Result<Vec<Proc>> {
    let mut procs = Vec::new();
    for p in &launch.file.process {
        let Some(exe) = resolve(p.binary.get_ref(), launch_dir) else {
            let e = ConfigError::at(
                name,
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
        let allowed = supervise::allowed_cpus();
        for i in 0..n {
            let cpus = p.cpus_of(i, &launch.file.mesh.cpus);
            if let Some(c) = cpus.iter().find(|c| !allowed.contains(c)) {
                let e = ConfigError::at(
                    name,
                    &launch.text,
                    p.name.span().start,
                    if p.cpus.is_empty() {
                        "mesh.cpus"
                    } else {
                        "process.cpus"
                    },
                    format!(
                        "cpu {c} is not available here (this machine lets hexmesh run on cpus {allowed:?})"
                    ),
                );
                return Err(bad(e));
            }
            let pname = if n > 1 {
                format!("{}-{i}", p.name.get_ref())
            } else {
                p.name.get_ref().clone()
            };
            procs.push(Proc::new(
                pname,
                p.clone(),
                exe.clone(),
                (n > 1).then_some(i),
                cpus,
            ));
        }
    }
    Ok(procs)
}

/// The environment every process of the run gets: the launch file, clock, seed, domain, run
/// directory, duration and overrides; the plant's moved ports and the terrain when set.
#[allow(clippy::too_many_arguments)]
fn child_env(
    args: &LaunchArgs,
    clock: ClockMode,
    seed: u64,
    domain: &str,
    run_dir: &Path,
    duration: f64,
    moved: Option<(u16, u16)>,
    terrain: Option<&Path>,
) -> Result<Vec<(&'static str, String)>> {
    let abs_launch = std::fs::canonicalize(&args.file)?;
    let env: Vec<(&str, String)> = vec![
        ("HEXMESH_LAUNCH", abs_launch.display().to_string()),
        ("HEXMESH_CLOCK", format!("{clock:?}").to_lowercase()),
        ("HEXMESH_SEED", seed.to_string()),
        ("HEXMESH_DOMAIN", domain.to_string()),
        ("HEXMESH_RUN_DIR", run_dir.display().to_string()),
        ("HEXMESH_DURATION_S", duration.to_string()),
        (
            hexmesh_config::overrides::ENV,
            hexmesh_config::overrides::to_env(&args.set),
        ),
    ];
    let mut env = env;
    if let Some((plant, io)) = moved {
        env.push(("HEXMESH_SIM_PORTS", format!("{plant},{io}")));
    }
    if let Some(t) = terrain {
        env.push((
            "HEXMESH_TERRAIN",
            std::fs::canonicalize(t)?.display().to_string(),
        ));
    }
    Ok(env)
}

/// The launcher's node in `domain` (dead nodes of an earlier run cleaned) and the mesh's
/// services, created with the launch file's capacities before any process starts.
fn open_domain(
    domain: &str,
    launch: &Launch,
    clock: ClockMode,
) -> Result<(Node<ipc::Service>, domain::Services)> {
    set_log_level(LogLevel::Error);
    let iox = domain_config(domain)?;
    let node = hexmesh_mesh::create_node("hexmesh-launcher", &iox)
        .context("creating the launcher's iceoryx2 node")?;
    let locked = lock_global_mgmt(domain);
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
    let services = create_services(&node, launch, clock).context("creating the mesh's services")?;

    Ok((node, services))
}

/// What the summary needs of a stopped mesh.
struct Stopped {
    cpu: std::collections::BTreeMap<String, f64>,
    woken: std::collections::BTreeMap<String, u64>,
    restarts: Vec<(String, u32)>,
    cleaned: u64,
    leftover: Vec<String>,
}

/// Stops every process (their CPU time and wake-ups taken first), the log forwarder and the
/// launcher's node, and removes the mesh's shared memory.
fn stop_mesh(
    procs: &mut [Proc],
    launch: &Launch,
    log_forwarder: LogForwarder,
    node: Node<ipc::Service>,
    services: domain::Services,
    domain: &str,
) -> Stopped {
    let mut cpu = cpu_times(procs);
    let woken = wakeups(procs);
    stop_all(
        procs,
        Duration::from_secs_f64(launch.file.mesh.stop_timeout_s),
    );
    cpu.insert("hexmesh launcher".into(), self_cpu());
    let restarts = procs.iter().map(|p| (p.name.clone(), p.restarts)).collect();
    log_forwarder.stop();
    let cleaned = node.blocking_cleanup_dead_nodes(Duration::from_millis(500));
    drop(services);
    drop(node);
    // the leg workers' command counter (hexmesh_mesh::gather) goes with the mesh
    hexmesh_mesh::Gather::remove(domain);
    Stopped {
        cpu,
        woken,
        restarts,
        cleaned: cleaned.cleanups,
        leftover: leftover_shm(domain),
    }
}

/// Children inherit the timer slack: 1 ns instead of 50 us keeps wake-ups on time. Realtime,
/// `mesh.cpu_wakeup_latency_us` is asked of the kernel too, for as long as the file is held.
fn precise_wakeups(launch: &Launch, clock: ClockMode) -> Option<std::fs::File> {
    // SAFETY: prctl with integer arguments.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) };
    launch
        .file
        .mesh
        .cpu_wakeup_latency_us
        .filter(|_| clock == ClockMode::Realtime)
        .and_then(cpu_wakeup_latency)
}

#[cfg(test)]
mod tests {
    /// `cargo run`'s build names the command's package and binary; they are the workspace
    /// root's, not this crate's.
    #[test]
    fn the_command_package_is_the_workspace_roots() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
        let manifest: toml::Table = std::fs::read_to_string(root).unwrap().parse().unwrap();
        let package = &manifest["package"];
        assert_eq!(package["name"].as_str(), Some(super::COMMAND_PACKAGE));
        assert_eq!(
            package["default-run"].as_str(),
            Some(super::COMMAND_PACKAGE)
        );
    }
}
