//! hexmesh-tunnel: the mesh's services on other hosts, over iceoryx2 0.10's link with its
//! Zenoh tunnel (`iceoryx2-link-tunnel`, `iceoryx2-integrations-zenoh-link-carrier`: what
//! `iox2 link tunnel zenoh` runs).
//!
//! - Control host (a `[[process]]` of the launch file, its `[tunnel]` section): a relay takes
//!   the offered services' samples off the mesh (every n-th, as configured) into an export
//!   domain of its own; the link offers the export domain over Zenoh. The link never opens a
//!   port on the mesh's services, so nothing from the network reaches the mesh, and the
//!   relay's subscribers overflow rather than hold a publisher back (realtime).
//! - Base station (`--base --domain D --connect tcp/HOST:PORT`): the link mirrors what the
//!   control host offers into domain D, where `hexmesh record --domain D` and `hexmesh nodes`
//!   see it as on the control host. `--stats F` also counts and times what arrives.

use anyhow::{bail, Context, Result};
use clap::Parser;
use hexmesh_config::{ClockMode, ServicesSection, TunnelConfig};
use hexmesh_mesh::{create_node, domain_config, now_ns, publish, Pub, Shell, ShellArgs, Sub};
use hexmesh_tunnel::{export_domain, Decimator, Latencies, LatencySummary, Receipt};
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use ipc_types::MeshSample;
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

type ZenohLink = Link<ipc::Service, Tunnel<ZenohCarrier>>;

#[derive(Parser)]
#[command(
    about = "hexmesh tunnel: the mesh's services to other hosts over iceoryx2's Zenoh tunnel"
)]
struct Args {
    #[command(flatten)]
    shell: ShellArgs,
    /// Base station: mirror what a control host offers into `--domain`.
    #[arg(long)]
    base: bool,
    /// Base station: Zenoh endpoints to connect to (the control host's `tunnel.listen`).
    #[arg(long)]
    connect: Vec<String>,
    /// Base station: Zenoh endpoints to listen on (a control host that connects).
    #[arg(long)]
    listen: Vec<String>,
    /// Base station: a Zenoh configuration file (JSON5) instead of the endpoints.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Base station: count and time every mirrored sample, into this JSON file (rewritten
    /// every second).
    #[arg(long)]
    stats: Option<PathBuf>,
}

/// Discovery (which services exist on either side) every this often: a discovery takes
/// about 10 ms here, and blocks the propagation (the carrier's inbox holds 64 samples a service).
const DISCOVER_EVERY: Duration = Duration::from_millis(1000);

fn main() {
    let args = Args::parse();
    let r = if args.base {
        base(&args)
    } else {
        control(&args)
    };
    match r {
        Ok(()) => {}
        Err(e) => {
            eprintln!("hexmesh-tunnel: {e:#}");
            std::process::exit(2);
        }
    }
}

