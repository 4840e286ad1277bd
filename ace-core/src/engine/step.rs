//! One step attempt, the paper's loop for one sub-goal: `Ground → Review → Track → Execute →
//! Verify`. Grounding, the place geometry call and verification are here; the review rounds are
//! in `review.rs`, the control loop (on its narrow `Control` inputs) in `control.rs`, and what a
//! step writes to memory beside its records (appearance crops, masks, overlays) in
//! `artifacts.rs`.

use std::sync::Arc;
use std::time::Instant;

use super::control::{Control, Executed};
use super::{Run, place};
use crate::error::{Error, Result};
use crate::frame::{Channels, Frame};
use crate::mask::{BinaryMask, GoalMask, MaskRole, PixelPoint, Provenance};
use crate::memory::{Placement, Record};
use crate::outcome::Outcome;
use crate::traits::{Candidate, GroundQuery, TargetKind, Track};
use crate::workflow::{ObjectId, ObjectQuery, PlaceSpec, SubGoal};

use super::events::EventKind;

/// Where a repair starts: the object's region now and the place point it should reach.
#[derive(Debug, Clone)]
pub(crate) struct RepairFrom {
    object_region: BinaryMask,
    place_point: PixelPoint,
    object_id: Option<ObjectId>,
    zone: Option<String>,
    /// The tracker's confidence in `object_region` (`None` when it was re-grounded).
    tracked_confidence: Option<f32>,
}

/// What a step attempt measured, beside its outcome.
#[derive(Debug, Default)]
pub(crate) struct Evidence {
    pub(crate) ticks: u32,
    pub(crate) grounding_score: f32,
    pub(crate) repair: Option<RepairFrom>,
    /// Where a succeeded attempt left its object.
    pub(crate) placement: Option<Placement>,
}

pub(super) struct Grounded {
    mask: GoalMask,
    /// The whole place footprint (the mask's place region loses the pixels it shares with the
    /// pick region; verification needs all of it).
    footprint: BinaryMask,
    score: f32,
    object_id: Option<ObjectId>,
    label: String,
    /// The zone the object must end up standing in (`None` when the target is no zone).
    zone: Option<String>,
    /// What the grounding showed, for the review.
    evidence: crate::approve::ReviewEvidence,
}

pub(super) enum Reviewed {
    /// The mask, the footprint, and where a person clicked the object should stand (if they
    /// moved the place target).
    Approved(GoalMask, BinaryMask, Option<PixelPoint>),
    Rejected(String),
}

fn zone_of(spec: &PlaceSpec) -> Option<String> {
    match spec {
        PlaceSpec::Zone { name } => Some(name.clone()),
        _ => None,
    }
}

/// A mask of another size than the frame is a grounder bug (a broken contract), not a perception
/// miss: `Unexpected`, so the engine aborts instead of retrying and replanning around it.
fn check_sizes(frame: &Frame, cands: &[Candidate], what: &str) -> Result<()> {
    for c in cands {
        if c.mask.size() != frame.size() {
            return Err(Error::unexpected(format!(
                "contract violation: the grounder returned a {}×{} mask for {what} on a {}×{} frame",
                c.mask.width(),
                c.mask.height(),
                frame.size().0,
                frame.size().1
            )));
        }
    }
    Ok(())
}

/// The candidate that keeps identity (same object id) if any (see [`identify`]), else the best
/// scored one.
pub(super) fn choose(
    cands: Vec<Candidate>,
    want: Option<&ObjectId>,
    avoid: Option<&ObjectId>,
    known: &Objects,
) -> Option<Candidate> {
    let mut cands: Vec<Candidate> = cands
        .into_iter()
        .filter(|c| c.object_id.is_none() || c.object_id.as_ref() != avoid)
        .filter(|c| !c.mask.is_empty())
        .collect();
    if let Some(id) = want
        && cands.iter().any(|c| c.object_id.as_ref() == Some(id))
    {
        return identify(cands, id, known);
    }
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    cands.into_iter().next()
}

/// The task's objects by id, as memory last saw them.
pub(super) type Objects = std::collections::BTreeMap<ObjectId, crate::memory::ObjectRecord>;

