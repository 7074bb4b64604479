//! The servo step: a pure function of (state, inputs, now) -> joint-rate command.
//!
//! Everything the daemon decides per tick happens here, so it is tested without any IPC
//! and with a simulated clock. The loop around it (`daemon`) only moves messages and
//! reads the clock.
//!
//! Input policy (per message, before it is used):
//! - NaN/inf anywhere, a wrong `dof`, values beyond the configured physical bounds, an
//!   unknown twist or pose frame, a pose quaternion that is not unit, a pose target out of
//!   reach or a stamp from the future: rejected, counted, the last good
//!   value stays in use, status INVALID_INPUT until that input delivers a good message
//!   (the joint state; or a command of any kind, twist, jog or pose);
//! - a `seq` lower than the last one on a channel: a publisher restart, counted, accepted.
//!
//! Watchdogs (judged on message stamps, so a sample that sat in shared memory is as old
//! as it really is):
//! - joint state older than `state_timeout` (or none yet): zero rates, STALE_JOINT_STATE;
//! - command older than `command_timeout`: decelerate to zero within the acceleration
//!   (and jerk) limits, then hold zero, COMMAND_TIMEOUT; a fresh command resumes motion.
//!
//! Output stage (docs/output-stage.md): velocity, position and, with jerk limits, the
//! jerk-limited shaper (`kinematics::jerk`); without them, the acceleration stage.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use crate::config::{Config, RobotModel, ServoSettings};
use crate::contract::{
    Channel, JointJogCommand, JointRates, JointState, PoseCommand, RejectReason, StatusCode, TwistCommand,
    TwistFrame,
};
use crate::kinematics::jerk::JerkShaper;
use crate::kinematics::{Jacobian, JointVec, Twist};
mod desired;
mod guard;
mod input;
mod obstacles;
mod output;
mod pose;

/// The pose tracker's twist, for the benchmark that measures it alone (`pose_floor/*`).
pub use guard::CollisionReport;
pub use obstacles::{SetObstaclesError, entry_obstacle};
pub use pose::{PoseError, pose_twist};

use crate::servo::analysis::classify;
use crate::solver::SingularityClass;
use crate::solver::fast::FastSolver;
use desired::Desired;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// The newest message of each kind received since the previous tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs {
    pub joint_state: Option<JointState>,
    pub twist: Option<TwistCommand>,
    pub jog: Option<JointJogCommand>,
    pub pose: Option<PoseCommand>,
}

/// Counters kept by the step (the loop adds its own: missed periods).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepCounters {
    pub ticks: u64,
    pub rejected_joint_state: u64,
    pub rejected_twist: u64,
    pub rejected_jog: u64,
    pub rejected_pose: u64,
    pub status_changes: u64,
    pub publisher_restarts: u64,
    /// Command samples from a publisher other than the one in control (see
    /// `servo::arbiter`; the loop arbitrates and reports them with `reject_foreign`).
    pub rejected_foreign_source: u64,
    /// Ticks where the published rates dropped to zero at once from a nonzero value,
    /// outside every acceleration and jerk limit: the joint state went stale (the one
    /// designed exception: the robot's position is unknown).
    pub hard_stops: u64,
    /// Ticks answered with the previous rates because they came sooner than the output
    /// stage's time law allows a step (a controller faster than `rate_hz`; see
    /// `COALESCE_PERIOD_FRACTION`).
    pub coalesced_ticks: u64,
    /// Ticks whose Jacobian or solve was not finite: zero rates, NON_FINITE_JACOBIAN.
    pub solve_failures: u64,
    /// Ticks where the velocity damper changed the rates (COLLISION_LIMITED).
    pub collision_limited_ticks: u64,
    /// Ticks where the tool speed cap scaled the rates down.
    pub tool_speed_limited_ticks: u64,
    /// Obstacle tables taken and rejected (`offer_obstacles`).
    pub obstacle_tables: u64,
    pub rejected_obstacles: u64,
}

/// The command in force.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Command {
    None,
    /// Tool-point twist, already checked; `frame` still to be applied with the current FK.
    Twist {
        seq: u64,
        stamp_ns: u64,
        frame: TwistFrame,
        twist: Twist,
    },
    Jog {
        seq: u64,
        stamp_ns: u64,
        qdot: JointVec,
    },
    /// A target pose of the tool, base frame, checked and normalised.
    Pose {
        seq: u64,
        stamp_ns: u64,
        position: Vector3<f64>,
        orientation: Rotation3<f64>,
    },
}

