//! Harness for tests with a real daemon process and real iceoryx2 clients. Every harness
//! has its own iceoryx2 prefix (pid + counter), so tests run in parallel without seeing
//! each other, and removes its shared-memory files when dropped.

use servoloop::contract::{FRAME_BASE, JointJogCommand, JointRates, JointState, ServoStatus, TwistCommand};
use servoloop::ipc::{ClientPorts, Pub, Sub, monotonic_ns, receive_newest, send};
use servoloop::kinematics::JointVec;
use servoloop::tools::child::Child;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

pub fn unique_prefix(tag: &str) -> String {
    format!(
        "slt{}{tag}{}_",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::SeqCst)
    )
}

pub use servoloop::ipc::{count_prefix_files, remove_prefix_files};

/// `servoloop run` on `prefix` with `extra` options (and `--summary-interval 0` unless
/// `extra` sets it: most tests want a quiet log).
pub fn daemon_args(prefix: &str, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = ["run", "--iceoryx-prefix", prefix].map(String::from).to_vec();
    if !extra.contains(&"--summary-interval") {
        args.extend(["--summary-interval".into(), "0".into()]);
    }
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

/// A daemon process, killed when dropped.
pub struct Daemon {
    pub child: Child,
}

impl Daemon {
    pub fn spawn(prefix: &str, extra: &[&str]) -> Self {
        let args = daemon_args(prefix, extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        Self {
            child: super::spawn("daemon", &args),
        }
    }
    pub fn signal(&self, sig: i32) {
        self.child.signal(sig);
    }
    /// Waits for exit; returns the exit code and stderr. Panics after `timeout`.
    pub fn wait(self, timeout: Duration) -> (Option<i32>, String) {
        let out = self.child.wait(timeout);
        assert!(!out.timed_out, "daemon did not exit within {timeout:?}");
        (out.code, out.stderr)
    }
}

/// Client ports for one robot on one prefix, as a controller plus a command source.
pub struct Client {
    pub ports: ClientPorts,
    pub joint_state: Pub<JointState>,
    /// None for a controller-only client (no command publishers: each command service
    /// allows two).
    pub twist: Option<Pub<TwistCommand>>,
    pub jog: Option<Pub<JointJogCommand>>,
    pub rates: Sub<JointRates>,
    pub status: Sub<ServoStatus>,
    pub js_seq: u64,
    pub cmd_seq: u64,
    pub q: JointVec,
    pub dof: u32,
    /// Newest messages seen.
    pub last_rates: Option<JointRates>,
    pub last_status: Option<ServoStatus>,
}

impl Client {
    /// A controller and a command source.
    pub fn new(prefix: &str, node_name: &str) -> Self {
        let mut c = Self::controller(prefix, node_name);
        c.twist = Some(c.ports.twist_publisher().unwrap());
        c.jog = Some(c.ports.jog_publisher().unwrap());
        c
    }

    /// A controller only: joint states out, rates and status in.
    pub fn controller(prefix: &str, node_name: &str) -> Self {
        let ports = ClientPorts::new(node_name, "irb1400", Some(prefix)).expect("client node");
        Self {
            joint_state: ports.joint_state_publisher().unwrap(),
            twist: None,
            jog: None,
            rates: ports.rates_subscriber().unwrap(),
            status: ports.status_subscriber().unwrap(),
            ports,
            js_seq: 0,
            cmd_seq: 0,
            q: JointVec::zeros(),
            dof: 6,
            last_rates: None,
            last_status: None,
        }
    }

    /// Publishes the next joint state and returns its stamp (ns).
    pub fn publish_joint_state(&mut self) -> u64 {
        self.js_seq += 1;
        let mut position = [0.0; 8];
        position[..6].copy_from_slice(&self.q.as_slice()[..6]);
        let stamp_ns = monotonic_ns();
        let js = JointState {
            seq: self.js_seq,
            stamp_ns,
            dof: self.dof,
            reserved: 0,
            position,
            velocity: [0.0; 8],
        };
        send(&self.joint_state, js).unwrap();
        stamp_ns
    }

    pub fn publish_twist(&mut self, frame: u32, linear: [f64; 3], angular: [f64; 3]) -> u64 {
        self.cmd_seq += 1;
        let t = TwistCommand {
            seq: self.cmd_seq,
            stamp_ns: monotonic_ns(),
            frame,
            reserved: 0,
            linear,
            angular,
        };
        send(self.twist.as_ref().expect("a command client"), t).unwrap();
        self.cmd_seq
    }

    pub fn publish_base_twist(&mut self, v: [f64; 6]) -> u64 {
        self.publish_twist(FRAME_BASE, [v[0], v[1], v[2]], [v[3], v[4], v[5]])
    }

    pub fn publish_jog(&mut self, velocity: [f64; 8], dof: u32) -> u64 {
        self.cmd_seq += 1;
        let j = JointJogCommand {
            seq: self.cmd_seq,
            stamp_ns: monotonic_ns(),
            dof,
            reserved: 0,
            velocity,
        };
        send(self.jog.as_ref().expect("a command client"), j).unwrap();
        self.cmd_seq
    }

    pub fn poll(&mut self) {
        if let (Some(r), _) = receive_newest(&self.rates) {
            self.last_rates = Some(r);
        }
        if let (Some(s), _) = receive_newest(&self.status) {
            self.last_status = Some(s);
        }
    }

    /// Publishes the joint state every millisecond (and calls `each` to keep commands
    /// fresh) until `done` holds for the newest rates, or panics after `timeout`.
    pub fn pump_until(
        &mut self,
        timeout: Duration,
        what: &str,
        mut each: impl FnMut(&mut Self),
        mut done: impl FnMut(&JointRates, Option<&ServoStatus>) -> bool,
    ) -> JointRates {
        let start = Instant::now();
        loop {
            self.publish_joint_state();
            each(self);
            self.poll();
            if let Some(r) = self.last_rates
                && done(&r, self.last_status.as_ref())
            {
                return r;
            }
            assert!(
                start.elapsed() < timeout,
                "timed out waiting for {what}; last rates {:?}, last status {:?}",
                self.last_rates,
                self.last_status
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Removes the prefix's files when dropped (after the daemon and client are gone).
pub struct PrefixGuard(pub String);

impl Drop for PrefixGuard {
    fn drop(&mut self) {
        remove_prefix_files(&self.0);
    }
}

/// A daemon with `args` on an iceoryx2 prefix of its own (named after `tag`), and a client
/// at home that has had its first rates: a controller and command source, or with
/// `controller_only` a controller alone. Dropped in reverse: the client, the daemon, then
/// the prefix's files.
pub fn started(tag: &str, args: &[&str], controller_only: bool) -> (PrefixGuard, Daemon, Client) {
    let prefix = unique_prefix(tag);
    let guard = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, args);
    let mut client = if controller_only {
        Client::controller(&prefix, "controller")
    } else {
        Client::new(&prefix, "test-client")
    };
    client.q = super::home();
    // Ready: the daemon answers our joint state.
    client.pump_until(
        Duration::from_secs(10),
        "first rates",
        |_| {},
        |r, _| r.joint_state_seq > 0,
    );
    (guard, daemon, client)
}
