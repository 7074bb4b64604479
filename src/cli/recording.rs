//! The flight recorder's flags (`run --record`, the black box) and the `replay` and
//! `plot` subcommands' arguments.

use super::parse::seconds;
use clap::Args;
use std::path::PathBuf;

/// `run`'s recording flags (flattened into `RunArgs`).
#[derive(Args, Debug, Clone, PartialEq)]
pub struct RecordArgs {
    /// Record every tick into MCAP files here (docs/recording.md); without it the
    /// daemon keeps the black box.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// With --record: start the next file at this size (bytes), 1 MiB to 1 GiB (what
    /// `replay` and `plot` read).
    #[arg(long, value_name = "BYTES", default_value_t = DEFAULT_RECORD_FILE_BYTES,
          value_parser = clap::value_parser!(u64).range(1 << 20..=1 << 30))]
    pub record_file_bytes: u64,
    /// With --record: remove the oldest recordings in DIR beyond this total (bytes); at
    /// least twice --record-file-bytes.
    #[arg(long, value_name = "BYTES", default_value_t = DEFAULT_RECORD_MAX_BYTES,
          value_parser = clap::value_parser!(u64).range(2 << 20..))]
    pub record_max_bytes: u64,
    /// Without --record: keep the last S seconds of ticks in memory and write them to an
    /// MCAP file when the status enters a fault, on SIGUSR1 and at exit after a fault
    /// (0: off).
    #[arg(long, value_name = "S", value_parser = black_box_seconds,
          default_value_t = crate::daemon::record::DEFAULT_BLACK_BOX_SECONDS)]
    pub black_box_seconds: f64,
    /// Where black boxes go (default $XDG_STATE_HOME/servoloop, else
    /// ~/.local/state/servoloop); the newest 16 are kept.
    #[arg(long, value_name = "DIR")]
    pub black_box_dir: Option<PathBuf>,
}

impl Default for RecordArgs {
    fn default() -> Self {
        Self {
            record: None,
            record_file_bytes: DEFAULT_RECORD_FILE_BYTES,
            record_max_bytes: DEFAULT_RECORD_MAX_BYTES,
            black_box_seconds: crate::daemon::record::DEFAULT_BLACK_BOX_SECONDS,
            black_box_dir: None,
        }
    }
}

/// `--record-file-bytes` without the flag: 64 MiB, about a minute at 1 kHz.
pub const DEFAULT_RECORD_FILE_BYTES: u64 = 64 << 20;
/// `--record-max-bytes` without the flag: 1 GiB.
pub const DEFAULT_RECORD_MAX_BYTES: u64 = 1 << 30;

fn black_box_seconds(s: &str) -> Result<f64, String> {
    let v = seconds(s)?;
    if v > 600.0 {
        return Err(format!("{v} s: at most 600 (the window is kept in memory)"));
    }
    Ok(v)
}

#[derive(Args, Debug, Clone, PartialEq, Default)]
pub struct ReplayArgs {
    /// MCAP files of one run, or the directory `run --record` wrote.
    #[arg(required = true, value_name = "FILE|DIR")]
    pub files: Vec<PathBuf>,
}

#[derive(Args, Debug, Clone, PartialEq, Default)]
pub struct PlotArgs {
    /// MCAP files of one run (a recording or a black box), or a recording's directory.
    #[arg(required = true, value_name = "FILE|DIR")]
    pub files: Vec<PathBuf>,
    /// Start this many seconds after the first tick.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub from: Option<f64>,
    /// End this many seconds after the first tick.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub to: Option<f64>,
    /// The SVG file (default: the first file's name with .svg).
    #[arg(long, short = 'o', value_name = "FILE")]
    pub output: Option<PathBuf>,
}
