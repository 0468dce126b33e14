//! `hexmesh doctor [LAUNCH]`: can this host run the launch file's cycle? It measures the
//! timer wake-up lateness on the 1 kHz path's CPUs (as cyclictest does: a thread per CPU
//! sleeping to absolute deadlines, without and with the PM QoS hold), reads what shapes it
//! (preemption model, cpuidle driver, clocksource, isolated CPUs) and what the mesh needs
//! (RT priority, memory limits, `/dev/shm`, the iceoryx2 directory, the robot NIC's IRQs),
//! and prints a verdict. Exit 0 when it fits, 1 when it does not; docs/robot-host.md.

use anyhow::{Context, Result};
use hexmesh_config::Launch;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, clap::Args)]
pub struct DoctorArgs {
    /// The launch file whose cycle, deadline, CPUs and priorities the host is checked for.
    #[arg(default_value = "launch.toml")]
    pub file: PathBuf,
    /// Seconds of timer measurement per mode (without and with the PM QoS hold).
    #[arg(long, default_value_t = 3.0, value_parser = crate::args::duration_s)]
    pub seconds: f64,
    /// Also write the findings as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// How much an item weighs in the verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    Ok,
    /// Works, but costs margin or robustness: the fix is advice.
    Warn,
    /// The mesh cannot run as configured: the verdict is "does not fit".
    Fail,
}

#[derive(Debug, Clone, Serialize)]
pub struct Item {
    pub name: &'static str,
    pub level: Level,
    pub found: String,
    pub fix: Option<String>,
}

fn item(name: &'static str, level: Level, found: String, fix: Option<&str>) -> Item {
    Item {
        name,
        level,
        found,
        fix: fix.map(String::from),
    }
}

/// What the host is, read from `/proc` and `/sys` under a root (`/` here, a captured copy in
/// the tests).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct HostFacts {
    /// `PREEMPT_RT`, `PREEMPT_DYNAMIC`, `PREEMPT`, or `voluntary/none`.
    pub preempt: String,
    /// The dynamic preemption mode in use (`full`, `voluntary`, `none`) when the kernel says.
    pub preempt_mode: Option<String>,
    pub cpuidle_driver: Option<String>,
    pub clocksource: Option<String>,
    pub isolated: Vec<usize>,
    pub nohz_full: Vec<usize>,
    /// Active swap, kB.
    pub swap_kb: u64,
    pub swappiness: Option<u32>,
    /// The robot interface's interrupts: (irq, name, CPUs it may run on).
    pub nic_irqs: Vec<(u32, String, Vec<usize>)>,
}

/// `0-2,5` as CPUs; empty or unreadable text: none.
pub fn cpu_list(s: &str) -> Vec<usize> {
    let mut out = Vec::new();
    for part in s.trim().split(',').filter(|p| !p.is_empty()) {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        if let (Ok(a), Ok(b)) = (a.trim().parse::<usize>(), b.trim().parse::<usize>()) {
            out.extend(a..=b.min(a + 4096));
        }
    }
    out
}

/// The preemption model from `/proc/version` and `/sys/kernel/realtime`.
pub fn preempt_model(version: &str, realtime: Option<&str>) -> String {
    let words: Vec<&str> = version.split_whitespace().collect();
    if realtime.is_some_and(|r| r.trim() == "1") || words.contains(&"PREEMPT_RT") {
        "PREEMPT_RT".into()
    } else if words.contains(&"PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC".into()
    } else if words.contains(&"PREEMPT") {
        "PREEMPT".into()
    } else {
        "voluntary/none".into()
    }
}

/// Total active swap of `/proc/swaps`, kB.
pub fn swap_kb(swaps: &str) -> u64 {
    swaps
        .lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().nth(2)?.parse::<u64>().ok())
        .sum()
}

/// The interrupts of `/proc/interrupts` whose name is the interface's or its device's
/// (`eth0-TxRx-0`, `virtio2-input.0`): (irq, name).
pub fn nic_interrupts(interrupts: &str, iface: &str, device: Option<&str>) -> Vec<(u32, String)> {
    interrupts
        .lines()
        .filter_map(|l| {
            let (irq, rest) = l.trim_start().split_once(':')?;
            let irq: u32 = irq.parse().ok()?;
            let name = rest.split_whitespace().last()?;
            let ours = name == iface
                || name.starts_with(&format!("{iface}-"))
                || device.is_some_and(|d| {
                    name.starts_with(&format!("{d}-")) && !name.ends_with("-config")
                });
            ours.then(|| (irq, name.to_string()))
        })
        .collect()
}

