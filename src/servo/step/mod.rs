//! The servo step: a pure function of (state, inputs, now) -> joint-rate command.
//!
//! Everything the daemon decides per tick happens here, so it is tested without any IPC
//! and with a simulated clock. The loop around it (`daemon`) only moves messages and
//! reads the clock.
//!
//! Input policy (per message, before it is used):
//! - NaN/inf anywhere, a wrong `dof`, values beyond the configured physical bounds, an
//!   unknown twist frame or a stamp from the future: rejected, counted, the last good
//!   value stays in use, status INVALID_INPUT until that input delivers a good message
//!   (the joint state; or a command of either kind, twist or jog);
//! - a `seq` lower than the last one on a channel: a publisher restart, counted, accepted.
//!
//! Watchdogs (judged on message stamps, so a sample that sat in shared memory is as old
//! as it really is):
//! - joint state older than `state_timeout` (or none yet): zero rates, STALE_JOINT_STATE;
//! - command older than `command_timeout`: decelerate to zero within the acceleration
//!   limits, then hold zero, COMMAND_TIMEOUT; a fresh command resumes motion.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use crate::config::{Config, RobotModel, ServoSettings, SolverKind};
use crate::contract::{
    Channel, JointJogCommand, JointRates, JointState, RejectReason, StatusCode, TwistCommand, TwistFrame,
};
use crate::kinematics::{Jacobian, JointVec, Twist, shift_reference_point, tool_twist_to_base};
mod input;

use crate::servo::analysis::classify;
use crate::solver::fast::FastSolver;
use crate::solver::{SingularityClass, solve_svd_task};
use nalgebra::Matrix3;

/// The newest message of each kind received since the previous tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs {
    pub joint_state: Option<JointState>,
    pub twist: Option<TwistCommand>,
    pub jog: Option<JointJogCommand>,
}

/// Counters kept by the step (the loop adds its own: missed periods).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepCounters {
    pub ticks: u64,
    pub rejected_joint_state: u64,
    pub rejected_twist: u64,
    pub rejected_jog: u64,
    pub status_changes: u64,
    pub publisher_restarts: u64,
    /// Command samples from a publisher other than the one in control (see
    /// `servo::arbiter`; the loop arbitrates and reports them with `reject_foreign`).
    pub rejected_foreign_source: u64,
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
}

