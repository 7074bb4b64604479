//! A perception system: streams a target pose at 30 Hz (a camera's rate), a 3 cm circle
//! around the tool's pose at start, and prints the pose error the daemon reports.
//!
//! ```text
//! cargo run --release -- run --iceoryx-prefix demo_ &
//! cargo run --release -- sim --iceoryx-prefix demo_ --lag 0.02 &
//! cargo run --release --example pose_client -- --iceoryx-prefix demo_
//! ```
//!
//! The start pose comes from the first joint state (the simulator's or the controller's)
//! through the default robot's forward kinematics; targets are in the base frame.

use nalgebra::{Rotation3, UnitQuaternion};
use servoloop::config::Config;
use servoloop::contract::{POSE_FRAME_BASE, PoseCommand, StatusCode};
use servoloop::ipc::{ClientPorts, monotonic_ns, receive_newest, send};
use servoloop::kinematics::joint_vec;
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let prefix = args
        .iter()
        .position(|a| a == "--iceoryx-prefix")
        .and_then(|i| args.get(i + 1))
        .cloned();
    let config = Config::default_irb1400();
    let ports = ClientPorts::new("pose-client", &config.robot().name, prefix.as_deref())?;
    let pose_pub = ports.pose_publisher()?;
    let joints = ports.joint_state_subscriber()?;
    let status = ports.status_subscriber()?;

    // The tool's pose now: where the circle is centred.
    let waited = Instant::now();
    let q = loop {
        if let (Some(js), _) = receive_newest(&joints) {
            break joint_vec(&js.position[..config.robot().dof()]);
        }
        if waited.elapsed() > Duration::from_secs(5) {
            return Err("no joint state within 5 s: start the simulator or a controller".into());
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let f = config.robot().chain.frames(&q);
    let orientation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.tool_rot));
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_secs(4) {
        seq += 1;
        let t = start.elapsed().as_secs_f64();
        let w = std::f64::consts::TAU / 2.0; // one turn in 2 s: 9.4 cm/s
        let position = [
            f.tool_point.x + 0.03 * (w * t).cos() - 0.03,
            f.tool_point.y + 0.03 * (w * t).sin(),
            f.tool_point.z,
        ];
        let cmd = PoseCommand {
            seq,
            stamp_ns: monotonic_ns(),
            frame: POSE_FRAME_BASE,
            reserved: 0,
            position,
            orientation: [orientation.i, orientation.j, orientation.k, orientation.w],
        };
        send(&pose_pub, cmd)?;
        if let (Some(s), _) = receive_newest(&status)
            && seq % 6 == 0
        {
            let name = StatusCode::from_u32(s.status)
                .map(StatusCode::name)
                .unwrap_or("?");
            println!(
                "pose error {:6.2} mm {:.4} rad  status {name}",
                s.pose_error_linear * 1e3,
                s.pose_error_angular
            );
        }
        std::thread::sleep(Duration::from_millis(33));
    }
    Ok(())
}
