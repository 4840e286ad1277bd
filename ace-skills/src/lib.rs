//! # ace-skills
//!
//! The only two robot-facing skills ACE exposes to its planner, shaped as agent tools:
//!
//! - `MaskInterface(pick, place)` grounds a sub-goal into the unified mask (127 pick, 255
//!   place) and shows it for review, without moving anything;
//! - `PickPlace(pick, place)` grounds, has the mask reviewed, tracks it and executes it with the
//!   vision-action policy, verifies the outcome, and returns an execution report.
//!
//! The engine in `ace-core` owns the runtime of both (so every planner gets the same review,
//! safety and verification); this crate is their agent-facing face: names, descriptions, typed
//! arguments with JSON Schemas, the one place where a model's JSON arguments are parsed — bad
//! arguments become an error message the model can act on, never a panic — and the rendering of
//! execution reports for the model.
#![deny(missing_docs)]

mod args;
mod report;

pub use args::{ObjectArg, PlaceArg, RelationArg, SkillArgs};
pub use report::render_report;

use ace_core::{ObjectRecord, SubGoal};

/// Which skill a tool call invoked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkillName {
    /// `MaskInterface`: ground and show, do not move.
    MaskInterface,
    /// `PickPlace`: ground, review, track, execute, verify.
    PickPlace,
}

impl SkillName {
    /// The tool name the model sees.
    pub fn as_str(self) -> &'static str {
        match self {
            SkillName::MaskInterface => "MaskInterface",
            SkillName::PickPlace => "PickPlace",
        }
    }

    /// The tool description the model sees.
    pub fn description(self) -> &'static str {
        match self {
            SkillName::MaskInterface => {
                "Ground one pick-and-place sub-goal into a unified mask (pick target 127, place target 255) on the current camera image and show it for review. Nothing moves. Use it to check a grounding before committing."
            }
            SkillName::PickPlace => {
                "Execute one pick-and-place sub-goal: ground it into a mask, have it approved, track it, run the robot's pick-and-place policy, and verify the result. Returns an execution report (succeeded, grasp-missed, misplaced, dropped, target-lost, rejected with the reviewer's words, or fault). Call it once per object to move, in order."
            }
        }
    }

    /// Both skills.
    pub const ALL: [SkillName; 2] = [SkillName::MaskInterface, SkillName::PickPlace];

    /// The skill with this tool name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == name)
    }
}

/// A tool as OpenAI-compatible chat APIs describe it.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolSpec {
    /// The tool's name.
    pub name: &'static str,
    /// What it does, for the model.
    pub description: &'static str,
    /// JSON Schema of its arguments.
    pub parameters: serde_json::Value,
}

impl ToolSpec {
    /// The `{"type": "function", "function": {…}}` object of the chat-completions API.
    pub fn to_openai(&self) -> serde_json::Value {
        serde_json::json!({
            "type": "function",
            "function": {
                "name": self.name,
                "description": self.description,
                "parameters": self.parameters,
            }
        })
    }
}

/// The two skills' tool specs.
pub fn tool_specs() -> Vec<ToolSpec> {
    let parameters = args::schema();
    SkillName::ALL
        .into_iter()
        .map(|s| ToolSpec {
            name: s.as_str(),
            description: s.description(),
            parameters: parameters.clone(),
        })
        .collect()
}

/// A tool call the model made, parsed and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct SkillCall {
    /// Which skill.
    pub skill: SkillName,
    /// The sub-goal it carries.
    pub goal: SubGoal,
}

/// Why a tool call cannot be carried out, worded for the model (sent back as the tool result).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ToolError(pub String);

impl std::fmt::Display for ToolError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ToolError {}

/// The erased boundary: a tool name and its JSON arguments → a checked sub-goal, or a message
/// for the model. Object ids must name objects on the table; zones must exist.
pub fn parse_call(
    name: &str,
    arguments: &str,
    step_id: &str,
    objects: &[ObjectRecord],
    zones: &[String],
) -> Result<SkillCall, ToolError> {
    let skill = SkillName::from_name(name).ok_or_else(|| {
        ToolError(format!(
            "unknown tool `{name}`; the tools are MaskInterface and PickPlace"
        ))
    })?;
    let args: SkillArgs = serde_json::from_str(arguments.trim()).map_err(|e| {
        ToolError(format!(
            "the arguments of {name} are not valid: {e}. Expected JSON like {{\"pick\": {{\"object_id\": \"cube_7\"}}, \"place\": {{\"zone\": \"slot 1\"}}}}"
        ))
    })?;
    let goal = args.into_subgoal(step_id, objects, zones)?;
    Ok(SkillCall { skill, goal })
}

#[cfg(test)]
mod tests;