/// Of the candidates the grounder names `id`, the one memory says is it. Appearance alone can
/// name two objects alike (a 9 upside down is a 6 to any camera), and memory knows where each
/// object of the task was last seen: a candidate where `id` was last seen is it; one that lies
/// where another object was last seen, and not where `id` was, is that other object and never
/// `id`; otherwise the grounder's order (best first) stands. `None` when no candidate is left.
pub(super) fn identify(cands: Vec<Candidate>, id: &ObjectId, known: &Objects) -> Option<Candidate> {
    let named: Vec<Candidate> = cands
        .into_iter()
        .filter(|c| c.object_id.as_ref() == Some(id) && !c.mask.is_empty())
        .collect();
    let last_seen = |oid: &ObjectId, c: &Candidate| {
        known
            .get(oid)
            .and_then(|o| o.last_mask.as_ref())
            .filter(|m| m.size() == c.mask.size())
            .is_some_and(|m| c.mask.iou(m).unwrap_or(0.0) >= SAME_PLACE_IOU)
    };
    if let Some(i) = named.iter().position(|c| last_seen(id, c)) {
        return named.into_iter().nth(i);
    }
    named.into_iter().find(|c| {
        !known
            .iter()
            .any(|(other, o)| other != id && !o.is_zone() && last_seen(other, c))
    })
}

/// A candidate overlapping where an object was last seen by this much is in its place.
pub(super) const SAME_PLACE_IOU: f32 = 0.3;

pub(super) fn query(q: &ObjectQuery, target: TargetKind) -> GroundQuery {
    GroundQuery {
        text: q.text.clone(),
        target,
        points: q.points.clone(),
        object_id: q.object_id.clone(),
    }
}

