//! What every hexmesh process shell shares: its command line, the iceoryx2 domain, opening the
//! mesh's services with the capacities from the launch file, the readiness line, and the
//! termination flag. No control logic lives here.

pub mod gather;

pub use gather::Gather;

// the cycle's types, clock and statistics live below the shells (the libraries use them)
pub use hexmesh_cycle::{
    clock_ns, now_ns, poll_until, read_stats, sleep_until, Input, SeqRing, SteadyStats, WaitStats,
};

use anyhow::{Context, Result};
use hexmesh_config::{ClockMode, Launch, ServicesSection};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ipc_types::SampleCount;
use std::fmt::Debug;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A publisher and its running sample count (the samples' user header).
pub struct Pub<T: Debug + ZeroCopySend + 'static> {
    port: Publisher<ipc::Service, T, SampleCount>,
    count: std::cell::Cell<u64>,
}
pub type Sub<T> = Subscriber<ipc::Service, T, SampleCount>;
pub type PubSub<T> = publish_subscribe::PortFactory<ipc::Service, T, SampleCount>;
pub type Event = event::PortFactory<ipc::Service>;
pub type Listen = Listener<ipc::Service>;
pub type Notify = Notifier<ipc::Service>;

/// Arguments every mesh process takes; the launcher passes them as environment variables.
#[derive(Debug, Clone, clap::Args)]
pub struct ShellArgs {
    /// Launch file holding this service's section.
    #[arg(long, env = "HEXMESH_LAUNCH", default_value = "launch.toml")]
    pub launch: PathBuf,
    /// Clock mode; defaults to the launch file's.
    #[arg(long, env = "HEXMESH_CLOCK")]
    pub clock: Option<ClockMode>,
    /// Seed; defaults to the launch file's.
    #[arg(long, env = "HEXMESH_SEED")]
    pub seed: Option<u64>,
    /// iceoryx2 domain; defaults to the launch file's.
    #[arg(long, env = "HEXMESH_DOMAIN")]
    pub domain: Option<String>,
    /// Directory for this run's statistics files.
    #[arg(long, env = "HEXMESH_RUN_DIR")]
    pub run_dir: Option<PathBuf>,
}

/// A process's view of the mesh: its launch file, node and the termination flag.
pub struct Shell {
    pub launch: Launch,
    pub clock: ClockMode,
    pub seed: u64,
    /// The iceoryx2 domain ("" = iceoryx2's default).
    pub domain: String,
    pub node: Node<ipc::Service>,
    pub run_dir: Option<PathBuf>,
    /// The node's name (`planner`, `leg-ctrl-3`, ...).
    pub name: String,
    stop: Arc<AtomicBool>,
}

/// How log lines are written (`HEXMESH_LOG_FORMAT`, `hexmesh --log-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Text,
    /// One JSON object per line: `timestamp`, `level`, `fields` (`message` and the rest).
    Json,
}

impl LogFormat {
    pub fn as_str(self) -> &'static str {
        match self {
            LogFormat::Text => "text",
            LogFormat::Json => "json",
        }
    }
}

/// Logs to stderr at `RUST_LOG`'s level (default info), as text or, with
/// `HEXMESH_LOG_FORMAT=json`, as JSON lines.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    let _ = if std::env::var("HEXMESH_LOG_FORMAT").is_ok_and(|v| v == "json") {
        fmt.json().try_init()
    } else {
        fmt.try_init()
    };
}

/// The iceoryx2 configuration of a domain: "" is iceoryx2's default, else prefix `iox2_<d>_`.
/// `HEXMESH_IOX2_ROOT` moves iceoryx2's root directory (default `/tmp/iceoryx2/`), as a
/// second host has its own.
pub fn domain_config(domain: &str) -> Result<Config> {
    let mut cfg = Config::default();
    if let Ok(root) = std::env::var("HEXMESH_IOX2_ROOT") {
        let mut root = root;
        if !root.ends_with('/') {
            root.push('/');
        }
        let path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| anyhow::anyhow!("HEXMESH_IOX2_ROOT `{root}`: {e:?}"))?;
        cfg.global.set_root_path(&path);
    }
    if !domain.is_empty() {
        let prefix = format!("iox2_{domain}_");
        cfg.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| anyhow::anyhow!("invalid domain `{domain}`: {e:?}"))?;
    }
    Ok(cfg)
}

/// A node of the mesh: named, in the given domain, with iceoryx2's signal handling off (each
/// process watches SIGINT/SIGTERM itself and stops at a point of its choosing).
pub fn create_node(name: &str, cfg: &Config) -> Result<Node<ipc::Service>> {
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| anyhow::anyhow!("node name {name}: {e:?}"))?)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("creating node {name}: {e:?}"))
}

