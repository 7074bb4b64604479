//! The recorder thread: normal priority, every CPU (`sys::rt::normal_thread`), woken
//! every few milliseconds to drain the rings. With `--record` it writes every record to
//! rotated MCAP files; without, it keeps the black box. SIGUSR1 (blocked on every thread
//! of the daemon, taken here with `sigtimedwait`, so no wait of the loop is interrupted)
//! writes the black box at once. A failed write is logged at most once per 10 s,
//! counted, and retried with a new file a second later; it never reaches the loop. The
//! thread also feeds every record to the lag estimator (`daemon::lag`) and fits it once
//! a second; the loop reads the result from [`RecorderShared`] into the status.

use super::blackbox::{Reason, Trigger, Window};
use super::dump::{self, Dumped};
use super::{RecordRx, TableRecord, TickRecord};
use crate::daemon::lag::LagEstimate;
use crate::recording::file::{McapFile, RecordError, Rotation};
use crate::recording::messages::Encoder;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How often the thread drains the rings: a few ms of records (40 at 10 kHz) per batch.
const DRAIN_PERIOD: Duration = Duration::from_millis(4);
/// At exit, a pending black box is written within this long of the stop (the newest
/// records that fit), so the daemon ends within [`EXIT_TIMEOUT`] of a SIGTERM.
const EXIT_WRITE_BUDGET: Duration = Duration::from_millis(500);
/// What [`Recorder::finish`] waits at exit: the write's budget and the file's close.
pub const EXIT_TIMEOUT: Duration = Duration::from_millis(700);
/// Black-box files kept in their directory (the oldest removed).
pub const BLACK_BOX_FILES: usize = 16;

/// What the recorder does.
#[derive(Clone, Debug, PartialEq)]
pub enum RecorderMode {
    /// `--record DIR`: every tick to rotated files.
    Files(Rotation),
    /// The last `seconds` in memory, written to `dir` on a fault, SIGUSR1 or exit after a
    /// fault.
    BlackBox { seconds: f64, dir: PathBuf },
}

/// How often the lag is fitted.
const LAG_PERIOD: Duration = Duration::from_secs(1);

/// Shared with the loop: what the status reports of the recorder, and the lag estimate
/// (f64 bits; -1 until there is one).
#[derive(Debug)]
pub struct RecorderShared {
    pub write_failures: AtomicU64,
    stop: AtomicBool,
    lag: [AtomicU64; 4],
}

impl Default for RecorderShared {
    fn default() -> Self {
        let none = || AtomicU64::new((-1.0f64).to_bits());
        Self {
            write_failures: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            lag: [none(), none(), none(), AtomicU64::new(0f64.to_bits())],
        }
    }
}

impl RecorderShared {
    /// The newest lag estimate; none until the first, or while the motion says nothing.
    /// Four relaxed loads: a reader may see two fits' halves, each a fit's own value.
    pub fn lag(&self) -> Option<LagEstimate> {
        let g = |i: usize| f64::from_bits(self.lag[i].load(Ordering::Relaxed));
        (g(0) >= 0.0).then(|| LagEstimate {
            lag_s: g(0),
            dead_time_s: g(1),
            time_constant_s: g(2),
            confidence: g(3),
        })
    }

    /// Stores `e`; none is stored as a negative lag, which [`Self::lag`] reads as none.
    fn set_lag(&self, e: Option<LagEstimate>) {
        let v = e.map_or([-1.0, -1.0, -1.0, 0.0], |e| {
            [e.lag_s, e.dead_time_s, e.time_constant_s, e.confidence]
        });
        for (a, x) in self.lag.iter().zip(v) {
            a.store(x.to_bits(), Ordering::Relaxed);
        }
    }
}

/// What the recorder did, at exit.
#[derive(Clone, Debug, Default)]
pub struct RecorderFinal {
    pub ticks_written: u64,
    pub files: Vec<PathBuf>,
    pub black_boxes: Vec<PathBuf>,
}

pub struct Recorder {
    thread: std::thread::JoinHandle<RecorderFinal>,
    shared: Arc<RecorderShared>,
}

impl Recorder {
    /// Starts the thread. `meta`: the run's metadata (configuration, robot, joints);
    /// `rate_hz` sizes the black box.
    pub fn spawn(
        rx: RecordRx,
        mode: RecorderMode,
        meta: BTreeMap<String, String>,
        joint_names: Vec<String>,
        rate_hz: f64,
    ) -> std::io::Result<Self> {
        let shared = Arc::new(RecorderShared::default());
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("servoloop-rec".into())
            .spawn(move || {
                if let Err(e) = crate::sys::rt::normal_thread() {
                    tracing::warn!("recorder thread: {e}");
                }
                Worker::new(rx, mode, meta, &joint_names, rate_hz, s).run()
            })?;
        Ok(Self { thread, shared })
    }

