//! The whole tick's computation, reference vs fast, on the same inputs:
//! `cargo bench --bench step -- step/`.
//!
//! Each iteration is one `Servo::step`: validate a fresh joint state and a base-frame
//! twist, Jacobian, sigma_min, damping, solve, limits, status flags. The joint states
//! follow a smooth path (a 1 kHz servo sees consecutive, nearby configurations), 2,000
//! samples long, cycled; both variants see exactly the same sequence.
//!
//! The jerk-limited output stage and pose tracking, side by side with `step/fast` (the
//! default robot without its jerk limits: the acceleration stage alone): `step/fast_jerk`
//! (its jerk limits on, as shipped) and `step/fast_pose` (jerk limits on, and a pose
//! target instead of the twist, a new one every tick: forward kinematics, the pose error,
//! the feedforward); `step/fast_pose_30hz` the same with a new target every 33rd tick,
//! held in between (a camera's rate at 1 kHz: the per-command work, the validation and
//! the feedforward's update, on one tick in 33).
//!
//! Two more groups show that the fast path stays cheap where it matters most, in the damped
//! region and across the singular set itself (it certifies sigma_min to an absolute width
//! there instead of calling the SVD, see src/solver/fast.rs):
//! - `step_damped/*`: the same path with axis 5 between 0.02 and 0.10 rad (sigma_min about
//!   0.008-0.04, below eps = 0.05: damping on every tick);
//! - `step_singular/*`: axis 5 swinging through zero (|q5| <= 0.03 rad; a quarter of the
//!   ticks have sigma_min below ~5e-3).
//!
//! `pose_floor/*` measures the least a pose tracker adds to a twist step on the default
//! robot, with nothing else around it (no validation, no feedforward, no limits, no
//! shaper), on the same path: the tool pose off the Jacobian (one `sin_cos` of q6 and four
//! cross products), the position error, the rotation error as axis-angle, the two gains and
//! caps. `pose_floor/servoloop` is the step's own arithmetic (`flange_pose`,
//! `rotation_between`); `pose_floor/nalgebra` the textbook form through nalgebra's
//! quaternions (`UnitQuaternion::from_rotation_matrix`, `(target * tool^-1).scaled_axis()`),
//! an independent check that the step's form is not the expensive one. Run beside
//! `step/fast` (`-- 'step/fast$|step/fast_jerk$|pose_floor/'`), it says how much of the
//! issue-15 budget (jerk stage and pose error together at most 15% of `step/fast`) the pose
//! error alone needs.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use servoloop::config::PoseSettings;
use servoloop::config::{Config, Overrides, SolverKind};
use servoloop::contract::{FRAME_BASE, JointState, PoseCommand, TwistCommand};
use servoloop::kinematics::irb1400::Irb1400Params;
use servoloop::kinematics::{Jacobian, JointVec, Twist, joint_vec};
use servoloop::servo::step::{Inputs, Servo, pose_twist};
use std::hint::black_box;

const TICK_NS: u64 = 1_000_000;

/// A smooth path through the workspace, away from the joint limits; `wrist(t)` is axis 5.
fn path(n: usize, wrist: impl Fn(f64) -> f64) -> Vec<[f64; 8]> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            [
                0.3 + 0.5 * (0.7 * t).sin(),
                0.2 + 0.3 * (1.1 * t).sin(),
                -0.3 + 0.3 * (0.9 * t).cos(),
                0.4 + 0.8 * (1.3 * t).sin(),
                wrist(t),
                0.2 + 1.0 * (0.8 * t).cos(),
                0.0,
                0.0,
            ]
        })
        .collect()
}

/// The default robot, or a shipped one (`config/robots/NAME.toml`), with the solver
/// `kind`; `nullspace: false` switches the shipped null-space task off, so the step is the
/// same work as the default robot's (a tracked twist, nothing else).
fn config(robot: Option<&str>, kind: SolverKind, nullspace: bool) -> Config {
    config_jerk(robot, kind, nullspace, false)
}

