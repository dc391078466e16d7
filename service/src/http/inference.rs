//! Runs pipeline calls off the async threads with bounded concurrency.
//!
//! Inference is CPU-bound: each call runs on the blocking pool (keeping the caller's tracing
//! span) and holds one of a fixed number of slots. A caller waits at most the queue timeout for a
//! slot, then gets `Overloaded` (503 / `busy`): the service sheds load instead of queueing without
//! bound.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tracing::Span;

use super::error::AppError;
use super::metrics::Metrics;

/// The inference slots; cheap to clone.
#[derive(Clone)]
pub struct Inference {
    slots: Arc<Semaphore>,
    queue_timeout: Duration,
    metrics: Arc<Metrics>,
}

/// One held inference slot; released when dropped.
pub struct Slot {
    _permit: OwnedSemaphorePermit,
}

impl Inference {
    /// `slots` concurrent calls; a caller waits at most `queue_timeout` for one.
    pub fn new(slots: usize, queue_timeout: Duration, metrics: Arc<Metrics>) -> Self {
        Self {
            slots: Arc::new(Semaphore::new(slots.max(1))),
            queue_timeout,
            metrics,
        }
    }

    /// Waits up to the queue timeout for a slot.
    pub async fn acquire(&self) -> Result<Slot, AppError> {
        match tokio::time::timeout(self.queue_timeout, self.slots.clone().acquire_owned()).await {
            Ok(Ok(permit)) => Ok(Slot { _permit: permit }),
            // The semaphore is never closed; treat it like a full queue all the same.
            Ok(Err(_)) | Err(_) => {
                self.metrics.overloaded();
                Err(AppError::Overloaded)
            }
        }
    }

    /// Acquires a slot, then runs `f` (an `op` over `frames` frames) on the blocking pool.
    pub async fn run<T, E>(
        &self,
        op: &'static str,
        frames: usize,
        f: impl FnOnce() -> Result<T, E> + Send + 'static,
    ) -> Result<T, AppError>
    where
        T: Send + 'static,
        E: Into<AppError> + Send + 'static,
    {
        let slot = self.acquire().await?;
        self.run_in(slot, op, frames, f).await?.map_err(Into::into)
    }

    /// Runs `f` on the blocking pool while holding `slot`, timing it as `op` over `frames` frames
    /// (0 when the caller counts them itself).
    pub async fn run_in<T: Send + 'static>(
        &self,
        slot: Slot,
        op: &'static str,
        frames: usize,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, AppError> {
        let span = Span::current();
        let metrics = self.metrics.clone();
        let task = tokio::task::spawn_blocking(move || {
            let _slot = slot;
            let _entered = span.enter();
            let start = Instant::now();
            let out = f();
            metrics.observe_inference(op, start.elapsed());
            metrics.count_frames(op, frames);
            out
        });
        task.await.map_err(AppError::internal)
    }
}
