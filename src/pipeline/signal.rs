//! Graceful stop on Ctrl-C (SIGINT) and SIGTERM, through `signal-hook`.
//!
//! [`install`] makes either signal set a flag instead of killing the
//! process; the pipeline's learner checks [`interrupted`] after every step,
//! writes a checkpoint and ends the run cleanly (exit 0). A second signal
//! while the flag is set ends the process at once (exit status 1). Only
//! the `uada` binary installs it; library users get the default behaviour
//! unless they call [`install`] themselves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// The stop flag, shared with signal-hook's handlers.
fn flag() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicBool::new(false)))
}

/// Routes SIGINT and SIGTERM to the stop flag (a second one while it is
/// set exits). Returns an error when a handler cannot be registered.
pub fn install() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(sig, 1, Arc::clone(flag()))?;
        signal_hook::flag::register(sig, Arc::clone(flag()))?;
    }
    Ok(())
}

/// True once SIGINT or SIGTERM arrived (after [`install`]), or after [`request`].
pub fn interrupted() -> bool {
    flag().load(Ordering::SeqCst)
}

/// Asks a running pipeline to stop as a signal would (for embedding and tests).
pub fn request() {
    flag().store(true, Ordering::SeqCst);
}

/// Clears the flag.
pub fn clear() {
    flag().store(false, Ordering::SeqCst);
}
