//! The collision layer through the pure step: a simulated robot that follows the
//! published rates exactly (one tick of lag, as the loopback simulator), driven at
//! obstacles, walls and its own body; distances measured with the exact queries on
//! every body, without the broad phase.

use crate::common::{Rng, shipped_toml_with};
use servoloop::collision::distance::{swept_box, swept_halfspace, swept_swept};
use servoloop::collision::{ObstacleShape, SweptSphere};
use servoloop::config::Config;
use servoloop::contract::{JointJogCommand, StatusCode, TwistCommand};
use servoloop::kinematics::JointVec;
use servoloop::servo::step::{Inputs, Servo};

const TICK_NS: u64 = 1_000_000;
const DT: f64 = 1e-3;

/// The Panda's shipped TOML with `extra` appended to its `[collision]` section.
pub(crate) fn panda_with(extra: &str) -> Config {
    let allowed = r#"allowed = [["panda_link1", "panda_link3"], ["panda_link3", "panda_link5"]]"#;
    shipped_toml_with("panda", allowed, &format!("{allowed}\n{extra}"))
}

/// Every body placed at `q` (base frame).
fn placed(config: &Config, q: &JointVec) -> Vec<SweptSphere> {
    let f = config.robot().chain.moving_frames(q);
    config
        .collision()
        .body
        .bodies
        .iter()
        .map(|b| match b.carrier {
            Some(c) => SweptSphere {
                a: f.rot[c] * b.shape.a + f.pos[c],
                b: f.rot[c] * b.shape.b + f.pos[c],
                radius: b.shape.radius,
            },
            None => b.shape,
        })
        .collect()
}

/// The smallest distance of any moving body to obstacle `k` at `q`, every body queried
/// (the base's bodies are not checked against the cell: nothing can move them).
/// The lowest point of the hand's bodies at `q` (m, base z).
pub(crate) fn hand_bottom(config: &Config, q: &JointVec) -> f64 {
    let m = config.collision();
    placed(config, q)
        .iter()
        .zip(&m.body.bodies)
        .filter(|(_, b)| m.body.links[b.link].name == "panda_hand")
        .map(|(p, _)| p.a.z.min(p.b.z) - p.radius)
        .fold(f64::INFINITY, f64::min)
}

fn obstacle_distance(config: &Config, q: &JointVec, k: usize) -> f64 {
    let o = &config.collision().obstacles[k];
    let bodies = &config.collision().body.bodies;
    placed(config, q)
        .iter()
        .zip(bodies)
        .filter(|(_, b)| b.carrier.is_some())
        .map(|(p, _)| p)
        .map(|b| match &o.shape {
            ObstacleShape::Swept(s) => swept_swept(b, s).distance,
            ObstacleShape::HalfSpace { point, normal } => swept_halfspace(b, point, normal).distance,
            ObstacleShape::Box(bx) => swept_box(b, bx).distance,
        })
        .fold(f64::INFINITY, f64::min)
}

/// The smallest distance of any self pair at `q`.
fn self_distance(config: &Config, q: &JointVec) -> f64 {
    servoloop::tools::collision::self_distances(config, q)
        .into_iter()
        .fold(f64::INFINITY, f64::min)
}

/// A servo, a clock, and a robot that moves by the published rates each tick.
pub(crate) struct Sim {
    pub(crate) config: Config,
    pub(crate) servo: Servo,
    pub(crate) q: JointVec,
    pub(crate) now: u64,
    seq: u64,
    /// Every status flag seen.
    pub(crate) flags: u32,
}

pub(crate) enum Cmd {
    Twist([f64; 6]),
    Jog(JointVec),
}

impl Sim {
    pub(crate) fn new(config: Config, q: JointVec) -> Self {
        Self {
            servo: Servo::new(&config),
            config,
            q,
            now: 1_000_000_000,
            seq: 0,
            flags: 0,
        }
    }

