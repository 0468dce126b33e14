//! `hexmesh record`: attach a recorder to a mesh someone else started; `hexmesh view`: serve
//! it live to the Foxglove app. Both run the recorder binary in attach mode (it discovers the
//! domain's services) and return its exit code.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Output file (default recordings/tap-<UTC time>.mcap); never overwritten.
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// Only services matching these globs, e.g. `hexmesh/ctrl/leg/*` (all by default).
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// iceoryx2 domain of the mesh ("" = iceoryx2's default).
    #[arg(long, default_value = "")]
    pub domain: String,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_parser = crate::args::duration_s)]
    pub duration: Option<f64>,
    /// Start a new file every this many seconds / MB (0: never).
    #[arg(long, default_value_t = 0.0, value_parser = crate::args::zero_or_positive)]
    pub rotate_s: f64,
    #[arg(long, default_value_t = 0.0, value_parser = crate::args::zero_or_positive)]
    pub rotate_mb: f64,
    /// When the mesh has published nothing for this long (it ended), finalise and exit 0;
    /// 0 waits for it to come back (default 5 s).
    #[arg(long, value_parser = crate::args::zero_or_positive)]
    pub quiet_s: Option<f64>,
}

pub fn run(a: RecordArgs) -> Result<i32> {
    let output = a.output.unwrap_or_else(|| {
        PathBuf::from("recordings").join(format!("tap-{}.mcap", crate::launch::utc_stamp()))
    });
    let mut c = recorder()?;
    c.arg("--attach")
        .arg("--output")
        .arg(&output)
        .arg("--domain")
        .arg(&a.domain)
        .arg("--rotate-s")
        .arg(a.rotate_s.to_string())
        .arg("--rotate-mb")
        .arg(a.rotate_mb.to_string());
    attach_args(&mut c, a.duration, &a.topics, a.quiet_s);
    supervise(c)
}

/// The arguments `record` and `view` share: when to stop, which services.
fn attach_args(c: &mut Command, duration: Option<f64>, topics: &[String], quiet_s: Option<f64>) {
    if let Some(d) = duration {
        c.arg("--duration-s").arg(d.to_string());
    }
    if !topics.is_empty() {
        c.arg("--topics").args(topics);
    }
    if let Some(q) = quiet_s {
        c.arg("--quiet-s").arg(q.to_string());
    }
}

#[derive(clap::Args)]
pub struct ViewArgs {
    /// iceoryx2 domain of the mesh ("" = iceoryx2's default).
    #[arg(long, default_value = "")]
    pub domain: String,
    /// Where the Foxglove app connects (Open connection → Foxglove WebSocket: ws://ADDR:PORT).
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub bind: String,
    /// Only services matching these globs, e.g. `hexmesh/robot/*` (all by default).
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Per-cycle topics at this rate of robot time, Hz (the 3D view is always 50 Hz).
    #[arg(long, default_value_t = 50.0, value_parser = crate::args::rate_hz)]
    pub rate_hz: f64,
    /// The robot file the 3D view is drawn with.
    #[arg(long, default_value = "robot.toml")]
    pub robot: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_parser = crate::args::duration_s)]
    pub duration: Option<f64>,
    /// When the mesh has published nothing for this long (it ended), stop; 0 waits for it to
    /// come back (default 5 s).
    #[arg(long, value_parser = crate::args::zero_or_positive)]
    pub quiet_s: Option<f64>,
}

pub fn view(a: ViewArgs) -> Result<i32> {
    let mut c = recorder()?;
    c.arg("--attach")
        .arg("--view")
        .arg(&a.bind)
        .arg("--rate-hz")
        .arg(a.rate_hz.to_string())
        .arg("--domain")
        .arg(&a.domain)
        .arg("--robot")
        .arg(&a.robot);
    attach_args(&mut c, a.duration, &a.topics, a.quiet_s);
    supervise(c)
}

fn recorder() -> Result<Command> {
    let exe = crate::launch::resolve("recorder", Path::new("."))
        .context("the recorder binary is not beside hexmesh (cargo build --release --workspace)")?;
    Ok(Command::new(exe))
}

/// Runs the recorder, forwarding our stop signals to it; its exit code.
fn supervise(mut c: Command) -> Result<i32> {
    // the recorder dies with us even by SIGKILL (it then loses at most its last second)
    crate::launch::die_with_parent(&mut c);
    let mut child = c.spawn().context("running the recorder")?;
    // SIGINT, SIGTERM or SIGHUP sent to us (a script, a service manager) reach the recorder
    // as SIGTERM: it finalises its file; a terminal's Ctrl-C reaches both, which is the same
    let pid = child.id() as libc::pid_t;
    ctrlc::set_handler(move || {
        // SAFETY: kill(2) on our own child, not reaped before we return.
        unsafe { libc::kill(pid, libc::SIGTERM) };
    })
    .context("signal handler")?;
    let status = child.wait().context("waiting for the recorder")?;
    use std::os::unix::process::ExitStatusExt;
    Ok(status
        .code()
        .unwrap_or_else(|| 128 + status.signal().unwrap_or(0)))
}
