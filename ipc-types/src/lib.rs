//! Every sample exchanged over iceoryx2 and every service name, nothing else.
//!
//! All samples are `#[repr(C)]`, fixed size, pointer-free and carry a stable type name so that
//! other languages (iceoryx2's Python bindings) can subscribe. Sizes and alignments are pinned
//! by the test at the bottom of this file.

/// The zero-copy contract of iceoryx2 0.10 (the trait and its derive), from its own crates:
/// the sample types need no iceoryx2 runtime.
pub use iceoryx2_bb_derive_macros::ZeroCopySend;
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};

pub use hexmesh_robot::{Cycle, LEGS, LEG_NAMES};

pub mod topics;
pub use topics::{MeshSample, SampleKind, SampleRef, Topic, TOPICS};

/// A point or force in 3-D, m or N. A struct rather than `[f64; 3]` where a sample holds one
/// per leg: protobuf (and so the `foxglove` derive the recorder uses) has no arrays of arrays.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.Vec3")]
#[repr(C)]
pub struct Vec3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Vec3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Vec3 { x, y, z }
    }
}

impl From<Vec3> for [f64; 3] {
    fn from(v: Vec3) -> Self {
        [v.x, v.y, v.z]
    }
}

impl From<nalgebra::Vector3<f64>> for Vec3 {
    fn from(v: nalgebra::Vector3<f64>) -> Self {
        Vec3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vec3> for nalgebra::Vector3<f64> {
    fn from(v: Vec3) -> Self {
        nalgebra::Vector3::new(v.x, v.y, v.z)
    }
}

/// iceoryx2 user header of every sample: its publisher's running count (1, 2, ...), so that a
/// subscriber tells samples lost on the way (a jump in `count`) from cycles a source skipped
/// (a jump in [`Header::seq`]). A restarted publisher counts from 1 again.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("hexmesh.SampleCount")]
#[repr(C)]
pub struct SampleCount {
    pub count: u64,
}

/// Common header of every sample.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Header {
    /// Control cycle the sample belongs to (the robot's state frame sequence number).
    pub seq: u64,
    /// Robot (plant) time of that cycle, ns.
    pub robot_time_ns: u64,
    /// Host CLOCK_MONOTONIC when the sample was published, ns. Not reproducible by design.
    pub publish_time_ns: u64,
}

#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Imu {
    /// Roll, pitch, yaw of the torso in the world frame, rad (paper's beta, alpha, gamma).
    pub rpy: [f64; 3],
    /// Angular rate in the torso frame, rad/s.
    pub gyro: [f64; 3],
    /// Specific force in the torso frame, m/s^2.
    pub accel: [f64; 3],
}

#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct LegState {
    /// Joint angles theta1 (hip), theta2 (thigh), theta3 (shin), rad.
    pub q: [f64; 3],
    /// Foot force along the torso z axis from the foot force sensor, N (positive carries the
    /// robot); the same as `foot_force_xyz[2]`.
    pub foot_force: f64,
    /// Foot force sensor, torso frame, N.
    pub foot_force_xyz: [f64; 3],
    /// Cylinder piston positions (hip, thigh, knee) from the displacement sensors, m.
    pub cylinder: [f64; 3],
}

/// `hexmesh/robot/state`: one robot state frame as sensor-io received it.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.RobotState")]
#[repr(C)]
pub struct RobotState {
    pub header: Header,
    pub imu: Imu,
    pub legs: [LegState; LEGS],
    /// Robot status flags as sent by the control host.
    pub robot_flags: u32,
    /// Commands the robot reports as missed so far.
    pub robot_missed_commands: u32,
    /// Bit l: leg l's CAN sensor frames of this cycle are missing or faulty; its values are
    /// the last good ones and sensor-io holds the leg.
    pub can_faults: u32,
    /// CAN problems counted so far (all reasons of `IoStats::can_rejected`).
    pub can_errors: u32,
    /// Pump supply pressure, Pa, and supply flow, m^3/s.
    pub supply_pressure: f64,
    pub pump_flow: f64,
    /// The robot's own `seq` of this frame (`header.seq` is the mesh's cycle, counted from
    /// the first accepted frame; docs/protocol.md, "Sessions").
    pub robot_seq: u64,
    /// Robot session, 1 from the first accepted frame, +1 at every restart taken.
    pub session: u32,
    /// 1 while sensor-io holds every leg where it stands (a later session, or after a robot
    /// stop): the mesh does not walk on.
    pub session_hold: u32,
}

