//! `servoloop collision --sweep N`: the collision layer's safety, randomized. Each run
//! drives the servo (the real step) and the loopback simulator's robot (`SimModel`, its
//! limit checks included; it follows the published rates with one tick of lag) at
//! something: a twist at the full input speed straight at a random obstacle placed in
//! front of the tool, or a single-joint jog at the full velocity limit (into the arm's own
//! body, when the joint folds that way). It reports the worst distance below the security
//! distance over all runs and every limit the rates broke.

use crate::collision::model::{Obstacle, ObstacleShape};
use crate::collision::{Evaluation, OrientedBox, SweptSphere, evaluate};
use crate::config::Config;
use crate::contract::{JointJogCommand, JointRates, TwistCommand};
use crate::kinematics::{JointVec, MAX_DOF};
use crate::servo::step::{Inputs, Servo};
use crate::tools::sim::{SimModel, Violations};
use nalgebra::{Matrix3, Vector3};

/// What a sweep found.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SweepReport {
    pub runs: usize,
    /// The smallest `distance - security_distance` seen in any run at any tick (m);
    /// negative: inside the security distance.
    pub worst_margin: f64,
    /// The run it happened in, and what that run did.
    pub worst_run: usize,
    pub worst_kind: String,
    /// The generator's state at the start of the worst run: `replay` runs it again.
    pub worst_state: u64,
    /// Runs in which the damper changed the rates at least once.
    pub limited_runs: usize,
    /// Every limit the published rates broke, over all runs (the simulator's checks).
    pub violations: Violations,
}

/// xorshift64*: a seeded stream, enough for sampling placements (no dependency).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn unit(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }
}

/// A random obstacle whose surface is `gap` from `p` along `dir`.
fn obstacle_at(rng: &mut Rng, p: &Vector3<f64>, dir: &Vector3<f64>, gap: f64, config: &Config) -> Obstacle {
    let params = config.collision().params;
    let shape = match (rng.next() * 4.0) as u32 {
        0 => {
            let r = rng.uniform(0.03, 0.15);
            let c = p + dir * (gap + r);
            ObstacleShape::Swept(SweptSphere {
                a: c,
                b: c,
                radius: r,
            })
        }
        1 => {
            let r = rng.uniform(0.02, 0.08);
            let c = p + dir * (gap + r);
            let axis = dir.cross(&rng.unit()).normalize() * rng.uniform(0.1, 0.4);
            ObstacleShape::Swept(SweptSphere {
                a: c - axis,
                b: c + axis,
                radius: r,
            })
        }
        2 => ObstacleShape::HalfSpace {
            point: p + dir * gap,
            normal: -dir,
        },
        _ => {
            // A box with one face normal to `dir`, `gap` ahead.
            let half = Vector3::new(
                rng.uniform(0.05, 0.3),
                rng.uniform(0.05, 0.3),
                rng.uniform(0.02, 0.2),
            );
            let z = -dir;
            let x = z.cross(&rng.unit()).normalize();
            let rotation = Matrix3::from_columns(&[x, z.cross(&x), z]);
            ObstacleShape::Box(OrientedBox {
                center: p + dir * (gap + half.z),
                rotation,
                half,
            })
        }
    };
    Obstacle {
        shape,
        params,
        own_distances: false,
    }
}

/// Runs `runs` seeded runs of `ticks` ticks each on `config`'s robot.
pub fn sweep(config: &Config, runs: usize, ticks: usize, seed: u64) -> SweepReport {
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let mut report = SweepReport {
        runs,
        worst_margin: f64::INFINITY,
        ..SweepReport::default()
    };
    let mut eval = Evaluation::default();
    for run in 0..runs {
        let state = rng.0;
        let (margin, kind, limited, violations) = one_run(config, &mut rng, run, ticks, &mut eval, None);
        if margin < report.worst_margin {
            report.worst_margin = margin;
            report.worst_run = run;
            report.worst_kind = kind;
            report.worst_state = state;
        }
        report.limited_runs += usize::from(limited);
        let v = &violations;
        let r = &mut report.violations;
        r.velocity += v.velocity;
        r.acceleration += v.acceleration;
        r.jerk += v.jerk;
        r.position += v.position;
        r.non_finite += v.non_finite;
        if r.first_acceleration.is_none() {
            r.first_acceleration.clone_from(&v.first_acceleration);
        }
    }
    report
}

