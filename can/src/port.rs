//! The transports behind one interface: SLCAN over a serial port (a USB-CAN adapter's tty, or a
//! pty) and Linux SocketCAN (raw, classic and FD frames, error frames on).

use crate::slcan::{self, Line};
use crate::{reject, CanError, CanFrame};
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

/// What a read produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RxEvent {
    Frame(CanFrame),
    /// A counted problem ([`reject`]).
    Reject(usize),
    /// SLCAN status flags ([`slcan::status`]).
    Status(u8),
    /// The host asked for the status flags (seen by the device side).
    StatusRequest,
}

/// Which side of an SLCAN link this end is: the host opens the adapter (`C`, `S8`, `O`); the
/// device side (the plant standing in for adapter and bus) sends no commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Host,
    Device,
}

pub enum CanPort {
    Slcan(Box<SlcanPort>),
    SocketCan(SocketCanPort),
}

impl CanPort {
    /// `slcan:/dev/ttyACM0` or `socketcan:can0`. A tty that does not exist yet (a pty link
    /// being created) is retried for `wait`.
    pub fn open(spec: &str, role: Role, wait: Duration) -> Result<Self, CanError> {
        if let Some(path) = spec.strip_prefix("slcan:") {
            Ok(CanPort::Slcan(Box::new(SlcanPort::open(path, role, wait)?)))
        } else if let Some(iface) = spec.strip_prefix("socketcan:") {
            Ok(CanPort::SocketCan(SocketCanPort::open(iface)?))
        } else {
            Err(CanError::PortSpec(spec.into()))
        }
    }

    pub fn fd(&self) -> RawFd {
        match self {
            CanPort::Slcan(p) => p.fd.as_raw_fd(),
            CanPort::SocketCan(p) => p.sock.as_raw_fd(),
        }
    }

    pub fn send(&mut self, f: &CanFrame) -> io::Result<()> {
        match self {
            CanPort::Slcan(p) => p.send(f),
            CanPort::SocketCan(p) => p.send(f),
        }
    }

    /// Reads what is there without blocking; one event per frame or problem.
    pub fn read(&mut self, out: &mut impl FnMut(RxEvent)) -> io::Result<()> {
        match self {
            CanPort::Slcan(p) => p.read(out),
            CanPort::SocketCan(p) => p.read(out),
        }
    }

    /// SLCAN only: asks the adapter for its status flags (answered by an `Fxx` line).
    pub fn request_status(&mut self) -> io::Result<()> {
        match self {
            CanPort::Slcan(p) => p.write_all(b"F\r"),
            CanPort::SocketCan(_) => Ok(()),
        }
    }

    /// Answers a status request (the device side).
    pub fn send_status(&mut self, flags: u8) -> io::Result<()> {
        const HEX: &[u8; 16] = b"0123456789ABCDEF";
        match self {
            CanPort::Slcan(p) => p.write_all(&[
                b'F',
                HEX[(flags >> 4) as usize],
                HEX[(flags & 0xf) as usize],
                b'\r',
            ]),
            CanPort::SocketCan(_) => Ok(()),
        }
    }
}

/// Waits until one of `ports` is readable or `timeout` passes; returns which are readable as a
/// bit mask. Up to 16 ports.
pub fn poll_readable(fds: &[RawFd], timeout: Duration) -> io::Result<u32> {
    let mut p = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; 16];
    let n = fds.len().min(16);
    for (i, fd) in fds.iter().take(n).enumerate() {
        p[i] = libc::pollfd {
            fd: *fd,
            events: libc::POLLIN,
            revents: 0,
        };
    }
    let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
    // SAFETY: p holds n initialised pollfds.
    let r = unsafe { libc::poll(p.as_mut_ptr(), n as libc::nfds_t, ms) };
    if r < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(0)
        } else {
            Err(e)
        };
    }
    let mut mask = 0;
    for (i, q) in p.iter().take(n).enumerate() {
        if q.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0 {
            mask |= 1 << i;
        }
    }
    Ok(mask)
}

pub struct SlcanPort {
    fd: std::os::fd::OwnedFd,
    decoder: slcan::Decoder,
    buf: [u8; 4096],
}

