//! recorder: subscribes to the mesh's services and writes MCAP. Started by the launcher, or
//! attached to a running mesh (`--attach`, what `hexmesh record` runs): then it discovers the
//! domain's services itself. Wakes on the estimator's event and takes every sample since its
//! last pass, at most every 10 ms (never on the critical path: a slow recorder only overflows
//! its own buffers, which the gap counters show), closes a chunk every second, rotates by size
//! or duration, finalises on SIGTERM. With `--view HOST:PORT` it serves the same channels live
//! to the Foxglove app instead (what `hexmesh view` runs).

use anyhow::{bail, Context, Result};
use clap::Parser;
use hexmesh_mesh::{create_node, domain_config, Shell, ShellArgs, Sub};
use hexmesh_robot::RobotModel;
use iceoryx2::prelude::*;
use ipc_types::names;
use recorder::join::Sample;
use recorder::live::LiveView;
use recorder::recording::{self, mesh_services, Clock, Recorded, Recording, SampleSink};
use recorder::{glob_match, Rotation, RunStats};
use std::fmt::Debug;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser)]
#[command(about = "hexmesh recorder: the mesh's samples to MCAP")]
struct Args {
    /// Output file; an existing file is never overwritten (`-1`, `-2`, ... are appended).
    #[arg(long, env = "HEXMESH_RECORD", required_unless_present = "view")]
    output: Option<PathBuf>,
    /// Serve the live view to Foxglove on HOST:PORT (its WebSocket protocol) instead of
    /// writing a file.
    #[arg(long, conflicts_with = "output")]
    view: Option<String>,
    /// Live view: per-cycle topics at this rate of robot time, Hz (the 3D view is 50 Hz).
    #[arg(long, default_value_t = recorder::live::DEFAULT_RATE_HZ)]
    rate_hz: f64,
    /// Attach to a running mesh: discover the services of `--domain` instead of reading a
    /// launch file.
    #[arg(long)]
    attach: bool,
    /// Only services matching one of these globs (`*` any run of characters), e.g.
    /// `hexmesh/ctrl/leg/*`; all by default.
    #[arg(long, num_args = 1..)]
    topics: Vec<String>,
    /// Attached: stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Attached: finalise and exit once no sample came for this long (the mesh ended);
    /// 0 waits for the mesh to come back.
    #[arg(long, default_value_t = 5.0)]
    quiet_s: f64,
    /// Start a new file after this many seconds (0: never).
    #[arg(long, env = "HEXMESH_ROTATE_S", default_value_t = 0.0)]
    rotate_s: f64,
    /// Attached: the robot file, for the 3D view's frames (launched: the launch file's).
    #[arg(long, default_value = "robot.toml")]
    robot: PathBuf,
    /// Start a new file after this many MB (0: never).
    #[arg(long, env = "HEXMESH_ROTATE_MB", default_value_t = 0.0)]
    rotate_mb: f64,
    #[command(flatten)]
    shell: ShellArgs,
}

impl Args {
    /// The process's name in the launcher's run: `view` when it serves, else `recorder`.
    fn role(&self) -> &'static str {
        if self.view.is_some() {
            "view"
        } else {
            "recorder"
        }
    }
}

/// Where the samples go: a recording, or the live view.
enum Sink {
    File(Box<Recording>),
    Live(Box<LiveView>),
}

impl SampleSink for Sink {
    fn sample<T: foxglove::Encode + Sample>(
        &mut self,
        topic: usize,
        count: u64,
        v: &T,
    ) -> Result<()> {
        match self {
            Sink::File(r) => r.sample(topic, count, v),
            Sink::Live(l) => l.sample(topic, count, v),
        }
    }
    fn log(&mut self, topic: usize, count: u64, l: &ipc_types::LogLine) -> Result<()> {
        match self {
            Sink::File(r) => r.log(topic, count, l),
            Sink::Live(v) => v.log(topic, count, l),
        }
    }
}

