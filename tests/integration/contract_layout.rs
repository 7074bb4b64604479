//! The IPC contract is public API: these numbers are the ones in docs/ipc-contract.md.
//! A change here is a breaking change for every client in every language.

use servoloop::contract::*;
use std::mem::{align_of, offset_of, size_of};

#[test]
fn joint_state_has_its_documented_size_and_offsets() {
    assert_eq!((size_of::<JointState>(), align_of::<JointState>()), (152, 8));
    assert_eq!(offset_of!(JointState, seq), 0);
    assert_eq!(offset_of!(JointState, stamp_ns), 8);
    assert_eq!(offset_of!(JointState, dof), 16);
    assert_eq!(offset_of!(JointState, reserved), 20);
    assert_eq!(offset_of!(JointState, position), 24);
    assert_eq!(offset_of!(JointState, velocity), 88);
}

#[test]
fn twist_command_has_its_documented_size_and_offsets() {
    assert_eq!((size_of::<TwistCommand>(), align_of::<TwistCommand>()), (72, 8));
    assert_eq!(offset_of!(TwistCommand, seq), 0);
    assert_eq!(offset_of!(TwistCommand, stamp_ns), 8);
    assert_eq!(offset_of!(TwistCommand, frame), 16);
    assert_eq!(offset_of!(TwistCommand, reserved), 20);
    assert_eq!(offset_of!(TwistCommand, linear), 24);
    assert_eq!(offset_of!(TwistCommand, angular), 48);
}

#[test]
fn joint_jog_command_has_its_documented_size_and_offsets() {
    assert_eq!(
        (size_of::<JointJogCommand>(), align_of::<JointJogCommand>()),
        (88, 8)
    );
    assert_eq!(offset_of!(JointJogCommand, seq), 0);
    assert_eq!(offset_of!(JointJogCommand, stamp_ns), 8);
    assert_eq!(offset_of!(JointJogCommand, dof), 16);
    assert_eq!(offset_of!(JointJogCommand, reserved), 20);
    assert_eq!(offset_of!(JointJogCommand, velocity), 24);
}

/// Contract version 4: the table, byte by byte.
#[test]
fn pose_command_has_its_documented_size_and_offsets() {
    assert_eq!((size_of::<PoseCommand>(), align_of::<PoseCommand>()), (80, 8));
    assert_eq!(offset_of!(PoseCommand, seq), 0);
    assert_eq!(offset_of!(PoseCommand, stamp_ns), 8);
    assert_eq!(offset_of!(PoseCommand, frame), 16);
    assert_eq!(offset_of!(PoseCommand, reserved), 20);
    assert_eq!(offset_of!(PoseCommand, position), 24);
    assert_eq!(offset_of!(PoseCommand, orientation), 48);
    assert_eq!(POSE_FRAME_BASE, 0);
    assert_eq!(CONTRACT_VERSION, 10);
}

#[test]
fn pair_kinds_and_the_no_pair_distance_have_their_wire_values() {
    use servoloop::contract::{MIN_DISTANCE_NONE, PairKind};
    let kinds = [
        PairKind::None,
        PairKind::SelfCollision,
        PairKind::Obstacle,
        PairKind::Workspace,
        PairKind::DynamicObstacle,
    ]
    .map(|k| k as u32);
    assert_eq!(kinds, [0, 1, 2, 3, 4]);
    assert_eq!(MIN_DISTANCE_NONE, 1.0e9);
    assert_eq!(StatusCode::CollisionLimited.flag(), 1 << 11);
    assert_eq!(StatusCode::CollisionLimited.name(), "COLLISION_LIMITED");
}

#[test]
fn joint_rates_has_its_documented_size_and_offsets() {
    assert_eq!((size_of::<JointRates>(), align_of::<JointRates>()), (144, 8));
    let offsets = [
        offset_of!(JointRates, seq),
        offset_of!(JointRates, stamp_ns),
        offset_of!(JointRates, joint_state_seq),
        offset_of!(JointRates, joint_state_stamp_ns),
        offset_of!(JointRates, command_seq),
        offset_of!(JointRates, dof),
        offset_of!(JointRates, status),
        offset_of!(JointRates, flags),
        offset_of!(JointRates, reserved),
        offset_of!(JointRates, velocity),
        offset_of!(JointRates, sigma_min),
        offset_of!(JointRates, damping),
        offset_of!(JointRates, scale),
    ];
    assert_eq!(offsets, [0, 8, 16, 24, 32, 40, 44, 48, 52, 56, 120, 128, 136]);
}