impl Command {
    fn seq_stamp(&self) -> (u64, u64) {
        match *self {
            Command::None => (0, 0),
            Command::Twist { seq, stamp_ns, .. }
            | Command::Jog { seq, stamp_ns, .. }
            | Command::Pose { seq, stamp_ns, .. } => (seq, stamp_ns),
        }
    }
}

/// What the step produced this tick, beyond the message itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// The message to publish (the loop fills in nothing; `stamp_ns` is `now`).
    pub rates: JointRates,
    pub singularity: SingularityClass,
    /// A publisher restart was seen this tick (so the loop can log it once).
    pub restart_seen: bool,
    /// A message was rejected this tick.
    pub rejected: Option<(Channel, RejectReason)>,
}

/// The accepted joint state: what the step needs of a [`JointState`] (80 bytes instead of
/// 152; it is copied every tick).
#[derive(Clone, Copy, Debug, PartialEq)]
struct AcceptedState {
    seq: u64,
    stamp_ns: u64,
    /// Positions (rad), zero past the robot's dof.
    q: JointVec,
}

/// The servo's state between ticks.
#[derive(Clone, Debug)]
pub struct Servo {
    robot: RobotModel,
    settings: ServoSettings,
    /// Nominal period: the acceleration limit allows `amax * dt` change per published command.
    dt: f64,
    state_timeout_ns: u64,
    command_timeout_ns: u64,
    /// When the last foreign command sample arrived (ns): SOURCE_CONFLICT is flagged until
    /// `command_timeout` after it.
    last_foreign_ns: Option<u64>,
    max_future_ns: u64,
    /// Last accepted joint state.
    joint_state: Option<AcceptedState>,
    command: Command,
    /// Last published rates, the reference for the acceleration limit.
    prev_qdot: JointVec,
    /// `(prev_qdot - the rates before) / dt`, the jerk limit's reference (zero after a
    /// stop at once).
    prev_accel: JointVec,
    /// The jerk-limited output stage, when the robot has jerk limits.
    shaper: Option<JerkShaper>,
    /// Output steps earned by wall-clock time, one per nominal period, at most
    /// `STEP_BUDGET_MAX` banked; a step spends one. The limit stages allow `amax dt` (and
    /// `jmax dt^2`) per step: a controller that ticks the loop faster than `rate_hz` must
    /// not make them act faster in real time. `None` in the clocked mode, whose own clock
    /// paces the steps.
    step_budget: Option<f64>,
    /// When the previous tick ran (ns), for the budget.
    last_tick_ns: Option<u64>,
    /// The controller's cycle in periods: the most steps one tick takes.
    cycle: output::CycleSteps,
    /// Last seq seen per channel, for restart detection.
    last_seq: [Option<u64>; Channel::COUNT],
    /// The newest message on the channel was rejected (cleared by the next good one).
    invalid: [bool; Channel::COUNT],
    last_status: StatusCode,
    /// Warm start and fallback counters of the fast solve.
    pub fast: FastSolver,
    /// The tool point is not the flange: the closed-form Jacobian must be shifted (needs FK).
    tool_offset: bool,
    /// The tool frame's rotation in the flange frame, when it is not the identity.
    tool_rotation: Option<Matrix3<f64>>,
    /// A task mask leaves some rows untracked: they are zeroed in the Jacobian every tick.
    masked: bool,
    /// This tick's null-space rates (valid when `desired_rates` says so). A field, for
    /// the same reason as `jacobian`.
    secondary: JointVec,
    /// The share of the secondary motion published last tick (0 when none was).
    last_share: f64,
    /// This tick's Jacobian (base frame, tool point). A field, not a local, so that its
    /// 384 bytes are not zeroed (a memset call) every tick: each tick overwrites the first
    /// `dof` columns, the rest stay zero.
    jacobian: Jacobian,
    out_seq: u64,
    /// The last message produced, for the status.
    last: JointRates,
    /// This tick's pose error (m, rad) while a pose command is in force, else (-1, -1).
    pose_error: Option<PoseError>,
    /// The newest accepted pose target (stamp ns, position, orientation), for the
    /// feedforward's differences.
    last_target: Option<(u64, Vector3<f64>, Rotation3<f64>)>,
    /// The target's velocity (m/s, rad/s, base frame) estimated from consecutive targets,
    /// low-passed; zero for a fixed target.
    target_velocity: (Vector3<f64>, Vector3<f64>),
    pub counters: StepCounters,
    /// The body model and the cell, when there is a body or a workspace box to check
    /// (`Servo::set_obstacles` can give the body something to meet later); its obstacle
    /// table has room for `MAX_OBSTACLES`, so replacing it allocates nothing.
    collision: Option<crate::collision::CollisionModel>,
    /// The latest evaluation: a field so that its rows are not zeroed every tick.
    collision_eval: crate::collision::Evaluation,
    collision_report: Option<CollisionReport>,
    /// The configured obstacles, and where each obstacle of the cell came from.
    cell: obstacles::Cell,
    /// How far the output stage's rates lag a change of its target (s): a tick, plus,
    /// with jerk limits, the longest time any joint takes to reach its full acceleration
    /// (`amax / jmax`). The damper's braking term starts that much earlier.
    output_lag: f64,
    /// Last rejection (channel, reason), for the status.
    pub last_reject: Option<(Channel, RejectReason)>,
}

fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).round().clamp(0.0, u64::MAX as f64) as u64
}

impl Servo {
    pub fn new(config: &Config) -> Self {
        let s = config.servo();
        Self {
            robot: config.robot().clone(),
            settings: *s,
            dt: 1.0 / s.rate_hz,
            state_timeout_ns: secs_to_ns(s.state_timeout),
            command_timeout_ns: secs_to_ns(s.command_timeout),
            last_foreign_ns: None,
            max_future_ns: secs_to_ns(s.input.max_future_stamp),
            joint_state: None,
            command: Command::None,
            prev_qdot: JointVec::zeros(),
            prev_accel: JointVec::zeros(),
            shaper: JerkShaper::new(&config.robot().limits, 1.0 / s.rate_hz),
            step_budget: (s.mode != crate::config::LoopMode::Clocked).then_some(output::STEP_BUDGET_MAX),
            last_tick_ns: None,
            cycle: output::CycleSteps::new(),
            last_seq: [None; Channel::COUNT],
            invalid: [false; Channel::COUNT],
            last_status: StatusCode::NoCommand,
            fast: FastSolver::default(),
            tool_offset: config.robot().chain.tool().translation.vector.norm() > 0.0,
            tool_rotation: {
                let r = config
                    .robot()
                    .chain
                    .tool()
                    .rotation
                    .to_rotation_matrix()
                    .into_inner();
                (r != Matrix3::identity()).then_some(r)
            },
            masked: s.task_mask != [true; 6],
            secondary: JointVec::zeros(),
            last_share: 0.0,
            jacobian: Jacobian::zeros(),
            out_seq: 0,
            last: JointRates::default(),
            pose_error: None,
            last_target: None,
            target_velocity: (Vector3::zeros(), Vector3::zeros()),
            counters: StepCounters::default(),
            collision: {
                let m = config.collision();
                (!m.body.bodies.is_empty() || m.workspace.is_some()).then(|| {
                    let mut m = m.clone();
                    let room = crate::collision::model::MAX_OBSTACLES;
                    m.obstacles.reserve_exact(room.saturating_sub(m.obstacles.len()));
                    m
                })
            },
            collision_eval: crate::collision::Evaluation::default(),
            collision_report: None,
            cell: obstacles::Cell::new(Some(config.collision())),
            output_lag: {
                let l = &config.robot().limits;
                let ramp = (0..config.robot().dof())
                    .filter(|&i| l.jerk[i] > 0.0)
                    .map(|i| l.acceleration[i] / l.jerk[i])
                    .fold(0.0, f64::max);
                1.0 / s.rate_hz + ramp
            },
            last_reject: None,
        }
    }

    /// While a pose command is in force, the latest tick's distance to the target and
    /// rotation angle from it.
    pub fn pose_error(&self) -> Option<PoseError> {
        self.pose_error
    }

    /// The last message `step` produced.
    pub fn last_output(&self) -> &JointRates {
        &self.last
    }

    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// Records `count` command samples rejected at `now_ns` because another publisher is in
    /// control of their command kind (the loop's `SourceArbiter` decided): counted, and
    /// SOURCE_CONFLICT is flagged until `command_timeout` after the last of them. Call it
    /// before the `step` of the same tick.
    pub fn reject_foreign(&mut self, count: u32, now_ns: u64) {
        if count > 0 {
            self.counters.rejected_foreign_source += u64::from(count);
            self.last_foreign_ns = Some(now_ns);
        }
    }