impl Sink {
    fn end_pass(&mut self) -> Result<()> {
        match self {
            Sink::File(r) => r.end_pass(false),
            Sink::Live(l) => l.end_pass(),
        }
    }
    fn topic_count(&self) -> usize {
        match self {
            Sink::File(r) => r.topics().len(),
            Sink::Live(l) => l.topics().len(),
        }
    }
    fn add_topic(&mut self, spec: recording::TopicSpec) -> Result<usize> {
        match self {
            Sink::File(r) => r.add_topic(spec),
            Sink::Live(l) => l.add_topic(spec),
        }
    }
}

/// One subscriber of the recording: samples into the recording's topic `topic`.
trait Tap {
    fn poll(&mut self, rec: &mut Sink) -> Result<usize>;
}

struct TopicTap<T: Debug + ZeroCopySend + 'static> {
    sub: Sub<T>,
    topic: usize,
}

impl<T: Recorded> Tap for TopicTap<T> {
    fn poll(&mut self, rec: &mut Sink) -> Result<usize> {
        receive_all(&self.sub, |count, v| v.write_to(rec, self.topic, count))
    }
}

/// Every sample the subscriber holds, copied out of shared memory with its publisher's count
/// (the sample is released before `f` runs); how many.
fn receive_all<T: Debug + ZeroCopySend + Copy>(
    sub: &Sub<T>,
    mut f: impl FnMut(u64, T) -> Result<()>,
) -> Result<usize> {
    let mut n = 0;
    while let Some(s) = sub
        .receive()
        .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
    {
        let (count, v) = (s.user_header().count, *s.payload());
        drop(s);
        f(count, v)?;
        n += 1;
    }
    Ok(n)
}

use hexmesh_mesh::existing_subscriber as open_sub;

/// The tap for one of the mesh's services, by name, into topic `topic`.
fn tap_for(node: &Node<ipc::Service>, service: &str, topic: usize) -> Result<Box<dyn Tap>> {
    let Some(t) = ipc_types::topics::topic(service) else {
        bail!("{service} is not a sample service of the mesh");
    };
    ipc_types::with_sample_type!(t.kind, T => Ok(Box::new(TopicTap {
        sub: open_sub::<T>(node, t.name)?,
        topic,
    }) as Box<dyn Tap>))
}

/// How long the recorder waits between two passes while samples flow: a pass takes every
/// cycle since the last one, so the recorder wakes 100 times a second, not once a cycle.
const BATCH_NS: u64 = 10_000_000;
/// Longest wait for the estimator's event while nothing flows (for the stop flag, the
/// duration and the quiet period).
const IDLE_NS: u64 = 100_000_000;

/// The recorder wakes on the estimator's event (one per cycle, after the cycle's state). A
/// listener the estimator has not woken yet costs it nothing: iceoryx2 sends one
/// notification until the listener takes it. `None`: no such event in the domain.
fn wake_listener(node: &Node<ipc::Service>) -> Option<hexmesh_mesh::Listen> {
    let sn = ServiceName::new(names::EV_TERRAIN).ok()?;
    let event = node.service_builder(&sn).event().open().ok()?;
    event.listener_builder().create().ok()
}

/// Every known sample service: the ones in the domain when attached, all of them otherwise.
fn services(attach_domain: Option<&str>) -> Result<Vec<&'static str>> {
    let mut known = mesh_services();
    if let Some(domain) = attach_domain {
        let cfg = domain_config(domain)?;
        let mut present = Vec::new();
        ipc::Service::list(&cfg, |d| {
            if matches!(
                d.static_details.messaging_pattern(),
                iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_)
            ) {
                present.push(d.static_details.name().as_str().to_string());
            }
            CallbackProgression::Continue
        })
        .map_err(|e| anyhow::anyhow!("listing the services of domain `{domain}`: {e:?}"))?;
        known.retain(|k| present.iter().any(|p| p == k));
    }
    Ok(known)
}

/// The services `--topics` selects that the recorder knows how to record: those of `domain`
/// when attached, all otherwise.
fn selected(args: &Args, domain: Option<&str>) -> Result<Vec<&'static str>> {
    Ok(services(domain)?
        .into_iter()
        .filter(|s| {
            args.topics.is_empty()
                || args
                    .topics
                    .iter()
                    .any(|g| glob_match(g.trim_start_matches('/'), s))
        })
        .filter(|s| recording::spec_for(s).is_some())
        .collect())
}

