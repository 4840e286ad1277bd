//! Constraint retrieval: "put the cubes smaller than 4 on the left and the others on the
//! right". With the rules its grammar read (`retrieval_grammar.rs`), sends every numbered cube
//! that satisfies one to its side, checks each move against its constraint, and revises after
//! failures and feedback.

use std::collections::BTreeSet;

use ace_core::{Delta, Error, ObjectId, Plan, ReplanRequest, ReplanScope, Result, SubGoal};

use super::config::RulesConfig;
use super::parse::{self, Feedback, Side};
use super::retrieval_grammar::{Cmp, Pred, Rule};
use super::scene::{self, Cube, Ids};

/// Which rule each numbered cube falls under, in step order (rule, then value, then id).
fn assign<'c>(
    rules: &[Rule],
    cubes: &'c [Cube],
) -> std::result::Result<Vec<(usize, &'c Cube)>, String> {
    let mut out = Vec::new();
    for c in cubes {
        let Some(v) = c.part.num() else { continue };
        let hits: Vec<usize> = rules
            .iter()
            .enumerate()
            .filter(|(_, r)| r.pred.as_ref().is_some_and(|p| p.eval(v)))
            .map(|(i, _)| i)
            .collect();
        let sides: BTreeSet<Side> = hits.iter().map(|i| rules[*i].side).collect();
        if sides.len() > 1 {
            return Err(format!(
                "{} satisfies both \"{}\" ({}) and \"{}\" ({}); the constraints overlap",
                c.text(),
                rules[hits[0]].describe(),
                rules[hits[0]].side.name(),
                rules[hits[1]].describe(),
                rules[hits[1]].side.name(),
            ));
        }
        if let Some(i) = hits.first() {
            out.push((*i, c));
        } else if let Some(rest) = rules.iter().position(|r| r.pred.is_none()) {
            out.push((rest, c));
        }
    }
    out.sort_by_key(|(rule, c)| (*rule, c.part.num(), c.id.clone()));
    Ok(out)
}

/// The symbolic check: does `cube` belong on `side` under `rules`?
fn satisfies(rules: &[Rule], side: Side, v: i64) -> bool {
    let hit = rules
        .iter()
        .find(|r| r.pred.as_ref().is_some_and(|p| p.eval(v)));
    match hit {
        Some(r) => r.side == side,
        None => rules.iter().any(|r| r.pred.is_none() && r.side == side),
    }
}

fn why(rules: &[Rule], side: Side, v: i64) -> String {
    match rules
        .iter()
        .find(|r| r.side == side && r.pred.as_ref().is_some_and(|p| p.eval(v)))
    {
        Some(r) => format!("{v} is {}", r.describe()),
        None => format!("{v} is none of the others (the rest)"),
    }
}

struct Zones {
    left: String,
    right: String,
}

impl Zones {
    fn new(cfg: &RulesConfig, zones: &[String]) -> Result<Self> {
        Ok(Zones {
            left: side_zone(&cfg.left_zone, "left", zones)?,
            right: side_zone(&cfg.right_zone, "right", zones)?,
        })
    }