    /// One tick: the joint state, the command, the step; the robot moves by the rates.
    pub(crate) fn tick(&mut self, cmd: &Cmd) -> JointVec {
        self.now += TICK_NS;
        self.seq += 1;
        let n = self.config.robot().dof();
        let mut inputs = Inputs {
            joint_state: Some(crate::common::joint_state(self.seq, self.now, &self.q, n)),
            ..Inputs::default()
        };
        match cmd {
            Cmd::Twist(v) => {
                inputs.twist = Some(TwistCommand::new(self.seq, self.now, Default::default(), *v))
            }
            Cmd::Jog(qd) => {
                let mut velocity = [0.0; 8];
                velocity[..n].copy_from_slice(&qd.as_slice()[..n]);
                inputs.jog = Some(JointJogCommand {
                    seq: self.seq,
                    stamp_ns: self.now,
                    dof: n as u32,
                    reserved: 0,
                    velocity,
                });
            }
        }
        let out = self.servo.step(&inputs, self.now);
        self.flags |= out.rates.flags;
        let qdot = servoloop::kinematics::joint_vec(&out.rates.velocity[..n]);
        self.q += qdot * DT;
        qdot
    }

    pub(crate) fn tool(&self) -> nalgebra::Vector3<f64> {
        self.config.robot().chain.moving_frames(&self.q).tool_point
    }
}

/// A table top at height `z` under the hand (a box from x = 0.2 m on, clear of the
/// base column, whose capsule reaches below the mounting plane).
pub(crate) fn table(z: f64) -> String {
    format!(
        "[[collision.obstacles]]\nname = \"table\"\nbox = {{ center = [0.65, 0.0, {}], size = [0.8, 1.2, 0.2] }}\n",
        z - 0.1
    )
}

pub(crate) fn ready() -> JointVec {
    // Franka's ready pose (the Panda's `sim.initial_joints`).
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
    servoloop::kinematics::joint_vec(&[0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4])
}

/// Tolerance on the kept distance: the jerk-limited output lags the damper's target by
/// up to a few ticks at the end of a 0.5 m/s approach (0.5 m/s * 2 ms = 1 mm), and a
/// follower integrating at 1 kHz adds a second-order error far below that.
pub(crate) const KEEP_TOL: f64 = 1.0e-3;

/// At a corner of walls the damper redirects the motion along the free direction, tick
/// after tick, and the output stage follows the moving target with its acceleration and
/// jerk lag: the published rates run behind it, toward the wall the target only just
/// clears. Two things hold that lag off the walls: the rows ask for ten times the previous
/// tick's shortfall on top of the bound (`collision::world::lag_compensated`), and the
/// projection's metric (the twist's) changes only the twist's component into a wall, so
/// the redirected target moves along the walls, not at them. The worst of the 256 seeded
/// runs below stays 0.02 mm outside `d_s` (the test prints it). The tolerance is
/// KEEP_TOL's lag, doubled for two walls.
const CORNER_TOL: f64 = 2.0e-3;

#[test]
fn a_full_speed_twist_at_a_table_stops_at_the_security_distance() {
    let config = panda_with(&table(0.25));
    let ds = config.collision().params.security;
    let mut sim = Sim::new(config, ready());
    let start = obstacle_distance(&sim.config, &sim.q, 0);
    assert!(
        start > 0.1,
        "the table starts beyond the influence distance: {start}"
    );
    let mut min = f64::INFINITY;
    let mut last = start;
    for k in 0..3000 {
        sim.tick(&Cmd::Twist([0.0, 0.0, -2.0, 0.0, 0.0, 0.0]));
        let d = obstacle_distance(&sim.config, &sim.q, 0);
        if std::env::var("DBG").is_ok() && k % 5 == 0 && d < 0.3 {
            let r = sim.servo.collision_report();
            eprintln!(
                "{k} d {d:.4} v {:.3} flags {:b} rep {:?}",
                (last - d) / DT,
                sim.servo.last_output().flags,
                r.map(|r| (r.min_distance, r.pairs_checked))
            );
        }
        last = d;
        min = min.min(d);
    }
    let end = obstacle_distance(&sim.config, &sim.q, 0);
    assert!(min >= ds - KEEP_TOL, "came within {min} m (d_s {ds})");
    assert!(end < ds + 2e-3, "stopped at {end} m, short of d_s {ds}");
    assert!(sim.flags & StatusCode::CollisionLimited.flag() != 0);
    let r = sim.servo.collision_report().expect("collision is on");
    assert!((r.min_distance - end).abs() < 1e-3, "{r:?} vs {end}");
}

