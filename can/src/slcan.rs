//! The serial-line CAN protocol (SLCAN, Lawicel) of USB-CAN adapters: ASCII lines ended by CR.
//!
//! Frames: `tiiiL<data>` (11-bit), `TiiiiiiiiL<data>` (29-bit), `r`/`R` remote, and the CAN FD
//! extension of CANable 2.0 firmware and python-can: `d`/`D` (FD), `b`/`B` (FD with bit-rate
//! switch) with a hex length code 0-F. Adapters may append a 4-digit timestamp. Replies: CR is
//! "ok", BEL (0x07) an error, `z`/`Z` a transmit acknowledgement, `Fxx` the status flags.
//! [`Expect`] tracks which reply each of the host's commands and frames is owed.
//! Lines are parsed in a fixed buffer: no allocation.

use crate::CanFrame;

/// Longest line: `D` + 8 id + 1 dlc + 128 data + 4 timestamp.
pub const MAX_LINE: usize = 142;

const FD_LEN: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Lawicel status flags (reply to `F`).
pub mod status {
    pub const ERROR_WARNING: u8 = 1 << 2;
    pub const DATA_OVERRUN: u8 = 1 << 3;
    pub const ERROR_PASSIVE: u8 = 1 << 5;
    pub const ARBITRATION_LOST: u8 = 1 << 6;
    pub const BUS_ERROR: u8 = 1 << 7;
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Line {
    Frame(CanFrame),
    Remote {
        id: u32,
    },
    /// CR alone: a command done.
    Ok,
    /// `z`/`Z`: a frame the host gave was sent on the bus.
    Ack,
    /// BEL: the adapter refused a command or a frame.
    Error,
    /// A host command (open, close, bit rate, version, ...): its letter and the byte after it
    /// (0 if none). Seen by the device side; on the host side the peer is a host too.
    Command {
        cmd: u8,
        arg: u8,
    },
    /// Status flags reply.
    Status(u8),
    /// `F` alone: the host asks for the status flags.
    StatusRequest,
    /// Anything else, or a line too long for any frame.
    Garbage,
}

fn hex(c: u8) -> Option<u32> {
    match c {
        b'0'..=b'9' => Some((c - b'0') as u32),
        b'a'..=b'f' => Some((c - b'a' + 10) as u32),
        b'A'..=b'F' => Some((c - b'A' + 10) as u32),
        _ => None,
    }
}

fn hex_n(s: &[u8]) -> Option<u32> {
    s.iter().try_fold(0u32, |a, &c| Some(a << 4 | hex(c)?))
}

/// One line without its terminator.
pub fn parse_line(l: &[u8]) -> Line {
    let Some(&c) = l.first() else {
        return Line::Ok;
    };
    let (idw, fd, remote) = match c {
        b't' => (3, false, false),
        b'T' | b'x' => (8, false, false),
        b'r' => (3, false, true),
        b'R' => (8, false, true),
        b'd' | b'b' => (3, true, false),
        b'D' | b'B' => (8, true, false),
        b'z' | b'Z' if l.len() == 1 => return Line::Ack,
        b'F' if l.len() == 1 => return Line::StatusRequest,
        b'F' if l.len() == 3 => {
            return hex_n(&l[1..]).map_or(Line::Garbage, |f| Line::Status(f as u8))
        }
        b'O' | b'C' | b'L' | b'S' | b's' | b'V' | b'v' | b'N' | b'F' | b'Z' | b'M' | b'm'
        | b'X' | b'W' | b'Q' | b'U' | b'A'
            if l.len() <= 10 && l[1..].iter().all(|c| c.is_ascii_alphanumeric()) =>
        {
            return Line::Command {
                cmd: c,
                arg: l.get(1).copied().unwrap_or(0),
            }
        }
        _ => return Line::Garbage,
    };
    if l.len() < 1 + idw + 1 {
        return Line::Garbage;
    }
    let Some(id) = hex_n(&l[1..1 + idw]) else {
        return Line::Garbage;
    };
    let extended = idw == 8;
    if id > if extended { 0x1fff_ffff } else { 0x7ff } {
        return Line::Garbage;
    }
    let Some(code) = hex(l[1 + idw]) else {
        return Line::Garbage;
    };
    let len = if fd {
        FD_LEN[code as usize]
    } else if code <= 8 {
        code as u8
    } else {
        return Line::Garbage;
    };
    let body = &l[2 + idw..];
    if remote {
        return if body.is_empty() || body.len() == 4 && hex_n(body).is_some() {
            Line::Remote { id }
        } else {
            Line::Garbage
        };
    }
    let n = 2 * len as usize;
    // exactly the data, or the data and a 4-digit timestamp
    if !(body.len() == n || body.len() == n + 4) {
        return Line::Garbage;
    }
    let mut f = CanFrame {
        id,
        extended,
        fd,
        len,
        data: [0; 64],
    };
    for i in 0..len as usize {
        match (hex(body[2 * i]), hex(body[2 * i + 1])) {
            (Some(a), Some(b)) => f.data[i] = (a << 4 | b) as u8,
            _ => return Line::Garbage,
        }
    }
    if body.len() == n + 4 && hex_n(&body[n..]).is_none() {
        return Line::Garbage;
    }
    Line::Frame(f)
}

/// Splits a byte stream into lines.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_LINE],
    len: usize,
    overflow: bool,
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder {
            buf: [0; MAX_LINE],
            len: 0,
            overflow: false,
        }
    }
}