/// Reads the host's facts under `root`; `iface`, the robot link's interface (`None`: loopback
/// or not found).
pub fn read_facts(root: &Path, iface: Option<&str>) -> HostFacts {
    let read = |p: &str| std::fs::read_to_string(root.join(p)).ok();
    let line = |p: &str| {
        read(p)
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let version = read("proc/version").unwrap_or_default();
    let preempt_mode = read("sys/kernel/debug/sched/preempt").and_then(|s| {
        // `none voluntary (full)`: the one in parentheses
        let (_, r) = s.split_once('(')?;
        Some(r.split_once(')')?.0.to_string())
    });
    let mut nic_irqs = Vec::new();
    if let Some(i) = iface {
        let device = std::fs::read_link(root.join(format!("sys/class/net/{i}/device")))
            .ok()
            .and_then(|p| Some(p.file_name()?.to_string_lossy().into_owned()));
        let table = read("proc/interrupts").unwrap_or_default();
        for (irq, name) in nic_interrupts(&table, i, device.as_deref()) {
            let cpus =
                cpu_list(&read(&format!("proc/irq/{irq}/smp_affinity_list")).unwrap_or_default());
            nic_irqs.push((irq, name, cpus));
        }
    }
    HostFacts {
        preempt: preempt_model(&version, read("sys/kernel/realtime").as_deref()),
        preempt_mode,
        cpuidle_driver: line("sys/devices/system/cpu/cpuidle/current_driver"),
        clocksource: line("sys/devices/system/clocksource/clocksource0/current_clocksource"),
        isolated: cpu_list(&read("sys/devices/system/cpu/isolated").unwrap_or_default()),
        nohz_full: cpu_list(&read("sys/devices/system/cpu/nohz_full").unwrap_or_default()),
        swap_kb: swap_kb(&read("proc/swaps").unwrap_or_default()),
        swappiness: line("proc/sys/vm/swappiness").and_then(|s| s.parse().ok()),
        nic_irqs,
    }
}

/// What the process may do: its limits and the shared-memory places.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Limits {
    pub root: bool,
    /// `RLIMIT_RTPRIO` (soft).
    pub rtprio: u64,
    /// `RLIMIT_MEMLOCK` (soft), bytes; `None`: unlimited.
    pub memlock: Option<u64>,
    /// `/dev/shm`: free bytes, and whether this user may create files there.
    pub shm_free: Option<u64>,
    pub shm_writable: bool,
    /// iceoryx2's `/tmp/iceoryx2`: absent (created on first use) or writable.
    pub iox2_dir_ok: bool,
    /// `/dev/cpu_dma_latency` can be held (the launcher's PM QoS request).
    pub pm_qos: bool,
}

fn rlimit(r: libc::__rlimit_resource_t) -> Option<u64> {
    let mut l = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: a valid out-pointer.
    (unsafe { libc::getrlimit(r, &mut l) } == 0)
        .then_some(l.rlim_cur)
        .filter(|v| *v != libc::RLIM_INFINITY)
}

fn writable(p: &Path) -> bool {
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap_or_default();
    // SAFETY: a NUL-terminated path.
    unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}

pub fn read_limits() -> Limits {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let shm = Path::new("/dev/shm");
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a NUL-terminated path and a valid out-pointer.
    let shm_free = (unsafe { libc::statvfs(c"/dev/shm".as_ptr(), &mut st) } == 0)
        .then(|| st.f_bavail as u64 * st.f_frsize as u64);
    let iox2 = Path::new("/tmp/iceoryx2");
    Limits {
        root,
        rtprio: rlimit(libc::RLIMIT_RTPRIO).unwrap_or(u64::MAX),
        memlock: rlimit(libc::RLIMIT_MEMLOCK),
        shm_free,
        shm_writable: writable(shm),
        iox2_dir_ok: !iox2.exists() || writable(iox2),
        pm_qos: std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .is_ok(),
    }
}

/// Wake-up lateness on one CPU, us.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Lateness {
    pub cpu: usize,
    pub samples: usize,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Lateness {
    fn of(cpu: usize, mut ns: Vec<u64>) -> Self {
        ns.sort_unstable();
        let at = |q: f64| hexmesh_stats::quantile(&ns, q).map_or(0.0, |v| v as f64 / 1000.0);
        Lateness {
            cpu,
            samples: ns.len(),
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: at(1.0),
        }
    }
}