/// As `config`; `jerk: false` strips the robot's jerk limits (the baseline every figure
/// before the jerk stage was measured on). The variants are edits of the parsed TOML
/// table, by key, each checked to have found its key: a reformatted file cannot silently
/// bench the wrong variant.
fn config_jerk(robot: Option<&str>, kind: SolverKind, nullspace: bool, jerk: bool) -> Config {
    let overrides = Overrides {
        solver: Some(kind),
        ..Overrides::default()
    };
    let (mut table, name): (toml::Table, &str) = match robot {
        None => (servoloop::config::DEFAULT_CONFIG_TOML.parse().unwrap(), "bench"),
        Some(name) => {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots");
            let text = std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap();
            let mut table: toml::Table = text.parse().unwrap();
            let urdf = dir.join(format!("{name}.urdf")).display().to_string();
            let robot = table["robot"].as_table_mut().unwrap();
            assert!(
                robot.insert("urdf".into(), urdf.into()).is_some(),
                "{name}: robot.urdf"
            );
            (table, name)
        }
    };
    // The default robot has no null-space task to switch off.
    if !nullspace && let Some(ns) = table.get_mut("servo").and_then(|s| s.get_mut("nullspace")) {
        let ns = ns.as_table_mut().unwrap();
        assert!(
            ns.insert("gain".into(), 0.0.into()).is_some(),
            "{name}: servo.nullspace.gain"
        );
    }
    if !jerk {
        strip_jerk_limits(&mut table);
    }
    // The shipped body models are switched off: these variants measure the step as it
    // was before the collision layer (`fast_panda_collision` measures it with one).
    let collision = table.get_mut("collision").and_then(|c| c.as_table_mut());
    assert!(collision.is_some(), "{name}: a [collision] section");
    if let Some(c) = collision {
        c.insert("self_collision".into(), false.into());
    }
    let text = toml::to_string(&table).unwrap();
    let c = Config::from_toml(&text, name, &overrides).unwrap();
    assert!(!c.collision().is_on(), "{name}: collision left on");
    assert_eq!(c.robot().limits.jerk_limited(), jerk, "{name}: jerk limits");
    assert!(
        nullspace || !c.servo().nullspace.is_on(),
        "{name}: null space left on"
    );
    c
}

/// Removes every `jerk_limit` key: in `[[joints]]` (a DH robot) and in
/// `[joint_limits.NAME]` (a URDF robot's limit overrides).
fn strip_jerk_limits(table: &mut toml::Table) {
    if let Some(joints) = table.get_mut("joints").and_then(|j| j.as_array_mut()) {
        for j in joints {
            j.as_table_mut().unwrap().remove("jerk_limit");
        }
    }
    if let Some(limits) = table.get_mut("joint_limits").and_then(|l| l.as_table_mut()) {
        for (_, l) in limits.iter_mut() {
            l.as_table_mut().unwrap().remove("jerk_limit");
        }
    }
}

/// A smooth path around a shipped robot's simulator start pose (0.2-0.3 rad swings, inside
/// every range), the same kind of motion as `path`.
fn robot_path(c: &Config, n: usize) -> Vec<[f64; 8]> {
    let q0 = c.sim_initial();
    let dof = c.robot().dof();
    (0..n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            std::array::from_fn(|i| {
                if i < dof {
                    q0[i] + 0.25 * (0.5 * t * (1.0 + 0.3 * i as f64) + i as f64).sin()
                } else {
                    0.0
                }
            })
        })
        .collect()
}

fn bench_one(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    config: &Config,
    positions: &[[f64; 8]],
) {
    bench_command(group, name, config, positions, None);
}

