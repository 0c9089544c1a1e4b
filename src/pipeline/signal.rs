//! Graceful stop on Ctrl-C (SIGINT) and SIGTERM.
//!
//! [`install`] makes either signal set a flag instead of killing the
//! process; the pipeline's learner checks [`interrupted`] after every step,
//! writes a checkpoint and ends the run cleanly (exit 0). The handler then
//! restores the default action, so a second Ctrl-C kills at once. Only the
//! `uada` binary installs it; library users get the default behaviour
//! unless they call [`install`] themselves.

use std::sync::atomic::{AtomicBool, Ordering};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only async-signal-safe work: an atomic store and `signal`.
    INTERRUPTED.store(true, Ordering::SeqCst);
    unsafe {
        libc::signal(sig, libc::SIG_DFL);
    }
}

/// Routes SIGINT and SIGTERM to the stop flag.
pub fn install() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only performs async-signal-safe operations.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// True once SIGINT or SIGTERM arrived (after [`install`]), or after [`request`].
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Asks a running pipeline to stop as a signal would (for embedding and tests).
pub fn request() {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Clears the flag.
pub fn clear() {
    INTERRUPTED.store(false, Ordering::SeqCst);
}