#[test]
fn servo_status_has_its_documented_size_and_offsets() {
    assert_eq!(
        (size_of::<LatencySummary>(), align_of::<LatencySummary>()),
        (40, 8)
    );
    assert_eq!((size_of::<ServoStatus>(), align_of::<ServoStatus>()), (704, 8));
    let offsets = [
        offset_of!(ServoStatus, seq),
        offset_of!(ServoStatus, stamp_ns),
        offset_of!(ServoStatus, contract_version),
        offset_of!(ServoStatus, status),
        offset_of!(ServoStatus, flags),
        offset_of!(ServoStatus, dof),
        offset_of!(ServoStatus, mode),
        offset_of!(ServoStatus, last_reject_reason),
        offset_of!(ServoStatus, last_reject_channel),
        offset_of!(ServoStatus, reserved),
        offset_of!(ServoStatus, rate_hz),
        offset_of!(ServoStatus, ticks),
        offset_of!(ServoStatus, missed_periods),
        offset_of!(ServoStatus, rejected_joint_state),
        offset_of!(ServoStatus, rejected_twist),
        offset_of!(ServoStatus, rejected_jog),
        offset_of!(ServoStatus, status_changes),
        offset_of!(ServoStatus, publisher_restarts),
        offset_of!(ServoStatus, last_joint_state_seq),
        offset_of!(ServoStatus, last_command_seq),
        offset_of!(ServoStatus, sigma_min),
        offset_of!(ServoStatus, damping),
        offset_of!(ServoStatus, scale),
        offset_of!(ServoStatus, latency),
        offset_of!(ServoStatus, rejected_foreign_source),
        offset_of!(ServoStatus, source_takeovers),
        offset_of!(ServoStatus, send_failures),
        offset_of!(ServoStatus, notify_failures),
        offset_of!(ServoStatus, receive_failures),
        offset_of!(ServoStatus, joint_state_period),
        offset_of!(ServoStatus, clock_drift_ppm),
        offset_of!(ServoStatus, arrivals_on_time),
        offset_of!(ServoStatus, arrivals_early),
        offset_of!(ServoStatus, arrivals_late),
        offset_of!(ServoStatus, phase_lock),
        offset_of!(ServoStatus, reserved2),
        offset_of!(ServoStatus, rejected_pose),
        offset_of!(ServoStatus, hard_stops),
        offset_of!(ServoStatus, pose_error_linear),
        offset_of!(ServoStatus, pose_error_angular),
        offset_of!(ServoStatus, histogram_write_failures),
        offset_of!(ServoStatus, coalesced_ticks),
        offset_of!(ServoStatus, solve_failures),
        offset_of!(ServoStatus, min_distance),
        offset_of!(ServoStatus, min_pair_kind),
        offset_of!(ServoStatus, min_pair_body),
        offset_of!(ServoStatus, min_pair_other),
        offset_of!(ServoStatus, reserved3),
        offset_of!(ServoStatus, collision_limited_ticks),
        offset_of!(ServoStatus, tool_speed_limited_ticks),
        offset_of!(ServoStatus, obstacle_tables),
        offset_of!(ServoStatus, rejected_obstacles),
        offset_of!(ServoStatus, obstacle_table_seq),
        offset_of!(ServoStatus, dynamic_obstacles),
        offset_of!(ServoStatus, reserved4),
        offset_of!(ServoStatus, samples_answered),
        offset_of!(ServoStatus, samples_answered_late),
        offset_of!(ServoStatus, samples_skipped),
        offset_of!(ServoStatus, wake_fallbacks),
        offset_of!(ServoStatus, wake_state),
        offset_of!(ServoStatus, reserved5),
        offset_of!(ServoStatus, records_dropped),
        offset_of!(ServoStatus, record_write_failures),
        offset_of!(ServoStatus, recorder),
        offset_of!(ServoStatus, reserved6),
        offset_of!(ServoStatus, lag),
        offset_of!(ServoStatus, lag_dead_time),
        offset_of!(ServoStatus, lag_time_constant),
        offset_of!(ServoStatus, lag_confidence),
    ];
    assert_eq!(
        offsets,
        [
            0, 8, 16, 20, 24, 28, 32, 36, 40, 44, 48, 56, 64, 72, 80, 88, 96, 104, 112, 120, 128, 136, 144,
            152, 392, 400, 408, 416, 424, 432, 440, 448, 456, 464, 472, 476, 480, 488, 496, 504, 512, 520,
            528, 536, 544, 548, 552, 556, 560, 568, 576, 584, 592, 600, 604, 608, 616, 624, 632, 640, 644,
            648, 656, 664, 668, 672, 680, 688, 696
        ]
    );
}

