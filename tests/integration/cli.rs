//! The binary: configuration errors (file, key, reason, exit code 2), `check`, `analyze`.

use std::path::PathBuf;
use std::process::{Command, Output};

fn bin() -> Command {
    crate::common::servoloop()
}

/// A config file in a per-test temporary directory (removed when the guard drops).
struct TempConfig {
    dir: PathBuf,
    path: PathBuf,
}

impl TempConfig {
    fn new(name: &str, text: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("servoloop-cli-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        Self { dir, path }
    }
}

impl Drop for TempConfig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn check(text: &str, name: &str) -> (Output, String) {
    let cfg = TempConfig::new(name, text);
    let out = bin()
        .arg("check")
        .arg("--config")
        .arg(&cfg.path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, format!("{}|{}", cfg.path.display(), stderr))
}

/// Asserts exit code 2 and a message `FILE: KEY: REASON...`.
fn assert_rejected(text: &str, name: &str, key: &str, reason: &str) {
    let (out, both) = check(text, name);
    let (path, stderr) = both.split_once('|').unwrap();
    assert_eq!(out.status.code(), Some(2), "{name}: stderr {stderr}");
    let expected = format!("{path}: {key}: ");
    assert!(
        stderr.contains(&expected),
        "{name}: expected {expected:?} in {stderr:?}"
    );
    assert!(
        stderr.contains(reason),
        "{name}: expected reason {reason:?} in {stderr:?}"
    );
}

#[test]
fn the_default_configuration_passes_check() {
    let out = bin().arg("check").output().unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("robot irb1400: 6 joints (6 revolute"), "{stdout}");
    assert!(stdout.contains("[0.9550, -0.0000, 1.1950]") || stdout.contains("[0.9550, 0.0000, 1.1950]"));
}

#[test]
fn an_unknown_key_is_rejected_naming_it() {
    let t = crate::common::default_toml_with(
        "velocity_limit = 1.9198621771937625  # 110 deg/s\nacceleration_limit = 8.0\njerk_limit = 400.0      # full acceleration in 20 ms\n\n[[joints]]\nname = \"axis3\"",
        "velocity_limit = 1.9198621771937625\nvelocity_limt = 2.0\nacceleration_limit = 8.0\n\n[[joints]]\nname = \"axis3\"",
    );
    assert_rejected(
        &t,
        "unknown_key",
        "joints[1].velocity_limt",
        "unknown field `velocity_limt`",
    );
    let t = crate::common::default_toml_with("[servo.damping]", "[servo.damping]\nlambda = 0.1");
    assert_rejected(
        &t,
        "unknown_key2",
        "servo.damping.lambda",
        "unknown field `lambda`",
    );
}

/// `realtime.cpu_dma_latency_us`: the default config requests 0 us; -1 leaves the idle
/// states alone; anything else outside 0..=1000000 is refused, naming the key.
#[test]
fn the_idle_state_request_is_validated() {
    let d = servoloop::config::Config::from_toml(
        servoloop::config::DEFAULT_CONFIG_TOML,
        "default",
        &Default::default(),
    )
    .unwrap();
    assert_eq!(d.realtime().cpu_dma_latency_us, Some(0));
    let key = "cpu_dma_latency_us = 0 ";
    let off = crate::common::default_toml_with(key, "cpu_dma_latency_us = -1 ");
    let c = servoloop::config::Config::from_toml(&off, "off", &Default::default()).unwrap();
    assert_eq!(c.realtime().cpu_dma_latency_us, None);
    let t = crate::common::default_toml_with(key, "cpu_dma_latency_us = -2 ");
    assert_rejected(&t, "dma_neg", "realtime.cpu_dma_latency_us", "got -2");
    let t = crate::common::default_toml_with(key, "cpu_dma_latency_us = 2000000 ");
    assert_rejected(&t, "dma_big", "realtime.cpu_dma_latency_us", "got 2000000");
}