/// `robot_flags` bits of the state frame (docs/protocol.md).
pub mod robot_flags {
    /// The robot's emergency stop is pressed.
    pub const ESTOP: u32 = 1 << 0;
    /// The robot reports a fault of its own (hydraulics, valve drivers, sensors).
    pub const FAULT: u32 = 1 << 1;
    /// Either of them: the host holds every leg.
    pub const STOP: u32 = ESTOP | FAULT;
}

/// Most obstacles in one [`Obstacles`] sample.
pub const MAX_OBSTACLES: usize = 8;

#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ObstacleReport {
    /// 1 boulder, 2 trunk, 3 person, 4 car, 5 box, 6 step.
    pub class: u32,
    pub reserved: u32,
    /// Centre of its footprint on the ground, torso frame, m.
    pub position: [f64; 3],
    /// Length, width, height, m.
    pub size: [f64; 3],
}

/// `hexmesh/robot/obstacles`: the vision module's latest detections (sensor-io forwards them).
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.Obstacles")]
#[repr(C)]
pub struct Obstacles {
    /// `seq` of the state frame the detections were taken with.
    pub header: Header,
    pub count: u32,
    pub reserved: u32,
    pub obstacles: [ObstacleReport; MAX_OBSTACLES],
}

/// `hexmesh/plant/truth`: the plant's ground truth of one cycle, for scoring and review. A real
/// robot has no such topic.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.GroundTruth")]
#[repr(C)]
pub struct GroundTruth {
    pub header: Header,
    /// Centre of mass position and velocity, world, m and m/s.
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    /// Torso roll, pitch, yaw (R = Rz Ry Rx), rad; angular rate in the torso frame, rad/s.
    pub rpy: [f64; 3],
    pub rate: [f64; 3],
    /// Foot positions and the ground's force on each foot, world, m and N.
    pub foot_pos: [Vec3; LEGS],
    pub foot_force: [Vec3; LEGS],
    /// Depth of each foot below the undisturbed surface, m (soil and foam sink).
    pub sinkage: [f64; LEGS],
    /// Bit i set: foot i touches the ground.
    pub contact_mask: u32,
    /// 1 when a torso corner touches the ground.
    pub torso_contact: u32,
    /// Plane z = a0 + a1 x + a2 y (world) through the undisturbed surface under the six feet.
    pub plane: [f64; 3],
    /// Pitch and roll a torso lying on that plane would have, rad.
    pub slope_pitch: f64,
    pub slope_roll: f64,
    /// Lowest torso bottom corner above the surface below it, m.
    pub torso_clearance: f64,
    /// Vertical force carried by the torso corners, N.
    pub torso_ground_force: f64,
    /// Pump pressure, Pa, and flow, m^3/s.
    pub supply_pressure: f64,
    pub pump_flow: f64,
    /// Hydraulic energy delivered since start and in the last complete stride, J.
    pub energy: f64,
    pub stride_energy: f64,
    /// Strides completed (touch-downs of leg LF after a swing).
    pub strides: u32,
    pub reserved: u32,
    /// Length of the last complete stride, s, and the torso's horizontal travel in it, m.
    pub stride_time: f64,
    pub stride_distance: f64,
    /// The pump's energy since start by where it went, J (index by [`budget`]); each three
    /// sum to `energy`.
    pub energy_budget: [f64; 6],
}

