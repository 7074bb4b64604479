//! A remote command source (feature `zenoh`): what a teleoperation station on another host
//! runs. It sends a constant base-frame twist over Zenoh to a `servoloop bridge
//! --accept-commands`, which re-stamps it and hands it to the daemon.
//!
//! ```text
//! # on the robot's host
//! servoloop bridge --listen tcp/0.0.0.0:7447 --accept-commands &
//! # on the station
//! cargo run --release --features zenoh --example remote_teleop -- \
//!     --connect tcp/ROBOT_HOST:7447 --robot irb1400 --rate 100 --duration 5
//! ```
//!
//! Each sample is the contract's `TwistCommand` bytes, encoded
//! `application/octet-stream;servoloop::TwistCommand`, with the contract version as its
//! attachment and a Zenoh timestamp (the bridge drops commands older than its
//! `--max-command-age`). Options: `--twist vx,vy,vz,wx,wy,wz` (m/s, rad/s, base frame;
//! default 2 cm/s along x), `--duration S` (default: until killed), `--count N` (stop after
//! N commands). Above 100 per second the commands go in bursts every 10 ms (how the bridge
//! test floods it).

use servoloop::bridge::{key, native::encoding_of};
use servoloop::contract::{CONTRACT_VERSION, TwistCommand, TwistFrame, payload_bytes};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let connect = arg(&args, "--connect").unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let robot = arg(&args, "--robot").unwrap_or_else(|| "irb1400".into());
    let rate: f64 = arg(&args, "--rate").map_or(Ok(100.0), |r| r.parse())?;
    let duration = arg(&args, "--duration").map(|d| d.parse::<f64>()).transpose()?;
    let count = arg(&args, "--count").map(|d| d.parse::<u64>()).transpose()?;
    let twist: Vec<f64> = arg(&args, "--twist")
        .unwrap_or_else(|| "0.02,0,0,0,0,0".into())
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let twist: [f64; 6] = twist.try_into().map_err(|_| "--twist takes six numbers")?;

    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"")?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    config.insert_json5("connect/endpoints", &serde_json::to_string(&[&connect])?)?;
    config.insert_json5("timestamping/enabled", "true")?;
    let session = zenoh::open(config).wait()?;
    let publisher = session
        .declare_publisher(key(&robot, "twist_command"))
        .encoding(encoding_of::<TwistCommand>())
        .express(true)
        .wait()?;
    let burst = (rate / 100.0).max(1.0) as u64;
    let start = Instant::now();
    let mut seq = 0u64;
    while duration.is_none_or(|d| start.elapsed().as_secs_f64() < d) && count.is_none_or(|n| seq < n) {
        if seq.is_multiple_of(burst) {
            let due = Duration::from_secs_f64(seq as f64 / rate);
            std::thread::sleep(due.saturating_sub(start.elapsed()));
        }
        seq += 1;
        // The bridge re-stamps on arrival: a stamp of this host's clock means nothing there.
        let cmd = TwistCommand::new(seq, 0, TwistFrame::Base, twist);
        publisher
            .put(payload_bytes(&cmd).to_vec())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .timestamp(session.new_timestamp())
            .wait()?;
    }
    println!("sent {seq} twists to {}", key(&robot, "twist_command"));
    Ok(())
}
