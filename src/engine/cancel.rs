//! Cancelling a run from outside it (a Python `KeyboardInterrupt`, a GUI's stop button, a
//! signal handler): a shared flag the engine reads at every stage boundary.
//!
//! Cancelling never tears a stage in half: a stage already computing finishes and is stored
//! (the store is crash-safe anyway), no stage that misses the cache starts afterwards, and the
//! scheduler dispatches no new task. The run then ends with [`super::EngineError::Cancelled`];
//! the next run resumes from what was stored, so its results are those of an uninterrupted run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A cancellation flag shared between a run and whoever may stop it. Cloning shares the flag.
#[derive(Debug, Clone, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    /// A token that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A token over an existing flag (for callers that already keep one, e.g. a signal handler).
    pub fn from_flag(flag: Arc<AtomicBool>) -> Self {
        CancelToken(flag)
    }

    /// Asks the run to stop: no new stage starts; the ones running finish and are stored.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether [`CancelToken::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// The shared flag itself.
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.0.clone()
    }
}