/// A Zenoh peer that listens on and connects to the given endpoints, scouting off (the
/// endpoints are the deployment's; multicast discovery would reach whoever is on the network).
fn zenoh_config(
    file: Option<&Path>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config> {
    if let Some(f) = file {
        return zenoh::Config::from_file(f)
            .map_err(|e| anyhow::anyhow!("zenoh configuration {}: {e}", f.display()));
    }
    let json = serde_json::json!({
        "mode": "peer",
        "listen": { "endpoints": listen },
        "connect": { "endpoints": connect },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
    });
    zenoh::Config::from_json5(&json.to_string())
        .map_err(|e| anyhow::anyhow!("zenoh configuration: {e}"))
}

fn open_link(node: Node<ipc::Service>, zcfg: zenoh::Config) -> Result<ZenohLink> {
    let carrier =
        ZenohCarrier::create(zcfg).map_err(|e| anyhow::anyhow!("zenoh session: {e:?}"))?;
    let tunnel = Tunnel::new(carrier, node.config());
    Ok(Link::new(node, tunnel))
}

/// Longest discovery and propagation so far, us.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
struct SpinTimes {
    discoveries: u64,
    discover_total_us: u64,
    longest_discover_us: u64,
    longest_propagate_us: u64,
}

fn spin(link: &mut ZenohLink, discover: bool, t: &mut SpinTimes) {
    if discover {
        let t0 = Instant::now();
        if let Err(e) = link.discover() {
            tracing::warn!("tunnel discovery: {e}");
        }
        let us = t0.elapsed().as_micros() as u64;
        t.discoveries += 1;
        t.discover_total_us += us;
        t.longest_discover_us = t.longest_discover_us.max(us);
    }
    let t0 = Instant::now();
    if let Err(e) = link.propagate() {
        tracing::warn!("tunnel propagation: {e}");
    }
    t.longest_propagate_us = t.longest_propagate_us.max(t0.elapsed().as_micros() as u64);
}

/// `$f::<T>($args)` with the sample type `T` of mesh service `$name`.
macro_rules! by_type {
    ($name:expr, $f:ident($($a:expr),*)) => {{
        let n: &str = $name;
        let Some(t) = ipc_types::topics::topic(n) else {
            bail!("{n} is not a sample service of the mesh");
        };
        ipc_types::with_sample_type!(t.kind, T => $f::<T>($($a),*))
    }};
}

// ---- control host -------------------------------------------------------------------------

/// One offered service: the mesh's samples in, every n-th out into the export domain.
trait RelayPort {
    fn pass(&mut self) -> Result<()>;
    fn stats(&self) -> &Decimator;
}

struct Relay<T: Debug + ZeroCopySend + Copy + 'static> {
    sub: Sub<T>,
    out: Pub<T>,
    d: Decimator,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> RelayPort for Relay<T> {
    fn pass(&mut self) -> Result<()> {
        while let Some(s) = self.sub.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
            if self.d.take(s.user_header().count) {
                publish(&self.out, *s.payload())?;
            }
        }
        Ok(())
    }

    fn stats(&self) -> &Decimator {
        &self.d
    }
}

use hexmesh_mesh::existing_subscriber as open_sub;

fn relay<T: Debug + ZeroCopySend + Copy + 'static>(
    mesh: &Node<ipc::Service>,
    export: &Node<ipc::Service>,
    services: &ServicesSection,
    name: &str,
    every: u64,
) -> Result<Box<dyn RelayPort>> {
    let sub = open_sub::<T>(mesh, name)?;
    // the export domain always overflows: a tunnel behind never holds the relay back
    let out = hexmesh_mesh::publisher::<T>(export, name, services, ClockMode::Realtime)?;
    Ok(Box::new(Relay {
        sub,
        out,
        d: Decimator::new(every),
    }))
}

fn relay_for(
    mesh: &Node<ipc::Service>,
    export: &Node<ipc::Service>,
    s: &ServicesSection,
    name: &str,
    every: u64,
) -> Result<Box<dyn RelayPort>> {
    by_type!(name, relay(mesh, export, s, name, every))
}

#[derive(serde::Serialize)]
struct ControlStats<'a> {
    #[serde(flatten)]
    times: SpinTimes,
    export_domain: &'a str,
    poll_ms: u64,
    passes: u64,
    /// Longest pass (relay, discovery, propagation), us.
    longest_pass_us: u64,
    topics: BTreeMap<&'a str, &'a Decimator>,
    /// Offered services that never appeared on the mesh.
    absent: Vec<&'a str>,
}

