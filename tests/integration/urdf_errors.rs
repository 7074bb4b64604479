//! Every bad-URDF case exits 2 through the real binary, naming the file, the element (link
//! or joint) and the reason. Table-driven: each case is a small URDF and what stderr must
//! say.

use crate::common::servoloop;

/// Links l0..l{n} and revolute joints j1..j{n} between them (a valid chain), with
/// `joint_extra(i)` spliced into joint i.
fn chain(n: usize, joint_extra: impl Fn(usize) -> String) -> String {
    let mut s = String::from("<robot name=\"t\">\n");
    for i in 0..=n {
        s += &format!("<link name=\"l{i}\"/>\n");
    }
    for i in 1..=n {
        let extra = joint_extra(i);
        let limit = if extra.contains("<limit") {
            ""
        } else {
            "<limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/>"
        };
        let origin = if extra.contains("<origin") {
            ""
        } else {
            "<origin xyz=\"0 0 0.1\"/>"
        };
        let axis = if extra.contains("<axis") {
            ""
        } else {
            "<axis xyz=\"0 0 1\"/>"
        };
        let ty = if extra.contains("type=") {
            String::new()
        } else {
            "type=\"revolute\"".into()
        };
        s += &format!(
            "<joint name=\"j{i}\" {ty} {}><parent link=\"l{}\"/><child link=\"l{i}\"/>{origin}{axis}{limit}{}</joint>\n",
            extra.split('|').next().unwrap_or(""),
            i - 1,
            extra.split('|').nth(1).unwrap_or(""),
        );
    }
    s + "</robot>\n"
}

/// `attr|elements` for joint `at`, nothing elsewhere.
fn at(at: usize, text: &'static str) -> impl Fn(usize) -> String {
    move |i| if i == at { text.to_string() } else { String::new() }
}

