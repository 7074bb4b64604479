//! The typed command line: every argv the binary renders for its children parses back to
//! the same value, and argument errors exit 2 before any child starts (through the real
//! binary). Also the two bugs the layout issue found: `sim --robot` was ignored, and
//! `demo --mode bogus` exited 1 from the child instead of 2.

use crate::common::ipc::{PrefixGuard, unique_prefix};
use crate::common::{servoloop, spawn};
use clap::Parser as _;
use servoloop::cli::args::{BenchPongArgs, Cli, Command, IpcArgs, RunArgs, SimArgs, SimRobotArgs};
use servoloop::cli::argv::{ChildArgs, argv};
use servoloop::config::{ConfigSource, LoopMode};
use servoloop::ipc::{ClientPorts, receive_newest};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn parse_back<A: ChildArgs>(config: Option<&Path>, args: &A) -> Cli {
    let source = match config {
        Some(p) => ConfigSource::toml(p),
        None => ConfigSource::default(),
    };
    parse_back_from(&source, args)
}

fn parse_back_from<A: ChildArgs>(source: &ConfigSource, args: &A) -> Cli {
    let mut full = vec!["servoloop".to_string()];
    full.extend(argv(source, args));
    Cli::try_parse_from(&full).unwrap_or_else(|e| panic!("{full:?} does not parse: {e}"))
}

fn every_run_option() -> RunArgs {
    RunArgs {
        ipc: IpcArgs {
            robot: Some("r2".into()),
            iceoryx_prefix: Some("pfx_".into()),
        },
        rate: Some(2500.5),
        mode: Some(LoopMode::Clocked),
        phase_lock: true,
        no_phase_lock: false,
        max_spin: Some(0.0001 + 0.0002),
        duration: Some(1.25),
        summary_interval: 0.1 + 0.2, // not exactly representable: must still round-trip
        fifo_priority: Some(80),
        cpu: vec![1, 0],
        no_mlock: true,
        strict_rt: true,
        histogram_dir: Some(PathBuf::from("/tmp/some dir/h")),
        histogram_log_max_bytes: 1 << 20,
        recording: servoloop::cli::args::RecordArgs {
            record: Some(PathBuf::from("/tmp/rec dir")),
            record_file_bytes: 3 << 20,
            record_max_bytes: 7 << 20,
            black_box_seconds: 2.5,
            black_box_dir: Some(PathBuf::from("/tmp/bb dir")),
        },
    }
}

fn every_sim_option() -> SimArgs {
    SimArgs {
        ipc: IpcArgs {
            robot: Some("r2".into()),
            iceoryx_prefix: Some("pfx_".into()),
        },
        rate: 333.0,
        on_rates: true,
        spin_us: 250,
        cycle_spin_us: 150,
        robot_model: SimRobotArgs {
            lag: 0.02,
            delay: 0.003,
            noise: 1e-5,
        },
        initial: Some(vec![-0.5, 0.25, 1e-17, -3.0, 0.0, 1.0 / 3.0]),
        duration: Some(2.0),
        summary_json: true,
        limits: Some(servoloop::cli::args::SimLimits::Franka),
        seed: 42,
        histogram_dir: Some(PathBuf::from("out")),
        cpu: Some(1),
        fifo_priority: Some(70),
    }
}

#[test]
fn run_args_round_trip_through_the_parser() {
    for (config, args) in [
        (None, RunArgs::default()),
        (Some(Path::new("cfg.toml")), every_run_option()),
    ] {
        let cli = parse_back(config, &args);
        assert_eq!(cli.config.as_deref(), config);
        assert_eq!(cli.command, Command::Run(args));
    }
}

/// A URDF source (with both links) reaches the children as it was given.
#[test]
fn urdf_source_round_trips_through_the_parser() {
    let source = ConfigSource::urdf("robots/my arm.urdf", Some("base_link"), Some("tool0"));
    let cli = parse_back_from(&source, &every_run_option());
    assert_eq!(cli.source(), source);
    assert_eq!(cli.command, Command::Run(every_run_option()));
}

#[test]
fn sim_args_round_trip_through_the_parser() {
    for args in [SimArgs::default(), every_sim_option()] {
        assert_eq!(parse_back(None, &args).command, Command::Sim(args));
    }
}

#[test]
fn bench_pong_args_round_trip_through_the_parser() {
    for args in [
        BenchPongArgs::default(),
        BenchPongArgs {
            iceoryx_prefix: Some("p_".into()),
            polling: true,
            udp: Some(40000),
            relay: Some("arm".into()),
            zenoh: Some("tcp/127.0.0.1:7447".into()),
            cpu: Some(0),
            fifo_priority: Some(80),
        },
    ] {
        assert_eq!(parse_back(None, &args).command, Command::BenchPong(args));
    }
}