impl SlcanPort {
    pub fn open(path: &str, role: Role, wait: Duration) -> Result<Self, CanError> {
        let err = |source| CanError::Io {
            port: format!("slcan:{path}"),
            source,
        };
        let c = std::ffi::CString::new(path)
            .map_err(|_| err(io::Error::new(io::ErrorKind::InvalidInput, "NUL in path")))?;
        let t0 = Instant::now();
        let fd = loop {
            // SAFETY: c is a valid C string.
            let fd = unsafe {
                libc::open(
                    c.as_ptr(),
                    libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
                )
            };
            if fd >= 0 {
                // SAFETY: a fresh descriptor we own.
                break unsafe { <std::os::fd::OwnedFd as std::os::fd::FromRawFd>::from_raw_fd(fd) };
            }
            let e = io::Error::last_os_error();
            if e.kind() != io::ErrorKind::NotFound || t0.elapsed() >= wait {
                return Err(err(e));
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        // raw mode: no echo, no line editing, no CR/NL translation
        // SAFETY: termios is plain data; tcgetattr fails harmlessly on a non-tty.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(fd.as_raw_fd(), &mut t) == 0 {
                libc::cfmakeraw(&mut t);
                libc::cfsetspeed(&mut t, libc::B921600);
                libc::tcsetattr(fd.as_raw_fd(), libc::TCSANOW, &t);
            }
        }
        let mut p = SlcanPort {
            fd,
            decoder: slcan::Decoder::default(),
            buf: [0; 4096],
        };
        if role == Role::Host {
            // close whatever was open, 1 Mbit/s, open
            p.write_all(b"C\rS8\rO\r").map_err(err)?;
        }
        Ok(p)
    }

    fn write_all(&mut self, mut b: &[u8]) -> io::Result<()> {
        let t0 = Instant::now();
        while !b.is_empty() {
            // SAFETY: b is a valid buffer.
            let n = unsafe { libc::write(self.fd.as_raw_fd(), b.as_ptr().cast(), b.len()) };
            if n >= 0 {
                b = &b[n as usize..];
                continue;
            }
            let e = io::Error::last_os_error();
            match e.kind() {
                io::ErrorKind::Interrupted => {}
                // the line is full: a partial line would corrupt the next, so wait briefly
                io::ErrorKind::WouldBlock if t0.elapsed() < Duration::from_millis(5) => {
                    let mut p = libc::pollfd {
                        fd: self.fd.as_raw_fd(),
                        events: libc::POLLOUT,
                        revents: 0,
                    };
                    // SAFETY: one valid pollfd.
                    unsafe { libc::poll(&mut p, 1, 1) };
                }
                _ => return Err(e),
            }
        }
        Ok(())
    }

    pub fn send(&mut self, f: &CanFrame) -> io::Result<()> {
        let mut line = [0u8; slcan::MAX_LINE + 1];
        let n = slcan::encode(f, &mut line);
        self.write_all(&line[..n])
    }

    pub fn read(&mut self, out: &mut impl FnMut(RxEvent)) -> io::Result<()> {
        loop {
            // SAFETY: buf is valid for its length.
            let n = unsafe {
                libc::read(
                    self.fd.as_raw_fd(),
                    self.buf.as_mut_ptr().cast(),
                    self.buf.len(),
                )
            };
            if n == 0 {
                return Ok(());
            }
            if n < 0 {
                let e = io::Error::last_os_error();
                return match e.kind() {
                    io::ErrorKind::WouldBlock => Ok(()),
                    io::ErrorKind::Interrupted => continue,
                    // a pty whose other side closed reads EIO: nothing to read
                    _ if e.raw_os_error() == Some(libc::EIO) => Ok(()),
                    _ => Err(e),
                };
            }
            let (dec, buf) = (&mut self.decoder, &self.buf);
            dec.feed(&buf[..n as usize], |l| match l {
                Line::Frame(f) => out(RxEvent::Frame(f)),
                Line::Remote { .. } => out(RxEvent::Reject(reject::UNKNOWN_ID)),
                Line::Garbage => out(RxEvent::Reject(reject::GARBAGE)),
                Line::Error => out(RxEvent::Reject(reject::BUS_ERROR)),
                Line::Status(s) => out(RxEvent::Status(s)),
                Line::StatusRequest => out(RxEvent::StatusRequest),
                Line::Ok | Line::Command => {}
            });
        }
    }
}

