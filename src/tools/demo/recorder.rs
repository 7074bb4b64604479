//! Accumulates the demo's report from what it observes on the contract's services.

use super::SETTLE_S;
use super::report::{DemoReport, PoseReport, SegmentReport};
use crate::config::Config;
use crate::contract::{JointRates, JointState, ServoStatus, StatusCode, TwistFrame};
use crate::histograms::latency::LATENCY_NAMES;
use crate::kinematics::{JointVec, Twist, tool_twist_to_base};
use crate::tools::scenario::{Command, Scenario, SegmentKind};
use crate::tools::sim::SimSummary;

/// Accumulates the report from what the demo observes.
pub(super) struct Recorder<'a> {
    config: &'a Config,
    scenario: &'a Scenario,
    report: DemoReport,
    last_js: Option<(f64, JointVec)>,
    /// Integrated commanded tool point per segment (base frame), the segment index, and
    /// the commanded linear velocity at the previous sample (trapezoidal integration).
    path_ref: Option<(usize, nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)>,
    vel_err: Vec<(f64, f64, u64)>,
    /// Per segment, every (linear, angular) velocity error sample, for the medians.
    vel_samples: Vec<Vec<(f64, f64)>>,
    /// Per segment, the same samples' intervals and velocities, for the lag model.
    tracked: Vec<Vec<Tracked>>,
    /// Every distinct rates sample seen (s since the start, rad/s): the lag model's input.
    rate_log: Vec<(f64, JointVec)>,
    /// The seq of the newest sample in `rate_log`.
    rate_log_seq: Option<u64>,
    pub(super) last_status: Option<StatusCode>,
    last_rates_stamp_ns: u64,
    last_rates_seq: u64,
    pub(super) status: Option<ServoStatus>,
    /// The daemon's newest lag estimate of the run (the motion may end standing still,
    /// which has none).
    lag: Option<super::report::LagReport>,
    /// The simulator's summary is expected (not behind an interface).
    pub(super) sim_expected: bool,
    /// Per segment: the tool pose (base frame) at a pose segment's first joint state, the
    /// anchor its targets are relative to.
    anchors: Vec<Option<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)>>,
    pose_acc: Vec<PoseAcc>,
    /// The obstacles' distances, when the run has a cell to watch.
    pub(super) cell: Option<super::cell::CellWatch>,
}

/// One velocity sample of a twist-like segment: the arm's mean velocity over
/// `[from, to]` (s) as the joints moved, ending at `q`.
#[derive(Clone, Copy, Debug)]
struct Tracked {
    from: f64,
    to: f64,
    q: JointVec,
    commanded: nalgebra::Vector3<f64>,
    achieved: nalgebra::Vector3<f64>,
}

/// Pose tracking in one segment, accumulated.
#[derive(Clone, Debug, Default)]
struct PoseAcc {
    sum_lin2: f64,
    sum_ang2: f64,
    count: u64,
    last: (f64, f64),
    overshoot: f64,
    /// The last time the error was outside the tolerances (s).
    last_outside: Option<f64>,
    samples: u64,
}

impl<'a> Recorder<'a> {
    pub(super) fn new(config: &'a Config, scenario: &'a Scenario) -> Self {
        let segments = scenario
            .segments
            .iter()
            .map(|s| SegmentReport {
                name: s.name.clone(),
                kind: s.kind.as_str().to_string(),
                start_s: s.start,
                duration_s: s.duration,
                ..Default::default()
            })
            .collect();
        Self {
            config,
            scenario,
            report: DemoReport {
                scenario: scenario.name.clone(),
                duration_s: scenario.duration(),
                segments,
                ..Default::default()
            },
            last_js: None,
            path_ref: None,
            vel_err: vec![(0.0, 0.0, 0); scenario.segments.len()],
            vel_samples: vec![Vec::new(); scenario.segments.len()],
            tracked: vec![Vec::new(); scenario.segments.len()],
            rate_log: Vec::new(),
            rate_log_seq: None,
            last_status: None,
            last_rates_stamp_ns: 0,
            last_rates_seq: 0,
            status: None,
            lag: None,
            sim_expected: true,
            anchors: vec![None; scenario.segments.len()],
            pose_acc: vec![PoseAcc::default(); scenario.segments.len()],
            cell: None,
        }
    }

