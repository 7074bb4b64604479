//! A command source: sends a constant tool-point twist at 100 Hz and prints the joint
//! rates the daemon answers with.
//!
//! ```text
//! cargo run --release -- run --iceoryx-prefix demo_ &
//! cargo run --release --example twist_client -- --iceoryx-prefix demo_ --hold-joints
//! ```
//!
//! `--hold-joints` also publishes a fixed joint state (a stand-in controller), so the
//! example works without a robot or the simulator.

use servoloop::contract::{FRAME_BASE, JointState, StatusCode, TwistCommand};
use servoloop::ipc::{ClientPorts, monotonic_ns, receive_newest, send};
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let prefix = args
        .iter()
        .position(|a| a == "--iceoryx-prefix")
        .and_then(|i| args.get(i + 1))
        .cloned();
    let hold = args.iter().any(|a| a == "--hold-joints");

    let ports = ClientPorts::new("twist-client", "irb1400", prefix.as_deref())?;
    let twist_pub = ports.twist_publisher()?;
    let rates = ports.rates_subscriber()?;
    let joints = if hold {
        Some(ports.joint_state_publisher()?)
    } else {
        None
    };

    // 2 cm/s along base x, 0.1 rad/s about base z: small enough for any pose.
    let (linear, angular) = ([0.02, 0.0, 0.0], [0.0, 0.0, 0.1]);
    let q = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2, 0.0, 0.0];
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_secs(2) {
        seq += 1;
        let now = monotonic_ns();
        if let Some(p) = &joints {
            send(
                p,
                JointState {
                    seq,
                    stamp_ns: now,
                    dof: 6,
                    reserved: 0,
                    position: q,
                    velocity: [0.0; 8],
                },
            )?;
        }
        send(
            &twist_pub,
            TwistCommand {
                seq,
                stamp_ns: now,
                frame: FRAME_BASE,
                reserved: 0,
                linear,
                angular,
            },
        )?;
        if let (Some(r), _) = receive_newest(&rates)
            && seq % 10 == 0
        {
            let status = StatusCode::from_u32(r.status)
                .map(StatusCode::name)
                .unwrap_or("?");
            println!(
                "rates {:>7.4?} rad/s  status {status:<17} sigma_min {:.3}",
                &r.velocity[..6],
                r.sigma_min
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}
