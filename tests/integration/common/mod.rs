//! Shared test helpers: a seeded RNG (tests must be reproducible), configurations, and
//! (in `ipc`) the real-daemon harness.

pub mod ipc;

use servoloop::config::Config;
use servoloop::kinematics::{JointVec, MAX_DOF, joint_vec};
use std::process::Command;

/// SplitMix64: tiny, seeded, good enough to sample configurations.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }
    /// A configuration inside the robot's joint ranges.
    pub fn joints_in_range(&mut self, config: &Config) -> JointVec {
        let l = &config.robot().limits;
        let mut q = JointVec::zeros();
        for i in 0..config.robot().dof() {
            q[i] = self.uniform(l.lower[i], l.upper[i]);
        }
        q
    }
    /// Any angles in [-pi, pi) for the first `n` joints.
    pub fn angles(&mut self, n: usize) -> JointVec {
        let mut q = JointVec::zeros();
        for x in q.iter_mut().take(n.min(MAX_DOF)) {
            *x = self.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        }
        q
    }
    pub fn vec6(&mut self, scale: f64) -> nalgebra::Vector6<f64> {
        nalgebra::Vector6::from_fn(|_, _| self.uniform(-scale, scale))
    }
}

pub fn irb1400() -> Config {
    Config::default_irb1400()
}

/// The default text with `from` replaced by `to` (exactly once: the test must not pass on
/// a stale pattern).
pub fn default_toml_with(from: &str, to: &str) -> String {
    let text = servoloop::config::DEFAULT_CONFIG_TOML;
    assert_eq!(
        text.matches(from).count(),
        1,
        "pattern {from:?} must occur once in the default config"
    );
    text.replacen(from, to, 1)
}

/// A joint-state message of the first `n` joints of `q` (the rest zero, no velocities).
pub fn joint_state(seq: u64, stamp_ns: u64, q: &JointVec, n: usize) -> servoloop::contract::JointState {
    let mut position = [0.0; 8];
    position[..n].copy_from_slice(&q.as_slice()[..n]);
    servoloop::contract::JointState {
        seq,
        stamp_ns,
        dof: n as u32,
        reserved: 0,
        position,
        velocity: [0.0; 8],
    }
}

/// A configuration away from every singularity and limit, used as the start of many tests.
pub fn home() -> JointVec {
    joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2])
}

/// The binary under test, for one-shot runs (`.output()` drains both pipes).
pub fn servoloop() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_servoloop"));
    c.env("RUST_LOG", "warn");
    c
}

/// The binary under test as a long-running child (pipes drained, killed on drop).
pub fn spawn(name: &str, args: &[&str]) -> servoloop::tools::child::Child {
    let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    servoloop::tools::child::Child::spawn(
        name,
        std::path::Path::new(env!("CARGO_BIN_EXE_servoloop")),
        &args,
        Some("warn"),
    )
    .unwrap_or_else(|e| panic!("spawning servoloop {name}: {e}"))
}

/// The shipped robots as URDF models (config/robots/NAME.toml), beside the default.
pub const SHIPPED: [&str; 4] = ["ur5e", "panda", "iiwa14", "irb1400"];

/// A shipped robot's configuration, loaded from the repository's file.
pub fn shipped(name: &str) -> Config {
    shipped_with(name, &servoloop::config::Overrides::default())
}

pub fn shipped_with(name: &str, overrides: &servoloop::config::Overrides) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("config/robots/{name}.toml"));
    Config::load(&servoloop::config::ConfigSource::toml(path), overrides)
        .unwrap_or_else(|e| panic!("config/robots/{name}.toml: {e}"))
}

/// A shipped robot with its TOML text edited (`from` replaced by `to`, exactly once), in
/// a temporary copy beside the URDF.
pub fn shipped_toml_with(name: &str, from: &str, to: &str) -> Config {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots");
    let text = std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap();
    assert_eq!(
        text.matches(from).count(),
        1,
        "pattern {from:?} must occur once in {name}.toml"
    );
    let edited = text.replacen(from, to, 1);
    let tmp = std::env::temp_dir().join(format!("servoloop-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let urdf = dir.join(format!("{name}.urdf"));
    let edited = edited.replace(
        &format!("urdf = \"{name}.urdf\""),
        &format!("urdf = {:?}", urdf.display().to_string()),
    );
    // One file per call: tests run in parallel, and two with the same edit must not
    // write, read and remove each other's copy.
    static CALLS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let path = tmp.join(format!("{name}-{call}.toml"));
    std::fs::write(&path, edited).unwrap();
    let c = Config::load(
        &servoloop::config::ConfigSource::toml(&path),
        &servoloop::config::Overrides::default(),
    );
    let _ = std::fs::remove_file(&path);
    c.unwrap_or_else(|e| panic!("{name}.toml edited: {e}"))
}

/// Angular velocity from a (numerically almost) skew-symmetric matrix, `[w]x -> w`.
pub fn vee(m: &nalgebra::Matrix3<f64>) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

/// A directory of its own under the system's temporary directory, removed when dropped.
pub struct TempDir(pub std::path::PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let d = std::env::temp_dir().join(format!("servoloop-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A UDP port free on loopback now (bound, read, released).
#[cfg(any(feature = "egm", feature = "rsi"))]
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child that succeeded: its last stdout line as JSON (the tools' counts at exit).
#[cfg(any(feature = "egm", feature = "rsi"))]
pub fn json_line(out: &servoloop::tools::child::Output) -> serde_json::Value {
    assert!(out.success(), "{}", out.stderr);
    let line = out.stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {:?}", out.stdout))
}

/// `servoloop check` on the default configuration with `extra` TOML appended: its exit
/// code and stderr (a bad table exits 2 naming the file and the key).
#[cfg(any(feature = "egm", feature = "rsi"))]
pub fn check_with(extra: &str) -> (Option<i32>, String) {
    let dir = std::env::temp_dir().join(format!("slcfg{}_{}", std::process::id(), ipc::unique_prefix("c")));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.toml");
    std::fs::write(
        &file,
        format!("{}\n{extra}", servoloop::config::DEFAULT_CONFIG_TOML),
    )
    .unwrap();
    let out = servoloop()
        .args(["--config", file.to_str().unwrap(), "check"])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Held by every test that runs a robot interface at SCHED_FIFO (adapter, emulator,
/// `bench --interface`): two of them at once on two CPUs would preempt each other's
/// real-time children and count the other's load as late replies.
#[cfg(any(feature = "egm", feature = "rsi"))]
pub fn interface_timing() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A tool's refusal: exit 2, and each of `needles` in its stderr.
pub fn assert_refused(code: Option<i32>, stderr: &str, needles: &[&str]) {
    assert_eq!(code, Some(2), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{n:?} not in: {stderr}");
    }
}
