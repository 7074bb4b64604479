//! The tools around the daemon: clients of the same contract as any user's program.

pub mod bench;
pub mod bridge;
pub mod child;
pub mod collision;
pub mod demo;
#[cfg(feature = "egm")]
pub mod egm;
pub mod interface;
pub mod metrics;
pub mod plot;
pub mod recording;
pub mod replay;
pub mod report;
pub mod ros2msg;
#[cfg(feature = "rsi")]
pub mod rsi;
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