#[test]
fn every_bad_urdf_exits_2_naming_the_element() {
    let cases: Vec<(&str, String, Vec<&str>, &[&str])> = vec![
        ("malformed", "<robot name=\"t\"><link name=\"a\"></robot>".into(), vec![], &["(xml)", "not a readable URDF"]),
        (
            "missing link",
            chain(2, |_| String::new()).replace("<child link=\"l2\"/>", "<child link=\"nowhere\"/>"),
            vec![],
            &["joint \"j2\"", "child link \"nowhere\" does not exist"],
        ),
        (
            "cycle",
            chain(3, |_| String::new()).replace("<parent link=\"l0\"/>", "<parent link=\"l3\"/>"),
            vec!["--base-link", "l1"],
            &["lies on a cycle"],
        ),
        ("no such base", chain(2, |_| String::new()), vec!["--base-link", "base"], &["link \"base\"", "base link does not exist"]),
        ("no such tip", chain(2, |_| String::new()), vec!["--tip-link", "tool0"], &["link \"tool0\"", "tip link does not exist"]),
        (
            "tip not below base",
            chain(3, |_| String::new()),
            vec!["--base-link", "l2", "--tip-link", "l1"],
            &["link \"l1\"", "is not below the base link \"l2\""],
        ),
        ("non-finite origin", chain(2, at(2, "|<origin xyz=\"0 nan 0\"/>")), vec![], &["joint \"j2\"", "origin xyz must be finite"]),
        ("zero axis", chain(2, at(1, "|<axis xyz=\"0 0 0\"/>")), vec![], &["joint \"j1\"", "axis is zero"]),
        (
            "lower above upper",
            chain(2, at(2, "|<limit lower=\"1\" upper=\"-1\" velocity=\"1\" effort=\"1\"/>")),
            vec![],
            &["joint \"j2\"", "lower (1) is above upper (-1)"],
        ),
        (
            "zero velocity",
            chain(2, at(1, "|<limit lower=\"-1\" upper=\"1\" velocity=\"0\" effort=\"1\"/>")),
            vec![],
            &["joint \"j1\"", "<limit velocity> must be positive"],
        ),
        (
            "negative velocity",
            chain(2, at(1, "|<limit lower=\"-1\" upper=\"1\" velocity=\"-2\" effort=\"1\"/>")),
            vec![],
            &["joint \"j1\"", "<limit velocity> must be positive"],
        ),
        ("nine joints", chain(9, |_| String::new()), vec![], &["joint \"j9\"", "more than 8 movable joints"]),
        (
            "mimic on the chain",
            chain(2, at(2, "|<mimic joint=\"j1\"/>")),
            vec![],
            &["joint \"j2\"", "mimic joint on the chain"],
        ),
        ("floating", chain(2, at(1, "type=\"floating\"|")), vec![], &["joint \"j1\"", "type Floating is not supported"]),
        ("planar", chain(2, at(2, "type=\"planar\"|")), vec![], &["joint \"j2\"", "type Planar is not supported"]),
        (
            "branching tree",
            chain(2, |_| String::new()).replace(
                "</robot>",
                "<link name=\"finger\"/><joint name=\"f\" type=\"fixed\"><parent link=\"l1\"/><child link=\"finger\"/></joint></robot>",
            ),
            vec![],
            &["link \"l0\"", "branches: give --tip-link, one of [\"finger\", \"l2\"]"],
        ),
        (
            "two parents",
            chain(2, |_| String::new()).replace(
                "</robot>",
                "<joint name=\"again\" type=\"fixed\"><parent link=\"l0\"/><child link=\"l2\"/></joint></robot>",
            ),
            vec![],
            &["link \"l2\"", "is the child of two joints"],
        ),
    ];
    let dir = std::env::temp_dir().join(format!("servoloop-bad-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text, extra, expect) in cases {
        let path = dir.join(format!("{}.urdf", name.replace(' ', "_")));
        std::fs::write(&path, &text).unwrap();
        let out = servoloop()
            .arg("--urdf")
            .arg(&path)
            .args(&extra)
            .arg("check")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: exit code; stderr {stderr}");
        assert!(
            stderr.contains(&path.display().to_string()),
            "{name}: the file is named: {stderr}"
        );
        for e in expect {
            assert!(stderr.contains(e), "{name}: expected {e:?} in {stderr}");
        }
    }
    // The valid chain itself passes, so the cases above fail for their own reason.
    let ok = dir.join("ok.urdf");
    std::fs::write(&ok, chain(2, |_| String::new())).unwrap();
    let out = servoloop().arg("--urdf").arg(&ok).arg("check").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `servoloop --config DIR/arm.toml check`.
fn check_toml(dir: &std::path::Path) -> std::process::Output {
    servoloop()
        .arg("--config")
        .arg(dir.join("arm.toml"))
        .arg("check")
        .output()
        .unwrap()
}

/// A URDF problem reached through a TOML names the URDF file; a `[joint_limits]` key for
/// a joint that is not on the chain names the TOML key.
#[test]
fn urdf_errors_through_a_toml_name_the_right_file() {
    let dir = std::env::temp_dir().join(format!("servoloop-urdf-toml-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("arm.urdf"),
        chain(
            2,
            at(
                2,
                "|<limit lower=\"-1\" upper=\"1\" velocity=\"0\" effort=\"1\"/>",
            ),
        ),
    )
    .unwrap();
    let defaults = servoloop::config::URDF_DEFAULTS_TOML.replacen(
        "name = \"from-urdf\"",
        "name = \"arm\"\nurdf = \"arm.urdf\"",
        1,
    );
    std::fs::write(dir.join("arm.toml"), &defaults).unwrap();
    let out = check_toml(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("arm.urdf: joint \"j2\": <limit velocity> must be positive"),
        "{stderr}"
    );
    // The missing velocity given in the TOML: valid, and `check` says where it came from.
    let fixed = defaults.replacen(
        "\n[servo]\n",
        "\n[joint_limits.j2]\nvelocity_limit = 0.5\n\n[servo]\n",
        1,
    );
    std::fs::write(dir.join("arm.toml"), &fixed).unwrap();
    let out = check_toml(&dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        stdout.contains("velocity: config [joint_limits]; acceleration: default: full speed in 0.25 s"),
        "{stdout}"
    );
    let typo = defaults.replacen(
        "\n[servo]\n",
        "\n[joint_limits.j7]\nacceleration_limit = 5.0\n\n[servo]\n",
        1,
    );
    std::fs::write(dir.join("arm.toml"), &typo).unwrap();
    let out = check_toml(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("arm.toml: joint_limits.j7: no movable joint of that name"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// URDF 1.2's `<limit acceleration>` is the acceleration limit when the TOML gives none
/// (and `check` says it came from the URDF); URDF 1.0 files get the default rule.
#[test]
fn urdf_1_2_acceleration_limits_are_read() {
    let dir = std::env::temp_dir().join(format!("servoloop-urdf12-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = chain(
        2,
        at(
            2,
            "|<limit lower=\"-1\" upper=\"1\" velocity=\"2\" acceleration=\"4.5\" effort=\"1\"/>",
        ),
    )
    .replacen("<robot name=\"t\">", "<robot name=\"t\" version=\"1.2\">", 1);
    let path = dir.join("v12.urdf");
    std::fs::write(&path, text).unwrap();
    let c = servoloop::config::Config::load(
        &servoloop::config::ConfigSource::urdf(&path, None, None),
        &servoloop::config::Overrides::default(),
    )
    .unwrap();
    let l = &c.robot().limits;
    assert_eq!(l.acceleration[1], 4.5, "j2 from <limit acceleration>");
    assert_eq!(
        l.acceleration[0],
        1.0 / 0.25,
        "j1 (no acceleration given) by the rule"
    );
    let out = servoloop()
        .arg("--urdf")
        .arg(&path)
        .arg("check")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("velocity: URDF <limit>; acceleration: URDF <limit>"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