    fn of(&self, side: Side) -> &str {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    fn side_of(&self, zone: &str) -> Option<Side> {
        if scene::same_zone(zone, &self.left) {
            Some(Side::Left)
        } else if scene::same_zone(zone, &self.right) {
            Some(Side::Right)
        } else {
            None
        }
    }
}

/// The configured zone, or the one zone whose name has the side's word in it.
fn side_zone(configured: &str, word: &str, zones: &[String]) -> Result<String> {
    scene::resolve_zone(configured, zones).or_else(|e| {
        let found: Vec<&String> = zones
            .iter()
            .filter(|z| scene::normalise(z).split('_').any(|w| w == word))
            .collect();
        match found.as_slice() {
            [z] => Ok((*z).clone()),
            _ => Err(e),
        }
    })
}

fn step(
    ids: &mut Ids,
    id: Option<&str>,
    rules: &[Rule],
    cube: &Cube,
    side: Side,
    zones: &Zones,
) -> SubGoal {
    let v = cube.part.num().unwrap_or_default();
    let id = match id {
        Some(old) => ids.revise(old),
        None => ids.fresh("r"),
    };
    let rationale = if satisfies(rules, side, v) {
        format!("{}, so it goes {}", why(rules, side, v), side.name())
    } else {
        format!("moved {} as you asked", side.name())
    };
    scene::goal(id, cube, zones.of(side), rationale)
}

/// `W = P(u, c)` for a retrieval instruction.
pub(crate) fn plan(
    rules: &[Rule],
    cfg: &RulesConfig,
    cubes: &[Cube],
    zones: &[String],
) -> Result<Plan> {
    let z = Zones::new(cfg, zones)?;
    let fail = |why: String| Error::perception(why).with_operation("Planner::plan");
    let hits =
        assign(rules, cubes).map_err(|w| Error::unsupported(w).with_operation("Planner::plan"))?;
    if hits.is_empty() {
        let named_missing = rules
            .iter()
            .any(|r| matches!(r.pred, Some(Pred::Cmp(Cmp::Eq, _))));
        let asked: Vec<String> = rules
            .iter()
            .filter_map(|r| match &r.pred {
                Some(Pred::Cmp(Cmp::Eq, n)) => Some(format!("the {n} cube is not on the table")),
                Some(p) => Some(format!("no cube on the table is {}", p.describe())),
                None => None,
            })
            .collect();
        let why = format!(
            "{} (numbers on the table: {})",
            asked.join("; "),
            scene::numbers_on_table(cubes)
        );
        // A cube the instruction names is missing: an error. A constraint no cube meets: the
        // task is already done, with nothing to move.
        if named_missing {
            return Err(fail(why));
        }
        return Ok(Plan::new(Vec::new()).with_message(format!("nothing to move: {why}")));
    }
    let mut ids = Ids::default();
    let mut steps = Vec::new();
    let mut in_place = Vec::new();
    for (rule, cube) in &hits {
        let side = rules[*rule].side;
        let v = cube.part.num().unwrap_or_default();
        // The symbolic check before anything moves.
        if !satisfies(rules, side, v) {
            return Err(Error::unexpected(format!(
                "{} would go {} but does not satisfy its constraint",
                cube.text(),
                side.name()
            )));
        }
        if cube
            .zone
            .as_deref()
            .is_some_and(|zn| scene::same_zone(zn, z.of(side)))
        {
            in_place.push(cube.text());
            continue;
        }
        steps.push(step(&mut ids, None, rules, cube, side, &z));
    }
    if steps.is_empty() {
        return Ok(Plan::new(Vec::new()).with_message(format!(
            "nothing to move: {} already in place",
            in_place.join(", ")
        )));
    }
    Ok(Plan::new(steps).with_message(summary(rules, &hits, &z)))
}

fn summary(rules: &[Rule], hits: &[(usize, &Cube)], z: &Zones) -> String {
    let mut parts = Vec::new();
    for (i, r) in rules.iter().enumerate() {
        let vals: Vec<String> = hits
            .iter()
            .filter(|(k, _)| *k == i)
            .filter_map(|(_, c)| c.part.num().map(|n| n.to_string()))
            .collect();
        if !vals.is_empty() {
            parts.push(format!(
                "{} to {} ({})",
                vals.join(", "),
                z.of(r.side),
                r.describe()
            ));
        }
    }
    format!("Moving {}.", parts.join("; "))
}

/// `W' = R(W, Δ)` for a retrieval task.
pub(crate) fn replan(
    rules: &[Rule],
    cfg: &RulesConfig,
    req: &ReplanRequest,
    fb: &Feedback,
) -> Result<Plan> {
    let cubes = scene::cubes(&req.context.objects);
    let z = Zones::new(cfg, &req.context.zones)?;
    let ev = scene::evidence(req);
    let mut ids = Ids::from_workflow(&req.workflow);
    let done: BTreeSet<ObjectId> = req
        .workflow
        .done()
        .filter_map(|g| g.pick.object_id.clone())
        .collect();
    let mut notes = check_done(rules, req, &cubes, &z);
    let mut plan = standing_plan(req, &cubes, &z, &ev, &mut notes);
    // A new retrieval instruction during the run replaces the remaining steps.
    let mut rules_now = rules.to_vec();
    if let Some((new_plan, new_rules)) = new_instruction(req, &cubes, &done, &ev)? {
        plan = new_plan;
        rules_now = new_rules;
        notes.push("switched to the new constraints".into());
    }
    // Lost cubes are dropped; cubes that keep failing go last so the others go first.
    plan.retain(|(_, c, _)| !ev.lost.contains(&c.id));
    plan.sort_by_key(|(_, c, _)| {
        ev.failures.get(&c.id).copied().unwrap_or(0) >= cfg.substitute_after
    });
    leave_refused(&mut plan, fb, &mut notes);
    let local = req.scope == ReplanScope::Local;
    let ctx = Revision {
        cubes: &cubes,
        done: &done,
        ev: &ev,
        rules: &rules_now,
        fb,
        local,
    };
    revise_active(&ctx, req, &mut plan, &mut notes)?;
    // A cube the task moves that can no longer be found leaves its constraint unchecked: the
    // other cubes still go where they belong, but the task is not finished when they are.
    let unchecked: Vec<String> = ev
        .lost
        .iter()
        .filter(|id| {
            req.workflow
                .done()
                .chain(req.workflow.remaining())
                .any(|g| g.pick.object_id.as_ref() == Some(*id))
        })
        .map(|id| {
            cubes
                .iter()
                .find(|c| &c.id == id)
                .map(Cube::text)
                .unwrap_or_else(|| id.clone())
        })
        .collect();
    finish(plan, &rules_now, &z, &mut ids, notes, local, &unchecked)
}

/// The steps of a revision: (old step id, cube, side).
type Planned = Vec<(Option<String>, Cube, Side)>;

/// The after-check: every done move satisfies its constraint; a note for each that does not.
fn check_done(rules: &[Rule], req: &ReplanRequest, cubes: &[Cube], z: &Zones) -> Vec<String> {
    let cube = |id: &ObjectId| cubes.iter().find(|c| &c.id == id);
    let mut notes = Vec::new();
    for g in req.workflow.done() {
        if let (Some(c), Some(side)) = (
            g.pick.object_id.as_ref().and_then(cube),
            scene::goal_zone(g).and_then(|zn| z.side_of(zn)),
        ) && let Some(v) = c.part.num()
            && !satisfies(rules, side, v)
        {
            notes.push(format!(
                "{} is {} but does not satisfy its constraint",
                c.text(),
                side.name()
            ));
        }
    }
    notes
}

/// The remaining steps as they stand; lost cubes are left out, with a note.
fn standing_plan(
    req: &ReplanRequest,
    cubes: &[Cube],
    z: &Zones,
    ev: &scene::Evidence,
    notes: &mut Vec<String>,
) -> Planned {
    let cube = |id: &ObjectId| cubes.iter().find(|c| &c.id == id);
    let mut plan: Planned = Vec::new();
    let mut lost: Vec<String> = Vec::new();
    for g in req.workflow.remaining() {
        let Some(id) = &g.pick.object_id else {
            continue;
        };
        let side = scene::goal_zone(g).and_then(|zn| z.side_of(zn));
        match (cube(id), side) {
            (Some(c), Some(side)) if !ev.lost.contains(id) => {
                plan.push((Some(g.id.clone()), c.clone(), side))
            }
            _ if ev.lost.contains(id) => lost.push(
                cube(id)
                    .map(Cube::text)
                    .unwrap_or_else(|| g.pick.text.clone()),
            ),
            _ => {}
        }
    }
    if !lost.is_empty() {
        notes.push(format!(
            "{} cannot be found, so I skip it",
            lost.join(" and ")
        ));
    }
    plan
}

/// A user message that is itself a retrieval instruction: the steps and rules it asks for.
fn new_instruction(
    req: &ReplanRequest,
    cubes: &[Cube],
    done: &BTreeSet<ObjectId>,
    ev: &scene::Evidence,
) -> Result<Option<(Planned, Vec<Rule>)>> {
    let Delta::UserMessage { text } = &req.delta else {
        return Ok(None);
    };
    let Ok(parse::Family::Retrieval(new_rules)) = parse::family(text) else {
        return Ok(None);
    };
    if new_rules.iter().all(Rule::is_blanket) {
        return Ok(None);
    }
    let pool: Vec<Cube> = cubes
        .iter()
        .filter(|c| !done.contains(&c.id) && !ev.lost.contains(&c.id))
        .cloned()
        .collect();
    let hits = assign(&new_rules, &pool)
        .map_err(|w| Error::unsupported(w).with_operation("Planner::replan"))?;
    let plan = hits
        .into_iter()
        .map(|(r, c)| (None, c.clone(), new_rules[r].side))
        .collect();
    Ok(Some((plan, new_rules)))
}

/// "Not the 3": the cubes the feedback refuses stay where they are.
fn leave_refused(plan: &mut Planned, fb: &Feedback, notes: &mut Vec<String>) {
    if fb.not_values.is_empty() {
        return;
    }
    let before = plan.len();
    plan.retain(|(_, c, _)| c.part.num().is_none_or(|v| !fb.not_values.contains(&v)));
    if plan.len() < before {
        notes.push(format!(
            "leaving {} where {} is",
            fb.not_values
                .iter()
                .map(|v| format!("the {v}"))
                .collect::<Vec<_>>()
                .join(" and "),
            if fb.not_values.len() > 1 {
                "they are"
            } else {
                "it"
            }
        ));
    }
}

/// What a revision of the active cube reads.
struct Revision<'a> {
    cubes: &'a [Cube],
    done: &'a BTreeSet<ObjectId>,
    ev: &'a scene::Evidence,
    rules: &'a [Rule],
    fb: &'a Feedback,
    local: bool,
}