/// Attached: how often the domain's services are listed again for ones that appeared.
const SCAN: std::time::Duration = std::time::Duration::from_secs(1);

/// Attached: a topic and a tap for every selected service of `domain` that appeared since
/// the last look (a base station's tunnel mirrors the services as it learns of them). A
/// failure is logged and tried again at the next look; it never ends the recording.
fn add_new_services(
    args: &Args,
    domain: &str,
    node: &Node<ipc::Service>,
    rec: &mut Sink,
    wanted: &mut Vec<&'static str>,
    taps: &mut Vec<Box<dyn Tap>>,
) {
    let present = match selected(args, Some(domain)) {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!("listing the domain's services: {e:#}");
            return;
        }
    };
    for s in present {
        if wanted.contains(&s) {
            continue;
        }
        let Some(spec) = recording::spec_for(s) else {
            continue;
        };
        // the tap first: a service gone again leaves no topic behind
        let added = tap_for(node, s, rec.topic_count()).and_then(|tap| {
            let i = rec.add_topic(spec)?;
            debug_assert_eq!(i, taps.len());
            taps.push(tap);
            Ok(())
        });
        match added {
            Ok(()) => {
                tracing::info!(service = s, "recording a service that appeared");
                wanted.push(s);
            }
            Err(e) => tracing::warn!(service = s, "opening a service that appeared: {e:#}"),
        }
    }
}

/// Where the recorder runs: started by the launcher (its shell: the launch file names the
/// run), or attached to a domain (only the domain is known; SIGINT/SIGTERM stop it).
enum Session {
    Launched(Box<Shell>),
    Attached {
        node: Node<ipc::Service>,
        stop: Arc<AtomicBool>,
        domain: String,
    },
}

impl Session {
    fn open(args: &Args) -> Result<Self> {
        if !args.attach {
            return Ok(Session::Launched(Box::new(Shell::open(
                &args.shell,
                args.role(),
            )?)));
        }
        hexmesh_mesh::init_tracing();
        set_log_level(LogLevel::Error);
        let domain = args.shell.domain.clone().unwrap_or_default();
        let cfg = domain_config(&domain)?;
        let tap = if args.view.is_some() {
            "view"
        } else {
            "recorder-tap"
        };
        let node = create_node(&format!("{tap}-{}", std::process::id()), &cfg)?;
        // like the launcher's own recorder: never compete with the control path
        // SAFETY: setpriority on this process.
        unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)).context("signal handler")?;
        Ok(Session::Attached { node, stop, domain })
    }

    fn node(&self) -> &Node<ipc::Service> {
        match self {
            Session::Launched(s) => &s.node,
            Session::Attached { node, .. } => node,
        }
    }

    fn stopping(&self) -> bool {
        match self {
            Session::Launched(s) => s.stopping(),
            Session::Attached { stop, .. } => stop.load(Ordering::Relaxed),
        }
    }

    /// The domain whose services are discovered (attached only).
    fn domain(&self) -> Option<&str> {
        match self {
            Session::Launched(_) => None,
            Session::Attached { domain, .. } => Some(domain),
        }
    }

    /// The recording's metadata: the launch file, robot, terrain, seed and clock when
    /// launched; the domain when attached.
    fn meta(&self) -> Vec<(String, String)> {
        let version = ("version", env!("CARGO_PKG_VERSION").to_string());
        let meta = match self {
            Session::Attached { domain, .. } => vec![
                ("attached", "true".to_string()),
                ("domain", domain.clone()),
                version,
            ],
            Session::Launched(shell) => {
                let l = &shell.launch;
                let robot_text = std::fs::read_to_string(&l.robot_path).unwrap_or_default();
                let terrain_path = std::env::var_os("HEXMESH_TERRAIN")
                    .map(PathBuf::from)
                    .or(l.terrain_path.clone());
                let terrain_text = terrain_path
                    .as_ref()
                    .and_then(|p| std::fs::read_to_string(p).ok())
                    .unwrap_or_default();
                vec![
                    ("launch_file", l.path.display().to_string()),
                    ("launch", l.text.clone()),
                    ("robot", robot_text),
                    (
                        "terrain_file",
                        terrain_path.map_or(String::new(), |p| p.display().to_string()),
                    ),
                    ("terrain", terrain_text),
                    ("seed", shell.seed.to_string()),
                    ("clock", format!("{:?}", shell.clock).to_lowercase()),
                    version,
                ]
            }
        };
        meta.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
    }

    /// The robot file of the 3D view's frames: the launch file's, else `--robot`.
    fn robot(&self, args: &Args) -> Option<RobotModel> {
        let path = match self {
            Session::Launched(s) => s.launch.robot_path.clone(),
            Session::Attached { .. } => args.robot.clone(),
        };
        RobotModel::load(&path)
            .map_err(|e| tracing::warn!("no 3D frames and scene: {e}"))
            .ok()
    }

    /// Lockstep puts robot time on the timeline (a launched recorder knows the clock).
    fn clock(&self) -> Clock {
        Clock::new(
            matches!(self, Session::Launched(s) if s.clock == hexmesh_config::ClockMode::Lockstep),
        )
    }

    fn ready(&self) {
        if let Session::Launched(s) = self {
            s.ready();
        }
    }

    /// The run's counters: the launcher's statistics file, or stdout when attached.
    fn report(&self, args: &Args, json: &RunStats) -> Result<()> {
        match self {
            Session::Launched(s) => s.write_stats(args.role(), json),
            Session::Attached { .. } => {
                println!("{}", serde_json::to_string(json)?);
                Ok(())
            }
        }
    }
}

