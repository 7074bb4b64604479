//! The `servoloop` command: parse ([`servoloop::cli::args`]), then one small function per
//! subcommand that turns the arguments into a validated configuration and typed options
//! and hands over to the library. Exit codes: 0 success, 1 runtime failure, 2 bad
//! configuration or bad arguments.

use anyhow::Context as _;
use clap::Parser as _;
use servoloop::cli::UsageError;
use servoloop::cli::args::{
    AnalyzeArgs, BenchArgs, BenchPongArgs, BridgeArgs, Cli, CollisionArgs, Command, ContractArgs, DemoArgs,
    PlotArgs, ReplayArgs, RunArgs, SendArgs, SimArgs, StatsArgs,
};
use servoloop::config::{Config, ConfigError, ConfigSource, Overrides};
use servoloop::sys::signals::{SHUTDOWN, install_signal_handlers};
use servoloop::tools::{bench, demo, report, scenario::Scenario, send, sim, stats};
use std::process::ExitCode;
use std::time::Duration;

/// `print!` that returns the write's error instead of panicking on a closed pipe.
macro_rules! out {
    ($($t:tt)*) => { servoloop::tools::write_stdout(format_args!($($t)*))? };
}
macro_rules! outln {
    ($($t:tt)*) => { servoloop::tools::write_stdout(format_args!("{}\n", format_args!($($t)*)))? };
}

/// The demo ran but the servo broke a limit or produced a non-finite rate: exit code 1.
#[derive(Debug, thiserror::Error)]
#[error("the demo failed: {0}")]
struct DemoFailed(String);

fn run(a: RunArgs, config: &ConfigSource) -> anyhow::Result<()> {
    a.validate()?;
    let config = Config::load(config, &a.overrides())?;
    a.validate_for_rate(config.servo().rate_hz)?;
    install_signal_handlers();
    match servoloop::daemon::run(&config, &a.daemon_options(), &SHUTDOWN) {
        Ok(_) => Ok(()),
        Err(e) if e.is_usage() => Err(UsageError(e.to_string()).into()),
        Err(e) => Err(anyhow::Error::new(e).context("servo daemon")),
    }
}

fn check(config: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(config, &Overrides::default())?;
    out!("{}", report::robot_summary(&config));
    out!("{}", servoloop::tools::collision::summary(&config));
    Ok(())
}

fn collision(a: CollisionArgs, config: &ConfigSource) -> anyhow::Result<()> {
    use servoloop::tools::collision;
    if a.query {
        let mut input = String::new();
        std::io::Read::read_to_string(&mut std::io::stdin(), &mut input).context("reading standard input")?;
        let out = collision::query(&input).map_err(|e| UsageError(format!("--query: {e}")))?;
        outln!("{out}");
        return Ok(());
    }
    let config = Config::load(config, &Overrides::default())?;
    if let (Some(state), Some(run)) = (a.replay, a.run) {
        let worst = servoloop::tools::sweep::replay(
            &config,
            state,
            run as usize,
            a.ticks as usize,
            &mut std::io::stderr(),
        );
        outln!("{{\"worst_margin\": {worst}}}");
    } else if let Some(runs) = a.sweep {
        let report = servoloop::tools::sweep::sweep(&config, runs as usize, a.ticks as usize, a.seed);
        outln!("{}", serde_json::to_string(&report)?);
    } else if a.suggest {
        out!("{}", collision::suggest(&config, a.samples as usize, a.seed));
    } else {
        out!("{}", collision::summary(&config));
    }
    Ok(())
}

fn sim(a: SimArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = a.ipc.load_config(config)?;
    let opts = sim::SimOptions::new(&a, &config)?;
    install_signal_handlers();
    let rt = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions::tool_fifo(a.cpu, a.fifo_priority))?;
    tracing::info!("simulator real-time setup: {}", rt.summary());
    for e in &rt.failed {
        tracing::warn!("simulator real-time setup: {e}");
    }
    let summary = sim::run(&config, &opts, &SHUTDOWN).context("simulator")?;
    if a.summary_json {
        outln!("{}", serde_json::to_string(&summary)?);
    }
    Ok(())
}

fn stats(a: StatsArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = a.ipc.load_config(config)?;
    install_signal_handlers();
    let interval = Duration::from_secs_f64(a.interval);
    let robot = &config.robot().name;
    let prefix = a.ipc.iceoryx_prefix.as_deref();
    match a.prometheus {
        Some(addr) => servoloop::tools::metrics::serve(robot, prefix, &addr.to_string(), &SHUTDOWN)
            .context("stats --prometheus")?,
        None => stats::run(robot, prefix, a.once, a.json, interval, &SHUTDOWN).context("stats")?,
    }
    Ok(())
}

