//! The `servoloop` command: parse arguments, validate them into a typed configuration,
//! hand over to the library. Exit codes: 0 success, 1 runtime failure, 2 bad configuration
//! or bad arguments.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use servoloop::config::{Config, ConfigError, Overrides};
use servoloop::daemon::{self, DaemonError, DaemonOptions};
use servoloop::kinematics::{JointVec, Twist, Wrench, joint_vec};
use servoloop::servo::analysis::analyze;
use servoloop::tools::demo::{self, DemoOptions};
use servoloop::tools::report;
use servoloop::tools::scenario::Scenario;
use servoloop::tools::send::SendCommand;
use servoloop::tools::sim::{self, SimOptions};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "servoloop",
    version,
    about = "Real-time Cartesian servo for industrial arms"
)]
struct Cli {
    /// Robot and servo configuration (TOML). Default: the embedded ABB IRB 1400.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the servo daemon (iceoryx2 services servoloop/ROBOT/...).
    Run(RunArgs),
    /// Validate the configuration and print a robot summary.
    Check,
    /// Loopback simulator: publishes joint states, integrates the daemon's rates.
    Sim(SimArgs),
    /// Daemon + simulator + a scenario, then a report (the quickest way to see it work).
    Demo(DemoArgs),
    /// Publish one twist or jog command repeatedly (a command source from the shell).
    Send(SendArgs),
    /// Show a running daemon's live counters and latency percentiles, refreshing in place.
    Stats(StatsArgs),
    /// Measure the whole loop (daemon + simulator) against the machine's own floor.
    Bench(BenchArgs),
    /// The responder of the bench's ping-pong baselines (started by `bench`).
    #[command(hide = true)]
    BenchPong(BenchPongArgs),
    /// Print the IPC contract's payload layouts (sizes, offsets, type names).
    Contract {
        /// Machine-readable form, for clients in other languages to check themselves.
        #[arg(long)]
        json: bool,
    },
    /// Kinematics and the damped solve at one configuration.
    Analyze {
        /// Joint positions q1,...,qn (rad).
        #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
        joints: String,
        /// Tool-point twist vx,vy,vz,wx,wy,wz (m/s, rad/s, base frame).
        #[arg(long, value_name = "VX,VY,VZ,WX,WY,WZ", allow_hyphen_values = true)]
        twist: Option<String>,
        /// Tool wrench fx,fy,fz,mx,my,mz (N, N m about the tool point, base frame).
        #[arg(long, value_name = "FX,FY,FZ,MX,MY,MZ", allow_hyphen_values = true)]
        wrench: Option<String>,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Robot name (service names servoloop/ROBOT/...); overrides robot.name.
    #[arg(long)]
    robot: Option<String>,
    /// Loop rate in Hz; overrides servo.rate_hz.
    #[arg(long)]
    rate: Option<f64>,
    /// clocked (fixed rate), triggered (answer each joint-state event) or polling
    /// (busy-poll each sample); overrides servo.mode.
    #[arg(long)]
    mode: Option<String>,
    /// iceoryx2 prefix for every shared-memory file: isolates this daemon and its clients.
    #[arg(long, value_name = "PREFIX")]
    iceoryx_prefix: Option<String>,
    /// Stop after this many seconds (as on SIGTERM).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Seconds between periodic summaries in the log (0: only at exit).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    summary_interval: f64,
    /// SCHED_FIFO priority 1..=99 (0: off); overrides realtime.fifo_priority.
    #[arg(long, value_name = "N")]
    fifo_priority: Option<i32>,
    /// Pin to these CPUs (comma list); overrides realtime.cpus.
    #[arg(long, value_name = "CPU,...")]
    cpu: Option<String>,
    /// Do not lock memory (overrides realtime.lock_memory).
    #[arg(long)]
    no_mlock: bool,
    /// Any real-time setup step that fails is fatal (exit code 2).
    #[arg(long)]
    strict_rt: bool,
    /// Write each latency histogram as NAME.hgrm and all of them as an interval log
    /// (servoloop.hlog) here, at each summary interval and at exit.
    #[arg(long, value_name = "DIR")]
    histogram_dir: Option<PathBuf>,
}

/// How the simulated robot departs from ideal (shared by `sim` and `demo`).
#[derive(clap::Args, Debug)]
struct SimRobotArgs {
    /// First-order actuator lag time constant (s).
    #[arg(long, default_value_t = 0.0)]
    lag: f64,
    /// Transport delay of the commands (s).
    #[arg(long, default_value_t = 0.0)]
    delay: f64,
    /// Standard deviation of position noise on the published joints (rad).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
}

impl SimRobotArgs {
    /// (lag, delay, noise), each checked >= 0.
    fn checked(&self) -> Result<(f64, f64, f64), UsageError> {
        Ok((
            non_negative("lag", self.lag)?,
            non_negative("delay", self.delay)?,
            non_negative("noise", self.noise)?,
        ))
    }
}

#[derive(clap::Args, Debug)]
struct SimArgs {
    /// Robot name; overrides robot.name.
    #[arg(long)]
    robot: Option<String>,
    /// Joint-state publication rate (Hz).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Publish one joint state per received JointRates (pairs with `run --mode triggered`).
    #[arg(long)]
    on_rates: bool,
    #[command(flatten)]
    robot_model: SimRobotArgs,
    /// Start configuration q1,...,qn (rad); default sim.initial_joints.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
    initial: Option<String>,
    #[arg(long, value_name = "PREFIX")]
    iceoryx_prefix: Option<String>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Print the summary as one JSON line on stdout at exit.
    #[arg(long)]
    summary_json: bool,
    /// Seed of the position noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the round-trip histogram as round_trip.hgrm here at exit.
    #[arg(long, value_name = "DIR")]
    histogram_dir: Option<PathBuf>,
    /// Pin the simulator to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
}

#[derive(clap::Args, Debug)]
struct DemoArgs {
    /// A built-in scenario (tour, line, circle, tool_rotation, wrist_singularity, shoulder,
    /// joint_limit, timeout, garbage) or a scenario file.
    #[arg(long, default_value = "tour")]
    scenario: String,
    /// Daemon loop rate (Hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Daemon mode: clocked or triggered.
    #[arg(long)]
    mode: Option<String>,
    /// How ideal the simulated robot is.
    #[command(flatten)]
    robot_model: SimRobotArgs,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// No progress line on stderr.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args, Debug)]
struct SendArgs {
    /// Tool-point twist vx,vy,vz,wx,wy,wz (m/s, rad/s).
    #[arg(
        long,
        value_name = "VX,VY,VZ,WX,WY,WZ",
        allow_hyphen_values = true,
        conflicts_with = "jog"
    )]
    twist: Option<String>,
    /// Frame of the twist's axes: base or tool.
    #[arg(long, default_value = "base")]
    frame: String,
    /// Joint rates q1,...,qn (rad/s).
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
    jog: Option<String>,
    /// Publication rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    #[arg(long, value_name = "PREFIX")]
    iceoryx_prefix: Option<String>,
}

