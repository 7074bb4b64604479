//! The remote host of the bridge's tests (feature `zenoh`): a Zenoh session on 127.0.0.1
//! (peer mode, multicast scouting off) listening on a free port, which each bridge connects
//! to with `--connect`; and the helpers both test binaries use (tests/integration's
//! `bridge` module, and tests/bridge_flood.rs, which runs alone).
#![allow(dead_code)] // each binary uses its own part

use crate::common::spawn;
use servoloop::bridge::{key, native::encoding_of, stats_key};
use servoloop::contract::{CONTRACT_VERSION, WirePayload, payload_bytes, payload_from_bytes};
use servoloop::tools::child::Child;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// A TCP port free on 127.0.0.1 now (the OS's pick; a test binds it moments later).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The remote host: a Zenoh session listening on a free loopback port.
pub struct Remote {
    pub session: zenoh::Session,
    pub endpoint: String,
}

impl Remote {
    pub fn new() -> Self {
        Self::listening(true)
    }

    /// A remote host whose session does not stamp its puts (timestamping off, as a
    /// sender may be configured): its samples reach the bridge without a timestamp.
    pub fn unstamped() -> Self {
        Self::listening(false)
    }

    fn listening(timestamps: bool) -> Self {
        let port = free_port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        c.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]"))
            .unwrap();
        c.insert_json5("timestamping/enabled", &timestamps.to_string())
            .unwrap();
        let session = zenoh::open(c).wait().unwrap();
        Self { session, endpoint }
    }

    /// A remote host from a Zenoh configuration of the test's own (a TLS client, say),
    /// timestamps on.
    pub fn with_config(mut c: zenoh::Config, endpoint: String) -> Self {
        c.insert_json5("timestamping/enabled", "true").unwrap();
        let session = zenoh::open(c).wait().unwrap();
        Self { session, endpoint }
    }

    /// Every sample of payload type `T` on `key`, decoded, in arrival order; also checks
    /// that each one carries the contract's encoding and version.
    pub fn collect<T: WirePayload + Send>(
        &self,
        key: String,
    ) -> (zenoh::pubsub::Subscriber<()>, Arc<Mutex<Vec<T>>>) {
        let got: Arc<Mutex<Vec<T>>> = Arc::default();
        let sink = got.clone();
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |s| {
                assert_eq!(*s.encoding(), encoding_of::<T>());
                assert_eq!(
                    s.attachment().map(|a| a.to_bytes().to_vec()),
                    Some(CONTRACT_VERSION.to_le_bytes().to_vec())
                );
                assert!(s.timestamp().is_some(), "the bridge timestamps every sample");
                let v = payload_from_bytes::<T>(&s.payload().to_bytes()).expect("the payload's size");
                sink.lock().unwrap().push(v);
            })
            .wait()
            .unwrap();
        (sub, got)
    }

    /// The bridge's newest counters for `robot`.
    pub fn stats(
        &self,
        robot: &str,
    ) -> (
        zenoh::pubsub::Subscriber<()>,
        Arc<Mutex<Option<serde_json::Value>>>,
    ) {
        let got: Arc<Mutex<Option<serde_json::Value>>> = Arc::default();
        let sink = got.clone();
        let sub = self
            .session
            .declare_subscriber(stats_key(robot))
            .callback(move |s| {
                let text = s.payload().try_to_string().unwrap().to_string();
                *sink.lock().unwrap() = Some(serde_json::from_str(&text).unwrap());
            })
            .wait()
            .unwrap();
        (sub, got)
    }

    /// Sends one command as a remote source does: the contract's bytes, encoding, version
    /// and a Zenoh timestamp (`age`: that much in the past).
    pub fn send<T: WirePayload>(&self, robot: &str, topic: &str, value: &T, age: Duration) {
        let mut ts = self.session.new_timestamp();
        if !age.is_zero() {
            let t = ts.get_time().to_duration().saturating_sub(age);
            ts = zenoh::time::Timestamp::new(t.into(), *ts.get_id());
        }
        self.session
            .put(key(robot, topic), payload_bytes(value).to_vec())
            .encoding(encoding_of::<T>())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .timestamp(ts)
            .wait()
            .unwrap();
    }
}

impl Remote {
    /// Sends one command with the contract's bytes, encoding and version and whatever
    /// timestamp the session gives its puts (none, for [`Remote::unstamped`]).
    pub fn send_as_configured<T: WirePayload>(&self, robot: &str, topic: &str, value: &T) {
        self.session
            .put(key(robot, topic), payload_bytes(value).to_vec())
            .encoding(encoding_of::<T>())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .wait()
            .unwrap();
    }
}

/// A bridge connected to `remote`, its counters published every 0.2 s.
pub fn bridge(prefix: &str, remote: &Remote, extra: &[&str]) -> Child {
    let mut args = vec![
        "bridge",
        "--iceoryx-prefix",
        prefix,
        "--connect",
        &remote.endpoint,
        "--stats-interval",
        "0.2",
    ];
    args.extend_from_slice(extra);
    // The remote is this test's own Zenoh session on 127.0.0.1: a connected peer whose
    // exposure the bridge cannot know, so taking commands through it must say so.
    if extra.contains(&"--accept-commands") {
        args.push("--insecure");
    }
    spawn("bridge", &args)
}

/// Waits up to `timeout` for `f` to hold, polling every 10 ms.
pub fn eventually(timeout: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub fn counter(stats: &Mutex<Option<serde_json::Value>>, name: &str) -> u64 {
    stats
        .lock()
        .unwrap()
        .as_ref()
        .map_or(0, |v| v[name].as_u64().unwrap())
}

/// An example built as a plain binary (scripts/test.sh builds them before the tests).
pub fn example(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(name);
    assert!(
        path.exists(),
        "{} is not built: cargo build --release --features zenoh --examples",
        path.display()
    );
    path
}
