//! Execution reports as the model reads them (the content of a `role: "tool"` message).

use ace_core::{Outcome, StepReport};

/// A compact JSON rendering of a report, with a sentence the model can act on.
pub fn render_report(r: &StepReport) -> String {
    let advice = match &r.outcome {
        Outcome::Succeeded { .. } => "The step is done. Continue with the next one.".to_string(),
        Outcome::GraspMissed => "The grasp missed; the object is still where it was.".to_string(),
        Outcome::Dropped => "The object was dropped away from the target.".to_string(),
        Outcome::Misplaced { .. } => "The object landed near, but not on, the target.".to_string(),
        Outcome::TargetLost => {
            "The object cannot be found any more; choose another one.".to_string()
        }
        Outcome::Rejected { feedback } => {
            format!("The reviewer rejected the mask: \"{feedback}\". Revise this step.")
        }
        Outcome::Fault { error } => format!("A fault stopped the step: {}", error.message),
        other => format!("The step ended {}.", other.name()),
    };
    serde_json::json!({
        "step": r.step_id,
        "sub_goal": r.description,
        "outcome": r.outcome.name(),
        "attempt": r.attempt,
        "details": r.outcome,
        "advice": advice,
    })
    .to_string()
}