/// One step per iteration; `pose_every: Some(k)`: a pose target instead of the twist, a new
/// one every `k`th tick (held in between, as the daemon's receive gives the step nothing
/// new), 1 cm (along base x) and 0.05 rad (about base z) from the tool pose of the joint
/// state it was sent with, so the twist it becomes is of the twist benchmark's size
/// (5 cm/s, 0.25 rad/s): a tracking servo in steady state (same validation and solve; the
/// tool pose, the pose error and the feedforward on top).
fn bench_command(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    config: &Config,
    positions: &[[f64; 8]],
    pose_every: Option<usize>,
) {
    let targets: Vec<([f64; 3], [f64; 4])> = positions
        .iter()
        .map(|q| {
            let f = config
                .robot()
                .chain
                .frames(&servoloop::kinematics::joint_vec(&q[..config.robot().dof()]));
            let r = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.05)
                * nalgebra::UnitQuaternion::from_rotation_matrix(
                    &nalgebra::Rotation3::from_matrix_unchecked(f.tool_rot),
                );
            (
                [f.tool_point.x + 0.01, f.tool_point.y, f.tool_point.z],
                [r.i, r.j, r.k, r.w],
            )
        })
        .collect();
    let mut s = Servo::new(config);
    let dof = config.robot().dof() as u32;
    let mut k = 0usize;
    let mut now = 1_000_000_000u64;
    group.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            now += TICK_NS;
            let position = positions[k % positions.len()];
            let (target, orientation) = targets[k % positions.len()];
            // Built in place, not by `twist_inputs` and a struct update: the harness's own
            // copies would be timed with the step.
            let inputs = Inputs {
                joint_state: Some(JointState {
                    seq: k as u64,
                    stamp_ns: now,
                    dof,
                    reserved: 0,
                    position,
                    velocity: [0.0; 8],
                }),
                twist: pose_every.is_none().then_some(TwistCommand {
                    seq: k as u64,
                    stamp_ns: now,
                    frame: FRAME_BASE,
                    reserved: 0,
                    linear: [0.05, -0.02, 0.03],
                    angular: [0.0, 0.1, 0.2],
                }),
                jog: None,
                pose: pose_every
                    .filter(|every| k.is_multiple_of(*every))
                    .map(|_| PoseCommand {
                        seq: k as u64,
                        stamp_ns: now,
                        frame: 0,
                        reserved: 0,
                        position: target,
                        orientation,
                    }),
            };
            // By reference: moving the 160-byte output into black_box would add a
            // memcpy call that is the harness's, not the step's.
            let out = s.step(black_box(&inputs), now);
            black_box(&out);
        })
    });
}

/// Tick `k`'s inputs: the joint state `position` and the benchmarks' twist (5 cm/s,
/// 0.25 rad/s, base frame), both stamped `now`; what `bench_command` builds in place.
fn twist_inputs(k: u64, now: u64, dof: u32, position: [f64; 8]) -> Inputs {
    Inputs {
        joint_state: Some(JointState {
            seq: k,
            stamp_ns: now,
            dof,
            reserved: 0,
            position,
            velocity: [0.0; 8],
        }),
        twist: Some(TwistCommand {
            seq: k,
            stamp_ns: now,
            frame: FRAME_BASE,
            reserved: 0,
            linear: [0.05, -0.02, 0.03],
            angular: [0.0, 0.1, 0.2],
        }),
        jog: None,
        pose: None,
    }
}

/// The tool point at each position of a Panda `path` (base frame).
fn panda_tool_points<'a>(c: &'a Config, path: &'a [[f64; 8]]) -> impl Iterator<Item = Vector3<f64>> + 'a {
    path.iter().map(|q| {
        c.robot()
            .chain
            .moving_frames(&servoloop::kinematics::joint_vec(&q[..7]))
            .tool_point
    })
}

/// The Panda of `fast_panda` with its shipped body model (self-collision on) and five
/// obstacles around
/// `robot_path`'s motion: a table 10 cm under the hand's lowest point on the path, a wall
/// behind the base, a sphere and a pole beside the arm, a box above it. 99 pairs are
/// listed (44 self pairs, 11 moving bodies x 5 obstacles).
fn panda_collision(path: &[[f64; 8]]) -> Config {
    let table = panda_collision_table(path);
    let c = Config::from_toml(&toml::to_string(&table).unwrap(), "panda", &Overrides::default()).unwrap();
    assert!(c.collision().is_on());
    c
}

