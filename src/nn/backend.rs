//! Which implementation the network passes use, per process or per thread.

/// Which implementation the network passes use.
///
/// `Fast` (the default) runs each layer as one `gemm` call on host copies of
/// the parameters with hand-written activation, dropout and backward steps;
/// `Dfdx` runs dfdx's tensor ops and tape. Both draw the same dropout masks
/// and agree to float rounding (tested). `[runtime] kernel = "dfdx"` (or
/// `UADA_NN_BACKEND=dfdx`) selects dfdx for a whole process,
/// [`with_backend`] for one thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Fast,
    Dfdx,
}

thread_local! {
    static THREAD_BACKEND: std::cell::Cell<Option<Backend>> = const { std::cell::Cell::new(None) };
}

static PROCESS: std::sync::OnceLock<Backend> = std::sync::OnceLock::new();

/// The process's backend: set by [`set_process_backend`] (`kernel =
/// "dfdx"`), else `UADA_NN_BACKEND`, fixed at first use.
pub fn process_backend() -> Backend {
    *PROCESS.get_or_init(|| match std::env::var("UADA_NN_BACKEND").as_deref() {
        Ok("dfdx") => Backend::Dfdx,
        _ => Backend::Fast,
    })
}

/// Sets the process's backend; `Err` with the backend in force when it
/// was fixed already as another.
pub fn set_process_backend(b: Backend) -> Result<(), Backend> {
    let got = *PROCESS.get_or_init(|| b);
    if got == b {
        Ok(())
    } else {
        Err(got)
    }
}

/// The backend in force on this thread.
pub fn backend() -> Backend {
    THREAD_BACKEND.with(|b| b.get()).unwrap_or_else(process_backend)
}

/// Sets (or with `None` clears) this thread's backend; for rayon pools'
/// start handlers, so a whole pool runs one backend.
pub fn set_thread_backend(b: Option<Backend>) {
    THREAD_BACKEND.with(|c| c.set(b));
}

/// Runs `f` with `b` as this thread's backend (work `f` sends to other
/// threads keeps the process backend).
pub fn with_backend<R>(b: Backend, f: impl FnOnce() -> R) -> R {
    let prev = THREAD_BACKEND.with(|c| c.replace(Some(b)));
    let r = f();
    THREAD_BACKEND.with(|c| c.set(prev));
    r
}