/// Inputs stamped with the cycle they belong to, read through a [`SeqRing`] each: a consumer
/// asks for exactly the samples of cycle `seq` and waits for them up to a limit (lockstep), or
/// takes the newest one before it, flagged stale (realtime, or a producer that is gone). `K`
/// services share one event (the six legs' setpoints, say).
pub struct CycleInputs<T: Debug + ZeroCopySend + Copy + 'static, const N: usize, const K: usize> {
    subs: [Sub<T>; K],
    event: Listen,
    rings: [SeqRing<T, N>; K],
    seq_of: fn(&T) -> u64,
    waits: WaitStats,
}

/// One input of its own event: [`CycleInputs`] of one service.
pub type CycleInput<T, const N: usize> = CycleInputs<T, N, 1>;

impl<T: Debug + ZeroCopySend + Copy + 'static, const N: usize, const K: usize>
    CycleInputs<T, N, K>
{
    pub fn many(subs: [Sub<T>; K], event: Listen, seq_of: fn(&T) -> u64) -> Self {
        CycleInputs {
            subs,
            event,
            rings: core::array::from_fn(|_| SeqRing::default()),
            seq_of,
            waits: WaitStats::default(),
        }
    }

    /// How the waits of [`CycleInputs::get_all`] ended so far.
    pub fn waits(&self) -> WaitStats {
        self.waits
    }

    fn take(&mut self) -> usize {
        let seq_of = self.seq_of;
        let mut n = 0;
        for (sub, ring) in self.subs.iter().zip(self.rings.iter_mut()) {
            n += drain(sub, |v| ring.insert(seq_of(v), *v));
        }
        n
    }

    fn complete(&self, seq: u64) -> bool {
        self.rings.iter().all(|r| r.exact(seq).is_some())
    }

    /// The samples of cycle `seq`, waiting for all at most `max_wait` while `!stopping()`.
    pub fn get_all(
        &mut self,
        seq: u64,
        max_wait: Duration,
        stopping: impl Fn() -> bool,
    ) -> [Input<T>; K] {
        self.take();
        let start = std::time::Instant::now();
        while !self.complete(seq) && !stopping() {
            let left = max_wait.saturating_sub(start.elapsed());
            if left.is_zero() {
                // realtime asks with no wait: taking what is there is not a timeout
                if !max_wait.is_zero() {
                    self.waits.timed_out += 1;
                }
                break;
            }
            let notified = wait(&self.event, left);
            self.take();
            if !notified && start.elapsed() >= max_wait {
                // ended at its limit: lost its wake-up if what it waited for is there now
                // and its notification does not follow
                self.waits.timed_out += 1;
                // only reached with a wait to run out: lockstep (realtime asks with none)
                if self.complete(seq) {
                    if told_late(&self.event, LATE_NOTIFY) {
                        self.waits.late_notifications += 1;
                    } else {
                        self.waits.lost_wakeups += 1;
                    }
                }
                break;
            }
        }
        core::array::from_fn(|k| self.rings[k].input(seq))
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static, const N: usize> CycleInputs<T, N, 1> {
    pub fn new(sub: Sub<T>, event: Listen, seq_of: fn(&T) -> u64) -> Self {
        Self::many([sub], event, seq_of)
    }

    /// The sample of cycle `seq`, waiting for it at most `max_wait` while `!stopping()`.
    pub fn get(&mut self, seq: u64, max_wait: Duration, stopping: impl Fn() -> bool) -> Input<T> {
        let [v] = self.get_all(seq, max_wait, stopping);
        v
    }
}

impl Shell {
    /// Loads the launch file, installs the SIGINT/SIGTERM flag and creates the node `name`.
    pub fn open(args: &ShellArgs, name: &str) -> Result<Self> {
        init_tracing();
        set_log_level(LogLevel::Error);
        let launch = Launch::load(&args.launch)?;
        let (clock, seed, domain) = launch.resolve(args.clock, args.seed, args.domain.as_deref());
        let cfg = domain_config(&domain)?;
        precise_timers();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)).context("signal handler")?;
        let node = create_node(name, &cfg)?;
        Ok(Shell {
            launch,
            clock,
            seed,
            domain: domain.clone(),
            node,
            run_dir: args.run_dir.clone(),
            name: name.into(),
            stop,
        })
    }

    pub fn services(&self) -> &ServicesSection {
        &self.launch.file.services
    }

    /// True once SIGINT or SIGTERM arrived.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    pub fn pubsub<T: Debug + ZeroCopySend + 'static>(&self, name: &str) -> Result<PubSub<T>> {
        open_pubsub(&self.node, name, self.services(), self.clock)
    }

    pub fn event(&self, name: &str) -> Result<Event> {
        open_event(&self.node, name, self.services())
    }

    pub fn publisher<T: Debug + ZeroCopySend + 'static>(&self, name: &str) -> Result<Pub<T>> {
        publisher(&self.node, name, self.services(), self.clock)
    }

    pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
        buffer: usize,
    ) -> Result<Sub<T>> {
        self.pubsub::<T>(name)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| anyhow::anyhow!("subscriber on {name}: {e:?}"))
    }

    pub fn listener(&self, name: &str) -> Result<Listen> {
        self.event(name)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("listener on {name}: {e:?}"))
    }

    pub fn notifier(&self, name: &str) -> Result<Notify> {
        self.event(name)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("notifier on {name}: {e:?}"))
    }

    /// Tells the launcher this process is set up.
    pub fn ready(&self) {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "hexmesh:ready");
        let _ = out.flush();
    }

    /// Writes `<run_dir>/<file>.json`, if the run has a directory.
    pub fn write_stats<S: serde::Serialize>(&self, file: &str, stats: &S) -> Result<()> {
        if let Some(dir) = &self.run_dir {
            write_json(dir, file, stats)?;
        }
        Ok(())
    }

    /// Writes how this process's waits ended, per input (`waits-<name>-<pid>.json`: one file
    /// per process instance, so a restarted one adds its own); the summary adds them up.
    pub fn write_waits(&self, waits: &[(&str, WaitStats)]) -> Result<()> {
        let mut map: std::collections::BTreeMap<String, WaitStats> =
            waits.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        if receive_errors() > 0 {
            let e = map.entry("receive".into()).or_default();
            e.receive_errors = receive_errors();
        }
        self.write_stats(
            &format!("{WAITS_PREFIX}{}-{}", self.name, std::process::id()),
            &map,
        )
    }

    /// Lockstep waits this long for an input it must have; realtime never waits.
    pub fn input_wait(&self, lockstep_ms: u64) -> Duration {
        match self.clock {
            ClockMode::Lockstep => Duration::from_millis(lockstep_ms),
            ClockMode::Realtime => Duration::ZERO,
        }
    }

    /// How long an idle wait that ran out with samples found waits for their notification
    /// before it books a lost wake-up: [`LATE_NOTIFY`] in lockstep, none in realtime (a
    /// pending one is still taken; the 1 kHz loop waits only in its wait).
    pub fn late_notify(&self) -> Duration {
        match self.clock {
            ClockMode::Lockstep => LATE_NOTIFY,
            ClockMode::Realtime => Duration::ZERO,
        }
    }
}

