//! What the planner knows about the table: the cubes and their values, the zones by normalised
//! name, which cubes are gone or keep failing (from the step reports), and fresh step ids.

use std::collections::{BTreeMap, BTreeSet};

use ace_core::{
    Delta, Error, ObjectId, ObjectQuery, ObjectRecord, Outcome, PlaceSpec, ReplanRequest, Result,
    SubGoal,
};

use super::formula::Op;
use super::parse;

/// What a cube shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Part {
    Num(i64),
    Op(Op),
    Equals,
}

impl Part {
    /// Reads a cube's value text: `"7"`, `"seven"`, `"+"`, `"−"`, `"x"`, `"="`.
    pub(crate) fn parse(value: &str) -> Option<Part> {
        let v = value.trim();
        if v == "=" || v.eq_ignore_ascii_case("equals") {
            return Some(Part::Equals);
        }
        if let Some(op) = Op::from_symbol(v) {
            return Some(Part::Op(op));
        }
        parse::number_from_str(v).map(Part::Num)
    }

    pub(crate) fn num(self) -> Option<i64> {
        match self {
            Part::Num(n) => Some(n),
            _ => None,
        }
    }

    pub(crate) fn show(self) -> String {
        match self {
            Part::Num(n) => n.to_string(),
            Part::Op(op) => op.symbol().to_string(),
            Part::Equals => "=".to_string(),
        }
    }
}

/// A cube on the table.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Cube {
    pub id: ObjectId,
    pub part: Part,
    /// The value as the scene spells it, for the grounding text.
    pub label: String,
    /// The zone it lies in, when memory knows.
    pub zone: Option<String>,
}

impl Cube {
    /// `"the 7 cube"`.
    pub(crate) fn text(&self) -> String {
        format!("the {} cube", self.label)
    }
}

/// The cubes among the objects in memory, sorted by id (memory's order, made explicit so the
/// choice never depends on how a caller ordered the list).
pub(crate) fn cubes(objects: &[ObjectRecord]) -> Vec<Cube> {
    let mut out: Vec<Cube> = objects
        .iter()
        .filter(|o| !o.is_zone())
        .filter_map(|o| {
            let label = o
                .attributes
                .get("value")
                .cloned()
                .or_else(|| o.name.split_whitespace().next().map(str::to_string))?;
            let part = Part::parse(&label)?;
            Some(Cube {
                id: o.id.clone(),
                part,
                label: label.trim().to_string(),
                zone: o.zone.clone(),
            })
        })
        .collect();
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

/// The numbers on the table, for error messages: `"1, 2, 3"`.
pub(crate) fn numbers_on_table(cubes: &[Cube]) -> String {
    let mut n: Vec<i64> = cubes.iter().filter_map(|c| c.part.num()).collect();
    n.sort();
    n.dedup();
    if n.is_empty() {
        return "none".into();
    }
    n.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")
}

/// Case, `_`, `-`, repeated spaces and a leading "the" ignored: `slot_1` == `Slot 1`
/// ([`ace_core::zone::zone_key`]).
pub(crate) fn normalise(name: &str) -> String {
    ace_core::zone::zone_key(name)
}

/// The workspace zone `wanted` means, spelled exactly as the workspace spells it.
///
/// With no zones known (a grounder that cannot survey), the name is used as configured.
pub(crate) fn resolve_zone(wanted: &str, zones: &[String]) -> Result<String> {
    if zones.is_empty() {
        return Ok(wanted.to_string());
    }
    let w = normalise(wanted);
    if let Some(z) = zones.iter().find(|z| normalise(z) == w) {
        return Ok(z.clone());
    }
    Err(Error::perception(format!(
        "the workspace has no zone `{wanted}` (zones: {}); set the rules planner's zone keys \
         to match the scene",
        zones.join(", ")
    ))
    .with_operation("Planner"))
}

/// Whether two zone names mean the same zone.
pub(crate) fn same_zone(a: &str, b: &str) -> bool {
    ace_core::zone::same_zone(a, b)
}

/// A pick-and-place sub-goal for a cube into a zone.
pub(crate) fn goal(id: String, cube: &Cube, zone: &str, rationale: String) -> SubGoal {
    SubGoal {
        id,
        pick: ObjectQuery::object(cube.id.clone(), cube.text()),
        place: PlaceSpec::Zone {
            name: zone.to_string(),
        },
        rationale,
    }
}

/// The zone a sub-goal places into, if it places into a zone.
pub(crate) fn goal_zone(g: &SubGoal) -> Option<&str> {
    match &g.place {
        PlaceSpec::Zone { name } => Some(name),
        _ => None,
    }
}

/// What the step reports say about the cubes.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Evidence {
    /// Cubes that cannot be found any more.
    pub lost: BTreeSet<ObjectId>,
    /// Failed executions per cube (missed, dropped, misplaced, faults).
    pub failures: BTreeMap<ObjectId, u32>,
    /// Cubes a human rejected.
    pub rejected: BTreeSet<ObjectId>,
}

