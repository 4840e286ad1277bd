//! The [`Planner`] implementation: classify, plan, revise.

use async_trait::async_trait;

use ace_core::{BackendInfo, Delta, Plan, PlanRequest, Planner, ReplanRequest, Result};

use super::config::RulesConfig;
use super::parse::{self, Family};
use super::{formula, retrieval, scene};

/// The built-in planner for semantic formula assembly and constraint retrieval.
///
/// Stateless: every revision is worked out from the request alone (instruction, workflow,
/// step reports, objects), so a resumed task gets the same answers as the original run.
#[derive(Debug, Clone, Default)]
pub struct RulesPlanner {
    cfg: RulesConfig,
}

impl RulesPlanner {
    /// A planner with a validated config.
    pub fn new(cfg: RulesConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(RulesPlanner { cfg })
    }

    /// The config it runs with.
    pub fn config(&self) -> &RulesConfig {
        &self.cfg
    }
}

fn no_cubes(cubes: &[scene::Cube]) -> Option<ace_core::Error> {
    cubes.is_empty().then(|| {
        ace_core::Error::perception(
            "the rules planner sees no cubes with a value in task memory; it needs a grounder \
             that can survey the scene (objects with a `value` attribute)",
        )
        .with_operation("Planner")
    })
}

#[async_trait]
impl Planner for RulesPlanner {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "rules",
            "built-in planner for formula assembly and constraint retrieval (no LLM)",
            [],
        )
    }

    async fn plan(&self, req: &PlanRequest) -> Result<Plan> {
        let cubes = scene::cubes(&req.objects);
        let family = parse::family(&req.instruction);
        // "use the 12" names a cube before anything else: say it is not there, whatever the
        // rest of the instruction is.
        let toks = parse::tokenize(&req.instruction);
        let named: Vec<i64> = parse::used_numbers(&toks)
            .into_iter()
            .map(|(_, n)| n)
            .collect();
        if !cubes.is_empty()
            && let Some(e) = formula::missing_numbers(&named, &cubes)
        {
            return Err(e);
        }
        let family = family?;
        if let Some(e) = no_cubes(&cubes) {
            return Err(e);
        }
        match family {
            Family::Formula(spec) => formula::plan(&spec, &self.cfg, &cubes, &req.zones),
            Family::Retrieval(rules) => retrieval::plan(&rules, &self.cfg, &cubes, &req.zones),
        }
    }

    async fn replan(&self, req: &ReplanRequest) -> Result<Plan> {
        let family = parse::family(&req.context.instruction)?;
        let fb = match &req.delta {
            Delta::Feedback { text, .. } | Delta::UserMessage { text } => parse::feedback(text),
            Delta::Outcome { report } => match &report.outcome {
                ace_core::Outcome::Rejected { feedback } => parse::feedback(feedback),
                _ => parse::Feedback::default(),
            },
            _ => parse::Feedback::default(),
        };
        match family {
            Family::Formula(spec) => formula::replan(&spec, &self.cfg, req, &fb),
            Family::Retrieval(rules) => retrieval::replan(&rules, &self.cfg, req, &fb),
        }
    }
}