    pub fn shared(&self) -> &Arc<RecorderShared> {
        &self.shared
    }

    /// Asks the thread to drain what is left, close its file (and write a pending black
    /// box), and waits for it at most `timeout`.
    pub fn finish(self, timeout: Duration) -> Option<RecorderFinal> {
        self.shared.stop.store(true, Ordering::Release);
        let deadline = Instant::now() + timeout;
        while !self.thread.is_finished() {
            if Instant::now() >= deadline {
                tracing::warn!(
                    "the recorder did not finish in {timeout:?}: its last file may lack its summary"
                );
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.thread.join().ok()
    }
}

/// Blocks SIGUSR1 on the calling thread, so threads started after it inherit the mask and
/// the signal stays pending for the recorder's `sigtimedwait`.
pub fn block_dump_signal() {
    // SAFETY: a sigset on the stack, filled by sigemptyset/sigaddset; pthread_sigmask on
    // the calling thread.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGUSR1);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
    }
}

/// SIGUSR1 was pending (and is now taken).
fn dump_requested() -> bool {
    // SAFETY: as above; a zero timeout polls.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGUSR1);
        let zero = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        libc::sigtimedwait(&set, std::ptr::null_mut(), &zero) == libc::SIGUSR1
    }
}

/// The run's start as a sortable UTC stamp for file names (`20261224T093000Z`).
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's
/// `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

struct Worker {
    rx: RecordRx,
    /// Records drained while a window was being written, recorded after it.
    backlog: std::collections::VecDeque<(TickRecord, Option<TableRecord>)>,
    /// When the write of a pending black box at exit must end (set once stopping).
    exit_deadline: Option<Instant>,
    mode: RecorderMode,
    meta: BTreeMap<String, String>,
    enc: Encoder,
    shared: Arc<RecorderShared>,
    run_start: String,
    // Files mode.
    file: Option<McapFile>,
    file_index: u32,
    retry_at: Option<Instant>,
    last_error_log: Option<Instant>,
    // Black-box mode.
    window: Option<Window>,
    trigger: Trigger,
    after_ns: u64,
    out: RecorderFinal,
    /// The newest tick's wake-up, for the tables that go with it.
    last_wake_ns: u64,
    dropped: u64,
    lag: crate::daemon::lag::LagEstimator,
    lag_at: Instant,
    /// The robot's joint count.
    dof: usize,
}

impl Worker {
    fn new(
        rx: RecordRx,
        mode: RecorderMode,
        meta: BTreeMap<String, String>,
        joint_names: &[String],
        rate_hz: f64,
        shared: Arc<RecorderShared>,
    ) -> Self {
        let (window, after_ns) = match &mode {
            RecorderMode::BlackBox { seconds, .. } => (
                Some(Window::new((seconds * rate_hz).ceil() as usize)),
                // What followed the fault: a second, or a fifth of a short window.
                (seconds.min(5.0) * 0.2 * 1e9) as u64,
            ),
            RecorderMode::Files(_) => (None, 0),
        };
        Self {
            backlog: std::collections::VecDeque::with_capacity(rx.ticks.buffer().capacity()),
            rx,
            exit_deadline: None,
            mode,
            meta,
            enc: Encoder::new(joint_names),
            shared,
            run_start: utc_stamp(),
            file: None,
            file_index: 0,
            retry_at: None,
            last_error_log: None,
            window,
            trigger: Trigger::default(),
            after_ns,
            out: RecorderFinal::default(),
            last_wake_ns: 0,
            dropped: 0,
            lag: crate::daemon::lag::LagEstimator::new(),
            lag_at: Instant::now(),
            dof: joint_names.len().min(crate::contract::MAX_JOINTS),
        }
    }

    fn run(mut self) -> RecorderFinal {
        loop {
            let stopping = self.shared.stop.load(Ordering::Acquire);
            if stopping && self.exit_deadline.is_none() {
                self.exit_deadline = Some(Instant::now() + EXIT_WRITE_BUDGET);
            }
            while let Ok(r) = self.rx.ticks.pop() {
                let table = if r.present & crate::recording::HAS_OBSTACLES != 0 {
                    take_table(&mut self.rx, r.tick)
                } else {
                    None
                };
                self.record(&r, table.as_ref());
            }
            if dump_requested() {
                self.write_black_box(Reason::Signal);
            }
            if self.lag_at.elapsed() >= LAG_PERIOD {
                self.lag_at = Instant::now();
                self.shared.set_lag(self.lag.estimate());
            }
            // A daemon dropped without `finish` drops the loop's end of the ring: what was
            // pushed is drained above, and the file is closed as at a normal stop.
            if stopping || self.rx.ticks.is_abandoned() {
                break;
            }
            std::thread::sleep(DRAIN_PERIOD);
        }
        if let Some(reason) = self.trigger.take_pending() {
            self.write_black_box(reason);
        }
        if let Some(f) = self.file.take() {
            self.close(f);
        }
        self.out
    }

