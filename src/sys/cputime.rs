//! CPU time the kernel has charged a process or one of its threads: utime + stime from
//! `/proc/PID/stat` (or `/proc/PID/task/TID/stat`), what `ps`, `top` and rusage show. Its
//! resolution is the clock tick (`_SC_CLK_TCK`, 10 ms here).

/// User + system CPU time (ns) of process `pid`, or of its thread `tid`; `None` when the
/// process is gone or the file does not parse.
pub fn cpu_time_ns(pid: u32, tid: Option<u32>) -> Option<u64> {
    let path = match tid {
        Some(tid) => format!("/proc/{pid}/task/{tid}/stat"),
        None => format!("/proc/{pid}/stat"),
    };
    let stat = std::fs::read_to_string(path).ok()?;
    // The command name (field 2) may hold spaces and parentheses: fields are counted
    // after its closing parenthesis.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (u64, u64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    // SAFETY: sysconf is a plain query.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Some((utime + stime) * 1_000_000_000 / hz)
}
