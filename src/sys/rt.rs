//! Real-time setup, applied once at start: locked memory and the idle-state request (the
//! whole process; the request is machine-wide while the process lives), and for the
//! calling thread only: minimal timer slack, CPU affinity (`sched_setaffinity(0)`), a
//! pre-faulted stack, SCHED_FIFO (`sched_setscheduler(0)`). Threads the caller creates
//! afterwards inherit its affinity and policy. Each step that fails is a warning by
//! default; in strict mode the first failure is an error (exit 2). See docs/realtime.md
//! for how to run for best timing.

pub use crate::config::RtOptions;

/// One step that could not be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("real-time setup: {step}: {reason}")]
pub struct RtError {
    pub step: String,
    pub reason: String,
}

/// The outcome: one line for the log, and the failures (warnings unless strict).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    pub applied: Vec<String>,
    pub failed: Vec<RtError>,
}

impl RtReport {
    pub fn summary(&self) -> String {
        let mut parts = self.applied.clone();
        parts.extend(
            self.failed
                .iter()
                .map(|e| format!("{} FAILED ({})", e.step, e.reason)),
        );
        if parts.is_empty() {
            "nothing requested".into()
        } else {
            parts.join(", ")
        }
    }
}

fn last_os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// The soft RLIMIT_STACK in bytes (the main thread's stack size), None when unlimited.
fn stack_limit_bytes() -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct we own.
    if unsafe { libc::getrlimit(libc::RLIMIT_STACK, &mut r) } != 0 || r.rlim_cur == libc::RLIM_INFINITY {
        return None;
    }
    Some(r.rlim_cur)
}

/// Touches `kib` KiB of stack below the caller's frame.
#[inline(never)]
fn prefault_stack(kib: usize) {
    // 64 KiB per frame, recursively, so no single frame is huge.
    const CHUNK: usize = 64 * 1024;
    fn touch(remaining: usize) {
        let mut buf = [0u8; CHUNK];
        for i in (0..CHUNK).step_by(4096) {
            buf[i] = 1;
        }
        std::hint::black_box(&mut buf);
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
    }
    if kib > 0 {
        touch(kib * 1024);
    }
}

/// A tool's CPU and SCHED_FIFO priority ([`RtOptions::tool_fifo`]) applied to the
/// calling thread: what was applied is logged, each failure a warning (the tool runs on
/// without it).
pub fn apply_tool(what: &str, cpu: Option<usize>, fifo_priority: Option<i64>) -> Result<(), RtError> {
    let rt = apply(&RtOptions::tool_fifo(cpu, fifo_priority))?;
    tracing::info!("{what} real-time setup: {}", rt.summary());
    for e in &rt.failed {
        tracing::warn!("{what} real-time setup: {e}");
    }
    Ok(())
}

