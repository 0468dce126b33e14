//! The estimated stability margin against the truth's: NESM (eq. 12-18) over the feet that
//! really carry the robot, from the ground truth, compared cycle by cycle with the estimator's
//! (issue 20 item 4; `hexmesh review` prints it).

use hexmesh_robot::geometry::nesm;
use ipc_types::{GroundTruth, LEGS};
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// A foot carries the robot when the ground pushes it up with more than this, N (a tenth of
/// a six-foot share of the 34.8 kN weight).
pub const CARRYING_N: f64 = 580.0;
/// An estimate more than this above the truth's margin overstates it, m (the 30 mm).
pub const OVERSTATED_M: f64 = 0.03;

/// NESM of the truth's centre of mass over the feet carrying more than `carrying_n`, m.
pub fn truth_nesm(t: &GroundTruth, carrying_n: f64) -> Option<f64> {
    let mut feet = [Vector3::zeros(); LEGS];
    let mut n = 0;
    for l in 0..LEGS {
        if t.foot_force[l].z > carrying_n {
            let p = t.foot_pos[l];
            feet[n] = Vector3::new(p.x, p.y, p.z);
            n += 1;
        }
    }
    nesm::nesm(&feet[..n], &Vector3::from(t.position)).map(|m| m.nesm)
}

/// Estimated minus true NESM over the cycles both are defined, once the robot stands.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarginStats {
    /// Cycles with both margins defined.
    pub cycles: u64,
    /// Cycles where exactly one of the two was defined.
    pub undefined_one_side: u64,
    /// |estimate - truth|, m: median, p99, largest.
    pub abs_error_p50_m: f64,
    pub abs_error_p99_m: f64,
    pub abs_error_max_m: f64,
    /// Cycles whose estimate exceeds the truth's margin by more than `OVERSTATED_M`, and the
    /// largest such excess, m (the unsafe direction).
    pub overstated: u64,
    pub max_overstated_m: f64,
    #[serde(skip)]
    errors: Vec<f64>,
    #[serde(skip)]
    estimates: BTreeMap<u64, Option<f64>>,
    #[serde(skip)]
    truths: BTreeMap<u64, Option<f64>>,
}

/// Unmatched samples older than this many cycles are dropped.
const WINDOW: u64 = 1000;

impl MarginStats {
    /// The estimator's margin of cycle `seq` (`None` when it had none).
    pub fn estimate(&mut self, seq: u64, nesm: Option<f64>) {
        match self.truths.remove(&seq) {
            Some(t) => self.pair(nesm, t),
            None => {
                self.estimates.insert(seq, nesm);
            }
        }
        prune(&mut self.estimates, seq);
    }

    /// The truth of cycle `seq`; `scored` false before the robot stands (not compared).
    pub fn truth(&mut self, seq: u64, t: &GroundTruth, scored: bool) {
        let m = truth_nesm(t, CARRYING_N);
        match self.estimates.remove(&seq) {
            Some(e) if scored => self.pair(e, m),
            Some(_) => {}
            None if scored => {
                self.truths.insert(seq, m);
            }
            None => {}
        }
        prune(&mut self.truths, seq);
    }

    fn pair(&mut self, estimate: Option<f64>, truth: Option<f64>) {
        match (estimate, truth) {
            (Some(e), Some(t)) => {
                self.cycles += 1;
                self.errors.push((e - t).abs());
                if e - t > OVERSTATED_M {
                    self.overstated += 1;
                    self.max_overstated_m = self.max_overstated_m.max(e - t);
                }
            }
            (None, None) => {}
            _ => self.undefined_one_side += 1,
        }
    }

    pub fn finish(&mut self) {
        let e = &mut self.errors;
        e.sort_by(f64::total_cmp);
        let at = |q: f64| hexmesh_stats::quantile(e, q);
        self.abs_error_p50_m = at(0.5).unwrap_or(0.0);
        self.abs_error_p99_m = at(0.99).unwrap_or(0.0);
        self.abs_error_max_m = e.last().copied().unwrap_or(0.0);
    }

    pub fn human(&self) -> String {
        format!(
            "estimated NESM against the truth's (feet over {:.0} N) in {} cycles: |error| p50 {:.1} mm, p99 {:.1} mm, max {:.1} mm; {} cycles over it by more than {:.0} mm (largest {:.1} mm); {} cycles with one side undefined",
            CARRYING_N,
            self.cycles,
            self.abs_error_p50_m * 1e3,
            self.abs_error_p99_m * 1e3,
            self.abs_error_max_m * 1e3,
            self.overstated,
            OVERSTATED_M * 1e3,
            self.max_overstated_m * 1e3,
            self.undefined_one_side
        )
    }
}

fn prune(m: &mut BTreeMap<u64, Option<f64>>, seq: u64) {
    while m.first_key_value().is_some_and(|(&k, _)| k + WINDOW < seq) {
        m.pop_first();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Vec3;

    /// Six feet on a 2 x 3 m rectangle around a COM 1 m up, the ground pushing `f` on each.
    fn truth(f: [f64; LEGS]) -> GroundTruth {
        let mut t = GroundTruth {
            position: [0.0, 0.0, 1.0],
            ..Default::default()
        };
        let xy = [
            (1.5, 1.0),
            (0.0, 1.0),
            (-1.5, 1.0),
            (1.5, -1.0),
            (0.0, -1.0),
            (-1.5, -1.0),
        ];
        for l in 0..LEGS {
            t.foot_pos[l] = Vec3 {
                x: xy[l].0,
                y: xy[l].1,
                z: 0.0,
            };
            t.foot_force[l] = Vec3 {
                x: 0.0,
                y: 0.0,
                z: f[l],
            };
        }
        t
    }

    #[test]
    fn the_truth_counts_only_the_feet_that_carry() {
        // all six: the nearest edges are the sides 1 m away: sqrt(1 + 1) - 1
        let all = truth_nesm(&truth([6000.0; LEGS]), CARRYING_N).unwrap();
        assert!((all - (2f64.sqrt() - 1.0)).abs() < 1e-12, "{all}");
        // LM touching with 100 N does not carry: the edge LF-LR is still 1 m away, so the
        // margin is the same; lifting LF and RF moves the front edge to x = 0
        let touching = truth([6000.0, 100.0, 6000.0, 6000.0, 6000.0, 6000.0]);
        assert_eq!(truth_nesm(&touching, CARRYING_N), Some(all));
        let front_off = truth([100.0, 6000.0, 6000.0, 100.0, 6000.0, 6000.0]);
        assert!(truth_nesm(&front_off, CARRYING_N).unwrap().abs() < 1e-12);
        assert_eq!(truth_nesm(&truth([100.0; LEGS]), CARRYING_N), None);
    }

    #[test]
    fn estimates_pair_with_their_cycle_in_either_order() {
        let mut m = MarginStats::default();
        let t = truth([6000.0; LEGS]);
        let exact = truth_nesm(&t, CARRYING_N).unwrap();
        m.estimate(1, Some(exact + 0.01));
        m.truth(1, &t, true);
        m.truth(2, &t, true);
        m.estimate(2, Some(exact + 0.05)); // overstated by 50 mm
        m.estimate(3, None);
        m.truth(3, &t, true); // one side undefined
        m.estimate(4, Some(0.0));
        m.truth(4, &t, false); // before standing: not scored
        m.finish();
        assert_eq!((m.cycles, m.undefined_one_side, m.overstated), (2, 1, 1));
        assert!((m.max_overstated_m - 0.05).abs() < 1e-12);
        assert!((m.abs_error_max_m - 0.05).abs() < 1e-12);
    }
}
