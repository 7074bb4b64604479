//! The robot library and general chains: every shipped URDF robot's kinematics checked
//! against finite differences, the propagation recursions and the manufacturers' published
//! zero poses; the IRB 1400 from its DH table against its URDF export; the fast solve
//! against the SVD on every shipped robot (random, near-singular, trajectories), on a
//! shorter chain and on a masked task; the null-space task.

use crate::common::{Rng, SHIPPED, shipped, shipped_toml_with, vee};
use crate::fast_solver::{Compare, new_cmp};
use nalgebra::Vector3;
use servoloop::config::Config;
use servoloop::contract::{StatusCode, TwistCommand};
use servoloop::kinematics::irb1400::reference_dh;
use servoloop::kinematics::{Chain, Jacobian, JointVec, Twist, joint_vec};
use servoloop::servo::step::{Inputs, Servo};
use servoloop::solver::fast::FastSolver;
use servoloop::solver::{Damping, solve_svd_task};

/// Central differences of FK, h = 1e-6: truncation ~ h^2 |p'''| ~ 1e-12 (arms of ~1 m),
/// rounding ~ 1e-16 / h = 1e-10, so 1e-8 has two orders of margin and still catches a
/// wrong entry (O(0.01) or more).
fn assert_fd_jacobian(chain: &Chain, q: &JointVec, what: &str) {
    let j = chain.jacobian(q);
    let h = 1e-6;
    for i in 0..chain.dof() {
        let mut qp = *q;
        let mut qm = *q;
        qp[i] += h;
        qm[i] -= h;
        let (rp, pp) = chain.forward(&qp);
        let (rm, pm) = chain.forward(&qm);
        let dp = (pp - pm) / (2.0 * h);
        // dR/dq R^T = [w]x, from the two sides' relative rotation.
        let w = vee(&(rp * rm.transpose())) / (2.0 * h);
        for k in 0..3 {
            assert!(
                (j[(k, i)] - dp[k]).abs() < 1e-8,
                "{what}: linear row {k} col {i}: {} vs {}",
                j[(k, i)],
                dp[k]
            );
            assert!(
                (j[(k + 3, i)] - w[k]).abs() < 1e-8,
                "{what}: angular row {k} col {i}"
            );
        }
    }
}

#[test]
fn every_shipped_robot_jacobian_is_the_derivative_of_its_fk() {
    for name in SHIPPED {
        let c = shipped(name);
        let mut rng = Rng::new(100);
        for _ in 0..300 {
            let q = rng.joints_in_range(&c);
            assert_fd_jacobian(&c.robot().chain, &q, name);
        }
    }
}

/// The outward velocity and inward force recursions (independent of the Jacobian's
/// column formula) give `J qdot` and `J^T F`: sums of a few O(1) products, 1e-12.
#[test]
fn propagations_match_the_jacobian_on_every_shipped_robot() {
    for name in SHIPPED {
        let c = shipped(name);
        let chain = &c.robot().chain;
        let mut rng = Rng::new(101);
        for _ in 0..300 {
            let q = rng.joints_in_range(&c);
            let qd = rng.angles(chain.dof());
            let f = rng.vec6(10.0);
            let j = chain.jacobian(&q);
            assert!(
                (chain.propagate_velocity(&q, &qd) - j * qd).abs().max() < 1e-12,
                "{name}"
            );
            assert!(
                (chain.propagate_wrench(&q, &f) - j.transpose() * f).abs().max() < 1e-11,
                "{name}"
            );
        }
    }
}

/// The tool point at q = 0 is where the manufacturers' published dimensions put it
/// (1e-12 m: the files hold the very numbers, so only rounding differs).
#[test]
fn zero_poses_match_the_published_dimensions() {
    let cases = [
        // UR5e: x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
        (
            "ur5e",
            Vector3::new(-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997),
        ),
        // Panda: x = a7, z = d1 + d3 + d5 - d_flange - TCP (the hand points down).
        (
            "panda",
            Vector3::new(0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107 - 0.1034),
        ),
        // iiwa 14: straight up, 360 + 420 + 400 + 126 mm.
        ("iiwa14", Vector3::new(0.0, 0.0, 0.36 + 0.42 + 0.40 + 0.126)),
        // IRB 1400: the reference page's (955, 0, 1195) mm.
        ("irb1400", Vector3::new(0.955, 0.0, 1.195)),
    ];
    for (name, want) in cases {
        let c = shipped(name);
        let (_, p) = c.robot().chain.forward(&JointVec::zeros());
        assert!((p - want).norm() < 1e-12, "{name}: {p} vs {want}");
    }
}

