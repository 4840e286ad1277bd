//! One step attempt: `Ground → Review → Track → Execute → Verify`.

use std::sync::Arc;
use std::time::Instant;

use super::{Run, place, spawn_child};
use crate::error::{Error, ErrorKind, Result};
use crate::frame::Frame;
use crate::mask::{BinaryMask, GoalMask, MaskRole, PixelPoint, Provenance};
use crate::memory::{AppearanceRef, ObjectRecord, Placement, Record};
use crate::outcome::Outcome;
use crate::traits::{
    Candidate, Correction, GroundQuery, PolicyInput, Proposal, TargetKind, Track, Verdict,
};
use crate::workflow::{ObjectId, ObjectQuery, PlaceSpec, SubGoal};

use super::events::EventKind;

/// Where a repair starts: the object's region now and the place point it should reach.
#[derive(Debug, Clone)]
pub(crate) struct RepairFrom {
    object_region: BinaryMask,
    place_point: PixelPoint,
    object_id: Option<ObjectId>,
    zone: Option<String>,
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

struct Grounded {
    mask: GoalMask,
    /// The whole place footprint (the mask's place region loses the pixels it shares with the
    /// pick region; verification needs all of it).
    footprint: BinaryMask,
    score: f32,
    object_id: Option<ObjectId>,
    label: String,
    /// The zone the object must end up standing in (`None` when the target is no zone, or a
    /// person chose the place).
    zone: Option<String>,
}

enum Reviewed {
    /// The mask, the footprint, and whether the person moved the place target.
    Approved(GoalMask, BinaryMask, bool),
    Rejected(String),
}

fn zone_of(spec: &PlaceSpec) -> Option<String> {
    match spec {
        PlaceSpec::Zone { name } => Some(name.clone()),
        _ => None,
    }
}

struct Executed {
    ticks: u32,
    lost: bool,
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

/// The candidate that keeps identity (same object id) if any, else the best scored one.
pub(super) fn choose(
    cands: Vec<Candidate>,
    want: Option<&ObjectId>,
    avoid: Option<&ObjectId>,
) -> Option<Candidate> {
    let mut cands: Vec<Candidate> = cands
        .into_iter()
        .filter(|c| c.object_id.is_none() || c.object_id.as_ref() != avoid)
        .filter(|c| !c.mask.is_empty())
        .collect();
    if let Some(id) = want
        && let Some(i) = cands.iter().position(|c| c.object_id.as_ref() == Some(id))
    {
        return Some(cands.swap_remove(i));
    }
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    cands.into_iter().next()
}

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
            Some(r) => Grounded {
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
            },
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
        self.remember_object(&grounded, &frame).await?;
        let artifact = self
            .save_mask(&goal.id, attempt, "ground", &grounded.mask, &frame)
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
                attempt,
                &mut object_id,
            )
            .await?;
        self.add_stage("review", t);
        let (mask, footprint) = match reviewed {
            Reviewed::Approved(m, f, place_edited) => {
                if place_edited {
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
        let (outcome, region) = if executed.lost {
            (Outcome::TargetLost, None)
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
        let Some(pick) = choose(cands, goal.pick.object_id.as_ref(), None) else {
            return Ok(None);
        };
        let place_point = self
            .place_point(&goal.place, frame, &pick.mask, pick.object_id.as_ref())
            .await?;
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
        }))
    }

