//! The fan-in's single wake-up: one 8-byte counter in shared memory that every leg worker
//! bumps after publishing its command of cycle n; the worker that completes the cycle (the
//! last of the six) is the only one that notifies sensor-io. sensor-io is then woken once per
//! cycle, not once per leg (an iceoryx2 0.10 listener wakes its waiter on every notification
//! that finds it waiting; it has no "all of these" wait).
//!
//! The word is `cycle << 3 | count`. sensor-io opens cycle n (count 0) before it publishes the
//! state of n; a worker's report of n adds 1; a report of any other cycle (a late worker, one
//! that resumed after a stop) changes nothing. Only sensor-io sets the cycle, so a restarted
//! sensor-io numbering its cycles anew, or a worker far behind, cannot wedge it. A worker that
//! never reports leaves the cycle incomplete: sensor-io's wait then ends at its deadline, as it
//! does without the counter. Lock-free (one compare-and-swap), no allocation.

use std::sync::atomic::{AtomicU64, Ordering};

/// The shared counter of one iceoryx2 domain.
pub struct Gather {
    word: *const AtomicU64,
}

// SAFETY: the mapping lives as long as the value; the word is only touched atomically.
unsafe impl Send for Gather {}

/// `/dev/shm` name of a domain's counter.
pub fn gather_name(domain: &str) -> String {
    if domain.is_empty() {
        "hexmesh_default_gather".into()
    } else {
        format!("hexmesh_{domain}_gather")
    }
}

impl Gather {
    /// Opens (creating if needed) the counter of `domain`, readable and writable by this user.
    pub fn open(domain: &str) -> std::io::Result<Self> {
        let name = std::ffi::CString::new(format!("/{}", gather_name(domain)))
            .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
        // SAFETY: plain syscalls on a valid C string; the fd is closed once mapped.
        unsafe {
            let fd = libc::shm_open(name.as_ptr(), libc::O_CREAT | libc::O_RDWR, 0o600);
            if fd < 0 {
                return Err(std::io::Error::last_os_error());
            }
            // growing a new (zero-length) object zero-fills it; an existing one keeps its word
            if libc::ftruncate(fd, 8) != 0 {
                let e = std::io::Error::last_os_error();
                libc::close(fd);
                return Err(e);
            }
            let p = libc::mmap(
                std::ptr::null_mut(),
                8,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            );
            libc::close(fd);
            if p == libc::MAP_FAILED {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Gather {
                word: p as *const AtomicU64,
            })
        }
    }

    fn word(&self) -> &AtomicU64 {
        // SAFETY: mapped for the value's life, 8-byte aligned (page start).
        unsafe { &*self.word }
    }

    /// sensor-io: cycle `cycle` begins (before its state is published).
    pub fn open_cycle(&self, cycle: u64) {
        self.word().store(cycle << 3, Ordering::Release);
    }

    /// One worker's command of `cycle` is published: true if that completes `of` commands of
    /// the cycle (this worker should notify).
    pub fn report(&self, cycle: u64, of: u64) -> bool {
        let w = self.word();
        let mut old = w.load(Ordering::Acquire);
        loop {
            if old >> 3 != cycle || old & 7 == 7 {
                return false; // another cycle's report, or a full count
            }
            let new = old + 1;
            match w.compare_exchange_weak(old, new, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return new & 7 == of,
                Err(now) => old = now,
            }
        }
    }

    /// Commands reported for `cycle` so far.
    pub fn count(&self, cycle: u64) -> u64 {
        let old = self.word().load(Ordering::Acquire);
        if old >> 3 == cycle {
            old & 7
        } else {
            0
        }
    }

    /// Removes a domain's counter (the launcher, when the mesh has stopped).
    pub fn remove(domain: &str) {
        if let Ok(name) = std::ffi::CString::new(format!("/{}", gather_name(domain))) {
            // SAFETY: plain syscall on a valid C string.
            unsafe { libc::shm_unlink(name.as_ptr()) };
        }
    }
}

impl Drop for Gather {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`.
        unsafe { libc::munmap(self.word as *mut libc::c_void, 8) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_report_that_completes_a_cycle_notifies() {
        let d = format!("test_{}", std::process::id());
        Gather::remove(&d);
        let (io, a, b) = (
            Gather::open(&d).unwrap(),
            Gather::open(&d).unwrap(),
            Gather::open(&d).unwrap(),
        );
        assert!(!a.report(5, 6), "a cycle not opened yet");
        io.open_cycle(5);
        let seen: Vec<bool> = (0..6)
            .map(|i| if i % 2 == 0 { &a } else { &b }.report(5, 6))
            .collect();
        assert_eq!(seen, [false, false, false, false, false, true]);
        assert_eq!(io.count(5), 6);
        // late reports of cycle 4, or of a cycle long gone, change nothing
        assert!(!a.report(4, 6) && !a.report(1, 6));
        assert_eq!(io.count(5), 6);
        // a cycle that misses a worker never completes; the next one does
        io.open_cycle(6);
        for _ in 0..5 {
            assert!(!a.report(6, 6));
        }
        io.open_cycle(7);
        for i in 0..6 {
            assert_eq!(b.report(7, 6), i == 5);
        }
        // a restarted sensor-io numbers its cycles from 0 again
        io.open_cycle(0);
        for i in 0..6 {
            assert_eq!(a.report(0, 6), i == 5);
        }
        Gather::remove(&d);
    }

    #[test]
    fn reports_from_threads_complete_each_cycle_once() {
        let d = format!("test_threads_{}", std::process::id());
        Gather::remove(&d);
        let io = Gather::open(&d).unwrap();
        let done = std::sync::atomic::AtomicU64::new(0);
        let cycles = 300;
        std::thread::scope(|s| {
            for _ in 0..6 {
                s.spawn(|| {
                    let g = Gather::open(&d).unwrap();
                    for c in 1..=cycles {
                        while g.word().load(Ordering::Acquire) >> 3 < c {
                            std::thread::yield_now();
                        }
                        if g.report(c, 6) {
                            done.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                });
            }
            for c in 1..=cycles {
                io.open_cycle(c);
                while io.count(c) < 6 {
                    std::thread::yield_now();
                }
            }
        });
        assert_eq!(done.load(Ordering::Relaxed), cycles);
        Gather::remove(&d);
    }
}