    /// The start pose of pose segment `segment`, once its first joint state came in.
    pub(super) fn pose_anchor(
        &self,
        segment: usize,
    ) -> Option<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)> {
        self.anchors.get(segment).copied().flatten()
    }

    /// Pose segments: the error of the tool pose `frames` against the noise-free target.
    fn pose_sample(
        &mut self,
        idx: usize,
        seg_start: f64,
        t: f64,
        p: nalgebra::Vector3<f64>,
        r: nalgebra::Matrix3<f64>,
    ) {
        let Some((offset, rotation)) = self.scenario.pose_target_at(t) else {
            return;
        };
        let (p0, r0) = *self.anchors[idx].get_or_insert((p, r));
        let target_p = p0 + nalgebra::Vector3::from(offset);
        let target_r = nalgebra::Rotation3::from_scaled_axis(nalgebra::Vector3::from(rotation))
            * nalgebra::Rotation3::from_matrix_unchecked(r0);
        let e_lin = (target_p - p).norm();
        // The angle of target * r^T as the servo reads it: the rotation vector's norm, not
        // nalgebra's acos of (trace - 1) / 2, which rounding past 1 turns to NaN when the
        // two are a few 1e-8 rad apart.
        let e_ang = crate::kinematics::rotation_between(target_r.matrix(), &r).norm();
        let tol = &self.config.servo().pose;
        let fixed = matches!(
            self.scenario.segments[idx].kind,
            SegmentKind::Pose { velocity, .. } if velocity == [0.0; 3]
        );
        let acc = &mut self.pose_acc[idx];
        acc.samples += 1;
        acc.last = (e_lin, e_ang);
        if e_lin > tol.tolerance_linear || e_ang > tol.tolerance_angular {
            acc.last_outside = Some(t - seg_start);
        }
        if t - seg_start >= SETTLE_S {
            acc.sum_lin2 += e_lin * e_lin;
            acc.sum_ang2 += e_ang * e_ang;
            acc.count += 1;
        }
        let o = nalgebra::Vector3::from(offset);
        if fixed && o.norm() > 0.0 {
            // Past the target along the initial error's direction.
            acc.overshoot = acc.overshoot.max((p - target_p).dot(&(o / o.norm())));
        }
    }

    pub(super) fn joint_state(&mut self, t0: u64, js: &JointState) {
        let n = self.config.robot().dof();
        let t = js.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
        let q = crate::kinematics::joint_vec(&js.position[..n]);
        let qv: Vec<f64> = q.iter().take(n).copied().collect();
        if let Some(cell) = &mut self.cell {
            cell.sample(self.config, &q);
        }
        let chain = &self.config.robot().chain;
        if let Some(p) = self.config.robot().closed_form {
            let d = p.singularity_distances(&q);
            let min = |a: Option<f64>, b: f64| Some(a.map_or(b, |a: f64| a.min(b)));
            self.report.wrist_distance_min_m = min(self.report.wrist_distance_min_m, d.wrist);
            self.report.shoulder_distance_min_m = min(self.report.shoulder_distance_min_m, d.shoulder);
            self.report.elbow_distance_min_m = min(self.report.elbow_distance_min_m, d.elbow);
        }
        let Some((idx, seg)) = self.scenario.segment_at(t) else {
            self.last_js = Some((t, q));
            return;
        };
        let sr = &mut self.report.segments[idx];
        if sr.joints_start.is_empty() {
            sr.joints_start = qv.clone();
        }
        sr.joints_end = qv;
        let frames = chain.frames(&q);
        if matches!(seg.kind, SegmentKind::Pose { .. }) {
            let start = seg.start;
            self.pose_sample(idx, start, t, frames.tool_point, frames.tool_rot);
            self.last_js = Some((t, q));
            return;
        }
        // Commanded base-frame twist at t, for twist-like segments.
        let commanded: Option<Twist> = match self.scenario.command_at(t) {
            Some(Command::Twist { frame, twist }) if !matches!(seg.kind, SegmentKind::Nan) => {
                let v = Twist::from_row_slice(&twist);
                Some(if frame == TwistFrame::Tool {
                    tool_twist_to_base(&frames.tool_rot, &v)
                } else {
                    v
                })
            }
            _ => None,
        };
        // Only judge tracking while the servo serves a fresh command on fresh data.
        let serving = matches!(
            self.last_status,
            Some(
                StatusCode::Ok
                    | StatusCode::Scaled
                    | StatusCode::Damped
                    | StatusCode::JointLimit
                    | StatusCode::Ramping
                    | StatusCode::Arrived
            )
        ) && js.stamp_ns.saturating_sub(self.last_rates_stamp_ns) < 20_000_000;
        if commanded.is_some() && !serving {
            sr.untracked_samples += 1;
            self.path_ref = None;
        }
        if let (Some(v), Some((tp, qp)), true) = (commanded, self.last_js, serving) {
            let dt = t - tp;
            if dt > 0.0 {
                // Tool point path against the commanded path, integrated from the segment start.
                let p = frames.tool_point;
                let v_lin: nalgebra::Vector3<f64> = v.fixed_rows::<3>(0).into_owned();
                let reference = match self.path_ref {
                    Some((i, r, v_prev)) if i == idx => r + (v_prev + v_lin) * (0.5 * dt),
                    _ => p,
                };
                self.path_ref = Some((idx, reference, v_lin));
                let err = (p - reference).norm();
                let e = sr.path_error_max_m.get_or_insert(0.0);
                *e = e.max(err);
                // Achieved velocity from consecutive samples.
                if t - seg.start >= SETTLE_S {
                    let qdot = (q - qp) / dt;
                    let achieved = chain.jacobian_from_frames(&frames) * qdot;
                    let d = achieved - v;
                    let acc = &mut self.vel_err[idx];
                    let (lin, ang) = (d.fixed_rows::<3>(0).norm(), d.fixed_rows::<3>(3).norm());
                    acc.0 += lin * lin;
                    acc.1 += ang * ang;
                    acc.2 += 1;
                    self.vel_samples[idx].push((lin, ang));
                    self.tracked[idx].push(Tracked {
                        from: tp,
                        to: t,
                        q,
                        commanded: v_lin,
                        achieved: achieved.fixed_rows::<3>(0).into_owned(),
                    });
                }
            }
        }
        self.last_js = Some((t, q));
    }

    /// A status from the daemon: the newest kept, and its lag estimate if it has one.
    pub(super) fn take_status(&mut self, s: ServoStatus) {
        if s.lag >= 0.0 {
            self.lag = Some(super::report::LagReport {
                lag_s: s.lag,
                dead_time_s: s.lag_dead_time,
                time_constant_s: s.lag_time_constant,
                confidence: s.lag_confidence,
            });
        }
        self.status = Some(s);
    }

    /// A rates sample for the lag model's input only: the demo takes every one it sees
    /// between its ticks here, and judges them (statuses, limits) once a tick.
    pub(super) fn rate_sample(&mut self, t0: u64, r: &JointRates) {
        let n = self.config.robot().dof();
        if self.rate_log_seq == Some(r.seq) || !r.velocity[..n].iter().all(|v| v.is_finite()) {
            return;
        }
        self.rate_log_seq = Some(r.seq);
        let t = r.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
        self.rate_log
            .push((t, crate::kinematics::joint_vec(&r.velocity[..n])));
    }

    pub(super) fn rates(&mut self, t0: u64, r: &JointRates) {
        self.rate_sample(t0, r);
        if r.seq == self.last_rates_seq {
            return;
        }
        self.last_rates_seq = r.seq;
        self.last_rates_stamp_ns = r.stamp_ns;
        let t = r.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
        let n = self.config.robot().dof();
        let limits = &self.config.robot().limits;
        for i in 0..n {
            let v = r.velocity[i];
            if !v.is_finite() {
                self.report.non_finite_rates += 1;
                continue;
            }
            let ratio = v.abs() / limits.velocity[i];
            if ratio > self.report.max_rate_ratio {
                self.report.max_rate_ratio = ratio;
                self.report.max_rate_joint = i;
            }
        }
        if r.sigma_min >= 0.0 {
            let m = self.report.sigma_min_min.get_or_insert(f64::INFINITY);
            *m = m.min(r.sigma_min);
        }
        let status = StatusCode::from_u32(r.status).unwrap_or(StatusCode::InvalidInput);
        if self.last_status != Some(status) {
            self.last_status = Some(status);
            self.report
                .status_transitions
                .push((t, status.name().to_string()));
        }
        if let Some((idx, _)) = self.scenario.segment_at(t) {
            let sr = &mut self.report.segments[idx];
            let name = status.name().to_string();
            if !sr.statuses.contains(&name) {
                sr.statuses.push(name);
            }
            if r.sigma_min >= 0.0 {
                let m = sr.sigma_min_min.get_or_insert(f64::INFINITY);
                *m = m.min(r.sigma_min);
            }
        }
    }

    /// Each twist-like segment's velocity error as the lag estimate predicts it, and what
    /// it leaves unexplained (medians; `lag_model.rs`).
    fn predict_tracking(&mut self, lag: &super::report::LagReport) {
        let chain = &self.config.robot().chain;
        for (sr, samples) in self.report.segments.iter_mut().zip(&self.tracked) {
            if samples.is_empty() {
                continue;
            }
            let intervals: Vec<(f64, f64)> = samples.iter().map(|s| (s.from, s.to)).collect();
            let qdot = super::lag_model::predicted_mean_velocity(
                &self.rate_log,
                lag.dead_time_s,
                lag.time_constant_s,
                &intervals,
            );
            let (mut errors, mut residuals): (Vec<f64>, Vec<f64>) = samples
                .iter()
                .zip(&qdot)
                .map(|(s, qd)| {
                    let v = chain.jacobian_from_frames(&chain.frames(&s.q)) * qd;
                    let v = v.fixed_rows::<3>(0).into_owned();
                    ((v - s.commanded).norm(), (s.achieved - v).norm())
                })
                .unzip();
            sr.linear_velocity_error_lag_model_median = Some(median(&mut errors));
            sr.linear_velocity_lag_model_residual_median = Some(median(&mut residuals));
        }
    }

    /// Each pose segment's errors, and a failure for a fixed target not reached.
    fn pose_reports(&mut self) {
        for (i, acc) in self.pose_acc.iter().enumerate() {
            if acc.samples == 0 {
                continue;
            }
            let seg = &self.scenario.segments[i];
            let fixed = matches!(seg.kind, SegmentKind::Pose { velocity, .. } if velocity == [0.0; 3]);
            let n = acc.count.max(1) as f64;
            let tol = &self.config.servo().pose;
            let arrived = acc.last.0 <= tol.tolerance_linear && acc.last.1 <= tol.tolerance_angular;
            self.report.pose.push(PoseReport {
                segment: seg.name.clone(),
                linear_error_rms_m: (acc.sum_lin2 / n).sqrt(),
                angular_error_rms_rad: (acc.sum_ang2 / n).sqrt(),
                final_linear_error_m: acc.last.0,
                final_angular_error_rad: acc.last.1,
                overshoot_m: fixed.then_some(acc.overshoot.max(0.0)),
                arrived_after_s: arrived.then(|| acc.last_outside.unwrap_or(0.0)),
                samples: acc.samples,
            });
        }
        for p in &self.report.pose {
            if p.overshoot_m.is_some() && p.arrived_after_s.is_none() {
                self.report.failures.push(format!(
                    "pose segment {} did not arrive: final error {:.2} mm, {:.4} rad",
                    p.segment,
                    p.final_linear_error_m * 1e3,
                    p.final_angular_error_rad
                ));
            }
        }
    }

    pub(super) fn finish(mut self, sim: Option<SimSummary>) -> DemoReport {
        for ((sr, (lin, ang, count)), samples) in self
            .report
            .segments
            .iter_mut()
            .zip(self.vel_err.iter())
            .zip(self.vel_samples.iter())
        {
            if *count > 0 {
                sr.linear_velocity_error_rms = Some((lin / *count as f64).sqrt());
                sr.angular_velocity_error_rms = Some((ang / *count as f64).sqrt());
                sr.linear_velocity_error_median =
                    Some(median(&mut samples.iter().map(|s| s.0).collect::<Vec<_>>()));
                sr.angular_velocity_error_median =
                    Some(median(&mut samples.iter().map(|s| s.1).collect::<Vec<_>>()));
            }
        }
        if let Some(lag) = self.lag {
            self.predict_tracking(&lag);
        }
        if let Some(s) = &self.status {
            self.report.lag = self.lag;
            self.report.rejected_joint_state = s.rejected_joint_state;
            self.report.rejected_twist = s.rejected_twist;
            self.report.rejected_jog = s.rejected_jog;
            self.report.rejected_pose = s.rejected_pose;
            self.report.missed_periods = s.missed_periods;
            self.report.ticks = s.ticks;
            self.report.latency_ns = LATENCY_NAMES
                .iter()
                .zip(s.latency.iter())
                .map(|(n, l)| (n.to_string(), *l))
                .collect();
        }
        self.pose_reports();
        let chain = &self.config.robot().chain;
        for g in &mut self.report.segments {
            if !g.joints_start.is_empty() && !g.joints_end.is_empty() {
                let at = |q: &[f64]| chain.moving_frames(&crate::kinematics::joint_vec(q)).tool_point;
                let d = at(&g.joints_end) - at(&g.joints_start);
                g.tool_travel_m = Some([d.x, d.y, d.z]);
            }
        }
        if let Some(cell) = self.cell.take() {
            self.report.obstacles = cell.finish();
            for o in &self.report.obstacles {
                if o.violations > 0 {
                    self.report.failures.push(format!(
                        "{} joint states inside obstacle {}'s security distance ({:.1} mm; nearest {:.1} mm)",
                        o.violations,
                        o.name,
                        o.security_distance_m * 1e3,
                        o.min_distance_m * 1e3
                    ));
                }
            }
        }
        let l = &self.config.robot().limits;
        if l.jerk_limited() {
            self.report.jerk_limits = l.jerk.iter().take(l.dof).copied().collect();
        }
        let r = &mut self.report;
        if r.max_rate_ratio > 1.0 + 1e-9 {
            r.failures.push(format!(
                "joint {} rate at {:.4} x its limit",
                r.max_rate_joint + 1,
                r.max_rate_ratio
            ));
        }
        if r.non_finite_rates > 0 {
            r.failures
                .push(format!("{} non-finite rates", r.non_finite_rates));
        }
        match &sim {
            Some(s) if s.violations.total() > 0 => r.failures.push(format!(
                "the simulator counted limit violations: {:?}",
                s.violations
            )),
            None if self.sim_expected => r.failures.push("no summary from the simulator".into()),
            _ => {}
        }
        r.sim = sim;
        self.report
    }
}

/// The median of a non-empty sample (the upper one of an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