/// One thread per CPU, pinned, sleeping to absolute deadlines `period_ns` apart for `seconds`
/// (with SCHED_FIFO `fifo` when given and allowed); how late each wake-up came.
pub fn measure(cpus: &[usize], period_ns: u64, seconds: f64, fifo: Option<i32>) -> Vec<Lateness> {
    let n = (seconds * 1e9 / period_ns as f64).ceil() as usize;
    let threads: Vec<_> = cpus
        .iter()
        .map(|&cpu| {
            std::thread::spawn(move || {
                // SAFETY: plain syscalls on this thread; a zeroed cpu_set_t is the empty set.
                unsafe {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(cpu, &mut set);
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                    // the launcher gives the mesh 1 ns of timer slack: measure the same
                    libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0, 0, 0);
                    if let Some(p) = fifo {
                        let param = libc::sched_param { sched_priority: p };
                        libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                    }
                }
                let mut late = Vec::with_capacity(n);
                let mut next = hexmesh_mesh::now_ns() + period_ns;
                for _ in 0..n {
                    hexmesh_mesh::sleep_until(next);
                    late.push(hexmesh_mesh::now_ns().saturating_sub(next));
                    next += period_ns;
                }
                Lateness::of(cpu, late)
            })
        })
        .collect();
    threads
        .into_iter()
        .map(|t| t.join().expect("a measuring thread"))
        .collect()
}

/// What the launch file asks of the host.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Needs {
    pub cycle_us: u32,
    pub deadline_us: u64,
    /// The CPUs of the processes with a real-time priority (the 1 kHz path), else all the
    /// launch file's CPUs, else every CPU the doctor may use.
    pub cpus: Vec<usize>,
    pub rt_priority: i32,
    /// The launcher holds `/dev/cpu_dma_latency` at this while running.
    pub pm_qos_us: Option<u32>,
    /// The robot link's local address (sensor-io's bind).
    pub bind: String,
}

pub fn needs(l: &Launch) -> Needs {
    let f = &l.file;
    let mut rt = Vec::new();
    let mut all = f.mesh.cpus.clone();
    for p in &f.process {
        let cpus: Vec<usize> = (0..*p.instances.get_ref())
            .flat_map(|i| p.cpus_of(i, &f.mesh.cpus))
            .collect();
        all.extend(&cpus);
        if p.rt_priority > 0 {
            rt.extend(cpus);
        }
    }
    let mut cpus = if rt.is_empty() { all } else { rt };
    if cpus.is_empty() {
        cpus = crate::launch::allowed_cpus();
    }
    cpus.sort_unstable();
    cpus.dedup();
    Needs {
        cycle_us: f.mesh.cycle().us(),
        deadline_us: f.sensor_io.deadline_us,
        cpus,
        rt_priority: f.process.iter().map(|p| p.rt_priority).max().unwrap_or(0),
        pm_qos_us: f.mesh.cpu_wakeup_latency_us,
        bind: f.sensor_io.bind.clone(),
    }
}

/// The timer measurements: without the PM QoS hold, and with it (when it can be held).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timing {
    pub plain: Vec<Lateness>,
    pub pm_qos: Option<Vec<Lateness>>,
}

/// The verdict: every item, the margin at p99.9 in the mode the launch file runs in, and
/// whether it fits.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    pub items: Vec<Item>,
    /// deadline - 2 x the worst CPU's p99.9 lateness, us.
    pub margin_us: f64,
    pub fits: bool,
}

/// Two wake-ups lie in series on the 1 kHz path inside the deadline: sensor-io's on the
/// state frame and the leg worker's on the state it publishes; the gather ends at the deadline.
const WAKEUPS_IN_SERIES: f64 = 2.0;

/// Smallest `/dev/shm` for the mesh: its services take a few MB; 64 MiB leaves room for taps.
const SHM_MIN_BYTES: u64 = 64 << 20;

pub fn judge(n: &Needs, h: &HostFacts, l: &Limits, t: &Timing) -> Verdict {
    let held = n.pm_qos_us.is_some() && l.pm_qos;
    let (timer, margin_us) = timer_item(n, t, held);
    let mut items = vec![timer];
    kernel_items(h, held, &mut items);
    process_items(n, h, l, &mut items);
    resource_items(n, h, l, &mut items);
    let fits = margin_us > 0.0 && items.iter().all(|i| i.level != Level::Fail);
    Verdict {
        items,
        margin_us,
        fits,
    }
}

