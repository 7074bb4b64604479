//! The obstacles service (contract version 7): a published table through the pure step
//! (it stops an approach as a configured obstacle does, replaces the `dynamic` ones and
//! the previous table, and a bad one is rejected whole, counted, and changes nothing),
//! and through the real daemon with a real iceoryx2 publisher.

use crate::collision::{Cmd, KEEP_TOL, Sim, hand_bottom, panda_with, ready, table};
use servoloop::contract::{
    Channel, MAX_OBSTACLE_ENTRIES, OBSTACLE_BOX, ObstacleEntry, ObstacleTable, PairKind, RejectReason,
    StatusCode, TOPIC_OBSTACLES,
};
use std::time::Duration;

const DOWN: [f64; 6] = [0.0, 0.0, -0.5, 0.0, 0.0, 0.0];

/// A table of `entries` stamped at the simulation's clock.
fn published(sim: &Sim, seq: u64, entries: &[ObstacleEntry]) -> ObstacleTable {
    ObstacleTable::new(seq, sim.now, entries)
}

/// A table top at height `z` under the Panda's hand: `collision::table`'s box (clear of
/// the base column, which a half-space at that height would cut through).
fn floor(id: u32, z: f64) -> ObstacleEntry {
    ObstacleEntry::cuboid(id, [0.65, 0.0, z - 0.1], [0.8, 1.2, 0.2], [0.0, 0.0, 0.0, 1.0])
}

/// Drives straight down for `ticks`; the lowest the hand came (m, base z).
fn drive_down(sim: &mut Sim, ticks: usize) -> f64 {
    let mut lowest = f64::INFINITY;
    for _ in 0..ticks {
        sim.tick(&Cmd::Twist(DOWN));
        lowest = lowest.min(hand_bottom(&sim.config, &sim.q));
    }
    lowest
}

/// Drives straight down onto a table top at `z` until the hand is within 1 mm of `d_s`
/// above it, at most 3 s; the lowest the hand came (m, base z).
fn descend_onto(sim: &mut Sim, z: f64) -> f64 {
    let ds = sim.config.collision().params.security;
    let mut lowest = f64::INFINITY;
    for _ in 0..3000 {
        sim.tick(&Cmd::Twist(DOWN));
        lowest = lowest.min(hand_bottom(&sim.config, &sim.q));
        if lowest - z < ds + 1e-3 {
            break;
        }
    }
    lowest
}

#[test]
fn a_published_floor_stops_an_approach_at_the_security_distance_and_is_reported_by_slot() {
    let config = panda_with("");
    let ds = config.collision().params.security;
    let mut sim = Sim::new(config, ready());
    let start = hand_bottom(&sim.config, &sim.q);
    // 15 cm down: lower, the arm's own body stops it first.
    let z = start - 0.15;
    // Slots 0 and 1 are kept but not checked; the floor is slot 2.
    let mut off = ObstacleEntry::sphere(10, [0.4, 0.0, z + 0.05], 0.05);
    off.enabled = 0;
    let t = published(&sim, 1, &[off, off, floor(12, z)]);
    assert_eq!(sim.servo.offer_obstacles(&t, sim.now), Ok(()));
    assert_eq!(sim.servo.obstacle_table(), (1, 1));
    // One second: the hand reaches d_s.
    let lowest = drive_down(&mut sim, 1000) - z;
    let end = hand_bottom(&sim.config, &sim.q) - z;
    assert!(lowest >= ds - KEEP_TOL, "came within {lowest} m (d_s {ds})");
    assert!(
        lowest < ds + 2e-3,
        "stopped {lowest} m above the floor, short of d_s {ds}"
    );
    assert!(sim.flags & StatusCode::CollisionLimited.flag() != 0);
    let (d, kind, _, other) = sim.servo.collision_fields();
    assert_eq!((kind, other), (PairKind::DynamicObstacle, 2));
    assert!((d - end).abs() < 1e-3, "reported {d}, measured {end}");
    assert_eq!(sim.servo.counters.obstacle_tables, 1);
}