/// Statistics files of [`Shell::write_waits`] start with this.
pub const WAITS_PREFIX: &str = "waits-";

/// Writes a statistics file `FILE.json` into `dir` whole ([`hexmesh_cycle::write_json`]).
pub fn write_json<S: serde::Serialize>(dir: &Path, file: &str, stats: &S) -> Result<()> {
    hexmesh_cycle::write_json(dir, file, stats)
        .with_context(|| format!("writing {}/{file}.json", dir.display()))
}

/// Retries of 100 us a lockstep publisher makes for a full subscriber before it discards.
pub const LOCKSTEP_BACKPRESSURE_RETRIES: u64 = hexmesh_config::LOCKSTEP_BACKPRESSURE_MAX_MS * 10;

/// Opens (or creates) a pub/sub service with the mesh's capacities. Realtime: a full
/// subscriber buffer overwrites its oldest sample, so a slow subscriber (the recorder) costs the
/// publisher nothing. Lockstep: no overflow; publishers wait for it (bounded), so a lockstep
/// recording is complete and reproducible.
pub fn open_pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    s: &ServicesSection,
    clock: ClockMode,
) -> Result<PubSub<T>> {
    let sn = ServiceName::new(name).map_err(|e| anyhow::anyhow!("service name {name}: {e:?}"))?;
    node.service_builder(&sn)
        .publish_subscribe::<T>()
        .user_header::<SampleCount>()
        .max_subscribers(s.max_subscribers)
        .max_publishers(s.max_publishers)
        .max_nodes(s.max_nodes)
        .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
        .history_size(history_of(name))
        .enable_safe_overflow(clock == ClockMode::Realtime)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("service {name}: {e:?}"))
}