/// Contract version 7: the obstacles service's table, byte by byte.
#[test]
fn obstacle_table_has_its_documented_size_and_offsets() {
    assert_eq!(
        (size_of::<ObstacleEntry>(), align_of::<ObstacleEntry>()),
        (112, 8)
    );
    assert_eq!(offset_of!(ObstacleEntry, kind), 0);
    assert_eq!(offset_of!(ObstacleEntry, enabled), 4);
    assert_eq!(offset_of!(ObstacleEntry, id), 8);
    assert_eq!(offset_of!(ObstacleEntry, reserved), 12);
    assert_eq!(offset_of!(ObstacleEntry, params), 16);
    assert_eq!(offset_of!(ObstacleEntry, influence_distance), 96);
    assert_eq!(offset_of!(ObstacleEntry, security_distance), 104);
    assert_eq!(
        (size_of::<ObstacleTable>(), align_of::<ObstacleTable>()),
        (1816, 8)
    );
    assert_eq!(offset_of!(ObstacleTable, seq), 0);
    assert_eq!(offset_of!(ObstacleTable, stamp_ns), 8);
    assert_eq!(offset_of!(ObstacleTable, count), 16);
    assert_eq!(offset_of!(ObstacleTable, reserved), 20);
    assert_eq!(offset_of!(ObstacleTable, entries), 24);
    assert_eq!(MAX_OBSTACLE_ENTRIES, 16);
    let kinds = [
        OBSTACLE_NONE,
        OBSTACLE_SPHERE,
        OBSTACLE_CAPSULE,
        OBSTACLE_BOX,
        OBSTACLE_HALFSPACE,
    ];
    assert_eq!(kinds, [0, 1, 2, 3, 4]);
    assert_eq!(CHANNEL_OBSTACLES, 5);
    assert_eq!(RejectReason::BadShape as u32, 9);
    assert_eq!(RejectReason::ObstaclesRefused as u32, 10);
}

/// The machine-readable dump (`servoloop contract --json`) agrees with the compiler and has
/// no holes: every byte belongs to exactly one field, in declaration order.
#[test]
fn layout_dump_is_complete_and_gapless() {
    let layouts = layouts();
    let names: Vec<_> = layouts.iter().map(|l| l.type_name).collect();
    assert_eq!(
        names,
        [
            "servoloop::JointState",
            "servoloop::TwistCommand",
            "servoloop::JointJogCommand",
            "servoloop::PoseCommand",
            "servoloop::JointRates",
            "servoloop::LatencySummary",
            "servoloop::ServoStatus",
            "servoloop::ObstacleEntry",
            "servoloop::ObstacleTable"
        ]
    );
    for t in &layouts {
        let mut end = 0;
        for f in &t.fields {
            assert_eq!(f.offset, end, "{}.{} leaves a gap", t.rust_name, f.name);
            end = f.offset + f.size;
        }
        assert_eq!(end, t.size, "{} has trailing padding", t.rust_name);
    }
}