#[test]
fn a_table_replaces_the_previous_one_and_the_dynamic_obstacles_but_not_the_static_ones() {
    // A static table top 0.32 m up and a configured dynamic one 0.40 m up (the hand
    // starts 0.47 m up; below 0.3 m the arm's own body stops the descent).
    let dynamic = "[[collision.obstacles]]\nname = \"placeholder\"\ndynamic = true\n\
                   box = { center = [0.65, 0.0, 0.30], size = [0.8, 1.2, 0.2] }\n";
    let config = panda_with(&format!("{}{dynamic}", table(0.32)));
    let ds = config.collision().params.security;
    let mut sim = Sim::new(config, ready());
    let first = descend_onto(&mut sim, 0.40);
    assert!(
        (first - 0.40 - ds).abs() < 2e-3,
        "held above the dynamic floor: {first}"
    );
    assert_eq!(
        sim.servo.collision_fields().3,
        1,
        "the configured obstacle's index"
    );
    // An empty table removes the dynamic floor; the static table stays.
    let empty = published(&sim, 1, &[]);
    assert_eq!(sim.servo.offer_obstacles(&empty, sim.now), Ok(()));
    let second = descend_onto(&mut sim, 0.32);
    assert!(
        (second - 0.32 - ds).abs() < 1e-3,
        "held {} m above the static table",
        second - 0.32
    );
    let (_, kind, _, other) = sim.servo.collision_fields();
    assert_eq!((kind, other), (PairKind::Obstacle, 0));
    // A published table top 1 cm under the hand (inside d_s) replaces the empty table:
    // the descent is refused at once, a retreat is not.
    let here = hand_bottom(&sim.config, &sim.q);
    let up = published(&sim, 2, &[floor(0, here - 0.01)]);
    assert_eq!(sim.servo.offer_obstacles(&up, sim.now), Ok(()));
    let third = drive_down(&mut sim, 500);
    assert!(third >= here - KEEP_TOL, "went on down from {here} to {third}");
    for _ in 0..300 {
        sim.tick(&Cmd::Twist([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]));
    }
    let back = hand_bottom(&sim.config, &sim.q);
    assert!(back > here + 0.03, "the retreat was refused: {here} -> {back}");
    assert_eq!(sim.servo.obstacle_table(), (2, 1));
}

/// Every malformed table: (what is wrong, the table's entry, the reason).
fn malformed() -> Vec<(&'static str, ObstacleEntry, RejectReason)> {
    let ok = ObstacleEntry::sphere(0, [0.5, 0.0, 0.2], 0.05);
    let with = |f: &dyn Fn(&mut ObstacleEntry)| {
        let mut e = ok;
        f(&mut e);
        e
    };
    vec![
        (
            "a NaN centre",
            with(&|e| e.params[0] = f64::NAN),
            RejectReason::NonFinite,
        ),
        (
            "an infinite radius",
            with(&|e| e.params[3] = f64::INFINITY),
            RejectReason::NonFinite,
        ),
        (
            "a zero radius",
            with(&|e| e.params[3] = 0.0),
            RejectReason::BadShape,
        ),
        (
            "a negative radius",
            with(&|e| e.params[3] = -0.1),
            RejectReason::BadShape,
        ),
        (
            "a centre 1 km away",
            with(&|e| e.params[0] = 1000.0),
            RejectReason::OutOfRange,
        ),
        ("an unknown kind", with(&|e| e.kind = 9), RejectReason::BadShape),
        (
            "an empty slot within count",
            ObstacleEntry::default(),
            RejectReason::BadShape,
        ),
        ("enabled = 2", with(&|e| e.enabled = 2), RejectReason::BadShape),
        (
            "a zero normal",
            ObstacleEntry::halfspace(0, [0.0; 3], [0.0; 3]),
            RejectReason::BadShape,
        ),
        (
            "a box of zero height",
            ObstacleEntry::cuboid(0, [0.5, 0.0, 0.1], [0.2, 0.2, 0.0], [0.0, 0.0, 0.0, 1.0]),
            RejectReason::BadShape,
        ),
        (
            "a box with a quaternion of norm 2",
            ObstacleEntry::cuboid(0, [0.5, 0.0, 0.1], [0.2, 0.2, 0.2], [0.0, 0.0, 0.0, 2.0]),
            RejectReason::BadQuaternion,
        ),
        (
            "security at the influence distance",
            with(&|e| {
                e.influence_distance = 0.05;
                e.security_distance = 0.05
            }),
            RejectReason::BadShape,
        ),
        (
            "an influence distance of 3 m",
            with(&|e| e.influence_distance = 3.0),
            RejectReason::OutOfRange,
        ),
        (
            "a NaN security distance",
            with(&|e| e.security_distance = f64::NAN),
            RejectReason::NonFinite,
        ),
    ]
}

