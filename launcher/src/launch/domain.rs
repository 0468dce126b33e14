//! What a run holds of its domain: the domain lock (one mesh per domain), the services the
//! launcher creates, the simulated robot's UDP ports, the PM QoS request, and what shared
//! memory a run leaves behind.

use super::*;
use std::net::UdpSocket;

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

/// Services the launcher creates (and so owns) before any process starts: every sample
/// service of [`ipc_types::TOPICS`] and the four events.
pub struct Services {
    _pubsubs: Vec<Box<dyn std::any::Any>>,
    _events: Vec<Event>,
}

pub fn create_services(
    node: &Node<ipc::Service>,
    launch: &Launch,
    clock: ClockMode,
) -> Result<Services> {
    let s = &launch.file.services;
    Ok(Services {
        _pubsubs: ipc_types::TOPICS
            .iter()
            .map(|t| {
                ipc_types::with_sample_type!(t.kind, T => open_pubsub::<T>(node, t.name, s, clock)
                    .map(|p| Box::new(p) as Box<dyn std::any::Any>))
            })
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
pub(crate) fn lock_global_mgmt(domain: &str) -> usize {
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

/// The robot link's UDP sockets, bound by the launcher before any process starts and handed
/// to sensor-io and the plant (`HEXMESH_UDP_FD`): a port is taken by binding it, not by a
/// probe, so two meshes started at the same instant never both choose it. Held for the run,
/// so a restarted process gets the same socket.
pub(crate) struct UdpSockets {
    pub(crate) sensor_io: UdpSocket,
    pub(crate) plant: Option<UdpSocket>,
    /// The simulated robot's ports when its configured ones were taken: `(plant, sensor_io)`.
    pub(crate) moved: Option<(u16, u16)>,
}

impl UdpSockets {
    /// Hands each socket to its process, by binary: sensor-io takes `sensor_io.bind`, the
    /// plant `plant.bind`.
    pub(crate) fn hand_to(&self, procs: &mut [Proc]) {
        for p in procs {
            p.udp_fd = match p.cfg.binary.get_ref().as_str() {
                "sensor-io" => Some(self.sensor_io.as_raw_fd()),
                "hexsim" => self.plant.as_ref().map(|s| s.as_raw_fd()),
                _ => None,
            };
        }
    }
}

/// Binds the run's robot link. A real robot's address stays as configured: sensor-io's in
/// use is refused (exit code 2). The simulated robot's two ports are the run's own: when
/// another mesh holds them, the run takes two free ones and says so.
pub(crate) fn udp_sockets(launch: &Launch) -> Result<UdpSockets> {
    let f = &launch.file;
    let name = launch.path.display();
    let Some(p) = &f.plant else {
        let sensor_io = UdpSocket::bind(&f.sensor_io.bind).map_err(|e| {
            BadConfig(format!(
                "{name}: sensor_io.bind: {}: {e} (another mesh, or another program on it)",
                f.sensor_io.bind
            ))
        })?;
        return Ok(UdpSockets {
            sensor_io,
            plant: None,
            moved: None,
        });
    };
    if let (Ok(plant), Ok(sensor_io)) =
        (UdpSocket::bind(&p.bind), UdpSocket::bind(&f.sensor_io.bind))
    {
        return Ok(UdpSockets {
            sensor_io,
            plant: Some(plant),
            moved: None,
        });
    }
    let any_port = |addr: &str| -> Result<(UdpSocket, u16)> {
        let mut a: std::net::SocketAddr = addr.parse()?;
        a.set_port(0);
        let s = UdpSocket::bind(a)?;
        let port = s.local_addr()?.port();
        Ok((s, port))
    };
    let (plant, plant_port) = any_port(&p.bind)?;
    let (sensor_io, io_port) = any_port(&f.sensor_io.bind)?;
    let mut probe = launch.clone();
    if !probe.set_sim_ports(plant_port, io_port) {
        return Err(BadConfig(format!(
            "{name}: plant.bind {} or sensor_io.bind {} is in use, and the plant and sensor-io do not point at each other, so no other ports can be chosen",
            p.bind, f.sensor_io.bind
        ))
        .into());
    }
    tracing::warn!(
        configured = format!("{} / {}", p.bind, f.sensor_io.bind),
        plant = plant_port,
        sensor_io = io_port,
        "the simulated robot's ports are in use (another mesh?): this run uses others"
    );
    Ok(UdpSockets {
        sensor_io,
        plant: Some(plant),
        moved: Some((plant_port, io_port)),
    })
}

/// Asks Linux PM QoS for CPU wake-ups within `us` while the returned file stays open (an idle
/// vCPU here woke an hrtimer 41 us late at p50 and 229 us at p99, 22 and 56 us with 0).
pub fn cpu_wakeup_latency(us: u32) -> Option<std::fs::File> {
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
