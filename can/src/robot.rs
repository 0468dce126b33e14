//! The robot's CAN map, resolved by name from the DBC once: per leg `<LEG>_CYLINDERS`,
//! `<LEG>_FOOT_FORCE` (leg node to host, every cycle), `<LEG>_VALVE_CMD` (host to leg node,
//! every cycle) and `<LEG>_STATUS` (heartbeat, 10 Hz). Sensor and command frames carry the
//! cycle counter (sequence number mod 256) of the cycle they belong to.

use crate::dbc::{CanDb, MessageDef};
use crate::{reject, CanError, CanFrame};
use std::path::Path;

pub use hexmesh_robot::{LEGS, LEG_NAMES};

/// Node states of `<LEG>_STATUS.node_state` (the DBC's value table).
pub mod node_state {
    pub const OPERATIONAL: u8 = 0;
    pub const ERROR_WARNING: u8 = 1;
    pub const ERROR_PASSIVE: u8 = 2;
    pub const FAULT: u8 = 3;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Cylinders,
    Force,
    Command,
    Status,
}

const KINDS: [(Kind, &str, &[&str]); 4] = [
    (
        Kind::Cylinders,
        "CYLINDERS",
        &["counter", "x_hip", "x_thigh", "x_knee", "fault"],
    ),
    (
        Kind::Force,
        "FOOT_FORCE",
        &["counter", "f_x", "f_y", "f_z", "fault"],
    ),
    (
        Kind::Command,
        "VALVE_CMD",
        &["counter", "q_hip", "q_thigh", "q_knee", "held"],
    ),
    (
        Kind::Status,
        "STATUS",
        &["heartbeat", "node_state", "tx_errors", "rx_errors"],
    ),
];

/// A decoded frame of the robot's map, in physical units (m, N, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    Cylinders {
        leg: usize,
        counter: u8,
        x: [f64; 3],
        fault: u8,
    },
    Force {
        leg: usize,
        counter: u8,
        f: [f64; 3],
        fault: u8,
    },
    Command {
        leg: usize,
        counter: u8,
        q: [f64; 3],
        held: bool,
    },
    Status {
        leg: usize,
        heartbeat: u8,
        state: u8,
        tx_errors: u8,
        rx_errors: u8,
    },
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    msg: usize,
    /// Signal indices in the order of `KINDS`.
    sig: [usize; 5],
}

pub struct RobotCan {
    db: CanDb,
    /// [leg][kind]
    map: [[Entry; 4]; LEGS],
}

fn kind_index(k: Kind) -> usize {
    KINDS
        .iter()
        .position(|x| x.0 == k)
        .expect("every kind is listed")
}

impl RobotCan {
    pub fn load(path: &Path) -> Result<Self, CanError> {
        Self::new(CanDb::load(path)?, &path.display().to_string())
    }

    /// Resolves the map in `db`; a missing message or signal, or a length that does not
    /// hold it, is an error naming it.
    pub fn new(db: CanDb, origin: &str) -> Result<Self, CanError> {
        let err = |msg: String| CanError::Dbc {
            path: origin.to_string(),
            msg,
        };
        let mut map = [[Entry {
            msg: 0,
            sig: [0; 5],
        }; 4]; LEGS];
        for (l, leg) in LEG_NAMES.iter().enumerate() {
            for (k, (_, suffix, signals)) in KINDS.iter().enumerate() {
                let name = format!("{leg}_{suffix}");
                let msg = db
                    .messages
                    .iter()
                    .position(|m| m.name == name)
                    .ok_or_else(|| err(format!("message {name} missing")))?;
                let m = &db.messages[msg];
                let mut sig = [0; 5];
                for (i, s) in signals.iter().enumerate() {
                    sig[i] = m
                        .signal(s)
                        .ok_or_else(|| err(format!("message {name}: signal {s} missing")))?;
                }
                map[l][k] = Entry { msg, sig };
            }
        }
        Ok(RobotCan { db, map })
    }

