//! Messages and signals from a DBC file, parsed once at start-up (`can-dbc`), then encoded and
//! decoded without allocation.

use crate::CanError;
use can_dbc::{ByteOrder, MessageId, NumericValue, ValueType};
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    pub name: String,
    /// DBC start bit: the LSB for little-endian (Intel), the MSB for big-endian (Motorola).
    pub start: u16,
    pub size: u8,
    pub little_endian: bool,
    pub signed: bool,
    pub factor: f64,
    pub offset: f64,
    /// The DBC's [min|max]; [0|0] means unbounded.
    pub min: f64,
    pub max: f64,
    pub unit: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    pub id: u32,
    pub extended: bool,
    pub name: String,
    /// Payload length, bytes (more than 8: CAN FD).
    pub len: u8,
    pub transmitter: Option<String>,
    pub signals: Vec<SignalDef>,
}

impl MessageDef {
    pub fn signal(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    pub fn fd(&self) -> bool {
        self.len > 8
    }
}

#[derive(Debug, Clone, Default)]
pub struct CanDb {
    pub messages: Vec<MessageDef>,
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

impl CanDb {
    pub fn load(path: &Path) -> Result<Self, CanError> {
        let text = std::fs::read(path).map_err(|e| CanError::Dbc {
            path: path.display().to_string(),
            msg: e.to_string(),
        })?;
        // DBC files are often cp1252; ours is ASCII, anything else is refused, not guessed
        let text = String::from_utf8(text).map_err(|_| CanError::Dbc {
            path: path.display().to_string(),
            msg: "not ASCII/UTF-8 text".into(),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks a DBC text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, CanError> {
        let err = |msg: String| CanError::Dbc {
            path: origin.to_string(),
            msg,
        };
        let dbc =
            can_dbc::Dbc::try_from(text).map_err(|e| err(format!("not a DBC file: {e:?}")))?;
        let mut messages = Vec::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(i) => (i as u32, false),
                MessageId::Extended(i) => (i, true),
            };
            if !matches!(m.size, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64) {
                return Err(err(format!(
                    "message {}: {} bytes is no CAN or CAN FD length",
                    m.name, m.size
                )));
            }
            let mut signals = Vec::new();
            for s in &m.signals {
                let le = s.byte_order == ByteOrder::LittleEndian;
                if s.factor == 0.0 || !s.factor.is_finite() || !s.offset.is_finite() {
                    return Err(err(format!(
                        "message {} signal {}: factor must be finite and non-zero",
                        m.name, s.name
                    )));
                }
                signals.push(SignalDef {
                    name: s.name.clone(),
                    start: s.start_bit as u16,
                    size: s.size as u8,
                    little_endian: le,
                    signed: s.value_type == ValueType::Signed,
                    factor: s.factor,
                    offset: s.offset,
                    min: num(&s.min),
                    max: num(&s.max),
                    unit: s.unit.clone(),
                });
                let d = signals.last().expect("just pushed");
                let bits = m.size as usize * 8;
                if s.size == 0
                    || s.size > 64
                    || s.start_bit as usize >= bits.max(1)
                    || positions(d).any(|p| p >= bits)
                {
                    return Err(err(format!(
                        "message {} signal {}: bits {}|{} do not fit {} bytes",
                        m.name, s.name, s.start_bit, s.size, m.size
                    )));
                }
            }
            if messages
                .iter()
                .any(|o: &MessageDef| o.id == id && o.extended == extended)
            {
                return Err(err(format!("message {}: identifier {id:#x} twice", m.name)));
            }
            messages.push(MessageDef {
                id,
                extended,
                name: m.name.clone(),
                len: m.size as u8,
                transmitter: m.transmitter.clone(),
                signals,
            });
        }
        Ok(CanDb { messages })
    }

    pub fn message(&self, name: &str) -> Option<&MessageDef> {
        self.messages.iter().find(|m| m.name == name)
    }
}

fn bit(data: &[u8], pos: usize) -> u64 {
    ((data[pos / 8] >> (pos % 8)) & 1) as u64
}

fn set_bit(data: &mut [u8], pos: usize, v: u64) {
    let m = 1u8 << (pos % 8);
    if v & 1 == 1 {
        data[pos / 8] |= m;
    } else {
        data[pos / 8] &= !m;
    }
}

/// Bit positions of a signal, LSB first.
fn positions(s: &SignalDef) -> impl Iterator<Item = usize> + '_ {
    let n = s.size as usize;
    let start = s.start as usize;
    (0..n).map(move |i| {
        if s.little_endian {
            start + i
        } else {
            // Motorola: walk from the MSB (bit n-1) down; i-th bit from the LSB
            let mut pos = start;
            for _ in 0..(n - 1 - i) {
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
            pos
        }
    })
}

impl SignalDef {
    /// The raw value, sign-extended when the signal is signed.
    pub fn raw(&self, data: &[u8]) -> i64 {
        let mut v: u64 = 0;
        for (i, pos) in positions(self).enumerate() {
            v |= bit(data, pos) << i;
        }
        let n = self.size as u32;
        if self.signed && n < 64 && (v >> (n - 1)) & 1 == 1 {
            (v | (!0u64 << n)) as i64
        } else {
            v as i64
        }
    }