impl Run {
    pub(super) async fn run_step(
        &mut self,
        goal: &SubGoal,
        attempt: u32,
        repair: Option<RepairFrom>,
    ) -> Result<(Outcome, Evidence)> {
        let mut ev = Evidence::default();

        // Ground.
        let t = Instant::now();
        let frame = self.perception.capture().await?;
        let repaired = repair.is_some();
        let grounded = match repair {
            Some(mut r) => {
                // A zone step re-grounds its zone and aims again from where the object is now
                // (its standing offset changes with where it lies): a stale place point from a
                // mis-grounded zone would be missed the same way on every repair. Other steps
                // keep their target, the paper's repair.
                if r.zone.is_some()
                    && let Ok(p) = self
                        .place_point(&goal.place, &frame, &r.object_region, r.object_id.as_ref())
                        .await
                {
                    r.place_point = p.0;
                }
                Grounded {
                    footprint: r.object_region.moved_to(r.place_point)?,
                    mask: GoalMask::compose(&r.object_region, r.place_point)?.with_meta(
                        Provenance::Repair,
                        1.0,
                        frame.sequence,
                    ),
                    score: 1.0,
                    object_id: r.object_id.or_else(|| goal.pick.object_id.clone()),
                    label: goal.pick.text.clone(),
                    zone: r.zone,
                    evidence: super::evidence::of_repair(goal, r.tracked_confidence, &self.mem),
                }
            }
            None => match self.ground(goal, &frame).await? {
                Some(g) => g,
                None => {
                    self.add_stage("ground", t);
                    return Ok((Outcome::TargetLost, ev));
                }
            },
        };
        ev.grounding_score = grounded.score;
        let mut object_id = grounded.object_id.clone();
        let mut zone = grounded.zone.clone();
        self.commit(Record::MaskSet {
            step_id: goal.id.clone(),
            mask: grounded.mask.clone(),
        })
        .await?;
        self.remember_object(
            grounded.mask.pick(),
            grounded.object_id.as_ref(),
            &grounded.label,
            &frame,
        )
        .await?;
        let artifact = self
            .save_mask(
                &goal.id,
                attempt,
                "ground",
                &grounded.mask,
                &frame,
                &format!("{} (score {:.2})", goal.describe(), grounded.score),
            )
            .await?;
        self.add_stage("ground", t);
        self.emit(
            Some(&goal.id),
            EventKind::Grounded {
                pick_score: grounded.score,
                pick_area: grounded.mask.area(MaskRole::Pick),
                place_area: grounded.mask.area(MaskRole::Place),
                repaired,
                artifact,
            },
        );

        // Review: nothing moves before the verdict.
        let t = Instant::now();
        let reviewed = self
            .review(
                goal,
                grounded.mask,
                grounded.footprint,
                frame.clone(),
                (attempt, &grounded.evidence),
                &mut object_id,
            )
            .await?;
        self.add_stage("review", t);
        let (mask, footprint) = match reviewed {
            Reviewed::Approved(m, f, clicked) => {
                // A click inside the step's zone refines where in it the object goes: the step is
                // still verified by standing in the zone (dropping that check accepted objects
                // set down beside the zone the click aimed at). A click outside it is the
                // person's own choice of place, judged by overlap with the new footprint.
                if let (Some(c), Some(name)) = (clicked, zone.as_deref())
                    && !self.point_in_zone(name, &frame, c).await?
                {
                    zone = None;
                }
                (m, f)
            }
            Reviewed::Rejected(feedback) => return Ok((Outcome::Rejected { feedback }, ev)),
        };

        // Track.
        let t = Instant::now();
        let lockstep = self.lockstep();
        self.perception
            .start(frame.clone(), mask.clone(), !lockstep)
            .await?;
        self.commit(Record::Tracking { on: true }).await?;
        self.emit(
            Some(&goal.id),
            EventKind::TrackingStarted {
                object_id: object_id.clone(),
                pick_centroid: mask.centroid(MaskRole::Pick),
                // The whole footprint: the mask hides the part that overlaps the pick region.
                place_centroid: footprint.centroid(),
            },
        );
        self.add_stage("track", t);

        // Execute.
        let t = Instant::now();
        let executed = self.execute(&goal.id, frame, mask.clone(), lockstep).await;
        if !lockstep {
            let _ = self.perception.halt().await;
        }
        let executed = executed?;
        self.add_stage("execute", t);
        ev.ticks = executed.ticks;
        self.ticks += executed.ticks as u64;

        // Verify.
        let t = Instant::now();
        let (outcome, region, tracked_confidence) = if executed.lost {
            (Outcome::TargetLost, None, None)
        } else {
            self.verify(
                goal,
                attempt,
                &mask,
                &footprint,
                object_id.as_ref(),
                zone.as_deref(),
            )
            .await?
        };
        self.commit(Record::Tracking { on: false }).await?;
        self.add_stage("verify", t);
        if let (Outcome::Succeeded { .. }, Some(region)) = (&outcome, &region) {
            ev.placement = Some(Placement {
                object_id: object_id.clone(),
                region: region.clone(),
                zone: zone.clone(),
            });
        }
        if matches!(outcome, Outcome::Misplaced { .. } | Outcome::Dropped)
            && let (Some(region), Some(place_point)) = (region, footprint.centroid())
        {
            ev.repair = Some(RepairFrom {
                object_region: region,
                place_point,
                object_id,
                zone,
                tracked_confidence,
            });
        }
        Ok((outcome, ev))
    }

    pub(super) async fn segment(&self, frame: &Frame, q: GroundQuery) -> Result<Vec<Candidate>> {
        let cands = self.parts.grounder.segment(frame, &q).await?;
        check_sizes(frame, &cands, &q.text)?;
        Ok(cands)
    }

    async fn ground(&mut self, goal: &SubGoal, frame: &Arc<Frame>) -> Result<Option<Grounded>> {
        let cands = self
            .segment(frame, query(&goal.pick, TargetKind::Object))
            .await?;
        let scores: Vec<f32> = cands.iter().map(|c| c.score).collect();
        let Some(pick) = choose(cands, goal.pick.object_id.as_ref(), None, &self.mem.objects)
        else {
            return Ok(None);
        };
        let evidence = super::evidence::of_grounding(goal, &scores, &pick, &self.mem);
        let (place_point, zone_mask) = self
            .place_point(&goal.place, frame, &pick.mask, pick.object_id.as_ref())
            .await?;
        let mut evidence = evidence;
        evidence.zone_iou = match (&goal.place, zone_mask) {
            (PlaceSpec::Zone { name }, Some(m)) => super::evidence::zone_iou(name, &m, &self.mem),
            _ => None,
        };
        let mask = GoalMask::compose(&pick.mask, place_point)?.with_meta(
            Provenance::Grounder,
            pick.score,
            frame.sequence,
        );
        Ok(Some(Grounded {
            footprint: pick.mask.moved_to(place_point)?,
            mask,
            score: pick.score,
            object_id: pick.object_id.or_else(|| goal.pick.object_id.clone()),
            label: pick.label,
            zone: zone_of(&goal.place),
            evidence,
        }))
    }

