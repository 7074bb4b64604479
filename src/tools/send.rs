//! `servoloop send`: publishes one twist, jog or pose command repeatedly at a fixed rate, with
//! fresh `seq` and stamps: a command source for trying the daemon from a shell (and a
//! separate process that tests can kill).

use crate::cli::args::SendArgs;
use crate::cli::{UsageError, joint_list};
use crate::config::Config;
use crate::contract::{JointJogCommand, MAX_JOINTS, POSE_FRAME_BASE, PoseCommand, TwistCommand, TwistFrame};
use crate::ipc::{ClientPorts, IpcError, send};
use crate::sys::clock::{Ticker, monotonic_ns};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Clone, Debug)]
pub enum SendCommand {
    /// vx, vy, vz (m/s), wx, wy, wz (rad/s), in `frame`.
    Twist { frame: TwistFrame, twist: [f64; 6] },
    /// Joint rates (rad/s), `dof` of them.
    Jog { dof: u32, velocity: [f64; MAX_JOINTS] },
    /// Tool position (m) and orientation (x, y, z, w), base frame.
    Pose {
        position: [f64; 3],
        orientation: [f64; 4],
    },
}

impl SendCommand {
    /// From `servoloop send`'s arguments (clap guarantees exactly one of the two).
    pub fn new(a: &SendArgs, config: &Config) -> Result<Self, UsageError> {
        if let Some(p) = &a.pose {
            return Ok(Self::Pose {
                position: [p[0], p[1], p[2]],
                orientation: [p[3], p[4], p[5], p[6]],
            });
        }
        match (&a.twist, &a.jog) {
            (Some(twist), None) => Ok(Self::Twist {
                frame: a.frame,
                twist: *twist,
            }),
            (None, Some(jog)) => {
                let n = config.robot().dof();
                let q = joint_list("jog", jog, n)?;
                let mut velocity = [0.0; MAX_JOINTS];
                velocity[..n].copy_from_slice(&q.as_slice()[..n]);
                Ok(Self::Jog {
                    dof: n as u32,
                    velocity,
                })
            }
            // clap enforces exactly one of the two.
            _ => Err(UsageError("send needs --twist, --jog or --pose".into())),
        }
    }
}

/// `servoloop send`: `cmd` at `--rate` to the robot `config` names for `--duration`
/// (default: until `shutdown`); how many commands went out.
pub fn command(
    a: &crate::cli::args::SendArgs,
    config: &crate::config::Config,
    cmd: &SendCommand,
    shutdown: &AtomicBool,
) -> Result<u64, IpcError> {
    let duration = a.duration.map(Duration::from_secs_f64);
    let prefix = a.ipc.iceoryx_prefix.as_deref();
    run(&config.robot().name, prefix, cmd, a.rate, duration, shutdown)
}

/// Publishes `cmd` at `rate_hz` until `shutdown` or `duration`. Returns messages sent.
pub fn run(
    robot: &str,
    prefix: Option<&str>,
    cmd: &SendCommand,
    rate_hz: f64,
    duration: Option<Duration>,
    shutdown: &AtomicBool,
) -> Result<u64, IpcError> {
    let ports = ClientPorts::new("servoloop-send", robot, prefix)?;
    let twist_pub = ports.twist_publisher()?;
    let jog_pub = ports.jog_publisher()?;
    let pose_pub = ports.pose_publisher()?;
    let start = monotonic_ns();
    let end = duration.map(|d| start + d.as_nanos() as u64);
    let mut ticker = Ticker::new((1e9 / rate_hz).round() as u64, start);
    let mut seq = 0;
    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        ticker.wait();
        seq += 1;
        let stamp_ns = monotonic_ns();
        match cmd {
            SendCommand::Twist { frame, twist } => {
                send(&twist_pub, TwistCommand::new(seq, stamp_ns, *frame, *twist))?
            }
            SendCommand::Jog { dof, velocity } => send(
                &jog_pub,
                JointJogCommand {
                    seq,
                    stamp_ns,
                    dof: *dof,
                    reserved: 0,
                    velocity: *velocity,
                },
            )?,
            SendCommand::Pose {
                position,
                orientation,
            } => send(
                &pose_pub,
                PoseCommand {
                    seq,
                    stamp_ns,
                    frame: POSE_FRAME_BASE,
                    reserved: 0,
                    position: *position,
                    orientation: *orientation,
                },
            )?,
        }
    }
    Ok(seq)
}