impl Decoder {
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(Line)) {
        for &b in bytes {
            match b {
                b'\r' | 0x07 => {
                    let line = if self.overflow {
                        Line::Garbage
                    } else if b == 0x07 && self.len == 0 {
                        Line::Error
                    } else if b == 0x07 {
                        Line::Garbage
                    } else {
                        parse_line(&self.buf[..self.len])
                    };
                    self.len = 0;
                    self.overflow = false;
                    out(line);
                }
                // some adapters end lines with CR LF
                b'\n' if self.len == 0 => {}
                _ if self.len < MAX_LINE => {
                    self.buf[self.len] = b;
                    self.len += 1;
                }
                _ => self.overflow = true,
            }
        }
    }
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// What the host is owed a reply for, oldest first (an SLCAN line answers in order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Owed {
    /// `C`: CR, or BEL from an adapter that was closed already (both fine).
    Close,
    /// `Sn`, `O`: CR; BEL means the adapter refused to set up or open.
    Setup(u8),
    /// `F`: an `Fxx` line (BEL: refused).
    Status,
    /// A frame: `z`/`Z` once sent (BEL: refused, e.g. the channel is closed). Adapters that
    /// never acknowledge frames are tolerated: a frame's entry is dropped when a later reply
    /// comes or the queue is full.
    Frame,
}

/// How a reply matched what was owed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// As owed.
    Expected,
    /// BEL for `Sn` or `O` (the letter): the adapter is not open.
    SetupRefused(u8),
    /// BEL for a frame or `F`.
    Refused,
    /// Nothing was owed that this answers.
    Unexpected,
}

/// The host's queue of owed replies: fixed size, no allocation.
#[derive(Debug, Clone)]
pub struct Expect {
    q: [Owed; 64],
    head: usize,
    len: usize,
}

impl Default for Expect {
    fn default() -> Self {
        Expect {
            q: [Owed::Frame; 64],
            head: 0,
            len: 0,
        }
    }
}

impl Expect {
    pub fn push(&mut self, o: Owed) {
        if self.len == self.q.len() {
            // full of unacknowledged frames (or a silent adapter): forget the oldest
            self.pop();
        }
        let n = self.q.len();
        self.q[(self.head + self.len) % n] = o;
        self.len += 1;
    }

    fn front(&self) -> Option<Owed> {
        (self.len > 0).then(|| self.q[self.head])
    }

    fn pop(&mut self) -> Option<Owed> {
        let o = self.front()?;
        self.head = (self.head + 1) % self.q.len();
        self.len -= 1;
        Some(o)
    }

    /// Matches one reply line (`Ok`, `Ack`, `Error`, `Status`) against the oldest owed.
    pub fn reply(&mut self, l: &Line) -> Reply {
        if matches!(l, Line::Ack) {
            return match self.front() {
                Some(Owed::Frame) => {
                    self.pop();
                    Reply::Expected
                }
                _ => Reply::Unexpected,
            };
        }
        if !matches!(l, Line::Error) {
            // CR and Fxx answer commands: frames before them were not acknowledged
            while self.front() == Some(Owed::Frame) {
                self.pop();
            }
        }
        match (self.pop(), l) {
            (Some(Owed::Close), Line::Ok | Line::Error) => Reply::Expected,
            (Some(Owed::Setup(_)), Line::Ok) => Reply::Expected,
            (Some(Owed::Setup(c)), Line::Error) => Reply::SetupRefused(c),
            (Some(Owed::Status), Line::Status(_)) => Reply::Expected,
            (Some(Owed::Status | Owed::Frame), Line::Error) => Reply::Refused,
            _ => Reply::Unexpected,
        }
    }

    pub fn pending(&self) -> usize {
        self.len
    }
}

