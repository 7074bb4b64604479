//! The payload layouts as data: sizes, alignments, field offsets and type names, for
//! `servoloop contract` and for clients in other languages to check themselves against.

use super::*;

/// One field of a payload type, for the machine-readable layout dump.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    /// Element type: "u32", "u64", "f64" or a payload type name; `count` elements.
    pub element: &'static str,
    pub count: usize,
}

/// Size, alignment and fields of one payload type.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TypeLayout {
    pub rust_name: &'static str,
    /// The iceoryx2 type name every client must use.
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<FieldLayout>,
}

macro_rules! field {
    ($t:ty, $f:ident, $elem:expr, $count:expr) => {{
        let probe = <$t>::default();
        FieldLayout {
            name: stringify!($f),
            offset: std::mem::offset_of!($t, $f),
            size: std::mem::size_of_val(&probe.$f),
            element: $elem,
            count: $count,
        }
    }};
}

fn type_layout<T: ZeroCopySend>(rust_name: &'static str, fields: Vec<FieldLayout>) -> TypeLayout {
    TypeLayout {
        rust_name,
        // SAFETY: `type_name` is unsafe only because a wrong name breaks cross-process type
        // checks; reading it is harmless.
        type_name: unsafe { <T as ZeroCopySend>::type_name() },
        size: std::mem::size_of::<T>(),
        align: std::mem::align_of::<T>(),
        fields,
    }
}

