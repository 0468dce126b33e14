//! The mesh's sample services, declared once. Every name-to-type dispatch goes through
//! [`TOPICS`] and the two macros [`with_sample_type!`](crate::with_sample_type) and
//! [`with_sample!`](crate::with_sample), whose matches are exhaustive: a sample type added to
//! [`SampleKind`] without its arms, or used without a [`MeshSample`] impl, does not compile.
//!
//! Adding a sample type: the type (in `lib.rs`), a [`SampleKind`] and a [`SampleRef`] variant
//! with their arms in the two macros and a [`MeshSample`] impl (below), its row in [`TOPICS`],
//! then its publisher and its readers (docs/development.md walks through an example).

use crate::ZeroCopySend;
use crate::{
    names, GroundTruth, Header, IoStats, LegCommand, LegSetpoint, LogLine, Obstacles, RobotState,
    TerrainEstimate, LEGS,
};

/// A sample type of the mesh, one variant per type, named as the type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleKind {
    RobotState,
    IoStats,
    TerrainEstimate,
    GroundTruth,
    Obstacles,
    LogLine,
    LegSetpoint,
    LegCommand,
}

/// A borrowed sample of any mesh type.
#[derive(Debug, Clone, Copy)]
pub enum SampleRef<'a> {
    RobotState(&'a RobotState),
    IoStats(&'a IoStats),
    TerrainEstimate(&'a TerrainEstimate),
    GroundTruth(&'a GroundTruth),
    Obstacles(&'a Obstacles),
    LogLine(&'a LogLine),
    LegSetpoint(&'a LegSetpoint),
    LegCommand(&'a LegCommand),
}

/// `$body` with the type alias `$t` set to the sample type of `$kind` (a [`SampleKind`]).
#[macro_export]
macro_rules! with_sample_type {
    ($kind:expr, $t:ident => $body:expr) => {
        match $kind {
            $crate::topics::SampleKind::RobotState => {
                type $t = $crate::RobotState;
                $body
            }
            $crate::topics::SampleKind::IoStats => {
                type $t = $crate::IoStats;
                $body
            }
            $crate::topics::SampleKind::TerrainEstimate => {
                type $t = $crate::TerrainEstimate;
                $body
            }
            $crate::topics::SampleKind::GroundTruth => {
                type $t = $crate::GroundTruth;
                $body
            }
            $crate::topics::SampleKind::Obstacles => {
                type $t = $crate::Obstacles;
                $body
            }
            $crate::topics::SampleKind::LogLine => {
                type $t = $crate::LogLine;
                $body
            }
            $crate::topics::SampleKind::LegSetpoint => {
                type $t = $crate::LegSetpoint;
                $body
            }
            $crate::topics::SampleKind::LegCommand => {
                type $t = $crate::LegCommand;
                $body
            }
        }
    };
}

/// `$body` with `$v` bound to the typed reference inside `$sample` (a [`SampleRef`]).
#[macro_export]
macro_rules! with_sample {
    ($sample:expr, $v:ident => $body:expr) => {
        match $sample {
            $crate::topics::SampleRef::RobotState($v) => $body,
            $crate::topics::SampleRef::IoStats($v) => $body,
            $crate::topics::SampleRef::TerrainEstimate($v) => $body,
            $crate::topics::SampleRef::GroundTruth($v) => $body,
            $crate::topics::SampleRef::Obstacles($v) => $body,
            $crate::topics::SampleRef::LogLine($v) => $body,
            $crate::topics::SampleRef::LegSetpoint($v) => $body,
            $crate::topics::SampleRef::LegCommand($v) => $body,
        }
    };
}

/// A mesh sample type: its kind, its header, and itself as a [`SampleRef`].
pub trait MeshSample: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    const KIND: SampleKind;
    fn sample_ref(&self) -> SampleRef<'_>;
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! mesh_sample {
    ($($t:ident),*) => {$(
        impl MeshSample for $t {
            const KIND: SampleKind = SampleKind::$t;
            fn sample_ref(&self) -> SampleRef<'_> {
                SampleRef::$t(self)
            }
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    )*};
}
mesh_sample!(
    RobotState,
    IoStats,
    TerrainEstimate,
    GroundTruth,
    Obstacles,
    LogLine,
    LegSetpoint,
    LegCommand
);

impl SampleRef<'_> {
    pub fn kind(&self) -> SampleKind {
        fn kind_of<T: MeshSample>(_: &T) -> SampleKind {
            T::KIND
        }
        with_sample!(*self, v => kind_of(v))
    }
}

/// Who publishes a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publisher {
    SensorIo,
    Estimator,
    Planner,
    /// The leg worker of this leg.
    LegCtrl(usize),
    /// The plant (hardware-in-the-loop), in lockstep only.
    Plant,
    /// The launcher (the processes' stderr, line by line).
    Launcher,
}

/// One sample service of the mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// The iceoryx2 service name.
    pub name: &'static str,
    pub kind: SampleKind,
    /// One sample a cycle, its header's `seq` the cycle (a recording counts skipped cycles).
    pub per_cycle: bool,
    pub publisher: Publisher,
    /// The leg a per-leg service is of.
    pub leg: Option<usize>,
}

const fn row(name: &'static str, kind: SampleKind, per_cycle: bool, p: Publisher) -> Topic {
    Topic {
        name,
        kind,
        per_cycle,
        publisher: p,
        leg: None,
    }
}

const fn of_leg(t: Topic, l: usize) -> Topic {
    Topic { leg: Some(l), ..t }
}

/// How many sample services the mesh has.
pub const TOPIC_COUNT: usize = 6 + 2 * LEGS;

/// Every sample service of the mesh, in the order a recording polls them and numbers its
/// channels: robot/state first (whatever sensor-io published before a state, the obstacle
/// report of its cycle, is then seen in the same pass).
pub static TOPICS: [Topic; TOPIC_COUNT] = TABLE;

// the table as a constant too: a `const fn` ([`index`]) cannot read a `static`
const TABLE: [Topic; TOPIC_COUNT] = {
    use Publisher as P;
    use SampleKind as K;
    let mut t = [row(names::ROBOT_STATE, K::RobotState, true, P::SensorIo); TOPIC_COUNT];
    t[1] = row(names::IO_STATS, K::IoStats, true, P::SensorIo);
    t[2] = row(names::EST_TERRAIN, K::TerrainEstimate, true, P::Estimator);
    t[3] = row(names::TRUTH, K::GroundTruth, true, P::Plant);
    t[4] = row(names::OBSTACLES, K::Obstacles, false, P::SensorIo);
    t[5] = row(names::LOG, K::LogLine, false, P::Launcher);
    let mut l = 0;
    while l < LEGS {
        t[6 + l] = of_leg(row(names::PLAN_LEG[l], K::LegSetpoint, true, P::Planner), l);
        let command = row(names::LEG_COMMAND[l], K::LegCommand, true, P::LegCtrl(l));
        t[6 + LEGS + l] = of_leg(command, l);
        l += 1;
    }
    t
};

/// The index in [`TOPICS`] of service `name` (usable in `const`: an unknown name fails to
/// compile there).
pub const fn index(name: &str) -> usize {
    let mut i = 0;
    while i < TOPIC_COUNT {
        if str_eq(TABLE[i].name, name) {
            return i;
        }
        i += 1;
    }
    panic!("not a sample service of the mesh");
}

/// The index in [`TOPICS`] of service `name`, if it is one.
pub fn find(name: &str) -> Option<usize> {
    TOPICS.iter().position(|t| t.name == name)
}

/// The row of service `name`, if it is one.
pub fn topic(name: &str) -> Option<&'static Topic> {
    find(name).map(|i| &TOPICS[i])
}

/// The service names, in [`TOPICS`] order.
pub fn names() -> impl Iterator<Item = &'static str> {
    TOPICS.iter().map(|t| t.name)
}

/// The indices of the topics a publisher knows at compile time.
pub mod at {
    use super::{index, names, LEGS};
    pub const ROBOT_STATE: usize = index(names::ROBOT_STATE);
    pub const IO_STATS: usize = index(names::IO_STATS);
    pub const EST_TERRAIN: usize = index(names::EST_TERRAIN);
    pub const TRUTH: usize = index(names::TRUTH);
    pub const OBSTACLES: usize = index(names::OBSTACLES);
    pub const LOG: usize = index(names::LOG);
    pub const PLAN_LEG: [usize; LEGS] = by_leg(&names::PLAN_LEG);
    pub const LEG_COMMAND: [usize; LEGS] = by_leg(&names::LEG_COMMAND);

    const fn by_leg(n: &[&str; LEGS]) -> [usize; LEGS] {
        let mut out = [0; LEGS];
        let mut l = 0;
        while l < LEGS {
            out[l] = index(n[l]);
            l += 1;
        }
        out
    }
}

const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_once_and_the_indices_agree() {
        let mut seen = std::collections::BTreeSet::new();
        for (i, t) in TOPICS.iter().enumerate() {
            assert!(seen.insert(t.name), "{} twice", t.name);
            assert_eq!(find(t.name), Some(i));
            assert_eq!(index(t.name), i);
        }
        assert_eq!(find("hexmesh/none"), None);
        assert_eq!(TOPICS[at::ROBOT_STATE].name, names::ROBOT_STATE);
        assert_eq!(at::ROBOT_STATE, 0, "robot/state is polled first");
        for l in 0..LEGS {
            assert_eq!(TOPICS[at::PLAN_LEG[l]].name, names::PLAN_LEG[l]);
            assert_eq!(TOPICS[at::LEG_COMMAND[l]].publisher, Publisher::LegCtrl(l));
            assert_eq!(TOPICS[at::PLAN_LEG[l]].leg, Some(l));
            assert_eq!(TOPICS[at::LEG_COMMAND[l]].leg, Some(l));
        }
    }

    #[test]
    fn a_sample_knows_its_kind_and_type() {
        let c = LegCommand::default();
        let r = c.sample_ref();
        assert_eq!(r.kind(), SampleKind::LegCommand);
        assert_eq!(r.kind(), TOPICS[at::LEG_COMMAND[2]].kind);
        let size =
            crate::with_sample_type!(TOPICS[at::ROBOT_STATE].kind, T => core::mem::size_of::<T>());
        assert_eq!(size, core::mem::size_of::<RobotState>());
        let seq = crate::with_sample!(r, v => v.header.seq);
        assert_eq!(seq, c.header.seq);
    }
}