    async fn place_point(
        &self,
        spec: &PlaceSpec,
        frame: &Frame,
        pick: &BinaryMask,
        pick_id: Option<&ObjectId>,
    ) -> Result<PixelPoint> {
        let not_found = |what: &str| {
            Error::perception(format!("place target `{what}` not found in the frame")).temporary()
        };
        match spec {
            PlaceSpec::Onto { target } => {
                let cands = self
                    .segment(frame, query(target, TargetKind::Object))
                    .await?;
                let c = choose(cands, target.object_id.as_ref(), pick_id)
                    .ok_or_else(|| not_found(&target.text))?;
                c.mask.centroid().ok_or_else(|| not_found(&target.text))
            }
            PlaceSpec::Zone { name } => {
                let q = GroundQuery {
                    text: name.clone(),
                    target: TargetKind::Zone,
                    ..Default::default()
                };
                let zone = choose(self.segment(frame, q).await?, None, None)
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
                let offset =
                    place::standing_offset(pick, frame).unwrap_or(PixelPoint::new(0.0, 0.0));
                place::free_spot_in_zone(&zone.mask, pick, offset, &occupied)
            }
            PlaceSpec::Relative {
                anchor,
                relation,
                gap,
            } => {
                let cands = self
                    .segment(frame, query(anchor, TargetKind::Object))
                    .await?;
                let a = choose(cands, anchor.object_id.as_ref(), pick_id)
                    .ok_or_else(|| not_found(&anchor.text))?;
                place::relative_point(&a.mask, pick, *relation, *gap)
            }
            PlaceSpec::Point { at } => {
                let (w, h) = frame.size();
                if at.x < 0.0 || at.y < 0.0 || at.x >= w as f32 || at.y >= h as f32 {
                    return Err(Error::perception(format!(
                        "place point ({}, {}) lies outside the {w}×{h} frame",
                        at.x, at.y
                    )));
                }
                Ok(*at)
            }
        }
    }

    /// Keeps the pick object's identity, region and an appearance reference in task memory.
    async fn remember_object(&mut self, g: &Grounded, frame: &Frame) -> Result<()> {
        let region = g.mask.pick();
        let id = g
            .object_id
            .clone()
            .unwrap_or_else(|| g.label.trim().to_lowercase().replace(' ', "_"));
        let mut object = self.mem.objects.get(&id).cloned().unwrap_or(ObjectRecord {
            id: id.clone(),
            name: g.label.clone(),
            ..Default::default()
        });
        object.position = region.centroid();
        object.last_mask = Some(region.clone());
        self.commit(Record::ObjectUpserted { object }).await?;
        let mean_rgb = mean_colour(frame, &region);
        let artifact = match region.bbox() {
            Some(b) => {
                let crop = image::imageops::crop_imm(&frame.rgb, b.x0, b.y0, b.width(), b.height())
                    .to_image();
                let png = encode_png(&crop)?;
                let name = format!("appearance/{id}-{}.png", frame.sequence);
                self.parts
                    .store
                    .put_artifact(&self.task, &name, &png)
                    .await?
            }
            None => None,
        };
        self.commit(Record::AppearanceStored {
            appearance: AppearanceRef {
                object_id: id,
                frame_id: frame.sequence,
                artifact,
                mean_rgb,
            },
        })
        .await
    }

    async fn save_mask(
        &self,
        step: &str,
        attempt: u32,
        tag: &str,
        mask: &GoalMask,
        frame: &Frame,
    ) -> Result<Option<String>> {
        let store = &self.parts.store;
        let base = format!("{step}-a{attempt}-{tag}");
        let path = store
            .put_artifact(&self.task, &format!("masks/{base}.png"), &mask.to_png()?)
            .await?;
        if self.parts.config.save_frames {
            let overlay = mask.overlay(&frame.rgb)?;
            store
                .put_artifact(
                    &self.task,
                    &format!("overlays/{base}.png"),
                    &encode_png(&overlay)?,
                )
                .await?;
        }
        Ok(path)
    }

