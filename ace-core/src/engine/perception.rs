//! The perception task: owns the camera and the tracker, on its own timescale.
//!
//! Lock-step: control asks for a frame and a track after its commands and waits (deterministic).
//! Free-running: once tracking starts, the task captures and tracks as fast as the camera
//! delivers and publishes the latest `(frame, track)` on a `watch` channel that control reads.

use std::sync::Arc;

use tokio::sync::{mpsc, oneshot, watch};

use crate::error::{Error, ErrorKind, Result};
use crate::frame::{Channels, Frame};
use crate::mask::GoalMask;
use crate::traits::{Camera, Track, Tracker};

/// The latest perception result.
pub(crate) type Latest = Option<(Arc<Frame>, Track)>;

enum Command {
    Capture(oneshot::Sender<Result<Arc<Frame>>>),
    Start {
        frame: Arc<Frame>,
        mask: GoalMask,
        free_running: bool,
        reply: oneshot::Sender<Result<()>>,
    },
    Step(Channels, oneshot::Sender<Result<(Arc<Frame>, Track)>>),
    Halt(oneshot::Sender<()>),
}

/// The task, which gives the camera and tracker back when it ends.
pub(crate) type PerceptionTask = tokio::task::JoinHandle<(Box<dyn Camera>, Box<dyn Tracker>)>;

/// A handle on the perception task.
#[derive(Clone)]
pub(crate) struct Perception {
    tx: mpsc::Sender<Command>,
    latest: watch::Receiver<Latest>,
}

/// Frames the camera may drop in a row before capture fails.
const CAPTURE_TRIES: u32 = 3;

/// A frame with every image (`want` `None`), or with at least those in `want`.
async fn capture(camera: &mut dyn Camera, want: Option<Channels>) -> Result<Arc<Frame>> {
    let mut last = None;
    for _ in 0..CAPTURE_TRIES {
        let frame = match want {
            None => camera.capture().await,
            Some(w) => camera.capture_channels(w).await,
        };
        match frame {
            Ok(f) => return Ok(Arc::new(f)),
            Err(e) if e.is_retryable() => last = Some(e),
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| Error::perception("camera gave no frame")))
}

impl Perception {
    /// Spawns the task; it ends when every handle is dropped.
    pub(crate) fn spawn(
        mut camera: Box<dyn Camera>,
        mut tracker: Box<dyn Tracker>,
    ) -> (Self, PerceptionTask) {
        let (tx, mut rx) = mpsc::channel::<Command>(8);
        let (latest_tx, latest) = watch::channel::<Latest>(None);
        let handle = tokio::spawn(async move {
            let mut free_running = false;
            loop {
                let cmd = if free_running {
                    // Commands take priority; otherwise keep the latest track fresh.
                    match rx.try_recv() {
                        Ok(c) => Some(c),
                        Err(mpsc::error::TryRecvError::Empty) => {
                            let r = async {
                                let f = capture(camera.as_mut(), None).await?;
                                let t = tracker.step(&f).await?;
                                Ok::<_, Error>((f, t))
                            }
                            .await;
                            match r {
                                Ok(v) => {
                                    let _ = latest_tx.send(Some(v));
                                }
                                Err(e) => tracing::warn!("free-running perception: {e}"),
                            }
                            tokio::task::yield_now().await;
                            continue;
                        }
                        Err(mpsc::error::TryRecvError::Disconnected) => None,
                    }
                } else {
                    rx.recv().await
                };
                let Some(cmd) = cmd else { break };
                match cmd {
                    Command::Capture(reply) => {
                        let _ = reply.send(capture(camera.as_mut(), None).await);
                    }
                    Command::Start {
                        frame,
                        mask,
                        free_running: fr,
                        reply,
                    } => {
                        let r = tracker.start(&frame, &mask).await;
                        free_running = fr && r.is_ok();
                        let _ = latest_tx.send(Some((frame, Track::Visible { mask })));
                        let _ = reply.send(r);
                    }
                    Command::Step(want, reply) => {
                        let r = async {
                            let want = want.union(tracker.reads());
                            let f = capture(camera.as_mut(), Some(want)).await?;
                            let t = tracker.step(&f).await?;
                            Ok((f, t))
                        }
                        .await;
                        let _ = reply.send(r);
                    }
                    Command::Halt(reply) => {
                        free_running = false;
                        let _ = reply.send(());
                    }
                }
            }
            (camera, tracker)
        });
        (Perception { tx, latest }, handle)
    }

    async fn ask<T>(&self, make: impl FnOnce(oneshot::Sender<T>) -> Command) -> Result<T> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(make(reply))
            .await
            .map_err(|_| Error::new(ErrorKind::Unexpected, "the perception task has ended"))?;
        rx.await
            .map_err(|_| Error::new(ErrorKind::Unexpected, "the perception task has ended"))
    }

    /// A fresh frame.
    pub(crate) async fn capture(&self) -> Result<Arc<Frame>> {
        self.ask(Command::Capture).await?
    }

    /// Starts tracking `mask` on `frame`.
    pub(crate) async fn start(
        &self,
        frame: Arc<Frame>,
        mask: GoalMask,
        free_running: bool,
    ) -> Result<()> {
        self.ask(|reply| Command::Start {
            frame,
            mask,
            free_running,
            reply,
        })
        .await?
    }

    /// Lock-step: capture and track now; the frame carries at least `want` and what the
    /// tracker reads.
    pub(crate) async fn step(&self, want: Channels) -> Result<(Arc<Frame>, Track)> {
        self.ask(|reply| Command::Step(want, reply)).await?
    }

    /// Free-running: the latest result.
    pub(crate) fn latest(&self) -> Latest {
        self.latest.borrow().clone()
    }

    /// Stops free-running tracking.
    pub(crate) async fn halt(&self) -> Result<()> {
        self.ask(Command::Halt).await
    }
}
