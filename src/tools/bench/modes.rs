//! `bench --all-modes`: after the main run, every mode a user would choose, one after the
//! other against the floors measured once at the start of the same run: the comparison
//! the modes' figures are meant for, on a machine whose noise moves from one run to the
//! next.

use super::arms::{self, Arm, ArmFigures};
use super::{BenchError, BenchOptions, BenchReport};
use crate::config::LoopMode;

/// The modes compared, in the order they run: the shipped default first.
pub const MODES: [(LoopMode, bool); 4] = [
    (LoopMode::Clocked, true),
    (LoopMode::Triggered, false),
    (LoopMode::Predictive, false),
    (LoopMode::Polling, false),
];

/// One mode's row (JSON `modes`): its figures against its floor.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ModeReport {
    pub mode: String,
    /// The baseline it is compared with: the event ping-pong (the phase lock, triggered)
    /// or the busy-poll one (predictive, polling).
    pub floor: String,
    #[serde(flatten)]
    pub figures: ArmFigures,
}

/// The simulator's spin for each answer in `mode`, unless the command line gave one: the
/// spinning modes are measured with a client that waits as fast (the busy-poll baseline's
/// ping spins for its pong too), nine tenths of a period, never past its next cycle.
pub fn sim_spin_us(given: Option<u64>, mode: LoopMode, rate_hz: f64) -> u64 {
    given.unwrap_or(if matches!(mode, LoopMode::Polling | LoopMode::Predictive) {
        (0.9e6 / rate_hz) as u64
    } else {
        0
    })
}

/// Runs every mode of [`MODES`] and fills `report.modes`.
pub(super) fn run(o: &BenchOptions, prefix: &str, report: &mut BenchReport) -> Result<(), BenchError> {
    for (mode, phase_lock) in MODES {
        let name = format!("{mode}{}", if phase_lock { " (phase-locked)" } else { "" });
        let opts = BenchOptions {
            mode,
            phase_lock,
            ..o.clone()
        };
        let dir = o.out_dir.join("modes").join(if phase_lock {
            "phase-lock".to_string()
        } else {
            mode.to_string()
        });
        let mut out = arms::run(&opts, prefix, &[Arm { robot: None, dir }])?;
        let a = out.pop().ok_or_else(|| BenchError::Failed("no arm ran".into()))?;
        let floor = if matches!(mode, LoopMode::Polling | LoopMode::Predictive) {
            "iceoryx2_busy_poll"
        } else {
            "iceoryx2_pingpong"
        };
        let f = report.baselines.get(floor).copied().unwrap_or_default();
        report.modes.push(ModeReport {
            mode: name,
            floor: floor.into(),
            figures: ArmFigures::of(&a, &f),
        });
    }
    Ok(())
}
