//! End to end with real processes: `servoloop demo` (daemon + simulator + scenario, each
//! on its own iceoryx2 prefix) and the simulator killed and restarted under a daemon.
//!
//! Demo runs are serialised: each is three processes with 1 kHz loops, and two cores
//! shared by several at once would measure the machine, not the servo.

use crate::common::ipc::{Client, Daemon, PrefixGuard, unique_prefix};
use serde_json::Value;
use servoloop::contract::StatusCode;
use std::sync::Mutex;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn demo(scenario: &str) -> (Option<i32>, Value) {
    demo_with(scenario, &[])
}

/// `demo --scenario S --json --quiet` plus `extra` (a less ideal robot: `--lag S`, ...).
fn demo_with(scenario: &str, extra: &[&str]) -> (Option<i32>, Value) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    demo_report(
        scenario,
        crate::common::servoloop()
            .args(["demo", "--scenario", scenario, "--json", "--quiet"])
            .args(extra),
    )
}

/// Runs a `demo ... --json` command (quiet log); its exit code and JSON report.
fn demo_report(what: &str, cmd: &mut std::process::Command) -> (Option<i32>, Value) {
    let out = cmd.env("RUST_LOG", "warn").output().unwrap();
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{what}: no JSON report ({e}); stderr {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code(), report)
}

fn segment<'a>(r: &'a Value, name: &str) -> &'a Value {
    r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("segment {name}"))
}

