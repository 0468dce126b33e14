//! Resource accounting: CPU seconds of each process and of the launcher.

use super::*;

/// CPU seconds (user + system) a live process has used so far, from `/proc/PID/stat`.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    // SAFETY: sysconf has no preconditions.
    let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // fields after the parenthesised command name: state is field 3, utime 14, stime 15
    let rest = stat.rsplit(')').next()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s) = (f.get(11)?, f.get(12)?);
    Some((u.parse::<f64>().unwrap_or(0.0) + s.parse::<f64>().unwrap_or(0.0)) / tick)
}

pub(crate) fn cpu_times(procs: &[Proc]) -> std::collections::BTreeMap<String, f64> {
    procs
        .iter()
        .filter_map(|p| Some((p.name.clone(), cpu_seconds(p.child.as_ref()?.id())?)))
        .collect()
}

pub(crate) fn self_cpu() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid out-pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// Voluntary context switches of a live process so far (each one a wake-up from a wait),
/// from `/proc/PID/status`: the sum over its threads' is the process's own line.
pub fn voluntary_switches(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
}

/// Wake-ups of every running child so far.
pub(crate) fn wakeups(procs: &[Proc]) -> std::collections::BTreeMap<String, u64> {
    procs
        .iter()
        .filter_map(|p| Some((p.name.clone(), voluntary_switches(p.child.as_ref()?.id())?)))
        .collect()
}
