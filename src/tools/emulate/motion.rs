//! The emulated robot's motion and timing, shared by the interfaces' emulators (`emulate
//! egm`, `emulate rsi`): the command-to-motion lag (a dead time, then a first-order
//! filter, what users measure between a command and the arm's motion), and the wait for
//! a reply until the cycle's end.

use crate::ipc::monotonic_ns;
use std::collections::VecDeque;
use std::net::UdpSocket;

/// The controller's command-to-motion lag: `dead_s` of dead time, then a first-order
/// filter of time constant `tau_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lag {
    pub dead_s: f64,
    pub tau_s: f64,
}

/// The robot's motion state: the joints, their speed after the filter, the commands on
/// their way through the dead time.
pub struct ArmMotion {
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    pipeline: VecDeque<Vec<f64>>,
    alpha: f64,
}

impl ArmMotion {
    pub fn new(q: Vec<f64>, lag: Lag, cycle_s: f64) -> Self {
        let n = q.len();
        let delay = (lag.dead_s / cycle_s).round() as usize;
        Self {
            v: vec![0.0; n],
            pipeline: std::iter::repeat_n(vec![0.0; n], delay).collect(),
            alpha: 1.0 - (-cycle_s / lag.tau_s.max(1e-9)).exp(),
            q,
        }
    }

    /// One cycle with commanded speed `cmd` (deg/s).
    pub fn step(&mut self, cmd: Vec<f64>, cycle_s: f64) {
        self.pipeline.push_back(cmd);
        let applied = self.pipeline.pop_front().unwrap_or_default();
        for (i, v) in self.v.iter_mut().enumerate() {
            *v += (applied.get(i).copied().unwrap_or(0.0) - *v) * self.alpha;
        }
        for (q, v) in self.q.iter_mut().zip(&self.v) {
            *q += v * cycle_s;
        }
    }

    /// A stop: speed zero at once, nothing left in the pipeline.
    pub fn stop(&mut self) {
        self.v.iter_mut().for_each(|v| *v = 0.0);
        self.pipeline
            .iter_mut()
            .for_each(|c| c.iter_mut().for_each(|x| *x = 0.0));
    }
}

/// The next datagram on a non-blocking socket, waiting for it until `deadline_ns`
/// (CLOCK_MONOTONIC). `ppoll`, not the socket's receive timeout: that one counts in
/// scheduler ticks (4 ms with CONFIG_HZ=250), as long as a whole EGM cycle.
pub fn recv_until(sock: &UdpSocket, buf: &mut [u8], deadline_ns: u64) -> Option<usize> {
    use std::os::fd::AsRawFd;
    loop {
        // Nothing yet, a signal, or the error of an earlier send (no one listens on the
        // adapter's port: ICMP's port unreachable): wait on until the deadline.
        if let Ok(n) = sock.recv(buf) {
            return Some(n);
        }
        let left = deadline_ns.saturating_sub(monotonic_ns());
        if left == 0 {
            return None;
        }
        let mut fd = libc::pollfd {
            fd: sock.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one pollfd and a timespec we own, no signal mask.
        unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
    }
}

/// The emulators' start (rad, chain order: `--initial` or `sim.initial_joints`) and the
/// model's velocity limits (rad/s).
pub fn start_and_limits(
    initial: Option<&[f64]>,
    config: &crate::config::Config,
) -> Result<(Vec<f64>, Vec<f64>), crate::cli::UsageError> {
    let dof = config.robot().dof();
    let q = match initial {
        Some(q) => {
            crate::cli::joint_list("initial", q, dof)?;
            q.to_vec()
        }
        None => config.sim_initial().iter().take(dof).copied().collect(),
    };
    Ok((q, (0..dof).map(|i| config.robot().limits.velocity[i]).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lag model's step response: nothing during the dead time, then 63% of the
    /// command after one time constant.
    #[test]
    fn the_lag_is_a_dead_time_then_a_first_order_filter() {
        let lag = Lag {
            dead_s: 0.012,
            tau_s: 0.036,
        };
        let mut m = ArmMotion::new(vec![0.0], lag, 0.004);
        for _ in 0..3 {
            m.step(vec![10.0], 0.004);
            assert_eq!(m.v[0], 0.0);
        }
        for _ in 0..9 {
            m.step(vec![10.0], 0.004);
        }
        assert!(
            (m.v[0] - 10.0 * (1.0 - (-1.0f64).exp())).abs() < 0.05,
            "{}",
            m.v[0]
        );
        m.stop();
        m.step(vec![0.0], 0.004);
        assert_eq!(m.v[0], 0.0);
    }
}