fn statuses(seg: &Value) -> Vec<String> {
    seg["statuses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Every demo: no limit broken (the simulator counts every command that would break one),
/// every rate finite and within the velocity limits.
fn assert_clean(scenario: &str, code: Option<i32>, r: &Value) {
    assert_eq!(code, Some(0), "{scenario}: failures {}", r["failures"]);
    assert_eq!(r["failures"].as_array().unwrap().len(), 0);
    let v = &r["sim"]["violations"];
    for k in ["velocity", "acceleration", "jerk", "position", "non_finite"] {
        assert_eq!(v[k], 0, "{scenario}: {k} violations");
    }
    assert_eq!(r["non_finite_rates"], 0);
    assert!(f(&r["max_rate_ratio"]) <= 1.0 + 1e-9);
    // Every shipped robot is jerk-limited: the simulator saw every joint's jerk, and none
    // beyond its limit (the count above says the same per command triple).
    let limits = r["jerk_limits"].as_array().unwrap();
    let seen = r["sim"]["max_jerk"].as_array().unwrap();
    assert!(
        !limits.is_empty() && limits.len() == seen.len(),
        "{scenario}: jerk figures {limits:?} {seen:?}"
    );
    for (j, l) in seen.iter().zip(limits) {
        assert!(
            f(j) <= f(l) * (1.0 + 1e-6) + 1e-6,
            "{scenario}: jerk {j} over {l}"
        );
    }
}

/// Tracking tolerance. The tool point lags the command by at most one command period
/// (10 ms at 100 Hz) plus a servo and a simulator period (1 ms each), so the path offset is
/// about |V| * 12 ms: 0.6 mm for the 5 cm/s line, 0.9 mm for the circle (7.9 cm/s). The
/// limits add 2 mm of headroom for a VM's scheduling spikes (several ms, see
/// docs/benchmarks.md): a servo that lost track would be off by centimetres. Moments when a
/// stalled process made the servo time out are left out by the demo (`untracked_samples`,
/// the path reference restarts), and velocity errors are judged by their median: one
/// 100 ms stall of the host would otherwise dominate an RMS over a few hundred samples.
#[test]
fn the_tool_point_follows_a_line_and_a_circle() {
    let (code, r) = demo("line");
    assert_clean("line", code, &r);
    for name in ["out", "back"] {
        let s = segment(&r, name);
        assert!(
            f(&s["path_error_max_m"]) < 0.0026,
            "line {name}: {}",
            s["path_error_max_m"]
        );
        assert!(
            f(&s["linear_velocity_error_median"]) < 0.005,
            "line {name}: {}",
            s["linear_velocity_error_median"]
        );
    }
    let (code, r) = demo("circle");
    assert_clean("circle", code, &r);
    let s = segment(&r, "circle");
    assert!(
        f(&s["path_error_max_m"]) < 0.0029,
        "circle: {}",
        s["path_error_max_m"]
    );
    assert!(
        f(&s["linear_velocity_error_median"]) < 0.008,
        "circle: {}",
        s["linear_velocity_error_median"]
    );
}

/// A rotation about the tool axis in the tool frame: joint 6 turns, the tool point stays.
#[test]
fn a_tool_frame_rotation_turns_the_tool() {
    let (code, r) = demo("tool_rotation");
    assert_clean("tool_rotation", code, &r);
    let s = segment(&r, "spin");
    // 0.5 rad/s for 3 s, minus the ramp: 1.4 to 1.5 rad on joint 6.
    let q6 = f(&s["joints_end"][5]) - f(&s["joints_start"][5]);
    assert!((1.35..1.51).contains(&q6), "joint 6 moved {q6}");
    assert!(
        f(&s["angular_velocity_error_median"]) < 0.01,
        "{}",
        s["angular_velocity_error_median"]
    );
    assert!(f(&s["path_error_max_m"]) < 0.001);
}

/// Through the wrist singularity: finite rates within limits, DAMPED while it passes, and
/// the motion continues out the other side (q5 changes sign).
#[test]
fn the_wrist_singularity_is_crossed() {
    let (code, r) = demo("wrist_singularity");
    assert_clean("wrist_singularity", code, &r);
    let s = segment(&r, "through q5 = 0");
    assert!(statuses(s).contains(&"DAMPED".to_string()), "{:?}", statuses(s));
    let (q5_start, q5_end) = (f(&s["joints_start"][4]), f(&s["joints_end"][4]));
    assert!(q5_start > 0.3 && q5_end < -0.3, "q5 {q5_start} -> {q5_end}");
    assert!(
        f(&r["sigma_min_min"]) < 0.01,
        "came close: {}",
        r["sigma_min_min"]
    );
}

/// Toward the shoulder singularity: damped, never unstable.
#[test]
fn the_shoulder_approach_is_damped() {
    let (code, r) = demo("shoulder");
    assert_clean("shoulder", code, &r);
    assert!(statuses(segment(&r, "toward axis 1")).contains(&"DAMPED".to_string()));
    assert!(f(&r["shoulder_distance_min_m"]) < 0.08);
}

/// Into a joint limit: the bound is never crossed (the simulator would count it).
#[test]
fn the_joint_limit_is_never_crossed() {
    let (code, r) = demo("joint_limit");
    assert_clean("joint_limit", code, &r);
    let upper = crate::common::irb1400().robot().limits.upper[0];
    for name in ["jog into the bound", "twist past it"] {
        let s = segment(&r, name);
        assert!(
            f(&s["joints_end"][0]) <= upper,
            "{name}: q1 {}",
            s["joints_end"][0]
        );
        assert!(
            statuses(s).contains(&"JOINT_LIMIT".to_string()),
            "{name}: {:?}",
            statuses(s)
        );
    }
}

/// The command stream stops: COMMAND_TIMEOUT at the end, the arm comes to rest.
#[test]
fn a_stopped_command_stream_times_out() {
    let (code, r) = demo("timeout");
    assert_clean("timeout", code, &r);
    let last = r["status_transitions"].as_array().unwrap().last().unwrap();
    assert_eq!(last[1], "COMMAND_TIMEOUT");
    // After the timeout plus the deceleration (~0.1 s + 0.05 s), the status holds.
    assert!(f(&last[0]) < 1.5 + 0.1 + 0.2, "timeout reported at {}", last[0]);
}

/// Garbage is rejected and counted; valid commands afterwards are served again.
#[test]
fn garbage_is_rejected_and_counted() {
    let (code, r) = demo("garbage");
    assert_clean("garbage", code, &r);
    assert!(
        r["rejected_twist"].as_u64().unwrap() >= 90,
        "NaN twists: {}",
        r["rejected_twist"]
    );
    assert!(
        r["rejected_jog"].as_u64().unwrap() >= 45,
        "wrong-dof jogs: {}",
        r["rejected_jog"]
    );
    // The first answer after the segment boundary may still be the last good command's OK
    // (the daemon sees the first NaN a tick later); after that, only INVALID_INPUT.
    let nan = statuses(segment(&r, "nan"));
    assert_eq!(nan.last().unwrap(), "INVALID_INPUT", "{nan:?}");
    assert!(
        nan == ["INVALID_INPUT"] || nan == ["OK", "INVALID_INPUT"],
        "{nan:?}"
    );
    let again = statuses(segment(&r, "valid again"));
    assert_eq!(again.last().unwrap(), "OK", "{again:?}");
}

/// Killing the simulator mid-run: the daemon reports STALE_JOINT_STATE and publishes zero;
/// restarting the simulator resumes.
#[test]
fn killing_the_simulator_gives_stale_and_zero_then_resumes() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let prefix = unique_prefix("simkill");
    let _g = PrefixGuard(prefix.clone());
    let _daemon = Daemon::spawn(&prefix, &[]);
    let spawn_sim = || crate::common::spawn("simulator", &["sim", "--iceoryx-prefix", &prefix]);
    let sim = spawn_sim();
    let mut c = Client::new(&prefix, "test-commander");
    let jog = [0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0];
    let wait = |c: &mut Client, what: &str, pred: &dyn Fn(&servoloop::contract::JointRates) -> bool| {
        let start = Instant::now();
        loop {
            c.publish_jog(jog, 6);
            c.poll();
            if let Some(r) = c.last_rates
                && pred(&r)
            {
                return (r, start.elapsed());
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "timed out waiting for {what}: {:?}",
                c.last_rates
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    wait(&mut c, "motion", &|r| {
        r.status == StatusCode::Ok as u32 && r.velocity[5] > 0.19
    });
    sim.signal(libc::SIGKILL);
    let _ = sim.wait(Duration::from_secs(5));
    let (r, after) = wait(&mut c, "stale", &|r| {
        r.status == StatusCode::StaleJointState as u32
    });
    assert!(r.velocity.iter().all(|v| *v == 0.0), "zero rates when stale");
    // state_timeout is 0.05 s; allow the VM's scheduling spikes on top.
    assert!(after < Duration::from_millis(500), "stale after {after:?}");
    let sim = spawn_sim();
    wait(&mut c, "resumed", &|r| {
        r.status == StatusCode::Ok as u32 && r.velocity[5] > 0.19
    });
    drop(sim); // SIGKILL
}

/// Each shipped robot's own demo (its `[demo] scenario`, no `--scenario` given) passes:
/// no limit broken, every rate finite, the line followed, and the pass near one of that
/// arm's singularities taken damped (sigma_min below eps: the UR5e's wrist, the Panda's
/// stretched elbow, the iiwa's wrist).
#[test]
fn every_shipped_robot_demo_passes_near_its_singularity() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (robot, singular_segment) in [
        ("ur5e", "wrist pass"),
        ("panda", "stretch up"),
        ("iiwa14", "wrist pass"),
    ] {
        let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let out = crate::common::servoloop()
            .arg("--config")
            .arg(root.join(format!("config/robots/{robot}.toml")))
            .args(["demo", "--json", "--quiet"])
            .output()
            .unwrap();
        let r: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
            panic!(
                "{robot}: no JSON report ({e}); stderr {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        assert_eq!(
            r["scenario"],
            format!("{robot}_tour"),
            "{robot}: the robot's own scenario by default"
        );
        assert_clean(robot, out.status.code(), &r);
        let sigma = f(&r["sigma_min_min"]);
        assert!(
            sigma < 0.05,
            "{robot}: closest sigma_min {sigma} is not near a singularity (eps 0.05)"
        );
        assert!(
            statuses(segment(&r, singular_segment)).contains(&"DAMPED".to_string()),
            "{robot}: {singular_segment} not damped"
        );
        // The line before it is tracked (same tolerance reasoning as the IRB 1400's line).
        let line = segment(&r, "line +x");
        assert!(
            f(&line["path_error_max_m"]) < 2.6e-3,
            "{robot}: line {}",
            line["path_error_max_m"]
        );
    }
}

/// `demo --scenario pose`, with the simulator's lag model on (20 ms): the step target 5 cm
/// and 0.2 rad away is reached within 1 mm and 0.01 rad without passing it by 1 mm, and
/// the 30 Hz camera stream moving at 0.25 m/s is tracked, its RMS error reported (bounded
/// here at 10 mm, a fifth of what a proportional law without the feedforward would lag:
/// 50 mm at the default gain; measured 3 mm in the pure closed loop, pose.rs).
#[test]
fn the_pose_scenario_arrives_and_tracks_the_camera() {
    let (code, r) = demo_with("pose", &["--lag", "0.02"]);
    assert_clean("pose", code, &r);
    let pose = r["pose"].as_array().unwrap();
    let by_name = |n: &str| {
        pose.iter()
            .find(|p| p["segment"] == n)
            .unwrap_or_else(|| panic!("no pose figures for {n}: {pose:?}"))
    };
    let step = by_name("step");
    assert!(f(&step["final_linear_error_m"]) < 1e-3, "{step}");
    assert!(f(&step["final_angular_error_rad"]) < 0.01, "{step}");
    assert!(f(&step["overshoot_m"]) < 1e-3, "{step}");
    assert!(step["arrived_after_s"].is_number(), "{step}");
    for name in ["camera_out", "camera_back"] {
        let cam = by_name(name);
        assert!(
            cam["overshoot_m"].is_null(),
            "a moving target has no overshoot figure"
        );
        assert!(f(&cam["linear_error_rms_m"]) < 10e-3, "{cam}");
    }
    assert!(
        statuses(segment(&r, "step")).contains(&"ARRIVED".to_string()),
        "ARRIVED reported"
    );
}

/// `demo --scenario table` on the Panda and the UR5e (the cell through the obstacles
/// service): the tool goes down onto the table and stops at `d_s` (within 3 mm: it got
/// there, and by `VIOLATION_TOL_M` never inside), slides along it with the command's
/// tangential part, stops at `d_s` from the box, and no joint state came inside either
/// obstacle's security distance.
#[test]
fn the_table_scenario_stops_at_the_table_and_the_box_and_slides_along_the_table() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for robot in ["panda", "ur5e"] {
        let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let (code, r) = demo_report(
            robot,
            crate::common::servoloop()
                .arg("--config")
                .arg(root.join(format!("config/robots/{robot}.toml")))
                .args(["demo", "--scenario", "table", "--json", "--quiet"]),
        );
        assert_clean(robot, code, &r);
        let obstacles = r["obstacles"].as_array().expect("an obstacle report");
        let names: Vec<&str> = obstacles.iter().map(|o| o["name"].as_str().unwrap()).collect();
        assert_eq!(names, ["table", "box"], "{robot}");
        for o in obstacles {
            let (d, ds) = (f(&o["min_distance_m"]), f(&o["security_distance_m"]));
            assert_eq!(o["violations"], 0, "{robot}: {o}");
            assert!(
                d >= ds - servoloop::tools::demo::VIOLATION_TOL_M && d < ds + 3e-3,
                "{robot}: {} nearest {d} m, d_s {ds}",
                o["name"]
            );
        }
        let travel = |name: &str| -> Vec<f64> {
            segment(&r, name)["tool_travel_m"]
                .as_array()
                .unwrap_or_else(|| panic!("{robot}: {name} travel"))
                .iter()
                .map(f)
                .collect()
        };
        let down = segment(&r, "down_onto_table");
        assert!(
            statuses(down).contains(&"COLLISION_LIMITED".to_string()),
            "{robot}: {down}"
        );
        assert!(
            travel("down_onto_table")[2] < -0.04,
            "{robot}: went down {:?}",
            travel("down_onto_table")
        );
        assert!(
            travel("slide_along_table")[1] > 0.02,
            "{robot}: slid {:?}",
            travel("slide_along_table")
        );
    }
}

/// The daemon's lag estimate (contract v10) against the simulator's known lag: a
/// first-order actuator of 0, 10, 40 and 120 ms, and 20 ms of transport delay before a
/// 20 ms one. The estimate is the fit's dead time plus time constant; it must be within
/// one cycle (1 ms at the default 1 kHz) of the truth, with the fit's R² above 0.9. The
/// scenario is a circle (every joint's rate changes all the time) long enough to fill
/// the estimator's 2048-sample window.
#[test]
fn the_lag_estimate_is_within_one_cycle_of_the_simulators_lag() {
    let dir = std::env::temp_dir().join(format!("sllag{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("circle_fast.toml");
    std::fs::write(
        &file,
        "name = \"circle_fast\"\ncommand_rate_hz = 100.0\n\n[[segments]]\nname = \"circle\"\n\
         kind = \"circle\"\nduration = 3.5\nradius = 0.04\nperiod = 1.5\nplane = \"xy\"\n",
    )
    .unwrap();
    let scenario = file.to_str().unwrap();
    for (lag, delay, truth) in [
        ("0", "0", 0.0),
        ("0.01", "0", 0.01),
        ("0.04", "0", 0.04),
        ("0.12", "0", 0.12),
        ("0.02", "0.02", 0.04),
    ] {
        let (code, r) = demo_with(scenario, &["--lag", lag, "--delay", delay]);
        assert_eq!(code, Some(0), "{lag} {delay}: {}", r["failures"]);
        let l = &r["lag"];
        let est = f(&l["lag_s"]);
        assert!((est - truth).abs() <= 1e-3, "lag {lag} delay {delay}: {l}");
        assert!(f(&l["confidence"]) > 0.9, "{l}");
        assert!(
            (f(&l["dead_time_s"]) + f(&l["time_constant_s"]) - est).abs() < 1e-12,
            "{l}"
        );
        let c = segment(&r, "circle");
        assert_tracking_is_the_lag_models(&format!("lag {lag} delay {delay}"), c);
        let (dead, tau) = (delay.parse::<f64>().unwrap(), lag.parse::<f64>().unwrap());
        let lag_alone = circle_error_of_lag(0.04, 1.5, dead, tau);
        assert!(
            f(&c["linear_velocity_error_lag_model_median"]) >= 0.9 * lag_alone,
            "lag {lag} delay {delay}: {:.2} mm/s alone: {c}",
            lag_alone * 1e3
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `demo --interface egm` and `--interface rsi`: the default scenario through the
/// adapter and the emulated controller instead of the simulator. Both pass: no stop, no
/// limit the controller refuses, every cycle answered (but for the start and 1%), and
/// the daemon's lag estimate is the emulator's lag (EGM 12 + 36 ms, RSI 48 + 72 ms)
/// within one interface cycle (4 ms).
#[cfg(all(feature = "egm", feature = "rsi"))]
#[test]
fn demo_through_each_interface_passes_and_measures_the_emulators_lag() {
    let _serial = crate::common::interface_timing();
    for (iface, truth) in [("egm", 0.048), ("rsi", 0.120)] {
        let (code, r) = demo_with("tour", &["--interface", iface]);
        assert_eq!(code, Some(0), "{iface}: {}", r["failures"]);
        let i = &r["interface"];
        assert_eq!(i["interface"], iface);
        let cycles = i["emulator"]["cycles"].as_u64().unwrap();
        // The tour runs about 10 s: 2500 cycles of 4 ms.
        assert!(cycles > 2000, "{i}");
        assert_eq!(i["emulator"]["stops"], 0, "{i}");
        assert_eq!(i["adapter"]["malformed"], 0, "{i}");
        assert!(r["sim"].is_null());
        let l = &r["lag"];
        assert!((f(&l["lag_s"]) - truth).abs() <= 0.004, "{iface}: {l}");
        assert!(f(&l["confidence"]) > 0.9, "{l}");
        // The tour's circle: 4 cm, 3 s a turn.
        let c = segment(&r, "circle");
        assert_tracking_is_the_lag_models(iface, c);
        let (dead, tau) = if iface == "egm" {
            (0.012, 0.036)
        } else {
            (0.048, 0.072)
        };
        let lag_alone = circle_error_of_lag(0.04, 3.0, dead, tau);
        assert!(
            f(&c["linear_velocity_error_lag_model_median"]) >= 0.9 * lag_alone,
            "{iface}: the prediction leaves out the emulator's lag ({:.2} mm/s alone): {c}",
            lag_alone * 1e3
        );
    }
}

/// The tracking error the lag estimate predicts is the one measured: the medians of
/// |achieved - commanded| and |model - commanded| over the same samples agree within 10%
/// of the prediction plus 0.5 mm/s, and the model explains the motion (the residual,
/// |achieved - model|, is under a fifth of the error). Measured here: within 0.1-0.4 mm/s
/// of each other at 2-24 mm/s, residuals 0.06-0.44 mm/s. The margin is for the joints'
/// stamps (an adapter stamps a message when it reads it; a late read on a busy host puts
/// a few percent of noise on one 10 ms velocity sample).
fn assert_tracking_is_the_lag_models(what: &str, seg: &Value) {
    let measured = f(&seg["linear_velocity_error_median"]);
    let predicted = f(&seg["linear_velocity_error_lag_model_median"]);
    let residual = f(&seg["linear_velocity_lag_model_residual_median"]);
    assert!(
        (measured - predicted).abs() <= 0.1 * predicted + 0.0005,
        "{what}: measured {:.2} mm/s, the lag model predicts {:.2}: {seg}",
        measured * 1e3,
        predicted * 1e3
    );
    assert!(
        residual < 0.2 * measured.max(0.0025),
        "{what}: residual {:.2} mm/s: {seg}",
        residual * 1e3
    );
}

/// The linear velocity error a lag alone causes on a circle of radius `r` (m) and period
/// `period` (s) in steady state: the command `r w e^(jwt)` against itself through the
/// dead time and the first-order lag, `r w |1 - e^(-jw dead) / (1 + jw tau)|`.
fn circle_error_of_lag(r: f64, period: f64, dead: f64, tau: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI / period;
    let (gain, phase) = (
        1.0 / (1.0 + (w * tau).powi(2)).sqrt(),
        w * dead + (w * tau).atan(),
    );
    r * w * ((1.0 - gain * phase.cos()).powi(2) + (gain * phase.sin()).powi(2)).sqrt()
}
