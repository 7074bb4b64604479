//! iceoryx2 plumbing shared by the daemon and every Rust client (the simulator, the
//! benchmark, the examples, the tests): the node configuration with an isolating prefix,
//! the one place the latest-value QoS is defined, and typed port constructors.
//!
//! QoS (contract v1): every publish-subscribe service is created with
//! `history_size(1)`, `subscriber_max_buffer_size(1)`, `enable_safe_overflow(true)`, so a
//! subscriber always holds the newest sample and a late joiner gets the last one. Open
//! with no setters (`open()`), or with exactly these: on open the setters mean "at least",
//! so a client that asks for more than this fails to open.

use crate::contract::{
    EVENT_ID_MAX_VALUE, JointJogCommand, JointRates, JointState, ObstacleTable, PoseCommand, ServoStatus,
    TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_OBSTACLES, TOPIC_POSE_COMMAND,
    TOPIC_STATUS, TOPIC_TWIST_COMMAND, TwistCommand, service_name,
};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;

mod files;

pub type Ipc = ipc::Service;
/// The same services with ports that may move between threads (a mutex inside each port):
/// for ports shared by callback threads. Never on the loop thread.
pub type SharedIpc = ipc_threadsafe::Service;
pub type Pub<T> = Publisher<Ipc, T, ()>;
pub type Sub<T> = Subscriber<Ipc, T, ()>;
/// A latest-value publish-subscribe service (what [`latest_value_service`] opens).
pub type PubSubService<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>;

/// An IPC failure: which step failed and iceoryx2's own word for it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct IpcError {
    pub what: String,
    pub detail: String,
}

fn ipc_err(what: impl Into<String>, e: impl Debug) -> IpcError {
    IpcError {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// The iceoryx2 configuration: defaults (no config-file lookup) plus an optional prefix
/// that isolates one installation, test or demo from every other on the machine.
pub fn iceoryx_config(prefix: Option<&str>) -> Result<Config, IpcError> {
    let mut cfg = Config::default();
    if let Some(p) = prefix {
        cfg.global.prefix = FileName::new(p.as_bytes())
            .map_err(|e| ipc_err(format!("iceoryx2 prefix {p:?} is not a valid file name"), e))?;
    }
    Ok(cfg)
}

/// Validates an iceoryx2 prefix given on the command line: `[A-Za-z0-9._-]{1,64}`.
pub fn validate_prefix(p: &str) -> Result<(), String> {
    if p.is_empty() || p.len() > 64 {
        return Err(format!("must be 1 to 64 characters, got {}", p.len()));
    }
    if let Some(c) = p
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return Err(format!(
            "may only contain A-Z, a-z, 0-9, '.', '_' and '-', found {c:?}"
        ));
    }
    Ok(())
}

/// A node with servoloop's settings: explicit config, no iceoryx2 signal handler (the
/// daemon installs its own so shutdown is testable).
pub fn create_node(name: &str, cfg: &Config) -> Result<Node<Ipc>, IpcError> {
    create_node_of::<Ipc>(name, cfg)
}

/// As [`create_node`], for either service variant.
///
/// Before and after iceoryx2 creates the node, its global management segment is checked
/// and tightened ([`files::secure_global_mgmt`]: iceoryx2 0.10 makes it writable by every
/// user).
pub fn create_node_of<S: Service>(name: &str, cfg: &Config) -> Result<Node<S>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| ipc_err(format!("node name {name:?}"), e))?;
    let unsafe_segment = |detail| IpcError {
        what: "iceoryx2's global management segment".into(),
        detail,
    };
    files::secure_global_mgmt(cfg).map_err(unsafe_segment)?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| {
            let corrupt = matches!(
                e,
                iceoryx2::node::NodeCreationFailure::UnableToGenerateUniqueNodeId
            );
            let mut err = ipc_err("creating the iceoryx2 node", e);
            if corrupt {
                let segment = files::global_mgmt_files(cfg);
                err.detail = format!(
                    "{}; the counter in {segment:?} is corrupt: remove that file while no process \
                     of this prefix runs",
                    err.detail
                );
            }
            err
        })?;
    files::secure_global_mgmt(cfg).map_err(unsafe_segment)?;
    Ok(node)
}

fn name_of(robot: &str, topic: &str) -> Result<ServiceName, IpcError> {
    let n = service_name(robot, topic);
    ServiceName::new(&n).map_err(|e| ipc_err(format!("service name {n:?}"), e))
}