    fn record(&mut self, r: &TickRecord, table: Option<&TableRecord>) {
        self.last_wake_ns = r.wake_ns;
        self.dropped = r.dropped_before;
        let js = &r.joint_state;
        let dof = self.dof;
        let state = (r.present & crate::recording::HAS_JOINT_STATE != 0)
            .then(|| (js.seq, js.stamp_ns, &js.position[..dof]));
        self.lag.push(state, &r.rates.velocity[..dof]);
        match &self.mode {
            RecorderMode::Files(rot) => {
                let max = rot.file_max_bytes;
                self.write_file(max, r, table);
                // A fault entered: the log says which file holds it.
                if let Some(reason) = self.trigger.observe(r, 0) {
                    self.write_black_box(reason);
                }
            }
            RecorderMode::BlackBox { .. } => {
                if let Some(w) = &mut self.window {
                    w.push(r);
                    if let Some(t) = table {
                        w.push_table(t);
                    }
                }
                if let Some(reason) = self.trigger.observe(r, self.after_ns) {
                    self.write_black_box(reason);
                }
            }
        }
    }

    fn end_meta(&self) -> BTreeMap<String, String> {
        BTreeMap::from([("records_dropped".to_string(), self.dropped.to_string())])
    }

    fn close(&mut self, f: McapFile) {
        let end = self.end_meta();
        match f.finish(&end) {
            Ok(p) => self.out.files.push(p),
            Err(e) => self.failed(&e),
        }
    }