/// The services to record or serve; attached, waits for them (a base station's recorder may
/// start before the tunnel mirrors the mesh) up to the quiet period or the duration.
fn wanted_services(args: &Args, session: &Session) -> Result<Vec<&'static str>> {
    let mut wanted = selected(args, session.domain())?;
    if wanted.is_empty() && args.attach {
        tracing::info!(
            domain = session.domain().unwrap_or(""),
            "waiting for the mesh's services"
        );
        let t = Instant::now();
        while wanted.is_empty()
            && !session.stopping()
            && (args.quiet_s == 0.0 || t.elapsed().as_secs_f64() < args.quiet_s)
            && args
                .duration_s
                .is_none_or(|d| t.elapsed().as_secs_f64() < d)
        {
            std::thread::sleep(std::time::Duration::from_millis(200));
            wanted = selected(args, session.domain())?;
        }
    }
    if wanted.is_empty() {
        anyhow::bail!(
            "no mesh service to {}{}{} (is the mesh running in this domain?)",
            if args.view.is_some() {
                "serve"
            } else {
                "record"
            },
            if args.topics.is_empty() {
                ""
            } else {
                " matches --topics"
            },
            if args.attach && args.quiet_s > 0.0 {
                format!(" after {} s", args.quiet_s)
            } else {
                String::new()
            }
        );
    }
    Ok(wanted)
}

/// The live view on `--view`, else the recording `--output`.
fn open_sink(args: &Args, session: &Session, specs: Vec<recording::TopicSpec>) -> Result<Sink> {
    let (clock, robot) = (session.clock(), session.robot(args));
    Ok(match (&args.view, &args.output) {
        (Some(bind), _) => {
            let v = LiveView::start(bind, specs, clock, robot, args.rate_hz)?;
            // the address a client connects to, on stdout for whoever started the view
            println!("hexmesh:view {}", v.url());
            tracing::info!(port = v.port(), rate_hz = args.rate_hz, "live view serving");
            Sink::Live(Box::new(v))
        }
        (None, Some(out)) => {
            let rotation = Rotation::new(args.rotate_s, args.rotate_mb);
            Sink::File(Box::new(Recording::create(
                out,
                session.meta(),
                specs,
                clock,
                robot,
                rotation,
            )?))
        }
        (None, None) => unreachable!("clap requires one"),
    })
}