#[test]
fn non_finite_values_are_rejected() {
    let t = crate::common::default_toml_with("eps = 0.05", "eps = nan");
    assert_rejected(&t, "nan", "servo.damping.eps", "must be a finite number, got NaN");
    let t = crate::common::default_toml_with("a = 0.600", "a = inf");
    assert_rejected(&t, "inf", "joints[1].a", "must be a finite number, got inf");
    let t =
        crate::common::default_toml_with("translation = [0.0, 0.0, 0.0]", "translation = [0.0, -inf, 0.0]");
    assert_rejected(&t, "inf_tool", "tool.translation.y", "finite");
}

#[test]
fn non_positive_limits_are_rejected() {
    let t = crate::common::default_toml_with(
        "velocity_limit = 1.9198621771937625  # 110 deg/s\nacceleration_limit = 8.0\njerk_limit = 400.0      # full acceleration in 20 ms\n\n[[joints]]\nname = \"axis4\"",
        "velocity_limit = -1\nacceleration_limit = 8.0\njerk_limit = 400.0\n\n[[joints]]\nname = \"axis4\"",
    );
    assert_rejected(&t, "neg_vel", "joints[2].velocity_limit", "must be > 0, got -1");
    let t = crate::common::default_toml_with(
        "acceleration_limit = 20.0\njerk_limit = 1000.0     # full acceleration in 20 ms\n\n[[joints]]\nname = \"axis5\"",
        "acceleration_limit = 0.0\njerk_limit = 1000.0\n\n[[joints]]\nname = \"axis5\"",
    );
    assert_rejected(
        &t,
        "zero_acc",
        "joints[3].acceleration_limit",
        "must be > 0, got 0",
    );
    let t = crate::common::default_toml_with("command_timeout = 0.1", "command_timeout = 0.0");
    assert_rejected(&t, "timeout", "servo.command_timeout", "must be > 0");
    let t = crate::common::default_toml_with(
        "acceleration_limit = 20.0\njerk_limit = 1000.0     # full acceleration in 20 ms\n\n[[joints]]\nname = \"axis5\"",
        "acceleration_limit = 20.0\njerk_limit = -5.0\n\n[[joints]]\nname = \"axis5\"",
    );
    assert_rejected(&t, "neg_jerk", "joints[3].jerk_limit", "must be > 0, got -5");
    // Jerk limits on some joints only: the missing one is named.
    let t = crate::common::default_toml_with(
        "acceleration_limit = 20.0\njerk_limit = 1000.0     # full acceleration in 20 ms\n\n[[joints]]\nname = \"axis5\"",
        "acceleration_limit = 20.0\n\n[[joints]]\nname = \"axis5\"",
    );
    assert_rejected(
        &t,
        "some_jerk",
        "joints[3].jerk_limit",
        "on every joint or on none",
    );
}

#[test]
fn lower_not_below_upper_is_rejected() {
    let t = crate::common::default_toml_with(
        "position_min = -2.007128639793479    # -115 deg",
        "position_min = 2.5",
    );
    assert_rejected(&t, "bounds", "joints[4].position_min", "must be < position_max");
}

#[test]
fn a_chain_of_no_joints_or_too_many_is_refused() {
    // No joints at all.
    let text = servoloop::config::DEFAULT_CONFIG_TOML;
    let head = &text[..text.find("[[joints]]").unwrap()];
    let tail = &text[text.find("[servo]").unwrap()..];
    let empty = format!("joints = []\n{head}{tail}");
    assert_rejected(&empty, "empty", "joints", "a chain needs 1 to 8 joints, got 0");
    // Nine joints: the six twice over, renamed, minus three.
    let joints = &text[text.find("[[joints]]").unwrap()..text.find("[servo]").unwrap()];
    let extra = joints.replace("name = \"axis", "name = \"extra");
    let nine_blocks: Vec<&str> = extra
        .split("[[joints]]")
        .filter(|b| !b.trim().is_empty())
        .take(3)
        .collect();
    let nine = format!(
        "{head}{joints}[[joints]]{}\n{tail}",
        nine_blocks.join("[[joints]]")
    );
    let nine = nine.replace("closed_form = \"irb1400\"", "closed_form = \"none\"");
    assert_rejected(&nine, "nine", "joints", "a chain needs 1 to 8 joints, got 9");
}