/// Indices of [`GroundTruth::energy_budget`]: by flow (what the supplied oil did) and by
/// pressure (what the pump pressure was made of).
pub mod budget {
    /// Oil that moved the pistons of legs in the air.
    pub const SWING_MOTION: usize = 0;
    /// Oil that moved the pistons of legs on the ground.
    pub const STANCE_MOTION: usize = 1;
    /// The rest of the supply flow: leakage and oil compression.
    pub const LEAKAGE_COMPRESSION: usize = 2;
    /// The highest load pressure the pump follows.
    pub const LOAD: usize = 3;
    /// The load-sensing margin above it.
    pub const MARGIN: usize = 4;
    /// The pump pressure above load plus margin (its lag, its standby floor).
    pub const EXCESS: usize = 5;
    pub const NAMES: [&str; 6] = [
        "swing motion",
        "stance motion",
        "leakage and compression",
        "highest load",
        "load-sensing margin",
        "excess pressure",
    ];
}

/// The robot counts as standing once its torso bottom is this far off the ground, m: the
/// launch files' safety zone (`[planner.posture] min_clearance_m`); the posture's lowest torso
/// (0.25 m, half height 0.15 m) stands above it.
pub const STOOD_UP_CLEARANCE_M: f64 = 0.08;
/// ... and no longer rising faster than this, m/s (the stand-up has ended).
pub const STOOD_UP_RISE_M_S: f64 = 0.01;

impl GroundTruth {
    /// The torso off the ground by [`STOOD_UP_CLEARANCE_M`], not touching it, and no longer
    /// rising: the stand-up is over.
    pub fn standing(&self) -> bool {
        self.torso_clearance > STOOD_UP_CLEARANCE_M
            && self.torso_ground_force.abs() < 1.0
            && self.velocity[2] < STOOD_UP_RISE_M_S
    }

    /// Angle between the torso's z axis and the vertical, deg.
    pub fn tilt_deg(&self) -> f64 {
        (self.rpy[0].cos() * self.rpy[1].cos())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }
}

/// Gait phase of one leg.
pub mod phase {
    /// Foot in the air, no force tracking.
    pub const SWING: u32 = 0;
    /// Foot down, constant expected force (six-leg co-support before a switch).
    pub const TRANSITION: u32 = 1;
    /// Foot down, time-varying expected force from the force distribution.
    pub const SUPPORT: u32 = 2;
    /// Before the planner's first setpoint: hold the measured joints.
    pub const HOLD: u32 = 3;
    /// Foot down while the robot rests or stands up: force-tracked, not scored.
    pub const STAND: u32 = 4;
}

/// `hexmesh/plan/leg/N`: the planner's setpoint for leg N, stamped with the cycle it is for.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.LegSetpoint")]
#[repr(C)]
pub struct LegSetpoint {
    pub header: Header,
    /// Desired foot position X_r in the torso frame, m.
    pub foot_pos: [f64; 3],
    /// Desired foot velocity in the torso frame, m/s.
    pub foot_vel: [f64; 3],
    /// Desired vertical foot force F_r, N.
    pub force_desired: f64,
    /// One of [`phase`].
    pub phase: u32,
    pub leg: u32,
}

/// `hexmesh/ctrl/leg/N/command`: leg worker N's joint targets for one cycle.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.LegCommand")]
#[repr(C)]
pub struct LegCommand {
    /// `seq` is the state cycle this command answers.
    pub header: Header,
    /// Joint targets, rad.
    pub q_target: [f64; 3],
    /// Impedance position correction Delta X along z (positive pushes the foot down), m.
    pub correction_z: f64,
    pub force_desired: f64,
    pub force_measured: f64,
    /// Cycle of the setpoint used; lower than `header.seq - PLAN_LEAD` when it was stale.
    pub setpoint_seq: u64,
    pub phase: u32,
    pub leg: u32,
    /// Force error e_f = F_r - F, N.
    pub force_error: f64,
    /// Target damping used this cycle (varies under `af`), N s/m; adaptive term Gamma, N.
    pub damping: f64,
    pub gamma: f64,
    /// Inner loop per joint: PD output u_f and network output u_n, rad (eq. 19).
    pub u_pd: [f64; 3],
    pub u_nn: [f64; 3],
    /// Outer loop: 0 position, 1 ic, 2 ad, 3 af.
    pub method: u32,
    pub reserved: u32,
    /// This stance's estimate of the contact stiffness k_e (eq. 26, leg and ground in series),
    /// N/m (0: none yet), and the stability bound of the damping scheduled on it, N s/m; both
    /// 0 without `[leg_ctrl.schedule]`.
    pub stiffness: f64,
    pub damping_bound: f64,
}