    /// Physical value: raw * factor + offset.
    pub fn decode(&self, data: &[u8]) -> f64 {
        self.raw(data) as f64 * self.factor + self.offset
    }

    pub fn bounded(&self) -> bool {
        !(self.min == 0.0 && self.max == 0.0)
    }

    /// Inside the DBC's [min|max], with half a step of rounding allowed.
    pub fn in_range(&self, v: f64) -> bool {
        let tol = self.factor.abs() * 0.5;
        v.is_finite() && (!self.bounded() || (v >= self.min - tol && v <= self.max + tol))
    }

    fn raw_limits(&self) -> (i64, i64) {
        let n = self.size as u32;
        match (self.signed, n) {
            (_, 64) if self.signed => (i64::MIN, i64::MAX),
            (_, 64) => (0, i64::MAX),
            (true, _) => (-(1i64 << (n - 1)), (1i64 << (n - 1)) - 1),
            (false, _) => (0, (1i64 << n) - 1),
        }
    }

    /// Writes `phys` (clamped to [min|max] and to the raw range, like a saturating
    /// sensor); returns false if it had to clamp.
    pub fn encode(&self, data: &mut [u8], phys: f64) -> bool {
        let mut v = if phys.is_finite() { phys } else { 0.0 };
        let mut ok = phys.is_finite();
        if self.bounded() && (v < self.min || v > self.max) {
            v = v.clamp(self.min, self.max);
            ok = false;
        }
        let (lo, hi) = self.raw_limits();
        let raw = ((v - self.offset) / self.factor).round();
        let raw = if raw < lo as f64 || raw > hi as f64 {
            ok = false;
            raw.clamp(lo as f64, hi as f64) as i64
        } else {
            raw as i64
        };
        self.put_raw(data, raw);
        ok
    }

    /// Writes a raw value as is (tests use it to build out-of-range frames).
    pub fn put_raw(&self, data: &mut [u8], raw: i64) {
        let v = raw as u64;
        for (i, pos) in positions(self).enumerate() {
            set_bit(data, pos, v >> i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 291 TEST: 8 A
 SG_ u8le : 0|8@1+ (1,0) [0|255] "" B
 SG_ s16le : 8|16@1- (0.5,10) [-1000|1000] "N" B
 SG_ be12 : 39|12@0+ (1,0) [0|0] "" B
 SG_ flag : 63|1@1+ (1,0) [0|1] "" B
"#;

    #[test]
    fn signals_round_trip_with_scaling_and_both_byte_orders() {
        let db = CanDb::parse(DBC, "test").unwrap();
        let m = db.message("TEST").unwrap();
        assert_eq!((m.id, m.len, m.extended), (291, 8, false));
        let mut d = [0u8; 8];
        let s = |n: &str| &m.signals[m.signal(n).unwrap()];
        assert!(s("u8le").encode(&mut d, 200.0));
        assert!(s("s16le").encode(&mut d, -99.5));
        assert!(s("be12").encode(&mut d, 0xabc as f64));
        assert!(s("flag").encode(&mut d, 1.0));
        assert_eq!(s("u8le").decode(&d), 200.0);
        assert_eq!(s("s16le").raw(&d), -219);
        assert_eq!(s("s16le").decode(&d), -99.5);
        assert_eq!(s("be12").raw(&d), 0xabc);
        // Motorola: MSB at bit 39 (byte 4 bit 7), then byte 5's high nibble
        assert_eq!(d[4], 0xab);
        assert_eq!(d[5] >> 4, 0xc);
        assert_eq!(d[7] >> 7, 1);
    }

    #[test]
    fn out_of_range_values_are_clamped_and_reported() {
        let db = CanDb::parse(DBC, "test").unwrap();
        let m = db.message("TEST").unwrap();
        let s = &m.signals[m.signal("s16le").unwrap()];
        let mut d = [0u8; 8];
        assert!(!s.encode(&mut d, 5000.0));
        assert_eq!(s.decode(&d), 1000.0);
        s.put_raw(&mut d, 30000);
        assert!(!s.in_range(s.decode(&d)));
        assert!(!s.encode(&mut d, f64::NAN));
    }

    #[test]
    fn bad_files_are_refused_with_the_reason() {
        let e = CanDb::parse("this is no dbc", "x.dbc")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.dbc: not a DBC file"), "{e}");
        let e = CanDb::parse(&DBC.replace("0|8@1+", "60|8@1+"), "x.dbc")
            .unwrap_err()
            .to_string();
        assert!(e.contains("signal u8le") && e.contains("do not fit"), "{e}");
        let e = CanDb::parse(&DBC.replace("(0.5,10)", "(0,10)"), "x.dbc")
            .unwrap_err()
            .to_string();
        assert!(e.contains("factor"), "{e}");
    }
}
