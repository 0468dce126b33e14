//! The tunnel's logic apart from its ports: which samples of a mesh service the relay offers
//! (every n-th by its publisher's count), what it counts, and the base station's receipt
//! figures. `main.rs` wires it to iceoryx2's link and Zenoh.

use hexmesh_stats::Histogram;
use serde::Serialize;

/// One mesh service's share through the relay: every `every`-th sample by the publisher's
/// count, renumbered 1, 2, 3, ... by the relay's own publisher (its user header), so a jump
/// in the count on the far side is a sample the tunnel or the network lost.
#[derive(Debug, Clone, Serialize)]
pub struct Decimator {
    pub every: u64,
    /// Samples taken off the mesh.
    pub taken: u64,
    /// Samples offered to the tunnel.
    pub offered: u64,
    /// Samples the relay never saw (jumps in the publisher's count: its buffer overflowed).
    pub missed: u64,
    /// The publisher counted from 1 again (it restarted).
    pub restarts: u64,
    #[serde(skip)]
    last: Option<u64>,
}

impl Decimator {
    pub fn new(every: u64) -> Self {
        Decimator {
            every: every.max(1),
            taken: 0,
            offered: 0,
            missed: 0,
            restarts: 0,
            last: None,
        }
    }

    /// A sample with its publisher's `count`: true if the relay offers it.
    pub fn take(&mut self, count: u64) -> bool {
        self.taken += 1;
        match self.last {
            Some(last) if count <= last => self.restarts += 1,
            Some(last) => self.missed += count - last - 1,
            None => {}
        }
        self.last = Some(count);
        let offer = count.is_multiple_of(self.every);
        if offer {
            self.offered += 1;
        }
        offer
    }
}

/// What the base station received of one mirrored service.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Receipt {
    pub received: u64,
    /// Samples lost between the relay and here (jumps in the relay's count).
    pub lost: u64,
    /// Jumps (each a run of lost samples).
    pub gaps: u64,
    /// The relay counted from 1 again (the tunnel restarted).
    pub restarts: u64,
    /// Longest time without a sample, ms.
    pub longest_silence_ms: f64,
    #[serde(skip)]
    last: Option<u64>,
    #[serde(skip)]
    last_at_ns: Option<u64>,
}

impl Receipt {
    /// A sample with the relay's `count`, received at host time `now_ns`.
    pub fn observe(&mut self, count: u64, now_ns: u64) {
        self.received += 1;
        match self.last {
            Some(last) if count <= last => self.restarts += 1,
            Some(last) if count > last + 1 => {
                self.gaps += 1;
                self.lost += count - last - 1;
            }
            _ => {}
        }
        self.last = Some(count);
        if let Some(at) = self.last_at_ns {
            let ms = now_ns.saturating_sub(at) as f64 / 1e6;
            self.longest_silence_ms = self.longest_silence_ms.max(ms);
        }
        self.last_at_ns = Some(now_ns);
    }
}

/// Latency from publication on the control host to receipt here, in 100 us bins up to 5 s
/// (fixed memory however long the base station runs; the two hosts share CLOCK_MONOTONIC
/// only when they are one machine: the tests' namespaces).
#[derive(Debug, Clone)]
pub struct Latencies(Histogram);

impl Default for Latencies {
    fn default() -> Self {
        Latencies(Histogram::new(100_000, 50_001))
    }
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl Latencies {
    pub fn add(&mut self, published_ns: u64, now_ns: u64) {
        self.0.add(now_ns.saturating_sub(published_ns));
    }

    /// Quantiles as the upper edge of their bin (at most the maximum), whole us.
    pub fn summary(&self) -> LatencySummary {
        let q = |q: f64| (self.0.quantile_ns(q) / 1000) as f64;
        LatencySummary {
            count: self.0.count(),
            p50_us: q(0.5),
            p99_us: q(0.99),
            max_us: q(1.0),
        }
    }
}

/// The export domain of mesh domain `domain`: the relay's services, which the tunnel offers.
pub fn export_domain(domain: &str) -> String {
    if domain.is_empty() {
        "tunnel".into()
    } else {
        format!("{domain}_tunnel")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_nth_sample_is_offered_and_missed_ones_are_counted() {
        let mut d = Decimator::new(20);
        let offered: Vec<u64> = (1..=100).filter(|&c| d.take(c)).collect();
        assert_eq!(offered, [20, 40, 60, 80, 100]);
        assert_eq!((d.taken, d.offered, d.missed), (100, 5, 0));
        // the relay's buffer overflowed: 101..=130 never seen
        assert!(!d.take(131));
        assert_eq!(d.missed, 30);
        assert!(!d.take(1));
        assert_eq!(d.restarts, 1);
    }

    #[test]
    fn every_one_offers_everything() {
        let mut d = Decimator::new(1);
        assert!((1..=10).all(|c| d.take(c)));
        assert_eq!(d.offered, 10);
    }

    #[test]
    fn receipt_counts_lost_runs_and_silence() {
        let mut r = Receipt::default();
        r.observe(1, 0);
        r.observe(2, 20_000_000);
        r.observe(7, 2_020_000_000);
        r.observe(8, 2_040_000_000);
        assert_eq!((r.received, r.lost, r.gaps), (4, 4, 1));
        assert_eq!(r.longest_silence_ms, 2000.0);
        r.observe(1, 2_060_000_000);
        assert_eq!(r.restarts, 1);
    }

    #[test]
    fn latency_quantiles() {
        // 1.05, 2.05, ..., 100.05 ms: quantiles to their bin's upper edge (100 us)
        let mut l = Latencies::default();
        for ms in 1..=100u64 {
            l.add(1_000_000, 1_000_000 + ms * 1_000_000 + 50_000);
        }
        let s = l.summary();
        assert_eq!(
            (s.count, s.p50_us, s.p99_us, s.max_us),
            (100, 50_100.0, 99_100.0, 100_050.0)
        );
        // past 5 s: in the last bin, the maximum still exact
        l.add(0, 7_000_000_000);
        assert_eq!(l.summary().max_us, 7_000_000.0);
    }

    #[test]
    fn export_domains_are_apart_from_the_mesh() {
        assert_eq!(export_domain("e2e_7"), "e2e_7_tunnel");
        assert_eq!(export_domain(""), "tunnel");
    }
}
