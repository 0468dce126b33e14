//! The robot wire protocol between the control host (or the plant `hexsim`) and sensor-io.
//!
//! Fixed little-endian layout, documented byte by byte in `docs/protocol.md`; encoded by hand
//! with `to_le_bytes` (no serialisation crate), CRC-32 by `crc32fast` (IEEE 802.3, as zlib's
//! `crc32`). Encoding and decoding never allocate.

use thiserror::Error;

pub const MAGIC: [u8; 4] = *b"HXMS";
pub const VERSION: u16 = 2;
pub const KIND_STATE: u16 = 1;
pub const KIND_COMMAND: u16 = 2;
pub const KIND_OBSTACLES: u16 = 3;
pub const HEADER_LEN: usize = 28;
pub const CRC_LEN: usize = 4;
pub use hexmesh_robot::LEGS;
/// Floats per leg in a state frame: theta1..3, cylinder positions x1..3, foot force fx, fy, fz.
pub const LEG_FLOATS: usize = 9;
pub const STATE_PAYLOAD_LEN: usize = 8 + 9 * 4 + 2 * 4 + LEGS * LEG_FLOATS * 4;
/// Obstacles per obstacle frame.
pub const MAX_OBSTACLES: usize = 8;
pub const OBSTACLE_LEN: usize = 28;
pub const OBSTACLES_PAYLOAD_LEN: usize = 8 + MAX_OBSTACLES * OBSTACLE_LEN;
pub const OBSTACLES_FRAME_LEN: usize = HEADER_LEN + OBSTACLES_PAYLOAD_LEN + CRC_LEN;
pub const COMMAND_PAYLOAD_LEN: usize = 8 + LEGS * 3 * 4;
pub const STATE_FRAME_LEN: usize = HEADER_LEN + STATE_PAYLOAD_LEN + CRC_LEN;
pub const COMMAND_FRAME_LEN: usize = HEADER_LEN + COMMAND_PAYLOAD_LEN + CRC_LEN;
/// Largest valid datagram; a receive buffer must be larger to detect `Long`.
pub const MAX_FRAME_LEN: usize = STATE_FRAME_LEN;
const _: () =
    assert!(STATE_FRAME_LEN >= OBSTACLES_FRAME_LEN && STATE_FRAME_LEN >= COMMAND_FRAME_LEN);
/// Command `target_kind`: joint angles theta1..3 in rad (the robot's own valve loop follows).
pub const TARGET_JOINT_ANGLES: u16 = 0;
/// Command `target_kind`: valve spool commands of the hip, thigh and knee cylinders, -1..1.
pub const TARGET_VALVES: u16 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum WireError {
    #[error("datagram shorter than header and CRC ({0} bytes)")]
    Short(usize),
    #[error("datagram longer than any frame ({0} bytes)")]
    Long(usize),
    #[error("bad magic")]
    Magic,
    #[error("unsupported version {0}")]
    Version(u16),
    #[error("unknown message kind {0}")]
    Kind(u16),
    #[error("length does not match the message kind")]
    Length,
    #[error("CRC mismatch")]
    Crc,
    #[error("non-finite number in payload")]
    NonFinite,
    #[error("obstacle count {0} above the frame's capacity")]
    Count(u32),
}

/// One leg's sensors in a state frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LegFrame {
    /// Joint angles theta1, theta2, theta3, rad (from the cylinder displacement sensors).
    pub q: [f32; 3],
    /// Cylinder piston positions from the retracted end, hip, thigh, knee, m.
    pub cylinder: [f32; 3],
    /// Foot force sensor, torso frame, N (the ground pushing the foot; z > 0 carries the robot).
    pub force: [f32; 3],
}

/// One state frame: robot to host, once per control cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StateFrame {
    pub seq: u64,
    pub robot_time_ns: u64,
    pub robot_flags: u32,
    pub missed_commands: u32,
    /// Roll, pitch, yaw (rad); gyro x, y, z (rad/s); accel x, y, z (m/s^2), torso frame.
    pub imu: [f32; 9],
    /// Pump supply pressure, Pa, and supply flow, m^3/s.
    pub supply_pressure: f32,
    pub pump_flow: f32,
    pub legs: [LegFrame; LEGS],
}

/// One obstacle as the vision module reports it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Obstacle {
    /// 1 boulder, 2 trunk, 3 person, 4 car, 5 box, 6 step.
    pub class: u8,
    /// Centre of its footprint on the ground, torso frame, m.
    pub position: [f32; 3],
    /// Length, width, height, m.
    pub size: [f32; 3],
}

/// Obstacle frame: robot (vision module) to host, at the vision rate; `seq` is the state
/// frame it was taken with.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObstacleFrame {
    pub seq: u64,
    pub robot_time_ns: u64,
    pub count: u32,
    pub obstacles: [Obstacle; MAX_OBSTACLES],
}