/// Reads the history (and the delta, in case the history lacks it) for lost and failing cubes.
pub(crate) fn evidence(req: &ReplanRequest) -> Evidence {
    let by_step: BTreeMap<&str, &SubGoal> = req
        .workflow
        .steps()
        .iter()
        .map(|s| (s.goal.id.as_str(), &s.goal))
        .collect();
    let object = |step: &str| by_step.get(step).and_then(|g| g.pick.object_id.clone());
    let mut e = Evidence::default();
    let mut reports: Vec<&ace_core::StepReport> = req.history.iter().collect();
    if let Delta::Outcome { report } = &req.delta
        && !req.history.contains(report)
    {
        reports.push(report);
    }
    for r in reports {
        let Some(id) = object(&r.step_id) else {
            continue;
        };
        match &r.outcome {
            Outcome::Succeeded { .. } => {}
            Outcome::TargetLost => {
                e.lost.insert(id);
            }
            Outcome::Rejected { .. } => {
                e.rejected.insert(id);
            }
            // Every other outcome is a failure of the cube's step.
            _ => *e.failures.entry(id).or_default() += 1,
        }
    }
    if let Delta::SceneChange { description } = &req.delta {
        // The engine names the step in backticks: "the object for step `f2` (...) cannot be
        // found"; a description naming an object id works too.
        for (k, piece) in description.split('`').enumerate() {
            if k % 2 == 1 {
                if let Some(id) = object(piece) {
                    e.lost.insert(id);
                } else if req.context.objects.iter().any(|o| o.id == piece) {
                    e.lost.insert(piece.to_string());
                }
            }
        }
    }
    // A cube the workflow names that memory no longer lists is gone too.
    if !req.context.objects.is_empty() {
        for s in req.workflow.steps() {
            if let Some(id) = &s.goal.pick.object_id
                && !req.context.objects.iter().any(|o| &o.id == id)
            {
                e.lost.insert(id.clone());
            }
        }
    }
    e
}

/// Hands out step ids unique within the task: `f1`, `f2`, …; revisions of `f2` are `f2-r1`,
/// `f2-r2`, ….
#[derive(Debug, Default)]
pub(crate) struct Ids {
    taken: BTreeSet<String>,
}

impl Ids {
    /// Ids already used by a workflow (done and superseded steps included).
    pub(crate) fn from_workflow(w: &ace_core::Workflow) -> Self {
        Ids {
            taken: w.steps().iter().map(|s| s.goal.id.clone()).collect(),
        }
    }

    /// `prefix` + the first free number from 1.
    pub(crate) fn fresh(&mut self, prefix: &str) -> String {
        let mut n = 1;
        loop {
            let id = format!("{prefix}{n}");
            if self.taken.insert(id.clone()) {
                return id;
            }
            n += 1;
        }
    }

    /// A revision of step `base`: `base-rN` for the first free N.
    pub(crate) fn revise(&mut self, base: &str) -> String {
        let root = match base.rsplit_once("-r") {
            Some((root, n)) if !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()) => root,
            _ => base,
        };
        let mut n = 1;
        loop {
            let id = format!("{root}-r{n}");
            if self.taken.insert(id.clone()) {
                return id;
            }
            n += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zones_match_by_normalised_name() {
        let zones = vec!["slot_1".to_string(), "Left-Area".to_string()];
        assert_eq!(resolve_zone("slot 1", &zones).unwrap(), "slot_1");
        assert_eq!(resolve_zone("left area", &zones).unwrap(), "Left-Area");
        let e = resolve_zone("slot 2", &zones).unwrap_err();
        assert!(e.message().contains("slot_1"), "{e}");
        assert_eq!(resolve_zone("slot 2", &[]).unwrap(), "slot 2");
    }

    #[test]
    fn ids_are_unique() {
        let mut ids = Ids::default();
        assert_eq!(ids.fresh("f"), "f1");
        assert_eq!(ids.fresh("f"), "f2");
        assert_eq!(ids.revise("f2"), "f2-r1");
        assert_eq!(ids.revise("f2-r1"), "f2-r2");
        assert_eq!(ids.revise("f2"), "f2-r3");
    }

    #[test]
    fn parts() {
        assert_eq!(Part::parse("7"), Some(Part::Num(7)));
        assert_eq!(Part::parse("−"), Some(Part::Op(Op::Sub)));
        assert_eq!(Part::parse("x"), Some(Part::Op(Op::Mul)));
        assert_eq!(Part::parse("="), Some(Part::Equals));
        assert_eq!(Part::parse("?"), None);
    }
}
