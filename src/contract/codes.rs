//! The contract's codes: the status conditions and their severity order, the reject
//! reasons, and the kinds of pair the collision fields name. Data only; the wire values
//! are public API (docs/ipc-contract.md, "Status codes" and "Rejected messages").

/// [`ServoStatus::min_distance`](super::ServoStatus::min_distance) when no pair was near
/// enough to be measured: every pair is at least its influence distance apart.
pub const MIN_DISTANCE_NONE: f64 = 1.0e9;

/// What [`ServoStatus::min_pair_kind`](super::ServoStatus::min_pair_kind) names (contract
/// version 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PairKind {
    /// No pair measured (or collision checking off).
    None = 0,
    /// Two of the robot's bodies.
    SelfCollision = 1,
    /// A body and an obstacle.
    Obstacle = 2,
    /// The tool point and a face of the workspace box.
    Workspace = 3,
    /// A body and an obstacle of the newest obstacle table: the other index is its slot
    /// in that table (contract version 7).
    DynamicObstacle = 4,
}

/// Conditions, in code order. Severity order (most severe first) is [`SEVERITY_ORDER`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum StatusCode {
    Ok = 0,
    /// Near a singularity: damping is on.
    Damped = 1,
    /// The velocity or acceleration limit (or, from contract version 6, the tool speed
    /// cap) scaled the motion.
    Scaled = 2,
    /// A joint's position limit cut its rate.
    JointLimit = 3,
    /// The command is older than `command_timeout`: decelerating to / holding zero.
    CommandTimeout = 4,
    /// The joint state is older than `state_timeout` (or none yet): publishing zero.
    StaleJointState = 5,
    /// The newest message on some input was rejected; the last good one is in use.
    InvalidInput = 6,
    /// No command received yet: holding zero.
    NoCommand = 7,
    /// A second publisher is sending commands of a kind another publisher controls: its
    /// samples are rejected (contract version 2).
    SourceConflict = 8,
    /// A pose command is in force and the tool is within `servo.pose.tolerance_linear` and
    /// `tolerance_angular` of it (contract version 4).
    Arrived = 9,
    /// The jerk-limited output stage is still on its way to the rates the limits allow: the
    /// output lags the command by the ramp (contract version 4).
    Ramping = 10,
    /// The velocity damper slowed an approach to an obstacle, the robot's own body or a
    /// workspace face (contract version 6).
    CollisionLimited = 11,
}

/// Most severe first (ARRIVED and RAMPING are news, not problems: anything else is
/// reported over them, and ARRIVED over RAMPING, whose small corrections go on while the
/// tool holds the target): no trustworthy robot state beats everything; then garbage on an
/// input (a bug to fix on the client side); then a second command source fighting the one
/// in control (a deployment bug: two programs think they drive the arm); then the two
/// "not moving because no valid command" states; then the limits that shape an otherwise
/// valid motion, the collision layer's first (it is the one a user must see: the arm is
/// near something).
pub const SEVERITY_ORDER: [StatusCode; 12] = [
    StatusCode::StaleJointState,
    StatusCode::InvalidInput,
    StatusCode::SourceConflict,
    StatusCode::CommandTimeout,
    StatusCode::NoCommand,
    StatusCode::CollisionLimited,
    StatusCode::JointLimit,
    StatusCode::Scaled,
    StatusCode::Damped,
    StatusCode::Arrived,
    StatusCode::Ramping,
    StatusCode::Ok,
];

impl StatusCode {
    pub fn flag(self) -> u32 {
        match self {
            StatusCode::Ok => 0,
            c => 1 << (c as u32),
        }
    }

    pub fn from_u32(v: u32) -> Option<Self> {
        SEVERITY_ORDER.iter().copied().find(|c| *c as u32 == v)
    }

    /// The most severe condition among `flags` (Ok when none).
    pub fn most_severe(flags: u32) -> Self {
        SEVERITY_ORDER
            .iter()
            .copied()
            .find(|c| flags & c.flag() != 0)
            .unwrap_or(StatusCode::Ok)
    }

    pub fn name(self) -> &'static str {
        match self {
            StatusCode::Ok => "OK",
            StatusCode::Damped => "DAMPED",
            StatusCode::Scaled => "SCALED",
            StatusCode::JointLimit => "JOINT_LIMIT",
            StatusCode::CommandTimeout => "COMMAND_TIMEOUT",
            StatusCode::StaleJointState => "STALE_JOINT_STATE",
            StatusCode::InvalidInput => "INVALID_INPUT",
            StatusCode::NoCommand => "NO_COMMAND",
            StatusCode::SourceConflict => "SOURCE_CONFLICT",
            StatusCode::Arrived => "ARRIVED",
            StatusCode::Ramping => "RAMPING",
            StatusCode::CollisionLimited => "COLLISION_LIMITED",
        }
    }
}

/// Why a message was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[repr(u32)]
pub enum RejectReason {
    #[error("a value is NaN or infinite")]
    NonFinite = 1,
    #[error("dof does not match the robot")]
    WrongDof = 2,
    #[error("a value is far outside the physical range")]
    OutOfRange = 3,
    #[error("the stamp lies in the future (another clock?)")]
    FutureStamp = 4,
    #[error("unknown twist or pose frame")]
    BadFrame = 5,
    /// Contract version 4.
    #[error("the orientation is not a unit quaternion (norm off by more than 1e-3)")]
    BadQuaternion = 6,
    /// Contract version 4.
    #[error("the target position lies beyond the robot's reach")]
    Unreachable = 7,
    /// Contract version 5: reported on the joint-state channel, as the state the model was
    /// evaluated at.
    #[error("the Jacobian or the solve at this joint state is not finite (the rates are zero)")]
    NonFiniteJacobian = 8,
    /// Contract version 7: an obstacle table entry of unknown kind or `enabled` value, a
    /// zero normal, a radius or extent not above zero, or influence and security distances
    /// out of order.
    #[error("an obstacle's shape is unknown or degenerate")]
    BadShape = 9,
    /// Contract version 7: an obstacle table for a robot without a body model.
    #[error("the robot has no body model to check the obstacle table against")]
    ObstaclesRefused = 10,
}

impl RejectReason {
    pub const ALL: [RejectReason; 10] = [
        Self::NonFinite,
        Self::WrongDof,
        Self::OutOfRange,
        Self::FutureStamp,
        Self::BadFrame,
        Self::BadQuaternion,
        Self::Unreachable,
        Self::NonFiniteJacobian,
        Self::BadShape,
        Self::ObstaclesRefused,
    ];
    /// The name clients show (upper snake case, like the status names).
    pub fn name(self) -> &'static str {
        match self {
            Self::NonFinite => "NON_FINITE",
            Self::WrongDof => "WRONG_DOF",
            Self::OutOfRange => "OUT_OF_RANGE",
            Self::FutureStamp => "FUTURE_STAMP",
            Self::BadFrame => "BAD_FRAME",
            Self::BadQuaternion => "BAD_QUATERNION",
            Self::Unreachable => "UNREACHABLE",
            Self::NonFiniteJacobian => "NON_FINITE_JACOBIAN",
            Self::BadShape => "BAD_SHAPE",
            Self::ObstaclesRefused => "OBSTACLES_REFUSED",
        }
    }
}
