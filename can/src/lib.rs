//! The robot's CAN link.
//!
//! - [`dbc`]: message and signal definitions loaded from the DBC file at start-up (the one
//!   source of the frame layout), encoding and decoding with the file's scaling, offset and range;
//! - [`robot`]: the robot's CAN map on top of it (per leg: cylinders, foot force, valve command,
//!   status), resolved by name once so that the 1 kHz path only indexes;
//! - [`slcan`] and [`socketcan`](port::SocketCanPort): the two transports behind [`port::CanPort`].
//!
//! Nothing on the per-frame path allocates.

pub mod dbc;
pub mod port;
pub mod robot;
pub mod slcan;

#[cfg(test)]
mod fuzz;

/// One CAN frame; classic frames use the first 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// 11- or 29-bit identifier.
    pub id: u32,
    pub extended: bool,
    pub fd: bool,
    pub len: u8,
    pub data: [u8; 64],
}

impl CanFrame {
    pub fn new(id: u32, data: &[u8]) -> Self {
        let mut f = CanFrame {
            id,
            extended: id > 0x7ff,
            fd: data.len() > 8,
            len: data.len().min(64) as u8,
            data: [0; 64],
        };
        f.data[..f.len as usize].copy_from_slice(&data[..f.len as usize]);
        f
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// Why a received frame or line was not taken; counted per reason.
pub mod reject {
    /// Bytes on the serial line that are no SLCAN frame or reply.
    pub const GARBAGE: usize = 0;
    /// A well-formed frame with an identifier the DBC does not define (or not for this bus).
    pub const UNKNOWN_ID: usize = 1;
    /// A known identifier with another length than the DBC's.
    pub const WRONG_DLC: usize = 2;
    /// A signal outside the DBC's [min|max].
    pub const OUT_OF_RANGE: usize = 3;
    /// A frame of an earlier cycle (its counter is not the current cycle's).
    pub const LATE: usize = 4;
    /// A frame the cycle needed that did not arrive in time.
    pub const MISSED: usize = 5;
    /// A node that stopped sending (counted once per silence).
    pub const SILENT_NODE: usize = 6;
    /// A node reporting a fault (sensor fault flag or node state "fault").
    pub const NODE_FAULT: usize = 7;
    /// Controller problems: bus errors, error-passive, error frames (SocketCAN) or the
    /// adapter's error replies (SLCAN BEL).
    pub const BUS_ERROR: usize = 8;
    /// The controller went bus-off.
    pub const BUS_OFF: usize = 9;
    /// An SLCAN reply the host did not ask for (a CR, BEL or `z` with nothing outstanding).
    pub const UNEXPECTED_REPLY: usize = 10;
    pub const COUNT: usize = 11;
    pub const NAMES: [&str; COUNT] = [
        "garbage",
        "unknown_id",
        "wrong_dlc",
        "out_of_range",
        "late",
        "missed",
        "silent_node",
        "node_fault",
        "bus_error",
        "bus_off",
        "unexpected_reply",
    ];
}

#[derive(Debug, thiserror::Error)]
pub enum CanError {
    #[error("{path}: {msg}")]
    Dbc { path: String, msg: String },
    #[error("CAN port {port}: {source}")]
    Io {
        port: String,
        #[source]
        source: std::io::Error,
    },
    #[error("CAN port {0}: expected slcan:/dev/tty... or socketcan:IFACE")]
    PortSpec(String),
}

#[cfg(test)]
#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;