/// The layout of every payload type, from the compiler (offset_of!, size_of): the source
/// of `servoloop contract --json`, which other-language clients check themselves against.
/// Long because it is a table: one entry per field of every payload type.
pub fn layouts() -> Vec<TypeLayout> {
    const J: usize = MAX_JOINTS;
    vec![
        type_layout::<JointState>(
            "JointState",
            vec![
                field!(JointState, seq, "u64", 1),
                field!(JointState, stamp_ns, "u64", 1),
                field!(JointState, dof, "u32", 1),
                field!(JointState, reserved, "u32", 1),
                field!(JointState, position, "f64", J),
                field!(JointState, velocity, "f64", J),
            ],
        ),
        type_layout::<TwistCommand>(
            "TwistCommand",
            vec![
                field!(TwistCommand, seq, "u64", 1),
                field!(TwistCommand, stamp_ns, "u64", 1),
                field!(TwistCommand, frame, "u32", 1),
                field!(TwistCommand, reserved, "u32", 1),
                field!(TwistCommand, linear, "f64", 3),
                field!(TwistCommand, angular, "f64", 3),
            ],
        ),
        type_layout::<JointJogCommand>(
            "JointJogCommand",
            vec![
                field!(JointJogCommand, seq, "u64", 1),
                field!(JointJogCommand, stamp_ns, "u64", 1),
                field!(JointJogCommand, dof, "u32", 1),
                field!(JointJogCommand, reserved, "u32", 1),
                field!(JointJogCommand, velocity, "f64", J),
            ],
        ),
        type_layout::<PoseCommand>(
            "PoseCommand",
            vec![
                field!(PoseCommand, seq, "u64", 1),
                field!(PoseCommand, stamp_ns, "u64", 1),
                field!(PoseCommand, frame, "u32", 1),
                field!(PoseCommand, reserved, "u32", 1),
                field!(PoseCommand, position, "f64", 3),
                field!(PoseCommand, orientation, "f64", 4),
            ],
        ),
        type_layout::<JointRates>(
            "JointRates",
            vec![
                field!(JointRates, seq, "u64", 1),
                field!(JointRates, stamp_ns, "u64", 1),
                field!(JointRates, joint_state_seq, "u64", 1),
                field!(JointRates, joint_state_stamp_ns, "u64", 1),
                field!(JointRates, command_seq, "u64", 1),
                field!(JointRates, dof, "u32", 1),
                field!(JointRates, status, "u32", 1),
                field!(JointRates, flags, "u32", 1),
                field!(JointRates, reserved, "u32", 1),
                field!(JointRates, velocity, "f64", J),
                field!(JointRates, sigma_min, "f64", 1),
                field!(JointRates, damping, "f64", 1),
                field!(JointRates, scale, "f64", 1),
            ],
        ),
        type_layout::<LatencySummary>(
            "LatencySummary",
            vec![
                field!(LatencySummary, count, "u64", 1),
                field!(LatencySummary, p50_ns, "u64", 1),
                field!(LatencySummary, p99_ns, "u64", 1),
                field!(LatencySummary, p999_ns, "u64", 1),
                field!(LatencySummary, max_ns, "u64", 1),
            ],
        ),
        type_layout::<ServoStatus>(
            "ServoStatus",
            vec![
                field!(ServoStatus, seq, "u64", 1),
                field!(ServoStatus, stamp_ns, "u64", 1),
                field!(ServoStatus, contract_version, "u32", 1),
                field!(ServoStatus, status, "u32", 1),
                field!(ServoStatus, flags, "u32", 1),
                field!(ServoStatus, dof, "u32", 1),
                field!(ServoStatus, mode, "u32", 1),
                field!(ServoStatus, last_reject_reason, "u32", 1),
                field!(ServoStatus, last_reject_channel, "u32", 1),
                field!(ServoStatus, reserved, "u32", 1),
                field!(ServoStatus, rate_hz, "f64", 1),
                field!(ServoStatus, ticks, "u64", 1),
                field!(ServoStatus, missed_periods, "u64", 1),
                field!(ServoStatus, rejected_joint_state, "u64", 1),
                field!(ServoStatus, rejected_twist, "u64", 1),
                field!(ServoStatus, rejected_jog, "u64", 1),
                field!(ServoStatus, status_changes, "u64", 1),
                field!(ServoStatus, publisher_restarts, "u64", 1),
                field!(ServoStatus, last_joint_state_seq, "u64", 1),
                field!(ServoStatus, last_command_seq, "u64", 1),
                field!(ServoStatus, sigma_min, "f64", 1),
                field!(ServoStatus, damping, "f64", 1),
                field!(ServoStatus, scale, "f64", 1),
                field!(ServoStatus, latency, "servoloop::LatencySummary", LATENCY_COUNT),
                field!(ServoStatus, rejected_foreign_source, "u64", 1),
                field!(ServoStatus, source_takeovers, "u64", 1),
                field!(ServoStatus, send_failures, "u64", 1),
                field!(ServoStatus, notify_failures, "u64", 1),
                field!(ServoStatus, receive_failures, "u64", 1),
                field!(ServoStatus, joint_state_period, "f64", 1),
                field!(ServoStatus, clock_drift_ppm, "f64", 1),
                field!(ServoStatus, arrivals_on_time, "u64", 1),
                field!(ServoStatus, arrivals_early, "u64", 1),
                field!(ServoStatus, arrivals_late, "u64", 1),
                field!(ServoStatus, phase_lock, "u32", 1),
                field!(ServoStatus, reserved2, "u32", 1),
                field!(ServoStatus, rejected_pose, "u64", 1),
                field!(ServoStatus, hard_stops, "u64", 1),
                field!(ServoStatus, pose_error_linear, "f64", 1),
                field!(ServoStatus, pose_error_angular, "f64", 1),
                field!(ServoStatus, histogram_write_failures, "u64", 1),
                field!(ServoStatus, coalesced_ticks, "u64", 1),
                field!(ServoStatus, solve_failures, "u64", 1),
                field!(ServoStatus, min_distance, "f64", 1),
                field!(ServoStatus, min_pair_kind, "u32", 1),
                field!(ServoStatus, min_pair_body, "u32", 1),
                field!(ServoStatus, min_pair_other, "u32", 1),
                field!(ServoStatus, reserved3, "u32", 1),
                field!(ServoStatus, collision_limited_ticks, "u64", 1),
                field!(ServoStatus, tool_speed_limited_ticks, "u64", 1),
                field!(ServoStatus, obstacle_tables, "u64", 1),
                field!(ServoStatus, rejected_obstacles, "u64", 1),
                field!(ServoStatus, obstacle_table_seq, "u64", 1),
                field!(ServoStatus, dynamic_obstacles, "u32", 1),
                field!(ServoStatus, reserved4, "u32", 1),
                field!(ServoStatus, samples_answered, "u64", 1),
                field!(ServoStatus, samples_answered_late, "u64", 1),
                field!(ServoStatus, samples_skipped, "u64", 1),
                field!(ServoStatus, wake_fallbacks, "u64", 1),
                field!(ServoStatus, wake_state, "u32", 1),
                field!(ServoStatus, reserved5, "u32", 1),
                field!(ServoStatus, records_dropped, "u64", 1),
                field!(ServoStatus, record_write_failures, "u64", 1),
                field!(ServoStatus, recorder, "u32", 1),
                field!(ServoStatus, reserved6, "u32", 1),
                field!(ServoStatus, lag, "f64", 1),
                field!(ServoStatus, lag_dead_time, "f64", 1),
                field!(ServoStatus, lag_time_constant, "f64", 1),
                field!(ServoStatus, lag_confidence, "f64", 1),
            ],
        ),
        type_layout::<ObstacleEntry>(
            "ObstacleEntry",
            vec![
                field!(ObstacleEntry, kind, "u32", 1),
                field!(ObstacleEntry, enabled, "u32", 1),
                field!(ObstacleEntry, id, "u32", 1),
                field!(ObstacleEntry, reserved, "u32", 1),
                field!(ObstacleEntry, params, "f64", 10),
                field!(ObstacleEntry, influence_distance, "f64", 1),
                field!(ObstacleEntry, security_distance, "f64", 1),
            ],
        ),
        type_layout::<ObstacleTable>(
            "ObstacleTable",
            vec![
                field!(ObstacleTable, seq, "u64", 1),
                field!(ObstacleTable, stamp_ns, "u64", 1),
                field!(ObstacleTable, count, "u32", 1),
                field!(ObstacleTable, reserved, "u32", 1),
                field!(
                    ObstacleTable,
                    entries,
                    "servoloop::ObstacleEntry",
                    MAX_OBSTACLE_ENTRIES
                ),
            ],
        ),
    ]
}