/// The `Default` of the typed arguments is what the binary means without options.
#[test]
fn defaults_match_the_parser() {
    let run = Cli::try_parse_from(["servoloop", "run"]).unwrap();
    assert_eq!(run.command, Command::Run(RunArgs::default()));
    let sim = Cli::try_parse_from(["servoloop", "sim"]).unwrap();
    assert_eq!(sim.command, Command::Sim(SimArgs::default()));
}

/// stderr of a run that must exit 2.
fn exit_2(args: &[&str]) -> String {
    let start = Instant::now();
    let out = servoloop().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    // A demo that started its children would run for seconds; a usage error is immediate.
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "{args:?} took {:?}",
        start.elapsed()
    );
    stderr
}

/// The line that says what was wrong (clap adds usage lines after it).
fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or("")
}

/// Forwarded values are checked like `run` checks them, with the same message, before
/// any child starts.
#[test]
fn demo_and_bench_reject_bad_forwarded_values_like_run() {
    let run = exit_2(&["run", "--mode", "bogus"]);
    assert!(run.contains("invalid value 'bogus' for '--mode <MODE>'"), "{run}");
    for cmd in ["demo", "bench"] {
        let e = exit_2(&[cmd, "--mode", "bogus"]);
        assert_eq!(first_line(&e), first_line(&run), "{cmd}");
    }
    // A rate out of range: `run` and `demo` get it from the configuration's check.
    let run = exit_2(&["run", "--rate", "0"]);
    assert!(
        run.contains("--rate (overrides servo.rate_hz): must be within 1..=20000 Hz"),
        "{run}"
    );
    assert_eq!(exit_2(&["demo", "--rate", "0"]), run);
    // Values clap checks: the same message wherever the flag appears.
    for (flag, value) in [("--lag", "-1"), ("--noise", "nan")] {
        let sim = exit_2(&["sim", flag, value]);
        let demo = exit_2(&["demo", flag, value]);
        assert_eq!(first_line(&sim), first_line(&demo), "{flag}");
    }
    let e = exit_2(&["bench", "--rate", "30000"]);
    assert!(e.contains("must be within 1..=20000 Hz"), "{e}");
    let e = exit_2(&["run", "--fifo-priority", "100"]);
    assert!(e.contains("--fifo-priority"), "{e}");
    let e = exit_2(&["sim", "--robot", "Bad Name"]);
    assert!(e.contains("may only contain a-z"), "{e}");
    let e = exit_2(&["sim", "--initial", "0,0"]);
    assert!(e.contains("--initial: expected 6 values"), "{e}");
}

