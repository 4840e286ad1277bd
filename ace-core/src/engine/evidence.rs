//! The review evidence ([`ReviewEvidence`]): what the grounding showed (taken before the
//! grounding updates memory, so memory still says where the object was), then per review
//! round the mask's geometry, the engine's own checks and the step's history.

use crate::approve::{CLIPPED_FOOTPRINT, PLACE_ON_OBJECTS_CONCERN, ReviewEvidence};
use crate::mask::{BinaryMask, GoalMask, MaskRole};
use crate::memory::Memory;
use crate::outcome::Outcome;
use crate::traits::Candidate;
use crate::workflow::{PlaceSpec, SubGoal};
use crate::zone::same_zone;

/// What grounding `chosen` among `scores` (every candidate's score, the chosen one's among
/// them) tells, against memory as it was before this grounding.
pub(super) fn of_grounding(
    goal: &SubGoal,
    scores: &[f32],
    chosen: &Candidate,
    mem: &Memory,
) -> ReviewEvidence {
    let mut others = scores.to_vec();
    if let Some(i) = others.iter().position(|s| *s == chosen.score) {
        others.remove(i);
    }
    let named = goal.pick.object_id.as_ref();
    let memory_iou = named
        .and_then(|id| mem.objects.get(id))
        .and_then(|o| o.last_mask.as_ref())
        .and_then(|m| chosen.mask.iou(m).ok());
    let identity_agrees = match (named, chosen.object_id.as_ref()) {
        (Some(a), Some(b)) => Some(a == b),
        _ => None,
    };
    ReviewEvidence {
        grounding_score: Some(chosen.score),
        candidates: scores.len() as u32,
        runner_up_score: others.into_iter().reduce(f32::max),
        memory_iou,
        identity_agrees,
        class: Some(class_of(
            chosen.object_id.as_ref().or(named),
            &chosen.label,
            mem,
        )),
        ..Default::default()
    }
}

/// The IoU of zone `name`'s region as grounded now with where memory located it (at the
/// survey): two groundings of one place that disagree say one of them is wrong.
pub(super) fn zone_iou(name: &str, now: &BinaryMask, mem: &Memory) -> Option<f32> {
    mem.objects
        .values()
        .filter(|o| o.is_zone())
        .find(|o| same_zone(&o.name, name) || same_zone(o.id.as_str(), name))
        .and_then(|o| o.last_mask.as_ref())
        .and_then(|m| now.iou(m).ok())
}

/// A repair re-composes the mask from the tracked region: no grounder scored it; the
/// tracker's confidence in that region is what there is.
pub(super) fn of_repair(goal: &SubGoal, tracked: Option<f32>, mem: &Memory) -> ReviewEvidence {
    ReviewEvidence {
        repair: true,
        tracker_confidence: tracked,
        class: Some(class_of(goal.pick.object_id.as_ref(), &goal.pick.text, mem)),
        ..Default::default()
    }
}

fn class_of(id: Option<&crate::workflow::ObjectId>, label: &str, mem: &Memory) -> String {
    id.and_then(|id| mem.objects.get(id))
        .map(|o| o.name.clone())
        .filter(|n| !n.is_empty())
        .unwrap_or_else(|| label.trim_start_matches("the ").to_string())
}

/// `base` completed for one review round of `mask` (whole place `footprint`).
pub(super) fn for_round(
    base: &ReviewEvidence,
    goal: &SubGoal,
    mask: &GoalMask,
    footprint: &BinaryMask,
    attempt: u32,
    round: u32,
    mem: &Memory,
) -> ReviewEvidence {
    let mut e = base.clone();
    e.attempt = attempt;
    e.round = round;
    let pick_area = mask.area(MaskRole::Pick);
    e.pick_area = pick_area as u32;
    e.place_area = footprint.area() as u32;
    e.earlier_failures = mem
        .reports
        .iter()
        .filter(|r| r.step_id == goal.id && !matches!(r.outcome, Outcome::Succeeded { .. }))
        .count() as u32;
    // Objects other than the one picked and the one it is meant to go onto.
    let onto = match &goal.place {
        PlaceSpec::Onto { target } => target.object_id.as_ref(),
        _ => None,
    };
    let covered: usize = mem
        .objects
        .values()
        .filter(|o| !o.is_zone())
        .filter(|o| Some(&o.id) != goal.pick.object_id.as_ref() && Some(&o.id) != onto)
        .filter_map(|o| o.last_mask.as_ref())
        .filter_map(|m| footprint.intersection_area(m).ok())
        .sum();
    e.place_on_objects = if footprint.is_empty() {
        0.0
    } else {
        (covered as f32 / footprint.area() as f32).min(1.0)
    };
    e.concerns = concerns(&e);
    e
}

/// The engine's own checks of a mask, failed ones in words.
fn concerns(e: &ReviewEvidence) -> Vec<String> {
    let mut out = Vec::new();
    if e.pick_area == 0 {
        out.push("the pick region is empty".to_string());
    }
    if e.place_area == 0 {
        out.push("the place region is empty".to_string());
    } else if (e.place_area as f32) < CLIPPED_FOOTPRINT * e.pick_area as f32 {
        out.push(format!(
            "the place footprint is cut by the frame edge ({} of {} pixels)",
            e.place_area, e.pick_area
        ));
    }
    if e.place_on_objects > PLACE_ON_OBJECTS_CONCERN {
        out.push(format!(
            "the place footprint covers another object ({:.0} %)",
            e.place_on_objects * 100.0
        ));
    }
    out
}