/// Words from a person revise the active cube (another value, "the other one", a side, "skip
/// it", which drops its step); a failure keeps it. A local revision keeps only the active step.
fn revise_active(
    r: &Revision<'_>,
    req: &ReplanRequest,
    plan: &mut Planned,
    notes: &mut Vec<String>,
) -> Result<()> {
    let (fb, local) = (r.fb, r.local);
    let active_id = req.workflow.active().and_then(|a| a.pick.object_id.clone());
    let active_step = req.workflow.active().map(|a| a.id.clone());
    let active_pos = plan.iter().position(|(old, c, _)| {
        old.as_deref() == active_step.as_deref() || Some(&c.id) == active_id.as_ref()
    });
    let spoken = match &req.delta {
        Delta::Feedback { .. } | Delta::UserMessage { .. } => true,
        Delta::Outcome { report } => matches!(report.outcome, ace_core::Outcome::Rejected { .. }),
        _ => false,
    };
    let Some(pos) = active_pos.filter(|p| *p < plan.len() && (spoken || local)) else {
        if local && active_pos.is_none() {
            return Err(Error::unexpected("a local revision with no active step")
                .with_operation("Planner::replan"));
        }
        return Ok(());
    };
    let (old, current, side) = plan[pos].clone();
    let mut chosen = current.clone();
    let mut side_now = fb.side.unwrap_or(side);
    let taken: BTreeSet<&ObjectId> = plan
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != pos)
        .map(|(_, (_, c, _))| &c.id)
        .collect();
    let free =
        |c: &&Cube| !r.done.contains(&c.id) && !r.ev.lost.contains(&c.id) && c.id != current.id;
    if let Some(v) = fb.values.first() {
        match r
            .cubes
            .iter()
            .filter(free)
            .filter(|c| c.part.num() == Some(*v))
            .min_by_key(|c| (taken.contains(&c.id), c.id.clone()))
        {
            Some(c) => chosen = c.clone(),
            None => notes.push(format!("the {v} cube is not on the table")),
        }
    } else if fb.other || fb.is_empty() || fb.skip {
        let twin = r
            .cubes
            .iter()
            .filter(free)
            .filter(|c| c.part == current.part && !taken.contains(&c.id))
            .min_by_key(|c| c.id.clone());
        match (twin, fb.skip && !local) {
            (Some(t), false) => chosen = t.clone(),
            (None, false) if local => notes.push(format!(
                "{} is the only {} cube, so I am showing it again",
                current.text(),
                current.label
            )),
            _ => {
                notes.push(format!("leaving {} where it is", current.text()));
                plan.remove(pos);
                return Ok(());
            }
        }
    }
    if fb.side.is_none() && chosen.id != current.id {
        // The substitute goes where its own constraint says, if one does.
        if let Ok(hits) = assign(r.rules, std::slice::from_ref(&chosen))
            && let Some((k, _)) = hits.first()
        {
            side_now = r.rules[*k].side;
        }
    }
    // A substitute that had its own later step loses it: it moves now.
    plan.retain(|(_, c, _)| c.id != chosen.id || c.id == current.id);
    let pos = plan
        .iter()
        .position(|(_, c, _)| c.id == current.id)
        .unwrap_or(0);
    if pos < plan.len() {
        plan[pos] = (old, chosen, side_now);
    }
    if local {
        plan.truncate(pos + 1);
        plan.drain(..pos);
    }
    Ok(())
}