/// A subscriber on an existing service (the launcher, or whoever started the mesh, created
/// it), with the service's largest buffer: the recorder's and the tunnel's taps.
pub fn existing_subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
) -> Result<Sub<T>> {
    let sn = ServiceName::new(service).map_err(|e| anyhow::anyhow!("{service}: {e:?}"))?;
    let factory = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .user_header::<SampleCount>()
        .open()
        .map_err(|e| anyhow::anyhow!("opening service {service}: {e:?}"))?;
    let buffer = factory.static_config().subscriber_max_buffer_size();
    factory
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber on {service}: {e:?}"))
}

/// A publisher on `name`; in lockstep a full subscriber buffer (a recorder behind) is waited
/// for, bounded.
pub fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    s: &ServicesSection,
    clock: ClockMode,
) -> Result<Pub<T>> {
    let factory = open_pubsub::<T>(node, name, s, clock)?;
    let builder = factory.publisher_builder();
    let builder = match clock {
        ClockMode::Lockstep => builder.set_backpressure_handler(|info: &BackpressureInfo| {
            if info.retries < LOCKSTEP_BACKPRESSURE_RETRIES {
                std::thread::sleep(Duration::from_micros(100));
                BackpressureAction::Retry
            } else {
                BackpressureAction::DiscardData
            }
        }),
        ClockMode::Realtime => builder,
    };
    let port = builder
        .create()
        .map_err(|e| anyhow::anyhow!("publisher on {name}: {e:?}"))?;
    Ok(Pub {
        port,
        count: std::cell::Cell::new(0),
    })
}

/// Setpoints keep a short history so that a restarted leg worker finds the current cycle's.
fn history_of(name: &str) -> usize {
    if name.starts_with("hexmesh/plan/") {
        2 * ipc_types::PLAN_LEAD as usize
    } else {
        0
    }
}

/// The largest event id the mesh's events carry (a command's is its leg, 0-5). A listener's
/// every wait swaps one shared counter per id (iceoryx2 0.10's counting bit set, 256 by
/// default), so the range is kept to what is used.
pub const EVENT_ID_MAX: usize = 15;
const _: () = assert!(EVENT_ID_MAX >= ipc_types::LEGS - 1);

pub fn open_event(node: &Node<ipc::Service>, name: &str, s: &ServicesSection) -> Result<Event> {
    let sn = ServiceName::new(name).map_err(|e| anyhow::anyhow!("service name {name}: {e:?}"))?;
    node.service_builder(&sn)
        .event()
        .event_id_max_value(EVENT_ID_MAX)
        .max_listeners(s.max_listeners)
        .max_notifiers(s.max_notifiers)
        .max_nodes(s.max_nodes)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("event service {name}: {e:?}"))
}

/// Publishes a copy of `value` into a loaned sample. iceoryx2 0.10 allocates one small block
/// per loan (the sample's shared state, iceoryx2 issue #101); it is booked apart so that the
/// processes' statistics show their own allocations, which are none.
pub fn publish<T: Debug + ZeroCopySend + Copy>(p: &Pub<T>, value: T) -> Result<()> {
    let mut sample = alloc_count::excluded(|| p.port.loan_uninit())
        .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
    let n = p.count.get() + 1;
    p.count.set(n);
    sample.user_header_mut().count = n;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
    Ok(())
}

/// This process's receives that failed (iceoryx2's `ReceiveError`: a broken connection, too
/// many samples held): each ends its drain and is counted, never dropped silently; the waits
/// file's `receive` entry and the summary's `receive_errors` report them.
static RECEIVE_ERRORS: AtomicU64 = AtomicU64::new(0);

/// [`RECEIVE_ERRORS`] so far.
pub fn receive_errors() -> u64 {
    RECEIVE_ERRORS.load(Ordering::Relaxed)
}

