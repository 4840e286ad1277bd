//! What the engine knows about a proposed mask beside the mask itself: the grounder's score
//! and how contested it was, where memory last saw the object, the mask's geometry and the
//! step's history in this task. An approver that decides without a person reads it
//! ([`CalibratedApprover`](super::CalibratedApprover)), the journal keeps it for every review
//! (so a calibration can be fitted on past runs), and people can read it in the audit.

use serde::{Deserialize, Serialize};

/// The evidence behind one proposal.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct ReviewEvidence {
    /// The grounder's score of the chosen pick candidate (`None` when no grounder made the
    /// mask: a repair from the tracked region, or a person's edit).
    pub grounding_score: Option<f32>,
    /// How many candidates the grounder returned for the pick query.
    pub candidates: u32,
    /// The best score among the other candidates, when there were others.
    pub runner_up_score: Option<f32>,
    /// Whether the mask was re-composed from where the object lies after a failed attempt.
    pub repair: bool,
    /// For a repair: the tracker's confidence in the region it starts from (`None` when the
    /// region was re-grounded, or for a first grounding). Journaled for audits and later
    /// fits; not among [`FEATURES`] yet (the oracle stack's tracker reports a constant).
    pub tracker_confidence: Option<f32>,
    /// The IoU of the pick region with where memory last saw the object the step names
    /// (`None` when the step names no object memory has seen).
    pub memory_iou: Option<f32>,
    /// For a zone target: the IoU of the zone's region as grounded for this step with where
    /// memory located it earlier (`None` when memory has no region for it).
    pub zone_iou: Option<f32>,
    /// Whether the chosen candidate is the object the step names (`None` when either has no
    /// identity).
    pub identity_agrees: Option<bool>,
    /// What the object is, as memory names it (`"6 cube"`), else the grounder's label: the
    /// class a calibration may or may not have seen.
    pub class: Option<String>,
    /// Pick region area, pixels.
    pub pick_area: u32,
    /// The whole place footprint's area, pixels.
    pub place_area: u32,
    /// The fraction of the place footprint lying on other objects memory has seen.
    pub place_on_objects: f32,
    /// The execution attempt on this step (1 for the first).
    pub attempt: u32,
    /// The review round within the attempt (1 for the first).
    pub round: u32,
    /// Earlier attempts on this step that did not succeed.
    pub earlier_failures: u32,
    /// The engine's own checks the mask fails, in words (empty when it passes them all).
    pub concerns: Vec<String>,
}

/// A footprint covering other objects by more than this is a concern.
pub const PLACE_ON_OBJECTS_CONCERN: f32 = 0.2;
/// A footprint smaller than this fraction of the pick region was clipped by the frame edge.
pub const CLIPPED_FOOTPRINT: f32 = 0.9;

/// The feature names a calibration reads, in the order [`ReviewEvidence::features`] gives
/// them. A fit file lists the names it was fitted on; an unknown name is refused on load.
pub const FEATURES: &[&str] = &[
    "bias",
    "score",
    "score_missing",
    "margin",
    "contested",
    "memory_iou",
    "memory_missing",
    "identity_disagrees",
    "zone_iou",
    "zone_missing",
    "repair",
    "earlier_failures",
    "place_on_objects",
];

impl ReviewEvidence {
    /// The feature vector of [`FEATURES`]: missing values are 0 with an indicator set, so a
    /// linear model can weigh "unknown" on its own.
    pub fn features(&self) -> Vec<f64> {
        let score = self.grounding_score.map(f64::from);
        let margin = match (score, self.runner_up_score) {
            (Some(s), Some(r)) => s - f64::from(r),
            (Some(_), None) => 1.0,
            _ => 0.0,
        };
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        vec![
            1.0,
            score.unwrap_or(0.0),
            flag(score.is_none()),
            margin,
            flag(self.candidates > 1),
            self.memory_iou.map_or(0.0, f64::from),
            flag(self.memory_iou.is_none()),
            flag(self.identity_agrees == Some(false)),
            self.zone_iou.map_or(0.0, f64::from),
            flag(self.zone_iou.is_none()),
            flag(self.repair),
            f64::from(self.earlier_failures.min(3)),
            f64::from(self.place_on_objects),
        ]
    }

    /// The feature named `name`, if it is one of [`FEATURES`].
    pub fn feature(&self, name: &str) -> Option<f64> {
        let i = FEATURES.iter().position(|f| *f == name)?;
        Some(self.features()[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_follow_the_names_and_mark_what_is_missing() {
        let e = ReviewEvidence {
            grounding_score: Some(0.9),
            candidates: 2,
            runner_up_score: Some(0.95),
            memory_iou: None,
            identity_agrees: Some(false),
            ..Default::default()
        };
        assert_eq!(e.features().len(), FEATURES.len());
        assert_eq!(e.feature("score"), Some(0.9f32 as f64));
        assert!((e.feature("margin").unwrap() + 0.05).abs() < 1e-6);
        assert_eq!(e.feature("contested"), Some(1.0));
        assert_eq!(e.feature("memory_missing"), Some(1.0));
        assert_eq!(e.feature("identity_disagrees"), Some(1.0));
        assert_eq!(e.feature("score_missing"), Some(0.0));
        assert_eq!(e.feature("nonsense"), None);
        let repaired = ReviewEvidence {
            repair: true,
            ..Default::default()
        };
        assert_eq!(repaired.feature("score_missing"), Some(1.0));
        assert_eq!(repaired.feature("margin"), Some(0.0));
    }
}
