//! One quantile rule and one histogram for every latency and statistic the mesh reports: the
//! realtime loop, the gather's lateness, the tunnel's latencies, the plant's answer times,
//! `hexmesh bench`, `doctor` and `review`.
//!
//! The rule is the nearest rank: the `q` quantile of `n` values is the `ceil(q n)`-th smallest
//! (the smallest for `q` = 0, the largest for `q` = 1), a value that occurred, never an
//! interpolation.

use serde::{Deserialize, Serialize};

/// The index, in `n` sorted values, of their `q` quantile (nearest rank); `n` > 0.
pub fn rank(n: usize, q: f64) -> usize {
    debug_assert!(n > 0);
    let r = (q.clamp(0.0, 1.0) * n as f64).ceil() as usize;
    r.clamp(1, n) - 1
}

/// The `q` quantile of `sorted` (ascending), or `None` when it is empty.
pub fn quantile<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    (!sorted.is_empty()).then(|| sorted[rank(sorted.len(), q)])
}

/// Durations in fixed bins (the last bin holds the rest; the maximum is kept exactly):
/// allocated once, so recording one in a 1 kHz loop allocates nothing. A quantile is the upper
/// edge of the bin its rank falls in, at most the maximum (the maximum in the last bin).
#[derive(Debug, Clone)]
pub struct Histogram {
    bin_ns: u64,
    bins: Box<[u32]>,
    count: u64,
    max_ns: u64,
}

/// 1 us bins up to 10 ms: the control loops' and the gather's figures.
impl Default for Histogram {
    fn default() -> Self {
        Histogram::new(1_000, 10_001)
    }
}

impl Histogram {
    /// `bins` bins of `bin_ns` each.
    pub fn new(bin_ns: u64, bins: usize) -> Self {
        Histogram {
            bin_ns: bin_ns.max(1),
            bins: vec![0; bins.max(1)].into_boxed_slice(),
            count: 0,
            max_ns: 0,
        }
    }

    pub fn add(&mut self, ns: u64) {
        let b = ((ns / self.bin_ns) as usize).min(self.bins.len() - 1);
        self.bins[b] = self.bins[b].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile, ns (0 when empty; the maximum for `q` = 1).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        if q >= 1.0 {
            return self.max_ns;
        }
        let want = rank(self.count as usize, q) as u64 + 1;
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += u64::from(c);
            if seen >= want {
                // the last bin holds the rest: its upper edge is the maximum
                let edge = if i + 1 == self.bins.len() {
                    self.max_ns
                } else {
                    (i as u64 + 1) * self.bin_ns
                };
                return edge.min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// The `q` quantile, us.
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.quantile_ns(q) as f64 / 1000.0
    }

    /// count, p50, p99, max (us) for a statistics file.
    pub fn summary(&self) -> HistogramSummary {
        HistogramSummary {
            count: self.count,
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            max_us: self.quantile_us(1.0),
        }
    }
}

/// A [`Histogram`] in a statistics file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HistogramSummary {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_rank() {
        let v: Vec<u32> = (1..=10).collect();
        assert_eq!(quantile(&v, 0.0), Some(1));
        assert_eq!(quantile(&v, 0.5), Some(5), "the 5th of 10, not an average");
        assert_eq!(quantile(&v, 0.51), Some(6));
        assert_eq!(quantile(&v, 0.99), Some(10));
        assert_eq!(quantile(&v, 1.0), Some(10));
        assert_eq!(quantile::<u32>(&[], 0.5), None);
        assert_eq!(quantile(&[7], 0.999), Some(7));
    }

    #[test]
    fn the_histogram_agrees_with_the_rule_to_a_bin() {
        let mut h = Histogram::default();
        let mut v = Vec::new();
        let mut x = 12345u64;
        for _ in 0..5000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let ns = (x >> 40) % 3_000_000;
            h.add(ns);
            v.push(ns);
        }
        v.sort_unstable();
        for q in [0.0, 0.1, 0.5, 0.9, 0.99, 0.999] {
            let exact = quantile(&v, q).unwrap();
            let binned = h.quantile_ns(q);
            assert!(
                binned >= exact && binned - exact < 1_000,
                "q {q}: {binned} vs {exact}"
            );
        }
        assert_eq!(h.quantile_ns(1.0), *v.last().unwrap());
        // beyond the range: the last bin, the maximum exact
        let mut t = Histogram::new(100_000, 10);
        t.add(5_000_000_000);
        assert_eq!(
            (t.quantile_ns(0.5), t.quantile_ns(1.0)),
            (5_000_000_000, 5_000_000_000)
        );
        assert_eq!(Histogram::default().summary(), HistogramSummary::default());
    }
}