#[derive(clap::Args, Debug)]
struct StatsArgs {
    #[arg(long)]
    robot: Option<String>,
    #[arg(long, value_name = "PREFIX")]
    iceoryx_prefix: Option<String>,
    /// Print one status and exit (no screen refresh).
    #[arg(long)]
    once: bool,
    /// Refresh interval (s).
    #[arg(long, default_value_t = 0.5)]
    interval: f64,
    /// With --once: print the status as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct BenchArgs {
    /// Seconds per measurement (each baseline and the servo run).
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// clocked, triggered (event wake-ups) or polling (busy polling).
    #[arg(long, default_value = "clocked")]
    mode: String,
    /// Pin the daemon (and the baselines' loop) to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Pin the simulator to this CPU.
    #[arg(long)]
    sim_cpu: Option<usize>,
    /// SCHED_FIFO priority for the daemon.
    #[arg(long)]
    fifo_priority: Option<i32>,
    /// Where the .hgrm files, the interval log and the SVG plot go.
    #[arg(long, default_value = "bench-out")]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct BenchPongArgs {
    #[arg(long)]
    iceoryx_prefix: Option<String>,
    #[arg(long)]
    polling: bool,
    #[arg(long)]
    udp: Option<u16>,
    #[arg(long)]
    cpu: Option<usize>,
}

