//! Progress of long work (`experiment`, `posture-train`, `bench`): done/total and the time left
//! at the mean pace so far, on one rewritten stderr line; silent when stderr is not a terminal
//! (CI logs, pipes), where each step's own log line says what runs.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

pub struct Progress {
    label: &'static str,
    total: usize,
    done: AtomicUsize,
    t0: Instant,
    tty: bool,
}

impl Progress {
    pub fn new(label: &'static str, total: usize) -> Self {
        Progress {
            label,
            total,
            done: AtomicUsize::new(0),
            t0: Instant::now(),
            tty: std::io::stderr().is_terminal(),
        }
    }

    /// One more step done (from any thread); redraws the line.
    pub fn tick(&self) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        if self.tty {
            let line = self.line(done, self.t0.elapsed().as_secs_f64());
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r\x1b[K{line}");
            if done >= self.total {
                let _ = writeln!(e);
            }
            let _ = e.flush();
        }
    }

    /// `label: done/total, time left` after `elapsed_s`.
    fn line(&self, done: usize, elapsed_s: f64) -> String {
        let left = if done == 0 {
            f64::NAN
        } else {
            elapsed_s / done as f64 * self.total.saturating_sub(done) as f64
        };
        format!(
            "{}: {done}/{} done, {} elapsed, {} left",
            self.label,
            self.total,
            human(elapsed_s),
            human(left)
        )
    }
}

/// `1 h 02 min`, `3 min 05 s`, `42 s`; `?` before the first step.
fn human(s: f64) -> String {
    if !s.is_finite() {
        return "?".into();
    }
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s / 60 % 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_left_goes_by_the_pace_so_far() {
        let p = Progress::new("experiment", 12);
        assert_eq!(
            p.line(3, 90.0),
            "experiment: 3/12 done, 1 min 30 s elapsed, 4 min 30 s left"
        );
        assert_eq!(
            p.line(12, 7300.0),
            "experiment: 12/12 done, 2 h 01 min elapsed, 0 s left"
        );
        assert!(p.line(0, 1.0).ends_with("? left"));
    }
}