/// Encodes `f` as one SLCAN line with its CR; returns the length written.
pub fn encode(f: &CanFrame, out: &mut [u8; MAX_LINE + 1]) -> usize {
    let (c, idw) = match (f.fd, f.extended) {
        (false, false) => (b't', 3),
        (false, true) => (b'T', 8),
        (true, false) => (b'd', 3),
        (true, true) => (b'D', 8),
    };
    out[0] = c;
    for i in 0..idw {
        out[1 + i] = HEX[((f.id >> (4 * (idw - 1 - i))) & 0xf) as usize];
    }
    let code = if f.fd {
        FD_LEN.iter().position(|&l| l >= f.len).unwrap_or(15)
    } else {
        f.len.min(8) as usize
    };
    let len = if f.fd { FD_LEN[code] } else { code as u8 } as usize;
    out[1 + idw] = HEX[code];
    let mut p = 2 + idw;
    for i in 0..len {
        let b = f.data[i];
        out[p] = HEX[(b >> 4) as usize];
        out[p + 1] = HEX[(b & 0xf) as usize];
        p += 2;
    }
    out[p] = b'\r';
    p + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(s: &[u8]) -> Vec<Line> {
        let mut d = Decoder::default();
        let mut v = Vec::new();
        d.feed(s, |l| v.push(l));
        v
    }

    #[test]
    fn frames_round_trip() {
        for f in [
            CanFrame::new(0x123, &[1, 2, 0xab]),
            CanFrame::new(0x1abcdef0, &[0; 8]),
            CanFrame::new(0x7ff, &[]),
            CanFrame::new(0x100, &[7; 16]),
        ] {
            let mut b = [0; MAX_LINE + 1];
            let n = encode(&f, &mut b);
            assert_eq!(lines(&b[..n]), vec![Line::Frame(f)]);
        }
        let mut b = [0; MAX_LINE + 1];
        let n = encode(&CanFrame::new(0x105, &[0xde, 0xad]), &mut b);
        assert_eq!(&b[..n], b"t1052DEAD\r");
    }

    #[test]
    fn replies_commands_and_garbage_are_told_apart() {
        let v = lines(b"\r\x07z\rF85\rO\rS8\rV\rhello\rt12\rt1233AABB\rt8001FF\rt1232AABB0123\r");
        assert_eq!(v[0], Line::Ok);
        assert_eq!(v[1], Line::Error);
        assert_eq!(v[2], Line::Ack);
        assert_eq!(v[3], Line::Status(0x85));
        assert_eq!(
            &v[4..7],
            &[
                Line::Command { cmd: b'O', arg: 0 },
                Line::Command {
                    cmd: b'S',
                    arg: b'8'
                },
                Line::Command { cmd: b'V', arg: 0 }
            ]
        );
        // no frame: unknown command, too short, data shorter than its DLC, 12-bit id
        assert_eq!(&v[7..11], &[Line::Garbage; 4]);
        // with a timestamp
        assert!(matches!(v[11], Line::Frame(f) if f.id == 0x123 && f.payload() == [0xaa, 0xbb]));
    }

    #[test]
    fn replies_are_matched_to_what_the_host_is_owed() {
        let mut e = Expect::default();
        for o in [
            Owed::Close,
            Owed::Setup(b'S'),
            Owed::Setup(b'O'),
            Owed::Frame,
            Owed::Frame,
        ] {
            e.push(o);
        }
        // a closed Lawicel adapter answers C with BEL; then CR, CR, z, BEL (a refused frame)
        let got: Vec<Reply> = [Line::Error, Line::Ok, Line::Ok, Line::Ack, Line::Error]
            .iter()
            .map(|l| e.reply(l))
            .collect();
        assert_eq!(
            got,
            [
                Reply::Expected,
                Reply::Expected,
                Reply::Expected,
                Reply::Expected,
                Reply::Refused
            ]
        );
        // nothing owed
        assert_eq!(e.reply(&Line::Ok), Reply::Unexpected);
        assert_eq!(e.reply(&Line::Ack), Reply::Unexpected);
        // an adapter that refuses to open
        e.push(Owed::Setup(b'O'));
        assert_eq!(e.reply(&Line::Error), Reply::SetupRefused(b'O'));
        // one that never acknowledges frames: its status reply still matches
        for _ in 0..200 {
            e.push(Owed::Frame);
        }
        e.push(Owed::Status);
        assert_eq!(e.reply(&Line::Status(0)), Reply::Expected);
        assert_eq!(e.pending(), 0);
    }

    #[test]
    fn an_overlong_line_is_one_garbage_and_the_next_line_parses() {
        let mut s = vec![b'x'; 500];
        s.extend_from_slice(b"\rt1231FF\r");
        let v = lines(&s);
        assert_eq!(v.len(), 2);
        assert_eq!(v[0], Line::Garbage);
        assert!(matches!(v[1], Line::Frame(_)));
    }

    #[test]
    fn split_reads_join_and_nothing_allocates() {
        let mut d = Decoder::default();
        let mut n = 0;
        let (allocs, ()) = alloc_count::count(|| {
            for _ in 0..1000 {
                d.feed(b"t10", |_| n += 1);
                d.feed(b"02AB", |_| n += 1);
                d.feed(b"CD\r", |_| n += 1);
            }
        });
        assert_eq!((n, allocs), (1000, 0));
    }
}