impl Command {
    fn seq_stamp(&self) -> (u64, u64) {
        match *self {
            Command::None => (0, 0),
            Command::Twist { seq, stamp_ns, .. } | Command::Jog { seq, stamp_ns, .. } => (seq, stamp_ns),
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
    /// Last seq seen per channel, for restart detection.
    last_seq: [Option<u64>; Channel::COUNT],
    /// The newest message on the channel was rejected (cleared by the next good one).
    invalid: [bool; Channel::COUNT],
    last_status: StatusCode,
    /// Warm start and fallback counters of the fast solve.
    pub fast: FastSolver,
    /// The tool point is not the flange: the closed-form Jacobian must be shifted (needs FK).
    tool_offset: bool,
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
    pub counters: StepCounters,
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
            last_seq: [None; 3],
            invalid: [false; 3],
            last_status: StatusCode::NoCommand,
            fast: FastSolver::default(),
            tool_offset: config.robot().chain.tool().translation.vector.norm() > 0.0,
            masked: s.task_mask != [true; 6],
            secondary: JointVec::zeros(),
            last_share: 0.0,
            jacobian: Jacobian::zeros(),
            out_seq: 0,
            last: JointRates::default(),
            counters: StepCounters::default(),
            last_reject: None,
        }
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
        // Newest command of either kind wins; if both arrived this tick, the later stamp.
        let mut candidates: [Option<Command>; 2] = [None, None];
        if let Some(t) = &inputs.twist {
            match self.check_twist(t, now_ns) {
                Ok(cmd) => {
                    restart_seen |= self.note_seq(Channel::Twist, t.seq);
                    // A good command of either kind is the command in force: both command
                    // channels are healthy again from the servo's point of view.
                    self.invalid[Channel::Twist.index()] = false;
                    self.invalid[Channel::Jog.index()] = false;
                    candidates[0] = Some(cmd);
                }
                Err(r) => rejected = Some(self.reject(Channel::Twist, r)),
            }
        }
        if let Some(j) = &inputs.jog {
            match self.check_jog(j, now_ns) {
                Ok(cmd) => {
                    restart_seen |= self.note_seq(Channel::Jog, j.seq);
                    self.invalid[Channel::Twist.index()] = false;
                    self.invalid[Channel::Jog.index()] = false;
                    candidates[1] = Some(cmd);
                }
                Err(r) => rejected = Some(self.reject(Channel::Jog, r)),
            }
        }
        match candidates {
            [Some(a), Some(b)] => self.command = if b.seq_stamp().1 >= a.seq_stamp().1 { b } else { a },
            [Some(c), None] | [None, Some(c)] => self.command = c,
            [None, None] => {}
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

        let fresh_state = self
            .joint_state
            .as_ref()
            .filter(|js| now_ns.saturating_sub(js.stamp_ns) <= self.state_timeout_ns);
        let Some(js) = fresh_state else {
            // No trustworthy position: stop at once (the acceleration limit assumes we know
            // where the robot is; we do not).
            self.prev_qdot = JointVec::zeros();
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

        let command_expired = match self.command {
            Command::None => false,
            _ => now_ns.saturating_sub(command_stamp) > self.command_timeout_ns,
        };
        let (desired, with_secondary, sigma_min, lambda) =
            self.desired_rates(&q, command_expired, &mut flags);
        let damping = self.settings.damping;
        let singularity = if sigma_min >= 0.0 {
            classify(&self.robot, &q, sigma_min, &damping)
        } else {
            SingularityClass::None
        };
        if lambda > 0.0 && matches!(self.command, Command::Twist { .. }) && !command_expired {
            flags |= StatusCode::Damped.flag();
        }
        let limits = &self.robot.limits;
        let limited = if !with_secondary {
            self.last_share = 0.0;
            limits.apply(&q, &desired, Some(&self.prev_qdot), self.dt)
        } else {
            // The secondary motion gives way first: only the share of it that fits the
            // velocity and acceleration limits beside the primary is added, and none of it
            // if it makes the position stage cut a joint the primary alone would not.
            let sec = self.secondary;
            let share =
                limits.secondary_share(&desired, &sec, Some(&self.prev_qdot), self.dt, self.last_share);
            self.last_share = share;
            let with = limits.apply(&q, &(desired + sec * share), Some(&self.prev_qdot), self.dt);
            if with.position_limited != 0 && share > 0.0 {
                let without = limits.apply(&q, &desired, Some(&self.prev_qdot), self.dt);
                if without.position_limited.count_ones() < with.position_limited.count_ones() {
                    without
                } else {
                    with
                }
            } else {
                with
            }
        };
        if limited.velocity_scale < 1.0 || limited.acceleration_scale < 1.0 {
            flags |= StatusCode::Scaled.flag();
        }
        if limited.position_limited != 0 {
            flags |= StatusCode::JointLimit.flag();
        }
        self.prev_qdot = limited.qdot;
        // All MAX_JOINTS entries (zero past dof): a fixed-size copy, no memcpy call.
        out.velocity = std::array::from_fn(|i| limited.qdot[i]);
        out.flags = flags;
        out.sigma_min = sigma_min;
        out.damping = lambda;
        out.scale = limited.velocity_scale;
        (out, singularity)
    }

    /// The rates the command asks for before any limit, the null-space task's projected
    /// rates (when it is on and a twist is in force), sigma_min and the damping used: the
    /// damped solve of the twist (tool-frame twists rotated with this tick's FK; the
    /// untracked rows of a task mask zeroed), or the jog as given. Sets `self.jacobian`.
    /// Inlined: it is the body of the hot path, split out for reading only.
    #[inline(always)]
    fn desired_rates(
        &mut self,
        q: &JointVec,
        command_expired: bool,
        flags: &mut u32,
    ) -> (JointVec, bool, f64, f64) {
        let n = self.robot.dof();
        let tool_frame_twist = matches!(
            self.command,
            Command::Twist {
                frame: TwistFrame::Tool,
                ..
            }
        );
        let tool_rot = self.update_jacobian(q, tool_frame_twist && !command_expired);
        let mask = self.settings.task_mask;
        if self.masked {
            for (r, tracked) in mask.iter().enumerate() {
                if !tracked {
                    self.jacobian.row_mut(r).fill(0.0);
                }
            }
        }
        let (twist, desired_jog) = match self.command {
            Command::None => {
                *flags |= StatusCode::NoCommand.flag();
                (Twist::zeros(), None)
            }
            _ if command_expired => {
                *flags |= StatusCode::CommandTimeout.flag();
                (Twist::zeros(), None)
            }
            Command::Twist { frame, twist, .. } => match (frame, tool_rot) {
                (TwistFrame::Tool, Some(r)) => (tool_twist_to_base(&r, &twist), None),
                _ => (twist, None),
            },
            Command::Jog { qdot, .. } => (Twist::zeros(), Some(qdot)),
        };
        // The secondary task moves the arm only while a twist is being tracked: with no
        // command, a jog or a timeout the arm holds still.
        let ns = &self.settings.nullspace;
        let z = (ns.is_on() && !command_expired && matches!(self.command, Command::Twist { .. }))
            .then(|| (ns.target - q).component_mul(&ns.weight) * ns.gain);
        // The solve runs every tick: sigma_min is reported whatever the command.
        let damping = self.settings.damping;
        let j = &self.jacobian;
        let solved = match self.settings.solver {
            SolverKind::Reference => {
                let tasks = mask.iter().filter(|t| **t).count();
                let v = Twist::from_fn(|i, _| if mask[i] { twist[i] } else { 0.0 });
                solve_svd_task(j, n, tasks, &v, &damping).and_then(|s| {
                    if let Some(z) = &z {
                        self.secondary = z - solve_svd_task(j, n, tasks, &(j * z), &damping)?.qdot;
                    }
                    Ok((s.qdot, s.sigma_min, s.damping))
                })
            }
            SolverKind::Fast => {
                let s = self.fast.solve_masked(j, n, &mask, &twist, &damping, z.as_ref());
                if z.is_some() {
                    self.secondary = self.fast.secondary;
                }
                s.map(|s| (s.qdot, s.sigma_min, s.damping))
            }
        };
        match (solved, desired_jog) {
            (Ok((qdot, sigma, lambda)), None) => (qdot, z.is_some(), sigma, lambda),
            (Ok((_, sigma, _)), Some(jog)) => (jog, false, sigma, 0.0),
            // Only reachable through a non-convergent SVD: hold still, say why.
            (Err(_), _) => {
                *flags |= StatusCode::InvalidInput.flag();
                (JointVec::zeros(), false, -1.0, 0.0)
            }
        }
    }

    /// Sets `self.jacobian` to the Jacobian at `q` (base frame, tool point) and returns,
    /// when `need_rot`, the tool rotation. The fast solver uses the closed form when the
    /// robot has one and computes FK only when it must (a tool offset, or a tool-frame
    /// twist); the reference, and every robot without a closed form, use the general
    /// chain (the Jacobian written in place during the walk). In place because the
    /// Jacobian is 384 bytes: returning it costs a memcpy call per tick.
    fn update_jacobian(&mut self, q: &JointVec, need_rot: bool) -> Option<Matrix3<f64>> {
        let j = &mut self.jacobian;
        match (self.settings.solver, self.robot.closed_form) {
            (SolverKind::Fast, Some(cf)) => {
                cf.fill_padded(q, j);
                if !self.tool_offset && !need_rot {
                    return None;
                }
                let f = self.robot.chain.frames(q);
                if self.tool_offset {
                    *j = shift_reference_point(j, &(f.tool_point - f.flange));
                }
                Some(f.tool_rot)
            }
            _ => self.robot.chain.jacobian_into(q, j, need_rot),
        }
    }

    fn reject(&mut self, channel: Channel, reason: RejectReason) -> (Channel, RejectReason) {
        match channel {
            Channel::JointState => self.counters.rejected_joint_state += 1,
            Channel::Twist => self.counters.rejected_twist += 1,
            Channel::Jog => self.counters.rejected_jog += 1,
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

    /// The message to publish when the daemon stops: zero rates, the last status, and
    /// [`crate::contract::FLAG_FINAL`].
    pub fn final_rates(&mut self, now_ns: u64) -> JointRates {
        self.out_seq += 1;
        self.prev_qdot = JointVec::zeros();
        let (command_seq, _) = self.command.seq_stamp();
        let (js_seq, js_stamp) = self.joint_state.map(|j| (j.seq, j.stamp_ns)).unwrap_or((0, 0));
        // Also the last output: the final status reports what was published last.
        self.last = JointRates {
            seq: self.out_seq,
            stamp_ns: now_ns,
            joint_state_seq: js_seq,
            joint_state_stamp_ns: js_stamp,
            command_seq,
            dof: self.robot.dof() as u32,
            status: self.last_status as u32,
            flags: self.last_status.flag() | crate::contract::FLAG_FINAL,
            sigma_min: -1.0,
            scale: 1.0,
            ..JointRates::default()
        };
        self.last
    }
}
