//! The transports behind one interface: SLCAN over a serial port (a USB-CAN adapter's tty, or a
//! pty) and Linux SocketCAN (raw, classic and FD frames, error frames on).

use crate::slcan::{self, Line, Owed, Reply};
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
    /// The adapter refused to set up (`S`) or open (`O`) its channel (BEL): it sends and
    /// receives nothing until it is opened (the host reopens it, see [`CanPort::reopen`]).
    SetupRefused(u8),
    /// The adapter refused a frame (BEL): its channel is closed, or its queue is full.
    FrameRefused,
}

/// Which side of an SLCAN link this end is: the host opens the adapter (`C`, `S8`, `O`) and
/// matches its replies; the device side (the plant standing in for adapter and bus) answers
/// as the documented firmware does (docs/can.md, "The adapter's replies").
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
            CanPort::Slcan(p) => {
                p.expect.push(Owed::Status);
                p.write_all(b"F\r")
            }
            CanPort::SocketCan(_) => Ok(()),
        }
    }

    /// Device side: the host opened the channel. Host side and SocketCAN: always true.
    pub fn is_open(&self) -> bool {
        match self {
            CanPort::Slcan(p) => p.role == Role::Host || p.open,
            CanPort::SocketCan(_) => true,
        }
    }

    /// SLCAN host only: sets the adapter up and opens its channel again (`C`, `S8`, `O`), as
    /// at start-up; for an adapter that refused a frame or was reset.
    pub fn reopen(&mut self) -> io::Result<()> {
        match self {
            CanPort::Slcan(p) if p.role == Role::Host => p.open_channel(),
            _ => Ok(()),
        }
    }

    /// Device side: the status flags the adapter answers `F` with from now on
    /// ([`slcan::status`]).
    pub fn set_status_flags(&mut self, flags: u8) {
        if let CanPort::Slcan(p) = self {
            p.status_flags = flags;
        }
    }
}

