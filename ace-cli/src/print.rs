//! One line per engine transition, for people.

use ace_core::{Event, EventKind};

/// Text a person or a model wrote, made safe for one terminal line: control characters (a
/// newline, an escape sequence) shown escaped, and at most `max` characters (an ellipsis
/// says the rest was cut).
pub(crate) fn echo(text: &str, max: usize) -> String {
    let mut out = String::new();
    for (n, c) in text.chars().enumerate() {
        if n == max {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// How much of an echoed instruction or message a line shows.
const ECHO_CHARS: usize = 160;

/// Renders an event as one line, or `None` for events too fine-grained to print.
pub(crate) fn line(e: &Event) -> Option<String> {
    let step = e
        .step_id
        .as_deref()
        .map(|s| format!("[{s}] "))
        .unwrap_or_default();
    let t = e.at.as_secs_f32();
    let body = match &e.kind {
        EventKind::TaskStarted {
            instruction,
            resumed,
        } => {
            format!(
                "{} task: {}",
                if *resumed { "resuming" } else { "starting" },
                echo(instruction, ECHO_CHARS)
            )
        }
        EventKind::SceneSurveyed { objects, zones } => {
            format!("scene: {objects} objects, {zones} zones")
        }
        EventKind::Planned {
            scope,
            steps,
            message,
        } => {
            let head = match scope {
                None => "plan".to_string(),
                Some(s) => format!("revised ({s})"),
            };
            let mut s = format!("{head}: {} step(s)", steps.len());
            for (i, st) in steps.iter().enumerate() {
                s.push_str(&format!("\n          {}. {st}", i + 1));
            }
            if let Some(m) = message {
                s.push_str(&format!("\n          planner: {}", echo(m, 4 * ECHO_CHARS)));
            }
            s
        }
        EventKind::StepStarted {
            description,
            attempt,
        } => format!("step (attempt {attempt}): {description}"),
        EventKind::Grounded {
            pick_score,
            pick_area,
            place_area,
            repaired,
            artifact,
        } => format!(
            "mask{}: pick {pick_area} px (score {pick_score:.2}), place {place_area} px{}",
            if *repaired { " repaired" } else { "" },
            artifact
                .as_ref()
                .map(|a| format!(" -> {a}"))
                .unwrap_or_default()
        ),
        EventKind::ReviewRequested { .. } => return None,
        EventKind::Reviewed {
            verdict,
            feedback,
            audit,
        } => {
            // A calibrated approver says whether it asked, and why.
            let how = match audit {
                Some(a) if !a.asked => format!(" (without asking: {})", a.reason),
                Some(a) => format!(" (asked: {})", a.reason),
                None => String::new(),
            };
            format!(
                "review: {verdict}{how}{}",
                feedback
                    .as_ref()
                    .map(|f| format!(" — \"{}\"", echo(f, ECHO_CHARS)))
                    .unwrap_or_default()
            )
        }
        EventKind::TrackingStarted { object_id, .. } => match object_id {
            Some(id) => format!("tracking {id}; executing"),
            None => "tracking; executing".to_string(),
        },
        EventKind::ChunkExecuted { .. } => return None,
        EventKind::Verified {
            outcome,
            place_iou,
            pick_iou,
        } => {
            format!(
                "verified: {} (place IoU {place_iou:.2}, pick IoU {pick_iou:.2})",
                outcome.name()
            )
        }
        EventKind::Decided {
            decision,
            retries,
            repairs,
            replans,
        } => format!(
            "decision: {} (retries {retries}, repairs {repairs}, replans {replans})",
            decision.name()
        ),
        EventKind::Rechecked { checked, reopened } => {
            let mut s = format!(
                "recheck: {} of {checked} done step(s) still hold",
                checked - reopened.len()
            );
            for (step, why) in reopened {
                s.push_str(&format!("\n          reopened {step}: {why}"));
            }
            s
        }
        EventKind::UserMessage { text } => format!("user: {text}"),
        EventKind::Paused { paused: true } => "arm paused (no command until it goes on)".into(),
        EventKind::Paused { paused: false } => "arm goes on".into(),
        EventKind::ArmStopped { reason } => format!("arm stopped ({reason})"),
        EventKind::TaskFinished { status } => format!("finished: {status}"),
        // An event this build of `ace` does not know yet (a newer ace-core).
        other => format!("{other:?}"),
    };
    Some(format!("{t:7.2}s {step}{body}"))
}

/// What the run waits for after an event, for the spinner.
pub(crate) fn waiting_for(e: &Event) -> String {
    match &e.kind {
        EventKind::TaskStarted { .. } | EventKind::SceneSurveyed { .. } => "planning…",
        EventKind::Planned { .. } | EventKind::StepStarted { .. } => "grounding…",
        EventKind::Grounded { .. } | EventKind::ReviewRequested { .. } => "waiting for review…",
        EventKind::Reviewed { .. }
        | EventKind::TrackingStarted { .. }
        | EventKind::ChunkExecuted { .. } => "executing…",
        EventKind::Verified { .. } | EventKind::Decided { .. } => "deciding…",
        _ => "",
    }
    .to_string()
}

#[cfg(test)]
mod tests {
    #[test]
    fn echoed_text_is_one_safe_line() {
        assert_eq!(
            super::echo("make 7\n\u{1b}[31mred", 100),
            "make 7\\n\\u{1b}[31mred"
        );
        assert_eq!(super::echo("abcdef", 3), "abc…");
        assert_eq!(super::echo("plain", 10), "plain");
    }
}
