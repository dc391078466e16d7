//! SIGINT and SIGTERM (Ctrl-C, `kubectl delete`, a pod's eviction): the first asks the batch to
//! stop, which starts no new take, lets those in flight finish (so none leaves a temporary
//! file) and prints the summary; a second one exits at once.
//!
//! The signals are received on a thread of their own by tokio's handler (already a dependency),
//! so no `unsafe` handler is needed and the batch reads a plain atomic.

use std::sync::atomic::{AtomicI32, Ordering};

use tokio::signal::unix::{signal, SignalKind};

/// The first signal received, 0 while none.
pub static RECEIVED: AtomicI32 = AtomicI32::new(0);

/// Installs the handlers; they are in place when this returns (a signal from then on is seen,
/// not the default action of killing the process).
pub fn install() -> std::io::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let (mut interrupt, mut terminate) =
        runtime.block_on(async { Ok::<_, std::io::Error>((signal(SignalKind::interrupt())?, signal(SignalKind::terminate())?)) })?;
    let wait = async move {
        loop {
            let sig = tokio::select! {
                _ = interrupt.recv() => libc::SIGINT,
                _ = terminate.recv() => libc::SIGTERM,
            };
            received(sig);
        }
    };
    std::thread::Builder::new().name("facedit-signals".into()).spawn(move || runtime.block_on(wait))?;
    Ok(())
}

/// The first signal is noted for the batch; a second exits at once, as a shell would report a
/// process killed by it (128 + the signal).
fn received(sig: i32) {
    if RECEIVED.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst).is_err() {
        tracing::error!(signal = sig, "second signal: exiting at once");
        std::process::exit(128 + sig);
    }
    tracing::warn!(signal = sig, "signal received: starting no new take, finishing those in flight (a second signal exits at once)");
}