pub struct SlcanPort {
    fd: std::os::fd::OwnedFd,
    decoder: slcan::Decoder,
    buf: [u8; 4096],
    role: Role,
    /// Device side: the channel is open (frames pass both ways).
    open: bool,
    /// Host side: the replies the adapter owes.
    expect: slcan::Expect,
    /// Device side: the status flags it answers `F` with.
    status_flags: u8,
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
        Self::from_fd(fd, role).map_err(err)
    }

    /// A port on a descriptor opened elsewhere (a pty master, a serial port set up by the
    /// caller); the host side opens the adapter.
    pub fn from_fd(fd: std::os::fd::OwnedFd, role: Role) -> io::Result<Self> {
        let mut p = SlcanPort {
            fd,
            decoder: slcan::Decoder::default(),
            buf: [0; 4096],
            role,
            open: false,
            expect: slcan::Expect::default(),
            status_flags: 0,
        };
        if role == Role::Host {
            p.open_channel()?;
        }
        Ok(p)
    }

    /// Closes whatever was open, 1 Mbit/s, opens.
    fn open_channel(&mut self) -> io::Result<()> {
        self.expect.push(Owed::Close);
        self.expect.push(Owed::Setup(b'S'));
        self.expect.push(Owed::Setup(b'O'));
        self.write_all(b"C\rS8\rO\r")
    }

    /// Device side: the documented firmware's answer to one line from the host.
    fn answer(&mut self, l: &Line, out: &mut impl FnMut(RxEvent)) {
        const OK: &[u8] = b"\r";
        const BEL: &[u8] = b"\x07";
        let reply: &[u8] = match *l {
            Line::Frame(f) if self.open => {
                out(RxEvent::Frame(f));
                if f.extended {
                    b"Z\r"
                } else {
                    b"z\r"
                }
            }
            Line::Frame(_) => {
                out(RxEvent::Reject(reject::BUS_ERROR));
                BEL
            }
            Line::Command { cmd: b'C', .. } => {
                self.open = false;
                OK
            }
            Line::Command { cmd: b'S', arg } if !self.open && (b'0'..=b'8').contains(&arg) => OK,
            Line::Command {
                cmd: b'O' | b'L', ..
            } if !self.open => {
                self.open = true;
                OK
            }
            Line::StatusRequest => {
                out(RxEvent::StatusRequest);
                const HEX: &[u8; 16] = b"0123456789ABCDEF";
                let f = self.status_flags;
                let _ =
                    self.write_all(&[b'F', HEX[(f >> 4) as usize], HEX[(f & 0xf) as usize], b'\r']);
                return;
            }
            Line::Remote { .. } => {
                out(RxEvent::Reject(reject::UNKNOWN_ID));
                BEL
            }
            Line::Garbage => {
                out(RxEvent::Reject(reject::GARBAGE));
                BEL
            }
            // a command this firmware does not take, or one out of order (O when open)
            Line::Command { .. } => BEL,
            // replies from a host: the peer is an adapter too
            Line::Ok | Line::Ack | Line::Error | Line::Status(_) => {
                out(RxEvent::Reject(reject::UNEXPECTED_REPLY));
                return;
            }
        };
        let _ = self.write_all(reply);
    }

    /// Host side: a line from the adapter.
    fn take(&mut self, l: &Line, out: &mut impl FnMut(RxEvent)) {
        match *l {
            Line::Frame(f) => out(RxEvent::Frame(f)),
            Line::Remote { .. } => out(RxEvent::Reject(reject::UNKNOWN_ID)),
            Line::Garbage => out(RxEvent::Reject(reject::GARBAGE)),
            Line::StatusRequest => out(RxEvent::StatusRequest),
            // a host command from the peer: the peer is a host too (a bridge); nothing owed
            Line::Command { .. } => {}
            Line::Ok | Line::Ack | Line::Error | Line::Status(_) => {
                match self.expect.reply(l) {
                    Reply::Expected => {}
                    Reply::SetupRefused(c) => {
                        out(RxEvent::Reject(reject::BUS_ERROR));
                        out(RxEvent::SetupRefused(c));
                    }
                    Reply::Refused => {
                        out(RxEvent::Reject(reject::BUS_ERROR));
                        out(RxEvent::FrameRefused);
                    }
                    Reply::Unexpected => out(RxEvent::Reject(reject::UNEXPECTED_REPLY)),
                }
                if let Line::Status(s) = *l {
                    out(RxEvent::Status(s));
                }
            }
        }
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

    /// Host: a frame for the adapter to send. Device: a frame from the bus for the host, which
    /// a closed channel does not pass (an error).
    pub fn send(&mut self, f: &CanFrame) -> io::Result<()> {
        if self.role == Role::Device && !self.open {
            return Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "the adapter's channel is not open",
            ));
        }
        let mut line = [0u8; slcan::MAX_LINE + 1];
        let n = slcan::encode(f, &mut line);
        if self.role == Role::Host {
            self.expect.push(Owed::Frame);
        }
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
            // lines are decoded into a fixed list first (answering writes to the same port): 64
            // bytes hold at most 64 lines
            let mut lines = [Line::Ok; 64];
            let mut at = 0;
            let n = n as usize;
            while at < n {
                let end = (at + 64).min(n);
                let (dec, buf) = (&mut self.decoder, &self.buf);
                let mut count = 0;
                dec.feed(&buf[at..end], |l| {
                    if count < lines.len() {
                        lines[count] = l;
                        count += 1;
                    }
                });
                at = end;
                for l in &lines[..count] {
                    match self.role {
                        Role::Host => self.take(l, out),
                        Role::Device => self.answer(l, out),
                    }
                }
            }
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
    use std::os::fd::{FromRawFd, OwnedFd};

    /// Host and device ends of one pty (the device on its master side), non-blocking.
    fn pty_link() -> (CanPort, CanPort) {
        let (mut m, mut s) = (0, 0);
        // SAFETY: out-pointers to two ints; no name, termios or window size.
        let r = unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty");
        // SAFETY: fresh descriptors we own.
        let (m, s) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        for fd in [&m, &s] {
            // SAFETY: plain fcntl and termios calls on valid descriptors.
            unsafe {
                let fl = libc::fcntl(fd.as_raw_fd(), libc::F_GETFL);
                libc::fcntl(fd.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK);
                let mut t: libc::termios = std::mem::zeroed();
                if libc::tcgetattr(fd.as_raw_fd(), &mut t) == 0 {
                    libc::cfmakeraw(&mut t);
                    libc::tcsetattr(fd.as_raw_fd(), libc::TCSANOW, &t);
                }
            }
        }
        let device = CanPort::Slcan(Box::new(SlcanPort::from_fd(m, Role::Device).unwrap()));
        let host = CanPort::Slcan(Box::new(SlcanPort::from_fd(s, Role::Host).unwrap()));
        (host, device)
    }

    /// Reads both ends until neither has anything for a few ms; the events of each.
    fn exchange(host: &mut CanPort, device: &mut CanPort) -> (Vec<RxEvent>, Vec<RxEvent>) {
        let (mut h, mut d) = (Vec::new(), Vec::new());
        let mut quiet = 0;
        while quiet < 5 {
            let n = h.len() + d.len();
            device.read(&mut |e| d.push(e)).unwrap();
            host.read(&mut |e| h.push(e)).unwrap();
            quiet = if h.len() + d.len() == n { quiet + 1 } else { 0 };
            std::thread::sleep(Duration::from_millis(2));
        }
        (h, d)
    }

    #[test]
    fn the_adapter_stand_in_answers_as_the_documented_firmware_and_the_host_matches_it() {
        let (mut host, mut device) = pty_link();
        assert!(!device.is_open());
        // C, S8, O: three CRs, nothing unexpected
        let (h, d) = exchange(&mut host, &mut device);
        assert!(device.is_open());
        assert_eq!((h.len(), d.len()), (0, 0), "{h:?} {d:?}");
        // a frame each way: the device acknowledges the host's with z
        let f = CanFrame::new(0x081, &[1, 2, 3, 4, 5, 6, 7, 0]);
        host.send(&f).unwrap();
        device.send(&CanFrame::new(0x101, &[9; 8])).unwrap();
        let (h, d) = exchange(&mut host, &mut device);
        assert_eq!(d, [RxEvent::Frame(f)]);
        assert!(
            matches!(h[..], [RxEvent::Frame(g)] if g.id == 0x101),
            "{h:?}"
        );
        // status: the flags the device is set to
        device.set_status_flags(crate::slcan::status::ERROR_PASSIVE);
        host.request_status().unwrap();
        let (h, d) = exchange(&mut host, &mut device);
        assert_eq!(d, [RxEvent::StatusRequest]);
        assert_eq!(h, [RxEvent::Status(crate::slcan::status::ERROR_PASSIVE)]);
        // the channel closed under the host (an adapter reset): a frame gets BEL
        if let CanPort::Slcan(p) = &mut device {
            p.open = false;
        }
        host.send(&f).unwrap();
        let (h, d) = exchange(&mut host, &mut device);
        assert_eq!(d, [RxEvent::Reject(reject::BUS_ERROR)]);
        assert_eq!(
            h,
            [RxEvent::Reject(reject::BUS_ERROR), RxEvent::FrameRefused]
        );
        assert!(device.send(&f).is_err(), "a closed adapter passes nothing");
        // reopened, frames pass again
        host.reopen().unwrap();
        host.send(&f).unwrap();
        let (h, d) = exchange(&mut host, &mut device);
        assert_eq!((h, d), (vec![], vec![RxEvent::Frame(f)]));
        // O when open is refused (BEL): the host is told
        if let CanPort::Slcan(p) = &mut host {
            p.expect.push(Owed::Setup(b'O'));
            p.write_all(b"O\r").unwrap();
        }
        let (h, _) = exchange(&mut host, &mut device);
        assert_eq!(
            h,
            [
                RxEvent::Reject(reject::BUS_ERROR),
                RxEvent::SetupRefused(b'O')
            ]
        );
        // a reply nobody asked for, and garbage the device refuses
        if let CanPort::Slcan(p) = &mut device {
            p.write_all(b"\r").unwrap();
        }
        if let CanPort::Slcan(p) = &mut host {
            p.write_all(b"hello\r").unwrap();
        }
        let (h, d) = exchange(&mut host, &mut device);
        assert_eq!(d, [RxEvent::Reject(reject::GARBAGE)]);
        // the device's BEL for the garbage is owed nothing either
        assert_eq!(
            h,
            [
                RxEvent::Reject(reject::UNEXPECTED_REPLY),
                RxEvent::Reject(reject::UNEXPECTED_REPLY)
            ]
        );
    }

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