fn bench(a: BenchArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let overrides = Overrides {
        rate_hz: Some(a.rate),
        mode: Some(a.mode),
        phase_lock: a.phase_lock,
        no_phase_lock: a.no_phase_lock,
        fifo_priority: a.fifo_priority,
        ..Overrides::default()
    };
    let config_checked = Config::load(config, &overrides)?;
    let opts = bench::BenchOptions::new(&a, config, &config_checked);
    if a.bridge {
        return bridge_bench(&opts, a.json);
    }
    if let Some(iface) = a.interface {
        return interface_bench(&opts, &config_checked, iface, a.json);
    }
    let report = bench::run(&opts).context("bench")?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{report}");
    }
    Ok(())
}

fn bench_pong(a: BenchPongArgs) -> anyhow::Result<()> {
    install_signal_handlers();
    let _ = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions::tool_fifo(a.cpu, a.fifo_priority));
    if let Some(endpoint) = &a.zenoh {
        #[cfg(feature = "zenoh")]
        return servoloop::tools::bench::bridge::pong_zenoh(endpoint, &SHUTDOWN).context("bench pong");
        #[cfg(not(feature = "zenoh"))]
        anyhow::bail!("bench-pong --zenoh {endpoint}: this build has no Zenoh (build with --features zenoh)");
    }
    match (a.udp, &a.relay) {
        (Some(port), Some(robot)) => bench::relay_udp(port, a.iceoryx_prefix.as_deref(), robot, &SHUTDOWN),
        (Some(port), None) => bench::pong_udp(port, &SHUTDOWN),
        (None, _) => bench::pong_iceoryx(
            a.iceoryx_prefix.as_deref().unwrap_or("slbenchpong_"),
            a.polling,
            &SHUTDOWN,
        ),
    }
    .context("bench pong")
}

fn send(a: SendArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = a.ipc.load_config(config)?;
    let cmd = send::SendCommand::new(&a, &config)?;
    install_signal_handlers();
    let robot = &config.robot().name;
    let duration = a.duration.map(Duration::from_secs_f64);
    let prefix = a.ipc.iceoryx_prefix.as_deref();
    send::run(robot, prefix, &cmd, a.rate, duration, &SHUTDOWN).context("sending commands")?;
    Ok(())
}

fn demo(a: DemoArgs, config_path: &ConfigSource) -> anyhow::Result<()> {
    // The daemon's overrides are validated here, before any child starts.
    let overrides = Overrides {
        rate_hz: a.rate,
        mode: a.mode,
        ..Overrides::default()
    };
    let config = Config::load(config_path, &overrides)?;
    let name = a.scenario.as_deref().or(config.demo_scenario()).unwrap_or("tour");
    let scenario = Scenario::load(name)?;
    let opts = demo::DemoOptions::new(&a, scenario, config_path);
    let report = demo::run(&config, &opts).context("demo")?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{report}");
    }
    if !report.failures.is_empty() {
        return Err(DemoFailed(report.failures.join("; ")).into());
    }
    Ok(())
}

/// The bridge; a Zenoh configuration error exits 2 like any bad argument. Prints each
/// robot's counters (JSON, one line per robot) when it stops.
#[cfg(feature = "zenoh")]
fn bridge(a: BridgeArgs, config: &ConfigSource) -> anyhow::Result<()> {
    use servoloop::tools::bridge::session::{self, BridgeError};
    if a.ros2.ros2 {
        let config = Config::load(config, &Overrides::default())?;
        let o = servoloop::tools::bridge::ros2::Ros2Options::new(&a, &config).map_err(UsageError)?;
        install_signal_handlers();
        return match servoloop::tools::bridge::ros2_session::run(&o, &SHUTDOWN) {
            Ok(counters) => {
                outln!("{counters}");
                Ok(())
            }
            Err(e @ BridgeError::Config { .. }) => Err(UsageError(e.to_string()).into()),
            Err(e) => Err(anyhow::Error::new(e).context("bridge --ros2")),
        };
    }
    install_signal_handlers();
    match session::run(&servoloop::tools::bridge::BridgeOptions::new(&a), &SHUTDOWN) {
        Ok(served) => {
            for (_, counters) in served {
                outln!("{counters}");
            }
            Ok(())
        }
        Err(e @ BridgeError::Config { .. }) => Err(UsageError(e.to_string()).into()),
        Err(e) => Err(anyhow::Error::new(e).context("bridge")),
    }
}

