//! The workflow `W = (w_1 … w_K)`: sub-goals as editable state, with a cursor on the active one.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mask::PixelPoint;

/// Identity of an object in task memory, stable across corrections and re-grounding.
pub type ObjectId = String;

/// Which object a sub-goal means: an open-vocabulary description, optionally pinned down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ObjectQuery {
    /// What a grounder reads, e.g. `"the cube with the digit 7"`.
    pub text: String,
    /// The task-memory object, when the planner already knows which one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_id: Option<ObjectId>,
    /// Pixel prompts (a human's click, a VLM's point) that lie on the object.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<PixelPoint>,
}

impl ObjectQuery {
    /// A query from text alone.
    pub fn text(text: impl Into<String>) -> Self {
        ObjectQuery {
            text: text.into(),
            ..Default::default()
        }
    }

    /// A query that names a task-memory object.
    pub fn object(id: impl Into<ObjectId>, text: impl Into<String>) -> Self {
        ObjectQuery {
            text: text.into(),
            object_id: Some(id.into()),
            points: Vec::new(),
        }
    }
}

/// A spatial relation to an anchor object, in image directions of the reviewing camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Relation {
    /// To the image left of the anchor.
    LeftOf,
    /// To the image right of the anchor.
    RightOf,
    /// Towards the camera (image down).
    InFrontOf,
    /// Away from the camera (image up).
    Behind,
}

impl std::fmt::Display for Relation {
    /// In words: `left of`, `right of`, `in front of`, `behind`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Relation::LeftOf => "left of",
            Relation::RightOf => "right of",
            Relation::InFrontOf => "in front of",
            Relation::Behind => "behind",
        })
    }
}

/// Where the picked object goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum PlaceSpec {
    /// Onto another object.
    Onto {
        /// The object to place on.
        target: ObjectQuery,
    },
    /// Into a named zone of the workspace (`"left area"`, `"slot 2"`).
    Zone {
        /// The zone's name.
        name: String,
    },
    /// Next to an anchor object.
    Relative {
        /// The object the placement is relative to.
        anchor: ObjectQuery,
        /// Which side.
        relation: Relation,
        /// Free space between the two, in widths of the picked object.
        #[serde(default = "default_gap")]
        gap: f32,
    },
    /// At an image point (for VLM planners that point).
    Point {
        /// Where the picked object's centroid should land.
        at: PixelPoint,
    },
}

fn default_gap() -> f32 {
    0.5
}

impl PlaceSpec {
    /// A short human-readable description.
    pub fn describe(&self) -> String {
        match self {
            PlaceSpec::Onto { target } => format!("onto {}", target.text),
            PlaceSpec::Zone { name } => format!("into {name}"),
            PlaceSpec::Relative {
                anchor,
                relation,
                gap,
            } => format!("{relation} {} (gap {gap})", anchor.text),
            PlaceSpec::Point { at } => format!("at pixel ({:.0}, {:.0})", at.x, at.y),
        }
    }
}

/// One semantic sub-goal `w_k`: pick this, place it there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubGoal {
    /// Unique within a task (the planner assigns it; revisions get new ids).
    pub id: String,
    /// The object to pick.
    pub pick: ObjectQuery,
    /// Where it goes.
    pub place: PlaceSpec,
    /// Why the planner chose this step (shown to the human).
    #[serde(default)]
    pub rationale: String,
}

impl SubGoal {
    /// A one-line description, e.g. `pick the 7 cube, place into slot 1`.
    pub fn describe(&self) -> String {
        format!("pick {}, place {}", self.pick.text, self.place.describe())
    }
}

/// State of one workflow step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepStatus {
    /// Not started.
    Pending,
    /// Being executed.
    Active,
    /// Verified done.
    Done,
    /// Replaced by a revision.
    Superseded,
}

/// A step with its status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkflowStep {
    /// The sub-goal.
    pub goal: SubGoal,
    /// Where it stands.
    pub status: StepStatus,
}

/// The editable workflow: the planner writes it, the engine walks it, revisions edit it in place.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Workflow {
    steps: Vec<WorkflowStep>,
    cursor: usize,
}

impl Workflow {
    /// A workflow of pending steps with the cursor on the first.
    pub fn new(goals: Vec<SubGoal>) -> Self {
        Workflow {
            steps: goals
                .into_iter()
                .map(|goal| WorkflowStep {
                    goal,
                    status: StepStatus::Pending,
                })
                .collect(),
            cursor: 0,
        }
    }

    /// All steps, done and superseded ones included.
    pub fn steps(&self) -> &[WorkflowStep] {
        &self.steps
    }

    /// Index of the active step (== `steps().len()` when finished).
    pub fn cursor(&self) -> usize {
        self.cursor
    }

    /// The active sub-goal, or `None` when every step is done.
    pub fn active(&self) -> Option<&SubGoal> {
        self.steps.get(self.cursor).map(|s| &s.goal)
    }

    /// The steps from the cursor on.
    pub fn remaining(&self) -> impl Iterator<Item = &SubGoal> {
        self.steps[self.cursor.min(self.steps.len())..]
            .iter()
            .filter(|s| s.status != StepStatus::Superseded)
            .map(|s| &s.goal)
    }