/// `hexmesh/est/terrain`: support plane and contact estimate of one cycle.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.TerrainEstimate")]
#[repr(C)]
pub struct TerrainEstimate {
    pub header: Header,
    /// Foot positions in frame B (torso origin, world-aligned axes), m (eq. 3).
    pub foot_b: [Vec3; LEGS],
    /// Support plane z = a0 + a1 x + a2 y through the feet as they stand, frame B (eq. 4-5).
    pub plane: [f64; 3],
    /// Pitch and roll of the ground plane's normal (`ground`), rad (exact, not eq. 6's single
    /// coefficient).
    pub slope_pitch: f64,
    pub slope_roll: f64,
    /// RMS residual of the support plane's fit, m.
    pub residual: f64,
    /// Bit i set: leg i in contact.
    pub contact_mask: u32,
    /// 1 when the plane is valid (at least three non-collinear support feet).
    pub plane_valid: u32,
    /// Normalised energy stability margin, m (eq. 12-18; negative: centre of mass outside).
    pub nesm: f64,
    /// Legs at the ends of the support polygon edge that sets the margin.
    pub nesm_edge: [u32; 2],
    /// 1 when the margin is defined (a support polygon of at least three feet).
    pub nesm_valid: u32,
    pub reserved: u32,
    /// Distance of the lowest torso bottom corner above the ground plane, m (the safety-zone
    /// constraint of eq. 7-10 for every corner); valid with the plane.
    pub clearance: f64,
    /// The ground before the feet sank: the support feet raised by `sinkage`, z = a0 + a1 x +
    /// a2 y in frame B; the slope and the clearance refer to it.
    #[serde(default)]
    pub ground: [f64; 3],
    /// Estimated sinkage per support foot, m, and c of s = c F_max^e, m/N^e (`sinkage_exponent`).
    #[serde(default)]
    pub sinkage: [f64; LEGS],
    #[serde(default)]
    pub sinkage_coeff: f64,
    /// Share of what the slope alone leaves unexplained in the feet's heights that the sinkage
    /// explains, 0-1 (c is 0 below the estimator's significance threshold).
    #[serde(default)]
    pub sinkage_explained: f64,
    /// e of s = c F_max^e (1/n of Bekker's p = k z^n) that fits the feet best; `sinkage_coeff`
    /// is in m/N^e.
    #[serde(default)]
    pub sinkage_exponent: f64,
}

/// Reasons sensor-io rejects a datagram; index into [`IoStats::rejected`].
pub mod reject {
    pub const SHORT: usize = 0;
    pub const LONG: usize = 1;
    pub const MAGIC: usize = 2;
    pub const VERSION: usize = 3;
    pub const KIND: usize = 4;
    pub const LENGTH: usize = 5;
    pub const CRC: usize = 6;
    pub const NON_FINITE: usize = 7;
    pub const PEER: usize = 8;
    pub const STALE: usize = 9;
    /// A valid state frame outside the session's window (seq or robot time jumped).
    pub const JUMP: usize = 10;
    /// An obstacle frame older than the last accepted state, or before any.
    pub const OBSTACLE_STALE: usize = 11;
    /// An obstacle frame with a class outside 1..=6.
    pub const CLASS: usize = 12;
    pub const COUNT: usize = 13;
    pub const NAMES: [&str; COUNT] = [
        "short",
        "long",
        "magic",
        "version",
        "kind",
        "length",
        "crc",
        "non_finite",
        "peer",
        "stale",
        "jump",
        "obstacle_stale",
        "class",
    ];
}