#[cfg(feature = "zenoh")]
fn bridge_bench(opts: &bench::BenchOptions, json: bool) -> anyhow::Result<()> {
    let report = servoloop::tools::bench::bridge::run(opts).context("bench --bridge")?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{report}");
    }
    Ok(())
}

#[cfg(any(feature = "egm", feature = "rsi"))]
fn interface_bench(
    opts: &bench::BenchOptions,
    config: &Config,
    iface: servoloop::cli::args::Interface,
    json: bool,
) -> anyhow::Result<()> {
    let report = servoloop::tools::bench::interface::run(opts, config, iface).context("bench --interface")?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{report}");
    }
    Ok(())
}

#[cfg(not(any(feature = "egm", feature = "rsi")))]
fn interface_bench(
    _: &bench::BenchOptions,
    _: &Config,
    iface: servoloop::cli::args::Interface,
    _: bool,
) -> anyhow::Result<()> {
    Err(not_built(
        &format!("bench --interface {iface}"),
        &iface.to_string(),
    ))
}

/// The error of a command whose cargo feature this build lacks (exit 2).
#[allow(dead_code)]
fn not_built(what: &str, feature: &str) -> anyhow::Error {
    UsageError(format!(
        "{what}: this servoloop was built without it: cargo build --release --features {feature}"
    ))
    .into()
}

#[cfg(not(feature = "zenoh"))]
fn bridge_bench(_: &bench::BenchOptions, _: bool) -> anyhow::Result<()> {
    Err(UsageError(
        "bench --bridge: this servoloop was built without the bridge: cargo build --release --features zenoh"
            .into(),
    )
    .into())
}

#[cfg(not(feature = "zenoh"))]
fn bridge(_: BridgeArgs, _: &ConfigSource) -> anyhow::Result<()> {
    Err(UsageError(
        "this servoloop was built without the bridge: cargo build --release --features zenoh".into(),
    )
    .into())
}

/// `egm`: the adapter until a signal; its counts as one JSON line at exit.
#[cfg(feature = "egm")]
fn egm(a: servoloop::cli::args::EgmArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(config, &Overrides::default())?;
    let proto = servoloop::tools::egm::Egm {
        map: config.egm().clone(),
        cycle_s: a.cycle,
    };
    let port = servoloop::cli::interface::DEFAULT_EGM_PORT;
    let o = adapter::AdapterOptions::from_args(&a.adapter, port, a.cycle, &config);
    run_adapter("egm", &proto, &o, &a.adapter.rt)
}

/// `rsi`: the adapter until a signal; its counts as one JSON line at exit.
#[cfg(feature = "rsi")]
fn rsi(a: servoloop::cli::args::RsiArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(config, &Overrides::default())?;
    let limits: Vec<f64> = (0..config.robot().dof())
        .map(|i| config.robot().limits.velocity[i])
        .collect();
    let settings = servoloop::tools::rsi::settings(&config)?.clone();
    let proto = servoloop::tools::rsi::Rsi::new(settings, a.cycle, &limits);
    let port = servoloop::cli::interface::DEFAULT_RSI_PORT;
    let o = adapter::AdapterOptions::from_args(&a.adapter, port, a.cycle, &config);
    run_adapter("rsi", &proto, &o, &a.adapter.rt)
}

#[cfg(any(feature = "egm", feature = "rsi"))]
use servoloop::tools::interface::adapter;

#[cfg(any(feature = "egm", feature = "rsi"))]
fn run_adapter(
    name: &str,
    proto: &dyn servoloop::tools::interface::Protocol,
    o: &adapter::AdapterOptions,
    rt: &servoloop::cli::interface::ToolRtArgs,
) -> anyhow::Result<()> {
    install_signal_handlers();
    real_time(&format!("{name} adapter"), rt.cpu, rt.fifo_priority)?;
    let report = adapter::run(&format!("servoloop-{name}"), proto, o, &SHUTDOWN).context(name.to_string())?;
    outln!("{}", report.json());
    Ok(())
}

