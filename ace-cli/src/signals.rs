//! Interruptions: SIGINT, SIGTERM and SIGHUP stop the run the same way (arm stopped, journal
//! says `interrupted`), and the process exits with 128 + the signal's number.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};

use tokio::signal::unix::{SignalKind, signal};

/// The signals `ace` treats as "stop now, resumably".
pub(crate) const HANDLED: [(i32, &str); 3] = [
    (libc::SIGINT, "SIGINT"),
    (libc::SIGTERM, "SIGTERM"),
    (libc::SIGHUP, "SIGHUP"),
];

/// Which signal arrived first (0: none yet).
#[derive(Debug, Clone, Default)]
pub(crate) struct Caught(Arc<AtomicI32>);

impl Caught {
    /// The signal's number, once one arrived.
    pub(crate) fn signal(&self) -> Option<i32> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            n => Some(n),
        }
    }

    /// The conventional exit code for the caught signal (130, 143, 129).
    pub(crate) fn exit_code(&self) -> Option<u8> {
        self.signal().map(|n| (128 + n) as u8)
    }
}

/// Listens for the handled signals; on the first, records it and calls `on_signal(name)`.
/// Errors when the handlers cannot be installed.
pub(crate) fn watch(
    on_signal: impl Fn(i32, &'static str) + Send + Sync + 'static,
) -> std::io::Result<Caught> {
    let caught = Caught::default();
    let on_signal = Arc::new(on_signal);
    for (num, sig_name) in HANDLED {
        let mut stream = signal(SignalKind::from_raw(num))?;
        let (caught, on_signal) = (caught.clone(), on_signal.clone());
        tokio::spawn(async move {
            while stream.recv().await.is_some() {
                if caught
                    .0
                    .compare_exchange(0, num, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    on_signal(num, sig_name);
                }
            }
        });
    }
    Ok(caught)
}