    /// The command timeout (ns), which also bounds how long a silent source keeps control.
    pub fn command_timeout_ns(&self) -> u64 {
        self.command_timeout_ns
    }

    /// One tick. `now_ns` is CLOCK_MONOTONIC (or a simulated clock in tests).
    pub fn step(&mut self, inputs: &Inputs, now_ns: u64) -> StepOutput {
        self.counters.ticks += 1;
        let mut restart_seen = false;
        let mut rejected = None;

        if let Some(js) = &inputs.joint_state {
            match self.check_joint_state(js, now_ns) {
                Ok(()) => {
                    restart_seen |= self.note_seq(Channel::JointState, js.seq);
                    self.invalid[Channel::JointState.index()] = false;
                    let n = self.robot.dof();
                    // Fixed length and a mask, not a copy of `..n`: that would be a
                    // library memcpy call for 48 bytes.
                    let q = JointVec::from_fn(|i, _| if i < n { js.position[i] } else { 0.0 });
                    self.joint_state = Some(AcceptedState {
                        seq: js.seq,
                        stamp_ns: js.stamp_ns,
                        q,
                    });
                }
                Err(r) => rejected = Some(self.reject(Channel::JointState, r)),
            }
        }
        // Newest command of any kind wins; if several arrived this tick, the latest stamp,
        // and on a tie the later channel (pose, then jog, then twist). Each winner is
        // written straight into `self.command`: a pose command is 120 bytes, and a
        // candidate list costs a copy of each one in and out.
        let mut newest: Option<u64> = None;
        let mut offer = |command: &mut Command, cmd: Command| {
            let stamp = cmd.seq_stamp().1;
            if newest.is_none_or(|s| stamp >= s) {
                *command = cmd;
                newest = Some(stamp);
            }
        };
        if let Some(t) = &inputs.twist {
            match self.check_twist(t, now_ns) {
                Ok(cmd) => {
                    restart_seen |= self.note_seq(Channel::Twist, t.seq);
                    self.clear_command_invalid();
                    offer(&mut self.command, cmd);
                }
                Err(r) => rejected = Some(self.reject(Channel::Twist, r)),
            }
        }
        if let Some(j) = &inputs.jog {
            match self.check_jog(j, now_ns) {
                Ok(cmd) => {
                    restart_seen |= self.note_seq(Channel::Jog, j.seq);
                    self.clear_command_invalid();
                    offer(&mut self.command, cmd);
                }
                Err(r) => rejected = Some(self.reject(Channel::Jog, r)),
            }
        }
        if let Some(p) = &inputs.pose {
            match self.check_pose(p, now_ns) {
                Ok(cmd) => {
                    restart_seen |= self.note_seq(Channel::Pose, p.seq);
                    self.note_target(&cmd);
                    self.clear_command_invalid();
                    offer(&mut self.command, cmd);
                }
                Err(r) => rejected = Some(self.reject(Channel::Pose, r)),
            }
        }

        let (out, singularity) = self.compute(now_ns);
        let status = StatusCode::most_severe(out.flags);
        if status != self.last_status {
            self.counters.status_changes += 1;
            self.last_status = status;
        }
        self.out_seq += 1;
        let rates = JointRates {
            seq: self.out_seq,
            status: status as u32,
            ..out
        };
        self.last = rates;
        StepOutput {
            rates,
            singularity,
            restart_seen,
            rejected,
        }
    }

    /// A good command of any kind is the command in force: every command channel is
    /// healthy again from the servo's point of view.
    fn clear_command_invalid(&mut self) {
        for c in [Channel::Twist, Channel::Jog, Channel::Pose] {
            self.invalid[c.index()] = false;
        }
    }

    /// The rates for the current state and command; `status` and `seq` are filled by `step`.
    fn compute(&mut self, now_ns: u64) -> (JointRates, SingularityClass) {
        let n = self.robot.dof();
        let mut flags = 0u32;
        if self.invalid.iter().any(|x| *x) {
            flags |= StatusCode::InvalidInput.flag();
        }
        if self
            .last_foreign_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.command_timeout_ns)
        {
            flags |= StatusCode::SourceConflict.flag();
        }
        let (command_seq, command_stamp) = self.command.seq_stamp();
        let mut out = JointRates {
            stamp_ns: now_ns,
            command_seq,
            dof: n as u32,
            sigma_min: -1.0,
            scale: 1.0,
            ..JointRates::default()
        };