/// Passes until stopped, the duration or (attached) the quiet period; attached, services
/// that appear are added every [`SCAN`].
fn record(
    args: &Args,
    session: &Session,
    rec: &mut Sink,
    wanted: &mut Vec<&'static str>,
    taps: &mut Vec<Box<dyn Tap>>,
    t0: Instant,
) -> Result<()> {
    let node = session.node();
    let mut wake = wake_listener(node);
    if wake.is_none() {
        tracing::info!("no estimator event in the domain: passes every 10 ms");
    }
    let mut last_sample = Instant::now();
    let mut last_scan = Instant::now();
    while !session.stopping()
        && args
            .duration_s
            .is_none_or(|d| t0.elapsed().as_secs_f64() < d)
    {
        let pass = hexmesh_mesh::now_ns();
        match &wake {
            Some(l) => {
                hexmesh_mesh::wait_until(l, pass + IDLE_NS);
            }
            None => {
                hexmesh_mesh::poll_until(&[], pass + BATCH_NS)?;
            }
        }
        let pass = hexmesh_mesh::now_ns();
        let mut got = 0;
        for t in taps.iter_mut() {
            got += t.poll(rec)?;
        }
        if got > 0 {
            last_sample = Instant::now();
        } else if args.attach
            && args.quiet_s > 0.0
            && last_sample.elapsed().as_secs_f64() >= args.quiet_s
        {
            tracing::info!(
                quiet_s = args.quiet_s,
                "the mesh published nothing for the quiet period (it ended): finalising"
            );
            break;
        }
        rec.end_pass()?;
        if let Some(d) = session.domain() {
            if last_scan.elapsed() >= SCAN {
                last_scan = Instant::now();
                add_new_services(args, d, node, rec, wanted, taps);
                if wake.is_none() {
                    wake = wake_listener(node);
                }
            }
        }
        if got > 0 {
            hexmesh_mesh::poll_until(&[], pass + BATCH_NS)?;
        }
    }
    for t in taps.iter_mut() {
        t.poll(rec)?;
    }
    Ok(())
}

fn main() -> Result<std::process::ExitCode> {
    let args = Args::parse();
    if args.view.is_some() && std::env::var_os("RUST_LOG").is_none() {
        // the WebSocket server logs every message it could not send to a client that went
        // away (hundreds of lines); the live view says itself when clients come and go
        std::env::set_var("RUST_LOG", "info,foxglove=off");
    }
    let session = Session::open(&args)?;
    let mut wanted = wanted_services(&args, &session)?;
    let specs = wanted
        .iter()
        .filter_map(|s| recording::spec_for(s))
        .collect();
    let mut taps = wanted
        .iter()
        .enumerate()
        .map(|(i, s)| tap_for(session.node(), s, i))
        .collect::<Result<Vec<_>>>()?;
    let mut rec = open_sink(&args, &session, specs)?;
    session.ready();
    tracing::info!(
        topics = taps.len(),
        attach = args.attach,
        "recorder running"
    );
    // a write that fails (a full disk, a removed directory) ends the recording, not the mesh:
    // the failure is logged with its cause and reported (exit code 3: not restarted)
    let t0 = Instant::now();
    let failed = |e: anyhow::Error| (format!("{e:#}"), t0.elapsed().as_secs_f64());
    let mut failure = record(&args, &session, &mut rec, &mut wanted, &mut taps, t0)
        .err()
        .map(failed);
    if let Some((cause, at_s)) = &failure {
        tracing::error!(at_s, "recording failed: {cause}; the mesh is not affected");
    }
    let (stats, done) = match rec {
        Sink::File(r) => (r.stats(), r.finish().map(|_| ())),
        Sink::Live(v) => {
            tracing::info!(sent = v.sent(), "live view stopping");
            (v.stats(), v.finish())
        }
    };
    if failure.is_none() {
        failure = done.err().map(failed);
    }
    // a failed file holds what its closed chunks hold: up to about 1 s before `failed_at_s`
    let json = RunStats {
        stats,
        failed: failure.as_ref().map(|f| f.0.clone()),
        failed_at_s: failure.as_ref().map(|f| f.1),
    };
    session.report(&args, &json)?;
    // returned, not exited: the subscribers and the node are dropped on the way out, so that
    // no publisher of a lockstep mesh waits for this recorder's buffers any more
    Ok(if failure.is_some() {
        std::process::ExitCode::from(3)
    } else {
        std::process::ExitCode::SUCCESS
    })
}
