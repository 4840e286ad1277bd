//! Review: the proposed mask shown to the approver (a person, or a stand-in) until it is
//! approved, corrected (a drawn mask or clicked points, re-grounded) or rejected, within
//! `max_review_rounds`. Nothing moves before an approval.

use std::sync::Arc;

use super::events::EventKind;
use super::step::{Reviewed, choose};
use super::{Run, spawn_child};
use crate::approve::ReviewEvidence;
use crate::error::{Error, ErrorKind, Result};
use crate::frame::Frame;
use crate::mask::{BinaryMask, GoalMask, PixelPoint, Provenance};
use crate::memory::ObjectKind;
use crate::memory::Record;
use crate::traits::{Correction, GroundQuery, Mark, Proposal, TargetKind, Verdict};
use crate::workflow::{ObjectId, SubGoal};

impl Run {
    pub(super) async fn review(
        &mut self,
        goal: &SubGoal,
        mut mask: GoalMask,
        mut footprint: BinaryMask,
        frame: Arc<Frame>,
        (attempt, grounding): (u32, &ReviewEvidence),
        object_id: &mut Option<ObjectId>,
    ) -> Result<Reviewed> {
        // The step as the person has made it: a click on another object edits what it picks.
        let mut shown = goal.clone();
        let mut clicked_place = None;
        // Points the person said are not the object to pick, over every round of this review.
        let mut excluded: Vec<PixelPoint> = Vec::new();
        for round in 1..=self.parts.config.max_review_rounds {
            self.emit(Some(&goal.id), EventKind::ReviewRequested { round });
            let proposal = Proposal {
                step: shown.clone(),
                mask: mask.clone(),
                frame: frame.clone(),
                attempt,
                round,
                marks: self.marks(),
                evidence: super::evidence::for_round(
                    grounding, goal, &mask, &footprint, attempt, round, &self.mem,
                ),
            };
            let evidence = proposal.evidence.clone();
            let approver = self.parts.approver.clone();
            let child = spawn_child(async move { approver.review_audited(&proposal).await });
            let (verdict, audit) = tokio::select! {
                v = child.join() => v??,
                _ = self.cancel.cancelled() => {
                    return Err(Error::new(ErrorKind::Cancelled, "cancelled during review"));
                }
            };
            let (name, feedback) = match &verdict {
                Verdict::Approve => ("approve", None),
                Verdict::Correct(_) => ("correct", None),
                Verdict::Reject { feedback } => ("reject", Some(feedback.clone())),
                Verdict::Abort { reason } => ("abort", Some(reason.clone())),
            };
            self.reviews += 1;
            if audit
                .as_ref()
                .map_or(self.parts.approver.is_human(), |a| a.asked)
            {
                self.reviews_asked += 1;
            }
            self.commit(Record::Reviewed {
                step_id: goal.id.clone(),
                attempt,
                round,
                verdict: name.into(),
                evidence,
                audit: audit.clone(),
            })
            .await?;
            self.emit(
                Some(&goal.id),
                EventKind::Reviewed {
                    verdict: name.into(),
                    feedback,
                    audit,
                },
            );
            match verdict {
                Verdict::Approve => {
                    self.approvals += 1;
                    return Ok(Reviewed::Approved(mask, footprint, clicked_place));
                }
                Verdict::Reject { feedback } => {
                    self.rejections += 1;
                    return Ok(Reviewed::Rejected(feedback));
                }
                Verdict::Abort { reason } => {
                    return Err(Error::new(
                        ErrorKind::Cancelled,
                        format!("aborted by the reviewer: {reason}"),
                    ));
                }
                Verdict::Correct(Correction::Mask(m)) => {
                    self.corrections += 1;
                    if m.size() != frame.size() {
                        tracing::warn!(
                            "corrected mask is {}×{}, the frame {}×{}; asking again",
                            m.width(),
                            m.height(),
                            frame.size().0,
                            frame.size().1
                        );
                        continue;
                    }
                    let m = m.with_meta(Provenance::HumanEdit, 1.0, frame.sequence);
                    self.commit(Record::MaskSet {
                        step_id: goal.id.clone(),
                        mask: m.clone(),
                    })
                    .await?;
                    // A mask the human drew is their approval.
                    self.approvals += 1;
                    let drawn = m.place();
                    let at = drawn.centroid();
                    return Ok(Reviewed::Approved(m, drawn, at));
                }
                Verdict::Correct(Correction::Exclude { points }) => {
                    self.corrections += 1;
                    excluded.extend(points);
                    let q = GroundQuery {
                        text: goal.pick.text.clone(),
                        target: TargetKind::Object,
                        points: Vec::new(),
                        object_id: None,
                    };
                    let under = |m: &BinaryMask| {
                        excluded
                            .iter()
                            .any(|p| m.get(p.x.max(0.0) as u32, p.y.max(0.0) as u32))
                    };
                    let current = mask.pick();
                    let cands: Vec<_> = self
                        .segment(&frame, q)
                        .await?
                        .into_iter()
                        .filter(|c| !under(&c.mask))
                        // The object now proposed, if the person said no to it.
                        .filter(|c| !(under(&current) && c.mask.iou(&current).unwrap_or(0.0) > 0.5))
                        .collect();
                    let Some(c) = choose(cands, None, None, &self.mem.objects) else {
                        tracing::warn!(
                            "no other object matches \"{}\" after the negative clicks; showing the mask again",
                            goal.pick.text
                        );
                        continue;
                    };
                    *object_id = c.object_id.clone();
                    self.follow_choice(&mut shown, object_id.as_ref(), &c.label)
                        .await?;
                    let target = footprint.centroid().ok_or_else(|| {
                        Error::perception("the corrected mask has no place region")
                    })?;
                    (mask, footprint) = self
                        .recompose(goal, attempt, round, &frame, &c.mask, target)
                        .await?;
                }
                Verdict::Correct(Correction::Points { pick, place }) => {
                    self.corrections += 1;
                    let pick_region = match pick {
                        Some(p) => {
                            let q = GroundQuery {
                                text: goal.pick.text.clone(),
                                target: TargetKind::Object,
                                points: vec![p],
                                object_id: None,
                            };
                            let cands = self.segment(&frame, q).await?;
                            let hit = cands
                                .iter()
                                .position(|c| c.mask.get(p.x as u32, p.y as u32));
                            let chosen = match hit {
                                Some(i) => Some(cands[i].clone()),
                                None => choose(cands, None, None, &self.mem.objects),
                            };
                            match chosen {
                                // The click names the object: its identity replaces the old one.
                                Some(c) => {
                                    *object_id = c.object_id.clone().or(object_id.take());
                                    self.follow_choice(&mut shown, object_id.as_ref(), &c.label)
                                        .await?;
                                    c.mask
                                }
                                None => mask.pick(),
                            }
                        }
                        None => mask.pick(),
                    };
                    // A clicked place is where the object should stand: the footprint's
                    // centroid goes there less the object's standing offset, the model
                    // placement and verification share (`place::standing_point`).
                    clicked_place = place.or(clicked_place);
                    let clicked = place.map(|c| {
                        let o = super::place::standing_offset_of(
                            &pick_region,
                            &frame,
                            self.parts.config.upright(),
                        )
                        .unwrap_or(PixelPoint::new(0.0, 0.0));
                        PixelPoint::new(c.x - o.x, c.y - o.y)
                    });
                    let target = clicked.or_else(|| footprint.centroid()).ok_or_else(|| {
                        Error::perception("the corrected mask has no place region")
                    })?;
                    (mask, footprint) = self
                        .recompose(goal, attempt, round, &frame, &pick_region, target)
                        .await?;
                }
            }
        }
        Ok(Reviewed::Rejected(format!(
            "no agreement on the mask after {} review rounds",
            self.parts.config.max_review_rounds
        )))
    }