/// `panda_collision`'s configuration as a TOML table.
fn panda_collision_table(path: &[[f64; 8]]) -> toml::Table {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots");
    let text = std::fs::read_to_string(dir.join("panda.toml")).unwrap();
    let mut table: toml::Table = text.parse().unwrap();
    let urdf = dir.join("panda.urdf").display().to_string();
    table["robot"]
        .as_table_mut()
        .unwrap()
        .insert("urdf".into(), urdf.into());
    // The same step as `fast_panda` (no jerk limits, no null-space task), plus the body.
    strip_jerk_limits(&mut table);
    let ns = table["servo"]["nullspace"].as_table_mut().unwrap();
    assert!(ns.insert("gain".into(), 0.0.into()).is_some());
    let plain = Config::from_toml(&toml::to_string(&table).unwrap(), "panda", &Overrides::default()).unwrap();
    let low = panda_tool_points(&plain, path)
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let obstacles: toml::Value = toml::from_str::<toml::Table>(&format!(
        r#"obstacles = [
            {{ name = "table", box = {{ center = [0.6, 0.0, {}], size = [0.8, 1.2, 0.1] }} }},
            {{ name = "wall", halfspace = {{ point = [-0.3, 0.0, 0.0], normal = [1.0, 0.0, 0.0] }} }},
            {{ name = "ball", sphere = {{ center = [0.3, 0.4, 0.5], radius = 0.1 }} }},
            {{ name = "pole", capsule = {{ a = [0.2, -0.45, 0.0], b = [0.2, -0.45, 1.0], radius = 0.04 }} }},
            {{ name = "shelf", box = {{ center = [0.4, 0.0, 1.2], size = [0.4, 0.6, 0.05] }} }},
        ]"#,
        low - 0.15 - 0.05
    ))
    .unwrap()["obstacles"]
        .clone();
    table["collision"]
        .as_table_mut()
        .unwrap()
        .insert("obstacles".into(), obstacles);
    table
}

/// `panda_collision`'s cell plus a wall facing the benchmark's twist (+x): a half-space
/// 4 cm beyond the hand's farthest reach along x on `path`, so its bodies are within the
/// influence distance (10 cm) over most of the path and approaching it.
fn panda_pressed(path: &[[f64; 8]]) -> Config {
    let base = panda_collision(path);
    let reach = panda_tool_points(&base, path)
        .map(|p| p.x)
        .fold(f64::NEG_INFINITY, f64::max);
    let mut table = panda_collision_table(path);
    let front: toml::Table = toml::from_str(&format!(
        "name = \"front\"\nhalfspace = {{ point = [{}, 0.0, 0.0], normal = [-1.0, 0.0, 0.0] }}",
        reach + 0.04 + 0.05
    ))
    .unwrap();
    table["collision"]["obstacles"]
        .as_array_mut()
        .unwrap()
        .push(front.into());
    let text = toml::to_string(&table).unwrap();
    let c = Config::from_toml(&text, "panda", &Overrides::default()).unwrap();
    assert_eq!(c.collision().obstacles.len(), 6);
    c
}

/// The share of ticks on `path` (the benchmark's inputs) where the damper changed the
/// rates.
fn limited_share(config: &Config, path: &[[f64; 8]]) -> f64 {
    let mut s = Servo::new(config);
    let mut now = 1_000_000_000u64;
    for (k, position) in path.iter().enumerate() {
        now += TICK_NS;
        s.step(&twist_inputs(k as u64 + 1, now, 7, *position), now);
    }
    s.counters.collision_limited_ticks as f64 / path.len() as f64
}

/// How many pairs a tick lists and checks exactly (after the broad phase), on average
/// over `path`, printed beside the benchmark so its per-pair cost can be read off.
fn pairs_on_path(config: &Config, path: &[[f64; 8]]) -> (f64, f64) {
    let mut e = servoloop::collision::Evaluation::default();
    let (mut listed, mut checked) = (0u64, 0u64);
    for q in path {
        servoloop::collision::evaluate(
            config.collision(),
            &config.robot().chain,
            &servoloop::kinematics::joint_vec(&q[..7]),
            &mut e,
        );
        listed += u64::from(e.pairs_listed);
        checked += u64::from(e.pairs_checked);
    }
    (
        listed as f64 / path.len() as f64,
        checked as f64 / path.len() as f64,
    )
}