    async fn review(
        &mut self,
        goal: &SubGoal,
        mut mask: GoalMask,
        mut footprint: BinaryMask,
        frame: Arc<Frame>,
        attempt: u32,
        object_id: &mut Option<ObjectId>,
    ) -> Result<Reviewed> {
        let mut place_edited = false;
        for round in 1..=self.parts.config.max_review_rounds {
            self.emit(Some(&goal.id), EventKind::ReviewRequested { round });
            let proposal = Proposal {
                step: goal.clone(),
                mask: mask.clone(),
                frame: frame.clone(),
                attempt,
                round,
            };
            let approver = self.parts.approver.clone();
            let child = spawn_child(async move { approver.review(&proposal).await });
            let verdict = tokio::select! {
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
            self.emit(
                Some(&goal.id),
                EventKind::Reviewed {
                    verdict: name.into(),
                    feedback,
                },
            );
            match verdict {
                Verdict::Approve => {
                    self.approvals += 1;
                    return Ok(Reviewed::Approved(mask, footprint, place_edited));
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
                    return Ok(Reviewed::Approved(m, drawn, true));
                }
                Verdict::Correct(Correction::Points { pick, place }) => {
                    self.corrections += 1;
                    place_edited |= place.is_some();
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
                                None => choose(cands, None, None),
                            };
                            match chosen {
                                // The click names the object: its identity replaces the old one.
                                Some(c) => {
                                    *object_id = c.object_id.clone().or(object_id.take());
                                    c.mask
                                }
                                None => mask.pick(),
                            }
                        }
                        None => mask.pick(),
                    };
                    let target = place.or_else(|| footprint.centroid()).ok_or_else(|| {
                        Error::perception("the corrected mask has no place region")
                    })?;
                    footprint = pick_region.moved_to(target)?;
                    mask = GoalMask::compose(&pick_region, target)?.with_meta(
                        Provenance::HumanEdit,
                        1.0,
                        frame.sequence,
                    );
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
                        &frame,
                    )
                    .await?;
                }
            }
        }
        Ok(Reviewed::Rejected(format!(
            "no agreement on the mask after {} review rounds",
            self.parts.config.max_review_rounds
        )))
    }

    /// Control: the policy's chunks, receding horizon, on their own task.
    async fn execute(
        &mut self,
        step_id: &str,
        frame: Arc<Frame>,
        mask: GoalMask,
        lockstep: bool,
    ) -> Result<Executed> {
        let parts = self.parts.clone();
        let perception = self.perception.clone();
        let emitter = self.emitter();
        let step_id = step_id.to_string();
        let cancel = self.cancel.clone();
        let child = spawn_child(async move {
            let cfg = &parts.config;
            let arm_info = &parts.arm_info;
            let mut policy = parts.policy.lock().await;
            policy.reset().await?;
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
                    let sent = parts.arm.lock().await.send(action).await?;
                    clamped |= sent != *action;
                    ticks += 1;
                    let latest = if lockstep {
                        if ticks.is_multiple_of(cfg.track_every) {
                            Some(perception.step().await?)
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
                                if lost >= cfg.lost_frames {
                                    return Ok(Executed { ticks, lost: true });
                                }
                            }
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
            _ = self.cancel.cancelled() => Err(Error::new(ErrorKind::Cancelled, "cancelled during execution")),
        }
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
    ) -> Result<(Outcome, Option<BinaryMask>)> {
        let (frame, track) = self.perception.step().await?;
        let region = match track {
            Track::Visible { mask } => Some(mask.pick()),
            Track::Lost => {
                let cands = self
                    .segment(&frame, query(&goal.pick, TargetKind::Object))
                    .await?;
                let found = match object_id {
                    // Identity matters here: another object that fits the text is not ours.
                    Some(id) => cands.into_iter().find(|c| c.object_id.as_ref() == Some(id)),
                    None => choose(cands, None, None),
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
            return Ok((Outcome::TargetLost, None));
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
            self.save_mask(&goal.id, attempt, "verify", &after, &frame)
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
        Ok((outcome, Some(region)))
    }
}

fn mean_colour(frame: &Frame, region: &BinaryMask) -> [u8; 3] {
    let mut sum = [0u64; 3];
    let mut n = 0u64;
    if region.size() == frame.size() {
        for (x, y, px) in frame.rgb.enumerate_pixels() {
            if region.get(x, y) {
                for (s, &v) in sum.iter_mut().zip(&px.0) {
                    *s += v as u64;
                }
                n += 1;
            }
        }
    }
    if n == 0 {
        return [0; 3];
    }
    [(sum[0] / n) as u8, (sum[1] / n) as u8, (sum[2] / n) as u8]
}

pub(crate) fn encode_png(img: &image::RgbImage) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| Error::backend("PNG encoding failed").with_source(e))?;
    Ok(out)
}