    /// Where the object should go, and for a zone the zone's region as grounded now.
    async fn place_point(
        &self,
        spec: &PlaceSpec,
        frame: &Frame,
        pick: &BinaryMask,
        pick_id: Option<&ObjectId>,
    ) -> Result<(PixelPoint, Option<BinaryMask>)> {
        let not_found = |what: &str| {
            Error::perception(format!("place target `{what}` not found in the frame")).temporary()
        };
        match spec {
            PlaceSpec::Onto { target } => {
                let cands = self
                    .segment(frame, query(target, TargetKind::Object))
                    .await?;
                let c = choose(cands, target.object_id.as_ref(), pick_id, &self.mem.objects)
                    .ok_or_else(|| not_found(&target.text))?;
                Ok((
                    c.mask.centroid().ok_or_else(|| not_found(&target.text))?,
                    None,
                ))
            }
            PlaceSpec::Zone { name } => {
                let q = GroundQuery {
                    text: name.clone(),
                    target: TargetKind::Zone,
                    ..Default::default()
                };
                let zone = choose(self.segment(frame, q).await?, None, None, &self.mem.objects)
                    .ok_or_else(|| not_found(name))?;
                let occupied: Vec<BinaryMask> = self
                    .mem
                    .objects
                    .values()
                    .filter(|o| Some(&o.id) != pick_id)
                    .filter(|o| !o.is_zone())
                    .filter_map(|o| o.last_mask.clone())
                    .filter(|m| m.size() == pick.size())
                    .collect();
                // `None` only for an empty pick region, which the search refuses.
                let offset = place::standing_offset_of(pick, frame, self.parts.config.upright())
                    .unwrap_or(PixelPoint::new(0.0, 0.0));
                let at = place::free_spot_in_zone(&zone.mask, pick, offset, &occupied)?;
                Ok((at, Some(zone.mask)))
            }
            PlaceSpec::Relative {
                anchor,
                relation,
                gap,
            } => {
                let cands = self
                    .segment(frame, query(anchor, TargetKind::Object))
                    .await?;
                let a = choose(cands, anchor.object_id.as_ref(), pick_id, &self.mem.objects)
                    .ok_or_else(|| not_found(&anchor.text))?;
                Ok((place::relative_point(&a.mask, pick, *relation, *gap)?, None))
            }
            PlaceSpec::Point { at } => {
                let (w, h) = frame.size();
                if at.x < 0.0 || at.y < 0.0 || at.x >= w as f32 || at.y >= h as f32 {
                    return Err(Error::perception(format!(
                        "place point ({}, {}) lies outside the {w}×{h} frame",
                        at.x, at.y
                    )));
                }
                Ok((*at, None))
            }
        }
    }

    /// Control, on the narrow [`Control`] inputs.
    async fn execute(
        &mut self,
        step_id: &str,
        frame: Arc<Frame>,
        mask: GoalMask,
        lockstep: bool,
    ) -> Result<Executed> {
        Control {
            parts: self.parts.clone(),
            perception: self.perception.clone(),
            emitter: self.emitter(),
            cancel: self.cancel.clone(),
        }
        .execute(step_id, frame, mask, lockstep)
        .await
    }