fn finish(
    plan: Vec<(Option<String>, Cube, Side)>,
    rules: &[Rule],
    z: &Zones,
    ids: &mut Ids,
    mut notes: Vec<String>,
    local: bool,
    unchecked: &[String],
) -> Result<Plan> {
    if plan.is_empty() && !unchecked.is_empty() {
        return Err(Error::unsupported(format!(
            "{} cannot be found, so I cannot tell whether it is where the instruction says: the task is not finished",
            unchecked.join(" and ")
        ))
        .with_operation("Planner::replan"));
    }
    let mut steps = Vec::new();
    for (old, c, side) in &plan {
        let v = c.part.num().unwrap_or_default();
        if !satisfies(rules, *side, v) {
            notes.push(format!(
                "{} goes {} as you asked, although {v} is not {}",
                c.text(),
                side.name(),
                rules
                    .iter()
                    .filter(|r| r.side == *side)
                    .map(Rule::describe)
                    .collect::<Vec<_>>()
                    .join(" or ")
            ));
        }
        steps.push(step(ids, old.as_deref(), rules, c, *side, z));
    }
    let mut message = if steps.is_empty() {
        "Every cube is where its constraint says.".to_string()
    } else if local {
        format!("Revised this step: {}.", steps[0].describe())
    } else {
        format!("{} step(s) left.", steps.len())
    };
    for n in notes {
        message.push_str(&format!(" Note: {n}."));
    }
    Ok(Plan::new(steps).with_message(message))
}
