//! The simulated robot, pure (tested without IPC): joints integrated from the rates it is
//! sent, through an optional first-order lag and transport delay, its own limits checked
//! on every command (a violation is a servo bug), and measured positions with noise.

use crate::config::{Config, RobotModel};
use crate::contract::{FLAG_FINAL, JointRates, JointState, MAX_JOINTS, StatusCode};
use crate::kinematics::JointVec;

/// Counted limit violations: each is a command the servo should never have sent.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Violations {
    /// The first acceleration violation, described (joint, change, allowed, statuses).
    #[serde(default)]
    pub first_acceleration: Option<String>,
    pub velocity: u64,
    pub acceleration: u64,
    /// Jerk-limited robots: three consecutive commands whose second difference exceeds the
    /// jerk limit (outside the exempt stops).
    #[serde(default)]
    pub jerk: u64,
    pub position: u64,
    pub non_finite: u64,
}

impl Violations {
    pub fn total(&self) -> u64 {
        self.velocity + self.acceleration + self.jerk + self.position + self.non_finite
    }
}

/// The simulated arm. Pure: time enters as `dt`, commands as values.
#[derive(Clone, Debug)]
pub struct SimModel {
    robot: RobotModel,
    /// True joint positions (rad) and actual joint rates (rad/s).
    pub q: JointVec,
    pub qdot: JointVec,
    lag: f64,
    /// Ring buffer of delayed commands, sized at start (no allocation per tick).
    delay_line: Vec<JointVec>,
    delay_pos: usize,
    /// The last accepted command and its seq, for the acceleration check.
    last_cmd: Option<(u64, JointVec)>,
    /// The servo's period (s): consecutive commands may differ by `amax * dt` per seq step.
    servo_dt: f64,
    /// The command before `last_cmd`, when it was not an exempt stop, for the jerk check.
    before_last: Option<(u64, JointVec)>,
    /// Largest jerk seen per joint (rad/s^3).
    pub max_jerk: JointVec,
    pub violations: Violations,
}

impl SimModel {
    pub fn new(config: &Config, initial: JointVec, lag: f64, delay_ticks: usize) -> Self {
        Self {
            robot: config.robot().clone(),
            q: initial,
            qdot: JointVec::zeros(),
            lag,
            delay_line: vec![JointVec::zeros(); delay_ticks],
            delay_pos: 0,
            last_cmd: None,
            servo_dt: 1.0 / config.servo().rate_hz,
            before_last: None,
            max_jerk: JointVec::zeros(),
            violations: Violations::default(),
        }
    }

    /// Checks a command against the robot's limits and counts what it breaks. Returns the
    /// command clamped to what the robot can do. Exempt from the acceleration check: the
    /// daemon's final message and its stale-state stop, which cut to zero by design.
    pub fn check_command(&mut self, r: &JointRates) -> JointVec {
        let n = self.robot.dof();
        let l = &self.robot.limits;
        let mut cmd = JointVec::zeros();
        for i in 0..n.min(MAX_JOINTS) {
            let v = r.velocity[i];
            if !v.is_finite() {
                self.violations.non_finite += 1;
                continue;
            }
            if v.abs() > l.velocity[i] * (1.0 + 1e-9) {
                self.violations.velocity += 1;
            }
            cmd[i] = v.clamp(-l.velocity[i], l.velocity[i]);
        }
        let exempt = r.flags & FLAG_FINAL != 0 || r.status == StatusCode::StaleJointState as u32;
        if let Some((seq, prev)) = self.last_cmd
            && !exempt
            && r.seq > seq
        {
            let steps = (r.seq - seq) as f64;
            for i in 0..n {
                let allowed = l.acceleration[i] * self.servo_dt * steps * (1.0 + 1e-6) + 1e-12;
                if (cmd[i] - prev[i]).abs() > allowed {
                    self.violations.acceleration += 1;
                    if self.violations.first_acceleration.is_none() {
                        self.violations.first_acceleration = Some(format!(
                            "joint {}: {} -> {} rad/s over {steps} servo ticks (allowed {allowed}), seq {}, status {}, flags {:#x}",
                            i + 1,
                            prev[i],
                            cmd[i],
                            r.seq,
                            r.status,
                            r.flags
                        ));
                    }
                    break;
                }
            }
        }
        match (self.before_last, self.last_cmd) {
            (Some((s2, c2)), Some((s1, c1))) if !exempt && s1 == s2 + 1 && r.seq == s1 + 1 => {
                let dt2 = self.servo_dt * self.servo_dt;
                let mut broke = false;
                for i in 0..n {
                    let jerk = (cmd[i] - 2.0 * c1[i] + c2[i]).abs() / dt2;
                    self.max_jerk[i] = self.max_jerk[i].max(jerk);
                    broke |= l.jerk_limited() && jerk > l.jerk[i] * (1.0 + 1e-6) + 1e-6;
                }
                self.violations.jerk += broke as u64;
            }
            _ => {}
        }
        // An exempt stop starts the jerk check afresh (its drop to zero is by design): the
        // first triple checked after it starts at the stop itself.
        self.before_last = if exempt { None } else { self.last_cmd };
        self.last_cmd = Some((r.seq, cmd));
        cmd
    }

    /// Advances the arm by `dt` (s) under command `cmd` (rad/s): transport delay, then the
    /// first-order lag, then integration. A joint that would leave its range stops at the
    /// bound and counts a position violation.
    pub fn advance(&mut self, cmd: &JointVec, dt: f64) {
        let applied = if self.delay_line.is_empty() {
            *cmd
        } else {
            let out = self.delay_line[self.delay_pos];
            self.delay_line[self.delay_pos] = *cmd;
            self.delay_pos = (self.delay_pos + 1) % self.delay_line.len();
            out
        };
        // The first-order lag discretized exactly (the step response of `1 / (1 + s lag)`
        // sampled every `dt`), so its time constant is `lag` whatever the cycle.
        let alpha = if self.lag > 0.0 {
            1.0 - (-dt / self.lag).exp()
        } else {
            1.0
        };
        self.qdot += (applied - self.qdot) * alpha;
        let n = self.robot.dof();
        let l = &self.robot.limits;
        for i in 0..n {
            let next = self.q[i] + self.qdot[i] * dt;
            if next > l.upper[i] || next < l.lower[i] {
                self.violations.position += 1;
                self.q[i] = next.clamp(l.lower[i], l.upper[i]);
                self.qdot[i] = 0.0;
            } else {
                self.q[i] = next;
            }
        }
    }
}

/// Box-Muller on SplitMix64: reproducible noise without a dependency.
pub(super) struct Noise(pub(super) u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// The joint state the simulated encoders report: positions with noise of standard
/// deviation `noise_sd` (rad), the model's velocities.
pub(super) fn measured(
    model: &SimModel,
    n: usize,
    seq: u64,
    stamp_ns: u64,
    noise_sd: f64,
    noise: &mut Noise,
) -> JointState {
    let mut position = [0.0; MAX_JOINTS];
    let mut velocity = [0.0; MAX_JOINTS];
    for i in 0..n {
        let e = if noise_sd > 0.0 {
            noise_sd * noise.gaussian()
        } else {
            0.0
        };
        position[i] = model.q[i] + e;
        velocity[i] = model.qdot[i];
    }
    JointState {
        seq,
        stamp_ns,
        dof: n as u32,
        reserved: 0,
        position,
        velocity,
    }
}