fn bench_group(c: &mut Criterion, group_name: &str, positions: &[[f64; 8]], robots: bool) {
    let mut group = c.benchmark_group(group_name);
    // Without jerk limits: the same work as before they existed (see `fast_jerk`).
    for (name, kind) in [("reference", SolverKind::Reference), ("fast", SolverKind::Fast)] {
        bench_one(&mut group, name, &config(None, kind, false), positions);
    }
    if robots {
        // The output stage and pose tracking, beside `fast` (which has no jerk limits).
        let jerk = config_jerk(None, SolverKind::Fast, false, true);
        bench_command(&mut group, "fast_jerk", &jerk, positions, None);
        bench_command(&mut group, "fast_pose", &jerk, positions, Some(1));
        // A camera's rate: a new target every 33rd tick of a 1 kHz loop (30 Hz).
        bench_command(&mut group, "fast_pose_30hz", &jerk, positions, Some(33));
        // Every chain through the general kinematics (no closed form), the same work per
        // tick as `fast` (a tracked twist); and the Panda with its shipped null-space task
        // on (`fast_panda_nullspace`: a second solve, the projection and the share).
        for (name, robot, kind, nullspace) in [
            ("fast_ur5e", "ur5e", SolverKind::Fast, false),
            ("fast_panda", "panda", SolverKind::Fast, false),
            ("fast_iiwa14", "iiwa14", SolverKind::Fast, false),
            ("reference_panda", "panda", SolverKind::Reference, false),
            ("fast_panda_nullspace", "panda", SolverKind::Fast, true),
        ] {
            let c = config(Some(robot), kind, nullspace);
            bench_one(&mut group, name, &c, &robot_path(&c, 2000));
        }
        // `fast_panda` with its body model and five obstacles: the collision layer's cost.
        let plain = config(Some("panda"), SolverKind::Fast, false);
        let path = robot_path(&plain, 2000);
        let c = panda_collision(&path);
        let (listed, checked) = pairs_on_path(&c, &path);
        eprintln!(
            "step/fast_panda_collision: {listed:.1} pairs listed, {checked:.1} checked exactly per tick (mean over the path)"
        );
        bench_one(&mut group, "fast_panda_collision", &c, &path);
        // The same with a wall where the twist goes (+x), near enough that the damper
        // changes the rates on most ticks: the projection's cost (the metric's Cholesky,
        // the ascent's sweeps) on top of the checks.
        let pressed = panda_pressed(&path);
        let limited = limited_share(&pressed, &path);
        eprintln!(
            "step/fast_panda_pressed: the damper changed the rates on {:.0}% of ticks",
            limited * 100.0
        );
        bench_one(&mut group, "fast_panda_pressed", &pressed, &path);
    }
    group.finish();
}

fn bench_step(c: &mut Criterion) {
    bench_group(c, "step", &path(2000, |t| 0.9 + 0.4 * (0.5 * t).sin()), true);
    bench_group(
        c,
        "step_damped",
        &path(2000, |t| 0.06 + 0.04 * (3.0 * t).sin()),
        false,
    );
    bench_group(
        c,
        "step_singular",
        &path(2000, |t| 0.03 * (std::f64::consts::TAU * 0.5 * t).sin()),
        false,
    );
}

/// `pose_floor/servoloop`'s body, out of line so that callgrind can count it
/// (`--toggle-collect='step::pose_error_floor'`): the tool pose (base frame, off the
/// closed-form Jacobian), then the step's `pose_twist` (the errors, the arrival test, the
/// capped twist).
#[inline(never)]
fn pose_error_floor(
    cf: &Irb1400Params,
    p: &PoseSettings,
    q: &JointVec,
    j: &Jacobian,
    target: &(Vector3<f64>, Matrix3<f64>),
) -> Twist {
    let (rot, point) = cf.flange_pose(q, j);
    // The step's own tracker, without the feedforward (a fixed target): the same
    // function `Servo::step` calls.
    let mut flags = 0;
    let still = (Vector3::zeros(), Vector3::zeros());
    let orientation = Rotation3::from_matrix_unchecked(target.1);
    let (twist, _) = pose_twist(
        p,
        &still,
        &(rot, point),
        (&target.0, &orientation, 0),
        0,
        &mut flags,
    );
    twist
}

