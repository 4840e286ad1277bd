//! Helpers for tasks backends spawn: abort on drop, and the text of a caught panic.

use crate::error::{Error, ErrorKind, Result};

/// Aborts a spawned task when dropped, so no child outlives a cancelled parent.
#[derive(Debug)]
pub struct AbortOnDrop<T>(tokio::task::JoinHandle<T>);

impl<T> AbortOnDrop<T> {
    /// Takes charge of a spawned task.
    pub fn new(handle: tokio::task::JoinHandle<T>) -> Self {
        AbortOnDrop(handle)
    }

    /// Waits for the task. A panic in it is an [`ErrorKind::Unexpected`] error with the
    /// panic's text; an aborted task is [`ErrorKind::Cancelled`].
    pub async fn join(mut self) -> Result<T> {
        (&mut self.0).await.map_err(|e| {
            if e.is_panic() {
                Error::unexpected(format!(
                    "a backend task panicked: {}",
                    panic_message(&*e.into_panic())
                ))
            } else {
                Error::new(ErrorKind::Cancelled, "task cancelled")
            }
        })
    }
}

impl<T> Drop for AbortOnDrop<T> {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// The text of a caught panic's payload (`panic!("…")` gives a `&str` or a `String`).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic with a non-string payload".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_panic_is_an_unexpected_error_with_its_text() {
        let t = AbortOnDrop::new(tokio::spawn(async { panic!("boom") }));
        let e = t.join().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unexpected);
        assert!(e.message().contains("boom"), "{e}");
        let s = std::panic::catch_unwind(|| panic!("{}", 7)).unwrap_err();
        assert_eq!(panic_message(&*s), "7");
    }

    #[tokio::test]
    async fn dropping_aborts_the_task() {
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let t = AbortOnDrop::new(tokio::spawn(async move {
            tokio::time::sleep(std::time::Duration::from_secs(3600)).await;
            let _ = tx.send(());
        }));
        drop(t);
        assert!(
            rx.await.is_err(),
            "the task ran on after its guard was dropped"
        );
    }
}