/// Takes what `receive` yields into `f` until it has nothing or fails (counted); how many.
fn drain_from<S, E>(
    mut receive: impl FnMut() -> std::result::Result<Option<S>, E>,
    mut f: impl FnMut(S) -> Result<()>,
) -> Result<usize> {
    let mut n = 0;
    loop {
        match receive() {
            Ok(Some(sample)) => {
                f(sample)?;
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(_) => {
                RECEIVE_ERRORS.fetch_add(1, Ordering::Relaxed);
                return Ok(n);
            }
        }
    }
}

/// Every sample a subscriber holds, oldest first, into `f` (copied out of shared memory).
pub fn drain<T: Debug + ZeroCopySend + Copy>(s: &Sub<T>, mut f: impl FnMut(&T)) -> usize {
    drain_from(
        || s.receive(),
        |sample| {
            f(sample.payload());
            Ok(())
        },
    )
    .unwrap_or(0)
}

/// Like [`drain`], for a step that can fail; stops at the first error.
pub fn try_drain<T: Debug + ZeroCopySend + Copy>(
    s: &Sub<T>,
    mut f: impl FnMut(&T) -> Result<()>,
) -> Result<usize> {
    drain_from(|| s.receive(), |sample| f(sample.payload()))
}

/// How long a wait that ran out, and then found samples, waits for their notification before
/// it counts a lost wake-up: a producer publishes, then notifies, and may be preempted between
/// the two (its first notify also connects to the listeners, milliseconds).
pub const LATE_NOTIFY: Duration = Duration::from_millis(100);

/// Whether a notification reaches `l` within `grace` (for [`WaitStats::idle_wait`]; the
/// shell's [`Shell::late_notify`]: zero in realtime, where a 1 kHz loop must not wait twice).
pub fn told_late(l: &Listen, grace: Duration) -> bool {
    wait(l, grace)
}

/// Waits on a listener for at most `timeout`, consuming its notifications; true when it was
/// notified.
pub fn wait(l: &Listen, timeout: Duration) -> bool {
    let ns = timeout.as_nanos().min(u64::MAX as u128) as u64;
    wait_until(l, now_ns().saturating_add(ns))
}

/// Waits on a listener until it is notified or the absolute `CLOCK_MONOTONIC` time
/// `deadline_ns` passes, consuming its notifications; true when it was notified.
///
/// iceoryx2 0.10's `Listener::timed_wait` rests on `SO_RCVTIMEO` of a unix datagram socket,
/// which the kernel counts in jiffies: a 700 us timeout blocks one to two ticks (4-12 ms
/// measured). This waits with `ppoll` on the listener's descriptor instead: an hrtimer, exact
/// to the process's timer slack (set it to 1 ns with [`precise_timers`]).
pub fn wait_until(l: &Listen, deadline_ns: u64) -> bool {
    // first what the listener already holds: not every pending notification shows as a
    // readable descriptor (measured: without this try_wait the lockstep test ran 3.4x slower)
    let mut got = false;
    let _ = l.try_wait(|_| got = true);
    if got {
        return true;
    }
    // SAFETY: the descriptor is only used for this call, while the listener lives.
    let fd = unsafe { l.file_descriptor().native_handle() };
    if poll_until(&[fd], deadline_ns).unwrap_or(0) != 0 {
        let _ = l.try_wait(|_| got = true);
    }
    got
}

/// The environment variable by which the launcher hands a process the robot link's UDP
/// socket it bound (the descriptor's number, inherited across exec).
pub const UDP_FD_ENV: &str = "HEXMESH_UDP_FD";

/// The robot link's UDP socket on `bind`: the one the launcher bound for this run and handed
/// down ([`UDP_FD_ENV`]; checked to be a datagram socket bound to `bind`), or, started on its
/// own, bound here. An inherited socket may hold datagrams queued before this process started
/// (a restart): they are stale and dropped; how many is returned with the socket.
pub fn udp_socket(bind: &str) -> std::io::Result<(std::net::UdpSocket, usize)> {
    match std::env::var_os(UDP_FD_ENV) {
        Some(v) => inherited_udp_socket(&v, bind),
        None => std::net::UdpSocket::bind(bind).map(|s| (s, 0)),
    }
}

/// The socket of descriptor `v` (a number, as [`UDP_FD_ENV`] gives it), owned from here on.
fn inherited_udp_socket(
    v: &std::ffi::OsStr,
    bind: &str,
) -> std::io::Result<(std::net::UdpSocket, usize)> {
    use std::io::{Error, ErrorKind};
    use std::os::fd::FromRawFd;
    let bad = |why: String| Error::new(ErrorKind::InvalidInput, format!("{UDP_FD_ENV}: {why}"));
    let fd: std::os::fd::RawFd = v
        .to_str()
        .and_then(|v| v.parse().ok())
        .filter(|fd| *fd > 2)
        .ok_or_else(|| bad(format!("{v:?} is not a descriptor number")))?;
    let mut kind: libc::c_int = 0;
    let mut size = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: an int option and its size; a descriptor that is not a socket fails (ENOTSOCK).
    let r = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_TYPE,
            (&mut kind as *mut libc::c_int).cast(),
            &mut size,
        )
    };
    if r != 0 || kind != libc::SOCK_DGRAM {
        return Err(bad(format!("descriptor {fd} is not a UDP socket")));
    }
    // SAFETY: a datagram socket (checked) that the launcher handed to this process alone.
    let sock = unsafe { std::net::UdpSocket::from_raw_fd(fd) };
    let at = sock.local_addr()?;
    let wanted: Vec<std::net::SocketAddr> =
        std::net::ToSocketAddrs::to_socket_addrs(bind)?.collect();
    if !wanted.contains(&at) {
        return Err(bad(format!("descriptor {fd} is bound to {at}, not {bind}")));
    }
    sock.set_nonblocking(true)?;
    let mut buf = [0u8; 2048];
    let mut stale = 0;
    while sock.recv(&mut buf).is_ok() {
        stale += 1;
    }
    sock.set_nonblocking(false)?;
    Ok((sock, stale))
}