/// Runs the one run that starts from generator state `state` (a report's `worst_state`;
/// `run` its index, which picks twist or jog), writing one line per tick to `trace`.
pub fn replay(config: &Config, state: u64, run: usize, ticks: usize, trace: &mut dyn std::io::Write) -> f64 {
    let mut eval = Evaluation::default();
    one_run(config, &mut Rng(state), run, ticks, &mut eval, Some(trace)).0
}

/// One run: (worst margin, what it did, whether the damper acted, the limits broken).
fn one_run(
    config: &Config,
    rng: &mut Rng,
    run: usize,
    ticks: usize,
    eval: &mut Evaluation,
    mut trace: Option<&mut dyn std::io::Write>,
) -> (f64, String, bool, Violations) {
    let n = config.robot().dof();
    let ds = config.collision().params.security;
    let dt = 1.0 / config.servo().rate_hz;
    let tick_ns = (dt * 1e9).round() as u64;
    let vmax = config.servo().input.max_linear_speed;
    let start = *config.sim_initial();
    let mut worst = f64::INFINITY;
    {
        let mut servo = Servo::new(config);
        let mut sim = SimModel::new(config, start, 0.0, 0);
        let mut model = config.collision().clone();
        let tool = config.robot().chain.moving_frames(&start).tool_point;
        let jog = run % 3 == 2;
        let (kind, twist, qd) = if jog {
            let j = (rng.next() * n as f64) as usize % n;
            let mut qd = JointVec::zeros();
            qd[j] = if rng.next() < 0.5 { 1.0 } else { -1.0 } * config.robot().limits.velocity[j];
            (format!("jog joint {}", j + 1), Vector3::zeros(), qd)
        } else {
            let dir = rng.unit();
            let gap = rng.uniform(0.12, 0.35);
            let o = obstacle_at(rng, &tool, &dir, gap, config);
            let kind = format!("twist at a {}", o.shape.kind());
            // A placement that already touches the arm is no test of an approach.
            model.obstacles = vec![o];
            evaluate(&model, &config.robot().chain, &start, eval);
            if eval.min_distance < config.collision().params.influence {
                model.obstacles.clear();
                (kind, Vector3::zeros(), JointVec::zeros())
            } else {
                let _ = servo.set_obstacles(&model.obstacles);
                (kind, dir * vmax, JointVec::zeros())
            }
        };
        let mut now = 1_000_000_000u64;
        let mut limited = false;
        for k in 0..ticks as u64 {
            now += tick_ns;
            let mut position = [0.0; MAX_DOF];
            position[..n].copy_from_slice(&sim.q.as_slice()[..n]);
            let mut inputs = Inputs {
                joint_state: Some(crate::contract::JointState {
                    seq: k + 1,
                    stamp_ns: now,
                    dof: n as u32,
                    reserved: 0,
                    position,
                    velocity: [0.0; MAX_DOF],
                }),
                ..Inputs::default()
            };
            if jog {
                let mut velocity = [0.0; MAX_DOF];
                velocity[..n].copy_from_slice(&qd.as_slice()[..n]);
                inputs.jog = Some(JointJogCommand {
                    seq: k + 1,
                    stamp_ns: now,
                    dof: n as u32,
                    reserved: 0,
                    velocity,
                });
            } else {
                let v = [twist.x, twist.y, twist.z, 0.0, 0.0, 0.0];
                inputs.twist = Some(TwistCommand::new(k + 1, now, Default::default(), v));
            }
            let out = servo.step(&inputs, now);
            limited |= out.rates.flags & crate::contract::StatusCode::CollisionLimited.flag() != 0;
            let rates: JointRates = out.rates;
            let cmd = sim.check_command(&rates);
            sim.advance(&cmd, dt);
            evaluate(&model, &config.robot().chain, &sim.q, eval);
            let margin = eval.min_distance - ds;
            worst = worst.min(margin);
            if let Some(t) = trace.as_mut() {
                let _ = writeln!(
                    t,
                    "{k} margin {margin:.5} pair {:?} flags {:#x} servo sees {:?} q {:?}",
                    eval.min_pair,
                    out.rates.flags,
                    servo
                        .collision_report()
                        .map(|r| (r.min_distance, r.min_pair, r.pairs_checked)),
                    &sim.q.as_slice()[..n]
                );
            }
        }
        (worst, kind, limited, sim.violations)
    }
}