/// Opens or creates a latest-value publish-subscribe service (the QoS lives here only).
///
/// Generic over the service variant: `Ipc` everywhere, except [`SharedIpc`] where a port is
/// used from several threads (the bridge's inbound commands). Both variants share every
/// storage type (files, shared memory, events); they differ only in how a port guards its
/// own state, so their ports connect to each other.
pub fn latest_value_service<T: Debug + Copy + ZeroCopySend + 'static, S: Service>(
    node: &Node<S>,
    robot: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>, IpcError> {
    let name = name_of(robot, topic)?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| {
            // SAFETY: reading the type name is harmless (see `contract::type_layout`).
            let type_name = unsafe { <T as ZeroCopySend>::type_name() };
            ipc_err(
                format!(
                    "opening service {} with payload type {type_name:?} ({} bytes, align {}); the \
                     contract's types are listed by `servoloop contract`",
                    service_name(robot, topic),
                    std::mem::size_of::<T>(),
                    std::mem::align_of::<T>()
                ),
                e,
            )
        })
}

/// Opens or creates the event service paired with a publish-subscribe service.
pub fn event_service(
    node: &Node<Ipc>,
    robot: &str,
    topic: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, IpcError> {
    let name = name_of(robot, topic)?;
    node.service_builder(&name)
        .event()
        .event_id_max_value(EVENT_ID_MAX_VALUE)
        .open_or_create()
        .map_err(|e| ipc_err(format!("opening event service {}", service_name(robot, topic)), e))
}

pub fn publisher<T: Debug + Copy + ZeroCopySend + 'static, S: Service>(
    node: &Node<S>,
    robot: &str,
    topic: &str,
) -> Result<Publisher<S, T, ()>, IpcError> {
    latest_value_service::<T, S>(node, robot, topic)?
        .publisher_builder()
        .create()
        .map_err(|e| {
            ipc_err(
                format!("creating a publisher on {}", service_name(robot, topic)),
                e,
            )
        })
}

pub fn subscriber<T: Debug + Copy + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    robot: &str,
    topic: &str,
) -> Result<Sub<T>, IpcError> {
    latest_value_service::<T, Ipc>(node, robot, topic)?
        .subscriber_builder()
        .create()
        .map_err(|e| {
            ipc_err(
                format!("creating a subscriber on {}", service_name(robot, topic)),
                e,
            )
        })
}

pub fn notifier(node: &Node<Ipc>, robot: &str, topic: &str) -> Result<Notifier<Ipc>, IpcError> {
    event_service(node, robot, topic)?
        .notifier_builder()
        .create()
        .map_err(|e| {
            ipc_err(
                format!("creating a notifier on {}", service_name(robot, topic)),
                e,
            )
        })
}

pub fn listener(node: &Node<Ipc>, robot: &str, topic: &str) -> Result<Listener<Ipc>, IpcError> {
    event_service(node, robot, topic)?
        .listener_builder()
        .create()
        .map_err(|e| {
            ipc_err(
                format!("creating a listener on {}", service_name(robot, topic)),
                e,
            )
        })
}

/// Publishes one sample by copy. (iceoryx2 0.10 allocates 48 bytes per loan; see
/// docs/realtime.md.)
pub fn send<T: Debug + Copy + ZeroCopySend + 'static, S: Service>(
    p: &Publisher<S, T, ()>,
    value: T,
) -> Result<(), IpcError> {
    let sample = p.loan_uninit().map_err(|e| ipc_err("loaning a sample", e))?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| ipc_err("sending a sample", e))?;
    Ok(())
}

/// Drains a subscriber, keeping the newest sample. A receive error ends the drain and is
/// returned, with whatever newest sample was already read.
pub fn receive_newest<T: Debug + Copy + ZeroCopySend + 'static>(
    s: &Sub<T>,
) -> (Option<T>, Result<(), IpcError>) {
    let mut newest = None;
    loop {
        match s.receive() {
            Ok(Some(sample)) => newest = Some(*sample.payload()),
            Ok(None) => return (newest, Ok(())),
            Err(e) => return (newest, Err(ipc_err("receiving", e))),
        }
    }
}

/// Drains a subscriber, calling `f(publisher id, payload)` for every sample, oldest first
/// per publisher (with the latest-value QoS: at most one sample per publisher). Returns how
/// many there were, or the receive error that ended the drain (after the samples before
/// it were passed to `f`). The publisher id is iceoryx2's `UniquePublisherId::value()`.
pub fn receive_each<T: Debug + Copy + ZeroCopySend + 'static>(
    s: &Sub<T>,
    mut f: impl FnMut(u128, &T),
) -> Result<usize, IpcError> {
    let mut n = 0;
    loop {
        match s.receive() {
            Ok(Some(sample)) => {
                n += 1;
                f(sample.header().publisher_id().value(), sample.payload());
            }
            Ok(None) => return Ok(n),
            Err(e) => return Err(ipc_err("receiving", e)),
        }
    }
}