/// The IRB 1400 from its DH table and from the URDF export of the same table: same FK and
/// Jacobian to 1e-12 (the export writes each row as xyz/rpy with round-trip floats; the
/// rest is rounding of products of O(1) numbers).
#[test]
fn irb1400_dh_table_and_urdf_export_agree() {
    let dh = crate::common::irb1400();
    let urdf = shipped("irb1400");
    assert_eq!(dh.robot().joint_names, urdf.robot().joint_names);
    assert_eq!(dh.robot().limits, urdf.robot().limits);
    let mut rng = Rng::new(102);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        let q = rng.angles(6);
        let (ja, jb) = (dh.robot().chain.jacobian(&q), urdf.robot().chain.jacobian(&q));
        worst = worst.max((ja - jb).abs().max());
        let ((ra, pa), (rb, pb)) = (dh.robot().chain.forward(&q), urdf.robot().chain.forward(&q));
        assert!((ra - rb).abs().max() < 1e-12 && (pa - pb).abs().max() < 1e-12);
    }
    assert!(worst < 1e-12, "max |J_dh - J_urdf| = {worst:e}");
    // And the DH table itself is the reference page's.
    assert_eq!(reference_dh().len(), urdf.robot().dof());
}

/// A hand-written URDF with a prismatic and a continuous joint, off-axis joint axes and
/// fixed joints in between: FD Jacobian, prismatic columns `[axis; 0]`, no position bound
/// on the continuous joint.
#[test]
fn prismatic_continuous_and_skewed_axes() {
    let urdf = r#"<robot name="Gantry Arm">
      <link name="world"/><link name="carriage"/><link name="mount"/><link name="arm"/>
      <link name="forearm"/><link name="tip"/><link name="camera"/>
      <joint name="rail" type="prismatic"><parent link="world"/><child link="carriage"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/><axis xyz="1 1 0"/>
        <limit lower="-0.5" upper="0.5" velocity="0.3" effort="1"/></joint>
      <joint name="bracket" type="fixed"><parent link="carriage"/><child link="mount"/>
        <origin xyz="0 0 0.2" rpy="0 1.5707963267948966 0"/></joint>
      <joint name="spin" type="continuous"><parent link="mount"/><child link="arm"/>
        <origin xyz="0 0 0.05"/><axis xyz="0.3 -0.4 0.866"/><limit velocity="2.0" effort="1"/></joint>
      <joint name="elbow" type="revolute"><parent link="arm"/><child link="forearm"/>
        <origin xyz="0.4 0 0" rpy="-0.4 0 0.7"/><axis xyz="0 -1 0"/>
        <limit lower="-2" upper="2" velocity="1.5" effort="1"/></joint>
      <joint name="wrist" type="revolute"><parent link="forearm"/><child link="tip"/>
        <origin xyz="0.3 0.05 0"/><axis xyz="0 0 -1"/>
        <limit lower="-3" upper="3" velocity="3" effort="1"/></joint>
      <joint name="cam" type="fixed"><parent link="arm"/><child link="camera"/><origin xyz="0 0.1 0"/></joint>
    </robot>"#;
    let dir = std::env::temp_dir().join(format!("servoloop-gantry-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("gantry.urdf");
    std::fs::write(&path, urdf).unwrap();
    let c = Config::load(
        &servoloop::config::ConfigSource::urdf(&path, None, Some("tip")),
        &servoloop::config::Overrides::default(),
    )
    .unwrap();
    let r = c.robot();
    assert_eq!(r.name, "gantry_arm", "the URDF's name as a service name");
    assert_eq!(r.joint_names, ["rail", "spin", "elbow", "wrist"]);
    assert_eq!(r.limits.lower[1], f64::NEG_INFINITY);
    assert_eq!(r.limits.upper[1], f64::INFINITY);
    // Acceleration by the default rule: full speed in 0.25 s.
    assert!((r.limits.acceleration[0] - 0.3 / 0.25).abs() < 1e-15);
    let mut rng = Rng::new(103);
    for _ in 0..200 {
        let mut q = rng.joints_in_range(&c);
        q[1] = rng.uniform(-20.0, 20.0); // continuous: any angle
        assert_fd_jacobian(&r.chain, &q, "gantry");
        let j = r.chain.jacobian(&q);
        // Prismatic column: a unit linear part, no angular part.
        assert!((j.fixed_view::<3, 1>(0, 0).norm() - 1.0).abs() < 1e-12);
        assert!(j.fixed_view::<3, 1>(3, 0).norm() < 1e-15);
        let qd = rng.angles(4);
        assert!((r.chain.propagate_velocity(&q, &qd) - j * qd).abs().max() < 1e-12);
        let f = rng.vec6(5.0);
        assert!((r.chain.propagate_wrench(&q, &f) - j.transpose() * f).abs().max() < 1e-12);
    }
    // The position stage leaves the continuous joint alone, whatever its angle.
    let q = joint_vec(&[0.0, 1e6, 0.0, 0.0]);
    let out = r.limits.apply(&q, &joint_vec(&[0.0, 1.0, 0.0, 0.0]), None, 1e-3);
    assert_eq!(out.position_limited, 0);
    assert_eq!(out.qdot[1], 1.0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fast solve against `solve_svd_task`, with `fast_solver.rs`'s tolerances (the same
/// Jacobian on both sides here, so no closed-form term).
fn compare(
    f: &mut FastSolver,
    j: &Jacobian,
    dof: usize,
    mask: &[bool; 6],
    v: &Twist,
    d: &Damping,
    w: &mut Compare,
) {
    let tasks = mask.iter().filter(|m| **m).count();
    let vm = Twist::from_fn(|i, _| if mask[i] { v[i] } else { 0.0 });
    let r = solve_svd_task(j, dof, tasks, &vm, d).unwrap();
    let s = f.solve_masked(j, dof, mask, v, d, None).unwrap();
    w.check(&s, &r, j, 0.0, d, "robot");
}

fn worst() -> Compare {
    new_cmp()
}

/// The configuration along joint `k` (through `q`) where sigma_min is smallest: a
/// near-singular point of any arm, found by a grid and golden-section search.
fn near_singular(c: &Config, q: &JointVec, k: usize) -> JointVec {
    let l = &c.robot().limits;
    let (lo, hi) = (l.lower[k].max(-4.0), l.upper[k].min(4.0));
    let d = c.servo().damping;
    let sigma = |x: f64| {
        let mut qq = *q;
        qq[k] = x;
        let j = c.robot().chain.jacobian(&qq);
        solve_svd_task(&j, c.robot().dof(), 6, &Twist::zeros(), &d)
            .unwrap()
            .sigma_min
    };
    let n = 200;
    let best = (0..=n)
        .map(|i| lo + (hi - lo) * i as f64 / n as f64)
        .min_by(|a, b| sigma(*a).total_cmp(&sigma(*b)))
        .unwrap();
    let step = (hi - lo) / n as f64;
    let (mut a, mut b) = ((best - step).max(lo), (best + step).min(hi));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (x1, x2) = (b - g * (b - a), a + g * (b - a));
        if sigma(x1) < sigma(x2) { b = x2 } else { a = x1 }
    }
    let mut out = *q;
    out[k] = 0.5 * (a + b);
    out
}

#[test]
fn fast_solve_agrees_with_the_svd_on_every_shipped_robot() {
    for name in SHIPPED {
        let c = shipped(name);
        let n = c.robot().dof();
        let d = c.servo().damping;
        let all = [true; 6];
        let mut rng = Rng::new(104);
        // Random configurations, cold and one tick later.
        let mut f = FastSolver::default();
        let mut w = worst();
        for _ in 0..20_000 {
            let q = rng.joints_in_range(&c);
            let v = rng.vec6(0.5);
            compare(&mut f, &c.robot().chain.jacobian(&q), n, &all, &v, &d, &mut w);
            let q2 = q + rng.angles(n) * 1e-3;
            compare(&mut f, &c.robot().chain.jacobian(&q2), n, &all, &v, &d, &mut w);
        }
        assert!(
            w.tiers[0] + w.tiers[1] > 12_000,
            "{name}: warm solves mostly avoid the SVD: {:?}",
            w.tiers
        );
        // Near-singular: the minimum of sigma_min along each joint through random poses,
        // then offsets from it, cold and warm.
        let mut near = worst();
        for k in 0..300 {
            let base = near_singular(&c, &rng.joints_in_range(&c), k % n);
            let off = [0.0, 1e-9, 1e-6, 1e-4, 1e-2][k % 5];
            let q = base + rng.angles(n) * off;
            let v = rng.vec6(0.5);
            compare(&mut f, &c.robot().chain.jacobian(&q), n, &all, &v, &d, &mut near);
            let q2 = q + rng.angles(n) * 1e-5;
            compare(&mut f, &c.robot().chain.jacobian(&q2), n, &all, &v, &d, &mut near);
        }
        // A smooth 1 kHz path that passes a near-singular point (at t = 10 s).
        let centre = near_singular(&c, &rng.joints_in_range(&c), n - 2);
        let l = c.robot().limits;
        let mut path = worst();
        for tick in 0..20_000 {
            let t = tick as f64 * 1e-3;
            let q = JointVec::from_fn(|i, _| {
                if i >= n {
                    return 0.0;
                }
                let amp = 0.3 * ((t - 10.0) / 10.0) * (1.0 + 0.3 * (0.7 * t + i as f64).sin());
                (centre[i] + amp).clamp(l.lower[i].max(-4.0), l.upper[i].min(4.0))
            });
            let v = Twist::new(
                0.05 * (0.2 * t).cos(),
                -0.02,
                0.03,
                0.1 * (0.3 * t).sin(),
                0.1,
                0.2,
            );
            compare(&mut f, &c.robot().chain.jacobian(&q), n, &all, &v, &d, &mut path);
        }
        let total: u64 = path.tiers.iter().sum();
        eprintln!(
            "{name}: random worst sigma {:.1e} qdot {:.1e} tiers {:?}; near-singular worst qdot {:.1e} tiers {:?}; path tiers {:?}",
            w.worst_sigma, w.worst_qdot, w.tiers, near.worst_qdot, near.tiers, path.tiers
        );
        assert!(
            path.tiers[0] as f64 >= 0.9 * total as f64,
            "{name}: the cheap tier answered only {:?}",
            path.tiers
        );
    }
}

/// A chain shorter than six joints (the IRB 1400's first five: `J^T J` padded) and a
/// masked task on six joints (five tracked rows: `J J^T` padded) agree with the SVD too.
#[test]
fn fast_solve_agrees_on_short_chains_and_masked_tasks() {
    let c = crate::common::irb1400();
    let d = c.servo().damping;
    let five = Chain::from_dh(&reference_dh()[..5], nalgebra::Isometry3::identity()).unwrap();
    let mut rng = Rng::new(105);
    let mut f = FastSolver::default();
    let mut w = worst();
    let all = [true; 6];
    for _ in 0..20_000 {
        let q = rng.joints_in_range(&c);
        let v = rng.vec6(0.5);
        compare(&mut f, &five.jacobian(&q), 5, &all, &v, &d, &mut w);
        compare(
            &mut f,
            &five.jacobian(&(q + rng.angles(5) * 1e-3)),
            5,
            &all,
            &v,
            &d,
            &mut w,
        );
    }
    assert!(w.tiers[0] + w.tiers[1] > 12_000, "five joints: {:?}", w.tiers);
    let mask = [true, true, true, true, true, false];
    let mut g = FastSolver::default();
    let mut m = worst();
    for _ in 0..20_000 {
        let q = rng.joints_in_range(&c);
        let v = rng.vec6(0.5);
        for qq in [q, q + rng.angles(6) * 1e-3] {
            let mut j = c.robot().chain.jacobian(&qq);
            j.row_mut(5).fill(0.0);
            compare(&mut g, &j, 6, &mask, &v, &d, &mut m);
        }
    }
    assert!(m.tiers[0] + m.tiers[1] > 12_000, "masked: {:?}", m.tiers);
    eprintln!(
        "five joints: worst qdot {:.1e} {:?}; masked: worst qdot {:.1e} {:?}",
        w.worst_qdot, w.tiers, m.worst_qdot, m.tiers
    );
}

use crate::common::joint_state as js;

fn twist_cmd(seq: u64, stamp_ns: u64, v: &Twist) -> TwistCommand {
    TwistCommand {
        seq,
        stamp_ns,
        frame: 0,
        reserved: 0,
        linear: [v[0], v[1], v[2]],
        angular: [v[3], v[4], v[5]],
    }
}

/// Runs the servo step on a perfectly tracking simulated arm (q += qdot dt) for `ticks`
/// with twist `v(t)`; calls `each(t, q, qdot, flags)` per tick.
fn run_servo(
    c: &Config,
    q0: JointVec,
    ticks: u64,
    v: impl Fn(f64) -> Twist,
    mut each: impl FnMut(f64, &JointVec, &JointVec, u32),
) -> JointVec {
    let n = c.robot().dof();
    let mut servo = Servo::new(c);
    let dt_ns = 1_000_000;
    let mut q = q0;
    for k in 1..=ticks {
        let now = k * dt_ns;
        let t = now as f64 * 1e-9;
        let inputs = Inputs {
            joint_state: Some(js(k, now, &q, n)),
            twist: Some(twist_cmd(k, now, &v(t))),
            jog: None,
            pose: None,
        };
        let out = servo.step(&inputs, now);
        let qdot = joint_vec(&out.rates.velocity[..n]);
        each(t, &q, &qdot, out.rates.flags);
        q += qdot * 1e-3;
    }
    q
}

/// With a posture task on, the Panda and the iiwa still track the commanded twist exactly
/// (J qdot = V to 1e-9 m/s on every undamped, unscaled tick: the projection is exact there,
/// the rest is the rounding of a 6x7 solve), and the secondary motion is real (the rates
/// differ from the minimum-norm ones by more than 1e-3 rad/s).
#[test]
fn posture_task_leaves_the_twist_unchanged_on_redundant_arms() {
    for (name, posture) in [
        ("panda", "[0.3, -0.5, 0.2, -2.0, 0.1, 1.9, 0.5]"),
        ("iiwa14", "[0.2, 0.5, -0.2, -1.0, 0.1, 0.8, 0.3]"),
    ] {
        let c = shipped_toml_with(
            name,
            "gain = 1.0\n",
            &format!("gain = 1.0\nposture = {posture}\n"),
        );
        let d = c.servo().damping;
        let n = c.robot().dof();
        let (mut checked, mut moved, mut worst) = (0, 0, 0.0f64);
        let v = |t: f64| {
            Twist::new(
                0.05 * (0.5 * t).cos(),
                0.05 * (0.5 * t).sin(),
                0.02,
                0.0,
                0.05,
                -0.05,
            )
        };
        run_servo(&c, *c.sim_initial(), 3000, v, |t, q, qdot, flags| {
            let bad = StatusCode::Damped.flag()
                | StatusCode::Scaled.flag()
                | StatusCode::JointLimit.flag()
                | StatusCode::Ramping.flag();
            if flags & bad != 0 {
                return;
            }
            let j = c.robot().chain.jacobian(q);
            worst = worst.max((j * qdot - v(t)).norm());
            checked += 1;
            let min_norm = solve_svd_task(&j, n, 6, &v(t), &d).unwrap().qdot;
            if (qdot - min_norm).norm() > 1e-3 {
                moved += 1;
            }
        });
        assert!(checked > 2500, "{name}: only {checked} undamped, unscaled ticks");
        assert!(worst < 1e-9, "{name}: |J qdot - V| up to {worst:e}");
        assert!(
            moved > 2000,
            "{name}: the posture task moved the arm on only {moved} ticks"
        );
    }
}

/// Joint centring against the minimum-norm solution on the same command sequence (40 s of
/// a figure in the horizontal plane plus a slow turn about z, from a pose with the elbow
/// swivelled, so the joints the self-motion moves start off-centre). The measure: per tick, the mean over the joints of
/// the squared offset from the middle of the range as a fraction of the half-range
/// (0 = centred, 1 = at a bound), averaged over the run, which is what the centring
/// gradient lowers; and the number of ticks any joint is within 0.1 rad of a bound. Centring must lower the
/// average by at least 15% and spend no more ticks within 0.1 rad of a bound.
#[test]
fn joint_centring_keeps_the_panda_further_from_its_bounds() {
    let centring = shipped("panda");
    let min_norm = shipped_toml_with("panda", "gain = 1.0\n", "gain = 0.0\n");
    let v = |t: f64| {
        Twist::new(
            0.08 * (0.3 * t).cos(),
            0.08 * (0.6 * t).sin(),
            0.01 * (0.2 * t).sin(),
            0.0,
            0.0,
            0.15 * (0.1 * t).cos(),
        )
    };
    // The ready pose with the elbow swivelled: joints 1, 3, 5 and 7 well off their middles.
    let start = joint_vec(&[1.2, -0.5, -1.5, -2.2, 1.0, 1.8, 2.0]);
    let measure = |c: &Config| {
        let l = c.robot().limits;
        let n = c.robot().dof();
        let (mut sum, mut ticks, mut close) = (0.0, 0u64, 0u64);
        run_servo(c, start, 40_000, v, |_, q, _, _| {
            let offset = (0..n)
                .map(|i| {
                    ((q[i] - 0.5 * (l.lower[i] + l.upper[i])) / (0.5 * (l.upper[i] - l.lower[i]))).powi(2)
                })
                .sum::<f64>()
                / n as f64;
            sum += offset;
            ticks += 1;
            let nearest = (0..n)
                .map(|i| (q[i] - l.lower[i]).min(l.upper[i] - q[i]))
                .fold(f64::INFINITY, f64::min);
            if nearest < 0.1 {
                close += 1;
            }
        });
        (sum / ticks as f64, close)
    };
    let (with_avg, with_close) = measure(&centring);
    let (without_avg, without_close) = measure(&min_norm);
    eprintln!(
        "centring: mean squared normalised offset {with_avg:.4}, ticks within 0.1 rad of a bound {with_close}; minimum-norm: {without_avg:.4}, {without_close}"
    );
    // Measured: 0.256 against 0.343 (0.75x).
    assert!(
        with_avg <= 0.85 * without_avg,
        "centring {with_avg:.4} vs minimum-norm {without_avg:.4}"
    );
    assert!(
        with_close <= without_close,
        "ticks near a bound: {with_close} vs {without_close}"
    );
}

/// A 6-joint arm with a 5-axis task (the rotation about base z left free) is redundant for
/// it: the tracked rows are met exactly, and the free row is not commanded.
#[test]
fn task_mask_tracks_only_the_selected_rows() {
    let c = shipped_toml_with(
        "ur5e",
        "[servo.damping]",
        "task_mask = [true, true, true, true, true, false]\n\n[servo.damping]",
    );
    let v = |_t: f64| Twist::new(0.03, -0.02, 0.01, 0.05, 0.0, 0.7);
    let mut worst: f64 = 0.0;
    let mut ticks = 0;
    run_servo(&c, *c.sim_initial(), 1000, v, |_, q, qdot, flags| {
        if flags & (StatusCode::Damped.flag() | StatusCode::Scaled.flag() | StatusCode::Ramping.flag()) == 0 {
            let e = c.robot().chain.jacobian(q) * qdot - v(0.0);
            worst = worst.max(e.fixed_rows::<5>(0).norm());
            ticks += 1;
        }
    });
    assert!(ticks > 900, "{ticks} unscaled ticks");
    assert!(worst < 1e-9, "tracked rows off by {worst:e}");
}

/// The servo step's in-place Jacobian (`Chain::jacobian_into`, which parks each joint's
/// point and axis in its column during the walk) is the Jacobian, bit for bit for the
/// shipped robots (their tool offset is zero, so both compute the tool point with the same
/// operations), and leaves the columns past `dof` alone.
#[test]
fn the_in_place_jacobian_is_the_jacobian() {
    for name in SHIPPED {
        let c = shipped(name);
        let chain = &c.robot().chain;
        let mut rng = Rng::new(106);
        let mut j = Jacobian::from_element(7.0);
        for _ in 0..1000 {
            let q = rng.joints_in_range(&c);
            let (rot, point) = chain.jacobian_into(&q, &mut j, true).unwrap();
            let want = chain.jacobian(&q);
            for col in 0..8 {
                for row in 0..6 {
                    let expect = if col < chain.dof() { want[(row, col)] } else { 7.0 };
                    assert_eq!(j[(row, col)], expect, "{name} ({row}, {col})");
                }
            }
            // The tool rotation from the precomputed tip-and-tool transform: the same
            // rotation up to the rounding of one product order (1e-15).
            assert!((rot - chain.forward(&q).0).abs().max() < 1e-15, "{name}");
            // And the tool point, as the pose tracking uses it.
            assert!((point - chain.frames(&q).tool_point).norm() < 1e-15, "{name}");
            assert!(chain.jacobian_into(&q, &mut j, false).is_none());
        }
    }
}