fn check_prefix(p: &Option<String>) -> Result<(), UsageError> {
    match p {
        Some(p) => {
            servoloop::ipc::validate_prefix(p).map_err(|r| UsageError(format!("--iceoryx-prefix: {r}")))
        }
        None => Ok(()),
    }
}

fn check_rate(rate: f64, max: f64) -> Result<f64, UsageError> {
    if rate.is_finite() && (1.0..=max).contains(&rate) {
        Ok(rate)
    } else {
        Err(UsageError(format!(
            "--rate: must be within 1..={max} Hz, got {rate}"
        )))
    }
}

fn non_negative(arg: &str, v: f64) -> Result<f64, UsageError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(UsageError(format!("--{arg}: must be >= 0, got {v}")))
    }
}

/// The demo ran but the servo broke a limit or produced a non-finite rate: exit code 1.
#[derive(Debug, thiserror::Error)]
#[error("the demo failed: {0}")]
struct DemoFailed(String);

/// A usage error found after clap: reported like clap's own, exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct UsageError(String);

fn parse_list(arg: &str, what: &str, expected: usize) -> Result<Vec<f64>, UsageError> {
    let values: Result<Vec<f64>, _> = arg.split(',').map(|s| s.trim().parse::<f64>()).collect();
    let values = values.map_err(|e| UsageError(format!("--{what}: {e} in {arg:?}")))?;
    if values.len() != expected {
        return Err(UsageError(format!(
            "--{what}: expected {expected} values, got {}",
            values.len()
        )));
    }
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(UsageError(format!("--{what}: values must be finite, got {v}")));
    }
    Ok(values)
}

