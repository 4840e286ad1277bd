//! `[approval] kind = "oracle"`: a simulated human who checks each mask against the ground
//! truth before anything moves, and says what is wrong the way a person would — by clicking the
//! right object or place (correct) or with a sentence (reject).

use std::sync::Arc;

use ace_core::engine::place;
use ace_core::{
    Approver, BackendInfo, BinaryMask, Capability, Correction, GoalMask, GroundQuery, MaskRole,
    PixelPoint, PlaceSpec, Proposal, Result, TargetKind, Verdict,
};
use async_trait::async_trait;
use serde::Deserialize;

use super::grounder::{matching_objects, object_mask, zone_mask};
use crate::names::canonical_zone;
use crate::sim::SimWorld;

/// How the simulated human answers a wrong mask.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OracleMode {
    /// Click the right object / place (a correction, re-grounded and shown again).
    #[default]
    Correct,
    /// Reject with a sentence (the planner revises the step).
    Reject,
}

/// `[approval] kind = "oracle"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct OracleApproverConfig {
    /// Correct by clicking, or reject with a sentence.
    pub mode: OracleMode,
    /// Least IoU of the pick region with the intended object's visible region.
    pub pick_iou: f32,
}

impl Default for OracleApproverConfig {
    fn default() -> Self {
        OracleApproverConfig {
            mode: OracleMode::Correct,
            pick_iou: 0.5,
        }
    }
}

/// The simulated human.
pub struct OracleApprover {
    world: Arc<dyn SimWorld>,
    cfg: OracleApproverConfig,
}

impl std::fmt::Debug for OracleApprover {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OracleApprover")
            .field("cfg", &self.cfg)
            .finish()
    }
}

impl OracleApprover {
    /// A simulated human over a simulated world.
    pub fn new(world: Arc<dyn SimWorld>, cfg: OracleApproverConfig) -> Self {
        OracleApprover { world, cfg }
    }
}

#[async_trait]
impl Approver for OracleApprover {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "oracle",
            "a simulated human checking masks against ground truth",
            [Capability::GroundTruth],
        )
    }

    async fn review(&self, p: &Proposal) -> Result<Verdict> {
        let truth = self.world.truth().await?;
        // A pixel stack's camera renders no labels; the simulated human sees the truth anyway.
        let labelled;
        let frame = if p.frame.segmentation.is_some() {
            &p.frame
        } else {
            let mut f = (*p.frame).clone();
            f.segmentation = Some(self.world.labels(&p.frame).await?);
            labelled = f;
            &labelled
        };
        let mut q = GroundQuery::new(p.step.pick.text.clone(), TargetKind::Object);
        q.object_id = p.step.pick.object_id.clone();
        let intended = matching_objects(&truth, &q);
        let pick = p.mask.pick();
        // Pick: the region must cover the object the step means.
        if let Some(id) = intended.first() {
            let Some(true_mask) = object_mask(frame, id).filter(|m| !m.is_empty()) else {
                return Ok(self.reject(format!("I cannot see the {} in this view", label(id))));
            };
            let iou = pick.iou(&true_mask)?;
            if iou < self.cfg.pick_iou {
                let covered = truth
                    .objects
                    .iter()
                    .filter_map(|o| object_mask(frame, &o.id).map(|m| (o, m)))
                    .max_by_key(|(_, m)| m.intersection_area(&pick).unwrap_or(0))
                    .filter(|(_, m)| m.intersection_area(&pick).unwrap_or(0) > 0)
                    .map(|(o, _)| label(&o.id));
                let why = match covered {
                    Some(other) => format!("that mask is on the {other}, not the {}", label(id)),
                    None => format!("that mask misses the {}", label(id)),
                };
                return Ok(match self.cfg.mode {
                    OracleMode::Correct => match true_mask.centroid() {
                        Some(c) => Verdict::Correct(Correction::Points {
                            pick: Some(c),
                            place: None,
                        }),
                        None => self.reject(why),
                    },
                    OracleMode::Reject => self.reject(why),
                });
            }
        }
        // Place: for a zone, the footprint must lie in it.
        if let PlaceSpec::Zone { name } = &p.step.place
            && let Some(z) = truth
                .zones
                .iter()
                .find(|z| canonical_zone(&z.name) == canonical_zone(name))
            && let Some(zm) = zone_mask(self.world.as_ref(), frame, z)
        {
            // Where the object would stand: the footprint's centroid plus the object's
            // standing offset, the model the engine places and verifies by. (A footprint
            // fraction inside the zone is the wrong test: an object standing well inside a slot
            // shows a footprint that spills over the slot's edge in this view.)
            let stands = footprint_centre(&pick, &p.mask.place()).map(|c| {
                let o = place::standing_offset(&pick, frame).unwrap_or(PixelPoint::new(0.0, 0.0));
                PixelPoint::new(c.x + o.x, c.y + o.y)
            });
            if !stands.is_some_and(|s| place::stands_in(&zm, s)) {
                let why = format!("the place target is not in {}", z.name.replace('_', " "));
                return Ok(match self.cfg.mode {
                    OracleMode::Correct => match zm.centroid() {
                        Some(c) => Verdict::Correct(Correction::Points {
                            pick: None,
                            place: Some(c),
                        }),
                        None => self.reject(why),
                    },
                    OracleMode::Reject => self.reject(why),
                });
            }
        }
        let _ = p.mask.area(MaskRole::Pick);
        Ok(Verdict::Approve)
    }
}

/// The centroid of the footprint a mask's place region was cut from. The unified mask shows
/// only the part of the footprint beside the pick region, so when the object is already near
/// its target the place region's own centroid is pulled away from the object; the footprint's
/// centre is found by moving the pick region until what it leaves beside itself has the shown
/// centroid (a few fixed-point steps).
fn footprint_centre(pick: &BinaryMask, shown: &BinaryMask) -> Option<PixelPoint> {
    let want = shown.centroid()?;
    let mut c = want;
    for _ in 0..8 {
        let got = GoalMask::compose(pick, c).ok()?.place().centroid()?;
        let (dx, dy) = (want.x - got.x, want.y - got.y);
        if dx.abs() < 0.25 && dy.abs() < 0.25 {
            break;
        }
        c = PixelPoint::new(c.x + dx, c.y + dy);
    }
    Some(c)
}

impl OracleApprover {
    fn reject(&self, feedback: String) -> Verdict {
        Verdict::Reject { feedback }
    }
}

fn label(id: &str) -> String {
    match id.trim_start_matches("cube_") {
        "plus" => "+".into(),
        "minus" => "−".into(),
        "times" => "×".into(),
        "equals" => "=".into(),
        s => s.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ace_core::BBox;

    #[test]
    fn the_footprint_centre_is_found_when_the_object_overlaps_its_target() {
        let pick = BinaryMask::rect(
            64,
            48,
            BBox {
                x0: 20,
                y0: 20,
                x1: 30,
                y1: 30,
            },
        );
        // Targets beside, half over and mostly over the object itself.
        for target in [
            PixelPoint::new(40.5, 24.5),
            PixelPoint::new(29.5, 24.5),
            PixelPoint::new(24.5, 27.5),
        ] {
            let shown = GoalMask::compose(&pick, target).unwrap().place();
            let naive = shown.centroid().unwrap();
            let c = footprint_centre(&pick, &shown).unwrap();
            assert!(
                c.distance(&target) < 0.6,
                "target {target:?}: found {c:?} (the shown region's centroid is {naive:?})"
            );
        }
    }
}