fn control(args: &Args) -> Result<()> {
    let shell = Shell::open(&args.shell, "tunnel")?;
    let Some(cfg) = shell.launch.file.tunnel.clone() else {
        bail!(
            "{}: no [tunnel] section: it names what the tunnel offers (see docs/tunnel.md)",
            shell.launch.path.display()
        );
    };
    if shell.clock == ClockMode::Lockstep {
        // lockstep publishers wait for a full subscriber (a complete recording): a relay
        // that stalled would hold the mesh back, so the tunnel stays off the mesh
        tracing::warn!("tunnel: the clock is lockstep; the tunnel offers nothing (realtime only)");
        shell.ready();
        while !shell.stopping() {
            std::thread::sleep(Duration::from_millis(100));
        }
        return Ok(());
    }
    let export = export_domain(&shell.domain);
    let export_cfg = domain_config(&export)?;
    let relay_node = create_node("tunnel-relay", &export_cfg)?;
    let link_node = create_node("tunnel", &export_cfg)?;
    let offered: Vec<(&'static str, u64)> = ipc_types::topics::names()
        .filter_map(|n| cfg.every_of(n).map(|e| (n, e)))
        .collect();
    if offered.is_empty() {
        bail!(
            "[tunnel]: no rule matches a service of the mesh ({})",
            ipc_types::topics::names().collect::<Vec<_>>().join(", ")
        );
    }
    let zfile = cfg
        .zenoh_config
        .as_ref()
        .map(|f| shell.launch.path.parent().unwrap_or(Path::new(".")).join(f));
    let zcfg = zenoh_config(zfile.as_deref(), &cfg.listen, &cfg.connect)?;
    let names_offered: Vec<String> = offered.iter().map(|(n, _)| n.to_string()).collect();
    let mut link = open_link(link_node, zcfg)?
        .with_filter(move |n: &ServiceName| names_offered.iter().any(|o| o == n.as_str()));
    tracing::info!(
        "tunnel: offering {} services from domain `{}` through `{export}`",
        offered.len(),
        shell.domain
    );
    shell.ready();
    run_control(&shell, &cfg, &export, &relay_node, &offered, &mut link)
}

fn run_control(
    shell: &Shell,
    cfg: &TunnelConfig,
    export: &str,
    relay_node: &Node<ipc::Service>,
    offered: &[(&'static str, u64)],
    link: &mut ZenohLink,
) -> Result<()> {
    let services = shell.services().clone();
    let mut relays: Vec<Option<Box<dyn RelayPort>>> = offered.iter().map(|_| None).collect();
    let mut times = SpinTimes::default();
    let poll = Duration::from_millis(cfg.poll_ms);
    let (mut passes, mut longest) = (0u64, Duration::ZERO);
    let mut next = Instant::now();
    let mut last_discover: Option<Instant> = None;
    let mut last_stats = Instant::now();
    let write = |relays: &[Option<Box<dyn RelayPort>>], passes, longest: Duration, times| {
        let stats = ControlStats {
            times,
            export_domain: export,
            poll_ms: cfg.poll_ms,
            passes,
            longest_pass_us: longest.as_micros() as u64,
            topics: offered
                .iter()
                .zip(relays)
                .filter_map(|((n, _), r)| r.as_ref().map(|r| (*n, r.stats())))
                .collect(),
            absent: offered
                .iter()
                .zip(relays)
                .filter(|(_, r)| r.is_none())
                .map(|((n, _), _)| *n)
                .collect(),
        };
        shell.write_stats("tunnel", &stats)
    };
    while !shell.stopping() {
        let start = Instant::now();
        let discover = last_discover.is_none_or(|t| t.elapsed() >= DISCOVER_EVERY);
        if discover {
            last_discover = Some(start);
            for ((name, every), r) in offered.iter().zip(relays.iter_mut()) {
                if r.is_none() {
                    *r = relay_for(&shell.node, relay_node, &services, name, *every).ok();
                }
            }
        }
        for r in relays.iter_mut().flatten() {
            if let Err(e) = r.pass() {
                tracing::warn!("tunnel relay: {e:#}");
            }
        }
        spin(link, discover, &mut times);
        passes += 1;
        longest = longest.max(start.elapsed());
        if last_stats.elapsed() >= Duration::from_secs(1) {
            last_stats = Instant::now();
            write(&relays, passes, longest, times)?;
        }
        next += poll;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    write(&relays, passes, longest, times)?;
    Ok(())
}

// ---- base station -------------------------------------------------------------------------

/// What the base station's own subscriber on one mirrored service saw.
trait Tap {
    fn take(&mut self, now_ns: u64);
    fn receipt(&self) -> &Receipt;
    fn latencies(&self) -> &Latencies;
}

struct TapOf<T: MeshSample> {
    sub: Sub<T>,
    r: Receipt,
    l: Latencies,
}

impl<T: MeshSample> Tap for TapOf<T> {
    fn take(&mut self, now_ns: u64) {
        while let Ok(Some(s)) = self.sub.receive() {
            self.r.observe(s.user_header().count, now_ns);
            self.l.add(s.payload().header().publish_time_ns, now_ns);
        }
    }
    fn receipt(&self) -> &Receipt {
        &self.r
    }
    fn latencies(&self) -> &Latencies {
        &self.l
    }
}

fn tap<T: MeshSample>(node: &Node<ipc::Service>, name: &str) -> Result<Box<dyn Tap>> {
    Ok(Box::new(TapOf {
        sub: open_sub::<T>(node, name)?,
        r: Receipt::default(),
        l: Latencies::default(),
    }))
}

fn tap_for(node: &Node<ipc::Service>, name: &str) -> Result<Box<dyn Tap>> {
    by_type!(name, tap(node, name))
}

#[derive(serde::Serialize)]
struct BaseStats<'a> {
    #[serde(flatten)]
    times: SpinTimes,
    topics: BTreeMap<&'a str, TopicReceipt<'a>>,
}

#[derive(serde::Serialize)]
struct TopicReceipt<'a> {
    #[serde(flatten)]
    receipt: &'a Receipt,
    latency: LatencySummary,
}

fn base(args: &Args) -> Result<()> {
    hexmesh_mesh::init_tracing();
    // the carrier warns once per sample its inbox drops: counted in `--stats` instead
    set_log_level(LogLevel::Error);
    let Some(domain) = args.shell.domain.clone() else {
        bail!("--base needs --domain: the base station's own iceoryx2 domain");
    };
    if args.connect.is_empty() && args.listen.is_empty() && args.zenoh_config.is_none() {
        bail!("--base needs --connect or --listen endpoints (or --zenoh-config)");
    }
    let mut cfg = domain_config(&domain)?;
    // a mirrored service is created with the receiving side's defaults (iceoryx2's own: a
    // subscriber buffer of 2): give it the mesh's capacities, so that a recorder here takes
    // every sample of a burst as it does on the control host
    let services = match hexmesh_config::Launch::load(&args.shell.launch) {
        Ok(l) => l.file.services,
        Err(_) => ServicesSection {
            max_subscribers: 12,
            max_publishers: 2,
            max_nodes: 24,
            subscriber_max_buffer_size: 1024,
            max_listeners: 16,
            max_notifiers: 8,
        },
    };
    let d = &mut cfg.defaults.publish_subscribe;
    d.max_subscribers = services.max_subscribers;
    d.max_publishers = services.max_publishers;
    d.max_nodes = services.max_nodes;
    d.subscriber_max_buffer_size = services.subscriber_max_buffer_size;
    d.enable_safe_overflow = true;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed)).context("signal handler")?;
    let zcfg = zenoh_config(args.zenoh_config.as_deref(), &args.listen, &args.connect)?;
    let mut link = open_link(create_node("tunnel", &cfg)?, zcfg)?;
    let listener = link
        .listener()
        .map_err(|e| anyhow::anyhow!("tunnel wake listener: {e:?}"))?;
    let tap_node = match &args.stats {
        Some(_) => Some(create_node("tunnel-stats", &cfg)?),
        None => None,
    };
    let all: Vec<&'static str> = ipc_types::topics::names().collect();
    let mut taps: Vec<Option<Box<dyn Tap>>> = all.iter().map(|_| None).collect();
    let mut times = SpinTimes::default();
    println!("hexmesh:ready");
    let mut last_discover: Option<Instant> = None;
    let mut last_stats = Instant::now();
    let write = |taps: &[Option<Box<dyn Tap>>], times: SpinTimes| -> Result<()> {
        let Some(path) = &args.stats else {
            return Ok(());
        };
        let topics: BTreeMap<&str, TopicReceipt> = all
            .iter()
            .zip(taps)
            .filter_map(|(n, t)| {
                t.as_ref().map(|t| {
                    (
                        *n,
                        TopicReceipt {
                            receipt: t.receipt(),
                            latency: t.latencies().summary(),
                        },
                    )
                })
            })
            .collect();
        let tmp = path.with_extension("json.tmp");
        let all = BaseStats { times, topics };
        std::fs::write(&tmp, serde_json::to_vec_pretty(&all)?)?;
        std::fs::rename(&tmp, path)?;
        Ok(())
    };
    while !stop.load(Ordering::Relaxed) {
        let discover = last_discover.is_none_or(|t| t.elapsed() >= DISCOVER_EVERY);
        if discover {
            last_discover = Some(Instant::now());
            if let Some(node) = &tap_node {
                for (n, t) in all.iter().zip(taps.iter_mut()) {
                    if t.is_none() {
                        *t = tap_for(node, n).ok();
                    }
                }
            }
        }
        spin(&mut link, discover, &mut times);
        let now = now_ns();
        for t in taps.iter_mut().flatten() {
            t.take(now);
        }
        if last_stats.elapsed() >= Duration::from_secs(1) {
            last_stats = Instant::now();
            write(&taps, times)?;
        }
        // woken when data or an offer arrives; at least every discovery period
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
    }
    write(&taps, times)?;
    Ok(())
}