/// Asks the kernel to stamp every datagram `sock` receives with its arrival time
/// (`SO_TIMESTAMPNS`), read back by [`recv_stamped`].
pub fn enable_rx_stamps(sock: &std::net::UdpSocket) -> std::io::Result<()> {
    socket_option(sock, libc::SO_TIMESTAMPNS, 1).map(|_| ())
}

/// Asks for `bytes` of receive buffer (`SO_RCVBUF`); what the kernel granted (it books twice
/// the request, capped by `net.core.rmem_max`), halved to compare with the request.
pub fn set_recv_buffer(
    sock: &std::net::UdpSocket,
    bytes: libc::c_int,
) -> std::io::Result<libc::c_int> {
    socket_option(sock, libc::SO_RCVBUF, bytes).map(|got| got / 2)
}

/// Sets the `SOL_SOCKET` int option `name` of `sock` to `value`; the value it then reads back.
fn socket_option(
    sock: &std::net::UdpSocket,
    name: libc::c_int,
    value: libc::c_int,
) -> std::io::Result<libc::c_int> {
    use std::os::fd::AsRawFd;
    let mut size = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: a socket the caller owns; an int option and its size.
    let r = unsafe {
        libc::setsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            name,
            (&value as *const libc::c_int).cast(),
            size,
        )
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mut got: libc::c_int = 0;
    // SAFETY: as above, with room for the int the kernel writes.
    let r = unsafe {
        libc::getsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            name,
            (&mut got as *mut libc::c_int).cast(),
            &mut size,
        )
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(got)
}

/// Receives one datagram like `recv_from`, with the time the kernel received it on
/// `CLOCK_MONOTONIC`, ns: the socket's `SO_TIMESTAMPNS` stamp (wall clock) moved onto the
/// monotonic clock by the two clocks' offset read now; the time of this call when the datagram
/// carries no stamp ([`enable_rx_stamps`] not called) or the wall clock stepped in between.
/// No allocation.
pub fn recv_stamped(
    sock: &std::net::UdpSocket,
    buf: &mut [u8],
) -> std::io::Result<(usize, std::net::SocketAddr, u64)> {
    use std::os::fd::AsRawFd;
    // SAFETY: all-zero is a valid sockaddr_storage, iovec, msghdr.
    let mut addr: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // room for one cmsg with a timespec, aligned for cmsghdr
    let mut control = [0u64; 8];
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: msg points at live buffers of the sizes it states.
    let n = unsafe { libc::recvmsg(sock.as_raw_fd(), &mut msg, 0) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let (mono, real) = (now_ns(), clock_ns(libc::CLOCK_REALTIME));
    let mut arrived = mono;
    // SAFETY: the kernel filled msg_control with msg_controllen bytes of cmsgs.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                let stamp = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
                // a stamp from the future or over a second old: the wall clock stepped
                let age = real.wrapping_sub(stamp);
                if stamp <= real && age < 1_000_000_000 {
                    arrived = mono.saturating_sub(age);
                }
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let peer = sockaddr_to_std(&addr).ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "datagram from no IP address",
        )
    })?;
    Ok((n as usize, peer, arrived))
}