    pub fn db(&self) -> &CanDb {
        &self.db
    }

    pub fn message(&self, leg: usize, kind: Kind) -> &MessageDef {
        &self.db.messages[self.map[leg][kind_index(kind)].msg]
    }

    /// Which leg and kind a frame identifier belongs to.
    pub fn lookup(&self, id: u32, extended: bool) -> Option<(usize, Kind)> {
        for l in 0..LEGS {
            for (k, e) in self.map[l].iter().enumerate() {
                let m = &self.db.messages[e.msg];
                if m.id == id && m.extended == extended {
                    return Some((l, KINDS[k].0));
                }
            }
        }
        None
    }

    /// Decodes a frame of the map; the reason ([`reject`]) when it is not one, has the wrong
    /// length, or carries a value outside its DBC range.
    pub fn decode(&self, f: &CanFrame) -> Result<Decoded, usize> {
        let (leg, kind) = self.lookup(f.id, f.extended).ok_or(reject::UNKNOWN_ID)?;
        let e = self.map[leg][kind_index(kind)];
        let m = &self.db.messages[e.msg];
        if f.len != m.len {
            return Err(reject::WRONG_DLC);
        }
        let d = f.payload();
        if !m.signals.iter().all(|s| s.in_range(s.decode(d))) {
            return Err(reject::OUT_OF_RANGE);
        }
        let v = |i: usize| m.signals[e.sig[i]].decode(d);
        let b = |i: usize| v(i) as u8;
        Ok(match kind {
            Kind::Cylinders => Decoded::Cylinders {
                leg,
                counter: b(0),
                x: [v(1), v(2), v(3)],
                fault: b(4),
            },
            Kind::Force => Decoded::Force {
                leg,
                counter: b(0),
                f: [v(1), v(2), v(3)],
                fault: b(4),
            },
            Kind::Command => Decoded::Command {
                leg,
                counter: b(0),
                q: [v(1), v(2), v(3)],
                held: v(4) != 0.0,
            },
            Kind::Status => Decoded::Status {
                leg,
                heartbeat: b(0),
                state: b(1),
                tx_errors: b(2),
                rx_errors: b(3),
            },
        })
    }