#[test]
fn a_malformed_table_is_rejected_whole_counted_and_changes_nothing() {
    let config = panda_with("");
    let ds = config.collision().params.security;
    let mut sim = Sim::new(config, ready());
    let z = hand_bottom(&sim.config, &sim.q) - 0.2;
    let good = published(&sim, 1, &[floor(0, z)]);
    assert_eq!(sim.servo.offer_obstacles(&good, sim.now), Ok(()));
    let mut seq = 1;
    let mut rejected = 0;
    // A table of more entries than it holds, and one from the future.
    let mut too_many = published(&sim, 0, &[]);
    too_many.count = MAX_OBSTACLE_ENTRIES as u32 + 1;
    let mut future = published(&sim, 0, &[floor(0, 0.0)]);
    future.stamp_ns += 10_000_000_000;
    let mut tables = vec![
        ("count 17", too_many, RejectReason::OutOfRange),
        ("a future stamp", future, RejectReason::FutureStamp),
    ];
    for (what, bad, reason) in malformed() {
        // The bad entry after a good one: the good one must not be taken either.
        tables.push((what, published(&sim, 0, &[floor(1, z + 0.1), bad]), reason));
    }
    for (what, table, reason) in tables {
        seq += 1;
        let table = ObstacleTable { seq, ..table };
        assert_eq!(sim.servo.offer_obstacles(&table, sim.now), Err(reason), "{what}");
        rejected += 1;
        assert_eq!(sim.servo.counters.rejected_obstacles, rejected, "{what}");
        assert_eq!(
            sim.servo.last_reject,
            Some((Channel::Obstacles, reason)),
            "{what}"
        );
        assert_eq!(sim.servo.obstacle_table(), (1, 1), "{what}: the good table stays");
        sim.tick(&Cmd::Twist(DOWN));
        assert!(
            sim.servo.last_output().flags & StatusCode::InvalidInput.flag() != 0,
            "{what}: INVALID_INPUT until a good table"
        );
    }
    // The first table still holds the arm: the floor at z, not the rejected one above it.
    let lowest = drive_down(&mut sim, 3000);
    assert!(
        (lowest - z - ds).abs() < 2e-3,
        "held {} m above the floor",
        lowest - z
    );
    // A good table clears INVALID_INPUT.
    let again = published(&sim, seq + 1, &[floor(0, z)]);
    assert_eq!(sim.servo.offer_obstacles(&again, sim.now), Ok(()));
    sim.tick(&Cmd::Twist(DOWN));
    assert_eq!(sim.servo.last_output().flags & StatusCode::InvalidInput.flag(), 0);
}

#[test]
fn a_robot_without_a_body_refuses_every_table() {
    let text = servoloop::config::DEFAULT_CONFIG_TOML;
    let bodiless = servoloop::config::Config::from_toml(
        &text[..text.find("[collision]").unwrap()],
        "x",
        &Default::default(),
    )
    .unwrap();
    let mut servo = servoloop::servo::step::Servo::new(&bodiless);
    let t = ObstacleTable::new(1, 0, &[floor(0, 0.0)]);
    assert_eq!(servo.offer_obstacles(&t, 0), Err(RejectReason::ObstaclesRefused));
    assert_eq!(servo.counters.rejected_obstacles, 1);
}

