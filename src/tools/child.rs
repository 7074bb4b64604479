//! One way to run this binary as a child process: spawn it with typed arguments
//! (rendered by `cli::argv`), drain both pipes on threads while it runs (a child that
//! writes more than a pipe buffer never blocks), stop it with SIGTERM, and collect its
//! exit status and output. Used by `demo`, `bench` and the integration tests.

use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What a child left behind.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Output {
    /// The exit code; `None` when a signal ended it, or it had to be killed.
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    /// It did not exit within the time given and was killed.
    pub timed_out: bool,
}

impl Output {
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }
}

/// A running child. Dropping it kills it (SIGKILL) and reaps it.
pub struct Child {
    name: String,
    process: std::process::Child,
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<String>>,
}

fn drain(pipe: Option<impl std::io::Read + Send + 'static>) -> Option<JoinHandle<String>> {
    let mut pipe = pipe?;
    Some(std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let _ = pipe.read_to_end(&mut bytes);
        String::from_utf8_lossy(&bytes).into_owned()
    }))
}

impl Child {
    /// Starts `exe args`, named `name` in messages, with `RUST_LOG` as given (or the
    /// caller's, or `warn`), stdin closed and both output pipes drained.
    pub fn spawn(name: &str, exe: &Path, args: &[String], rust_log: Option<&str>) -> std::io::Result<Self> {
        let log = rust_log
            .map(str::to_string)
            .or_else(|| std::env::var("RUST_LOG").ok())
            .unwrap_or_else(|| "warn".into());
        let mut process = Command::new(exe)
            .args(args)
            .env("RUST_LOG", log)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()?;
        Ok(Self {
            name: name.to_string(),
            stdout: drain(process.stdout.take()),
            stderr: drain(process.stderr.take()),
            process,
        })
    }

    /// [`Child::spawn`] of this very executable (`demo` and `bench` start their daemon and
    /// simulator this way; tests name the binary with `Child::spawn`).
    pub fn servoloop(name: &str, args: &[String]) -> std::io::Result<Self> {
        Self::spawn(name, &std::env::current_exe()?, args, None)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn id(&self) -> u32 {
        self.process.id()
    }

    /// Sends `signal` (e.g. `libc::SIGTERM`).
    pub fn signal(&self, signal: i32) {
        // SAFETY: signalling our own, not yet reaped, child.
        unsafe { libc::kill(self.process.id() as i32, signal) };
    }

    /// The exit status if it has exited (without waiting).
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.process.try_wait().ok().flatten()
    }

    /// Waits up to `timeout` for the exit (killing it after that) and collects the output.
    pub fn wait(mut self, timeout: Duration) -> Output {
        let start = Instant::now();
        let mut status = None;
        while start.elapsed() < timeout {
            if let Some(s) = self.exited() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let timed_out = status.is_none();
        if timed_out {
            let _ = self.process.kill();
            status = self.process.wait().ok();
        }
        let join = |h: Option<JoinHandle<String>>| h.and_then(|h| h.join().ok()).unwrap_or_default();
        Output {
            code: if timed_out {
                None
            } else {
                status.and_then(|s| s.code())
            },
            stdout: join(self.stdout.take()),
            stderr: join(self.stderr.take()),
            timed_out,
        }
    }

    /// SIGTERM, then [`Child::wait`].
    pub fn stop(self, timeout: Duration) -> Output {
        self.signal(libc::SIGTERM);
        self.wait(timeout)
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.exited().is_none() {
            let _ = self.process.kill();
            let _ = self.process.wait();
        }
    }
}