/// The timer wake-ups the mesh will run with (the PM QoS hold's when it is held) against the
/// deadline: the item and the margin left, us.
fn timer_item(n: &Needs, t: &Timing, held: bool) -> (Item, f64) {
    use Level::*;
    let runs_in = match (&t.pm_qos, held) {
        (Some(q), true) => q,
        _ => &t.plain,
    };
    let worst = runs_in
        .iter()
        .copied()
        .max_by(|a, b| a.p999.total_cmp(&b.p999))
        .unwrap_or_default();
    let margin_us = n.deadline_us as f64 - WAKEUPS_IN_SERIES * worst.p999;
    let mode = if held {
        format!("with the PM QoS hold ({} us)", n.pm_qos_us.unwrap_or(0))
    } else {
        "without a PM QoS hold".into()
    };
    let timer = item(
        "timer wake-ups",
        if margin_us > 0.0 { Ok } else { Fail },
        format!(
            "{mode}, worst CPU {}: p50 {:.0} us, p99 {:.0} us, p99.9 {:.0} us, max {:.0} us ({} wake-ups)",
            worst.cpu, worst.p50, worst.p99, worst.p999, worst.max, worst.samples
        ),
        (margin_us <= 0.0).then_some(
            "a PREEMPT_RT kernel, `[mesh] cpu_wakeup_latency_us = 0` run as root, isolated CPUs for the 1 kHz path, or a longer sensor_io.deadline_us",
        ),
    );
    (timer, margin_us)
}

/// Preemption, idle states and the clocksource.
fn kernel_items(h: &HostFacts, held: bool, items: &mut Vec<Item>) {
    use Level::*;
    items.push(match h.preempt.as_str() {
        "PREEMPT_RT" => item("preemption", Ok, h.preempt.clone(), None),
        "PREEMPT_DYNAMIC" if h.preempt_mode.as_deref().is_some_and(|m| m != "full") => item(
            "preemption",
            Warn,
            format!(
                "PREEMPT_DYNAMIC, mode {}",
                h.preempt_mode.as_deref().unwrap_or("?")
            ),
            Some("boot with preempt=full, or a PREEMPT_RT kernel"),
        ),
        _ => item(
            "preemption",
            Warn,
            match &h.preempt_mode {
                Some(m) => format!("{}, mode {m}", h.preempt),
                None => h.preempt.clone(),
            },
            Some("a PREEMPT_RT kernel (Debian: linux-image-rt-amd64) bounds the p99.9"),
        ),
    });
    let deep_idle = h.cpuidle_driver.as_deref().is_some_and(|d| d != "none");
    items.push(item(
        "cpuidle",
        if deep_idle && !held { Warn } else { Ok },
        format!(
            "driver {}{}",
            h.cpuidle_driver.as_deref().unwrap_or("unknown"),
            if deep_idle && held { " (the PM QoS hold keeps CPUs out of deep idle)" } else { "" }
        ),
        (deep_idle && !held).then_some(
            "run the launcher as root with `[mesh] cpu_wakeup_latency_us = 0` (it holds /dev/cpu_dma_latency), or boot with idle=poll on the 1 kHz CPUs",
        ),
    ));
    let cs = h.clocksource.clone().unwrap_or_else(|| "unknown".into());
    let fast_clock = ["tsc", "kvm-clock", "arch_sys_counter"].contains(&cs.as_str());
    items.push(item(
        "clocksource",
        if fast_clock { Ok } else { Warn },
        cs,
        (!fast_clock)
            .then_some("tsc (a slow clocksource makes every clock read cost microseconds)"),
    ));
}

