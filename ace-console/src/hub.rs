//! What the page shows, in one place: an append-only log of messages (engine events, memory
//! snapshots, reviews and their answers) that every tab replays from the start and then
//! follows live, and the reviews still waiting for an answer.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{SystemTime, UNIX_EPOCH};

use ace_core::memory::Memory;
use ace_core::{EngineHandle, Event, EventKind, MemoryStore, TaskId, Verdict};
use serde::Serialize;
use tokio::sync::{broadcast, oneshot};

/// One message to the page: its place in the log, when it was sent, and what it says.
#[derive(Debug, Clone, Serialize)]
pub struct Message {
    /// Position in the log (from 1); the SSE event id, so a reconnecting tab resumes after it.
    pub seq: u64,
    /// When the console sent it, milliseconds since the Unix epoch (the page measures the
    /// event-to-browser latency against it).
    pub sent_ms: f64,
    /// What it says.
    #[serde(flatten)]
    pub push: Push,
}

/// What a message says.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Push {
    /// Which run this is: live, or looked back on.
    Hello {
        /// The task.
        task: String,
        /// `"live"` or `"look-back"`.
        mode: &'static str,
        /// Pictures in the run directory (paths relative to it), for the timeline.
        artifacts: Vec<String>,
    },
    /// An engine event.
    Event {
        /// The event.
        event: Event,
    },
    /// The workflow, dialogue and status as the journal has them now.
    Memory {
        /// The instruction.
        instruction: String,
        /// Every step, in order.
        steps: Vec<StepView>,
        /// Index of the active step (== the number of steps when all are done).
        cursor: usize,
        /// The bounded dialogue, oldest first.
        dialogue: Vec<TurnView>,
        /// The task's status.
        status: String,
    },
    /// A mask waits for a person.
    Review(ReviewView),
    /// A review was answered (by the first tab to answer).
    Resolved {
        /// The review.
        id: u64,
        /// `approve`, `reject`, `correct`, `mask` or `abort`.
        verdict: String,
        /// The feedback, reason or click, when there was one.
        detail: Option<String>,
        /// The tab that answered.
        by: String,
    },
    /// The arm was paused or goes on (as asked from the page).
    PauseAsked {
        /// Whether it is paused now.
        paused: bool,
    },
    /// A new live picture of the executing step is at `/api/live.png` (the latest frame with
    /// the tracked mask), at most a few per second.
    Live {
        /// The step.
        step_id: String,
        /// Increases with every picture (the page's cache key).
        n: u64,
        /// Whether the tracker had the object on that frame.
        tracked: bool,
    },
    /// The run is over: nothing more will come.
    Closed {
        /// Why.
        reason: String,
    },
}

/// One workflow step as the page shows it.
#[derive(Debug, Clone, Serialize)]
pub struct StepView {
    /// The step's id.
    pub id: String,
    /// What it does.
    pub text: String,
    /// Why the planner chose it.
    pub rationale: String,
    /// `pending`, `active`, `done` or `superseded`.
    pub status: ace_core::workflow::StepStatus,
}

/// One dialogue turn.
#[derive(Debug, Clone, Serialize)]
pub struct TurnView {
    /// `user` or `planner` (or whoever the journal names).
    pub speaker: String,
    /// What was said.
    pub text: String,
}

/// A proposal on the page.
#[derive(Debug, Clone, Serialize)]
pub struct ReviewView {
    /// The review's id (its pictures are under `/api/review/<id>/`).
    pub id: u64,
    /// The step.
    pub step_id: String,
    /// What the step does.
    pub text: String,
    /// Why the planner chose it.
    pub rationale: String,
    /// Execution attempt on the step.
    pub attempt: u32,
    /// Review round within the attempt.
    pub round: u32,
    /// The camera picture's width, pixels.
    pub width: u32,
    /// The camera picture's height, pixels.
    pub height: u32,
    /// Pick region pixels.
    pub pick_area: usize,
    /// Place region pixels.
    pub place_area: usize,
    /// The objects memory knows, numbered on the picture (keys 1–9 pick them).
    pub marks: Vec<MarkView>,
}

/// A numbered object on the review picture.
#[derive(Debug, Clone, Serialize)]
pub struct MarkView {
    /// Its number.
    pub number: usize,
    /// Its name.
    pub name: String,
    /// Where it was last seen, camera pixels.
    pub x: f32,
    /// Where it was last seen, camera pixels.
    pub y: f32,
    /// A place (a zone) rather than an object.
    pub zone: bool,
}

