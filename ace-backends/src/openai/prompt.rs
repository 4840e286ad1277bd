//! What the model reads: the system prompt (the two skills, the scene, how to decompose and
//! revise), the tools' schemas narrowed to the scene, and the texts of revision requests.

use std::fmt::Write as _;

use ace_core::{Delta, ObjectRecord, PlaceSpec, ReplanScope, SubGoal, Workflow};
use serde_json::{Value, json};

/// The system prompt for a scene.
pub fn system_prompt(objects: &[ObjectRecord], zones: &[String], extra: Option<&str>) -> String {
    let mut s = String::from(
        "You are the task planner of a robot arm working on a tabletop. You act only through two tools:\n\
         - PickPlace(pick, place): picks one object and places it; the robot grounds it into a mask, a person reviews the mask, the arm executes it, and the result is verified. Each call is one step of the workflow; the steps run after you finish planning, in the order you call them.\n\
         - MaskInterface(pick, place): only shows where a step would pick and place, for checking; nothing moves and no step is added.\n\n\
         How to plan: split the instruction into pick-and-place sub-goals, one PickPlace call per object to move, in execution order. \
         Name objects by their `object_id` from the scene and zones by their exact names. \
         When every sub-goal has been called, reply with one short sentence for the user and no tool call.\n\
         How to revise: execution reports come back as tool results and people's feedback as user messages. \
         After a failure, call PickPlace again for what is still to do, choosing another object of the same value when one is gone or keeps failing. \
         Follow feedback exactly. A tool result that starts with \"Error:\" means the call was not accepted: call again with corrected arguments.\n\n",
    );
    s.push_str(&render_scene(objects, zones));
    if let Some(extra) = extra.filter(|e| !e.trim().is_empty()) {
        s.push('\n');
        s.push_str(extra.trim());
        s.push('\n');
    }
    s
}