/// `hexmesh/io/stats`: sensor-io's counters, published every cycle.
#[cfg_attr(feature = "foxglove", derive(foxglove::Encode))]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("hexmesh.IoStats")]
#[repr(C)]
pub struct IoStats {
    pub header: Header,
    /// State frames accepted.
    pub frames: u64,
    /// Command frames sent.
    pub commands_sent: u64,
    /// Datagrams rejected, by reason ([`reject`]).
    pub rejected: [u64; reject::COUNT],
    /// Cycles in which leg i was held at its last safe command.
    pub held: [u64; LEGS],
    /// Leg commands that arrived after their cycle was sent.
    pub late: [u64; LEGS],
    /// Leg commands refused for non-finite targets.
    pub bad_commands: [u64; LEGS],
    /// State frames whose sequence skipped ahead (frames lost on the link).
    pub seq_gaps: u64,
    /// Wait from state received to command sent, this cycle, ns.
    pub collect_ns: u64,
    /// Obstacle frames accepted.
    pub obstacle_frames: u64,
    /// CAN frames taken into a cycle.
    pub can_frames: u64,
    /// CAN problems by reason (`hexmesh_can::reject`: garbage, unknown id, wrong DLC, out of
    /// range, late, missed, silent node, node fault, bus error, bus-off).
    pub can_rejected: [u64; 11],
    /// Robot sessions taken (1 after the first frame; docs/protocol.md).
    pub sessions: u64,
    /// Cycles the robot reported an emergency stop or fault (every leg held).
    pub robot_stop_cycles: u64,
    /// Cycles every leg was held where it stands after a restart or a robot stop.
    pub session_hold_cycles: u64,
    /// Cycles whose command frame left more than 100 us after the deadline (sensor-io's view).
    pub deadline_overruns: u64,
}

/// Longest process name and message of a [`LogLine`], bytes (longer ones are cut).
pub const LOG_NAME_LEN: usize = 32;
pub const LOG_MESSAGE_LEN: usize = 472;

/// `hexmesh/log`: one line a mesh process wrote to its stderr, forwarded by the launcher (the
/// recorder writes them as Foxglove log messages). Rare: nothing logs per cycle.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("hexmesh.LogLine")]
#[repr(C)]
pub struct LogLine {
    /// `seq` counts the launcher's lines; `publish_time_ns` is when it read the line.
    pub header: Header,
    /// 1 debug, 2 info, 3 warning, 4 error, 5 fatal (Foxglove's levels).
    pub level: u32,
    pub name_len: u32,
    pub message_len: u32,
    pub reserved: u32,
    pub name: [u8; LOG_NAME_LEN],
    pub message: [u8; LOG_MESSAGE_LEN],
}

impl LogLine {
    pub fn new(seq: u64, time_ns: u64, level: u32, name: &str, message: &str) -> Self {
        let mut l = LogLine {
            header: Header {
                seq,
                robot_time_ns: 0,
                publish_time_ns: time_ns,
            },
            level,
            name_len: 0,
            message_len: 0,
            reserved: 0,
            name: [0; LOG_NAME_LEN],
            message: [0; LOG_MESSAGE_LEN],
        };
        let cut = |s: &str, n: usize| {
            let mut k = s.len().min(n);
            while !s.is_char_boundary(k) {
                k -= 1;
            }
            k
        };
        let (n, m) = (cut(name, LOG_NAME_LEN), cut(message, LOG_MESSAGE_LEN));
        l.name[..n].copy_from_slice(&name.as_bytes()[..n]);
        l.message[..m].copy_from_slice(&message.as_bytes()[..m]);
        (l.name_len, l.message_len) = (n as u32, m as u32);
        l
    }

    pub fn name(&self) -> &str {
        std::str::from_utf8(&self.name[..(self.name_len as usize).min(LOG_NAME_LEN)]).unwrap_or("?")
    }

    pub fn message(&self) -> &str {
        std::str::from_utf8(&self.message[..(self.message_len as usize).min(LOG_MESSAGE_LEN)])
            .unwrap_or("?")
    }
}

