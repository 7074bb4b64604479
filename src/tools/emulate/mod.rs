//! The robot side of each adapter's interface, for tests, demos and the bench (`servoloop
//! emulate egm|rsi`): an emulated controller that sends the robot's messages at its
//! cycle, moves its arm by the replies through a command-to-motion lag ([`motion`]), and
//! applies the stop rules of the real controller.

pub mod cycle;
#[cfg(feature = "egm")]
pub mod egm;
pub mod motion;
#[cfg(feature = "rsi")]
pub mod rsi;

/// `servoloop emulate egm|rsi`: the robot side until `shutdown` or its duration; its
/// report as one JSON line.
#[cfg_attr(not(any(feature = "egm", feature = "rsi")), allow(unused_variables))]
pub fn run(
    kind: &crate::cli::args::EmulateKind,
    config: &crate::config::Config,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<String, crate::cli::ToolError> {
    use crate::cli::args::EmulateKind;
    let not_built = |what: &str| crate::cli::UsageError::not_built(&format!("emulate {what}"), what);
    match kind {
        #[cfg(feature = "egm")]
        EmulateKind::Egm(e) => {
            let o = egm::EmulatorOptions::from_args(e, config)?;
            crate::sys::rt::apply_tool("egm emulator", e.rt.cpu, e.rt.fifo_priority)?;
            Ok(serde_json::to_string(&egm::run(&o, shutdown)?).unwrap_or_default())
        }
        #[cfg(feature = "rsi")]
        EmulateKind::Rsi(e) => {
            let o = rsi::EmulatorOptions::from_args(e, config)?;
            crate::sys::rt::apply_tool("rsi emulator", e.rt.cpu, e.rt.fifo_priority)?;
            Ok(serde_json::to_string(&rsi::run(&o, shutdown)?).unwrap_or_default())
        }
        #[allow(unreachable_patterns)]
        EmulateKind::Egm(_) => Err(not_built("egm").into()),
        #[allow(unreachable_patterns)]
        EmulateKind::Rsi(_) => Err(not_built("rsi").into()),
    }
}