    /// A corrected mask: `pick` with its footprint moved to `target`, the person's edit,
    /// journaled and saved as review round `round`'s picture. Returns the mask and footprint.
    async fn recompose(
        &mut self,
        goal: &SubGoal,
        attempt: u32,
        round: u32,
        frame: &Frame,
        pick: &BinaryMask,
        target: PixelPoint,
    ) -> Result<(GoalMask, BinaryMask)> {
        let footprint = pick.moved_to(target)?;
        let mask =
            GoalMask::compose(pick, target)?.with_meta(Provenance::HumanEdit, 1.0, frame.sequence);
        self.commit(Record::MaskSet {
            step_id: goal.id.clone(),
            mask: mask.clone(),
        })
        .await?;
        self.save_mask(
            &goal.id,
            attempt,
            &format!("corrected-r{round}"),
            &mask,
            frame,
            &goal.describe(),
        )
        .await?;
        Ok((mask, footprint))
    }

    /// The objects memory has seen, then the zones it has located, each in id order, numbered
    /// for the review picture.
    fn marks(&self) -> Vec<Mark> {
        let of = |kind: ObjectKind| {
            self.mem
                .objects
                .values()
                .filter(move |o| o.kind == kind)
                .filter_map(|o| o.position.map(|at| (o, at)))
        };
        of(ObjectKind::Object)
            .chain(of(ObjectKind::Zone))
            .enumerate()
            .map(|(i, (o, at))| Mark {
                number: i + 1,
                object_id: o.id.clone(),
                name: o.name.clone(),
                at,
                zone: o.kind == ObjectKind::Zone,
            })
            .collect()
    }

    /// After a correction chose object `chosen` (its grounder label `label`): when that is
    /// another object than the step names, the step is edited to name it (journaled, so the
    /// workflow, retries and the planner follow the person's choice) and `shown` with it.
    async fn follow_choice(
        &mut self,
        shown: &mut SubGoal,
        chosen: Option<&ObjectId>,
        label: &str,
    ) -> Result<()> {
        let Some(id) = chosen else {
            return Ok(());
        };
        if shown.pick.object_id.as_ref() == Some(id) {
            return Ok(());
        }
        let name = self
            .mem
            .objects
            .get(id)
            .map(|o| o.name.clone())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| label.to_string());
        let text = if name.starts_with("the ") {
            name
        } else {
            format!("the {name}")
        };
        shown.pick = crate::workflow::ObjectQuery::object(id.clone(), text);
        self.commit(Record::StepEdited {
            step_id: shown.id.clone(),
            goal: shown.clone(),
        })
        .await
    }
}
