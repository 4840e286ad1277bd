//! Reading the engine's event broadcast without losing the end of it.
//!
//! A `broadcast` receiver that falls more than the channel's capacity behind gets `Lagged`,
//! not the events: a loop on `while let Ok(e) = rx.recv()` would stop there and miss the rest
//! of the run, so the readers here skip over the gap (and count it) instead.

use ace_core::Event;
use tokio::sync::{broadcast, oneshot};

/// The next event; `None` once the engine is gone. Events this receiver fell too far behind
/// to see are skipped (and logged).
pub(crate) async fn next(rx: &mut broadcast::Receiver<Event>) -> Option<Event> {
    loop {
        match rx.recv().await {
            Ok(e) => return Some(e),
            Err(broadcast::error::RecvError::Lagged(n)) => {
                tracing::warn!(missed = n, "an event reader fell behind and missed events")
            }
            Err(broadcast::error::RecvError::Closed) => return None,
        }
    }
}

/// Collects every event of a run as it happens, so none is lost to a full channel.
pub(crate) struct Collector {
    task: tokio::task::JoinHandle<(Vec<Event>, u64)>,
    done: oneshot::Sender<()>,
}

impl Collector {
    /// Starts collecting from `rx` (subscribe before the run starts).
    pub(crate) fn start(mut rx: broadcast::Receiver<Event>) -> Self {
        let (done, mut done_rx) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let (mut events, mut missed) = (Vec::new(), 0u64);
            loop {
                tokio::select! {
                    biased;
                    r = rx.recv() => match r {
                        Ok(e) => events.push(e),
                        Err(broadcast::error::RecvError::Lagged(n)) => missed += n,
                        Err(broadcast::error::RecvError::Closed) => break,
                    },
                    _ = &mut done_rx => {
                        loop {
                            match rx.try_recv() {
                                Ok(e) => events.push(e),
                                Err(broadcast::error::TryRecvError::Lagged(n)) => missed += n,
                                Err(_) => break,
                            }
                        }
                        break;
                    }
                }
            }
            (events, missed)
        });
        Collector { task, done }
    }

    /// Every event sent so far (call after the run returned), and how many were missed.
    pub(crate) async fn finish(self) -> (Vec<Event>, u64) {
        let _ = self.done.send(());
        self.task.await.unwrap_or_default()
    }
}

/// Writes every event of a run to `path`, one JSON object per line, flushed as it comes (a
/// killed run keeps all it wrote). The file is opened at the task's first event (so a task
/// refused before it starts leaves no file) and appended to on resume.
pub(crate) fn record(
    mut rx: broadcast::Receiver<Event>,
    path: std::path::PathBuf,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        use std::io::Write;
        let mut file: Option<std::fs::File> = None;
        while let Some(e) = next(&mut rx).await {
            if file.is_none() {
                if !matches!(e.kind, ace_core::EventKind::TaskStarted { .. }) {
                    continue;
                }
                match std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
                {
                    Ok(f) => file = Some(f),
                    Err(err) => {
                        tracing::warn!("cannot write the event record {}: {err}", path.display());
                        return;
                    }
                }
            }
            if let (Some(f), Ok(line)) = (file.as_mut(), serde_json::to_string(&e)) {
                let _ = writeln!(f, "{line}");
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ace_core::EventKind;

    fn event(i: u64) -> Event {
        Event {
            seq: i,
            at: std::time::Duration::from_millis(i),
            step_id: None,
            kind: EventKind::UserMessage {
                text: i.to_string(),
            },
        }
    }

    #[tokio::test]
    async fn a_collector_keeps_more_events_than_the_channel_holds() {
        let (tx, rx) = broadcast::channel(4);
        let c = Collector::start(rx);
        for i in 0..1000 {
            tx.send(event(i)).unwrap();
            tokio::task::yield_now().await;
        }
        let (events, missed) = c.finish().await;
        assert_eq!((events.len(), missed), (1000, 0));
    }

    #[tokio::test]
    async fn next_skips_a_gap_instead_of_stopping() {
        let (tx, mut rx) = broadcast::channel(2);
        for i in 0..5 {
            tx.send(event(i)).unwrap();
        }
        drop(tx);
        let mut seen = Vec::new();
        while let Some(e) = next(&mut rx).await {
            seen.push(e.at.as_millis());
        }
        assert_eq!(seen, [3, 4]);
    }
}
