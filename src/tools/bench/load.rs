//! `bench --load N`: a controller PC doing other work. N busy threads on every CPU, each
//! pinned to its CPU at normal priority (SCHED_OTHER, nice 0), for the whole run, baselines
//! included: what a real-time thread must preempt and a normal one must share its CPU with.
//! With `--load-memory` each thread streams through a 32 MiB buffer of its own (reads and
//! writes, past every cache) instead of spinning in registers: the memory bandwidth and
//! the last-level cache the loop shares too.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// Each memory hog's buffer: well past a last-level cache.
const BUFFER_BYTES: usize = 32 << 20;

/// The running load; stopped (and joined) by [`Load::stop`] or on drop.
pub struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Load {
    /// `per_cpu` threads on each CPU of the machine (none: no load).
    pub fn start(per_cpu: usize, memory: bool) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for cpu in 0..crate::sys::rt::configured_cpus() {
            for i in 0..per_cpu {
                let stop = stop.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name(format!("load-{cpu}-{i}"))
                        .spawn(move || busy(cpu, memory, &stop))?,
                );
            }
        }
        Ok(Self { stop, threads })
    }

    pub fn threads(&self) -> usize {
        self.threads.len()
    }

    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.halt();
    }
}

/// One busy thread on `cpu` until `stop`.
fn busy(cpu: usize, memory: bool, stop: &AtomicBool) {
    // Normal scheduling whatever the bench's thread was, then on its one CPU.
    let _ = crate::sys::rt::normal_thread();
    let _ = crate::sys::rt::apply(&crate::sys::rt::RtOptions {
        cpus: vec![cpu],
        ..Default::default()
    });
    if memory {
        let mut buf = vec![1u64; BUFFER_BYTES / 8];
        while !stop.load(Ordering::Relaxed) {
            // One pass: a read and a write of every line.
            for i in (0..buf.len()).step_by(8) {
                buf[i] = buf[i].wrapping_mul(3).wrapping_add(1);
            }
            std::hint::black_box(&mut buf);
        }
    } else {
        let mut x = 1u64;
        while !stop.load(Ordering::Relaxed) {
            for _ in 0..1000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Load;

    /// The threads are started on every CPU, counted in the report, and all joined at stop
    /// (a thread that never saw the stop flag would hang the test).
    #[test]
    fn a_load_runs_its_threads_on_every_cpu_and_stops_them_all() {
        for memory in [false, true] {
            let load = Load::start(2, memory).unwrap();
            assert_eq!(load.threads(), 2 * crate::sys::rt::configured_cpus());
            std::thread::sleep(std::time::Duration::from_millis(20));
            load.stop();
        }
        assert_eq!(Load::start(0, false).unwrap().threads(), 0);
    }
}
