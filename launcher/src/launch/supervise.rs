//! Process supervision: starting each `[[process]]` instance (its own process group, the
//! parent-death signal, SCHED_FIFO and niceness), its readiness, restarts with backoff within
//! a window (systemd's RestartSec, RestartSteps, StartLimitBurst), and the staged stop.

use super::*;
use crate::summary::Restart;

/// One process to run (an instance of a `[[process]]`).
pub(crate) struct Proc {
    pub(crate) name: String,
    pub(crate) cfg: ProcessConfig,
    pub(crate) exe: PathBuf,
    pub(crate) instance: Option<usize>,
    /// The CPUs it may run on (empty: wherever the launcher may).
    pub(crate) cpus: Vec<usize>,
    pub(crate) child: Option<Child>,
    pub(crate) ready: Arc<AtomicBool>,
    pub(crate) restarts: u32,
    pub(crate) last_exit: Option<ExitStatus>,
    /// When it was last started, restarts in a row (since it last ran `restart_window_s`),
    /// and when a restart is due (the backoff running).
    pub(crate) started: Instant,
    pub(crate) in_a_row: u32,
    pub(crate) restart_at: Option<Instant>,
    /// The robot link's socket the launcher bound for it (sensor-io, the plant).
    pub(crate) udp_fd: Option<std::os::fd::RawFd>,
}

impl Proc {
    /// A process not started yet.
    pub(crate) fn new(
        name: String,
        cfg: ProcessConfig,
        exe: PathBuf,
        instance: Option<usize>,
        cpus: Vec<usize>,
    ) -> Self {
        Proc {
            name,
            cfg,
            exe,
            instance,
            cpus,
            child: None,
            ready: Arc::new(AtomicBool::new(false)),
            restarts: 0,
            last_exit: None,
            started: Instant::now(),
            in_a_row: 0,
            restart_at: None,
            udp_fd: None,
        }
    }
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

/// The child runs only on `cpus`: set between fork and exec, so that every thread it
/// starts inherits it.
fn pin(cmd: &mut Command, cpus: &[usize]) {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET stays inside it (cpus < 1024,
    // checked at load).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for c in cpus {
        unsafe { libc::CPU_SET(*c, &mut set) };
    }
    // SAFETY: sched_setaffinity is a plain syscall, async-signal-safe.
    unsafe {
        cmd.pre_exec(move || {
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// The child inherits the descriptor `fd` (the launcher's copy stays close-on-exec) and learns
/// its number from `HEXMESH_UDP_FD`.
fn inherit(cmd: &mut Command, fd: std::os::fd::RawFd) {
    cmd.env(hexmesh_mesh::UDP_FD_ENV, fd.to_string());
    // SAFETY: fcntl is async-signal-safe; it changes the child's descriptor table only.
    unsafe {
        cmd.pre_exec(move || {
            if libc::fcntl(fd, libc::F_SETFD, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// SCHED_FIFO `prio` for the process `pid` (its main thread, where the loop runs).
fn set_fifo(name: &str, pid: i32, prio: i32) {
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: a plain syscall on our child's pid.
    if unsafe { libc::sched_setscheduler(pid, libc::SCHED_FIFO, &param) } != 0 {
        tracing::warn!(%name, "cannot set SCHED_FIFO {prio} (needs root or CAP_SYS_NICE)");
    }
}

/// The CPUs this process may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a valid out-pointer of the size given.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0
    {
        return Vec::new();
    }
    (0..1024)
        .filter(|c| unsafe { libc::CPU_ISSET(*c, &set) })
        .collect()
}

/// "exit code N" or "signal N (NAME)".
pub(crate) fn cause(st: &ExitStatus) -> String {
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

pub(crate) fn spawn(p: &mut Proc, env: &[(&str, String)], record: Option<&Path>) -> Result<()> {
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
    if !p.cpus.is_empty() {
        pin(&mut cmd, &p.cpus);
    }
    if let Some(fd) = p.udp_fd {
        inherit(&mut cmd, fd);
    }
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
    let pid = child.id() as i32;
    // SCHED_FIFO from the ready line on: a process starting (or restarting beside a running
    // mesh) sets itself up at normal priority, below the 1 kHz path on its core. A tool that
    // prints no ready line gets it at once. Lockstep has no deadline: real-time priorities
    // would only starve the other stages.
    let fifo = (p.cfg.rt_priority > 0 && realtime).then_some(p.cfg.rt_priority);
    let fifo_on_ready = fifo.filter(|_| p.cfg.ready_paths.is_empty());
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if line == "hexmesh:ready" {
                if let Some(prio) = fifo_on_ready {
                    set_fifo(&name, pid, prio);
                }
                ready.store(true, Ordering::Relaxed);
            } else {
                // a closed stdout (`hexmesh launch | head`) must not kill the forwarder
                let _ = writeln!(std::io::stdout(), "[{name}] {line}");
            }
        }
    });
    // SAFETY: a plain syscall on our child's pid.
    if p.cfg.nice != 0
        && unsafe { libc::setpriority(libc::PRIO_PROCESS, pid as libc::id_t, p.cfg.nice) } != 0
    {
        tracing::warn!(name = %p.name, "cannot set nice {}", p.cfg.nice);
    }
    if let (Some(prio), false) = (fifo, p.cfg.ready_paths.is_empty()) {
        set_fifo(&p.name, pid, prio);
    }
    tracing::debug!(name = %p.name, pid, "started");
    p.child = Some(child);
    p.started = Instant::now();
    Ok(())
}

pub(crate) fn wait_ready(p: &mut Proc, stop: &AtomicBool) -> Result<()> {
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
pub(crate) fn supervise(
    procs: &mut [Proc],
    env: &[(&str, String)],
    record: Option<&Path>,
    stop: &AtomicBool,
    duration: f64,
    has_end: bool,
    wall_cap: Option<Duration>,
    started: Instant,
    log: &mut Vec<Restart>,
    notify: &mut super::systemd::Notify,
) -> &'static str {
    loop {
        // healthy: every process running (none ended, none waiting out a restart's backoff)
        notify.pass(procs.iter().all(|p| p.child.is_some()));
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

pub(crate) fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid, which is not reaped yet.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// Reverse start order, one `[[process]]` group per stage: SIGTERM, wait, SIGKILL.
pub(crate) fn stop_all(procs: &mut [Proc], stage_timeout: Duration) {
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