pub struct SocketCanPort {
    sock: socketcan::CanFdSocket,
}

impl SocketCanPort {
    pub fn open(iface: &str) -> Result<Self, CanError> {
        use socketcan::{Socket, SocketOptions};
        let err = |source| CanError::Io {
            port: format!("socketcan:{iface}"),
            source,
        };
        let sock = socketcan::CanFdSocket::open(iface).map_err(err)?;
        sock.set_nonblocking(true).map_err(err)?;
        sock.set_error_filter_accept_all().map_err(err)?;
        Ok(SocketCanPort { sock })
    }

    pub fn send(&mut self, f: &CanFrame) -> io::Result<()> {
        use socketcan::{EmbeddedFrame, ExtendedId, Id, Socket, StandardId};
        let id: Id = if f.extended {
            ExtendedId::new(f.id).map(Id::Extended)
        } else {
            StandardId::new(f.id as u16).map(Id::Standard)
        }
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "CAN id out of range"))?;
        let bad = || io::Error::new(io::ErrorKind::InvalidInput, "CAN frame length");
        if f.fd {
            let fr = socketcan::CanFdFrame::new(id, f.payload()).ok_or_else(bad)?;
            self.sock.write_frame(&fr)
        } else {
            let fr = socketcan::CanDataFrame::new(id, f.payload()).ok_or_else(bad)?;
            self.sock.write_frame(&fr)
        }
    }

    pub fn read(&mut self, out: &mut impl FnMut(RxEvent)) -> io::Result<()> {
        use socketcan::{CanAnyFrame, EmbeddedFrame, ErrorCause, Id, Socket};
        let ours = |id: Id, data: &[u8], fd: bool| {
            let (id, extended) = match id {
                Id::Standard(s) => (s.as_raw() as u32, false),
                Id::Extended(e) => (e.as_raw(), true),
            };
            let mut f = CanFrame::new(id, data);
            (f.extended, f.fd) = (extended, fd);
            RxEvent::Frame(f)
        };
        loop {
            match self.sock.read_frame() {
                Ok(CanAnyFrame::Normal(f)) => out(ours(f.id(), f.data(), false)),
                Ok(CanAnyFrame::Fd(f)) => out(ours(f.id(), f.data(), true)),
                Ok(CanAnyFrame::Remote(_)) => out(RxEvent::Reject(reject::UNKNOWN_ID)),
                Ok(CanAnyFrame::Error(e)) => {
                    let e = socketcan::CanError::from(e);
                    let off = e.causes().any(|c| matches!(c, ErrorCause::BusOff));
                    out(RxEvent::Reject(if off {
                        reject::BUS_OFF
                    } else {
                        reject::BUS_ERROR
                    }));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(()),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SocketCAN needs a kernel with CAN (and a `vcan0`): skipped with the reason elsewhere.
    #[test]
    fn socketcan_loopback_on_vcan0() {
        let (a, b) = match (SocketCanPort::open("vcan0"), SocketCanPort::open("vcan0")) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => {
                eprintln!("skipped: no SocketCAN here ({e}); `ip link add vcan0 type vcan && ip link set vcan0 up` to run it");
                return;
            }
        };
        let (mut a, mut b) = (CanPort::SocketCan(a), CanPort::SocketCan(b));
        let f = CanFrame::new(0x123, &[1, 2, 3]);
        a.send(&f).unwrap();
        let mut got = Vec::new();
        for _ in 0..100 {
            b.read(&mut |e| got.push(e)).unwrap();
            if !got.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(got, vec![RxEvent::Frame(f)]);
    }

    #[test]
    fn a_port_spec_names_its_transport() {
        assert!(matches!(
            CanPort::open("can0", Role::Host, Duration::ZERO),
            Err(CanError::PortSpec(_))
        ));
        let e = CanPort::open("slcan:/nonexistent/tty", Role::Host, Duration::ZERO)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("slcan:/nonexistent/tty"), "{e}");
    }
}