/// One command frame: host to robot, answering the state frame with the same `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandFrame {
    pub seq: u64,
    pub robot_time_ns: u64,
    /// Bit i set: leg i is held at its last safe command by the host.
    pub held_mask: u32,
    pub target_kind: u16,
    /// Per leg: joint targets theta1, theta2, theta3 (rad).
    pub legs: [[f32; 3]; LEGS],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Frame {
    State(StateFrame),
    Command(CommandFrame),
    Obstacles(ObstacleFrame),
}

struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.buf[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.put(&x.to_le_bytes());
        }
    }
}

fn write_header(w: &mut Writer, kind: u16, payload_len: usize, seq: u64, time: u64) {
    w.put(&MAGIC);
    w.put(&VERSION.to_le_bytes());
    w.put(&kind.to_le_bytes());
    w.put(&(payload_len as u32).to_le_bytes());
    w.put(&seq.to_le_bytes());
    w.put(&time.to_le_bytes());
}

fn finish(w: &mut Writer) {
    let crc = crc32fast::hash(&w.buf[..w.at]);
    w.put(&crc.to_le_bytes());
}

pub fn encode_state(f: &StateFrame, buf: &mut [u8; STATE_FRAME_LEN]) {
    let mut w = Writer { buf, at: 0 };
    write_header(
        &mut w,
        KIND_STATE,
        STATE_PAYLOAD_LEN,
        f.seq,
        f.robot_time_ns,
    );
    w.put(&f.robot_flags.to_le_bytes());
    w.put(&f.missed_commands.to_le_bytes());
    w.f32s(&f.imu);
    w.f32s(&[f.supply_pressure, f.pump_flow]);
    for leg in &f.legs {
        w.f32s(&leg.q);
        w.f32s(&leg.cylinder);
        w.f32s(&leg.force);
    }
    finish(&mut w);
}

pub fn encode_obstacles(f: &ObstacleFrame, buf: &mut [u8; OBSTACLES_FRAME_LEN]) {
    let mut w = Writer { buf, at: 0 };
    write_header(
        &mut w,
        KIND_OBSTACLES,
        OBSTACLES_PAYLOAD_LEN,
        f.seq,
        f.robot_time_ns,
    );
    w.put(&f.count.to_le_bytes());
    w.put(&0u32.to_le_bytes());
    for o in &f.obstacles {
        w.put(&[o.class, 0, 0, 0]);
        w.f32s(&o.position);
        w.f32s(&o.size);
    }
    finish(&mut w);
}

pub fn encode_command(f: &CommandFrame, buf: &mut [u8; COMMAND_FRAME_LEN]) {
    let mut w = Writer { buf, at: 0 };
    write_header(
        &mut w,
        KIND_COMMAND,
        COMMAND_PAYLOAD_LEN,
        f.seq,
        f.robot_time_ns,
    );
    w.put(&f.held_mask.to_le_bytes());
    w.put(&f.target_kind.to_le_bytes());
    w.put(&0u16.to_le_bytes());
    for leg in &f.legs {
        w.f32s(leg);
    }
    finish(&mut w);
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}
fn f32_at(b: &[u8], at: usize) -> Result<f32, WireError> {
    let v = f32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    if v.is_finite() {
        Ok(v)
    } else {
        Err(WireError::NonFinite)
    }
}