    fn failed(&mut self, e: &RecordError) {
        self.shared.write_failures.fetch_add(1, Ordering::Relaxed);
        let now = Instant::now();
        if self
            .last_error_log
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(10))
        {
            self.last_error_log = Some(now);
            tracing::warn!("recording: {e} (counted in the status; retried with a new file)");
        }
    }

    /// Writes `r` to the current file (opening the next one first when there is none),
    /// and closes the file once it holds `file_max_bytes`.
    fn write_file(&mut self, file_max_bytes: u64, r: &TickRecord, table: Option<&TableRecord>) {
        if self.file.is_none() {
            if self.retry_at.is_some_and(|t| Instant::now() < t) {
                return;
            }
            let RecorderMode::Files(rot) = &self.mode else {
                return;
            };
            let rot = rot.clone();
            match self.open_next(&rot, r.tick) {
                Ok(f) => {
                    tracing::info!(file = %f.path().display(), "recording");
                    self.file = Some(f);
                    self.retry_at = None;
                }
                Err(e) => {
                    self.failed(&e);
                    self.retry_at = Some(Instant::now() + Duration::from_secs(1));
                    return;
                }
            }
        }
        let Some(f) = &mut self.file else { return };
        let mut result = Ok(());
        if let Some(t) = table {
            result = f.write_table(&mut self.enc, t, r.wake_ns);
        }
        let result = result.and_then(|()| f.write_tick(&mut self.enc, r));
        self.out.ticks_written += u64::from(result.is_ok());
        let full = f.bytes() >= file_max_bytes;
        if let Err(e) = result {
            if let Some(f) = self.file.take() {
                f.discard_if_tickless();
            }
            self.failed(&e);
            self.retry_at = Some(Instant::now() + Duration::from_secs(1));
        } else if full && let Some(f) = self.file.take() {
            self.close(f);
        }
    }

    fn open_next(&mut self, rot: &Rotation, first_tick: u64) -> Result<McapFile, RecordError> {
        let io = |source| RecordError::Io {
            path: rot.dir.display().to_string(),
            source,
        };
        std::fs::create_dir_all(&rot.dir).map_err(io)?;
        for gone in rot.make_room().map_err(io)? {
            tracing::info!(file = %gone.display(), "removed the oldest recording (--record-max-bytes)");
        }
        self.file_index += 1;
        let path = rot.next_name(&self.run_start, self.file_index);
        let mut meta = self.meta.clone();
        meta.insert("kind".into(), "recording".into());
        meta.insert("file_index".into(), self.file_index.to_string());
        meta.insert("first_tick".into(), first_tick.to_string());
        McapFile::create(&path, &meta)
    }

    fn write_black_box(&mut self, reason: Reason) {
        let RecorderMode::BlackBox { dir, .. } = &self.mode else {
            // Recording to files: everything is on disk already; say where.
            if let Some(f) = &self.file {
                tracing::warn!(file = %f.path().display(), "{}: in the recording", reason.describe());
            }
            return;
        };
        let dir = dir.clone();
        let Some(window) = self.window.take() else { return };
        if window.is_empty() {
            self.window = Some(window);
            return;
        }
        let written = self.dump(&window, &dir, reason);
        match written {
            Ok(d) => {
                tracing::warn!(
                    file = %d.path.display(),
                    ticks = d.written,
                    left_out = d.left_out,
                    cut = d.cut,
                    "black box written: {}",
                    reason.describe()
                );
                self.out.black_boxes.push(d.path);
            }
            Err(e) => self.failed(&e),
        }
        self.window = Some(window);
        // What the loop pushed meanwhile, in order, as if it had come after the write.
        while let Some((r, t)) = self.backlog.pop_front() {
            self.record(&r, t.as_ref());
        }
    }

    /// Writes `window` into a new file in `dir`: all of it, or at exit the newest records
    /// that fit before the deadline; the rings drained into the backlog meanwhile.
    fn dump(
        &mut self,
        window: &Window,
        dir: &std::path::Path,
        reason: Reason,
    ) -> Result<Dumped, RecordError> {
        trusted_dir(dir)?;
        let prefix = format!("{}blackbox-", self.meta.get("robot").map_or("", |s| s.as_str()));
        let existing =
            crate::recording::file::recordings(dir, &prefix).map_err(|source| RecordError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        for (p, _) in existing
            .iter()
            .take((existing.len() + 1).saturating_sub(BLACK_BOX_FILES))
        {
            let _ = std::fs::remove_file(p);
        }
        let deadline = self.exit_deadline;
        let start = match deadline {
            Some(d) => {
                let rate = dump::measured_rate(window, &mut self.enc, &self.meta);
                let budget = d.saturating_duration_since(Instant::now()).as_secs_f64();
                dump::first_that_fits(window.len(), budget, rate)
            }
            None => 0,
        };
        let first = window.iter().nth(start).map_or(0, |r| r.tick);
        let mut meta = self.meta.clone();
        meta.insert("kind".into(), "black_box".into());
        meta.insert("reason".into(), reason.describe());
        meta.insert("first_tick".into(), first.to_string());
        let mut f = dump::create(
            dir,
            &prefix,
            &utc_stamp(),
            first,
            self.out.black_boxes.len(),
            &meta,
        )?;
        let (rx, backlog) = (&mut self.rx, &mut self.backlog);
        let mut drain = || {
            while let Ok(r) = rx.ticks.pop() {
                let table = (r.present & crate::recording::HAS_OBSTACLES != 0)
                    .then(|| take_table(rx, r.tick))
                    .flatten();
                backlog.push_back((r, table));
            }
        };
        let written = match dump::write_from(&mut f, window, start, &mut self.enc, deadline, &mut drain) {
            Ok(n) => n,
            Err(e) => {
                f.discard_if_tickless();
                return Err(e);
            }
        };
        let (left_out, cut) = (start, window.len() - start - written);
        let mut end = self.end_meta();
        end.insert("ticks_left_out".into(), left_out.to_string());
        end.insert("ticks_cut".into(), cut.to_string());
        let path = f.finish(&end)?;
        Ok(Dumped {
            path,
            written,
            left_out,
            cut,
        })
    }
}

/// `dir` created if missing and checked by `sys::files::trusted_dir`: a directory another
/// user made or can write into is not written into (counted as a failed write).
fn trusted_dir(dir: &std::path::Path) -> Result<(), RecordError> {
    crate::sys::files::trusted_dir_created(dir).map_err(|why| RecordError::Io {
        path: dir.display().to_string(),
        source: std::io::Error::new(std::io::ErrorKind::PermissionDenied, why),
    })
}

/// The table pushed with tick `tick` (tables older than it were for ticks whose records
/// were dropped).
fn take_table(rx: &mut RecordRx, tick: u64) -> Option<TableRecord> {
    while let Ok(t) = rx.tables.peek() {
        if t.tick > tick {
            return None;
        }
        let t = rx.tables.pop().ok()?;
        if t.tick == tick {
            return Some(t);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_sort_by_time_in_utc() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_811), (2026, 12, 24));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(utc_stamp().len(), 16);
    }
}