/// The tool's speed after `ticks` of `twist` from `q`, with and without the table: motion
/// away from the table or along it is not slowed (to 1%: the issue's bound).
fn speed_with_and_without(q: JointVec, twist: [f64; 6], table_z: f64, ticks: usize) -> (f64, f64, u32) {
    let with = panda_with(&table(table_z));
    let without = crate::common::shipped("panda");
    let speed = |config: Config| {
        let mut sim = Sim::new(config, q);
        for _ in 0..ticks {
            sim.tick(&Cmd::Twist(twist));
        }
        let before = sim.tool();
        sim.tick(&Cmd::Twist(twist));
        ((sim.tool() - before).norm() / DT, sim.flags)
    };
    let (a, flags) = speed(with);
    let (b, _) = speed(without);
    (a, b, flags)
}

#[test]
fn moving_along_or_away_from_a_near_table_keeps_its_speed() {
    let q = ready();
    // The table 5 cm below the hand's lowest point: inside the influence distance.
    let z = hand_bottom(&crate::common::shipped("panda"), &q) - 0.05;
    for (what, twist) in [
        ("along", [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ("across", [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]),
        ("away", [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]),
    ] {
        let (with, without, _) = speed_with_and_without(q, twist, z, 200);
        assert!(without > 0.09, "{what}: the twist moves the tool ({without} m/s)");
        assert!(
            with >= 0.99 * without,
            "{what}: {with} m/s with the table, {without} without"
        );
    }
    // Toward it, the same twist is slowed.
    let (with, without, flags) = speed_with_and_without(q, [0.0, 0.0, -0.1, 0.0, 0.0, 0.0], z, 200);
    assert!(with < 0.9 * without, "toward: {with} vs {without}");
    assert!(flags & StatusCode::CollisionLimited.flag() != 0);
}

#[test]
fn starting_inside_the_security_distance_allows_retreat_and_refuses_approach() {
    let q = ready();
    // The table 1 cm below the hand: inside d_s (2 cm), as after a restart.
    let z = hand_bottom(&crate::common::shipped("panda"), &q) - 0.01;
    let config = panda_with(&table(z));
    let mut sim = Sim::new(config.clone(), q);
    let start = obstacle_distance(&config, &q, 0);
    for _ in 0..500 {
        sim.tick(&Cmd::Twist([0.0, 0.0, -0.2, 0.0, 0.0, 0.0]));
        let d = obstacle_distance(&config, &sim.q, 0);
        // The rows are first order: over a tick a motion along the surface (with the
        // rotation the solve adds) changes the distance by its second-order term,
        // |v|^2 dt^2 / r, micrometres over these 500 ticks.
        assert!(d >= start - 1e-5, "approach refused: {d} < {start}");
    }
    assert!(
        sim.flags & StatusCode::CollisionLimited.flag() != 0,
        "the status says why"
    );
    let mut back = Sim::new(config.clone(), q);
    for _ in 0..500 {
        back.tick(&Cmd::Twist([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]));
    }
    let after = obstacle_distance(&config, &back.q, 0);
    assert!(after > start + 0.05, "retreat works: {start} -> {after}");
}

#[test]
fn a_jog_into_its_own_body_stops_short_of_it() {
    // Find a single-joint jog that folds the arm into itself before its joint limit
    // (checked without the damper), then run it with the damper.
    let config = crate::common::shipped("panda");
    let n = config.robot().dof();
    let ds = config.collision().params.security;
    let mut found = None;
    'search: for j in 0..n {
        for sign in [1.0, -1.0] {
            let mut qd = JointVec::zeros();
            qd[j] = sign * config.robot().limits.velocity[j];
            let mut q = ready();
            for _ in 0..6000 {
                q[j] += qd[j] * DT;
                if q[j] < config.robot().limits.lower[j] || q[j] > config.robot().limits.upper[j] {
                    break;
                }
                if self_distance(&config, &q) < 0.0 {
                    found = Some(qd);
                    break 'search;
                }
            }
        }
    }
    let qd = found.expect("some single-joint jog from the ready pose reaches self-contact");
    let mut sim = Sim::new(config.clone(), ready());
    let mut min = f64::INFINITY;
    for _ in 0..6000 {
        sim.tick(&Cmd::Jog(qd));
        min = min.min(self_distance(&config, &sim.q));
    }
    assert!(min >= ds - KEEP_TOL, "self distance {min} (d_s {ds}), jog {qd:?}");
    assert!(sim.flags & StatusCode::CollisionLimited.flag() != 0);
}

#[test]
fn the_tool_point_stays_inside_the_workspace_box() {
    // A box inside the arm's comfortable reach: near its edge (a stretched arm, near a
    // singularity) the output stage's acceleration limits give the tool less than the
    // damper's assumed deceleration (docs/collision.md, "What the damper guarantees").
    let config = panda_with("workspace = { min = [0.15, -0.2, 0.3], max = [0.45, 0.2, 0.7] }\n");
    let ds = config.collision().params.security;
    let w = config.collision().workspace.unwrap();
    const RUNS: usize = 256;
    let mut rng = Rng::new(29);
    let mut worst = f64::INFINITY;
    for _ in 0..RUNS {
        let mut sim = Sim::new(config.clone(), ready());
        let mut v = rng.vec6(1.0);
        v.fixed_rows_mut::<3>(3).fill(0.0);
        let v = v.normalize();
        for _ in 0..1500 {
            sim.tick(&Cmd::Twist([v[0], v[1], v[2], 0.0, 0.0, 0.0]));
            let p = sim.tool();
            for k in 0..3 {
                worst = worst.min(p[k] - w.min[k] - ds).min(w.max[k] - p[k] - ds);
            }
        }
        assert!(sim.flags & StatusCode::CollisionLimited.flag() != 0);
        if std::env::var("DBG").is_ok() {
            eprintln!(
                "run {v:?} worst so far {worst:.5} tool {:?} flags {:b}",
                sim.tool(),
                sim.flags
            );
        }
    }
    eprintln!("workspace: worst margin {worst:.6} m beyond d_s");
    assert!(
        worst >= -CORNER_TOL,
        "the tool came {} m inside d_s of a wall",
        -worst
    );
}

#[test]
fn the_tool_speed_cap_bounds_the_tool_point_speed() {
    let cap = 0.25;
    let config = shipped_toml_with(
        "panda",
        "command_timeout = 0.1",
        &format!("command_timeout = 0.1\ntool_speed_limit = {cap}"),
    );
    let mut sim = Sim::new(config, ready());
    let (mut fastest, mut chord) = (0.0f64, 0.0f64);
    for _ in 0..1000 {
        let (q, before) = (sim.q, sim.tool());
        let qdot = sim.tick(&Cmd::Twist([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]));
        let j = sim.config.robot().chain.jacobian(&q);
        fastest = fastest.max((j * qdot).fixed_rows::<3>(0).norm());
        chord = chord.max((sim.tool() - before).norm() / DT);
    }
    // The cap holds on the instantaneous speed J(q) qdot, to rounding. Over a tick the
    // tool moves along a curve, not J's line: the chord differs by the second-order term,
    // |qdot|^2 |d2p/dq2| dt / 2, about 1e-3 of the speed here.
    // The cap is applied to this tick's target at this tick's Jacobian; the output stage
    // then moves from the previous rates, capped at the previous Jacobian, toward it, so
    // the published speed can exceed the cap by the Jacobian's change over a tick,
    // |dJ/dq| |qdot| dt, a few 1e-4 of the speed here.
    assert!(fastest <= cap * (1.0 + 2e-3), "tool point at {fastest} m/s");
    assert!(chord <= cap * (1.0 + 2e-3), "tool moved {chord} m/s over a tick");
    assert!(
        fastest >= 0.99 * cap,
        "the cap, not something else, limited it: {fastest}"
    );
    assert!(sim.flags & StatusCode::Scaled.flag() != 0);
}

/// The Panda's shipped TOML, edited by `edit`, loaded with the URDF beside it.
fn panda_edited(edit: impl Fn(String) -> String) -> Config {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots");
    let text = std::fs::read_to_string(dir.join("panda.toml")).unwrap();
    let urdf = format!("urdf = {:?}", dir.join("panda.urdf").display().to_string());
    let text = edit(text.replace("urdf = \"panda.urdf\"", &urdf));
    Config::from_toml(&text, "panda", &Default::default()).unwrap()
}

/// The fast solver and the SVD reference agree through the damper: with the Panda's body
/// model and a table 3 cm under the hand (the damper active), at 20 seeded configurations,
/// both servos held at the configuration and driven down into the table settle on the same
/// rates to 1e-8 rad/s (the solves agree to 1e-9, the damper's ascent stops at 1e-9 m/s of
/// row violation, and a row's gradient is of order 1 m/rad).
#[test]
fn the_fast_solver_agrees_with_the_reference_with_a_body_model_and_obstacles() {
    let mut rng = Rng::new(31);
    let probe = crate::common::shipped("panda");
    let mut limited = 0;
    for _ in 0..20 {
        let mut q = ready();
        for i in 0..7 {
            q[i] += rng.uniform(-0.15, 0.15);
        }
        let z = hand_bottom(&probe, &q) - 0.03;
        let with = |solver: &str| {
            panda_edited(|t| {
                assert_eq!(t.matches("solver = \"fast\"").count(), 1);
                format!(
                    "{}\n{}",
                    t.replace("solver = \"fast\"", &format!("solver = {solver:?}")),
                    table(z)
                )
            })
        };
        let (mut a, mut b) = (Sim::new(with("fast"), q), Sim::new(with("reference"), q));
        let (mut qa, mut qb) = (JointVec::zeros(), JointVec::zeros());
        for _ in 0..300 {
            // Held: the robot does not move, so both servos settle on this geometry.
            a.q = q;
            b.q = q;
            qa = a.tick(&Cmd::Twist([0.05, 0.0, -0.3, 0.0, 0.0, 0.0]));
            qb = b.tick(&Cmd::Twist([0.05, 0.0, -0.3, 0.0, 0.0, 0.0]));
        }
        limited += u32::from(a.servo.last_output().flags & StatusCode::CollisionLimited.flag() != 0);
        assert!(
            (qa - qb).amax() <= 1e-8,
            "rates differ by {} at {q:?}",
            (qa - qb).amax()
        );
    }
    assert!(
        limited >= 15,
        "the damper shaped the rates at only {limited} of 20 configurations"
    );
}

/// Every malformed body, obstacle or parameter is a configuration error naming its key.
#[test]
fn a_malformed_body_or_obstacle_is_refused_naming_its_key() {
    let base = servoloop::config::DEFAULT_CONFIG_TOML;
    for (extra, key) in [
        (
            "[[collision.bodies]]\nlink = \"link9\"\nsphere = { center = [0.0, 0.0, 0.0], radius = 0.1 }\n",
            "collision.bodies[7].link",
        ),
        ("[[collision.bodies]]\nlink = \"link1\"\n", "collision.bodies[7]"),
        (
            "[[collision.bodies]]\nlink = \"link1\"\nsphere = { center = [0.0, 0.0, 0.0], radius = -0.1 }\n",
            "collision.bodies[7].sphere.radius",
        ),
        (
            "[[collision.bodies]]\nlink = \"link1\"\ncapsule = { a = [0.0, 0.0, nan], b = [0.0, 0.0, 0.0], radius = 0.1 }\n",
            "collision.bodies[7].capsule.a",
        ),
        (
            "[[collision.obstacles]]\nname = \"wall\"\nhalfspace = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 0.0] }\n",
            "collision.obstacles[0].halfspace.normal",
        ),
        (
            "[[collision.obstacles]]\nname = \"Wall\"\nsphere = { center = [0.0, 0.0, 0.0], radius = 0.1 }\n",
            "collision.obstacles[0].name",
        ),
        (
            "[[collision.obstacles]]\nname = \"b\"\nbox = { center = [0.0, 0.0, 0.0], size = [0.1, 0.0, 0.1] }\n",
            "collision.obstacles[0].box.size",
        ),
        (
            "[[collision.obstacles]]\nname = \"b\"\nsphere = { center = [0.0, 0.0, 0.0], radius = 0.1 }\nsecurity_distance = 0.2\n",
            "collision.obstacles[0].security_distance",
        ),
        (
            "[[collision.obstacles]]\nname = \"b\"\nsphere = { center = [0.0, 0.0, 0.0], radius = 0.1 }\n[[collision.obstacles]]\nname = \"b\"\nsphere = { center = [1.0, 0.0, 0.0], radius = 0.1 }\n",
            "collision.obstacles[1].name",
        ),
        (
            "[collision.workspace]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 0.0, 1.0]\n",
            "collision.workspace",
        ),
        (
            "[[collision.links]]\nlink = \"link9\"\ninfluence_distance = 0.05\n",
            "collision.links[0].link",
        ),
        ("[[collision.links]]\nlink = \"link2\"\n", "collision.links[0]"),
        (
            "[[collision.links]]\nlink = \"link2\"\nsecurity_distance = 0.2\n",
            "collision.links[0].security_distance",
        ),
        (
            "[[collision.links]]\nlink = \"link2\"\ninfluence_distance = 0.05\n[[collision.links]]\nlink = \"link2\"\ninfluence_distance = 0.06\n",
            "collision.links[1].link",
        ),
    ] {
        let e =
            Config::from_toml(&format!("{base}\n{extra}"), "x.toml", &Default::default()).expect_err(extra);
        assert_eq!(e.key, key, "{extra}: {e}");
        assert!(!e.reason.is_empty());
    }
    let e = Config::from_toml(
        &base.replace(
            "allowed = [[\"base\", \"link2\"]",
            "allowed = [[\"base\", \"link7\"]",
        ),
        "x.toml",
        &Default::default(),
    )
    .expect_err("an unknown allowed link");
    assert_eq!(e.key, "collision.allowed[0]");
    // Through the binary: exit code 2 and the key on stderr.
    let dir = std::env::temp_dir().join(format!("servoloop-collision-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        format!("{base}\n[[collision.obstacles]]\nname = \"w\"\nhalfspace = {{ point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 0.0] }}\n"),
    )
    .unwrap();
    let out = crate::common::servoloop()
        .args(["--config", path.to_str().unwrap(), "check"])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("collision.obstacles[0].halfspace.normal"),
        "{stderr}"
    );
}

