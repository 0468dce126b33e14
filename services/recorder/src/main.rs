//! recorder: subscribes to the mesh's services and writes MCAP. Started by the launcher, or
//! attached to a running mesh (`--attach`, what `hexmesh record` runs): then it discovers the
//! domain's services itself. Wakes on the estimator's event and takes every sample since its
//! last pass, at most every 10 ms (never on the critical path: a slow recorder only overflows
//! its own buffers, which the gap counters show), closes a chunk every second, rotates by size
//! or duration, finalises on SIGTERM.

use anyhow::{Context, Result};
use clap::Parser;
use hexmesh_mesh::{create_node, domain_config, Shell, ShellArgs, Sub};
use hexmesh_robot::RobotModel;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory;
use ipc_types::{
    names, GroundTruth, IoStats, LegCommand, LegSetpoint, Obstacles, RobotState, TerrainEstimate,
};
use mcap::records::MessageHeader;
use recorder::foxglove;
use recorder::join::{Sample, SceneJoin, Snapshot};
use recorder::{
    glob_match, mcap_writer, next_free_path, run_metadata, schema_of, GapCounter, RecorderStats,
    RecorderStatsMessage, Rotation, RunStats, TopicStats,
};
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

type Writer = mcap::Writer<BufWriter<File>>;

#[derive(Parser)]
#[command(about = "hexmesh recorder: the mesh's samples to MCAP")]
struct Args {
    /// Output file; an existing file is never overwritten (`-1`, `-2`, ... are appended).
    #[arg(long, env = "HEXMESH_RECORD")]
    output: PathBuf,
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

trait Tap {
    /// Adds the tap's schema and channel to a (new) file.
    fn register(&mut self, w: &mut Writer) -> Result<()>;
    fn poll(&mut self, w: &mut Writer, clock: &Clock, join: &mut SceneJoin) -> Result<usize>;
    fn counter(&self) -> (&str, GapCounter);
}

struct TopicTap<T: Debug + ZeroCopySend + 'static> {
    topic: String,
    type_name: &'static str,
    sub: Sub<T>,
    channel: u16,
    gaps: GapCounter,
    /// Per-cycle topics also count skipped cycles; event topics (obstacles) do not.
    per_cycle: bool,
    buf: Vec<u8>,
}

/// The recording's times. Host monotonic to wall-clock ns, fixed at start; and in lockstep
/// robot time on the timeline: a sample's log time is the recorder's start plus the robot
/// time of its cycle, so that a 15 s run is 15 s long whatever it took to compute. In
/// realtime (and attached) the log time is when the sample arrived.
struct Clock {
    offset: i128,
    /// Lockstep: the wall time robot time 0 is put at.
    robot_base: Option<u64>,
    /// The newest robot time seen (log lines and counters have none of their own).
    latest_robot: std::cell::Cell<u64>,
}

impl Clock {
    fn new(robot_time: bool) -> Self {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i128;
        Clock {
            offset: wall - hexmesh_mesh::now_ns() as i128,
            robot_base: robot_time.then_some(wall.max(0) as u64),
            latest_robot: std::cell::Cell::new(0),
        }
    }
    fn wall(&self, mono: u64) -> u64 {
        (mono as i128 + self.offset).max(0) as u64
    }
    /// The log time of a sample of robot time `robot_ns` (`None`: the newest seen).
    fn log_time(&self, robot_ns: Option<u64>) -> u64 {
        match self.robot_base {
            Some(base) => {
                let r = robot_ns.unwrap_or(self.latest_robot.get());
                self.latest_robot.set(self.latest_robot.get().max(r));
                base + r
            }
            None => self.wall(hexmesh_mesh::now_ns()),
        }
    }
    /// The stamp of a derived message (the 3D view) of the state `s`.
    fn stamp(&self, s: &RobotState) -> u64 {
        match self.robot_base {
            Some(base) => base + s.header.robot_time_ns,
            None => self.wall(s.header.publish_time_ns),
        }
    }
}

