//! The `servoloop` command: parse ([`servoloop::cli::args`]), then hand each subcommand
//! to its entry point in the library and print what it returns. Exit codes: 0 success,
//! 1 runtime failure, 2 bad configuration or bad arguments.

use anyhow::Context as _;
use clap::Parser as _;
use servoloop::cli::args::{BenchArgs, Cli, Command, DemoArgs, RunArgs};
use servoloop::cli::{ToolError, UsageError};
use servoloop::config::{Config, ConfigError, ConfigSource, Overrides};
use servoloop::sys::signals::{SHUTDOWN, install_signal_handlers};
use servoloop::tools::{self, bench, demo, report, scenario::Scenario};
use std::process::ExitCode;

/// `print!` that returns the write's error instead of panicking on a closed pipe.
macro_rules! out {
    ($($t:tt)*) => { tools::write_stdout(format_args!($($t)*))? };
}
macro_rules! outln {
    ($($t:tt)*) => { tools::write_stdout(format_args!("{}\n", format_args!($($t)*)))? };
}

/// A library entry point's error, its kind kept for the exit code.
fn tool(e: ToolError) -> anyhow::Error {
    match e {
        ToolError::Usage(u) => u.into(),
        ToolError::Config(c) => c.into(),
        e => e.into(),
    }
}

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

fn bench(a: BenchArgs, source: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(source, &a.overrides())?;
    let opts = bench::BenchOptions::new(&a, source, &config);
    if a.bridge {
        #[cfg(feature = "zenoh")]
        return Ok(tools::write_report(
            &bench::bridge::run(&opts).context("bench --bridge")?,
            a.json,
        )?);
        #[cfg(not(feature = "zenoh"))]
        return Err(UsageError::not_built("bench --bridge", "zenoh").into());
    }
    if let Some(iface) = a.interface {
        #[cfg(any(feature = "egm", feature = "rsi"))]
        let report = bench::adapters::run(&opts, &config, iface).context("bench --interface")?;
        #[cfg(any(feature = "egm", feature = "rsi"))]
        return Ok(tools::write_report(&report, a.json)?);
        #[cfg(not(any(feature = "egm", feature = "rsi")))]
        return Err(UsageError::not_built(&format!("bench --interface {iface}"), &iface.to_string()).into());
    }
    Ok(tools::write_report(&bench::run(&opts).context("bench")?, a.json)?)
}

/// `demo`: the daemon's overrides are validated here, before any child starts.
fn demo(a: DemoArgs, source: &ConfigSource) -> anyhow::Result<()> {
    let config = Config::load(source, &a.overrides())?;
    let name = a.scenario.as_deref().or(config.demo_scenario()).unwrap_or("tour");
    let opts = demo::DemoOptions::new(&a, Scenario::load(name)?, source);
    let report = demo::run(&config, &opts).context("demo")?;
    tools::write_report(&report, a.json)?;
    let failures = report.failures.join("; ");
    anyhow::ensure!(failures.is_empty(), "the demo failed: {failures}");
    Ok(())
}

/// `egm` and `rsi`: the adapter's counts as one JSON line when it stops.
#[cfg(any(feature = "egm", feature = "rsi"))]
fn adapter(report: Result<servoloop::adapters::udp::AdapterReport, ToolError>) -> anyhow::Result<()> {
    outln!("{}", report.map_err(tool)?.json());
    Ok(())
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    let source = cli.source();
    let (config, given) = (&source, (source != ConfigSource::default()).then_some(&source));
    let load = || Config::load(config, &Overrides::default());
    match cli.command {
        Command::Run(a) => run(a, config)?,
        Command::Check(a) => {
            let c = load()?;
            if a.json {
                out!("{}", tools::collision::summary_json(&c));
            } else {
                out!("{}{}", report::robot_summary(&c), tools::collision::summary(&c));
            }
        }
        Command::Sim(a) => {
            let config = a.ipc.load_config(config)?;
            let opts = tools::sim::SimOptions::new(&a, &config)?;
            install_signal_handlers();
            servoloop::sys::rt::apply_tool("simulator", a.cpu, a.fifo_priority)?;
            let summary = tools::sim::run(&config, &opts, &SHUTDOWN).context("simulator")?;
            if a.summary_json {
                outln!("{}", serde_json::to_string(&summary)?);
            }
        }
        Command::Demo(a) => demo(a, config)?,
        Command::Send(a) => {
            let config = a.ipc.load_config(config)?;
            let cmd = tools::send::SendCommand::new(&a, &config)?;
            install_signal_handlers();
            tools::send::command(&a, &config, &cmd, &SHUTDOWN).context("sending commands")?;
        }
        Command::Stats(a) => {
            let config = a.ipc.load_config(config)?;
            install_signal_handlers();
            tools::stats::command(&a, &config, &SHUTDOWN).map_err(tool)?;
        }
        Command::Bench(a) => bench(a, config)?,
        Command::BenchPong(a) => {
            install_signal_handlers();
            bench::pong(&a, &SHUTDOWN).context("bench pong")?;
        }
        #[cfg(feature = "zenoh")]
        Command::Bridge(a) => {
            install_signal_handlers();
            for line in servoloop::bridge::command(&a, config, &SHUTDOWN).map_err(tool)? {
                outln!("{line}");
            }
        }
        #[cfg(not(feature = "zenoh"))]
        Command::Bridge(_) => Err(UsageError::not_built("bridge", "zenoh"))?,
        Command::Ros2Msg(a) => {
            let stdin = std::io::stdin().lock();
            let failed = tools::ros2msg::command(&a, stdin, &mut std::io::stdout().lock()).map_err(tool)?;
            anyhow::ensure!(failed == 0, "{failed} lines could not be converted");
        }
        #[cfg(feature = "egm")]
        Command::Egm(a) => {
            let config = load()?;
            install_signal_handlers();
            adapter(servoloop::adapters::serve_egm(&a, &config, &SHUTDOWN))?;
        }
        #[cfg(feature = "rsi")]
        Command::Rsi(a) => {
            let config = load()?;
            install_signal_handlers();
            adapter(servoloop::adapters::serve_rsi(&a, &config, &SHUTDOWN))?;
        }
        #[allow(unreachable_patterns)]
        Command::Egm(_) => Err(UsageError::not_built("egm", "egm"))?,
        #[allow(unreachable_patterns)]
        Command::Rsi(_) => Err(UsageError::not_built("rsi", "rsi"))?,
        Command::Emulate(a) => {
            let config = load()?;
            install_signal_handlers();
            outln!(
                "{}",
                tools::emulate::run(&a.kind, &config, &SHUTDOWN).map_err(tool)?
            );
        }
        Command::Contract(a) => out!("{}", report::contract(&a, &load()?)),
        Command::Analyze(a) => out!("{}", report::analyze(&a, &load()?).map_err(tool)?),
        Command::Collision(a) if a.query => outln!("{}", tools::collision::query_stdin().map_err(tool)?),
        Command::Collision(a) => out!(
            "{}",
            tools::collision::command(&a, &load()?, &mut std::io::stderr())
        ),
        Command::Replay(a) => {
            let report = tools::replay::command(&a, given, &mut std::io::stderr()).map_err(tool)?;
            out!("{report}");
            anyhow::ensure!(report.identical(), "the replay differs from the recording");
        }
        Command::Plot(a) => {
            let (out, ticks) = tools::plot::command(&a).map_err(tool)?;
            outln!("{}: {ticks} ticks", out.display());
        }
    }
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