/// The daemon (the default robot, its shipped body model) takes a table from a real
/// publisher on `servoloop/irb1400/obstacles`: a floor under the tool turns a downward
/// twist into COLLISION_LIMITED rates that no longer move the tool down, the status
/// reports the table and the slot; a NaN table is rejected and counted, the floor stays;
/// an empty table lets the twist through again.
#[test]
fn the_daemon_takes_tables_from_the_obstacles_service() {
    use servoloop::ipc::{monotonic_ns, publisher, send};
    let (_g, daemon, mut c) = crate::common::ipc::started("obst", &[], false);
    let config = servoloop::config::Config::default_irb1400();
    let chain = &config.robot().chain;
    let obstacles = publisher::<ObstacleTable, _>(&c.ports.node, "irb1400", TOPIC_OBSTACLES).unwrap();
    let down = [0.0, 0.0, -0.2, 0.0, 0.0, 0.0];
    // The tool's vertical speed the rates ask for (m/s).
    let jacobian = chain.jacobian(&c.q);
    let vz = |r: &servoloop::contract::JointRates| {
        let qd = servoloop::kinematics::joint_vec(&r.velocity[..6]);
        (jacobian * qd)[2]
    };
    let free = c.pump_until(
        Duration::from_secs(5),
        "the free twist",
        |c| {
            c.publish_base_twist(down);
        },
        |r, _| vz(r) < -0.19,
    );
    assert_eq!(free.flags & StatusCode::CollisionLimited.flag(), 0);
    // A slab whose top is 5 cm below the tool point, under the tool only: inside the
    // influence distance of the tool's bodies, so the damper must stop the descent.
    let tool = chain.moving_frames(&c.q).tool_point;
    let slab = ObstacleEntry::cuboid(
        3,
        [tool.x, tool.y, tool.z - 0.1],
        [0.2, 0.2, 0.1],
        [0.0, 0.0, 0.0, 1.0],
    );
    let floor_table = ObstacleTable::new(1, monotonic_ns(), &[slab]);
    send(&obstacles, floor_table).unwrap();
    c.pump_until(
        Duration::from_secs(5),
        "the floor in force",
        |c| {
            c.publish_base_twist(down);
        },
        |r, s| {
            r.flags & StatusCode::CollisionLimited.flag() != 0
                && vz(r) > -0.02
                && s.is_some_and(|s| {
                    s.obstacle_tables == 1
                        && s.obstacle_table_seq == 1
                        && s.dynamic_obstacles == 1
                        && s.min_pair_kind == PairKind::DynamicObstacle as u32
                        && s.min_pair_other == 0
                })
        },
    );
    let mut nan = ObstacleTable::new(2, monotonic_ns(), &[slab]);
    nan.entries[0].params[5] = f64::NAN;
    send(&obstacles, nan).unwrap();
    c.pump_until(
        Duration::from_secs(5),
        "the NaN table rejected",
        |c| {
            c.publish_base_twist(down);
        },
        |r, s| {
            vz(r) > -0.02
                && s.is_some_and(|s| {
                    s.rejected_obstacles == 1
                        && s.last_reject_channel == Channel::Obstacles as u32
                        && s.last_reject_reason == RejectReason::NonFinite as u32
                        && s.obstacle_table_seq == 1
                })
        },
    );
    send(&obstacles, ObstacleTable::new(3, monotonic_ns(), &[])).unwrap();
    c.pump_until(
        Duration::from_secs(5),
        "the twist free again",
        |c| {
            c.publish_base_twist(down);
        },
        |r, s| vz(r) < -0.19 && s.is_some_and(|s| s.obstacle_table_seq == 3 && s.dynamic_obstacles == 0),
    );
    drop(c);
    daemon.signal(libc::SIGTERM);
    let (code, stderr) = daemon.wait(Duration::from_secs(5));
    assert_eq!(code, Some(0), "{stderr}");
}