        self.pose_error = None;
        let fresh_state = self
            .joint_state
            .as_ref()
            .filter(|js| now_ns.saturating_sub(js.stamp_ns) <= self.state_timeout_ns);
        let Some(js) = fresh_state else {
            // No trustworthy position: stop at once (the acceleration limit assumes we know
            // where the robot is; we do not).
            if self.prev_qdot != JointVec::zeros() {
                self.counters.hard_stops += 1;
            }
            self.prev_qdot = JointVec::zeros();
            self.prev_accel = JointVec::zeros();
            out.flags = flags | StatusCode::StaleJointState.flag();
            if let Some(js) = &self.joint_state {
                out.joint_state_seq = js.seq;
                out.joint_state_stamp_ns = js.stamp_ns;
            }
            return (out, SingularityClass::None);
        };
        out.joint_state_seq = js.seq;
        out.joint_state_stamp_ns = js.stamp_ns;
        let q = js.q;
        let steps = self.take_steps(now_ns);
        if steps == 0 {
            // Too soon after the previous step: the previous rates again, answering this
            // sample; the status of the step that made them, with this tick's input flags.
            self.counters.coalesced_ticks += 1;
            out.velocity = std::array::from_fn(|i| self.prev_qdot[i]);
            out.flags = flags
                | (self.last.flags & !(StatusCode::InvalidInput.flag() | StatusCode::SourceConflict.flag()));
            out.sigma_min = self.last.sigma_min;
            out.damping = self.last.damping;
            out.scale = self.last.scale;
            return (out, SingularityClass::None);
        }

        let command_expired = match self.command {
            Command::None => false,
            _ => now_ns.saturating_sub(command_stamp) > self.command_timeout_ns,
        };
        let Desired {
            qdot: desired,
            with_secondary,
            sigma_min,
            damping: lambda,
        } = self.desired_rates(&q, command_expired, now_ns, &mut flags);
        let damping = self.settings.damping;
        let singularity = if sigma_min >= 0.0 {
            classify(&self.robot, &q, sigma_min, &damping)
        } else {
            SingularityClass::None
        };
        if lambda > 0.0 && self.tracks_twist() && !command_expired {
            flags |= StatusCode::Damped.flag();
        }
        let (desired, with_secondary) = self.guard(&q, &desired, with_secondary, &mut flags);
        let (mut published, mut velocity_scale) = self.output_stage(&q, &desired, with_secondary, &mut flags);
        // Behind a controller slower than the rate, the time law's other steps of its cycle,
        // on the same desired rates, from where the arm will be when each begins: the
        // controller holds the last rates for its whole cycle, so the position stage checks
        // that cycle, not one period of it.
        let mut ahead = q;
        for _ in 1..steps {
            ahead += published * self.dt;
            (published, velocity_scale) = self.output_stage(&ahead, &desired, with_secondary, &mut flags);
        }
        // All MAX_JOINTS entries (zero past dof): a fixed-size copy, no memcpy call.
        out.velocity = std::array::from_fn(|i| published[i]);
        out.flags = flags;
        out.sigma_min = sigma_min;
        out.damping = lambda;
        out.scale = velocity_scale;
        (out, singularity)
    }

    fn reject(&mut self, channel: Channel, reason: RejectReason) -> (Channel, RejectReason) {
        match channel {
            Channel::JointState => self.counters.rejected_joint_state += 1,
            Channel::Twist => self.counters.rejected_twist += 1,
            Channel::Jog => self.counters.rejected_jog += 1,
            Channel::Pose => self.counters.rejected_pose += 1,
            Channel::Obstacles => self.counters.rejected_obstacles += 1,
        }
        self.invalid[channel.index()] = true;
        self.last_reject = Some((channel, reason));
        (channel, reason)
    }

    /// Records `seq` for a channel; true when it went backwards (a publisher restart).
    fn note_seq(&mut self, channel: Channel, seq: u64) -> bool {
        let slot = &mut self.last_seq[channel.index()];
        let restart = matches!(*slot, Some(last) if seq < last);
        if restart {
            self.counters.publisher_restarts += 1;
        }
        *slot = Some(seq);
        restart
    }
}
