//! Computation off the GIL, interruptible by Ctrl-C.
//!
//! The work runs on a scoped thread while the calling thread, the GIL released, waits for it in
//! short slices and between them asks Python whether a signal arrived (`Python::check_signals`,
//! which runs the handlers: SIGINT's raises `KeyboardInterrupt`). On a signal the cancellation
//! flag is raised — a pipeline run then starts no new stage instance and lets the running ones
//! finish and be stored, so the store stays valid — the thread is waited for, and the signal's
//! exception is raised. Work without a cancellation point (one stage) is waited for likewise:
//! every stage's outputs are committed whole or not at all.

use pyo3::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How often the waiting thread checks for signals.
const SLICE: Duration = Duration::from_millis(50);

/// Runs `work` with the GIL released; a signal raises `cancel` and, once `work` returned, its
/// exception.
pub fn run<T: Send>(
    py: Python<'_>,
    cancel: &Arc<AtomicBool>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    std::thread::scope(|scope| {
        let handle = scope.spawn(work);
        let mut interrupted: Option<PyErr> = None;
        loop {
            py.detach(|| {
                let mut waited = Duration::ZERO;
                while !handle.is_finished() && waited < SLICE * 4 {
                    std::thread::sleep(SLICE / 5);
                    waited += SLICE / 5;
                }
            });
            if handle.is_finished() {
                break;
            }
            if interrupted.is_none() {
                if let Err(e) = py.check_signals() {
                    cancel.store(true, Ordering::SeqCst);
                    interrupted = Some(e);
                }
            }
        }
        let result = handle.join();
        if let Some(e) = interrupted {
            return Err(e);
        }
        match result {
            Ok(t) => Ok(t),
            Err(panic) => {
                let text = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a panic".into());
                Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
                    "cycomatch panicked: {text}"
                )))
            }
        }
    })
}

/// [`run`] for work that has no cancellation point.
pub fn run_uncancellable<T: Send>(py: Python<'_>, work: impl FnOnce() -> T + Send) -> PyResult<T> {
    run(py, &Arc::new(AtomicBool::new(false)), work)
}