#[test]
fn a_rate_outside_its_range_is_refused() {
    for (name, rate) in [("slow", "0.5"), ("fast", "25000.0")] {
        let t = crate::common::default_toml_with("rate_hz = 1000.0", &format!("rate_hz = {rate}"));
        assert_rejected(&t, name, "servo.rate_hz", "must be within 1..=20000 Hz");
    }
}

#[test]
fn names_and_choices_are_checked() {
    let t = crate::common::default_toml_with("name = \"irb1400\"", "name = \"IRB 1400\"");
    assert_rejected(&t, "name", "robot.name", "may only contain a-z, 0-9");
    let t = crate::common::default_toml_with("variant = \"uniform\"", "variant = \"medium\"");
    assert_rejected(
        &t,
        "variant",
        "servo.damping.variant",
        "unknown variant `medium`, expected `uniform` or `selective`",
    );
    let t = crate::common::default_toml_with("mode = \"clocked\"", "mode = \"bogus\"");
    assert_rejected(
        &t,
        "mode",
        "servo.mode",
        "unknown variant `bogus`, expected one of `clocked`, `triggered`, `polling`",
    );
    // The closed form is refused when the DH table does not have its structure.
    let t = crate::common::default_toml_with("alpha = -1.5707963267948966  # -90 deg", "alpha = 1.0");
    assert_rejected(
        &t,
        "structure",
        "robot.closed_form",
        "needs six joints with the IRB 1400's DH structure",
    );
}