#[test]
fn status_codes_have_their_wire_values_and_severity_order() {
    let codes: Vec<u32> = [
        StatusCode::Ok,
        StatusCode::Damped,
        StatusCode::Scaled,
        StatusCode::JointLimit,
        StatusCode::CommandTimeout,
        StatusCode::StaleJointState,
        StatusCode::InvalidInput,
        StatusCode::NoCommand,
        StatusCode::SourceConflict,
        StatusCode::Arrived,
        StatusCode::Ramping,
        StatusCode::CollisionLimited,
    ]
    .iter()
    .map(|c| *c as u32)
    .collect();
    assert_eq!(codes, [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]);
    // COLLISION_LIMITED is the most severe of the limits that shape a valid motion: it
    // says the arm is near something.
    let at = |c| SEVERITY_ORDER.iter().position(|x| *x == c).unwrap();
    assert_eq!(at(StatusCode::CollisionLimited) + 1, at(StatusCode::JointLimit));
    assert_eq!(at(StatusCode::NoCommand) + 1, at(StatusCode::CollisionLimited));
    // RAMPING, then ARRIVED, are the least severe conditions: any other is reported over
    // them.
    assert_eq!(SEVERITY_ORDER[SEVERITY_ORDER.len() - 2], StatusCode::Ramping);
    assert_eq!(SEVERITY_ORDER[SEVERITY_ORDER.len() - 3], StatusCode::Arrived);
    assert_eq!(
        StatusCode::most_severe(StatusCode::Arrived.flag() | StatusCode::Damped.flag()),
        StatusCode::Damped
    );
    let reasons: Vec<u32> = RejectReason::ALL.iter().map(|r| *r as u32).collect();
    assert_eq!(reasons, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]);
    assert_eq!(RejectReason::NonFiniteJacobian.name(), "NON_FINITE_JACOBIAN");
    assert_eq!(CHANNEL_POSE, 4);
    assert_eq!(StatusCode::Damped.flag(), 0b10);
    assert_eq!(StatusCode::NoCommand.flag(), 0b1000_0000);
    assert_eq!(StatusCode::Ok.flag(), 0);
    // Most severe wins.
    let f = StatusCode::Damped.flag() | StatusCode::Scaled.flag() | StatusCode::InvalidInput.flag();
    assert_eq!(StatusCode::most_severe(f), StatusCode::InvalidInput);
    assert_eq!(
        StatusCode::most_severe(f | StatusCode::StaleJointState.flag()),
        StatusCode::StaleJointState
    );
    assert_eq!(StatusCode::most_severe(0), StatusCode::Ok);
    assert_eq!(FLAG_FINAL, 0x8000_0000);
}

#[test]
fn service_names_follow_the_documented_pattern() {
    let topics = service_topics("irb1400");
    let names: Vec<_> = topics.iter().map(|t| t.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "servoloop/irb1400/joint_state",
            "servoloop/irb1400/twist_command",
            "servoloop/irb1400/jog_command",
            "servoloop/irb1400/pose_command",
            "servoloop/irb1400/obstacles",
            "servoloop/irb1400/joint_rates",
            "servoloop/irb1400/status"
        ]
    );
}

/// The wire form off the host (the Zenoh bridge): each payload's `WirePayload::TYPE_NAME`
/// is its iceoryx2 type name, its bytes are exactly its size and its fields at the
/// documented offsets (little-endian), and they read back to the same value; any other
/// length is refused.
#[test]
fn wire_payloads_are_the_shared_memory_bytes() {
    fn check<T: WirePayload + iceoryx2::prelude::ZeroCopySend + PartialEq + std::fmt::Debug>(value: T) {
        // SAFETY: reading the type name is harmless.
        assert_eq!(T::TYPE_NAME, unsafe {
            <T as iceoryx2::prelude::ZeroCopySend>::type_name()
        });
        let bytes = payload_bytes(&value);
        assert_eq!(bytes.len(), size_of::<T>());
        assert_eq!(payload_from_bytes::<T>(bytes), Some(value));
        assert_eq!(payload_from_bytes::<T>(&bytes[1..]), None);
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert_eq!(payload_from_bytes::<T>(&longer), None);
    }
    let twist = TwistCommand {
        seq: 7,
        stamp_ns: 0x0102_0304_0506_0708,
        frame: 1,
        reserved: 0,
        linear: [0.1, -0.2, 0.3],
        angular: [0.0, 0.5, -0.25],
    };
    let bytes = payload_bytes(&twist);
    assert_eq!(&bytes[0..8], &7u64.to_le_bytes());
    assert_eq!(&bytes[8..16], &0x0102_0304_0506_0708u64.to_le_bytes());
    assert_eq!(&bytes[16..20], &1u32.to_le_bytes());
    assert_eq!(&bytes[24..32], &0.1f64.to_le_bytes());
    assert_eq!(&bytes[64..72], &(-0.25f64).to_le_bytes());
    check(twist);
    check(JointState {
        seq: 3,
        dof: 6,
        position: [0.5; MAX_JOINTS],
        ..JointState::default()
    });
    check(JointJogCommand {
        seq: 1,
        dof: 6,
        velocity: [0.1; MAX_JOINTS],
        ..JointJogCommand::default()
    });
    check(PoseCommand {
        seq: 2,
        position: [0.5, 0.0, 0.9],
        orientation: [0.0, 0.0, 0.0, 1.0],
        ..PoseCommand::default()
    });
    check(JointRates {
        seq: 9,
        status: 4,
        velocity: [-0.1; MAX_JOINTS],
        ..JointRates::default()
    });
    check(ObstacleTable::new(
        4,
        5,
        &[ObstacleEntry::sphere(7, [0.5, 0.0, 0.2], 0.1)],
    ));
    check(ServoStatus {
        seq: 11,
        contract_version: CONTRACT_VERSION,
        ticks: 1234,
        ..ServoStatus::default()
    });
}

