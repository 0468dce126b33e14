//! What a 1 kHz loop needs of its cycle without the transport: its inputs keyed by cycle
//! ([`SeqRing`], [`Input`]), the clock, and the statistics every loop reports ([`WaitStats`],
//! [`SteadyStats`], the statistics files). The service libraries take their inputs through
//! these types; `hexmesh-mesh` reads them from iceoryx2, `hexmesh sim` in one process.

pub mod clock;
pub mod ring;

pub use clock::{clock_ns, now_ns, poll_until, sleep_until};
pub use ring::SeqRing;

use std::path::Path;

/// What a consumer at cycle `seq` found of one input: the sample of that cycle, an older one
/// (realtime, or a producer that stopped), or none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input<T> {
    Exact(T),
    Stale(T),
    Missing,
}

impl<T> Input<T> {
    /// The sample, exact or stale.
    pub fn value(self) -> Option<T> {
        match self {
            Input::Exact(v) | Input::Stale(v) => Some(v),
            Input::Missing => None,
        }
    }

    /// `Exact(v)` for `Some(v)`, else `Missing` (an input that is always on time or absent).
    pub fn exact_or_missing(v: Option<T>) -> Self {
        v.map_or(Input::Missing, Input::Exact)
    }
}

/// How a process's waits for its inputs ended, in its statistics file. In lockstep every
/// input is owed, so both counts are bugs: a wait that runs to its limit costs the run that
/// limit (1 s or more), and one whose input was there all along lost its wake-up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WaitStats {
    /// Waits for a cycle's input that ran to their limit.
    pub timed_out: u64,
    /// Waits that ended on their timeout although what they waited for had arrived and its
    /// notification did not follow (it never woke the wait).
    pub lost_wakeups: u64,
    /// Waits that ended on their timeout just before their input's notification came (the
    /// producer published before the limit and notified after): a race, not a loss.
    #[serde(default)]
    pub late_notifications: u64,
    /// Receives that failed (`hexmesh_mesh::receive_errors`), on the process's `receive` entry.
    #[serde(default)]
    pub receive_errors: u64,
}

impl WaitStats {
    /// Books a wait for new samples that returned `notified` and after which `found` samples
    /// were taken. Samples found after a wait that ran out lost their wake-up, unless their
    /// notification is only on its way (`told_late()`: the producer published before the wait
    /// ran out and notified after; asked only then).
    pub fn idle_wait(&mut self, notified: bool, found: usize, told_late: impl FnOnce() -> bool) {
        if !notified && found > 0 {
            if told_late() {
                self.late_notifications += 1;
            } else {
                self.lost_wakeups += 1;
            }
        }
    }

    pub fn add(&mut self, o: &WaitStats) {
        self.timed_out += o.timed_out;
        self.lost_wakeups += o.lost_wakeups;
        self.late_notifications += o.late_notifications;
        self.receive_errors += o.receive_errors;
    }
}

/// A 1 kHz loop's heap allocations after its warm-up (the proof of no allocation), in a
/// statistics file.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SteadyStats {
    pub steady_cycles: u64,
    pub steady_allocations: usize,
    /// Inside iceoryx2 0.10's loan (one per published sample), booked apart.
    pub steady_iceoryx2_loan_allocations: usize,
}

impl From<alloc_count::Steady> for SteadyStats {
    fn from(r: alloc_count::Steady) -> Self {
        SteadyStats {
            steady_cycles: r.cycles,
            steady_allocations: r.own,
            steady_iceoryx2_loan_allocations: r.excluded,
        }
    }
}

/// Writes a statistics file `FILE.json` into `dir` whole (a temporary file renamed), so a
/// reader never sees half of one.
pub fn write_json<S: serde::Serialize>(dir: &Path, file: &str, stats: &S) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(".{file}.json.tmp"));
    std::fs::write(&tmp, serde_json::to_vec_pretty(stats)?)?;
    std::fs::rename(&tmp, dir.join(format!("{file}.json")))
}

/// A statistics file `FILE.json` of a run directory, read back as the type that wrote it;
/// `None` when it is missing, or (with a warning) when it is not that type: JSON has no NaN,
/// so a non-finite figure a process wrote as `null` makes its file unreadable, and says so.
pub fn read_stats<T: serde::de::DeserializeOwned>(dir: &Path, file: &str) -> Option<T> {
    let path = dir.join(file);
    let bytes = std::fs::read(&path).ok()?;
    serde_json::from_slice(&bytes)
        .map_err(|e| {
            tracing::warn!(
                "{}: not a statistics file of this build: {e}",
                path.display()
            )
        })
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_idle_wait_that_finds_samples_it_is_never_told_of_lost_its_wake_up() {
        let mut w = WaitStats::default();
        let unasked = || -> bool { panic!("asked although the wait was told or found nothing") };
        w.idle_wait(true, 3, unasked);
        w.idle_wait(false, 0, unasked);
        assert_eq!(w, WaitStats::default());
        // the notification follows the samples: on its way, not lost
        w.idle_wait(false, 1, || true);
        assert_eq!((w.lost_wakeups, w.late_notifications), (0, 1));
        w.idle_wait(false, 1, || false);
        assert_eq!((w.lost_wakeups, w.late_notifications), (1, 1));
        assert_eq!(w.timed_out, 0);
    }

    #[test]
    fn a_statistics_file_reads_back_and_a_foreign_one_is_none() {
        let dir = std::env::temp_dir().join(format!("hexmesh-cycle-stats-{}", std::process::id()));
        let w = WaitStats {
            timed_out: 2,
            lost_wakeups: 1,
            late_notifications: 3,
            receive_errors: 4,
        };
        write_json(&dir, "waits", &w).unwrap();
        assert_eq!(read_stats::<WaitStats>(&dir, "waits.json"), Some(w));
        assert_eq!(read_stats::<WaitStats>(&dir, "absent.json"), None);
        std::fs::write(dir.join("other.json"), br#"{"timed_out": null}"#).unwrap();
        assert_eq!(read_stats::<WaitStats>(&dir, "other.json"), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
