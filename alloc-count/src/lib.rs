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
}