/// Applies `opts` to the calling thread (memory locking: to the whole process).
/// In strict mode, returns the first failure.
pub fn apply(opts: &RtOptions) -> Result<RtReport, RtError> {
    let mut report = RtReport::default();
    let fail = |report: &mut RtReport, step: &str, reason: String| -> Result<(), RtError> {
        let e = RtError {
            step: step.to_string(),
            reason,
        };
        if opts.strict {
            return Err(e);
        }
        report.failed.push(e);
        Ok(())
    };

    if opts.lock_memory {
        // SAFETY: plain syscall.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            report.applied.push("memory locked".into());
        } else {
            fail(&mut report, "mlockall", last_os_error())?;
        }
    }
    if let Some(us) = opts.cpu_dma_latency_us {
        match hold_cpu_dma_latency(us) {
            Ok(held) => report
                .applied
                .push(format!("idle-state exit latency {held} us requested")),
            Err(e) => fail(&mut report, "cpu_dma_latency", e)?,
        }
    }
    if let Some(ns) = opts.timer_slack_ns {
        // SAFETY: plain prctl on the calling thread.
        if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) } == 0 {
            report.applied.push(format!("timer slack {ns} ns"));
        } else {
            fail(&mut report, "timer slack", last_os_error())?;
        }
    }
    let cpus = configured_cpus();
    if let Some(c) = opts.cpus.iter().find(|c| **c >= cpus) {
        // A CPU that does not exist is a configuration mistake, not a missing privilege:
        // an error even without strict mode.
        return Err(RtError {
            step: format!("affinity {:?}", opts.cpus),
            reason: format!("CPU {c} does not exist on this machine (CPUs 0..={})", cpus - 1),
        });
    }
    if !opts.cpus.is_empty() {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET bounds-checks against its size.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in &opts.cpus {
                if c < libc::CPU_SETSIZE as usize {
                    libc::CPU_SET(c, &mut set);
                }
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 {
            report.applied.push(format!("pinned to CPU {:?}", opts.cpus));
        } else {
            fail(&mut report, &format!("affinity {:?}", opts.cpus), last_os_error())?;
        }
    }
    if opts.prefault_stack_kib > 0 {
        // Half the stack's limit at most: the rest of the program runs on it too, and
        // touching past the limit is a stack overflow (SIGSEGV), not an error to report.
        let limit = stack_limit_bytes();
        let wanted = opts.prefault_stack_kib as u64 * 1024;
        if limit.is_none_or(|l| wanted <= l / 2) {
            prefault_stack(opts.prefault_stack_kib);
            report
                .applied
                .push(format!("{} KiB stack pre-faulted", opts.prefault_stack_kib));
        } else {
            fail(
                &mut report,
                &format!("{} KiB stack pre-fault", opts.prefault_stack_kib),
                format!(
                    "more than half of this thread's stack limit ({} KiB, RLIMIT_STACK): lower \
                     realtime.prefault_stack_kib or raise `ulimit -s`",
                    limit.unwrap_or(0) / 1024
                ),
            )?;
        }
    }
    if let Some(prio) = opts.fifo_priority {
        let param = libc::sched_param { sched_priority: prio };
        // SAFETY: plain syscall on the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            report.applied.push(format!("SCHED_FIFO priority {prio}"));
        } else {
            fail(
                &mut report,
                &format!("SCHED_FIFO priority {prio}"),
                last_os_error(),
            )?;
        }
    }
    Ok(report)
}

/// The PM QoS request this process holds (the open `/dev/cpu_dma_latency`: the kernel keeps
/// the request while the file is open, and drops it when the process exits).
static CPU_DMA_LATENCY: std::sync::OnceLock<(std::fs::File, u32)> = std::sync::OnceLock::new();

/// Requests that no CPU enter an idle state slower than `us` to leave, for the rest of the
/// process's life. Returns the value held (a second call keeps the first request).
pub fn hold_cpu_dma_latency(us: u32) -> Result<u32, String> {
    use std::io::Write;
    if let Some((_, held)) = CPU_DMA_LATENCY.get() {
        return Ok(*held);
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .map_err(|e| format!("/dev/cpu_dma_latency: {e}"))?;
    // The value is a native-endian s32 in microseconds.
    f.write_all(&(us as i32).to_ne_bytes())
        .map_err(|e| format!("writing /dev/cpu_dma_latency: {e}"))?;
    Ok(CPU_DMA_LATENCY.get_or_init(|| (f, us)).1)
}

/// The machine's current idle-state exit latency limit (us): what every request together
/// allows (`/dev/cpu_dma_latency` read back; 2000000000 when nobody asks for any).
pub fn current_cpu_dma_latency() -> Option<i32> {
    use std::io::Read;
    let mut b = [0u8; 4];
    std::fs::File::open("/dev/cpu_dma_latency")
        .ok()?
        .read_exact(&mut b)
        .ok()?;
    Some(i32::from_ne_bytes(b))
}

/// The kernel's real-time throttling budget (`kernel.sched_rt_runtime_us`, us of every
/// `sched_rt_period_us`), or `None` when it is off (-1) or cannot be read.
pub fn rt_throttling_us() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us").ok()?;
    s.trim().parse::<i64>().ok().filter(|v| *v >= 0).map(|v| v as u64)
}

/// CPUs this machine has (configured, online or not): valid affinity numbers are below it.
pub fn configured_cpus() -> usize {
    // SAFETY: sysconf is a plain query.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    (n.max(1) as usize).min(libc::CPU_SETSIZE as usize)
}

/// Puts the calling thread on normal scheduling: SCHED_OTHER, on every CPU of the machine.
/// For the daemon's helper threads, so that they never compete with the loop on its CPU or
/// at its priority, whatever they inherited.
pub fn normal_thread() -> Result<(), RtError> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) } != 0 {
        return Err(RtError {
            step: "SCHED_OTHER".into(),
            reason: last_os_error(),
        });
    }
    // SAFETY: a zeroed cpu_set_t is valid; every index is below CPU_SETSIZE.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in 0..configured_cpus() {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(RtError {
            step: "affinity (all CPUs)".into(),
            reason: last_os_error(),
        });
    }
    Ok(())
}