/// Real-time priority, isolated CPUs and swap.
fn process_items(n: &Needs, h: &HostFacts, l: &Limits, items: &mut Vec<Item>) {
    use Level::*;
    let fifo_ok = n.rt_priority == 0 || l.root || l.rtprio >= n.rt_priority as u64;
    items.push(item(
        "real-time priority",
        if fifo_ok { Ok } else { Warn },
        format!(
            "launch file asks SCHED_FIFO {}; {}",
            n.rt_priority,
            if l.root { "root".to_string() } else { format!("RLIMIT_RTPRIO {}", l.rtprio) }
        ),
        (!fifo_ok).then_some(
            "LimitRTPRIO= in the service unit, `ulimit -r`, or CAP_SYS_NICE: without it the 1 kHz path runs at normal priority",
        ),
    ));
    let isolated = n.cpus.iter().all(|c| h.isolated.contains(c));
    items.push(item(
        "isolated CPUs",
        if isolated { Ok } else { Warn },
        format!(
            "1 kHz CPUs {:?}; isolated {:?}, nohz_full {:?}",
            n.cpus, h.isolated, h.nohz_full
        ),
        (!isolated).then_some(
            "isolcpus= and nohz_full= of the 1 kHz CPUs on the kernel command line keep other work and the tick off them",
        ),
    ));
    let swapping = h.swap_kb > 0 && h.swappiness.unwrap_or(60) > 10;
    items.push(item(
        "swap",
        if swapping { Warn } else { Ok },
        format!(
            "{} kB active, swappiness {}; memlock limit {}",
            h.swap_kb,
            h.swappiness.map_or("?".into(), |s| s.to_string()),
            l.memlock.map_or("unlimited".into(), |b| format!("{} kB", b / 1024))
        ),
        swapping.then_some("swapoff, or vm.swappiness=1: the mesh does not lock its memory, and a page swapped out costs a cycle"),
    ));
}

/// Shared memory, iceoryx2's directory and the robot NIC's interrupts.
fn resource_items(n: &Needs, h: &HostFacts, l: &Limits, items: &mut Vec<Item>) {
    use Level::*;
    let shm_ok = l.shm_writable && l.shm_free.is_some_and(|b| b >= SHM_MIN_BYTES);
    items.push(item(
        "/dev/shm",
        if shm_ok { Ok } else { Fail },
        format!(
            "{} free, {}",
            l.shm_free
                .map_or("unknown".into(), |b| format!("{} MiB", b >> 20)),
            if l.shm_writable {
                "writable"
            } else {
                "not writable"
            }
        ),
        (!shm_ok)
            .then_some("a writable tmpfs on /dev/shm of 64 MiB or more (iceoryx2's shared memory)"),
    ));
    items.push(item(
        "iceoryx2 directory",
        if l.iox2_dir_ok { Ok } else { Fail },
        format!(
            "/tmp/iceoryx2 {}",
            if l.iox2_dir_ok {
                "absent or writable"
            } else {
                "not writable by this user"
            }
        ),
        (!l.iox2_dir_ok).then_some(
            "run as the user that created /tmp/iceoryx2, or remove it while no mesh runs",
        ),
    ));
    items.push(if h.nic_irqs.is_empty() {
        item(
            "robot NIC interrupts",
            Ok,
            format!("{}: loopback or no interrupt of its own", n.bind),
            None,
        )
    } else {
        let on_path = h
            .nic_irqs
            .iter()
            .any(|(_, _, cpus)| cpus.iter().any(|c| !n.cpus.contains(c)));
        item(
            "robot NIC interrupts",
            if on_path { Warn } else { Ok },
            h.nic_irqs
                .iter()
                .map(|(irq, name, cpus)| format!("{irq} {name} on {cpus:?}"))
                .collect::<Vec<_>>()
                .join(", "),
            on_path.then_some(
                "pin the robot NIC's interrupts to the 1 kHz CPUs (echo CPU > /proc/irq/N/smp_affinity_list) so the frame's wake-up stays on sensor-io's core",
            ),
        )
    });
}

/// The interface holding `bind`'s address (`None`: loopback, a wildcard, or not found).
fn interface_of(bind: &str) -> Option<String> {
    let ip: std::net::IpAddr = bind.parse::<std::net::SocketAddr>().ok()?.ip();
    if ip.is_loopback() || ip.is_unspecified() {
        return None;
    }
    let mut ifs: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills a list we free below; each entry's address is read as the
    // family it says it is.
    unsafe {
        if libc::getifaddrs(&mut ifs) != 0 {
            return None;
        }
        let mut found = None;
        let mut p = ifs;
        while !p.is_null() {
            let a = (*p).ifa_addr;
            if !a.is_null() && (*a).sa_family as i32 == libc::AF_INET {
                let sin = &*(a as *const libc::sockaddr_in);
                let v4 = std::net::Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
                if std::net::IpAddr::V4(v4) == ip {
                    found = Some(
                        std::ffi::CStr::from_ptr((*p).ifa_name)
                            .to_string_lossy()
                            .into_owned(),
                    );
                    break;
                }
            }
            p = (*p).ifa_next;
        }
        libc::freeifaddrs(ifs);
        found
    }
}