impl<T> Tap for TopicTap<T>
where
    T: Debug + ZeroCopySend + Copy + serde::Serialize + schemars::JsonSchema + Sample + 'static,
{
    fn register(&mut self, w: &mut Writer) -> Result<()> {
        let schema = w.add_schema(self.type_name, "jsonschema", &schema_of::<T>())?;
        self.channel = w.add_channel(schema, &self.topic, "json", &BTreeMap::new())?;
        Ok(())
    }

    fn poll(&mut self, w: &mut Writer, clock: &Clock, join: &mut SceneJoin) -> Result<usize> {
        let mut n = 0;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            let v: T = *s.payload();
            let count = s.user_header().count;
            drop(s);
            v.join(join);
            self.gaps
                .observe(count, self.per_cycle.then_some(v.header().seq));
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &v)?;
            let h = MessageHeader {
                channel_id: self.channel,
                // the publisher's count: a reader sees losses as sequence jumps
                sequence: count as u32,
                log_time: clock.log_time(Some(v.header().robot_time_ns)),
                publish_time: clock.wall(v.header().publish_time_ns),
            };
            w.write_to_known_channel(&h, &self.buf)?;
            n += 1;
        }
        Ok(n)
    }
    fn counter(&self) -> (&str, GapCounter) {
        (&self.topic, self.gaps)
    }
}

/// A subscriber on an existing service (the launcher, or whoever started the mesh, created
/// it), with the service's largest buffer.
fn open_sub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
) -> Result<Sub<T>> {
    let sn = ServiceName::new(service).map_err(|e| anyhow::anyhow!("{service}: {e:?}"))?;
    let factory = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .user_header::<ipc_types::SampleCount>()
        .open()
        .map_err(|e| anyhow::anyhow!("opening service {service}: {e:?}"))?;
    let buffer = factory.static_config().subscriber_max_buffer_size();
    factory
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber on {service}: {e:?}"))
}

fn open_tap<T>(
    node: &Node<ipc::Service>,
    service: &str,
    type_name: &'static str,
    per_cycle: bool,
) -> Result<Box<dyn Tap>>
where
    T: Debug + ZeroCopySend + Copy + serde::Serialize + schemars::JsonSchema + Sample + 'static,
{
    let sub = open_sub::<T>(node, service)?;
    Ok(Box::new(TopicTap {
        topic: format!("/{service}"),
        type_name,
        sub,
        channel: 0,
        gaps: GapCounter::default(),
        per_cycle,
        buf: Vec::with_capacity(4096),
    }))
}

/// `hexmesh/log` to `foxglove.Log` on `/log`.
struct LogTap {
    sub: Sub<ipc_types::LogLine>,
    channel: u16,
    gaps: GapCounter,
    buf: Vec<u8>,
}

impl Tap for LogTap {
    fn register(&mut self, w: &mut Writer) -> Result<()> {
        let schema = w.add_schema("foxglove.Log", "jsonschema", &schema_of::<foxglove::Log>())?;
        self.channel = w.add_channel(schema, "/log", "json", &BTreeMap::new())?;
        Ok(())
    }

    fn poll(&mut self, w: &mut Writer, clock: &Clock, _: &mut SceneJoin) -> Result<usize> {
        let mut n = 0;
        while let Some(s) = self
            .sub
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            let count = s.user_header().count;
            let l = *s.payload();
            drop(s);
            self.gaps.observe(count, None);
            let t = clock.wall(l.header.publish_time_ns);
            let at = clock.log_time(None);
            let log = foxglove::Log {
                timestamp: foxglove::Time::from_ns(at),
                level: l.level.clamp(1, 5) as u8,
                message: l.message().to_string(),
                name: l.name().to_string(),
                file: String::new(),
                line: 0,
            };
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &log)?;
            let h = MessageHeader {
                channel_id: self.channel,
                sequence: count as u32,
                log_time: at,
                publish_time: t,
            };
            w.write_to_known_channel(&h, &self.buf)?;
            n += 1;
        }
        Ok(n)
    }

    fn counter(&self) -> (&str, GapCounter) {
        ("/log", self.gaps)
    }
}

