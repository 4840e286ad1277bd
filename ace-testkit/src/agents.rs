//! Test doubles for the planner and the human.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use async_trait::async_trait;

use super::world::FakeWorld;
use ace_core::error::{Error, Result};
use ace_core::outcome::ReplanScope;
use ace_core::traits::{
    Approver, BackendInfo, Delta, Plan, PlanRequest, Planner, Proposal, ReplanRequest, Verdict,
};
use ace_core::workflow::{ObjectQuery, PlaceSpec, SubGoal};

/// What a [`ScriptedPlanner`] was asked.
#[derive(Debug, Clone, PartialEq)]
pub enum PlannerCall {
    /// `plan(instruction)`.
    Plan {
        /// The instruction.
        instruction: String,
        /// How many objects the request listed.
        objects: usize,
    },
    /// `replan(scope, delta)`.
    Replan {
        /// The scope.
        scope: ReplanScope,
        /// The delta.
        delta: Delta,
        /// Dialogue texts the request carried.
        dialogue: Vec<String>,
    },
}

/// A planner that answers from a script and records every call.
#[derive(Debug, Default)]
pub struct ScriptedPlanner {
    plans: Mutex<VecDeque<Plan>>,
    replans: Mutex<VecDeque<Plan>>,
    calls: Arc<Mutex<Vec<PlannerCall>>>,
}

/// A sub-goal "pick `pick` (an object id), place into `zone`".
pub fn step(id: &str, pick: &str, zone: &str) -> SubGoal {
    SubGoal {
        id: id.into(),
        pick: ObjectQuery::object(pick, pick),
        place: PlaceSpec::Zone { name: zone.into() },
        rationale: String::new(),
    }
}

/// A plan of steps.
pub fn plan(steps: Vec<SubGoal>) -> Plan {
    Plan::new(steps)
}

impl ScriptedPlanner {
    /// A planner whose `plan` returns `first`; `replan` answers pop from [`Self::then`].
    pub fn new(first: Plan) -> Self {
        let p = ScriptedPlanner::default();
        p.plans.lock().unwrap().push_back(first);
        p
    }

    /// Queues a revision answer.
    pub fn then(self, revision: Plan) -> Self {
        self.replans.lock().unwrap().push_back(revision);
        self
    }

    /// The shared call log.
    pub fn calls(&self) -> Arc<Mutex<Vec<PlannerCall>>> {
        self.calls.clone()
    }
}

#[async_trait]
impl Planner for ScriptedPlanner {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("scripted", "answers from a script", [])
    }

    async fn plan(&self, req: &PlanRequest) -> Result<Plan> {
        self.calls.lock().unwrap().push(PlannerCall::Plan {
            instruction: req.instruction.clone(),
            objects: req.objects.len(),
        });
        self.plans
            .lock()
            .unwrap()
            .pop_front()
            .ok_or_else(|| Error::backend("scripted planner: no plan left"))
    }

    async fn replan(&self, req: &ReplanRequest) -> Result<Plan> {
        self.calls.lock().unwrap().push(PlannerCall::Replan {
            scope: req.scope,
            delta: req.delta.clone(),
            dialogue: req
                .context
                .dialogue
                .iter()
                .map(|t| t.text.clone())
                .collect(),
        });
        self.replans
            .lock()
            .unwrap()
            .pop_front()
            .ok_or_else(|| Error::backend("scripted planner: no revision left"))
    }
}

/// A human that answers from a script (then approves), logging each review to the world.
#[derive(Debug, Default)]
pub struct ScriptedApprover {
    verdicts: Mutex<VecDeque<Verdict>>,
    world: Option<FakeWorld>,
    hang: bool,
    proposals: Arc<Mutex<Vec<Proposal>>>,
}

impl ScriptedApprover {
    /// Answers `verdicts` in order, then approves everything.
    pub fn new(world: Option<FakeWorld>, verdicts: impl IntoIterator<Item = Verdict>) -> Self {
        ScriptedApprover {
            verdicts: Mutex::new(verdicts.into_iter().collect()),
            world,
            hang: false,
            proposals: Arc::default(),
        }
    }

    /// A human who never answers (to test cancellation during review).
    pub fn never_answers(world: Option<FakeWorld>) -> Self {
        ScriptedApprover {
            hang: true,
            world,
            ..Default::default()
        }
    }

    /// The proposals seen so far.
    pub fn proposals(&self) -> Arc<Mutex<Vec<Proposal>>> {
        self.proposals.clone()
    }
}

#[async_trait]
impl Approver for ScriptedApprover {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("scripted", "a scripted human reviewer", [])
    }

    async fn review(&self, proposal: &Proposal) -> Result<Verdict> {
        self.proposals.lock().unwrap().push(proposal.clone());
        if let Some(w) = &self.world {
            w.log(format!("review {}", proposal.step.id));
        }
        if self.hang {
            std::future::pending::<()>().await;
        }
        let v = self
            .verdicts
            .lock()
            .unwrap()
            .pop_front()
            .unwrap_or(Verdict::Approve);
        if let Some(w) = &self.world {
            let name = match &v {
                Verdict::Approve => "approve",
                Verdict::Correct(_) => "correct",
                Verdict::Reject { .. } => "reject",
                Verdict::Abort { .. } => "abort",
                _ => "other",
            };
            w.log(format!("{name} {}", proposal.step.id));
        }
        Ok(v)
    }
}