/// Service names. Each pub/sub service has a companion event service `<name>/event`.
pub mod names {
    pub const ROBOT_STATE: &str = "hexmesh/robot/state";
    pub const IO_STATS: &str = "hexmesh/io/stats";
    pub const EST_TERRAIN: &str = "hexmesh/est/terrain";
    pub const OBSTACLES: &str = "hexmesh/robot/obstacles";
    pub const TRUTH: &str = "hexmesh/plant/truth";
    pub const LOG: &str = "hexmesh/log";
    pub const PLAN_LEG: [&str; super::LEGS] = [
        "hexmesh/plan/leg/0",
        "hexmesh/plan/leg/1",
        "hexmesh/plan/leg/2",
        "hexmesh/plan/leg/3",
        "hexmesh/plan/leg/4",
        "hexmesh/plan/leg/5",
    ];
    pub const LEG_COMMAND: [&str; super::LEGS] = [
        "hexmesh/ctrl/leg/0/command",
        "hexmesh/ctrl/leg/1/command",
        "hexmesh/ctrl/leg/2/command",
        "hexmesh/ctrl/leg/3/command",
        "hexmesh/ctrl/leg/4/command",
        "hexmesh/ctrl/leg/5/command",
    ];
    /// Event: sensor-io published a new robot state (wakes the cycle).
    pub const EV_STATE: &str = "hexmesh/robot/state/event";
    /// Event: the estimator published a terrain estimate.
    pub const EV_TERRAIN: &str = "hexmesh/est/terrain/event";
    /// Event: the planner published setpoints for a cycle.
    pub const EV_PLAN: &str = "hexmesh/plan/event";
    /// Event: a leg worker published its command; the event id is the leg index.
    pub const EV_COMMAND: &str = "hexmesh/ctrl/command/event";
}

/// Cycles between the state a planner setpoint is computed from and the cycle it is for.
pub const PLAN_LEAD: u64 = 2;

/// Whether a setpoint is owed for cycle `n`: none is before [`PLAN_LEAD`], so a consumer
/// neither waits for one nor counts its absence.
pub const fn plan_owed(n: u64) -> bool {
    n >= PLAN_LEAD
}
/// The planner at cycle n reads the terrain estimate of cycle n - TERRAIN_DELAY.
pub const TERRAIN_DELAY: u64 = 1;

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    /// Size and alignment are part of the wire contract with other languages: pin them.
    #[test]
    fn sizes_and_alignments_are_pinned() {
        assert_eq!((size_of::<Header>(), align_of::<Header>()), (24, 8));
        assert_eq!(
            (size_of::<RobotState>(), align_of::<RobotState>()),
            (624, 8)
        );
        assert_eq!(
            (size_of::<LegSetpoint>(), align_of::<LegSetpoint>()),
            (88, 8)
        );
        assert_eq!(
            (size_of::<LegCommand>(), align_of::<LegCommand>()),
            (184, 8)
        );
        assert_eq!(
            (size_of::<TerrainEstimate>(), align_of::<TerrainEstimate>()),
            (352, 8)
        );
        assert_eq!((size_of::<IoStats>(), align_of::<IoStats>()), (440, 8));
        assert_eq!((size_of::<LogLine>(), align_of::<LogLine>()), (544, 8));
        assert_eq!(
            (size_of::<SampleCount>(), align_of::<SampleCount>()),
            (8, 8)
        );
        assert_eq!((size_of::<Obstacles>(), align_of::<Obstacles>()), (480, 8));
        assert_eq!(
            (size_of::<GroundTruth>(), align_of::<GroundTruth>()),
            (624, 8)
        );
    }

    #[test]
    fn type_names_are_stable() {
        unsafe {
            assert_eq!(RobotState::type_name(), "hexmesh.RobotState");
            assert_eq!(LegSetpoint::type_name(), "hexmesh.LegSetpoint");
            assert_eq!(LegCommand::type_name(), "hexmesh.LegCommand");
            assert_eq!(TerrainEstimate::type_name(), "hexmesh.TerrainEstimate");
            assert_eq!(IoStats::type_name(), "hexmesh.IoStats");
            assert_eq!(Obstacles::type_name(), "hexmesh.Obstacles");
            assert_eq!(GroundTruth::type_name(), "hexmesh.GroundTruth");
        }
    }

    #[test]
    fn service_names_are_unique() {
        let mut all: Vec<&str> = vec![
            names::ROBOT_STATE,
            names::IO_STATS,
            names::EST_TERRAIN,
            names::OBSTACLES,
            names::TRUTH,
            names::EV_STATE,
            names::EV_TERRAIN,
            names::EV_PLAN,
            names::EV_COMMAND,
        ];
        all.extend(names::PLAN_LEG);
        all.extend(names::LEG_COMMAND);
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), n);
    }
}