/// The event services carry only event id 0, so whoever creates one gives it one counter
/// ([`EVENT_ID_MAX_VALUE`]): a daemon in triggered mode creates both (it listens on
/// `joint_state`, notifies on `joint_rates`), and a client that creates them first does
/// the same. A service an older client created with iceoryx2's default (255) still opens,
/// and its events still wake a listener.
#[test]
fn event_services_carry_only_the_default_event_id() {
    use crate::common::ipc::{Client, Daemon, PrefixGuard, unique_prefix};
    use iceoryx2::prelude::*;
    use servoloop::ipc;
    use std::time::Duration;

    let open_max = |prefix: &str, topic: &str| -> usize {
        let cfg = ipc::iceoryx_config(Some(prefix)).unwrap();
        let node = ipc::create_node("layout-check", &cfg).unwrap();
        let name = ServiceName::new(&service_name("irb1400", topic)).unwrap();
        let svc = node.service_builder(&name).event().open().unwrap();
        svc.static_config().event_id_max_value()
    };

    // Created by the daemon.
    let prefix = unique_prefix("events");
    let _g = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let mut c = Client::controller(&prefix, "controller");
    c.q = crate::common::home();
    c.pump_until(
        Duration::from_secs(10),
        "first rates",
        |_| {},
        |r, _| r.joint_state_seq > 0,
    );
    assert_eq!(open_max(&prefix, TOPIC_JOINT_STATE), EVENT_ID_MAX_VALUE);
    assert_eq!(open_max(&prefix, TOPIC_JOINT_RATES), EVENT_ID_MAX_VALUE);
    assert_eq!(EVENT_ID_MAX_VALUE, 0);
    drop(daemon);

    // Created by a client first.
    let prefix = unique_prefix("events_client");
    let _g2 = PrefixGuard(prefix.clone());
    let cfg = ipc::iceoryx_config(Some(&prefix)).unwrap();
    let node = ipc::create_node("client", &cfg).unwrap();
    let _listener = ipc::listener(&node, "irb1400", TOPIC_JOINT_RATES).unwrap();
    assert_eq!(open_max(&prefix, TOPIC_JOINT_RATES), EVENT_ID_MAX_VALUE);

    // Created by an older client with iceoryx2's default: servoloop's ports still open it.
    let prefix = unique_prefix("events_old");
    let _g3 = PrefixGuard(prefix.clone());
    let cfg = ipc::iceoryx_config(Some(&prefix)).unwrap();
    let node = ipc::create_node("old-client", &cfg).unwrap();
    let name = ServiceName::new(&service_name("irb1400", TOPIC_JOINT_STATE)).unwrap();
    let old = node.service_builder(&name).event().open_or_create().unwrap();
    assert_eq!(
        old.static_config().event_id_max_value(),
        255,
        "iceoryx2's default"
    );
    let listener = ipc::listener(&node, "irb1400", TOPIC_JOINT_STATE).unwrap();
    let notifier = ipc::notifier(&node, "irb1400", TOPIC_JOINT_STATE).unwrap();
    notifier.notify().unwrap();
    assert!(
        ipc::wait_event(&listener, 1_000_000_000),
        "the notification wakes the listener"
    );
}