/// Validates a datagram (length, magic, version, kind, CRC, finite numbers) and decodes it.
pub fn decode(b: &[u8]) -> Result<Frame, WireError> {
    if b.len() < HEADER_LEN + CRC_LEN {
        return Err(WireError::Short(b.len()));
    }
    if b.len() > MAX_FRAME_LEN {
        return Err(WireError::Long(b.len()));
    }
    if b[0..4] != MAGIC {
        return Err(WireError::Magic);
    }
    let version = u16_at(b, 4);
    if version != VERSION {
        return Err(WireError::Version(version));
    }
    let kind = u16_at(b, 6);
    let expected = match kind {
        KIND_STATE => STATE_PAYLOAD_LEN,
        KIND_COMMAND => COMMAND_PAYLOAD_LEN,
        KIND_OBSTACLES => OBSTACLES_PAYLOAD_LEN,
        k => return Err(WireError::Kind(k)),
    };
    let payload_len = u32_at(b, 8) as usize;
    if payload_len != expected || b.len() != HEADER_LEN + payload_len + CRC_LEN {
        return Err(WireError::Length);
    }
    let body = HEADER_LEN + payload_len;
    if crc32fast::hash(&b[..body]) != u32_at(b, body) {
        return Err(WireError::Crc);
    }
    let seq = u64_at(b, 12);
    let robot_time_ns = u64_at(b, 20);
    let p = HEADER_LEN;
    if kind == KIND_STATE {
        let mut f = StateFrame {
            seq,
            robot_time_ns,
            robot_flags: u32_at(b, p),
            missed_commands: u32_at(b, p + 4),
            ..Default::default()
        };
        for (i, v) in f.imu.iter_mut().enumerate() {
            *v = f32_at(b, p + 8 + 4 * i)?;
        }
        f.supply_pressure = f32_at(b, p + 44)?;
        f.pump_flow = f32_at(b, p + 48)?;
        for (l, leg) in f.legs.iter_mut().enumerate() {
            let at = p + 52 + LEG_FLOATS * 4 * l;
            for i in 0..3 {
                leg.q[i] = f32_at(b, at + 4 * i)?;
                leg.cylinder[i] = f32_at(b, at + 12 + 4 * i)?;
                leg.force[i] = f32_at(b, at + 24 + 4 * i)?;
            }
        }
        Ok(Frame::State(f))
    } else if kind == KIND_OBSTACLES {
        let count = u32_at(b, p);
        if count as usize > MAX_OBSTACLES {
            return Err(WireError::Count(count));
        }
        let mut f = ObstacleFrame {
            seq,
            robot_time_ns,
            count,
            ..Default::default()
        };
        for (i, o) in f.obstacles.iter_mut().enumerate() {
            let at = p + 8 + OBSTACLE_LEN * i;
            o.class = b[at];
            for k in 0..3 {
                o.position[k] = f32_at(b, at + 4 + 4 * k)?;
                o.size[k] = f32_at(b, at + 16 + 4 * k)?;
            }
        }
        Ok(Frame::Obstacles(f))
    } else {
        let mut f = CommandFrame {
            seq,
            robot_time_ns,
            held_mask: u32_at(b, p),
            target_kind: u16_at(b, p + 4),
            ..Default::default()
        };
        for (l, leg) in f.legs.iter_mut().enumerate() {
            for (i, v) in leg.iter_mut().enumerate() {
                *v = f32_at(b, p + 8 + 12 * l + 4 * i)?;
            }
        }
        Ok(Frame::Command(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> StateFrame {
        let mut f = StateFrame {
            seq: 42,
            robot_time_ns: 42_000_000,
            robot_flags: 1,
            missed_commands: 3,
            ..Default::default()
        };
        for (i, v) in f.imu.iter_mut().enumerate() {
            *v = i as f32 * 0.5 - 1.0;
        }
        f.supply_pressure = 12.5e6;
        f.pump_flow = 1.5e-3;
        for (l, leg) in f.legs.iter_mut().enumerate() {
            *leg = LegFrame {
                q: [l as f32, -0.5, 1.25],
                cylinder: [0.1, 0.2, 0.3 + l as f32 * 0.01],
                force: [-10.0, 20.0, 5000.0 + l as f32],
            };
        }
        f
    }

    #[test]
    fn lengths_match_the_document() {
        assert_eq!(STATE_FRAME_LEN, 300);
        assert_eq!(COMMAND_FRAME_LEN, 112);
        assert_eq!(OBSTACLES_FRAME_LEN, 264);
    }

    #[test]
    fn state_round_trips_and_layout_is_little_endian() {
        let mut buf = [0u8; STATE_FRAME_LEN];
        encode_state(&state(), &mut buf);
        assert_eq!(&buf[0..4], b"HXMS");
        assert_eq!(&buf[4..8], &[2, 0, 1, 0]);
        assert_eq!(&buf[8..12], &[12, 1, 0, 0]); // 268
        assert_eq!(&buf[12..20], &42u64.to_le_bytes());
        assert_eq!(&buf[28 + 44..28 + 48], &12.5e6f32.to_le_bytes());
        // first leg's theta2 = -0.5 at payload offset 52 + 4; its fz at 52 + 32
        assert_eq!(&buf[28 + 56..28 + 60], &(-0.5f32).to_le_bytes());
        assert_eq!(&buf[28 + 84..28 + 88], &5000f32.to_le_bytes());
        assert_eq!(decode(&buf), Ok(Frame::State(state())));
    }

    #[test]
    fn command_round_trips() {
        let mut c = CommandFrame {
            seq: 7,
            robot_time_ns: 7_000_000,
            held_mask: 0b100,
            ..Default::default()
        };
        c.legs[5] = [0.1, -0.7, 1.3];
        let mut buf = [0u8; COMMAND_FRAME_LEN];
        encode_command(&c, &mut buf);
        assert_eq!(decode(&buf), Ok(Frame::Command(c)));
    }

    #[test]
    fn obstacles_round_trip_and_count_is_checked() {
        let mut f = ObstacleFrame {
            seq: 9,
            robot_time_ns: 9_000_000,
            count: 2,
            ..Default::default()
        };
        f.obstacles[1] = Obstacle {
            class: 1,
            position: [4.0, -0.5, -0.4],
            size: [0.8, 0.8, 0.5],
        };
        let mut buf = [0u8; OBSTACLES_FRAME_LEN];
        encode_obstacles(&f, &mut buf);
        assert_eq!(buf[28 + 8 + 28], 1);
        assert_eq!(decode(&buf), Ok(Frame::Obstacles(f)));
        f.count = 9;
        encode_obstacles(&f, &mut buf);
        assert_eq!(decode(&buf), Err(WireError::Count(9)));
    }

    #[test]
    fn crc_matches_the_zlib_check_value() {
        // CRC-32/ISO-HDLC check value from the CRC catalogue.
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn every_malformation_is_named() {
        let mut good = [0u8; STATE_FRAME_LEN];
        encode_state(&state(), &mut good);
        assert_eq!(decode(&good[..10]), Err(WireError::Short(10)));
        let long = [0u8; MAX_FRAME_LEN + 1];
        assert_eq!(decode(&long), Err(WireError::Long(MAX_FRAME_LEN + 1)));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(decode(&b), Err(WireError::Magic));
        let mut b = good;
        b[4] = 9;
        assert_eq!(decode(&b), Err(WireError::Version(9)));
        let mut b = good;
        b[6] = 7;
        assert_eq!(decode(&b), Err(WireError::Kind(7)));
        assert_eq!(decode(&good[..STATE_FRAME_LEN - 1]), Err(WireError::Length));
        let mut b = good;
        b[40] ^= 0x10;
        assert_eq!(decode(&b), Err(WireError::Crc));
        // a NaN with a valid CRC is still refused
        let mut f = state();
        f.legs[2].force[2] = f32::NAN;
        encode_state(&f, &mut b);
        assert_eq!(decode(&b), Err(WireError::NonFinite));
    }

    #[test]
    fn random_bytes_never_panic() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut good = [0u8; STATE_FRAME_LEN];
        encode_state(&state(), &mut good);
        for n in 0..20_000usize {
            let mut b = good;
            for _ in 0..(n % 5 + 1) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                b[(x as usize) % b.len()] = (x >> 32) as u8;
            }
            let len = if n % 3 == 0 {
                (x as usize) % (b.len() + 1)
            } else {
                b.len()
            };
            let _ = decode(&b[..len]);
        }
    }
}

/// Property tests of the decoder on datagrams from anywhere (`hexmesh_testkit::config`: a
/// fixed seed); inputs worth keeping by hand are in `fuzz-corpus.txt`.
#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    /// A datagram past the header and CRC checks, its payload whatever it is.
    fn framed(kind: u16, seq: u64, t: u64, payload: &[u8]) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER_LEN + payload.len() + CRC_LEN);
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&kind.to_le_bytes());
        b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&t.to_le_bytes());
        b.extend_from_slice(payload);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// What the decoder must do with `b`: refuse it, or decode it to values that are finite
    /// and, for a state, encode back to the same bytes.
    fn check(b: &[u8]) -> Result<(), TestCaseError> {
        match decode(b) {
            Ok(Frame::State(f)) => {
                let mut out = [0u8; STATE_FRAME_LEN];
                encode_state(&f, &mut out);
                prop_assert_eq!(&out[..], b);
            }
            Ok(Frame::Obstacles(f)) => prop_assert!(f.count as usize <= MAX_OBSTACLES),
            Ok(Frame::Command(f)) => prop_assert!(f.legs.iter().flatten().all(|v| v.is_finite())),
            Err(_) => {}
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(hexmesh_testkit::config(4000, 1))]
        #[test]
        fn any_datagram_is_decoded_or_refused(b in prop::collection::vec(any::<u8>(), 0..=320)) {
            check(&b)?;
        }

        #[test]
        fn a_framed_payload_is_decoded_or_refused(
            kind in 0u16..5,
            seq in any::<u64>(),
            t in any::<u64>(),
            payload in prop::collection::vec(any::<u8>(), 0..=272),
        ) {
            check(&framed(kind, seq, t, &payload))?;
        }

        #[test]
        fn a_state_of_any_bits_of_the_right_length_is_decoded_or_refused(
            payload in prop::collection::vec(any::<u8>(), STATE_PAYLOAD_LEN),
        ) {
            check(&framed(KIND_STATE, 1, 1, &payload))?;
        }
    }

    #[test]
    fn the_kept_corpus_is_decoded_or_refused() {
        let mut n = 0;
        for line in include_str!("../fuzz-corpus.txt").lines() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (want, hex) = line.split_once(' ').unwrap_or((line, ""));
            let b: Vec<u8> = (0..hex.len() / 2)
                .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            check(&b).unwrap();
            assert_eq!(decode(&b).is_ok(), want == "ok", "{line}");
            n += 1;
        }
        assert!(n >= 5, "{n} inputs");
    }
}
