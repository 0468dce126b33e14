//! The join behind the 3D view: the frame of cycle n (every [`DERIVED_PERIOD_NS`]) is drawn from
//! that cycle's state, estimate and truth and the newest obstacle report taken up to it, once
//! all of them are in. Samples arrive topic by topic, so the join waits for the slowest; the
//! view is then the same in every run with the same seed, whatever the arrival order.

use ipc_types::TerrainEstimate;
use ipc_types::{GroundTruth, IoStats, LegCommand, LegSetpoint, MeshSample, Obstacles, RobotState};
use std::collections::VecDeque;

/// Robot time between two frames of the 3D view, ns (50 Hz).
pub const DERIVED_PERIOD_NS: u64 = 20_000_000;

/// Decimation by robot time: takes the first sample of each period of `period_ns`, so one rule
/// holds at any control cycle and any start of the robot's clock (samples come in order).
#[derive(Debug, Clone, Copy)]
pub struct Every {
    period_ns: u64,
    last: Option<u64>,
}

impl Every {
    pub fn new(period_ns: u64) -> Self {
        Every {
            period_ns: period_ns.max(1),
            last: None,
        }
    }

    /// Whether the sample at robot time `t_ns` is the first of its period.
    pub fn take(&mut self, t_ns: u64) -> bool {
        let p = t_ns / self.period_ns;
        if self.last.is_some_and(|l| l >= p) {
            return false;
        }
        self.last = Some(p);
        true
    }
}
/// Cycles of states and truths kept to match the estimates they are drawn with: topics drain
/// a whole subscriber buffer (1024) per poll, so they can be apart by two buffers.
pub const RING: usize = 4096;
/// Obstacle reports kept at most (a mesh whose estimator never publishes).
const OBSTACLES: usize = RING;

/// A sample the recorder writes as itself (its own protobuf schema), and what it gives the
/// join. Every mesh type but the log line has one.
pub trait Sample: MeshSample + foxglove::Encode {
    /// Hands the sample to the 3D view's join; most topics give it nothing.
    fn join(&self, _: &mut SceneJoin) {}
}

macro_rules! not_joined {
    ($($t:ty),*) => { $(impl Sample for $t {})* };
}
not_joined!(IoStats, LegSetpoint, LegCommand);

impl Sample for RobotState {
    fn join(&self, j: &mut SceneJoin) {
        j.states[slot(self.header.seq)] = Some(*self);
        j.newest_state = j.newest_state.max(self.header.seq);
    }
}

impl Sample for TerrainEstimate {
    fn join(&self, j: &mut SceneJoin) {
        j.newest_estimate = Some(self.header.seq);
        if j.frames.take(self.header.robot_time_ns) {
            j.want.push(*self);
        }
    }
}

impl Sample for GroundTruth {
    fn join(&self, j: &mut SceneJoin) {
        j.truths[slot(self.header.seq)] = Some(*self);
    }
}

impl Sample for Obstacles {
    fn join(&self, j: &mut SceneJoin) {
        if j.obstacles.len() == OBSTACLES {
            j.obstacles.pop_front();
        }
        j.obstacles.push_back(*self);
        j.prune_obstacles();
    }
}

fn slot(seq: u64) -> usize {
    (seq % RING as u64) as usize
}

/// What one frame of the 3D view is drawn from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    pub state: RobotState,
    pub estimate: TerrainEstimate,
    pub truth: Option<GroundTruth>,
    pub obstacles: Option<Obstacles>,
}

pub struct SceneJoin {
    states: Box<[Option<RobotState>]>,
    truths: Box<[Option<GroundTruth>]>,
    /// Whether the domain has a truth topic (the plant): then the view waits for it.
    has_truth: bool,
    newest_state: u64,
    newest_estimate: Option<u64>,
    /// Every report a frame still to draw may take: the newest up to the lowest such
    /// frame's cycle, and all after it (a recorder that fell a buffer behind on the
    /// estimates has taken many reports ahead of them; a count would drop the one it needs).
    obstacles: VecDeque<Obstacles>,
    /// Estimates of the cycles to draw, waiting for the rest.
    want: Vec<TerrainEstimate>,
    /// Which estimates are frames.
    frames: Every,
}

impl SceneJoin {
    pub fn new(has_truth: bool) -> Self {
        SceneJoin {
            states: vec![None; RING].into_boxed_slice(),
            truths: vec![None; RING].into_boxed_slice(),
            has_truth,
            newest_state: 0,
            newest_estimate: None,
            obstacles: VecDeque::new(),
            want: Vec::new(),
            frames: Every::new(DERIVED_PERIOD_NS),
        }
    }

    /// Drops the reports no frame can take any more: those before the newest report up to
    /// the lowest cycle still to be drawn (a waiting frame, or the next estimate's).
    fn prune_obstacles(&mut self) {
        let next = self.newest_estimate.map_or(0, |n| n + 1);
        let lowest = self
            .want
            .iter()
            .map(|t| t.header.seq)
            .min()
            .map_or(next, |w| w.min(next));
        while self.obstacles.len() > 1 && self.obstacles[1].header.seq <= lowest {
            self.obstacles.pop_front();
        }
    }