    /// Verification: where is the object now? In its zone (zone steps), or over the place
    /// region (mask overlap, other steps).
    async fn verify(
        &mut self,
        goal: &SubGoal,
        attempt: u32,
        approved: &GoalMask,
        footprint: &BinaryMask,
        object_id: Option<&ObjectId>,
        zone: Option<&str>,
    ) -> Result<(Outcome, Option<BinaryMask>, Option<f32>)> {
        // Every image: the grounder may look again, and the frame is journaled.
        let (frame, track) = self.perception.step(Channels::ALL).await?;
        let tracked_confidence = match &track {
            Track::Visible { mask } => Some(mask.confidence),
            Track::Lost => None,
        };
        let region = match track {
            Track::Visible { mask } => Some(mask.pick()),
            Track::Lost => {
                let cands = self
                    .segment(&frame, query(&goal.pick, TargetKind::Object))
                    .await?;
                let found = match object_id {
                    // Identity matters here: another object that fits the text is not ours.
                    Some(id) => identify(cands, id, &self.mem.objects),
                    None => choose(cands, None, None, &self.mem.objects),
                };
                found.map(|c| c.mask)
            }
        };
        let Some(region) = region.filter(|r| !r.is_empty()) else {
            self.emit(
                Some(&goal.id),
                EventKind::Verified {
                    outcome: Outcome::TargetLost,
                    place_iou: 0.0,
                    pick_iou: 0.0,
                },
            );
            return Ok((Outcome::TargetLost, None, None));
        };
        let cfg = &self.parts.config;
        let place_iou = footprint.iou(&region)?;
        let pick_iou = approved.iou(MaskRole::Pick, &region)?;
        // A zone step asked for the object to stand in the zone, and that is what is checked:
        // overlap with the footprint is not enough at a zone's edge, and not needed inside it
        // (the object's image changes shape across the table, and it may turn as it is set
        // down). Other steps are judged by overlap with the footprint they were given.
        let stands = self.in_zone(zone, &frame, &region).await?;
        let outcome = if stands == Some(true) || stands.is_none() && place_iou >= cfg.place_iou {
            Outcome::Succeeded { iou: place_iou }
        } else if stands == Some(false) && place_iou >= cfg.place_iou {
            Outcome::Misplaced { iou: place_iou }
        } else if pick_iou >= cfg.stay_iou {
            Outcome::GraspMissed
        } else if place_iou > 0.0 {
            Outcome::Misplaced { iou: place_iou }
        } else {
            Outcome::Dropped
        };
        if let Some(id) = object_id
            && let Some(mut object) = self.mem.objects.get(id).cloned()
        {
            object.position = region.centroid();
            object.last_mask = Some(region.clone());
            self.commit(Record::ObjectUpserted { object }).await?;
        }
        if self.parts.config.save_frames
            && let Ok(after) = GoalMask::from_regions(&region, &approved.place())
        {
            self.save_mask(
                &goal.id,
                attempt,
                "verify",
                &after,
                &frame,
                &format!(
                    "{}: {}, overlap {place_iou:.2}",
                    goal.describe(),
                    outcome.name()
                ),
            )
            .await?;
        }
        self.emit(
            Some(&goal.id),
            EventKind::Verified {
                outcome: outcome.clone(),
                place_iou,
                pick_iou,
            },
        );
        Ok((outcome, Some(region), tracked_confidence))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mask::BBox;
    use crate::memory::ObjectRecord;

    fn square(x: u32) -> BinaryMask {
        BinaryMask::rect(
            100,
            40,
            BBox {
                x0: x,
                y0: 10,
                x1: x + 10,
                y1: 20,
            },
        )
    }

    fn known(at: &[(&str, u32)]) -> Objects {
        at.iter()
            .map(|(id, x)| {
                let id = ObjectId::from(*id);
                let o = ObjectRecord {
                    id: id.clone(),
                    last_mask: Some(square(*x)),
                    ..Default::default()
                };
                (id, o)
            })
            .collect()
    }

    #[test]
    fn memory_decides_between_two_objects_that_read_alike() {
        let six = ObjectId::from("cube_6");
        // The grounder reads a "6" at x = 10 (p 0.4) and at x = 60 (p 0.8): the 9 upside down.
        let cands = || {
            vec![
                Candidate::new(square(60), 0.8, "6 cube").with_object_id("cube_6"),
                Candidate::new(square(10), 0.4, "6 cube").with_object_id("cube_6"),
            ]
        };
        let mem = known(&[("cube_6", 10), ("cube_9", 60)]);
        let c = identify(cands(), &six, &mem).unwrap();
        assert_eq!(c.mask, square(10), "where the 6 was last seen");
        // Only the one where the 9 was last seen: not the 6.
        let only_nine = vec![cands().remove(0)];
        assert!(identify(only_nine, &six, &mem).is_none());
        // Without memory of either, the grounder's order stands.
        let c = identify(cands(), &six, &Objects::new()).unwrap();
        assert_eq!(c.mask, square(60));
    }
}