fn seconds(arg: &str, v: f64) -> Result<std::time::Duration, UsageError> {
    if (0.0..1e9).contains(&v) {
        Ok(std::time::Duration::from_secs_f64(v))
    } else {
        Err(UsageError(format!(
            "--{arg}: must be a number of seconds >= 0, got {v}"
        )))
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let overrides = match &cli.command {
        Command::Run(a) => Overrides {
            robot_name: a.robot.clone(),
            rate_hz: a.rate,
            mode: a.mode.clone(),
        },
        _ => Overrides::default(),
    };
    let config = Config::load(cli.config.as_deref(), &overrides)?;
    match cli.command {
        Command::Run(a) => {
            check_prefix(&a.iceoryx_prefix)?;
            let mut realtime = config.realtime.clone();
            if let Some(p) = a.fifo_priority {
                if !(0..=99).contains(&p) {
                    return Err(UsageError(format!("--fifo-priority: must be 0..=99, got {p}")).into());
                }
                realtime.fifo_priority = (p > 0).then_some(p);
            }
            if let Some(list) = &a.cpu {
                let cpus: Result<Vec<usize>, _> =
                    list.split(',').map(|c| c.trim().parse::<usize>()).collect();
                realtime.cpus = cpus.map_err(|e| UsageError(format!("--cpu: {e} in {list:?}")))?;
            }
            realtime.lock_memory &= !a.no_mlock;
            realtime.strict |= a.strict_rt;
            let opts = DaemonOptions {
                realtime,
                histogram_dir: a.histogram_dir,
                prefix: a.iceoryx_prefix,
                duration: a.duration.map(|d| seconds("duration", d)).transpose()?,
                summary_interval: Some(seconds("summary-interval", a.summary_interval)?)
                    .filter(|d| !d.is_zero()),
            };
            daemon::install_signal_handlers();
            match daemon::run(&config, &opts, &daemon::SHUTDOWN) {
                Ok(_) => {}
                Err(e @ (DaemonError::AlreadyRunning { .. } | DaemonError::Realtime(_))) => {
                    return Err(UsageError(e.to_string()).into());
                }
                Err(e) => return Err(anyhow::Error::new(e).context("servo daemon")),
            }
        }
        Command::Check => {
            print!("{}", report::robot_summary(&config));
        }
        Command::Sim(a) => {
            check_prefix(&a.iceoryx_prefix)?;
            check_rate(a.rate, 20_000.0)?;
            let n = config.robot.dof();
            let initial = match &a.initial {
                Some(q) => joint_vec(&parse_list(q, "initial", n)?),
                None => config.sim_initial,
            };
            let (lag, delay, noise) = a.robot_model.checked()?;
            let opts = SimOptions {
                prefix: a.iceoryx_prefix,
                rate_hz: a.rate,
                on_rates: a.on_rates,
                lag,
                delay,
                noise,
                initial,
                duration: a.duration.map(|d| seconds("duration", d)).transpose()?,
                command_timeout: config.servo.state_timeout.max(0.05),
                seed: a.seed,
                histogram_dir: a.histogram_dir,
            };
            daemon::install_signal_handlers();
            let rt = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions {
                cpus: a.cpu.into_iter().collect(),
                timer_slack_ns: Some(1),
                ..Default::default()
            })?;
            tracing::info!("simulator real-time setup: {}", rt.summary());
            let summary = sim::run(&config, &opts, &daemon::SHUTDOWN).context("simulator")?;
            if a.summary_json {
                println!("{}", serde_json::to_string(&summary)?);
            }
        }
        Command::Stats(a) => {
            check_prefix(&a.iceoryx_prefix)?;
            let robot = a.robot.clone().unwrap_or_else(|| config.robot.name.clone());
            servoloop::config::validate_name(&robot).map_err(|r| UsageError(format!("--robot: {r}")))?;
            daemon::install_signal_handlers();
            servoloop::tools::stats::run(
                &robot,
                a.iceoryx_prefix.as_deref(),
                a.once,
                a.json,
                seconds("interval", a.interval)?,
                &daemon::SHUTDOWN,
            )
            .context("stats")?;
        }
        Command::Bench(a) => {
            if !matches!(a.mode.as_str(), "clocked" | "triggered" | "polling") {
                return Err(
                    UsageError(format!("--mode: clocked, triggered or polling, got {:?}", a.mode)).into(),
                );
            }
            check_rate(a.rate, 20_000.0)?;
            let opts = servoloop::tools::bench::BenchOptions {
                duration: seconds("duration", a.duration)?,
                rate_hz: a.rate,
                mode: a.mode,
                daemon_cpu: a.cpu,
                sim_cpu: a.sim_cpu,
                fifo_priority: a.fifo_priority,
                out_dir: a.out,
                config_path: cli.config.clone(),
                robot: config.robot.name.clone(),
            };
            let report = servoloop::tools::bench::run(&opts).context("bench")?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", servoloop::tools::bench::report_text(&report));
            }
        }
        Command::BenchPong(a) => {
            daemon::install_signal_handlers();
            if let Some(c) = a.cpu {
                let _ = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions {
                    cpus: vec![c],
                    ..Default::default()
                });
            }
            let _ = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions {
                timer_slack_ns: Some(1),
                ..Default::default()
            });
            match a.udp {
                Some(port) => servoloop::tools::bench::pong_udp(port, &daemon::SHUTDOWN),
                None => servoloop::tools::bench::pong_iceoryx(
                    a.iceoryx_prefix.as_deref().unwrap_or("slbenchpong_"),
                    a.polling,
                    &daemon::SHUTDOWN,
                ),
            }
            .context("bench pong")?;
        }
        Command::Send(a) => {
            check_prefix(&a.iceoryx_prefix)?;
            check_rate(a.rate, 10_000.0)?;
            let n = config.robot.dof();
            let cmd = match (&a.twist, &a.jog) {
                (Some(t), None) => {
                    let v = parse_list(t, "twist", 6)?;
                    let frame = match a.frame.as_str() {
                        "base" => servoloop::contract::FRAME_BASE,
                        "tool" => servoloop::contract::FRAME_TOOL,
                        other => {
                            return Err(UsageError(format!("--frame: base or tool, got {other:?}")).into());
                        }
                    };
                    SendCommand::Twist {
                        frame,
                        twist: [v[0], v[1], v[2], v[3], v[4], v[5]],
                    }
                }
                (None, Some(j)) => {
                    let v = parse_list(j, "jog", n)?;
                    let mut velocity = [0.0; 8];
                    velocity[..n].copy_from_slice(&v);
                    SendCommand::Jog {
                        dof: n as u32,
                        velocity,
                    }
                }
                _ => return Err(UsageError("send needs --twist or --jog".into()).into()),
            };
            let duration = a.duration.map(|d| seconds("duration", d)).transpose()?;
            daemon::install_signal_handlers();
            servoloop::tools::send::run(
                &config.robot.name,
                a.iceoryx_prefix.as_deref(),
                &cmd,
                a.rate,
                duration,
                &daemon::SHUTDOWN,
            )
            .context("sending commands")?;
        }
        Command::Demo(a) => {
            let scenario = Scenario::load(&a.scenario)?;
            let (lag, delay, noise) = a.robot_model.checked()?;
            let opts = DemoOptions {
                scenario,
                config_path: cli.config.clone(),
                rate_hz: a.rate,
                mode: a.mode,
                sim_lag: lag,
                sim_delay: delay,
                sim_noise: noise,
                progress: !a.quiet,
            };
            let report = demo::run(&config, &opts).context("demo")?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", demo::report_text(&report));
            }
            if !report.failures.is_empty() {
                return Err(DemoFailed(report.failures.join("; ")).into());
            }
        }
        Command::Contract { json } => {
            let layouts = servoloop::contract::layouts();
            if json {
                let doc = serde_json::json!({
                    "contract_version": servoloop::contract::CONTRACT_VERSION,
                    "iceoryx2_version": "0.10.0",
                    "services": servoloop::contract::service_topics(&config.robot.name),
                    "types": layouts,
                });
                println!("{doc}");
            } else {
                print!("{}", report::contract_text(&layouts));
            }
        }
        Command::Analyze {
            joints,
            twist,
            wrench,
            json,
        } => {
            let n = config.robot.dof();
            let q: JointVec = joint_vec(&parse_list(&joints, "joints", n)?);
            let twist = twist.map(|t| parse_list(&t, "twist", 6).map(|v| Twist::from_column_slice(&v)));
            let wrench = wrench.map(|w| parse_list(&w, "wrench", 6).map(|v| Wrench::from_column_slice(&v)));
            let twist = twist.transpose()?;
            let wrench = wrench.transpose()?;
            let a = analyze(&config, &q, twist.as_ref(), wrench.as_ref())
                .context("solving the damped least-squares problem")?;
            if json {
                println!("{}", report::analysis_json(&config, &q, &a));
            } else {
                print!("{}", report::analysis_text(&config, &q, &a));
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code =
                if e.downcast_ref::<ConfigError>().is_some() || e.downcast_ref::<UsageError>().is_some() {
                    2
                } else {
                    1
                };
            eprintln!("servoloop: error: {e:#}");
            ExitCode::from(code)
        }
    }
}