#[test]
fn syntax_and_missing_files_are_config_errors() {
    let t = crate::common::default_toml_with("rate_hz = 1000.0", "rate_hz = = 1000.0");
    assert_rejected(&t, "syntax", "(syntax)", "");
    let t = crate::common::default_toml_with("rate_hz = 1000.0", "rate_hz = \"fast\"");
    assert_rejected(&t, "type", "servo.rate_hz", "invalid type");
    let out = bin()
        .args(["check", "--config", "/nonexistent/servoloop.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("/nonexistent/servoloop.toml: (file): cannot read")
    );
}

fn analyze_json(args: &[&str]) -> serde_json::Value {
    let out = bin().arg("analyze").args(args).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The documented JSON keys, with values consistent with the library.
#[test]
fn analyze_json_has_the_documented_keys() {
    let v = analyze_json(&[
        "--joints",
        "0.3,0.2,-0.3,0.4,0.9,0.2",
        "--twist",
        "0.1,0,0,0,0,0.2",
        "--wrench",
        "0,0,-10,0,0,0",
    ]);
    for key in [
        "joints",
        "position",
        "rotation",
        "jacobian",
        "singular_values",
        "sigma_min",
        "damping",
        "manipulability",
        "singularity",
        "dls_rates",
        "joint_rates",
        "joint_torques",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["jacobian"].as_array().unwrap().len(), 6);
    assert_eq!(v["jacobian"][0].as_array().unwrap().len(), 6);
    assert_eq!(v["rotation"].as_array().unwrap().len(), 3);
    assert_eq!(v["singularity"], "none");
    assert_eq!(v["damping"], 0.0);
    // J q_dot reproduces the twist (no limit active for this small twist).
    let j: Vec<Vec<f64>> = serde_json::from_value(v["jacobian"].clone()).unwrap();
    let qd: Vec<f64> = serde_json::from_value(v["joint_rates"].clone()).unwrap();
    let want = [0.1, 0.0, 0.0, 0.0, 0.0, 0.2];
    for r in 0..6 {
        let got: f64 = (0..6).map(|c| j[r][c] * qd[c]).sum();
        assert!((got - want[r]).abs() < 1e-9, "row {r}: {got}");
    }
    // Singular values descending.
    let sv: Vec<f64> = serde_json::from_value(v["singular_values"].clone()).unwrap();
    assert!(sv.windows(2).all(|w| w[0] >= w[1]));
    assert_eq!(sv[5], v["sigma_min"].as_f64().unwrap());
}

#[test]
fn analyze_at_the_wrist_singularity() {
    let v = analyze_json(&["--joints", "0,0,0,0,0,0", "--twist", "0,0,0,1,0,0"]);
    assert_eq!(v["singularity"], "wrist");
    assert!(v["sigma_min"].as_f64().unwrap() < 1e-9);
    assert!((v["damping"].as_f64().unwrap() - 0.05).abs() < 1e-9);
    assert!(v.get("joint_torques").is_none(), "not asked for");
}

#[test]
fn analyze_rejects_bad_arguments_with_exit_2() {
    for args in [
        &["--joints", "0,0,0"][..],
        &["--joints", "0,0,0,0,0,nan"][..],
        &["--joints", "0,0,0,0,0,0", "--twist", "1,2"][..],
    ] {
        let out = bin().arg("analyze").args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("--"),
            "names the argument"
        );
    }
}

/// `send --pose` takes x,y,z,qx,qy,qz,qw and checks the quaternion at parse time.
#[test]
fn send_pose_checks_its_quaternion() {
    let out = crate::common::servoloop()
        .args(["send", "--pose", "0.8,0,0.9,0,0,0,2", "--duration", "0.1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--pose") && err.contains("unit quaternion"), "{err}");
    let out = crate::common::servoloop()
        .args(["send", "--pose", "0.8,0,0.9", "--duration", "0.1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 7 values"));
}

/// The default build has no bridge: `bridge` says how to get one and exits 2 (a usage
/// error, before anything is opened).
#[cfg(not(feature = "zenoh"))]
#[test]
fn bridge_without_its_feature_says_how_to_build_it() {
    let out = bin().args(["bridge", "--robot", "irb1400"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--features zenoh"), "{stderr}");
}

/// With the bridge: a bad Zenoh endpoint or configuration file is a usage error (exit 2)
/// that names what was wrong, before any session is opened.
#[cfg(feature = "zenoh")]
#[test]
fn bridge_configuration_errors_exit_2_and_name_the_culprit() {
    let out = bin()
        .args(["bridge", "--robot", "irb1400", "--connect", "nonsense"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--connect") && stderr.contains("nonsense"),
        "{stderr}"
    );
    let out = bin()
        .args([
            "bridge",
            "--robot",
            "irb1400",
            "--zenoh-config",
            "/nonexistent/zenoh.json5",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("/nonexistent/zenoh.json5"), "{stderr}");
}

/// `collision --query` answers numbers or an error naming the pair, never `null`: a
/// negative radius and a zero half-space normal exit 2; a valid pair answers its distance.
#[test]
fn collision_query_refuses_a_shape_that_has_no_distance() {
    let query = |input: &str| {
        let mut child = crate::common::servoloop()
            .args(["collision", "--query"])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::io::Write::write_all(&mut child.stdin.take().unwrap(), input.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).to_string();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };
    let ball = |r: &str| format!("{{\"sphere\": {{\"center\": [0, 0, 0], \"radius\": {r}}}}}");
    let negative = format!("[[{}, {}]]", ball("-1"), ball("0.1"));
    let (code, _, stderr) = query(&negative);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("pair 0") && stderr.contains("radius"), "{stderr}");
    let flat = format!(
        "[[{}, {{\"halfspace\": {{\"point\": [0, 0, 0], \"normal\": [0, 0, 0]}}}}]]",
        ball("0.1")
    );
    let (code, _, stderr) = query(&flat);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("pair 0") && stderr.contains("normal"), "{stderr}");
    let apart = format!(
        "[[{}, {{\"sphere\": {{\"center\": [1, 0, 0], \"radius\": 0.1}}}}]]",
        ball("0.1")
    );
    let (code, stdout, stderr) = query(&apart);
    assert_eq!(code, Some(0), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    // Two 0.1 m balls 1 m apart: 0.8 m, exact in floating point to well under 1e-12.
    assert!(
        (v[0]["distance"].as_f64().unwrap() - 0.8).abs() < 1e-12,
        "{stdout}"
    );
}

/// `replay`, `plot` and `bridge --zenoh-config` read files with caps, as the configuration
/// does: /dev/zero (endless) and a sparse file past the largest recording are refused
/// before they are read whole, exit 2 naming the file.
#[test]
fn replay_plot_and_zenoh_config_refuse_endless_and_oversized_files() {
    let tmp = crate::common::TempDir::new("caps");
    let big = tmp.0.join("big.mcap");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(servoloop::recording::reader::MAX_RECORDING_FILE_BYTES + 1)
        .unwrap();
    let big = big.to_str().unwrap().to_string();
    let mut cases = vec![
        (vec!["replay", "/dev/zero"], "not a regular file"),
        (vec!["plot", "/dev/zero"], "not a regular file"),
        (vec!["replay", big.as_str()], "larger than"),
    ];
    if cfg!(feature = "zenoh") {
        cases.push((
            vec!["bridge", "--zenoh-config", "/dev/zero"],
            "not a regular file",
        ));
    }
    for (args, expect) in cases {
        let out = crate::common::servoloop().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
    }
}

/// `check --json` on a robot file, parsed.
fn check_json(config: &str) -> serde_json::Value {
    let out = bin()
        .args(["--config", config, "check", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("check --json prints one JSON document")
}

/// `check --json` lists every body in its link's own frame, as the file gave it: the UR5e's
/// `[[collision.bodies]]` entries one for one (link, points, radius; to the bit: nothing
/// but parsing lies between), and the Panda's URDF cylinder on `panda_link1` as the capsule
/// on its axis (origin z -0.1915, length 0.283: ends at -0.1915 -+ 0.1415, radius 0.06).
#[test]
fn check_json_lists_every_body_in_its_links_frame() {
    let ur = check_json("config/robots/ur5e.toml");
    let text = std::fs::read_to_string("config/robots/ur5e.toml").unwrap();
    let toml: toml::Value = toml::from_str(&text).unwrap();
    let given = toml["collision"]["bodies"].as_array().unwrap();
    let bodies = ur["collision"]["bodies"].as_array().unwrap();
    assert_eq!(bodies.len(), given.len(), "{ur:#}");
    for (k, (b, g)) in bodies.iter().zip(given).enumerate() {
        assert_eq!(b["index"], k);
        assert_eq!(b["link"].as_str(), g["link"].as_str(), "body {k}");
        assert_eq!(b["source"], "[[collision.bodies]]");
        let f = |v: &toml::Value| {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_float().unwrap())
                .collect::<Vec<_>>()
        };
        let j = |v: &serde_json::Value| {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect::<Vec<_>>()
        };
        let (a, bb, r) = if let Some(c) = g.get("capsule") {
            (f(&c["a"]), f(&c["b"]), c["radius"].as_float().unwrap())
        } else {
            let s = &g["sphere"];
            (f(&s["center"]), f(&s["center"]), s["radius"].as_float().unwrap())
        };
        assert_eq!(j(&b["a"]), a, "body {k}");
        assert_eq!(j(&b["b"]), bb, "body {k}");
        assert_eq!(b["radius"].as_f64().unwrap(), r, "body {k}");
        assert_eq!(b["shape"], if a == bb { "sphere" } else { "capsule" });
    }
    assert_eq!(ur["robot"], "ur5e");
    assert_eq!(ur["joints"].as_array().unwrap().len(), 6);

    let panda = check_json("config/robots/panda.toml");
    let bodies = panda["collision"]["bodies"].as_array().unwrap();
    let link1: Vec<&serde_json::Value> = bodies.iter().filter(|b| b["link"] == "panda_link1").collect();
    assert_eq!(link1.len(), 1, "{panda:#}");
    let b = link1[0];
    assert_eq!(b["source"], "URDF <collision>");
    let z = |v: &serde_json::Value| {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<_>>()
    };
    let (a, bb) = (z(&b["a"]), z(&b["b"]));
    // Float rounding of the origin plus half the length only.
    let near = |p: &[f64], want: [f64; 3]| p.iter().zip(want).all(|(x, w)| (x - w).abs() < 1e-12);
    assert!(
        near(&a, [0.0, 0.0, -0.333]) && near(&bb, [0.0, 0.0, -0.05])
            || near(&bb, [0.0, 0.0, -0.333]) && near(&a, [0.0, 0.0, -0.05]),
        "{a:?} {bb:?}"
    );
    assert_eq!(b["radius"].as_f64().unwrap(), 0.06);
    // The text summary's count.
    let out = bin()
        .args(["--config", "config/robots/panda.toml", "check"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("{} bodies", bodies.len())), "{text}");
}