/// The randomized sweep (`servoloop collision --sweep`): the real step driving the
/// loopback simulator's robot (its own limit checks, one tick of lag), a twist at the full
/// input speed (2 m/s) straight at a random sphere, capsule, half-space or box in front of
/// the tool, or a single-joint jog at the full velocity limit into the arm's own body.
/// Over 1,000 Panda and 500 UR5e runs no rate breaks a limit, and no distance falls below
/// `d_s` by more than `SWEEP_TOL`: the worst of these runs came 9.7 mm inside it (UR5e, a
/// capsule across the path, which the tool slides around: the output stage's lag, as at a
/// corner); the Panda's stay outside. This is a measured bound, not a guarantee:
/// scripts/collision-sweep.sh runs 100,000 per robot, and docs/collision.md quotes them.
const SWEEP_TOL: f64 = 15.0e-3;

#[test]
fn a_thousand_random_approaches_keep_the_security_distance_and_every_limit() {
    for (robot, runs) in [("panda", 1000), ("ur5e", 500)] {
        let config = crate::common::shipped(robot);
        let r = servoloop::tools::sweep::sweep(&config, runs, 1500, 1);
        eprintln!("{robot}: {r:?}");
        assert_eq!(r.violations.total(), 0, "{robot}: {:?}", r.violations);
        assert!(
            r.worst_margin >= -SWEEP_TOL,
            "{robot}: {} m inside d_s in run {} ({})",
            -r.worst_margin,
            r.worst_run,
            r.worst_kind
        );
        assert!(
            r.limited_runs * 3 >= runs,
            "{robot}: the damper acted in only {} runs",
            r.limited_runs
        );
    }
}