pub fn run(a: DoctorArgs) -> Result<i32> {
    let launch = Launch::load(&a.file).map_err(|e| crate::launch::BadConfig(e.to_string()))?;
    let n = needs(&launch);
    let l = read_limits();
    let iface = interface_of(&n.bind);
    let h = read_facts(Path::new("/"), iface.as_deref());
    let fifo = (n.rt_priority > 0 && (l.root || l.rtprio >= n.rt_priority as u64))
        .then_some(n.rt_priority);
    let period = u64::from(n.cycle_us) * 1000;
    println!(
        "hexmesh doctor: {}: cycle {} us, deadline {} us, 1 kHz CPUs {:?}{}",
        a.file.display(),
        n.cycle_us,
        n.deadline_us,
        n.cpus,
        fifo.map_or(String::new(), |p| format!(", SCHED_FIFO {p}"))
    );
    println!(
        "measuring timer wake-ups for {} s without a PM QoS hold ...",
        a.seconds
    );
    let plain = measure(&n.cpus, period, a.seconds, fifo);
    let pm_qos = if l.pm_qos {
        let hold = crate::launch::cpu_wakeup_latency(n.pm_qos_us.unwrap_or(0));
        println!("... and {} s with /dev/cpu_dma_latency held", a.seconds);
        let m = measure(&n.cpus, period, a.seconds, fifo);
        drop(hold);
        Some(m)
    } else {
        None
    };
    let t = Timing { plain, pm_qos };
    for (mode, m) in [
        ("no PM QoS", Some(&t.plain)),
        ("PM QoS held", t.pm_qos.as_ref()),
    ] {
        for x in m.into_iter().flatten() {
            println!(
                "  {mode:11}  cpu {}: p50 {:6.0} us  p99 {:6.0} us  p99.9 {:6.0} us  max {:6.0} us",
                x.cpu, x.p50, x.p99, x.p999, x.max
            );
        }
    }
    let v = judge(&n, &h, &l, &t);
    for i in &v.items {
        let mark = match i.level {
            Level::Ok => "ok  ",
            Level::Warn => "warn",
            Level::Fail => "FAIL",
        };
        println!("  [{mark}] {}: {}", i.name, i.found);
        if let Some(f) = &i.fix {
            println!("         fix: {f}");
        }
    }
    if v.fits {
        println!(
            "verdict: fits, with {:.0} us margin at p99.9 (deadline {} us less {} wake-ups at the worst CPU's p99.9)",
            v.margin_us, n.deadline_us, WAKEUPS_IN_SERIES
        );
    } else {
        println!(
            "verdict: does not fit ({:.0} us margin at p99.9): fix the FAIL items above",
            v.margin_us
        );
    }
    if let Some(p) = &a.json {
        let json =
            serde_json::json!({ "needs": n, "host": h, "limits": l, "timing": t, "verdict": v });
        std::fs::write(p, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(if v.fits { 0 } else { 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("src/doctor-fixtures")
            .join(name)
    }

    #[test]
    fn cpu_lists_and_swap_totals() {
        assert_eq!(cpu_list("0-2,5\n"), vec![0, 1, 2, 5]);
        assert_eq!(cpu_list(""), Vec::<usize>::new());
        assert_eq!(cpu_list("x,3"), vec![3]);
        let swaps = "Filename Type Size Used Priority\n/swap file 1048572 0 -2\n/dev/sdb partition 10 0 -3\n";
        assert_eq!(swap_kb(swaps), 1048582);
    }

    /// This VM's `/proc` and `/sys`, captured: PREEMPT_DYNAMIC, no cpuidle driver, tsc, the
    /// NIC a virtio device with its queues on CPU 1 and 0.
    #[test]
    fn a_captured_vm_reads_as_it_is() {
        let h = read_facts(&fixture("vm-2cpu"), Some("eth0"));
        assert_eq!(h.preempt, "PREEMPT_DYNAMIC");
        assert_eq!(h.cpuidle_driver.as_deref(), Some("none"));
        assert_eq!(h.clocksource.as_deref(), Some("tsc"));
        assert!(h.isolated.is_empty() && h.swap_kb == 0);
        assert_eq!(h.swappiness, Some(60));
        let names: Vec<&str> = h.nic_irqs.iter().map(|i| i.1.as_str()).collect();
        assert_eq!(names, ["virtio2-input.0", "virtio2-output.0"]);
        assert_eq!(h.nic_irqs[0].2, vec![0, 1]);
    }

    /// A control host as docs/robot-host.md sets it up (written by hand, not captured):
    /// PREEMPT_RT, CPU 1 isolated, the NIC's queue pinned to it, a swap partition at
    /// swappiness 1.
    #[test]
    fn a_prepared_control_host_reads_as_prepared() {
        let h = read_facts(&fixture("rt-host"), Some("enp3s0"));
        assert_eq!(h.preempt, "PREEMPT_RT");
        assert_eq!(
            (h.isolated.clone(), h.nohz_full.clone()),
            (vec![1], vec![1])
        );
        assert_eq!(h.swap_kb, 8388604);
        assert_eq!(h.nic_irqs.len(), 2);
        assert!(h.nic_irqs.iter().all(|i| i.2 == vec![1]));
    }

    fn needs() -> Needs {
        Needs {
            cycle_us: 1000,
            deadline_us: 800,
            cpus: vec![1],
            rt_priority: 50,
            pm_qos_us: Some(0),
            bind: "192.168.10.2:47101".into(),
        }
    }

    fn late(p999: f64) -> Vec<Lateness> {
        vec![Lateness {
            cpu: 1,
            samples: 3000,
            p50: 30.0,
            p99: 60.0,
            p999,
            max: p999 * 2.0,
        }]
    }

    fn limits() -> Limits {
        Limits {
            root: true,
            rtprio: 0,
            memlock: None,
            shm_free: Some(1 << 30),
            shm_writable: true,
            iox2_dir_ok: true,
            pm_qos: true,
        }
    }

    #[test]
    fn the_verdict_counts_two_wakeups_in_the_deadline_in_the_mode_the_launch_runs() {
        let h = read_facts(&fixture("rt-host"), Some("enp3s0"));
        // held: the PM QoS figures count, 800 - 2 x 150
        let t = Timing {
            plain: late(700.0),
            pm_qos: Some(late(150.0)),
        };
        let v = judge(&needs(), &h, &limits(), &t);
        assert!(v.fits, "{v:?}");
        assert_eq!(v.margin_us, 500.0);
        assert!(
            v.items.iter().all(|i| i.level == Level::Ok),
            "{:?}",
            v.items
        );
        // not root: no hold, the plain figures count, and they do not fit
        let l = Limits {
            pm_qos: false,
            root: false,
            ..limits()
        };
        let v = judge(&needs(), &h, &l, &t);
        assert!(!v.fits);
        assert_eq!(v.margin_us, -600.0);
        let fail: Vec<&str> = v
            .items
            .iter()
            .filter(|i| i.level == Level::Fail)
            .map(|i| i.name)
            .collect();
        assert_eq!(fail, ["timer wake-ups"]);
        assert!(v
            .items
            .iter()
            .any(|i| i.name == "real-time priority" && i.level == Level::Warn));
    }

    #[test]
    fn a_small_or_closed_dev_shm_does_not_fit_and_says_why() {
        let h = read_facts(&fixture("vm-2cpu"), Some("eth0"));
        let t = Timing {
            plain: late(100.0),
            pm_qos: None,
        };
        let l = Limits {
            shm_free: Some(16 << 20),
            ..limits()
        };
        let v = judge(&needs(), &h, &l, &t);
        assert!(!v.fits);
        let shm = v.items.iter().find(|i| i.name == "/dev/shm").unwrap();
        assert_eq!(shm.level, Level::Fail);
        assert!(shm.fix.as_deref().unwrap().contains("64 MiB"));
        // the VM's NIC queues may run off the 1 kHz CPU: advice, not a failure
        let nic = v
            .items
            .iter()
            .find(|i| i.name == "robot NIC interrupts")
            .unwrap();
        assert_eq!(nic.level, Level::Warn);
    }

    #[test]
    fn wake_ups_are_measured_late_never_early() {
        let m = measure(&[crate::launch::allowed_cpus()[0]], 1_000_000, 0.05, None);
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].samples, 50);
        assert!(m[0].p50 >= 0.0 && m[0].max >= m[0].p99 && m[0].p99 >= m[0].p50);
    }
}