/// `emulate egm|rsi`: the robot side until a signal or the duration; its counts as JSON.
#[cfg_attr(
    not(any(feature = "egm", feature = "rsi")),
    allow(unused_variables, unreachable_code)
)]
fn emulate(a: servoloop::cli::args::EmulateArgs, config: &ConfigSource) -> anyhow::Result<()> {
    use servoloop::cli::args::EmulateKind;
    let config = Config::load(config, &Overrides::default())?;
    match a.kind {
        #[cfg(feature = "egm")]
        EmulateKind::Egm(e) => {
            use servoloop::tools::egm::emulator;
            let o = emulator::EmulatorOptions::from_args(&e, &config)?;
            install_signal_handlers();
            real_time("egm emulator", e.rt.cpu, e.rt.fifo_priority)?;
            let report = emulator::run(&o, &SHUTDOWN).context("emulate egm")?;
            outln!("{}", serde_json::to_string(&report)?);
        }
        #[cfg(feature = "rsi")]
        EmulateKind::Rsi(e) => {
            use servoloop::tools::rsi::emulator;
            let o = emulator::EmulatorOptions::from_args(&e, &config)?;
            install_signal_handlers();
            real_time("rsi emulator", e.rt.cpu, e.rt.fifo_priority)?;
            let report = emulator::run(&o, &SHUTDOWN).context("emulate rsi")?;
            outln!("{}", serde_json::to_string(&report)?);
        }
        #[allow(unreachable_patterns)]
        EmulateKind::Egm(_) => return Err(not_built("emulate egm", "egm")),
        #[allow(unreachable_patterns)]
        EmulateKind::Rsi(_) => return Err(not_built("emulate rsi", "rsi")),
    }
    Ok(())
}

/// A tool's CPU and SCHED_FIFO priority, as `sim` takes them; what failed is logged.
#[cfg(any(feature = "egm", feature = "rsi"))]
fn real_time(what: &str, cpu: Option<usize>, fifo: Option<i64>) -> anyhow::Result<()> {
    let rt = servoloop::sys::rt::apply(&servoloop::sys::rt::RtOptions::tool_fifo(cpu, fifo))?;
    tracing::info!("{what} real-time setup: {}", rt.summary());
    for e in &rt.failed {
        tracing::warn!("{what} real-time setup: {e}");
    }
    Ok(())
}

#[cfg(not(feature = "egm"))]
fn egm(_: servoloop::cli::args::EgmArgs, _: &ConfigSource) -> anyhow::Result<()> {
    Err(not_built("egm", "egm"))
}

#[cfg(not(feature = "rsi"))]
fn rsi(_: servoloop::cli::args::RsiArgs, _: &ConfigSource) -> anyhow::Result<()> {
    Err(not_built("rsi", "rsi"))
}

/// `ros2-msg`: type hashes, or stdin's lines converted one by one (exit 1 if any line
/// could not be).
fn ros2_msg(a: servoloop::cli::args::Ros2MsgArgs) -> anyhow::Result<()> {
    use servoloop::tools::ros2msg;
    use std::io::BufRead;
    if a.types {
        outln!("{}", ros2msg::types_json());
        return Ok(());
    }
    let ty = a.msg_type.unwrap_or_default();
    if !ros2msg::TYPES.contains(&ty.as_str()) {
        return Err(UsageError(format!("--type: {}", ros2msg::MsgError::Type(ty))).into());
    }
    if a.decode == a.encode {
        return Err(UsageError("say --decode or --encode".into()).into());
    }
    let mut failed = 0usize;
    let mut buf = Vec::new();
    for line in std::io::stdin().lock().lines() {
        let line = line.context("reading stdin")?;
        let result = if a.decode {
            ros2msg::unhex(&line)
                .ok_or_else(|| "not hex".to_string())
                .and_then(|b| ros2msg::decode(&ty, &b).map_err(|e| e.to_string()))
                .map(|v| v.to_string())
        } else {
            serde_json::from_str(&line)
                .map_err(|e| e.to_string())
                .and_then(|v| ros2msg::encode(&ty, &v, &mut buf).map_err(|e| e.to_string()))
                .map(|()| ros2msg::hex(&buf))
        };
        match result {
            Ok(out) => outln!("{out}"),
            Err(e) => {
                failed += 1;
                outln!("{}", serde_json::json!({ "error": e }));
            }
        }
    }
    if failed > 0 {
        return Err(DemoFailed(format!("{failed} lines could not be converted")).into());
    }
    Ok(())
}

fn contract(a: ContractArgs, config: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(config, &Overrides::default())?;
    if a.json {
        outln!(
            "{}",
            servoloop::contract::table::contract_json(&config.robot().name)
        );
    } else {
        out!("{}", report::contract_text(&servoloop::contract::layouts()));
    }
    Ok(())
}