/// The scene, one line per object: id, name, attributes, position, zone, role.
pub fn render_scene(objects: &[ObjectRecord], zones: &[String]) -> String {
    let mut s = String::from("Objects on the table:\n");
    if objects.is_empty() {
        s.push_str("- (none known yet; describe objects with `description`)\n");
    }
    for o in objects {
        let _ = write!(s, "- `{}`: {}", o.id, o.name);
        if !o.attributes.is_empty() {
            let attrs: Vec<String> = o
                .attributes
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            let _ = write!(s, " ({})", attrs.join(", "));
        }
        if let Some(p) = o.position {
            let _ = write!(s, ", at pixel ({:.0}, {:.0})", p.x, p.y);
        }
        if let Some(z) = &o.zone {
            let _ = write!(s, ", in {z}");
        }
        if let Some(r) = &o.role {
            let _ = write!(s, ", role: {r}");
        }
        if !o.aliases.is_empty() {
            let _ = write!(s, ", also called {}", o.aliases.join(", "));
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "Zones: {}",
        if zones.is_empty() {
            "(none)".to_string()
        } else {
            zones.join(", ")
        }
    );
    s
}

/// The two tools in the chat-completions shape. With `constrain` and a known scene the
/// arguments' schema is narrowed to what `ace_skills::parse_call` accepts there: objects by an id
/// from the scene (an enum), exactly one place form (`anyOf`), zones from the scene, and image
/// points only for a model that sees the image (`vision`). Grammar-constrained servers
/// (llama-server, vLLM guided decoding) then cannot produce a call that names what is not there.
pub fn tools(
    objects: &[ObjectRecord],
    zones: &[String],
    constrain: bool,
    vision: bool,
) -> Vec<Value> {
    let strict = (constrain && !objects.is_empty()).then(|| strict_schema(objects, zones, vision));
    ace_skills::tool_specs()
        .iter()
        .map(|spec| {
            let mut t = spec.to_openai();
            if let (Some(schema), Some(params)) = (&strict, t.pointer_mut("/function/parameters")) {
                *params = schema.clone();
            }
            t
        })
        .collect()
}

fn strict_schema(objects: &[ObjectRecord], zones: &[String], vision: bool) -> Value {
    let ids: Vec<&str> = objects.iter().map(|o| o.id.as_str()).collect();
    let object = |what: &str| {
        json!({
            "type": "object",
            "description": what,
            "properties": { "object_id": { "type": "string", "enum": ids, "description": "The object's id from the scene." } },
            "required": ["object_id"],
            "additionalProperties": false,
        })
    };
    let branch = |props: Value, required: &[&str]| json!({ "type": "object", "properties": props, "required": required, "additionalProperties": false });
    let mut places = Vec::new();
    if !zones.is_empty() {
        places.push(branch(
            json!({ "zone": { "type": "string", "enum": zones, "description": "A zone of the workspace." } }),
            &["zone"],
        ));
    }
    places.push(branch(
        json!({ "onto": object("Onto another object.") }),
        &["onto"],
    ));
    places.push(branch(
        json!({
            "next_to": object("Next to an anchor object."),
            "relation": { "type": "string", "enum": ["left_of", "right_of", "in_front_of", "behind"], "description": "Which side of the anchor, as seen in the camera image." },
            "gap": { "type": "number", "description": "Gap in object widths (default 0.5)." },
        }),
        &["next_to", "relation"],
    ));
    if vision {
        places.push(branch(
            json!({ "point": { "type": "array", "items": { "type": "number", "minimum": 0 }, "minItems": 2, "maxItems": 2, "description": "Image point [x, y] in pixels for the object's centre." } }),
            &["point"],
        ));
    }
    json!({
        "type": "object",
        "properties": {
            "pick": object("The object to pick."),
            "place": { "description": "Where to place it: exactly one form.", "anyOf": places },
            "rationale": { "type": "string", "description": "Why this step (shown to the reviewer)." },
        },
        "required": ["pick", "place"],
        "additionalProperties": false,
    })
}

/// A sub-goal as the arguments of the PickPlace call that would make it (for histories).
pub fn call_arguments(g: &SubGoal) -> Value {
    let object = |q: &ace_core::ObjectQuery| match &q.object_id {
        Some(id) => json!({ "object_id": id }),
        None => json!({ "description": q.text }),
    };
    let place = match &g.place {
        PlaceSpec::Zone { name } => json!({ "zone": name }),
        PlaceSpec::Onto { target } => json!({ "onto": object(target) }),
        PlaceSpec::Relative {
            anchor,
            relation,
            gap,
        } => json!({
            "next_to": object(anchor),
            "relation": serde_json::to_value(relation).unwrap_or(Value::Null),
            "gap": gap,
        }),
        PlaceSpec::Point { at } => json!({ "point": [at.x, at.y] }),
    };
    let mut v = json!({ "pick": object(&g.pick), "place": place });
    if !g.rationale.is_empty() {
        v["rationale"] = json!(g.rationale);
    }
    v
}

/// What a tool result says when a PickPlace call was taken into the plan.
pub fn recorded(step_id: &str, goal: &SubGoal) -> String {
    format!(
        "Recorded as step {step_id}: {} (not executed yet; steps run after planning). Call PickPlace for the next sub-goal, or reply with one short sentence and no tool call when the plan is complete.",
        goal.describe()
    )
}

/// What a tool result says to a MaskInterface call during planning.
pub fn grounded_not_executed(goal: &SubGoal) -> String {
    format!(
        "Grounded; not executed: {} (MaskInterface adds no step). Call PickPlace to add it to the plan.",
        goal.describe()
    )
}

/// The user message of a revision: what changed, the workflow as it stands, what to do.
pub fn revision_request(delta: &Delta, workflow: &Workflow, scope: ReplanScope) -> String {
    let mut s = match delta {
        Delta::Outcome { report } => format!(
            "Step {} ended with outcome `{}` (the report is above).\n",
            report.step_id,
            report.outcome.name()
        ),
        Delta::Feedback { step_id, text } => {
            format!("The reviewer rejected step {step_id} and said: \"{text}\"\n")
        }
        Delta::UserMessage { text } => format!("The user says: \"{text}\"\n"),
        Delta::SceneChange { description } => format!("The scene changed: {description}\n"),
        other => format!("Something changed: {other:?}\n"),
    };
    s.push_str("The workflow now:\n");
    let cursor = workflow.cursor();
    for (i, step) in workflow.steps().iter().enumerate() {
        let status = match step.status {
            ace_core::workflow::StepStatus::Done => "done",
            ace_core::workflow::StepStatus::Superseded => "superseded",
            _ if i == cursor => "active",
            _ => "pending",
        };
        let _ = writeln!(s, "- {} [{status}] {}", step.goal.id, step.goal.describe());
    }
    match (scope, workflow.active()) {
        (ReplanScope::Local, Some(active)) => {
            let _ = write!(
                s,
                "Revise the active step {}: call PickPlace once with its replacement.",
                active.id
            );
        }
        _ => s.push_str(
            "Revise the rest of the plan: call PickPlace once per sub-goal still to do, in order, \
             replacing every step that is not done. If nothing is left to do, reply with one short sentence and no tool call.",
        ),
    }
    s
}

/// The repair note sent after problems that are not tool calls (a cut-off reply, a bad block).
pub fn repair_note(problems: &[String], max_tokens: u32) -> String {
    let mut s = String::from("Error: your last reply could not be used: ");
    s.push_str(&problems.join("; "));
    let _ = write!(
        s,
        ". Replies are limited to {max_tokens} tokens. Call the tools (PickPlace) with complete JSON arguments."
    );
    s
}

/// The repair note sent after a reply without any tool call when a plan is still empty.
pub const NO_CALL_NOTE: &str = "Error: no step was planned. Call PickPlace once per sub-goal (the tools are PickPlace and MaskInterface); do not answer in text only.";