/// A review's pictures and, until someone answers, where the answer goes.
pub(crate) struct Pending {
    pub(crate) overlay_png: Arc<Vec<u8>>,
    pub(crate) frame_png: Arc<Vec<u8>>,
    pub(crate) mask_png: Arc<Vec<u8>>,
    pub(crate) size: (u32, u32),
    pub(crate) answer: Option<oneshot::Sender<Verdict>>,
    pub(crate) answered: Option<String>,
}

struct State {
    log: Vec<Arc<Message>>,
    live_png: Option<Arc<Vec<u8>>>,
    reviews: BTreeMap<u64, Pending>,
    closed: bool,
}

struct Inner {
    token: String,
    state: Mutex<State>,
    tx: broadcast::Sender<Arc<Message>>,
    engine: OnceLock<EngineHandle>,
    run_dir: OnceLock<PathBuf>,
}

/// The console's shared state: cheap to clone (every clone is the same console).
#[derive(Clone)]
pub struct Console {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Console {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.lock();
        f.debug_struct("Console")
            .field("messages", &s.log.len())
            .field("reviews", &s.reviews.len())
            .finish_non_exhaustive()
    }
}

impl Default for Console {
    fn default() -> Self {
        Self::new()
    }
}

/// 128 random bits from the operating system, as 32 hex digits.
fn random_token() -> String {
    let mut b = [0u8; 16];
    // Without the OS's randomness there is no safe token: refuse to make one.
    getrandom::fill(&mut b).expect("the operating system gives no random bytes");
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn now_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1000.0)
        .unwrap_or(0.0)
}