/// A new obstacle list replaces the configured one (what the sweep uses), within the
/// cell's capacity, and only with a body to check.
#[test]
fn a_new_obstacle_table_replaces_the_configured_one_within_its_capacity() {
    use servoloop::servo::step::SetObstaclesError;
    let config = panda_with(&table(0.25));
    let mut sim = Sim::new(config.clone(), ready());
    for _ in 0..3000 {
        sim.tick(&Cmd::Twist([0.0, 0.0, -0.5, 0.0, 0.0, 0.0]));
    }
    let stopped = sim.tool().z;
    // Without the table the same command goes on down.
    assert_eq!(sim.servo.set_obstacles(&[]), Ok(()));
    for _ in 0..200 {
        sim.tick(&Cmd::Twist([0.0, 0.0, -0.5, 0.0, 0.0, 0.0]));
    }
    assert!(sim.tool().z < stopped - 0.02, "{} then {}", stopped, sim.tool().z);
    let o = config.collision().obstacles[0];
    assert_eq!(
        sim.servo.set_obstacles(&[o; 33]),
        Err(SetObstaclesError::TooMany(33))
    );
    // The default robot without its [collision] section has no body.
    let text = servoloop::config::DEFAULT_CONFIG_TOML;
    let bodiless = Config::from_toml(
        &text[..text.find("[collision]").unwrap()],
        "x",
        &Default::default(),
    )
    .unwrap();
    assert!(bodiless.collision().body.bodies.is_empty());
    assert_eq!(
        Servo::new(&bodiless).set_obstacles(&[o]),
        Err(SetObstaclesError::NoBody)
    );
}