    /// The snapshots now complete, in the order their estimates came; the others wait.
    /// `last`: the mesh has stopped, nothing more is coming.
    pub fn ready(&mut self, last: bool) -> Vec<Snapshot> {
        let mut out = Vec::new();
        let (states, truths, obstacles) = (&self.states, &self.truths, &self.obstacles);
        let (has_truth, newest) = (self.has_truth, self.newest_state);
        self.want.retain(|t| {
            let n = t.header.seq;
            if newest >= n + RING as u64 {
                return false; // gone by
            }
            let state = states[slot(n)].filter(|s| s.header.seq == n);
            let truth = truths[slot(n)].filter(|s| s.header.seq == n);
            // a later state: every obstacle report up to n was published before it
            let complete =
                state.is_some() && (truth.is_some() || !has_truth) && (newest > n || last);
            if let (true, Some(state)) = (complete, state) {
                out.push(Snapshot {
                    state,
                    estimate: *t,
                    truth,
                    obstacles: obstacles.iter().rev().find(|o| o.header.seq <= n).copied(),
                });
            }
            !complete
        });
        self.prune_obstacles();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{Cycle, Header};

    fn at<T: Default>(seq: u64, set: impl Fn(&mut T, Header)) -> T {
        let mut v = T::default();
        set(
            &mut v,
            Header {
                seq,
                robot_time_ns: Cycle::default().time_ns(seq),
                ..Default::default()
            },
        );
        v
    }
    fn state(seq: u64) -> RobotState {
        at(seq, |s: &mut RobotState, h| s.header = h)
    }
    fn estimate(seq: u64) -> TerrainEstimate {
        at(seq, |s: &mut TerrainEstimate, h| s.header = h)
    }
    fn truth(seq: u64) -> GroundTruth {
        at(seq, |s: &mut GroundTruth, h| s.header = h)
    }
    fn obstacles(seq: u64) -> Obstacles {
        at(seq, |s: &mut Obstacles, h| s.header = h)
    }

    /// One sample per period at any cycle and any start of the robot's clock.
    #[test]
    fn every_takes_the_first_sample_of_each_period() {
        for (cycle_ns, start) in [(1_000_000, 0), (500_000, 0), (250_000, 123_456_789)] {
            let mut e = Every::new(DERIVED_PERIOD_NS);
            let taken: Vec<u64> = (0..400_000_000 / cycle_ns)
                .map(|k| start + k * cycle_ns)
                .filter(|t| e.take(*t))
                .collect();
            assert_eq!(
                taken.len(),
                20 + usize::from(start % DERIVED_PERIOD_NS != 0)
            );
            assert!(taken
                .windows(2)
                .all(|w| w[1] / DERIVED_PERIOD_NS == w[0] / DERIVED_PERIOD_NS + 1));
        }
        // a lost sample: the next of its period stands in
        let mut e = Every::new(10);
        assert_eq!(
            [0, 3, 12, 15, 25].map(|t| e.take(t)),
            [true, false, true, false, true]
        );
    }

    /// Whatever order the topics arrive in, a frame waits for its state, truth and a later
    /// state, and takes the newest obstacle report up to its cycle.
    #[test]
    fn a_frame_waits_for_every_part_in_any_order() {
        let mut j = SceneJoin::new(true);
        estimate(40).join(&mut j);
        estimate(41).join(&mut j); // not a frame cycle
        assert!(j.ready(false).is_empty());
        state(40).join(&mut j);
        obstacles(30).join(&mut j);
        obstacles(45).join(&mut j); // after the frame's cycle: not taken
        assert!(j.ready(false).is_empty(), "no truth yet");
        truth(40).join(&mut j);
        assert!(j.ready(false).is_empty(), "no later state yet");
        state(41).join(&mut j);
        let f = j.ready(false);
        assert_eq!(f.len(), 1);
        assert_eq!((f[0].state.header.seq, f[0].estimate.header.seq), (40, 40));
        assert_eq!(f[0].truth.map(|t| t.header.seq), Some(40));
        assert_eq!(f[0].obstacles.map(|o| o.header.seq), Some(30));
        assert!(j.ready(false).is_empty(), "drawn once");
    }

    /// A recorder that fell behind on the estimates takes many reports ahead of them: the one
    /// a waiting frame needs is kept however many come after it.
    #[test]
    fn a_frame_far_behind_the_reports_keeps_its_report() {
        let mut j = SceneJoin::new(false);
        obstacles(1800).join(&mut j);
        state(1880).join(&mut j);
        state(1881).join(&mut j);
        for k in 19..=40 {
            obstacles(k * 100).join(&mut j);
        }
        estimate(1880).join(&mut j);
        let f = j.ready(false);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].obstacles.map(|o| o.header.seq), Some(1800));
        // once drawn, the reports before the next frame's are dropped
        estimate(1881).join(&mut j);
        j.ready(false);
        assert!(j.obstacles.front().unwrap().header.seq >= 1800);
        estimate(3900).join(&mut j);
        j.ready(false);
        assert_eq!(j.obstacles.front().unwrap().header.seq, 3900);
    }

    #[test]
    fn without_a_plant_no_truth_is_waited_for_and_the_end_flushes() {
        let mut j = SceneJoin::new(false);
        state(20).join(&mut j);
        estimate(20).join(&mut j);
        assert!(
            j.ready(false).is_empty(),
            "a later state could still bring obstacles"
        );
        let f = j.ready(true);
        assert_eq!(f.len(), 1);
        assert!(f[0].truth.is_none() && f[0].obstacles.is_none());
    }

    #[test]
    fn a_frame_whose_state_is_gone_by_is_dropped() {
        let mut j = SceneJoin::new(false);
        estimate(20).join(&mut j);
        state(20 + RING as u64).join(&mut j); // overwrote slot 20
        assert!(j.ready(true).is_empty());
        assert!(j.want.is_empty(), "not kept waiting");
    }
}
