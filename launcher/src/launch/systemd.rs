//! systemd's service notifications (`sd_notify(3)`, the datagram protocol, no libsystemd):
//! `READY=1` once every process is ready, `WATCHDOG=1` at half of `WATCHDOG_USEC` while the
//! mesh is healthy (every process running), `STOPPING=1` when the run ends. A launcher that
//! hangs, or a mesh that stays broken, stops petting: systemd then kills and restarts the
//! service (`WatchdogSec=` in deploy/systemd/hexmesh.service). Outside systemd, nothing.

use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

pub(crate) struct Notify {
    to: Option<(UnixDatagram, SocketAddr)>,
    /// Half the watchdog's period, when systemd asks for pets.
    pet_every: Option<Duration>,
    last_pet: Option<Instant>,
}

/// `NOTIFY_SOCKET`'s address: a path, or `@name` for an abstract socket.
fn address(v: &str) -> Option<SocketAddr> {
    match v.strip_prefix('@') {
        Some(name) => SocketAddr::from_abstract_name(name.as_bytes()).ok(),
        None if v.starts_with('/') => SocketAddr::from_pathname(v).ok(),
        None => None,
    }
}

/// The pet period for `WATCHDOG_USEC` (and `WATCHDOG_PID`, which must be ours when set).
fn pet_period(usec: Option<&str>, pid: Option<&str>) -> Option<Duration> {
    if pid.is_some_and(|p| p.parse::<u32>().ok() != Some(std::process::id())) {
        return None;
    }
    let us: u64 = usec?.parse().ok().filter(|u| *u > 0)?;
    Some(Duration::from_micros(us / 2))
}

impl Notify {
    pub(crate) fn from_env() -> Self {
        let var = |k: &str| std::env::var(k).ok();
        let to = var("NOTIFY_SOCKET").and_then(|v| {
            let addr = address(&v)?;
            Some((UnixDatagram::unbound().ok()?, addr))
        });
        let pet_every = to.as_ref().and_then(|_| {
            pet_period(
                var("WATCHDOG_USEC").as_deref(),
                var("WATCHDOG_PID").as_deref(),
            )
        });
        if let Some(p) = pet_every {
            tracing::info!(
                every_ms = p.as_millis() as u64,
                "petting systemd's watchdog"
            );
        }
        Notify {
            to,
            pet_every,
            last_pet: None,
        }
    }

    fn send(&self, msg: &str) {
        if let Some((s, a)) = &self.to {
            if let Err(e) = s.send_to_addr(msg.as_bytes(), a) {
                tracing::warn!("systemd notification `{msg}`: {e}");
            }
        }
    }

    pub(crate) fn ready(&self, processes: usize) {
        self.send(&format!("READY=1\nSTATUS=running, {processes} processes"));
    }

    pub(crate) fn stopping(&self, reason: &str) {
        self.send(&format!("STOPPING=1\nSTATUS=stopping: {reason}"));
    }

    /// Once a supervision pass: a pet when due and the mesh is `healthy`.
    pub(crate) fn pass(&mut self, healthy: bool) {
        let Some(every) = self.pet_every else {
            return;
        };
        if healthy && self.last_pet.is_none_or(|t| t.elapsed() >= every) {
            self.send("WATCHDOG=1");
            self.last_pet = Some(Instant::now());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_socket_address_and_watchdog_period_are_read_as_systemd_gives_them() {
        assert!(address("/run/systemd/notify").is_some());
        assert!(address("@/org/freedesktop/systemd1/notify/123").is_some());
        assert!(address("relative").is_none());
        assert_eq!(
            pet_period(Some("2000000"), None),
            Some(Duration::from_secs(1))
        );
        let me = std::process::id().to_string();
        assert_eq!(
            pet_period(Some("2000000"), Some(&me)),
            Some(Duration::from_secs(1))
        );
        assert_eq!(
            pet_period(Some("2000000"), Some("1")),
            None,
            "another process's watchdog"
        );
        assert_eq!(pet_period(Some("0"), None), None);
        assert_eq!(pet_period(None, None), None);
    }

    /// The messages reach a socket standing in for systemd's; pets only when healthy and due.
    #[test]
    fn ready_pets_and_stopping_arrive_and_an_unhealthy_mesh_is_not_petted() {
        let dir = std::env::temp_dir().join(format!("hexmesh-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        let _ = std::fs::remove_file(&path);
        let systemd = UnixDatagram::bind(&path).unwrap();
        systemd.set_nonblocking(true).unwrap();
        let mut n = Notify {
            to: Some((
                UnixDatagram::unbound().unwrap(),
                SocketAddr::from_pathname(&path).unwrap(),
            )),
            pet_every: Some(Duration::from_millis(20)),
            last_pet: None,
        };
        let recv = || {
            let mut b = [0u8; 256];
            let mut got = Vec::new();
            while let Ok(k) = systemd.recv(&mut b) {
                got.push(String::from_utf8_lossy(&b[..k]).into_owned());
            }
            got
        };
        n.ready(11);
        n.pass(true);
        n.pass(true); // not due yet
        assert_eq!(
            recv(),
            ["READY=1\nSTATUS=running, 11 processes", "WATCHDOG=1"]
        );
        std::thread::sleep(Duration::from_millis(25));
        n.pass(false);
        assert!(recv().is_empty(), "a broken mesh is not petted");
        n.pass(true);
        n.stopping("duration reached");
        assert_eq!(
            recv(),
            [
                "WATCHDOG=1",
                "STOPPING=1\nSTATUS=stopping: duration reached"
            ]
        );
    }
}