/// A box entry's quaternion turns it: a box long along x, turned 90 degrees about z, is
/// long along y.
#[test]
fn a_box_entry_is_placed_by_its_quaternion() {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let e = ObstacleEntry::cuboid(0, [1.0, 2.0, 3.0], [0.4, 0.1, 0.2], [0.0, 0.0, s, s]);
    assert_eq!(e.kind, OBSTACLE_BOX);
    let o = servoloop::servo::step::entry_obstacle(&e, &Default::default())
        .unwrap()
        .unwrap();
    let servoloop::collision::ObstacleShape::Box(b) = o.shape else {
        panic!("a box: {o:?}")
    };
    let long = b.rotation * nalgebra::Vector3::new(b.half.x, 0.0, 0.0);
    assert!(
        (long - nalgebra::Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-12,
        "{long}"
    );
    assert_eq!(b.center, nalgebra::Vector3::new(1.0, 2.0, 3.0));
}

/// A scenario's obstacles are checked as the daemon checks a table's entries, at load:
/// each error names the file, the key under `obstacles[i]` and the reason; placed at
/// the start's tool point, only their points move.
#[test]
fn a_scenario_obstacle_is_checked_at_load_and_placed_at_the_start() {
    use servoloop::tools::scenario::Scenario;
    let base = "name = \"x\"\ncommand_rate_hz = 100.0\n[[segments]]\nname = \"h\"\nkind = \"hold\"\nduration = 1.0\n";
    for (obstacle, key, reason) in [
        (
            "sphere = { center = [0.0, 0.0, 0.0], radius = 0.0 }",
            "obstacles[0].sphere",
            "degenerate",
        ),
        (
            "halfspace = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 0.0] }",
            "obstacles[0].halfspace",
            "degenerate",
        ),
        (
            "box = { center = [1e4, 0.0, 0.0], size = [0.1, 0.1, 0.1] }",
            "obstacles[0].box",
            "physical range",
        ),
        ("", "obstacles[0]", "exactly one"),
        (
            "sphere = { center = [0.0, 0.0, 0.0], radius = 0.1 }\ncolour = 1",
            "obstacles[0].colour",
            "unknown field",
        ),
    ] {
        let text = format!("{base}[[obstacles]]\nname = \"o\"\n{obstacle}\n");
        let e = Scenario::from_toml(&text, "mine.toml").expect_err(obstacle);
        assert_eq!(
            (e.file.as_str(), e.key.as_str()),
            ("mine.toml", key),
            "{obstacle}: {e}"
        );
        assert!(e.reason.contains(reason), "{obstacle}: {e}");
    }
    let table = Scenario::load("table").unwrap();
    let names: Vec<&str> = table.obstacles.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(names, ["table", "box"]);
    let placed = table.obstacles[0].placed([1.0, 2.0, 3.0]);
    assert_eq!(&placed.params[..6], &[1.0, 2.0, 2.78, 0.4, 0.5, 0.2]);
}

/// Pressed on into a table by a twist straight at it, the tool stands still: the damper's
/// change of the rates is the twist change nearest the command's (the solve's own metric),
/// so the rest of the twist (zero) is kept. Over 2.5 s of pressing after contact the tool
/// moves less than 3 mm along the table and turns less than 3 mrad (measured: 0.6 mm/s
/// and 0.2 mrad/s, the share the metric's joint weight leaves; in the Euclidean joint
/// metric the arm slides a few cm/s along the table until its own body stops it).
#[test]
fn pressing_on_into_a_table_keeps_the_tool_still() {
    let config = panda_with(&table(0.32));
    let ds = config.collision().params.security;
    let mut sim = Sim::new(config, ready());
    let lowest = descend_onto(&mut sim, 0.32);
    assert!((lowest - 0.32 - ds).abs() < 1e-3, "reached {lowest}");
    let frames = |sim: &Sim| sim.config.robot().chain.frames(&sim.q);
    let (p0, r0) = (sim.tool(), frames(&sim).tool_rot);
    drive_down(&mut sim, 2500);
    let (p1, r1) = (sim.tool(), frames(&sim).tool_rot);
    let slide = ((p1 - p0).x.powi(2) + (p1 - p0).y.powi(2)).sqrt();
    let turn = nalgebra::Rotation3::from_matrix_unchecked(r1 * r0.transpose()).angle();
    assert!(slide < 3e-3, "slid {slide} m");
    assert!(turn < 3e-3, "turned {turn} rad");
    assert!(hand_bottom(&sim.config, &sim.q) - 0.32 >= ds - KEEP_TOL);
}

/// `servoloop check` says which configured obstacles the first table replaces.
#[test]
fn check_marks_the_dynamic_obstacles() {
    let dir = crate::common::TempDir::new("dynchk");
    let path = dir.0.join("cell.toml");
    let text = format!(
        "{}\n[[collision.obstacles]]\nname = \"placeholder\"\ndynamic = true\n\
         sphere = {{ center = [0.8, 0.0, 0.3], radius = 0.05 }}\n\
         [[collision.obstacles]]\nname = \"pillar\"\n\
         capsule = {{ a = [-0.5, 0.5, 0.0], b = [-0.5, 0.5, 1.0], radius = 0.05 }}\n",
        servoloop::config::DEFAULT_CONFIG_TOML
    );
    std::fs::write(&path, text).unwrap();
    let out = crate::common::servoloop()
        .arg("--config")
        .arg(&path)
        .arg("check")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = |name: &str| {
        stdout
            .lines()
            .find(|l| l.contains(&format!("{name:?}")))
            .unwrap_or_else(|| panic!("no line for {name}: {stdout}"))
            .to_string()
    };
    assert!(line("placeholder").contains("dynamic"), "{stdout}");
    assert!(!line("pillar").contains("dynamic"), "{stdout}");
}