/// `sim --robot r2` and `run --robot r2` talk on the same services: the daemon answers
/// the simulator's joint states (before the fix the simulator always used `irb1400`).
#[test]
fn sim_robot_meets_run_robot() {
    let prefix = unique_prefix("robot");
    let _g = PrefixGuard(prefix.clone());
    let _daemon = spawn(
        "daemon",
        &[
            "run",
            "--robot",
            "r2",
            "--iceoryx-prefix",
            &prefix,
            "--summary-interval",
            "0",
        ],
    );
    let _sim = spawn("sim", &["sim", "--robot", "r2", "--iceoryx-prefix", &prefix]);
    let ports = ClientPorts::new("test-robot-r2", "r2", Some(&prefix)).unwrap();
    let status = ports.status_subscriber().unwrap();
    let start = Instant::now();
    loop {
        if let (Some(s), _) = receive_newest(&status)
            && s.last_joint_state_seq > 100
        {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "the r2 daemon never answered the r2 simulator"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // And nothing talks on the default robot's services under this prefix.
    let default = ClientPorts::new("test-robot-default", "irb1400", Some(&prefix)).unwrap();
    let rates = default.rates_subscriber().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    assert!(receive_newest(&rates).0.is_none());
}

#[test]
fn bridge_args_round_trip_through_the_parser() {
    use servoloop::cli::args::BridgeArgs;
    for args in [
        BridgeArgs::default(),
        BridgeArgs {
            robots: vec!["a".into(), "b".into()],
            iceoryx_prefix: Some("p_".into()),
            connect: vec!["tcp/127.0.0.1:7447".into(), "tls/h:7448".into()],
            listen: vec!["tls/0.0.0.0:7449".into()],
            zenoh_config: Some(PathBuf::from("/etc/z.json5")),
            decimate: 3,
            accept_commands: true,
            insecure: true,
            max_command_age: 0.25,
            max_command_rate: 500.5,
            stats_interval: 0.2,
            duration: Some(1.5),
            nice: 5,
            cpu: vec![0, 1],
            ros2: servoloop::cli::args::Ros2Args {
                ros2: true,
                ros_domain: 42,
                ros_namespace: "/cell1".into(),
                ros_node_name: "arm".into(),
                ros_twist_topic: "/teleop/twist".into(),
                ros_jog_topic: "jog".into(),
                ros_pose_topic: "~/pose".into(),
                ros_status_topic: "~/s".into(),
                ros_rates_topic: "/forward_velocity_controller/commands".into(),
                ros_rates_joints: vec!["j2".into(), "j1".into()],
                ros_joint_states_topic: "/robot/joint_states".into(),
                ros_joint_states: true,
                ros_base_frame: Some("world".into()),
                ros_tool_frame: Some("flange".into()),
            },
        },
    ] {
        assert_eq!(parse_back(None, &args).command, Command::Bridge(args));
    }
    let bridge = Cli::try_parse_from(["servoloop", "bridge"]).unwrap();
    assert_eq!(bridge.command, Command::Bridge(BridgeArgs::default()));
}

#[test]
fn egm_and_rsi_args_round_trip_through_the_parser() {
    use servoloop::cli::adapters::ToolRtArgs;
    use servoloop::cli::args::{AdapterArgs, EgmArgs, IpcArgs, RsiArgs};
    let adapter = AdapterArgs {
        ipc: IpcArgs {
            robot: Some("cell1".into()),
            iceoryx_prefix: Some("p_".into()),
        },
        listen: Some("127.0.0.1:16510".parse().unwrap()),
        controller: Some(servoloop::cli::adapters::controller_addr("192.168.125.1:6511").unwrap()),
        session_timeout: Some(0.5),
        answer_timeout: Some(0.003),
        answer_spin: Some(0.0002),
        duration: Some(1.5),
        rt: ToolRtArgs {
            cpu: Some(1),
            fifo_priority: Some(70),
        },
    };
    let egm = EgmArgs {
        adapter: adapter.clone(),
        cycle: 0.012,
    };
    assert_eq!(parse_back(None, &egm).command, Command::Egm(egm));
    // A controller named by its address alone (any source port), IPv6 too.
    let rsi = RsiArgs {
        adapter: AdapterArgs {
            controller: Some(servoloop::cli::adapters::controller_addr("fe80::1").unwrap()),
            ..adapter
        },
        cycle: 0.012,
    };
    assert_eq!(parse_back(None, &rsi).command, Command::Rsi(rsi));
    // The defaults round-trip too (no --listen: the interface's port).
    let bare = RsiArgs {
        adapter: AdapterArgs::default(),
        cycle: 0.004,
    };
    assert_eq!(parse_back(None, &bare).command, Command::Rsi(bare));
    // The emulators' defaults in code are the command line's.
    use servoloop::cli::args::{EmulateArgs, EmulateEgmArgs, EmulateKind, EmulateRsiArgs};
    let target: std::net::SocketAddr = "127.0.0.1:7000".parse().unwrap();
    for (kind, want) in [
        ("egm", EmulateKind::Egm(EmulateEgmArgs::defaults(target))),
        ("rsi", EmulateKind::Rsi(EmulateRsiArgs::defaults(target))),
    ] {
        let cli = Cli::try_parse_from(["servoloop", "emulate", kind, "--target", "127.0.0.1:7000"]).unwrap();
        assert_eq!(cli.command, Command::Emulate(EmulateArgs { kind: want.clone() }));
        // And each renders back to itself, its start joints too.
        let full = match want {
            EmulateKind::Egm(a) => argv(
                &ConfigSource::default(),
                &EmulateEgmArgs {
                    initial: Some(vec![0.1, -0.2]),
                    ..a
                },
            ),
            EmulateKind::Rsi(a) => argv(
                &ConfigSource::default(),
                &EmulateRsiArgs {
                    initial: Some(vec![0.1, -0.2]),
                    ..a
                },
            ),
        };
        let back = Cli::try_parse_from(std::iter::once("servoloop".to_string()).chain(full)).unwrap();
        let Command::Emulate(EmulateArgs { kind: k }) = back.command else {
            panic!("{kind}: not emulate");
        };
        let initial = match k {
            EmulateKind::Egm(a) => a.initial,
            EmulateKind::Rsi(a) => a.initial,
        };
        assert_eq!(initial, Some(vec![0.1, -0.2]), "{kind}");
    }
    // RSI has two cycles; anything else is refused by the parser.
    let e = Cli::try_parse_from(["servoloop", "rsi", "--cycle", "0.008"]).unwrap_err();
    assert!(e.to_string().contains("IPO_FAST"), "{e}");
}