fn analyze(a: AnalyzeArgs, config: &ConfigSource) -> anyhow::Result<()> {
    use servoloop::kinematics::{Twist, Wrench};
    let config = Config::load(config, &Overrides::default())?;
    let q = servoloop::cli::joint_list("joints", &a.joints, config.robot().dof())?;
    let twist = a.twist.map(|v| Twist::from_column_slice(&v));
    let wrench = a.wrench.map(|v| Wrench::from_column_slice(&v));
    if let Err((channel, reason)) =
        servoloop::servo::step::Servo::new(&config).check_user_input(&q, twist.as_ref())
    {
        let (flag, limits) = match channel {
            servoloop::contract::Channel::Twist => {
                ("--twist", "servo.input.max_linear_speed and max_angular_speed")
            }
            _ => ("--joints", "the joints' position limits"),
        };
        return Err(UsageError(format!(
            "{flag}: the daemon would reject this input: {} ({reason}; see {limits})",
            reason.name()
        ))
        .into());
    }
    if wrench.is_some_and(|w| !w.iter().all(|x| x.is_finite())) {
        return Err(UsageError("--wrench: every value must be finite".into()).into());
    }
    let analysis = servoloop::servo::analysis::analyze(&config, &q, twist.as_ref(), wrench.as_ref())
        .context("solving the damped least-squares problem")?;
    if a.json {
        let mut json = report::analysis_json(&config, &q, &analysis);
        json["collision"] = servoloop::tools::collision::analysis_json(&config, &q);
        outln!("{json}");
    } else {
        out!("{}", report::analysis_text(&config, &q, &analysis));
    }
    Ok(())
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    let source = cli.source();
    let cli_config = (source != ConfigSource::default()).then(|| source.clone());
    let config = &source;
    match cli.command {
        Command::Run(a) => run(a, config),
        Command::Check => check(config),
        Command::Sim(a) => sim(a, config),
        Command::Demo(a) => demo(a, config),
        Command::Send(a) => send(a, config),
        Command::Stats(a) => stats(a, config),
        Command::Bench(a) => bench(a, config),
        Command::BenchPong(a) => bench_pong(a),
        Command::Bridge(a) => bridge(a, config),
        Command::Ros2Msg(a) => ros2_msg(a),
        Command::Egm(a) => egm(a, config),
        Command::Rsi(a) => rsi(a, config),
        Command::Emulate(a) => emulate(a, config),
        Command::Contract(a) => contract(a, config),
        Command::Analyze(a) => analyze(a, config),
        Command::Collision(a) => collision(a, config),
        Command::Replay(a) => replay(a, &cli_config),
        Command::Plot(a) => plot(a),
    }
}

/// The replayed outputs differ from the recorded ones: exit code 1.
#[derive(Debug, thiserror::Error)]
#[error("the replay differs from the recording")]
struct ReplayDiffers;

/// `--config`/`--urdf` replace the recorded configuration when given.
fn replay(a: ReplayArgs, given: &Option<ConfigSource>) -> anyhow::Result<()> {
    use servoloop::tools::{recording, replay};
    let rec = recording::read(&a.files).map_err(|e| UsageError(e.to_string()))?;
    for (file, why) in &rec.cut_short {
        eprintln!(
            "servoloop: {} ends early ({why}): replaying what it holds",
            file.display()
        );
    }
    let config = match given {
        Some(source) => Config::load(source, &Overrides::default())?,
        None => Config::from_recorded(
            &servoloop::config::RecordedConfig {
                raw_json: rec.meta.get("config_json").cloned().unwrap_or_default(),
                urdf: rec.meta.get("urdf").cloned(),
            },
            &format!("{} (recorded configuration)", rec.files[0].display()),
        )?,
    };
    let report = replay::replay(&rec, &config).map_err(|e| UsageError(e.to_string()))?;
    out!("{report}");
    if report.identical() {
        Ok(())
    } else {
        Err(ReplayDiffers.into())
    }
}

fn plot(a: PlotArgs) -> anyhow::Result<()> {
    use servoloop::tools::{plot, recording};
    let rec = recording::read(&a.files).map_err(|e| UsageError(e.to_string()))?;
    let ticks = plot::span(&rec, a.from, a.to);
    let title = format!(
        "{}: {}",
        rec.meta.get("robot").map_or("?", String::as_str),
        rec.files[0].display()
    );
    let svg = plot::svg(&ticks, &rec.joint_names(), &title);
    let out = a.output.unwrap_or_else(|| rec.files[0].with_extension("svg"));
    std::fs::write(&out, svg).with_context(|| format!("writing {}", out.display()))?;
    outln!("{}: {} ticks", out.display(), ticks.len());
    Ok(())
}

fn closed_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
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
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader went away (`| head`): nothing more to say, and nobody to say it to.
        Err(e) if closed_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            let usage = e.downcast_ref::<ConfigError>().is_some() || e.downcast_ref::<UsageError>().is_some();
            eprintln!("servoloop: error: {e:#}");
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}