/// The tap for one of the mesh's services, by name.
fn tap_for(node: &Node<ipc::Service>, service: &str) -> Option<Result<Box<dyn Tap>>> {
    let s = service;
    Some(match s {
        _ if s == names::ROBOT_STATE => open_tap::<RobotState>(node, s, "hexmesh.RobotState", true),
        _ if s == names::IO_STATS => open_tap::<IoStats>(node, s, "hexmesh.IoStats", true),
        _ if s == names::EST_TERRAIN => {
            open_tap::<TerrainEstimate>(node, s, "hexmesh.TerrainEstimate", true)
        }
        _ if s == names::TRUTH => open_tap::<GroundTruth>(node, s, "hexmesh.GroundTruth", true),
        _ if s == names::OBSTACLES => open_tap::<Obstacles>(node, s, "hexmesh.Obstacles", false),
        _ if names::PLAN_LEG.contains(&s) => {
            open_tap::<LegSetpoint>(node, s, "hexmesh.LegSetpoint", true)
        }
        _ if names::LEG_COMMAND.contains(&s) => {
            open_tap::<LegCommand>(node, s, "hexmesh.LegCommand", true)
        }
        _ if s == names::LOG => open_log(node),
        _ => return None,
    })
}

fn open_log(node: &Node<ipc::Service>) -> Result<Box<dyn Tap>> {
    let sub = open_sub::<ipc_types::LogLine>(node, names::LOG)?;
    Ok(Box::new(LogTap {
        sub,
        channel: 0,
        gaps: GapCounter::default(),
        buf: Vec::new(),
    }))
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
fn services(attach_domain: Option<&str>) -> Result<Vec<String>> {
    let mut known: Vec<String> = [
        names::ROBOT_STATE,
        names::IO_STATS,
        names::EST_TERRAIN,
        names::TRUTH,
        names::OBSTACLES,
        names::LOG,
    ]
    .iter()
    .chain(names::PLAN_LEG.iter())
    .chain(names::LEG_COMMAND.iter())
    .map(|s| s.to_string())
    .collect();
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
        known.retain(|k| present.contains(k));
    }
    Ok(known)
}

fn stats_of(taps: &[Box<dyn Tap>], files: &[PathBuf]) -> RecorderStats {
    RecorderStats {
        topics: taps
            .iter()
            .map(|t| {
                let (name, g) = t.counter();
                (
                    name.to_string(),
                    TopicStats {
                        messages: g.messages,
                        gaps: g.gaps,
                        missing: g.missing,
                        skipped: g.skipped,
                        restarts: g.restarts,
                    },
                )
            })
            .collect(),
        files: files.iter().map(|p| p.display().to_string()).collect(),
    }
}

/// One output file: its writer, the recorder-stats channel, and where it started.
struct Out {
    w: Writer,
    stats_channel: u16,
    tf_channel: u16,
    scene_channel: u16,
    stats_seq: u32,
    path: PathBuf,
    opened: Instant,
}

fn open_out(path: &Path, meta: &[(&str, String)], taps: &mut [Box<dyn Tap>]) -> Result<Out> {
    let path = next_free_path(path);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = mcap_writer(BufWriter::with_capacity(1 << 20, file))?;
    w.write_metadata(&run_metadata(meta))?;
    for t in taps.iter_mut() {
        t.register(&mut w)?;
    }
    let schema = w.add_schema(
        "hexmesh.RecorderStats",
        "jsonschema",
        &schema_of::<RecorderStatsMessage>(),
    )?;
    let stats_channel =
        w.add_channel(schema, "/hexmesh/recorder/stats", "json", &BTreeMap::new())?;
    let schema = w.add_schema(
        "foxglove.FrameTransforms",
        "jsonschema",
        &schema_of::<foxglove::FrameTransforms>(),
    )?;
    let tf_channel = w.add_channel(schema, "/tf", "json", &BTreeMap::new())?;
    let schema = w.add_schema(
        "foxglove.SceneUpdate",
        "jsonschema",
        &schema_of::<foxglove::SceneUpdate>(),
    )?;
    let scene_channel = w.add_channel(schema, "/scene", "json", &BTreeMap::new())?;
    tracing::info!(output = %path.display(), "recording");
    Ok(Out {
        w,
        stats_channel,
        tf_channel,
        scene_channel,
        stats_seq: 0,
        path,
        opened: Instant::now(),
    })
}