    /// Encodes a frame of the map; false when a value had to be clamped to its DBC range.
    pub fn encode(&self, d: &Decoded) -> (CanFrame, bool) {
        let (leg, kind, vals): (usize, Kind, [f64; 5]) = match *d {
            Decoded::Cylinders {
                leg,
                counter,
                x,
                fault,
            } => (
                leg,
                Kind::Cylinders,
                [counter as f64, x[0], x[1], x[2], fault as f64],
            ),
            Decoded::Force {
                leg,
                counter,
                f,
                fault,
            } => (
                leg,
                Kind::Force,
                [counter as f64, f[0], f[1], f[2], fault as f64],
            ),
            Decoded::Command {
                leg,
                counter,
                q,
                held,
            } => (
                leg,
                Kind::Command,
                [counter as f64, q[0], q[1], q[2], held as u8 as f64],
            ),
            Decoded::Status {
                leg,
                heartbeat,
                state,
                tx_errors,
                rx_errors,
            } => (
                leg,
                Kind::Status,
                [
                    heartbeat as f64,
                    state as f64,
                    tx_errors as f64,
                    rx_errors as f64,
                    0.0,
                ],
            ),
        };
        let k = kind_index(kind);
        let e = self.map[leg][k];
        let m = &self.db.messages[e.msg];
        let mut f = CanFrame {
            id: m.id,
            extended: m.extended,
            fd: m.fd(),
            len: m.len,
            data: [0; 64],
        };
        let mut ok = true;
        for (i, _) in KINDS[k].2.iter().enumerate() {
            ok &= m.signals[e.sig[i]].encode(&mut f.data, vals[i]);
        }
        (f, ok)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> RobotCan {
        RobotCan::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot.dbc")).unwrap()
    }

    #[test]
    fn the_shipped_dbc_resolves_and_round_trips() {
        let c = shipped();
        let m = c.message(5, Kind::Cylinders);
        assert_eq!((m.name.as_str(), m.id, m.len), ("RR_CYLINDERS", 0x105, 8));
        for d in [
            Decoded::Cylinders {
                leg: 1,
                counter: 200,
                x: [0.1, 0.25, 0.5],
                fault: 0,
            },
            Decoded::Force {
                leg: 2,
                counter: 7,
                f: [-120.0, 33.0, 9000.0],
                fault: 0,
            },
            Decoded::Command {
                leg: 3,
                counter: 255,
                q: [0.1, -0.9, 2.3],
                held: true,
            },
            Decoded::Status {
                leg: 4,
                heartbeat: 9,
                state: node_state::ERROR_PASSIVE,
                tx_errors: 130,
                rx_errors: 0,
            },
        ] {
            let (f, ok) = c.encode(&d);
            assert!(ok);
            let back = c.decode(&f).unwrap();
            // equal to within the DBC's resolution
            match (d, back) {
                (Decoded::Cylinders { x: a, .. }, Decoded::Cylinders { x: b, .. }) => {
                    assert!(a.iter().zip(b).all(|(a, b)| (a - b).abs() <= 0.5e-5))
                }
                (Decoded::Command { q: a, .. }, Decoded::Command { q: b, .. }) => {
                    assert!(a.iter().zip(b).all(|(a, b)| (a - b).abs() <= 0.5e-4))
                }
                (a, b) => assert_eq!(a, b),
            }
        }
    }

    #[test]
    fn unknown_ids_wrong_lengths_and_out_of_range_values_are_refused_by_reason() {
        let c = shipped();
        assert_eq!(
            c.decode(&CanFrame::new(0x555, &[0; 8])),
            Err(reject::UNKNOWN_ID)
        );
        assert_eq!(
            c.decode(&CanFrame::new(0x110, &[0; 6])),
            Err(reject::WRONG_DLC)
        );
        let (mut f, _) = c.encode(&Decoded::Force {
            leg: 0,
            counter: 1,
            f: [0.0, 0.0, 1000.0],
            fault: 0,
        });
        let m = c.message(0, Kind::Force);
        m.signals[m.signal("f_z").unwrap()].put_raw(&mut f.data, 32000);
        assert_eq!(c.decode(&f), Err(reject::OUT_OF_RANGE));
        // a saturating sensor: encoding clamps and says so
        let (f, ok) = c.encode(&Decoded::Force {
            leg: 0,
            counter: 1,
            f: [0.0, 0.0, 45000.0],
            fault: 0,
        });
        assert!(!ok);
        assert!(matches!(c.decode(&f), Ok(Decoded::Force { f, .. }) if f[2] == 30000.0));
    }

    #[test]
    fn a_dbc_without_a_message_of_the_map_is_refused_by_name() {
        let text =
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot.dbc"))
                .unwrap();
        let db = CanDb::parse(&text.replace("RM_FOOT_FORCE", "RM_FOOTFORCE"), "x.dbc").unwrap();
        let e = RobotCan::new(db, "x.dbc").err().unwrap().to_string();
        assert_eq!(e, "x.dbc: message RM_FOOT_FORCE missing");
    }

    #[test]
    fn decoding_and_encoding_allocate_nothing() {
        let c = shipped();
        let (f, _) = c.encode(&Decoded::Force {
            leg: 5,
            counter: 1,
            f: [1.0, 2.0, 3.0],
            fault: 0,
        });
        let (n, ()) = alloc_count::count(|| {
            for i in 0..1000 {
                let _ = c.decode(&f).unwrap();
                let _ = c.encode(&Decoded::Command {
                    leg: i % 6,
                    counter: i as u8,
                    q: [0.0; 3],
                    held: false,
                });
            }
        });
        assert_eq!(n, 0);
    }
}
