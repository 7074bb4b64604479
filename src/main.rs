//! The `servoloop` command: parse arguments, validate them into a typed configuration,
//! hand over to the library. Exit codes: 0 success, 1 runtime failure, 2 bad configuration
//! or bad arguments.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use servoloop::analysis::analyze;
use servoloop::config::{Config, ConfigError, Overrides};
use servoloop::kinematics::{JointVec, Twist, Wrench, joint_vec};
use servoloop::report;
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
    /// Validate the configuration and print a robot summary.
    Check,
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

fn run(cli: Cli) -> anyhow::Result<()> {
    let overrides = Overrides::default();
    let config = Config::load(cli.config.as_deref(), &overrides)?;
    match cli.command {
        Command::Check => {
            print!("{}", report::robot_summary(&config));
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