impl Out {
    fn write_stats(&mut self, clock: &Clock, stats: &RecorderStats) -> Result<()> {
        self.stats_seq += 1;
        let now = clock.log_time(None);
        let h = MessageHeader {
            channel_id: self.stats_channel,
            sequence: self.stats_seq,
            log_time: now,
            publish_time: now,
        };
        self.w
            .write_to_known_channel(&h, &serde_json::to_vec(&RecorderStatsMessage::from(stats))?)?;
        Ok(())
    }

    /// The 3D view's frames and scene of the newest state.
    fn write_derived(
        &mut self,
        clock: &Clock,
        robot: &RobotModel,
        v: &Snapshot,
        seq: u32,
    ) -> Result<()> {
        let s = &v.state;
        let (at, t) = (clock.stamp(s), clock.wall(s.header.publish_time_ns));
        let tfs = foxglove::transforms(robot, s, v.truth.as_ref(), at);
        let scene = foxglove::scene(robot, s, Some(&v.estimate), v.obstacles.as_ref(), at);
        for (channel, body) in [
            (self.tf_channel, serde_json::to_vec(&tfs)?),
            (self.scene_channel, serde_json::to_vec(&scene)?),
        ] {
            let h = MessageHeader {
                channel_id: channel,
                sequence: seq,
                log_time: at,
                publish_time: t,
            };
            self.w.write_to_known_channel(&h, &body)?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<PathBuf> {
        self.w.finish()?;
        let out = self.w.into_inner();
        out.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        tracing::info!(output = %self.path.display(), "recording finalised");
        Ok(self.path)
    }
}

fn main() -> Result<std::process::ExitCode> {
    let args = Args::parse();
    // launched: the launch file names the run; attached: only the domain is known
    let (node, shell, stop, meta, domain) = if args.attach {
        hexmesh_mesh::init_tracing();
        set_log_level(LogLevel::Error);
        let domain = args.shell.domain.clone().unwrap_or_default();
        let cfg = domain_config(&domain)?;
        let node = create_node(&format!("recorder-tap-{}", std::process::id()), &cfg)?;
        // like the launcher's own recorder: never compete with the control path
        // SAFETY: setpriority on this process.
        unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)).context("signal handler")?;
        let meta = vec![
            ("attached", "true".to_string()),
            ("domain", domain.clone()),
            ("version", env!("CARGO_PKG_VERSION").to_string()),
        ];
        (Some(node), None, Some(stop), meta, Some(domain))
    } else {
        let shell = Shell::open(&args.shell, "recorder")?;
        let l = &shell.launch;
        let robot_text = std::fs::read_to_string(&l.robot_path).unwrap_or_default();
        let terrain_path = std::env::var_os("HEXMESH_TERRAIN")
            .map(PathBuf::from)
            .or(l.terrain_path.clone());
        let terrain_text = terrain_path
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .unwrap_or_default();
        let meta = vec![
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
            ("version", env!("CARGO_PKG_VERSION").to_string()),
        ];
        (None, Some(shell), None, meta, None)
    };
    let node = node
        .as_ref()
        .or(shell.as_ref().map(|s| &s.node))
        .expect("one of them");
    let stopping = || {
        stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed))
            || shell.as_ref().is_some_and(|s| s.stopping())
    };
    let mut taps: Vec<Box<dyn Tap>> = Vec::new();
    for s in services(domain.as_deref())? {
        if !args.topics.is_empty()
            && !args
                .topics
                .iter()
                .any(|g| glob_match(g.trim_start_matches('/'), &s))
        {
            continue;
        }
        if let Some(t) = tap_for(node, &s) {
            taps.push(t?);
        }
    }
    // robot/state is polled first in every pass: whatever sensor-io published before a state
    // (the obstacle report of its cycle) is then seen in the same pass, so the 3D view that
    // state completes is drawn from the same samples in every run
    let state_topic = format!("/{}", names::ROBOT_STATE);
    taps.sort_by_key(|t| t.counter().0 != state_topic);
    if taps.is_empty() {
        anyhow::bail!(
            "no mesh service to record{} (is the mesh running in this domain?)",
            if args.topics.is_empty() {
                ""
            } else {
                " matches --topics"
            }
        );
    }
    let robot_path = shell
        .as_ref()
        .map_or(args.robot.clone(), |s| s.launch.robot_path.clone());
    let robot = match RobotModel::load(&robot_path) {
        Ok(r) => Some(r),
        Err(e) => {
            tracing::warn!("no 3D frames and scene: {e}");
            None
        }
    };
    let mut join = SceneJoin::new(
        taps.iter()
            .any(|t| t.counter().0 == format!("/{}", names::TRUTH)),
    );
    let mut derived_seq = 0u32;
    // lockstep: robot time on the timeline (a launched recorder knows the clock)
    let clock = Clock::new(
        shell
            .as_ref()
            .is_some_and(|s| s.clock == hexmesh_config::ClockMode::Lockstep),
    );
    let mut files = Vec::new();
    let mut out = open_out(&args.output, &meta, &mut taps)?;
    if let Some(s) = &shell {
        s.ready();
    }
    tracing::info!(
        topics = taps.len(),
        attach = args.attach,
        "recorder running"
    );
    let wake = wake_listener(node);
    if wake.is_none() {
        tracing::info!("no estimator event in the domain: passes every 10 ms");
    }
    let t0 = Instant::now();
    let mut last_flush = Instant::now();
    let mut last_sample = Instant::now();
    let rotation = Rotation::new(args.rotate_s, args.rotate_mb);
    // a write that fails (a full disk, a removed directory) ends the recording, not the mesh:
    // the failure is logged with its cause and reported (exit code 3: not restarted)
    let mut run = || -> Result<()> {
        while !stopping()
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
                got += t.poll(&mut out.w, &clock, &mut join)?;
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
            // the 3D view at 50 Hz of robot time
            let pending = join.ready(false);
            if let Some(r) = &robot {
                for p in &pending {
                    derived_seq += 1;
                    out.write_derived(&clock, r, p, derived_seq)?;
                }
            }
            if last_flush.elapsed() >= Duration::from_secs(1) {
                let all: Vec<PathBuf> = files.iter().chain([&out.path]).cloned().collect();
                out.write_stats(&clock, &stats_of(&taps, &all))?;
                out.w.flush()?; // closes the chunk: a killed recorder loses at most this second
                last_flush = Instant::now();
                let size = std::fs::metadata(&out.path).map_or(0, |m| m.len());
                if rotation.due(out.opened.elapsed().as_secs_f64(), size) {
                    let done =
                        std::mem::replace(&mut out, open_out(&args.output, &meta, &mut taps)?);
                    files.push(done.finish()?);
                }
            }
            if got > 0 {
                hexmesh_mesh::poll_until(&[], pass + BATCH_NS)?;
            }
        }
        for t in taps.iter_mut() {
            t.poll(&mut out.w, &clock, &mut join)?;
        }
        if let Some(r) = &robot {
            for p in &join.ready(true) {
                derived_seq += 1;
                out.write_derived(&clock, r, p, derived_seq)?;
            }
        }
        Ok(())
    };
    let failure = run()
        .err()
        .map(|e| (format!("{e:#}"), t0.elapsed().as_secs_f64()));
    if let Some((cause, at_s)) = &failure {
        tracing::error!(at_s, "recording failed: {cause}; the mesh is not affected");
    }
    let all: Vec<PathBuf> = files.iter().chain([&out.path]).cloned().collect();
    let stats = stats_of(&taps, &all);
    let mut failure = failure;
    if failure.is_none() {
        let end = out.write_stats(&clock, &stats).and_then(|()| out.finish());
        match end {
            Ok(f) => files.push(f),
            Err(e) => failure = Some((format!("{e:#}"), t0.elapsed().as_secs_f64())),
        }
    }
    // a failed file holds what its closed chunks hold: up to about 1 s before `failed_at_s`
    let json = RunStats {
        stats,
        failed: failure.as_ref().map(|f| f.0.clone()),
        failed_at_s: failure.as_ref().map(|f| f.1),
    };
    if let Some(s) = &shell {
        s.write_stats("recorder", &json)?;
    } else {
        // attached: the counters on stdout, for whoever attached it
        println!("{}", serde_json::to_string(&json)?);
    }
    // returned, not exited: the subscribers and the node are dropped on the way out, so that
    // no publisher of a lockstep mesh waits for this recorder's buffers any more
    Ok(if failure.is_some() {
        std::process::ExitCode::from(3)
    } else {
        std::process::ExitCode::SUCCESS
    })
}