impl Console {
    /// An empty console with a fresh random session token.
    pub fn new() -> Self {
        let (tx, _) = broadcast::channel(256);
        Console {
            inner: Arc::new(Inner {
                token: random_token(),
                state: Mutex::new(State {
                    log: Vec::new(),
                    live_png: None,
                    reviews: BTreeMap::new(),
                    closed: false,
                }),
                tx,
                engine: OnceLock::new(),
                run_dir: OnceLock::new(),
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.inner.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The session token every request must carry.
    pub fn token(&self) -> &str {
        &self.inner.token
    }

    /// Appends a message to the log and sends it to every open tab.
    pub fn push(&self, push: Push) {
        let mut s = self.lock();
        let msg = Arc::new(Message {
            seq: s.log.len() as u64 + 1,
            sent_ms: now_ms(),
            push,
        });
        s.log.push(msg.clone());
        // Sent under the lock, so a tab that subscribes sees each message once: in its
        // backlog or live.
        let _ = self.inner.tx.send(msg);
    }

    /// The messages after `since` and a receiver for the ones to come.
    pub(crate) fn subscribe(
        &self,
        since: u64,
    ) -> (Vec<Arc<Message>>, broadcast::Receiver<Arc<Message>>) {
        let s = self.lock();
        let rx = self.inner.tx.subscribe();
        let backlog = s.log.iter().skip(since as usize).cloned().collect();
        (backlog, rx)
    }

    /// Every message so far.
    pub fn messages(&self) -> Vec<Arc<Message>> {
        self.lock().log.clone()
    }

    /// Lets the page send user messages to, pause and stop this engine.
    pub fn attach(&self, handle: EngineHandle) {
        let _ = self.inner.engine.set(handle);
    }

    pub(crate) fn engine(&self) -> Option<&EngineHandle> {
        self.inner.engine.get()
    }

    /// Whether the run is over (no more messages; nothing to answer).
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Marks the run over: open reviews can no longer be answered.
    pub fn close(&self, reason: impl Into<String>) {
        {
            let mut s = self.lock();
            if s.closed {
                return;
            }
            s.closed = true;
            for r in s.reviews.values_mut() {
                r.answer = None;
            }
        }
        self.push(Push::Closed {
            reason: reason.into(),
        });
    }

    /// The run directory whose pictures the page may show (`/api/artifact/...`).
    pub fn set_run_dir(&self, dir: PathBuf) {
        let _ = self.inner.run_dir.set(dir);
    }

    pub(crate) fn run_dir(&self) -> Option<&PathBuf> {
        self.inner.run_dir.get()
    }

    /// Puts a review on the page; the answer comes on the returned receiver.
    pub(crate) fn open_review(
        &self,
        mut view: ReviewView,
        pending: Pending,
    ) -> (u64, oneshot::Receiver<Verdict>) {
        let (tx, rx) = oneshot::channel();
        let id = {
            let mut s = self.lock();
            let id = s.reviews.len() as u64 + 1;
            let answer = (!s.closed).then_some(tx);
            s.reviews.insert(id, Pending { answer, ..pending });
            id
        };
        view.id = id;
        self.push(Push::Review(view));
        (id, rx)
    }

    /// A review's pictures: `overlay`, `frame` or `mask` PNG bytes.
    pub(crate) fn picture(&self, id: u64, which: &str) -> Option<Arc<Vec<u8>>> {
        let s = self.lock();
        let r = s.reviews.get(&id)?;
        match which {
            "overlay" => Some(r.overlay_png.clone()),
            "frame" => Some(r.frame_png.clone()),
            "mask" => Some(r.mask_png.clone()),
            _ => None,
        }
    }

    /// The latest live picture, if any.
    pub(crate) fn live_picture(&self) -> Option<Arc<Vec<u8>>> {
        self.lock().live_png.clone()
    }

    /// Shows the executing step live: at most every `every`, the newest frame from `rx` with
    /// its tracked mask becomes `/api/live.png` and the page hears of it. Ends with the engine.
    pub fn follow_view(
        &self,
        mut rx: tokio::sync::watch::Receiver<Option<ace_core::LiveView>>,
        every: std::time::Duration,
    ) -> tokio::task::JoinHandle<()> {
        let console = self.clone();
        tokio::spawn(async move {
            let mut n = 0u64;
            while rx.changed().await.is_ok() {
                let Some(view) = rx.borrow_and_update().clone() else {
                    continue;
                };
                let picture = tokio::task::spawn_blocking(move || {
                    let overlay = view.mask.overlay(view.frame.colour().ok()?).ok()?;
                    let mut png = Vec::new();
                    image::DynamicImage::from(overlay)
                        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                        .ok()?;
                    Some((png, view.step_id, view.tracked))
                })
                .await;
                if let Ok(Some((png, step_id, tracked))) = picture {
                    n += 1;
                    console.lock().live_png = Some(Arc::new(png));
                    console.push(Push::Live {
                        step_id,
                        n,
                        tracked,
                    });
                }
                tokio::time::sleep(every).await;
            }
        })
    }

    /// The camera size of a review.
    pub(crate) fn review_size(&self, id: u64) -> Option<(u32, u32)> {
        self.lock().reviews.get(&id).map(|r| r.size)
    }

    /// Answers review `id` for tab `by`; the first answer counts. `Err` says why this one
    /// does not (unknown review, already answered, run over).
    pub(crate) fn answer(
        &self,
        id: u64,
        verdict: Verdict,
        name: &str,
        detail: Option<String>,
        by: &str,
    ) -> Result<(), String> {
        {
            let mut s = self.lock();
            let closed = s.closed;
            let r = s
                .reviews
                .get_mut(&id)
                .ok_or_else(|| format!("there is no review {id}"))?;
            if let Some(done) = &r.answered {
                return Err(format!("review {id} was already answered: {done}"));
            }
            let tx = r.answer.take().ok_or_else(|| {
                if closed {
                    "the run is over".to_string()
                } else {
                    format!("review {id} is no longer waiting")
                }
            })?;
            if tx.send(verdict).is_err() {
                return Err(format!(
                    "review {id} is no longer waiting (the run moved on)"
                ));
            }
            r.answered = Some(format!("{name} (by {by})"));
        }
        self.push(Push::Resolved {
            id,
            verdict: name.to_string(),
            detail,
            by: by.to_string(),
        });
        Ok(())
    }

    /// Feeds the page from a running engine: every event, and after those that change the
    /// workflow or dialogue a snapshot of them from `task`'s journal in `store`. Ends (and
    /// closes the console) when the engine's channel closes.
    pub fn follow(
        &self,
        mut rx: broadcast::Receiver<Event>,
        store: Arc<dyn MemoryStore>,
        task: TaskId,
    ) -> tokio::task::JoinHandle<()> {
        let console = self.clone();
        tokio::spawn(async move {
            loop {
                let event = match rx.recv().await {
                    Ok(e) => e,
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        tracing::warn!(missed = n, "the console fell behind the engine's events");
                        continue;
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                };
                let snapshot = changes_memory(&event.kind);
                let finished = matches!(event.kind, EventKind::ArmStopped { .. });
                console.push(Push::Event { event });
                if snapshot || finished {
                    match store.load(&task).await {
                        Ok(records) => console.push(memory_push(&Memory::replay(&records))),
                        Err(e) => tracing::warn!("the console cannot read the journal: {e}"),
                    }
                }
            }
            console.close("the run ended");
        })
    }
}

/// Whether an event follows a change of the workflow or the dialogue in the journal.
fn changes_memory(kind: &EventKind) -> bool {
    matches!(
        kind,
        EventKind::TaskStarted { .. }
            | EventKind::Planned { .. }
            | EventKind::StepStarted { .. }
            // A correction may have edited the step just before it is shown again.
            | EventKind::ReviewRequested { .. }
            | EventKind::Decided { .. }
            | EventKind::Rechecked { .. }
            | EventKind::UserMessage { .. }
            | EventKind::TaskFinished { .. }
    )
}

/// The workflow, dialogue and status of `mem`, for the page.
pub(crate) fn memory_push(mem: &Memory) -> Push {
    let wf = &mem.live.workflow;
    Push::Memory {
        instruction: mem.live.instruction.clone(),
        steps: wf
            .steps()
            .iter()
            .map(|s| StepView {
                id: s.goal.id.clone(),
                text: s.goal.describe(),
                rationale: s.goal.rationale.clone(),
                status: s.status,
            })
            .collect(),
        cursor: wf.cursor(),
        dialogue: mem
            .dialogue
            .turns()
            .into_iter()
            .map(|t| TurnView {
                speaker: serde_json::to_value(t.speaker)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                text: t.text,
            })
            .collect(),
        status: mem.live.status.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pending() -> Pending {
        Pending {
            overlay_png: Arc::new(vec![1]),
            frame_png: Arc::new(vec![2]),
            mask_png: Arc::new(vec![3]),
            size: (4, 3),
            answer: None,
            answered: None,
        }
    }

    fn view() -> ReviewView {
        ReviewView {
            id: 0,
            step_id: "f1".into(),
            text: "pick the 1 cube".into(),
            rationale: String::new(),
            attempt: 1,
            round: 1,
            width: 4,
            height: 3,
            pick_area: 1,
            place_area: 1,
            marks: Vec::new(),
        }
    }

    #[tokio::test]
    async fn the_first_answer_counts_and_every_tab_hears_it() {
        let c = Console::new();
        let (_, mut live) = c.subscribe(0);
        let (id, rx) = c.open_review(view(), pending());
        c.answer(id, Verdict::Approve, "approve", None, "tab-a")
            .unwrap();
        let again = c.answer(id, Verdict::Approve, "approve", None, "tab-b");
        assert!(
            again
                .unwrap_err()
                .contains("already answered: approve (by tab-a)")
        );
        assert!(matches!(rx.await, Ok(Verdict::Approve)));
        assert!(matches!(live.recv().await.unwrap().push, Push::Review(_)));
        match &live.recv().await.unwrap().push {
            Push::Resolved { by, .. } => assert_eq!(by, "tab-a"),
            other => panic!("{other:?}"),
        }
        assert!(
            c.answer(99, Verdict::Approve, "approve", None, "x")
                .is_err()
        );
    }

    #[tokio::test]
    async fn a_closed_console_takes_no_answer_and_its_waiting_review_ends() {
        let c = Console::new();
        let (id, rx) = c.open_review(view(), pending());
        c.close("the run ended");
        assert!(
            rx.await.is_err(),
            "the approver hears that nobody will answer"
        );
        assert_eq!(
            c.answer(id, Verdict::Approve, "approve", None, "t")
                .unwrap_err(),
            "the run is over"
        );
        assert!(c.is_closed());
    }

    #[test]
    fn a_tab_gets_the_backlog_after_where_it_was_and_the_pictures_by_review() {
        let c = Console::new();
        for i in 0..5 {
            c.push(Push::PauseAsked { paused: i % 2 == 0 });
        }
        let (backlog, _) = c.subscribe(3);
        assert_eq!(backlog.iter().map(|m| m.seq).collect::<Vec<_>>(), [4, 5]);
        let (id, _rx) = c.open_review(view(), pending());
        assert_eq!(c.picture(id, "mask").unwrap().as_slice(), [3]);
        assert!(c.picture(id, "secret").is_none());
        assert_eq!(c.review_size(id), Some((4, 3)));
        assert_eq!(c.token().len(), 32);
        assert_ne!(c.token(), Console::new().token());
    }
}