    /// Sub-goals already verified done, in order.
    pub fn done(&self) -> impl Iterator<Item = &SubGoal> {
        self.steps
            .iter()
            .filter(|s| s.status == StepStatus::Done)
            .map(|s| &s.goal)
    }

    /// Whether no step is left.
    pub fn is_finished(&self) -> bool {
        self.cursor >= self.steps.len()
    }

    /// Marks the active step as being executed.
    pub fn activate(&mut self) {
        if let Some(s) = self.steps.get_mut(self.cursor) {
            s.status = StepStatus::Active;
        }
    }

    /// Marks the active step done and moves the cursor on.
    pub fn advance(&mut self) -> Result<()> {
        let s = self
            .steps
            .get_mut(self.cursor)
            .ok_or_else(|| Error::unexpected("advance past the end of the workflow"))?;
        s.status = StepStatus::Done;
        self.cursor += 1;
        Ok(())
    }

    /// Replaces the active step's sub-goal in place (same place in the workflow, same status):
    /// a person's correction of what it picks. Nothing happens when every step is done.
    pub fn edit_active(&mut self, goal: SubGoal) {
        if let Some(s) = self.steps.get_mut(self.cursor) {
            s.goal = goal;
        }
    }

    /// Local revision: the active step is superseded by `goals` (usually one).
    pub fn replace_active(&mut self, goals: Vec<SubGoal>) {
        let at = self.cursor.min(self.steps.len());
        if let Some(s) = self.steps.get_mut(at) {
            s.status = StepStatus::Superseded;
        }
        let insert_at = if at < self.steps.len() { at + 1 } else { at };
        for (i, goal) in goals.into_iter().enumerate() {
            self.steps.insert(
                insert_at + i,
                WorkflowStep {
                    goal,
                    status: StepStatus::Pending,
                },
            );
        }
        if at < self.steps.len() && self.steps[at].status == StepStatus::Superseded {
            self.cursor = at + 1;
        }
        self.skip_superseded();
    }

    /// Global revision: every step from the cursor on is superseded by `goals`.
    pub fn replace_remaining(&mut self, goals: Vec<SubGoal>) {
        for s in self.steps.iter_mut().skip(self.cursor) {
            if s.status != StepStatus::Done {
                s.status = StepStatus::Superseded;
            }
        }
        self.cursor = self.steps.len();
        self.steps
            .extend(goals.into_iter().map(|goal| WorkflowStep {
                goal,
                status: StepStatus::Pending,
            }));
    }

    /// A done step found undone: it is pending again and moves to the cursor, before the steps
    /// that were pending. Reopening several steps latest first keeps their order. Errors when
    /// `step_id` is not a done step.
    pub fn reopen(&mut self, step_id: &str) -> Result<()> {
        let at = self
            .steps
            .iter()
            .position(|s| s.status == StepStatus::Done && s.goal.id == step_id)
            .ok_or_else(|| Error::unexpected(format!("step `{step_id}` is not a done step")))?;
        let mut step = self.steps.remove(at);
        step.status = StepStatus::Pending;
        // Done steps sit before the cursor; removing one moves the cursor back by one.
        self.cursor = self.cursor.saturating_sub(1);
        self.steps.insert(self.cursor, step);
        Ok(())
    }

    fn skip_superseded(&mut self) {
        while self
            .steps
            .get(self.cursor)
            .is_some_and(|s| s.status == StepStatus::Superseded)
        {
            self.cursor += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(id: &str) -> SubGoal {
        SubGoal {
            id: id.into(),
            pick: ObjectQuery::text(id),
            place: PlaceSpec::Zone {
                name: "slot 1".into(),
            },
            rationale: String::new(),
        }
    }

    fn ids(w: &Workflow) -> Vec<String> {
        w.remaining().map(|s| s.id.clone()).collect()
    }

    #[test]
    fn advance_and_revise() {
        let mut w = Workflow::new(vec![g("a"), g("b"), g("c")]);
        assert_eq!(w.active().unwrap().id, "a");
        w.advance().unwrap();
        w.replace_active(vec![g("b2")]);
        assert_eq!(w.active().unwrap().id, "b2");
        assert_eq!(ids(&w), ["b2", "c"]);
        w.replace_remaining(vec![g("x"), g("y")]);
        assert_eq!(ids(&w), ["x", "y"]);
        w.advance().unwrap();
        w.advance().unwrap();
        assert!(w.is_finished());
        assert_eq!(
            w.done().map(|s| s.id.as_str()).collect::<Vec<_>>(),
            ["a", "x", "y"]
        );
        assert!(w.advance().is_err());
    }

    #[test]
    fn reopened_steps_run_again_in_order_before_pending_ones() {
        let mut w = Workflow::new(vec![g("a"), g("b"), g("c"), g("d")]);
        for _ in 0..3 {
            w.advance().unwrap();
        }
        // Latest first, as the engine reopens.
        w.reopen("c").unwrap();
        w.reopen("a").unwrap();
        assert_eq!(ids(&w), ["a", "c", "d"]);
        assert_eq!(w.done().map(|s| s.id.as_str()).collect::<Vec<_>>(), ["b"]);
        assert!(w.reopen("d").is_err(), "only done steps reopen");
        for _ in 0..3 {
            w.advance().unwrap();
        }
        assert!(w.is_finished());
    }
}
