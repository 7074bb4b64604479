//! The tools around the daemon: clients of the same contract as any user's program.

pub mod bench;
pub mod child;
pub mod collision;
pub mod demo;
pub mod emulate;
pub mod metrics;
pub mod plot;
pub mod replay;
pub mod report;
pub mod ros2msg;
pub mod scenario;
pub mod send;
pub mod sim;
pub mod stats;
pub mod sweep;

/// Writes `args` to standard output and flushes: a closed pipe or a full disk is an error
/// to return (`main` exits quietly on a closed pipe, 1 on any other), never a panic as
/// `print!` makes it.
pub fn write_stdout(args: std::fmt::Arguments) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)?;
    out.flush()
}

/// A command's report on standard output: pretty JSON with `--json`, else its text.
pub fn write_report<T: serde::Serialize + std::fmt::Display>(report: &T, json: bool) -> std::io::Result<()> {
    if json {
        let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
        write_stdout(format_args!("{text}\n"))
    } else {
        write_stdout(format_args!("{report}"))
    }
}