/// A link's own distances (`[[collision.links]]`) apply to its bodies' pairs with the cell:
/// the Panda's hand 7 cm above a half-space is within the section's influence distance
/// (10 cm: a row), not within the hand's own 5 cm (no row); an obstacle that gives its
/// own influence distance keeps it (a row again); and the hand's own security distance
/// of 7.5 cm, which the hand is inside, allows no approach at all (the row's bound is 0,
/// where the section's 2 cm allows some).
#[test]
fn a_links_own_distances_apply_to_its_bodies_unless_the_obstacle_gives_its_own() {
    let q = *panda_edited(|t| t).sim_initial();
    let z = hand_bottom(&panda_edited(|t| t), &q) - 0.07;
    let wall = |own: &str| {
        format!(
            "[[collision.obstacles]]\nname = \"floor\"\nhalfspace = {{ point = [0.0, 0.0, {z}], normal = [0.0, 0.0, 1.0] }}\n{own}"
        )
    };
    let hand = |keys: &str| format!("[[collision.links]]\nlink = \"panda_hand\"\n{keys}");
    // The rows on the floor from the hand's bodies, at q.
    let hand_rows = |extra: String| {
        let config = panda_edited(|t| format!("{t}\n{extra}"));
        let m = config.collision();
        let mut eval = servoloop::collision::Evaluation::default();
        servoloop::collision::evaluate(m, &config.robot().chain, &q, &mut eval);
        eval.rows()
            .iter()
            .filter(|r| match r.pair {
                servoloop::collision::PairRef::Obstacle(b, _) => {
                    m.body.links[m.body.bodies[b as usize].link].name == "panda_hand"
                }
                _ => false,
            })
            .map(|r| (r.distance, r.b))
            .collect::<Vec<_>>()
    };
    let plain = hand_rows(wall(""));
    assert!(
        !plain.is_empty(),
        "the hand at 7 cm is within the section's 10 cm"
    );
    let nearest = plain.iter().map(|r| r.0).fold(f64::INFINITY, f64::min);
    assert!(
        (nearest - 0.07).abs() < 1e-9,
        "the hand's nearest body at {nearest} m"
    );
    assert!(
        plain.iter().all(|r| r.1 < 0.0),
        "outside d_s some approach is allowed: {plain:?}"
    );
    assert!(hand_rows(format!("{}{}", wall(""), hand("influence_distance = 0.05\n"))).is_empty());
    let own = hand_rows(format!(
        "{}{}",
        wall("influence_distance = 0.1\n"),
        hand("influence_distance = 0.05\n")
    ));
    assert_eq!(own.len(), plain.len(), "the obstacle's own distance wins");
    let inside = hand_rows(format!("{}{}", wall(""), hand("security_distance = 0.075\n")));
    let nearest_row = inside
        .iter()
        .find(|r| (r.0 - nearest).abs() < 1e-12)
        .expect("a row at the nearest body");
    assert!(
        nearest_row.1 >= 0.0,
        "inside its own d_s the hand may not approach: {inside:?}"
    );
}
