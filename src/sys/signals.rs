//! Shutdown on SIGINT/SIGTERM: the handler sets an atomic flag that every loop of this
//! program polls. The flag is passed to the loops as an argument (`&AtomicBool`), so tests
//! drive shutdown with their own flag and never send signals to themselves.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by the binary's SIGINT/SIGTERM handler.
pub static SHUTDOWN: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Installs SIGINT and SIGTERM handlers that set [`SHUTDOWN`].
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe. No
    // SA_RESTART: a blocking wait returns EINTR and the loop sees the flag at once.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}