fn sockaddr_to_std(a: &libc::sockaddr_storage) -> Option<std::net::SocketAddr> {
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
    match a.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let v = unsafe { &*(a as *const libc::sockaddr_storage as *const libc::sockaddr_in) };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(v.sin_addr.s_addr)),
                u16::from_be(v.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let v = unsafe { &*(a as *const libc::sockaddr_storage as *const libc::sockaddr_in6) };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(v.sin6_addr.s6_addr),
                u16::from_be(v.sin6_port),
                v.sin6_flowinfo,
                v.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// Sets this thread's timer slack to 1 ns (the default 50 us is added to every timed wait).
pub fn precise_timers() {
    // SAFETY: prctl with integer arguments.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0) };
}

pub use hexmesh_stats::{Histogram, HistogramSummary};

#[cfg(test)]
mod tests {
    use super::*;

    /// A receive that fails ends the drain and is counted; what came before it is taken.
    #[test]
    fn a_failed_receive_ends_the_drain_and_is_counted() {
        let before = receive_errors();
        let mut yields = vec![Err("broken"), Ok(Some(2)), Ok(Some(1))];
        let mut got = Vec::new();
        let n = drain_from(
            || yields.pop().unwrap_or(Ok(None)),
            |v| {
                got.push(v);
                Ok(())
            },
        )
        .unwrap();
        assert_eq!((n, got), (2, vec![1, 2]));
        assert_eq!(receive_errors(), before + 1);
        let mut empty = vec![Ok::<Option<u8>, ()>(None)];
        assert_eq!(drain_from(|| empty.pop().unwrap(), |_| Ok(())).unwrap(), 0);
        assert_eq!(receive_errors(), before + 1);
    }
    use ipc_types::LegSetpoint;

    /// A handed-down socket is taken as it is, its queued datagrams dropped and counted; one
    /// bound elsewhere, a descriptor that is not a socket, and a bad number are refused.
    #[test]
    fn an_inherited_udp_socket_is_checked_and_drained() {
        use std::os::fd::IntoRawFd;
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let at = s.local_addr().unwrap();
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        for _ in 0..3 {
            tx.send_to(b"stale", at).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        let fd = s.into_raw_fd().to_string();
        let (got, stale) = inherited_udp_socket(fd.as_ref(), &at.to_string()).unwrap();
        assert_eq!((got.local_addr().unwrap(), stale), (at, 3));
        tx.send_to(b"fresh", at).unwrap();
        let mut buf = [0u8; 16];
        let n = got.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"fresh", "blocking again");

        let other = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let fd = other.into_raw_fd().to_string();
        let e = inherited_udp_socket(fd.as_ref(), &at.to_string()).unwrap_err();
        assert!(e.to_string().contains("not 127.0.0.1"), "{e}");
        let file = std::fs::File::open("/proc/self/stat").unwrap();
        let fd = file.into_raw_fd().to_string();
        let e = inherited_udp_socket(fd.as_ref(), &at.to_string()).unwrap_err();
        assert!(e.to_string().contains("not a UDP socket"), "{e}");
        for v in ["x", "1", "-4"] {
            assert!(
                inherited_udp_socket(v.as_ref(), "127.0.0.1:1").is_err(),
                "{v}"
            );
        }
    }

    /// One setpoint service and its event in a domain of this test's own.
    fn input(
        domain: &str,
    ) -> (
        Node<ipc::Service>,
        Pub<LegSetpoint>,
        Notify,
        Sub<LegSetpoint>,
        Listen,
    ) {
        let cfg = domain_config(domain).unwrap();
        let node = create_node("cycle-inputs-test", &cfg).unwrap();
        let s = services();
        let p = publisher::<LegSetpoint>(&node, "test/plan", &s, ClockMode::Lockstep).unwrap();
        let sub = open_pubsub::<LegSetpoint>(&node, "test/plan", &s, ClockMode::Lockstep)
            .unwrap()
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .unwrap();
        let ev = open_event(&node, "test/plan/event", &s).unwrap();
        let n = ev.notifier_builder().create().unwrap();
        let l = ev.listener_builder().create().unwrap();
        (node, p, n, sub, l)
    }

    fn services() -> ServicesSection {
        ServicesSection {
            max_subscribers: 4,
            max_publishers: 2,
            max_nodes: 4,
            subscriber_max_buffer_size: 16,
            max_listeners: 4,
            max_notifiers: 4,
        }
    }

    fn setpoint(seq: u64) -> LegSetpoint {
        let mut sp = LegSetpoint::default();
        sp.header.seq = seq;
        sp
    }

    #[test]
    fn cycle_inputs_take_the_exact_cycle_and_count_how_their_waits_ended() {
        let domain = format!("unit_cycle_inputs_{}", std::process::id());
        let (_node, p, n, sub, l) = input(&domain);
        let mut inputs: CycleInput<LegSetpoint, 8> = CycleInput::new(sub, l, |s| s.header.seq);
        let wait = Duration::from_millis(30);

        // published and told: exact, no wait ran out
        publish(&p, setpoint(1)).unwrap();
        publish(&p, setpoint(2)).unwrap();
        n.notify().unwrap();
        assert_eq!(inputs.get(2, wait, || false), Input::Exact(setpoint(2)));
        assert_eq!(inputs.get(1, wait, || false), Input::Exact(setpoint(1)));
        assert_eq!(inputs.waits(), WaitStats::default());

        // never published: the wait runs out, the newest before it is taken as stale
        let t0 = std::time::Instant::now();
        assert_eq!(inputs.get(3, wait, || false), Input::Stale(setpoint(2)));
        assert!(t0.elapsed() >= wait);
        assert_eq!(
            inputs.waits(),
            WaitStats {
                timed_out: 1,
                ..WaitStats::default()
            }
        );

        // published while the wait sleeps (by another node, as a producer process would),
        // never told: found only once the wait ran out
        let (ready, set_up) = std::sync::mpsc::channel();
        let domain = &domain;
        std::thread::scope(|s| {
            s.spawn(move || {
                let node =
                    create_node("cycle-inputs-producer", &domain_config(domain).unwrap()).unwrap();
                let other =
                    publisher::<LegSetpoint>(&node, "test/plan", &services(), ClockMode::Lockstep)
                        .unwrap();
                ready.send(()).unwrap();
                std::thread::sleep(Duration::from_millis(5));
                publish(&other, setpoint(3)).unwrap();
            });
            set_up.recv().unwrap();
            // long enough for the producer's 5 ms on a loaded host
            let long = Duration::from_millis(300);
            assert_eq!(inputs.get(3, long, || false), Input::Exact(setpoint(3)));
        });
        assert_eq!(
            inputs.waits(),
            WaitStats {
                timed_out: 2,
                lost_wakeups: 1,
                ..WaitStats::default()
            }
        );

        // realtime asks without waiting: what is there, nothing counted
        assert_eq!(
            inputs.get(9, Duration::ZERO, || false),
            Input::Stale(setpoint(3))
        );
        assert_eq!(inputs.waits().timed_out, 2);
    }

    /// The race behind a lost wake-up counted in a lockstep walk (issue 37): the producer
    /// publishes before an idle wait runs out and notifies after. The old rule booked a lost
    /// wake-up here; the notification that follows now clears it, and one that never comes
    /// is still counted.
    #[test]
    fn a_notification_that_follows_its_sample_past_the_wait_is_late_not_lost() {
        let domain = format!("unit_idle_wait_{}", std::process::id());
        let (_node, _p, _n, sub, l) = input(&domain);
        let domain = &domain;
        let mut waits = WaitStats::default();
        for tell in [true, false] {
            let (published, first) = std::sync::mpsc::channel();
            let (go, told) = std::sync::mpsc::channel::<()>();
            std::thread::scope(|s| {
                s.spawn(move || {
                    let cfg = domain_config(domain).unwrap();
                    let node = create_node("idle-wait-producer", &cfg).unwrap();
                    let svc = services();
                    let p = publisher::<LegSetpoint>(&node, "test/plan", &svc, ClockMode::Lockstep)
                        .unwrap();
                    let ev = open_event(&node, "test/plan/event", &svc).unwrap();
                    let n = ev.notifier_builder().create().unwrap();
                    publish(&p, setpoint(7)).unwrap();
                    published.send(()).unwrap();
                    // notifies only once the wait ran out (or not at all)
                    told.recv().unwrap();
                    if tell {
                        n.notify().unwrap();
                    }
                });
                first.recv().unwrap();
                let notified = wait(&l, Duration::from_millis(10));
                let found = drain(&sub, |_| {});
                assert!(
                    !notified && found == 1,
                    "notified {notified}, found {found}"
                );
                go.send(()).unwrap();
                waits.idle_wait(notified, found, || told_late(&l, LATE_NOTIFY));
            });
            let lost = u64::from(!tell);
            assert_eq!(waits.lost_wakeups, lost, "told after the wait: {tell}");
            assert_eq!(waits.late_notifications, 1);
        }
    }

    #[test]
    fn a_stamped_datagram_carries_its_arrival_before_it_was_read() {
        let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        enable_rx_stamps(&rx).unwrap();
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // the kernel turns receive stamping on a moment after the first socket asks (a
        // deferred static key): until then datagrams are stamped when read
        std::thread::sleep(Duration::from_millis(100));
        let sent = now_ns();
        tx.send_to(b"frame", rx.local_addr().unwrap()).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        let mut buf = [0u8; 16];
        let (n, peer, arrived) = recv_stamped(&rx, &mut buf).unwrap();
        let read = now_ns();
        assert_eq!(&buf[..n], b"frame");
        assert_eq!(peer, tx.local_addr().unwrap());
        // stamped on arrival, not when read 20 ms later
        assert!(
            arrived >= sent.saturating_sub(1_000_000),
            "{arrived} {sent}"
        );
        assert!(
            read - arrived >= 19_000_000,
            "read {read}, arrived {arrived}"
        );
        // without stamps: the time of the read
        let plain = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"y", plain.local_addr().unwrap()).unwrap();
        std::thread::sleep(Duration::from_millis(5));
        let before = now_ns();
        let (_, _, t) = recv_stamped(&plain, &mut buf).unwrap();
        assert!(t >= before);
    }
}
