//! Many robots per host: one daemon per arm, each under its own robot name, on one
//! iceoryx2 prefix (what a cell with two arms runs; docs/realtime.md, "Many robots on one
//! host"). Real processes: two daemons and two simulators. Each robot's traffic stays on
//! its own services, and one daemon's death does not touch the other.

use crate::common::ipc::{PrefixGuard, unique_prefix};
use crate::common::spawn;
use servoloop::contract::{JointJogCommand, StatusCode};
use servoloop::ipc::{ClientPorts, receive_newest, send};
use std::time::{Duration, Instant};

#[test]
fn two_daemons_on_one_host_keep_to_their_own_robot() {
    let prefix = unique_prefix("two");
    let _g = PrefixGuard(prefix.clone());
    let daemon = |robot: &str| {
        spawn(
            robot,
            &[
                "run",
                "--robot",
                robot,
                "--iceoryx-prefix",
                &prefix,
                "--summary-interval",
                "0",
            ],
        )
    };
    let sim = |robot: &str| spawn(robot, &["sim", "--robot", robot, "--iceoryx-prefix", &prefix]);
    let a = daemon("arm_a");
    let _b = daemon("arm_b");
    let _sa = sim("arm_a");
    let _sb = sim("arm_b");
    let pa = ClientPorts::new("test-arm-a", "arm_a", Some(&prefix)).unwrap();
    let pb = ClientPorts::new("test-arm-b", "arm_b", Some(&prefix)).unwrap();
    let (jog_a, rates_a, rates_b) = (
        pa.jog_publisher().unwrap(),
        pa.rates_subscriber().unwrap(),
        pb.rates_subscriber().unwrap(),
    );
    let status_b = pb.status_subscriber().unwrap();
    // Only arm_a is jogged: arm_a moves, arm_b holds still with NO_COMMAND.
    let jog = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let start = Instant::now();
    let (mut moving_a, mut still_b) = (false, false);
    let mut seq = 0;
    while !(moving_a && still_b) {
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "a {moving_a}, b {still_b}"
        );
        seq += 1;
        let now = servoloop::ipc::monotonic_ns();
        send(
            &jog_a,
            JointJogCommand {
                seq,
                stamp_ns: now,
                dof: 6,
                reserved: 0,
                velocity: jog,
            },
        )
        .unwrap();
        if let (Some(r), _) = receive_newest(&rates_a) {
            moving_a |= r.velocity[0] == 0.2 && r.command_seq > 0;
        }
        if let (Some(r), _) = receive_newest(&rates_b) {
            still_b = r.joint_state_seq > 0
                && r.status == StatusCode::NoCommand as u32
                && r.velocity.iter().all(|v| *v == 0.0);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // arm_a's daemon killed: arm_b's goes on ticking, unaffected.
    a.signal(libc::SIGKILL);
    let ticks = |s: &servoloop::contract::ServoStatus| s.ticks;
    let before = loop {
        if let (Some(s), _) = receive_newest(&status_b) {
            break ticks(&s);
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    std::thread::sleep(Duration::from_millis(300));
    let after = loop {
        if let (Some(s), _) = receive_newest(&status_b) {
            break s;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(
        after.ticks > before + 200,
        "arm_b ticks on: {before} -> {}",
        after.ticks
    );
    assert_eq!(
        after.rejected_jog + after.rejected_twist + after.rejected_pose,
        0,
        "nothing of arm_a's reached arm_b"
    );
}
