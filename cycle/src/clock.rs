//! The host's monotonic clock, the one every cycle, deadline and latency is measured on, and
//! the waits that end at a deadline on it.

/// Host CLOCK_MONOTONIC, ns (a vDSO call, no syscall).
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// The time of `clock`, ns.
pub fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and timespec.
    unsafe { libc::clock_gettime(clock, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// Sleeps until `ns` on [`now_ns`]'s clock (an absolute deadline, so a sleep that a signal
/// interrupts is simply taken up again).
pub fn sleep_until(ns: u64) {
    let t = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as _,
    };
    // SAFETY: plain syscall on a valid timespec; it returns the error number itself.
    while unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &t,
            std::ptr::null_mut(),
        )
    } == libc::EINTR
    {}
}

/// Waits until one of `fds` (at most 16) is readable or the absolute `CLOCK_MONOTONIC` time
/// `deadline_ns` passes; returns the readable ones as a bit mask (0: the deadline). `ppoll`
/// sleeps on an hrtimer, so the wait ends at the deadline to within the timer slack, unlike
/// a socket timeout. A deadline already past only checks. EINTR ends the wait early (0).
pub fn poll_until(fds: &[std::os::fd::RawFd], deadline_ns: u64) -> std::io::Result<u32> {
    let mut p = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; 16];
    let n = fds.len().min(16);
    for (q, fd) in p.iter_mut().zip(fds) {
        *q = libc::pollfd {
            fd: *fd,
            events: libc::POLLIN,
            revents: 0,
        };
    }
    let rel = deadline_ns.saturating_sub(now_ns());
    let ts = libc::timespec {
        tv_sec: (rel / 1_000_000_000) as libc::time_t,
        tv_nsec: (rel % 1_000_000_000) as _,
    };
    // SAFETY: p holds n initialised pollfds; ts is a valid timespec; no signal mask change.
    let r = unsafe { libc::ppoll(p.as_mut_ptr(), n as libc::nfds_t, &ts, std::ptr::null()) };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted {
            Ok(0)
        } else {
            Err(e)
        };
    }
    let mut mask = 0;
    for (i, q) in p.iter().take(n).enumerate() {
        if q.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0 {
            mask |= 1 << i;
        }
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sleep_until_a_deadline_ends_after_it() {
        let deadline = now_ns() + 2_000_000;
        sleep_until(deadline);
        assert!(now_ns() >= deadline);
        // a deadline already past returns at once
        sleep_until(deadline - 1_000_000);
    }
}