/// Whether the publisher `id` (`UniquePublisherId::value()`) is still registered with
/// `service`: false once it was dropped, or its process was cleaned up after dying.
/// Iterates the service's publisher table in shared memory; allocation-free.
pub fn publisher_connected<T: Debug + Copy + ZeroCopySend + 'static>(
    service: &PubSubService<T>,
    id: u128,
) -> bool {
    use iceoryx2::service::port_factory::PortFactory as _;
    let mut found = false;
    service.dynamic_config().list_publishers(|p| {
        found = p.publisher_id.value() == id;
        if found {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    found
}

/// The client side of the contract for one robot: what a controller co-process or a
/// command source opens. Each port is created on demand by the constructors below.
pub struct ClientPorts {
    pub node: Node<Ipc>,
    pub robot: String,
}

impl ClientPorts {
    pub fn new(node_name: &str, robot: &str, prefix: Option<&str>) -> Result<Self, IpcError> {
        let cfg = iceoryx_config(prefix)?;
        let node = create_node(node_name, &cfg)?;
        Ok(Self {
            node,
            robot: robot.to_string(),
        })
    }
    pub fn joint_state_publisher(&self) -> Result<Pub<JointState>, IpcError> {
        publisher(&self.node, &self.robot, TOPIC_JOINT_STATE)
    }
    pub fn twist_publisher(&self) -> Result<Pub<TwistCommand>, IpcError> {
        publisher(&self.node, &self.robot, TOPIC_TWIST_COMMAND)
    }
    pub fn jog_publisher(&self) -> Result<Pub<JointJogCommand>, IpcError> {
        publisher(&self.node, &self.robot, TOPIC_JOG_COMMAND)
    }
    pub fn pose_publisher(&self) -> Result<Pub<PoseCommand>, IpcError> {
        publisher(&self.node, &self.robot, TOPIC_POSE_COMMAND)
    }
    pub fn obstacles_publisher(&self) -> Result<Pub<ObstacleTable>, IpcError> {
        publisher(&self.node, &self.robot, TOPIC_OBSTACLES)
    }
    pub fn joint_state_subscriber(&self) -> Result<Sub<JointState>, IpcError> {
        subscriber(&self.node, &self.robot, TOPIC_JOINT_STATE)
    }
    pub fn rates_subscriber(&self) -> Result<Sub<JointRates>, IpcError> {
        subscriber(&self.node, &self.robot, TOPIC_JOINT_RATES)
    }
    pub fn status_subscriber(&self) -> Result<Sub<ServoStatus>, IpcError> {
        subscriber(&self.node, &self.robot, TOPIC_STATUS)
    }
    pub fn joint_state_notifier(&self) -> Result<Notifier<Ipc>, IpcError> {
        notifier(&self.node, &self.robot, TOPIC_JOINT_STATE)
    }
    pub fn rates_listener(&self) -> Result<Listener<Ipc>, IpcError> {
        listener(&self.node, &self.robot, TOPIC_JOINT_RATES)
    }
    /// A controller's wait for the rates that answer its joint states (see [`AnswerWait`]).
    pub fn answer_wait(&self, spin: std::time::Duration) -> Result<AnswerWait, IpcError> {
        Ok(AnswerWait {
            rates: self.rates_subscriber()?,
            event: self.rates_listener()?,
            spin_ns: spin.as_nanos() as u64,
        })
    }
}

/// Blocks until `listener` has an event or `timeout_ns` passes, then consumes its events;
/// true if there was one. Precise to the timer's resolution: iceoryx2 0.10's own
/// `timed_wait` times out through `SO_RCVTIMEO`, in whole scheduler ticks (on a kernel with
/// CONFIG_HZ=250: any timeout under 8 ms lasts 8 ms), so this waits on the listener's
/// socket with `ppoll` instead, whose timeout is a high-resolution timer.
pub fn wait_event(listener: &Listener<Ipc>, timeout_ns: u64) -> bool {
    wait_events(&[listener], timeout_ns)
}

/// [`wait_event`] on several listeners at once (one `ppoll` over their descriptors): true
/// if any had an event; every one's events are consumed. Only the first 16 are polled
/// (a wait on more ends at the timeout or an event of those).
pub fn wait_events(listeners: &[&Listener<Ipc>], timeout_ns: u64) -> bool {
    use iceoryx2::prelude::FileDescriptorBased as _;
    // At most a handful (one per robot a bridge serves): on the stack, no allocation, so
    // the daemon's single-listener wait stays allocation-free.
    const MAX: usize = 16;
    let n = listeners.len().min(MAX);
    let mut fds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; MAX];
    for (pfd, l) in fds.iter_mut().zip(listeners) {
        // SAFETY: the descriptor stays owned by the listener, which outlives this call; it
        // is only polled, never closed or read here.
        pfd.fd = unsafe { l.file_descriptor().native_handle() };
    }
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: pollfds and a timespec we own, no signal mask.
    let ready = unsafe { libc::ppoll(fds.as_mut_ptr(), n as libc::nfds_t, &ts, std::ptr::null()) } > 0;
    let mut any = false;
    for l in listeners {
        let _ = l.try_wait(|_| any = true);
    }
    ready || any
}

/// Blocks on `listener`'s event until a notification or until `timer` fires, with no
/// timeout of its own (see [`CycleTimer`](crate::sys::clock::CycleTimer) for why); true if
/// there was an event. The listener's events are consumed; the timer's expiry is not (it
/// stays readable until re-armed). An unarmed or expired timer: no blocking.
pub fn wait_event_or_timer(listener: &Listener<Ipc>, timer: &crate::sys::clock::CycleTimer) -> bool {
    use iceoryx2::prelude::FileDescriptorBased as _;
    let mut ready = false;
    if timer.at_ns() != 0 && !timer.expired() {
        let mut fds = [
            libc::pollfd {
                // SAFETY: the descriptor stays owned by the listener, which outlives this
                // call; it is only polled here.
                fd: unsafe { listener.file_descriptor().native_handle() },
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: timer.raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: two pollfds we own, no timeout, no signal mask.
        unsafe { libc::ppoll(fds.as_mut_ptr(), 2, std::ptr::null(), std::ptr::null()) };
        ready = fds[0].revents & libc::POLLIN != 0;
    }
    let mut any = false;
    let _ = listener.try_wait(|_| any = true);
    ready || any
}

/// Busy-polls `sub` until it has a sample or `until_ns` (CLOCK_MONOTONIC) passes; true if
/// a sample is there. The fast half of a spin-then-block wait.
pub fn spin_until_ready<T: Debug + Copy + ZeroCopySend + 'static>(sub: &Sub<T>, until_ns: u64) -> bool {
    loop {
        if sub.has_samples().unwrap_or(false) {
            return true;
        }
        if monotonic_ns() >= until_ns {
            return false;
        }
        std::hint::spin_loop();
    }
}

/// The controller side's "wait for the rates that answer my joint state": busy-polls the
/// rates buffer for up to `spin` (one core busy meanwhile: the CPU cost is that spin per
/// cycle, at most), then blocks on the `joint_rates` event (no CPU) until the timeout.
/// Spinning skips the event wake-up of the return leg (tens of microseconds on a VM);
/// `spin` zero is a plain event wait. See docs/ipc-contract.md, "Waiting for the answer".
pub struct AnswerWait {
    rates: Sub<JointRates>,
    event: Listener<Ipc>,
    spin_ns: u64,
}

impl AnswerWait {
    /// The newest JointRates once one answers joint state `seq` or a later one
    /// (`joint_state_seq >= seq`), or `None` at the timeout. Older answers are consumed.
    pub fn wait_for(&mut self, seq: u64, timeout: std::time::Duration) -> Option<JointRates> {
        let start = monotonic_ns();
        let end = start.saturating_add(timeout.as_nanos() as u64);
        let spin_end = start.saturating_add(self.spin_ns).min(end);
        loop {
            let now = monotonic_ns();
            let ready = if now < spin_end {
                spin_until_ready(&self.rates, spin_end)
            } else {
                wait_event(&self.event, end.saturating_sub(now).max(1));
                true
            };
            if ready
                && let (Some(r), _) = receive_newest(&self.rates)
                && r.joint_state_seq >= seq
            {
                return Some(r);
            }
            if monotonic_ns() >= end {
                return None;
            }
        }
    }

    /// As [`wait_for`](Self::wait_for), but ending when `timer` fires instead of at a
    /// timeout (`None` then): after the spin, the block on the event sets no timer of its
    /// own, which on a VM saves two reprograms of the timer hardware per answer (see
    /// [`CycleTimer`](crate::sys::clock::CycleTimer)). For a controller with a cycle: arm
    /// the timer once per cycle, ahead of time, for when it stops waiting.
    pub fn wait_for_until(&mut self, seq: u64, timer: &crate::sys::clock::CycleTimer) -> Option<JointRates> {
        let spin_end = monotonic_ns().saturating_add(self.spin_ns).min(timer.at_ns());
        let mut ready = spin_until_ready(&self.rates, spin_end);
        loop {
            if ready
                && let (Some(r), _) = receive_newest(&self.rates)
                && r.joint_state_seq >= seq
            {
                return Some(r);
            }
            if timer.at_ns() == 0 || timer.expired() {
                return None;
            }
            ready = wait_event_or_timer(&self.event, timer) || self.rates.has_samples().unwrap_or(false);
        }
    }
}

pub use crate::sys::clock::monotonic_ns;
pub use files::{count_prefix_files, global_mgmt_files, remove_prefix_files, root_path};
