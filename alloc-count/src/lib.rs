//! A global allocator that counts allocations per thread, so a test can assert that the code
//! it runs allocates nothing while other tests run in parallel threads.
//!
//! ```ignore
//! #[global_allocator]
//! static A: alloc_count::Counting = alloc_count::Counting;
//! let n = alloc_count::count(|| hot_loop());
//! assert_eq!(n, 0);
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static EXCLUDED: Cell<usize> = const { Cell::new(0) };
}

pub struct Counting;

// SAFETY: forwards to the system allocator; the counter is a thread-local Cell without
// destructor, so touching it cannot allocate or recurse.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

/// Allocations made on this thread so far.
pub fn total() -> usize {
    ALLOCS.with(|c| c.get())
}

/// Runs `f` and books its allocations as "in a library we do not control" (iceoryx2 0.10's
/// `loan` allocates its sample's shared state: iceoryx2 issue #101), so that [`SteadyState`]
/// can tell them from our own.
pub fn excluded<R>(f: impl FnOnce() -> R) -> R {
    let (n, r) = count(f);
    EXCLUDED.with(|c| c.set(c.get() + n));
    r
}

/// Allocations of a process's main loop after a warm-up, for its statistics file.
#[derive(Debug, Clone, Copy, Default)]
pub struct SteadyState {
    warm_up: u64,
    start: Option<(u64, usize, usize)>,
    last: (u64, usize, usize),
}

/// What [`SteadyState`] measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Steady {
    pub cycles: u64,
    /// Our own allocations.
    pub own: usize,
    /// Allocations inside [`excluded`] calls.
    pub excluded: usize,
}

impl SteadyState {
    /// Counting starts after `warm_up` cycles (first-use set-up in libraries is not a cycle cost).
    pub fn new(warm_up: u64) -> Self {
        SteadyState {
            warm_up,
            ..Default::default()
        }
    }

    /// Call once per cycle, at the same point of the loop.
    pub fn cycle(&mut self, n: u64) {
        let now = (n, total(), EXCLUDED.with(|c| c.get()));
        if self.start.is_none() && n >= self.warm_up {
            self.start = Some(now);
        }
        self.last = now;
    }

    /// Since the warm-up ended.
    pub fn result(&self) -> Steady {
        match self.start {
            Some((n0, a0, e0)) => {
                let excluded = self.last.2 - e0;
                Steady {
                    cycles: self.last.0 - n0,
                    own: self.last.1 - a0 - excluded,
                    excluded,
                }
            }
            None => Steady::default(),
        }
    }
}

/// Allocations made on this thread while `f` ran.
pub fn count<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let before = ALLOCS.with(|c| c.get());
    let r = f();
    (ALLOCS.with(|c| c.get()) - before, r)
}

#[cfg(test)]
mod tests {
    #[global_allocator]
    static A: super::Counting = super::Counting;

    #[test]
    fn counts_this_threads_allocations() {
        let (n, v) = super::count(|| vec![1u8; 16]);
        assert_eq!((n, v.len()), (1, 16));
        assert_eq!(super::count(|| 1 + 1).0, 0);
    }

    #[test]
    fn steady_state_separates_excluded_allocations() {
        let mut s = super::SteadyState::new(1);
        let mut keep = Vec::with_capacity(8);
        for n in 0..5u64 {
            keep.push(super::excluded(|| Box::new(n)));
            s.cycle(n);
        }
        let r = s.result();
        // counting starts at cycle 1: cycles 2, 3 and 4 each made one excluded allocation
        assert_eq!((r.cycles, r.own, r.excluded), (3, 0, 3));
    }
}
