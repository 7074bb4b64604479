//! A controller's side of the loop: publishes a joint state on a fixed 1 kHz cycle,
//! notifies, and waits for the rates that answer it with `ipc::AnswerWait` (a short spin,
//! then the event), for 2 s; prints the round trips' median and worst, and how many
//! answers came. The wait ends on a cycle timer armed once per cycle, before the sample
//! goes out, not on a timeout of its own (docs/ipc-contract.md, "Waiting for the answer").
//!
//! ```text
//! cargo run --release -- run --mode predictive --iceoryx-prefix demo_ &
//! cargo run --release --example controller -- --iceoryx-prefix demo_ --spin-us 200
//! ```
//!
//! The joint state is fixed (a robot holding still): enough to see the timing. A real
//! controller would send its measured joints and apply the answer's `velocity` (rad/s).

use servoloop::contract::JointState;
use servoloop::ipc::{ClientPorts, monotonic_ns, send};
use servoloop::sys::clock::{CycleTimer, Ticker};
use std::time::Duration;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let prefix = value("--iceoryx-prefix");
    let spin_us: u64 = value("--spin-us").map_or(Ok(200), |s| s.parse())?;

    let ports = ClientPorts::new("controller", "irb1400", prefix.as_deref())?;
    let joints = ports.joint_state_publisher()?;
    let joints_event = ports.joint_state_notifier()?;
    let mut answers = ports.answer_wait(Duration::from_micros(spin_us))?;

    let q = [0.3, 0.2, -0.3, 0.4, 0.9, 0.2, 0.0, 0.0];
    let period_ns = 1_000_000;
    let mut ticker = Ticker::new(period_ns, monotonic_ns());
    let mut answer_deadline = CycleTimer::new()?;
    let mut round_trips = Vec::with_capacity(2000);
    let mut missing = 0;
    for seq in 1..=2000u64 {
        ticker.wait();
        // Stop waiting for this sample's answer 100 us before the next cycle.
        answer_deadline.arm_at(ticker.next_deadline_ns() - period_ns / 10);
        let stamp = monotonic_ns();
        let state = JointState {
            seq,
            stamp_ns: stamp,
            dof: 6,
            reserved: 0,
            position: q,
            velocity: [0.0; 8],
        };
        send(&joints, state)?;
        joints_event.notify()?;
        match answers.wait_for_until(seq, &answer_deadline) {
            Some(r) if r.joint_state_seq == seq => round_trips.push(monotonic_ns() - stamp),
            _ => missing += 1,
        }
    }
    round_trips.sort_unstable();
    let us = |ns: u64| ns as f64 / 1e3;
    match (round_trips.get(round_trips.len() / 2), round_trips.last()) {
        (Some(p50), Some(max)) => println!(
            "{} answers, {missing} missing or late; round trip p50 {:.1} us, max {:.1} us",
            round_trips.len(),
            us(*p50),
            us(*max)
        ),
        _ => println!("no answers: is `servoloop run` running on the same --iceoryx-prefix?"),
    }
    Ok(())
}