/// The same twist by the textbook route: the tool's rotation as a quaternion, the error
/// as `(target * tool^-1).scaled_axis()`.
#[inline(never)]
fn pose_error_textbook(
    cf: &Irb1400Params,
    p: &PoseSettings,
    q: &JointVec,
    j: &Jacobian,
    target: &(Vector3<f64>, UnitQuaternion<f64>),
) -> Twist {
    let (rot, point) = cf.flange_pose(q, j);
    let tool = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot));
    let e_lin = target.0 - point;
    capped_twist(p, &e_lin, &(target.1 * tool.inverse()).scaled_axis())
}

/// The twist (m/s, rad/s; base frame) of the errors (m, rad): each times its gain, scaled
/// down to its speed cap when longer (the step's cap: the square root only then).
#[inline(always)]
fn capped_twist(p: &PoseSettings, e_lin: &Vector3<f64>, e_rot: &Vector3<f64>) -> Twist {
    let cap = |v: Vector3<f64>, max: f64| {
        let n2 = v.norm_squared();
        if n2 > max * max { v * (max / n2.sqrt()) } else { v }
    };
    let v = cap(e_lin * p.gain_linear, p.max_linear_speed);
    let w = cap(e_rot * p.gain_angular, p.max_angular_speed);
    Twist::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// `pose_floor/*`: the path of `step/*`, its Jacobians computed beforehand (the twist step
/// computes them anyway), each target 1 cm and 0.05 rad from the tool pose as in
/// `step/fast_pose`.
fn bench_pose_floor(c: &mut Criterion) {
    let config = config(None, SolverKind::Fast, false);
    let cf = config
        .robot()
        .closed_form
        .expect("the default robot has a closed form");
    let p = config.servo().pose;
    let samples: Vec<(JointVec, Jacobian, Vector3<f64>, UnitQuaternion<f64>)> =
        path(2000, |t| 0.9 + 0.4 * (0.5 * t).sin())
            .iter()
            .map(|q| {
                let q = joint_vec(&q[..6]);
                let mut j = Jacobian::zeros();
                cf.fill_padded(&q, &mut j);
                let (rot, point) = cf.flange_pose(&q, &j);
                let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05)
                    * UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot));
                (q, j, point + Vector3::new(0.01, 0.0, 0.0), r)
            })
            .collect();
    let matrices: Vec<(Vector3<f64>, Matrix3<f64>)> = samples
        .iter()
        .map(|(_, _, point, r)| (*point, *r.to_rotation_matrix().matrix()))
        .collect();
    // The two forms are one computation: the same twist on every sample (1e-12 m/s and
    // rad/s: the rotation error's series and nalgebra's acos differ by rounding).
    for ((q, j, point, r), m) in samples.iter().zip(&matrices) {
        let a = pose_error_floor(&cf, &p, q, j, m);
        let b = pose_error_textbook(&cf, &p, q, j, &(*point, *r));
        assert!(
            (a - b).amax() < 1e-12,
            "pose_floor forms disagree: {a} against {b}"
        );
    }
    let mut group = c.benchmark_group("pose_floor");
    let mut k = 0usize;
    group.bench_function("servoloop", |b| {
        b.iter(|| {
            k = (k + 1) % samples.len();
            let (q, j, ..) = &samples[k];
            black_box(pose_error_floor(
                &cf,
                &p,
                black_box(q),
                black_box(j),
                black_box(&matrices[k]),
            ))
        })
    });
    group.bench_function("nalgebra", |b| {
        b.iter(|| {
            k = (k + 1) % samples.len();
            let (q, j, point, r) = &samples[k];
            black_box(pose_error_textbook(
                &cf,
                &p,
                black_box(q),
                black_box(j),
                black_box(&(*point, *r)),
            ))
        })
    });
    group.finish();
}

criterion_group!(group, bench_step, bench_pose_floor);
criterion_main!(group);
