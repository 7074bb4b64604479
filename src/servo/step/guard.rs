//! The collision guard, between the solve and the output stage: the velocity damper
//! (`collision::project`: the least change of the desired rates that keeps every pair
//! within its influence distance from approaching faster than the damper allows) and the
//! tool speed cap (the whole rate vector scaled so the tool point moves no faster than
//! `servo.tool_speed_limit`).
//!
//! Both run on the desired rates, before the output stage. The stages after them keep
//! what they guarantee, up to the change of the geometry within a tick: the damper's own
//! bounds are `<= 0`, so the velocity stage's common scale `s <= 1` keeps each, and the
//! acceleration and jerk stages move the published rates along the line from the previous
//! ones toward these, each a convex combination of two rate vectors that met the rows
//! (the rows are half-spaces) and the cap (a norm). The null-space motion, which the
//! output stage adds afterwards as a share of it, is kept when the whole of it added
//! still meets every row, and dropped otherwise.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use super::Servo;
use crate::collision::damper::{JointBox, MetricInverse, project_in};
use crate::collision::{OutputMotion, PairRef, evaluate_at};
use crate::contract::StatusCode;
use crate::kinematics::{JointKind, JointVec, MovingFrames};
use nalgebra::Vector3;

/// What the guard saw at the latest tick, for the status.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionReport {
    /// The smallest distance measured (m); infinite when no pair passed the broad phase.
    pub min_distance: f64,
    pub min_pair: Option<PairRef>,
    /// Pairs the exact query ran on, and pairs listed, at the latest tick.
    pub pairs_checked: u32,
    pub pairs_listed: u32,
}

impl Servo {
    /// The desired rates after the damper and the tool speed cap, and whether the
    /// secondary motion may still be added. Flags COLLISION_LIMITED (a damper row changed
    /// the rates) and SCALED (the cap did).
    #[inline]
    pub(super) fn guard(
        &mut self,
        q: &JointVec,
        desired: &JointVec,
        with_secondary: bool,
        flags: &mut u32,
    ) -> (JointVec, bool) {
        let cap = self.settings.tool_speed_limit;
        let checking = self.collision.as_ref().is_some_and(|m| m.is_on());
        if !checking && cap.is_none() {
            return (*desired, with_secondary);
        }
        let frames = self.robot.chain.moving_frames(q);
        let (mut x, mut sec) = (*desired, with_secondary);
        let twist = self.tracks_twist();
        if let Some(model) = self.collision.as_ref().filter(|m| m.is_on()) {
            let eval = &mut self.collision_eval;
            let motion = OutputMotion {
                prev: &self.prev_qdot,
                lag: self.output_lag,
                acceleration: &self.robot.limits.acceleration,
            };
            evaluate_at(model, &self.robot.chain, &frames, &motion, eval);
            self.collision_report = Some(CollisionReport {
                min_distance: eval.min_distance,
                min_pair: eval.min_pair,
                pairs_checked: eval.pairs_checked,
                pairs_listed: eval.pairs_listed,
            });
            if eval.n_rows > 0 {
                let lags = self.shaper.as_ref().map(|s| &s.braking_lag);
                let (up, down) = self.robot.limits.position_caps(q, self.dt, lags);
                let joints = JointBox {
                    up,
                    down,
                    dof: self.robot.dof(),
                };
                let jacobian = &self.jacobian;
                let winv = || {
                    if twist {
                        twist_metric_inverse(jacobian)
                    } else {
                        MetricInverse::identity()
                    }
                };
                let out = project_in(&x, eval.rows(), Some(&joints), winv);
                if out.limited {
                    *flags |= StatusCode::CollisionLimited.flag();
                    self.counters.collision_limited_ticks += 1;
                }
                x = out.qdot;
                // The output stage adds a share s in [0, 1] of the null-space motion: the
                // line from x to x + secondary. Both ends meeting every row and the box, so
                // does every point between (the rows are half-spaces); otherwise none of it.
                let with = x + self.secondary;
                sec &= crate::collision::damper::satisfies(&with, eval.rows(), Some(&joints));
            }
        }
        if let Some(cap) = cap {
            let speed = tool_speed(&self.robot.chain, &frames, &x);
            let with = if sec {
                tool_speed(&self.robot.chain, &frames, &(x + self.secondary))
            } else {
                0.0
            };
            if with > cap {
                sec = false;
            }
            if speed > cap {
                x *= cap / speed;
                *flags |= StatusCode::Scaled.flag();
                self.counters.tool_speed_limited_ticks += 1;
            }
        }
        (x, sec)
    }

    /// What the collision guard measured at the latest tick; `None` when collision
    /// checking is off (or no tick has run).
    pub fn collision_report(&self) -> Option<CollisionReport> {
        self.collision_report
    }

    /// Whether collision checking is on (a body model with something to meet).
    pub fn collision_on(&self) -> bool {
        self.collision.as_ref().is_some_and(|m| m.is_on())
    }
}

/// How many metres a rad/s of the tool's angular velocity weighs against a m/s of its
/// linear one in the damper's metric (the length whose tip speed it is). Long against the
/// arms' bodies, so a contact a hand's length off the tool point is met by a translation
/// of the tool, not by turning it: pressed on into a table, the Panda's tool turns by
/// 0.0002 rad/s (1 m: 0.018 rad/s; tests/integration/obstacles.rs).
pub const ANGULAR_WEIGHT_M: f64 = 3.0;
/// What a rad/s of any joint costs besides its effect on the twist (m): it keeps motion
/// in the null space, and along a task mask's untracked rows, from being free, and `W`
/// invertible at a singularity. Small, so the twist change dominates: pressed into a
/// table, the Panda's tool slides 0.6 mm/s (0.1 m: 5 mm/s).
pub const JOINT_WEIGHT_M: f64 = 0.03;

/// The metric of the damper's projection for a twist command, inverted: `W = J^T S J +
/// mu^2 I` with `S = diag(1, 1, 1, w^2, w^2, w^2)`, the damped least-squares solve's own
/// (its damping replaced by `mu`). In it a change of the rates costs what it changes of
/// the tool's twist: a row stops the approach by the twist change nearest the command's,
/// and the rest of the twist is kept (in the Euclidean joint metric it is not, and an arm
/// pressed into a surface drifts along it).
fn twist_metric_inverse(j: &crate::kinematics::Jacobian) -> MetricInverse {
    let mut sj = *j;
    for r in 3..6 {
        sj.row_mut(r).scale_mut(ANGULAR_WEIGHT_M);
    }
    let w = sj.transpose() * sj + MetricInverse::identity() * (JOINT_WEIGHT_M * JOINT_WEIGHT_M);
    nalgebra::Cholesky::new(w).map_or_else(MetricInverse::identity, |c| c.inverse())
}

/// The tool point's linear speed at rates `qdot` (m/s).
fn tool_speed(chain: &crate::kinematics::Chain, f: &MovingFrames, qdot: &JointVec) -> f64 {
    let mut v = Vector3::zeros();
    for j in 0..chain.dof() {
        let z = f.rot[j].column(2).into_owned();
        v += match chain.kind(j) {
            JointKind::Revolute => z.cross(&(f.tool_point - f.pos[j])) * qdot[j],
            JointKind::Prismatic => z * qdot[j],
        };
    }
    v.norm()
}
