//! The direct optimisation: a coarse grid, then a pattern search, in steps the planner can
//! spread over its cycles.

use super::*;

/// The direct optimisation, in steps: a coarse grid over height x pitch x roll, then a pattern
/// search that halves its steps down to 1 mm and 0.1 deg. Each [`Search::advance`] call makes at
/// most the evaluations it is given, so that the planner can spread it over its cycles.
#[derive(Debug, Clone)]
pub struct Search {
    slope: Slope,
    grid: usize,
    best: Option<(Posture, f64)>,
    step: [f64; 3],
    /// Pattern search: the next of its probes and whether this sweep improved.
    probe: usize,
    improved: bool,
}

const GRID: [usize; 3] = [7, 9, 5];

impl Search {
    pub fn new(slope: Slope) -> Self {
        Search {
            slope,
            grid: 0,
            best: None,
            step: [0.025, 2f64.to_radians(), 2f64.to_radians()],
            probe: 0,
            improved: false,
        }
    }

    pub fn slope(&self) -> Slope {
        self.slope
    }

    pub(crate) fn clamp(m: &EnergyModel, s: &Slope, mut p: Posture) -> Posture {
        let ([lo, hi], tilt) = m.bounds();
        p.height = p.height.clamp(lo, hi);
        p.pitch = p.pitch.clamp(s.pitch - tilt, s.pitch + tilt);
        p.roll = p.roll.clamp(s.roll - tilt, s.roll + tilt);
        p
    }

    fn try_point(&mut self, m: &EnergyModel, p: Posture) -> bool {
        let c = m.cost(&p, &self.slope);
        if c < self.best.map_or(f64::INFINITY, |b| b.1) {
            self.best = Some((p, c));
            true
        } else {
            false
        }
    }

    /// Makes up to `budget` evaluations; the optimum once the search has converged (`None` for
    /// a slope where no posture is feasible, once searched).
    pub fn advance(&mut self, m: &EnergyModel, budget: usize) -> Option<Option<Posture>> {
        let ([lo, hi], tilt) = m.bounds();
        let total = GRID[0] * GRID[1] * GRID[2];
        for _ in 0..budget {
            if self.grid < total {
                let (i, j, k) = (
                    self.grid % GRID[0],
                    self.grid / GRID[0] % GRID[1],
                    self.grid / (GRID[0] * GRID[1]),
                );
                let f = |n: usize, of: usize| n as f64 / (of - 1) as f64;
                let p = Posture {
                    height: lo + (hi - lo) * f(i, GRID[0]),
                    pitch: self.slope.pitch - tilt + 2.0 * tilt * f(j, GRID[1]),
                    roll: self.slope.roll - tilt * 0.5 + tilt * f(k, GRID[2]),
                };
                self.try_point(m, p);
                self.grid += 1;
                continue;
            }
            let Some((best, _)) = self.best else {
                return Some(None);
            };
            if self.step[0] < 1e-3 && self.step[1] < 0.1f64.to_radians() {
                return Some(Some(best));
            }
            // the three axes both ways, then the diagonals of height and pitch: the safety
            // zone is a diagonal boundary in that plane, where axis probes stall
            const PROBES: [[f64; 3]; 10] = [
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
                [1.0, 1.0, 0.0],
                [1.0, -1.0, 0.0],
                [-1.0, 1.0, 0.0],
                [-1.0, -1.0, 0.0],
            ];
            let d = PROBES[self.probe];
            let mut p = best;
            p.height += d[0] * self.step[0];
            p.pitch += d[1] * self.step[1];
            p.roll += d[2] * self.step[2];
            let p = Self::clamp(m, &self.slope, p);
            self.improved |= p != best && self.try_point(m, p);
            self.probe += 1;
            if self.probe == PROBES.len() {
                if !self.improved {
                    self.step = self.step.map(|s| s / 2.0);
                }
                (self.probe, self.improved) = (0, false);
            }
        }
        None
    }

    /// The whole optimisation at once.
    pub fn run(mut self, m: &EnergyModel) -> Option<Posture> {
        loop {
            if let Some(r) = self.advance(m, 64) {
                return r;
            }
        }
    }
}

/// The energy-optimal posture on `slope` by direct optimisation.
pub fn optimise(m: &EnergyModel, slope: Slope) -> Option<Posture> {
    Search::new(slope).run(m)
}
