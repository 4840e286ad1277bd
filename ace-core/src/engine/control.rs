//! Control: the vision-action policy's chunks executed receding horizon on the arm, with the
//! tracked mask refreshed between actions (the paper's execution stage).

use std::sync::Arc;

use tokio_util::sync::CancellationToken;

use super::perception::Perception;
use super::{Emitter, Parts, spawn_child};
use crate::error::{Error, ErrorKind, Result};
use crate::frame::{Channels, Frame};
use crate::mask::GoalMask;
use crate::traits::{PolicyInput, Track};

use super::events::EventKind;

/// What the control loop needs, and nothing else: the stack's parts (policy, arm, config),
/// the perception pipeline, the event emitter and the run's cancellation.
pub(super) struct Control {
    pub(super) parts: Arc<Parts>,
    pub(super) perception: Perception,
    pub(super) emitter: Emitter,
    pub(super) cancel: CancellationToken,
}

/// How a primitive's execution ended.
pub(super) struct Executed {
    pub(super) ticks: u32,
    pub(super) lost: bool,
}

/// Waits while the arm is paused (no command is sent meanwhile), saying so on the event
/// stream when it pauses and when it goes on; a cancellation ends the wait.
async fn hold_while_paused(
    parts: &Parts,
    emitter: &Emitter,
    step_id: &str,
    cancel: &CancellationToken,
) -> Result<()> {
    let mut rx = parts.pause.subscribe();
    if !*rx.borrow_and_update() {
        return Ok(());
    }
    emitter.emit(Some(step_id), EventKind::Paused { paused: true });
    loop {
        tokio::select! {
            changed = rx.changed() => {
                if changed.is_err() || !*rx.borrow_and_update() {
                    break;
                }
            }
            _ = cancel.cancelled() => {
                return Err(Error::new(ErrorKind::Cancelled, "cancelled while paused"));
            }
        }
    }
    emitter.emit(Some(step_id), EventKind::Paused { paused: false });
    Ok(())
}

impl Control {
    /// The policy's chunks, receding horizon, on their own task: each chunk's first
    /// `execute_horizon` actions are sent, the tracked mask refreshed between them; ends when the
    /// policy is done, the target is lost for `lost_frames`, or at `max_ticks`.
    pub(super) async fn execute(
        self,
        step_id: &str,
        frame: Arc<Frame>,
        mask: GoalMask,
        lockstep: bool,
    ) -> Result<Executed> {
        let Control {
            parts,
            perception,
            emitter,
            cancel,
        } = self;
        let step_id = step_id.to_string();
        let outer = cancel.clone();
        let child = spawn_child(async move {
            let cfg = &parts.config;
            let arm_info = &parts.arm_info;
            let mut policy = parts.policy.lock().await;
            policy.reset().await?;
            // Frames while executing carry what the policy and tracker read, and colour for
            // anyone watching the live view.
            let policy_reads = policy.reads();
            let (mut frame, mut mask) = (frame, mask);
            let mut ticks = 0u32;
            let mut lost = 0u32;
            let mut tracked = true;
            let mut executed = 0usize;
            loop {
                let joints = parts.arm.lock().await.observe().await?;
                let chunk = policy
                    .act(&PolicyInput {
                        frame: &frame,
                        joints: &joints,
                        mask: &mask,
                        arm: arm_info,
                        executed,
                    })
                    .await?;
                if chunk.actions.is_empty() {
                    if chunk.done_hint {
                        break;
                    }
                    return Err(Error::backend("the policy returned an empty action chunk")
                        .with_operation("VaPolicy::act"));
                }
                let n = chunk.actions.len().min(cfg.execute_horizon as usize);
                executed = n;
                let done = chunk.done_hint && n == chunk.actions.len();
                let mut clamped = false;
                for action in &chunk.actions[..n] {
                    if cancel.is_cancelled() {
                        return Err(Error::new(
                            ErrorKind::Cancelled,
                            "cancelled during execution",
                        ));
                    }
                    hold_while_paused(&parts, &emitter, &step_id, &cancel).await?;
                    let sent = parts.arm.lock().await.send(action).await?;
                    clamped |= sent != *action;
                    ticks += 1;
                    let latest = if lockstep {
                        if ticks.is_multiple_of(cfg.track_every) {
                            let want = if parts.view.receiver_count() > 0 {
                                policy_reads.union(Channels::RGB)
                            } else {
                                policy_reads
                            };
                            Some(perception.step(want).await?)
                        } else {
                            None
                        }
                    } else {
                        perception.latest()
                    };
                    if let Some((f, track)) = latest {
                        frame = f;
                        match track {
                            Track::Visible { mask: m } => {
                                mask = m;
                                lost = 0;
                                tracked = true;
                            }
                            Track::Lost => {
                                lost += 1;
                                tracked = false;
                            }
                        }
                        // Only watchers pay for the view (no receiver: nothing is cloned).
                        if parts.view.receiver_count() > 0 {
                            parts.view.send_replace(Some(super::LiveView {
                                step_id: step_id.clone(),
                                frame: frame.clone(),
                                mask: mask.clone(),
                                tracked,
                            }));
                        }
                        if lost >= cfg.lost_frames {
                            return Ok(Executed { ticks, lost: true });
                        }
                    }
                    if ticks >= cfg.max_ticks {
                        break;
                    }
                }
                emitter.emit(
                    Some(&step_id),
                    EventKind::ChunkExecuted {
                        actions: n,
                        ticks,
                        clamped,
                        tracked,
                    },
                );
                if done || ticks >= cfg.max_ticks {
                    break;
                }
            }
            Ok(Executed { ticks, lost: false })
        });
        tokio::select! {
            r = child.join() => r?,
            _ = outer.cancelled() => Err(Error::new(ErrorKind::Cancelled, "cancelled during execution")),
        }
    }
}
