//! Semantic formula assembly: choose `a op b` (and optionally `= c`) from the cubes on the
//! table, lay it out left to right in the slots, check it evaluates to the target, and revise
//! it after failures, lost cubes and feedback.

use std::collections::{BTreeMap, BTreeSet};

use ace_core::{Error, ObjectId, Plan, ReplanRequest, ReplanScope, Result, SubGoal};
use serde::Deserialize;

use super::config::RulesConfig;
use super::parse::{Feedback, FormulaSpec};
use super::scene::{self, Cube, Evidence, Ids, Part};

/// An arithmetic operator a cube can show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(try_from = "String")]
pub enum Op {
    /// `+`
    Add,
    /// `-` (also `−`)
    Sub,
    /// `×` (also `*`, `x`)
    Mul,
    /// `÷` (also `/`); only exact whole-number quotients.
    Div,
}

impl Op {
    /// The operator a symbol or word names: `+`/`plus`, `-`/`−`/`minus`, `×`/`*`/`x`/`times`,
    /// `÷`/`/`/`divided`.
    pub fn from_symbol(s: &str) -> Option<Op> {
        match s.trim().to_lowercase().as_str() {
            "+" | "plus" => Some(Op::Add),
            "-" | "−" | "–" | "minus" => Some(Op::Sub),
            "×" | "*" | "x" | "·" | "times" => Some(Op::Mul),
            "÷" | "/" | "divided" => Some(Op::Div),
            _ => None,
        }
    }

    /// The canonical symbol: `+`, `-`, `×`, `÷`.
    pub fn symbol(self) -> &'static str {
        match self {
            Op::Add => "+",
            Op::Sub => "-",
            Op::Mul => "×",
            Op::Div => "÷",
        }
    }

    /// `a op b`, when it is a whole number.
    pub fn apply(self, a: i64, b: i64) -> Option<i64> {
        match self {
            Op::Add => a.checked_add(b),
            Op::Sub => a.checked_sub(b),
            Op::Mul => a.checked_mul(b),
            Op::Div => (b != 0 && a % b == 0).then(|| a / b),
        }
    }
}

impl TryFrom<String> for Op {
    type Error = String;

    fn try_from(s: String) -> std::result::Result<Self, Self::Error> {
        Op::from_symbol(&s).ok_or_else(|| {
            format!("unknown operator `{s}`; expected one of \"+\", \"-\", \"×\", \"÷\"")
        })
    }
}

/// A position in the equation `a op b = c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Role {
    Left,
    Op,
    Right,
    Equals,
    Result,
}

impl Role {
    const ALL: [Role; 5] = [
        Role::Left,
        Role::Op,
        Role::Right,
        Role::Equals,
        Role::Result,
    ];

    fn name(self) -> &'static str {
        match self {
            Role::Left => "first operand",
            Role::Op => "operator",
            Role::Right => "second operand",
            Role::Equals => "equals sign",
            Role::Result => "result",
        }
    }

    fn default_slot(self) -> usize {
        self as usize
    }

    fn numeric(self) -> bool {
        matches!(self, Role::Left | Role::Right | Role::Result)
    }

    fn roles(full: bool) -> &'static [Role] {
        if full { &Role::ALL } else { &Role::ALL[..3] }
    }
}

/// A part of the equation that is (or is planned to be) in a slot.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Placed {
    role: Role,
    part: Part,
    cube: ObjectId,
    /// Index into the configured slots.
    slot: usize,
    /// The sub-goal that places it.
    step_id: String,
}

/// Reads the slots left to right as an equation and checks it: `Ok("3 + 4 = 7")` when it
/// evaluates to `target`, `Err(what it reads)` otherwise.
pub(crate) fn check(placed: &[(usize, Part)], target: i64) -> std::result::Result<String, String> {
    let mut parts = placed.to_vec();
    parts.sort_by_key(|(slot, _)| *slot);
    let parts: Vec<Part> = parts.into_iter().map(|(_, p)| p).collect();
    let shown = parts.iter().map(|p| p.show()).collect::<Vec<_>>().join(" ");
    let (a, op, b, c) = match parts.as_slice() {
        [Part::Num(a), Part::Op(op), Part::Num(b)] => (*a, *op, *b, None),
        [
            Part::Num(a),
            Part::Op(op),
            Part::Num(b),
            Part::Equals,
            Part::Num(c),
        ] => (*a, *op, *b, Some(*c)),
        _ => return Err(format!("\"{shown}\" is not an equation of the form a op b")),
    };
    match op.apply(a, b) {
        Some(v) if v == target && c.is_none_or(|c| c == target) => Ok(if c.is_some() {
            shown
        } else {
            format!("{shown} = {target}")
        }),
        Some(v) => Err(format!("\"{shown}\" makes {v}, not {target}")),
        None => Err(format!("\"{shown}\" has no whole-number value")),
    }
}

/// The slots, resolved against the workspace's zones.
struct Slots<'a> {
    names: &'a [String],
    zones: &'a [String],
}

impl Slots<'_> {
    fn zone(&self, slot: usize) -> Result<String> {
        let name = self.names.get(slot).ok_or_else(|| {
            Error::unsupported(format!(
                "slot {} is not configured (the rules planner has {} slots: [planner] slots)",
                slot + 1,
                self.names.len()
            ))
        })?;
        scene::resolve_zone(name, self.zones)
    }

    fn index_of(&self, zone: &str) -> Option<usize> {
        self.names.iter().position(|n| scene::same_zone(n, zone))
    }
}

/// Everything a choice of equation must respect.
#[derive(Debug, Default)]
struct Problem {
    target: i64,
    full: bool,
    op: Option<Op>,
    operands: Vec<i64>,
    explicit: Option<(i64, Op, i64)>,
    /// Parts already in their slots.
    fixed: BTreeMap<Role, (Part, ObjectId)>,
    /// Slot of each role.
    slots: BTreeMap<Role, usize>,
    /// Cube each role had, kept when its value stays.
    prefer: BTreeMap<Role, ObjectId>,
    /// Cubes that cannot be used.
    exclude: BTreeSet<ObjectId>,
    /// Values that must not be used.
    not_values: BTreeSet<i64>,
    /// Cubes used only when no other cube has the value.
    avoid: BTreeSet<ObjectId>,
    /// The equation to try first (the current plan).
    first: Option<(i64, Op, i64)>,
    /// The role and value feedback asked for ("use the 5" on the active operand).
    hint: Option<(Role, i64)>,
}

/// A chosen equation and the cubes for the roles still to place.
#[derive(Debug)]
struct Solution {
    a: i64,
    op: Op,
    b: i64,
    full: bool,
    picks: Vec<(Role, Cube)>,
}

impl Solution {
    fn describe(&self, target: i64) -> String {
        format!("{} {} {} = {target}", self.a, self.op.symbol(), self.b)
    }
}

fn part_for(role: Role, a: i64, op: Op, b: i64, target: i64) -> Part {
    match role {
        Role::Left => Part::Num(a),
        Role::Op => Part::Op(op),
        Role::Right => Part::Num(b),
        Role::Equals => Part::Equals,
        Role::Result => Part::Num(target),
    }
}

type CandidateKey = (usize, bool, i64, i64);

fn solve(p: &Problem, cubes: &[Cube], prefer_ops: &[Op]) -> std::result::Result<Solution, String> {
    let usable: Vec<&Cube> = cubes
        .iter()
        .filter(|c| !p.exclude.contains(&c.id))
        .filter(|c| c.part.num().is_none_or(|n| !p.not_values.contains(&n)))
        .collect();
    let fixed_part = |r: Role| p.fixed.get(&r).map(|(part, _)| *part);
    let ops: Vec<Op> = match (fixed_part(Role::Op), p.op) {
        (Some(Part::Op(op)), _) => vec![op],
        (_, Some(op)) => vec![op],
        _ => prefer_ops.to_vec(),
    };
    let mut values: Vec<i64> = usable.iter().filter_map(|c| c.part.num()).collect();
    values.extend(
        [Role::Left, Role::Right]
            .iter()
            .filter_map(|r| fixed_part(*r).and_then(Part::num)),
    );
    values.sort();
    values.dedup();
    // (sort key: operator rank, misses the hint, a, b) and the equation `a op b`.
    let mut candidates: Vec<(CandidateKey, (i64, Op, i64))> = Vec::new();
    if let Some(e) = p.explicit {
        candidates.push(((0, false, 0, 0), e));
    } else {
        for (rank, &op) in ops.iter().enumerate() {
            for &a in &values {
                for &b in &values {
                    if op.apply(a, b) != Some(p.target) {
                        continue;
                    }
                    let miss = p.hint.is_some_and(|(role, v)| {
                        (role == Role::Left && a != v) || (role == Role::Right && b != v)
                    });
                    candidates.push(((rank, miss, a, b), (a, op, b)));
                }
            }
        }
        candidates.sort_by_key(|(k, _)| *k);
        if let Some(first) = p.first
            && ops.contains(&first.1)
            && first.1.apply(first.0, first.2) == Some(p.target)
        {
            candidates.insert(0, ((0, false, 0, 0), first));
        }
    }
    let full_fixed = p.fixed.contains_key(&Role::Equals) || p.fixed.contains_key(&Role::Result);
    let modes: &[bool] = if p.full || full_fixed {
        if full_fixed { &[true] } else { &[true, false] }
    } else {
        &[false]
    };
    for &full in modes {
        for (_, (a, op, b)) in &candidates {
            let (a, op, b) = (*a, *op, *b);
            if !p.operands.iter().all(|v| {
                let need = p.operands.iter().filter(|x| *x == v).count();
                [a, b].iter().filter(|x| *x == v).count() >= need
            }) {
                continue;
            }
            if let Some(picks) = allocate(p, &usable, full, a, op, b) {
                return Ok(Solution {
                    a,
                    op,
                    b,
                    full,
                    picks,
                });
            }
        }
    }
    Err(why_unsolvable(p, cubes, &ops))
}

/// Distinct cubes for the free roles, or `None` when the table lacks one.
fn allocate(
    p: &Problem,
    usable: &[&Cube],
    full: bool,
    a: i64,
    op: Op,
    b: i64,
) -> Option<Vec<(Role, Cube)>> {
    let mut taken: BTreeSet<&str> = BTreeSet::new();
    let mut picks = Vec::new();
    for &role in Role::roles(full) {
        let want = part_for(role, a, op, b, p.target);
        if let Some((part, _)) = p.fixed.get(&role) {
            if *part != want {
                return None;
            }
            continue;
        }
        let mut options: Vec<&&Cube> = usable
            .iter()
            .filter(|c| c.part == want && !taken.contains(c.id.as_str()))
            .collect();
        // Healthy cubes before ones that keep failing, then the cube the role had.
        options.sort_by_key(|c| {
            (
                p.avoid.contains(&c.id),
                p.prefer.get(&role) != Some(&c.id),
                c.id.clone(),
            )
        });
        let cube = options.first()?;
        taken.insert(&cube.id);
        picks.push((role, (**cube).clone()));
    }
    Some(picks)
}

fn why_unsolvable(p: &Problem, cubes: &[Cube], ops: &[Op]) -> String {
    let mut present_ops: Vec<&str> = cubes
        .iter()
        .filter(|c| !p.exclude.contains(&c.id))
        .filter_map(|c| match c.part {
            Part::Op(op) => Some(op.symbol()),
            _ => None,
        })
        .collect();
    present_ops.sort();
    present_ops.dedup();
    let usable: Vec<Cube> = cubes
        .iter()
        .filter(|c| !p.exclude.contains(&c.id))
        .cloned()
        .collect();
    let mut why = format!(
        "{} cannot be made from the cubes on the table (numbers: {}; operators: {}",
        p.target,
        scene::numbers_on_table(&usable),
        if present_ops.is_empty() {
            "none".into()
        } else {
            present_ops.join(", ")
        }
    );
    why.push_str(&format!(
        "; allowed: {})",
        ops.iter()
            .map(|o| o.symbol())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    if let Some((a, op, b)) = p.explicit {
        why = format!(
            "{a} {} {b} cannot be laid out with the cubes on the table (numbers: {}; operators: {})",
            op.symbol(),
            scene::numbers_on_table(&usable),
            if present_ops.is_empty() {
                "none".into()
            } else {
                present_ops.join(", ")
            }
        );
    }
    let fixed: Vec<String> = Role::ALL
        .iter()
        .filter_map(|r| p.fixed.get(r).map(|(part, _)| part.show()))
        .collect();
    if !fixed.is_empty() {
        why.push_str(&format!(" with \"{}\" already placed", fixed.join(" ")));
    }
    if !p.operands.is_empty() {
        why.push_str(&format!(
            " using {}",
            p.operands
                .iter()
                .map(|n| format!("the {n}"))
                .collect::<Vec<_>>()
                .join(" and ")
        ));
    }
    why
}

/// Cubes the instruction names that are not on the table: the "use the 12" error.
pub(crate) fn missing_numbers(wanted: &[i64], cubes: &[Cube]) -> Option<Error> {
    let missing: Vec<i64> = wanted
        .iter()
        .copied()
        .filter(|v| !cubes.iter().any(|c| c.part == Part::Num(*v)))
        .collect();
    if missing.is_empty() {
        return None;
    }
    Some(
        Error::perception(format!(
            "{} not on the table (numbers on the table: {})",
            missing
                .iter()
                .map(|n| format!("the {n} cube is"))
                .collect::<Vec<_>>()
                .join(", "),
            scene::numbers_on_table(cubes)
        ))
        .with_operation("Planner"),
    )
}

fn steps_for(
    sol: &Solution,
    p: &Problem,
    slots: &Slots<'_>,
    ids: &mut Ids,
    old_ids: &BTreeMap<Role, String>,
) -> Result<Vec<SubGoal>> {
    let mut picks: Vec<&(Role, Cube)> = sol.picks.iter().collect();
    picks.sort_by_key(|(role, _)| p.slots.get(role).copied().unwrap_or(role.default_slot()));
    let eq = sol.describe(p.target);
    picks
        .into_iter()
        .map(|(role, cube)| {
            let slot = p.slots.get(role).copied().unwrap_or(role.default_slot());
            let zone = slots.zone(slot)?;
            let id = match old_ids.get(role) {
                Some(old) => ids.revise(old),
                None => ids.fresh("f"),
            };
            Ok(scene::goal(
                id,
                cube,
                &zone,
                format!("{} of {eq}, into slot {}", role.name(), slot + 1),
            ))
        })
        .collect()
}

/// `W = P(u, c)` for a formula instruction.
pub(crate) fn plan(
    spec: &FormulaSpec,
    cfg: &RulesConfig,
    cubes: &[Cube],
    zones: &[String],
) -> Result<Plan> {
    let mut wanted = spec.operands.clone();
    if let Some((a, _, b)) = spec.explicit {
        wanted.extend([a, b]);
    }
    if let Some(e) = missing_numbers(&wanted, cubes) {
        return Err(e);
    }
    let p = Problem {
        target: spec.target,
        full: spec.full,
        op: spec.op.or(spec.explicit.map(|(_, op, _)| op)),
        operands: spec.operands.clone(),
        explicit: spec.explicit,
        ..Problem::default()
    };
    let sol = solve(&p, cubes, &cfg.prefer_operators).map_err(|why| {
        Error::perception(format!("formula assembly: {why}")).with_operation("Planner::plan")
    })?;
    let slots = Slots {
        names: &cfg.slots,
        zones,
    };
    let steps = steps_for(&sol, &p, &slots, &mut Ids::default(), &BTreeMap::new())?;
    // The symbolic check before anything moves.
    let laid: Vec<(usize, Part)> = sol
        .picks
        .iter()
        .map(|(r, c)| (r.default_slot(), c.part))
        .collect();
    let shown = check(&laid, spec.target)
        .map_err(|why| Error::unexpected(format!("the chosen equation fails its check: {why}")))?;
    let mut message = format!("Assembling {shown} in {} steps.", steps.len());
    if spec.full && !sol.full {
        message.push_str(&format!(
            " The table has no spare = and {} cubes for the full equation, so only the left side \
             is laid out.",
            spec.target
        ));
    }
    Ok(Plan::new(steps).with_message(message))
}

/// The equation parts the workflow places, with their roles: done ones and remaining ones.
fn placed_parts(
    req: &ReplanRequest,
    cubes: &[Cube],
    slots: &Slots<'_>,
) -> (Vec<Placed>, Vec<Placed>) {
    let mut items: Vec<(bool, usize, Part, ObjectId, String)> = Vec::new();
    let mut collect = |g: &SubGoal, done: bool| {
        let Some(slot) = scene::goal_zone(g).and_then(|z| slots.index_of(z)) else {
            return;
        };
        let id = g.pick.object_id.clone().unwrap_or_default();
        let part = cubes
            .iter()
            .find(|c| c.id == id)
            .map(|c| c.part)
            // A lost cube may be gone from memory; its text still says what it showed.
            .or_else(|| g.pick.text.split_whitespace().nth(1).and_then(Part::parse));
        if let Some(part) = part {
            items.push((done, slot, part, id, g.id.clone()));
        }
    };
    for g in req.workflow.done() {
        collect(g, true);
    }
    for g in req.workflow.remaining() {
        collect(g, false);
    }
    items.sort_by_key(|(_, slot, ..)| *slot);
    let (mut seen_op, mut seen_eq, mut seen_left) = (false, false, false);
    let mut done = Vec::new();
    let mut remaining = Vec::new();
    for (is_done, slot, part, cube, step_id) in items {
        let role = match part {
            Part::Op(_) => {
                seen_op = true;
                Role::Op
            }
            Part::Equals => {
                seen_eq = true;
                Role::Equals
            }
            Part::Num(_) if seen_eq => Role::Result,
            Part::Num(_) if seen_op || seen_left => Role::Right,
            Part::Num(_) => {
                seen_left = true;
                Role::Left
            }
        };
        let p = Placed {
            role,
            part,
            cube,
            slot,
            step_id,
        };
        if is_done {
            done.push(p);
        } else {
            remaining.push(p);
        }
    }
    (done, remaining)
}

/// What the revision is about, for the message.
fn reason(req: &ReplanRequest, cubes: &[Cube], lost_ids: &[ObjectId]) -> String {
    let name = |id: &ObjectId| {
        cubes
            .iter()
            .find(|c| &c.id == id)
            .map(Cube::text)
            .unwrap_or_else(|| id.clone())
    };
    if !lost_ids.is_empty() {
        return format!(
            "{} cannot be found",
            lost_ids.iter().map(name).collect::<Vec<_>>().join(" and ")
        );
    }
    match &req.delta {
        ace_core::Delta::Outcome { report } => {
            format!("step `{}` ended {}", report.step_id, report.outcome.name())
        }
        ace_core::Delta::Feedback { text, .. } | ace_core::Delta::UserMessage { text } => {
            format!("you said \"{}\"", text.trim())
        }
        ace_core::Delta::SceneChange { description } => description.clone(),
        _ => "the workspace changed".into(),
    }
}

/// `W' = R(W, Δ)` for a formula task.
pub(crate) fn replan(
    spec: &FormulaSpec,
    cfg: &RulesConfig,
    req: &ReplanRequest,
    fb: &Feedback,
) -> Result<Plan> {
    let cubes = scene::cubes(&req.context.objects);
    let ev = scene::evidence(req);
    let slots = Slots {
        names: &cfg.slots,
        zones: &req.context.zones,
    };
    let (done, remaining) = placed_parts(req, &cubes, &slots);
    let mut ids = Ids::from_workflow(&req.workflow);
    let active = req.workflow.active().cloned();
    let active_placed = active
        .as_ref()
        .and_then(|a| remaining.iter().find(|p| p.step_id == a.id))
        .cloned();
    if req.scope == ReplanScope::Local
        && let (Some(active), Some(ap)) = (&active, &active_placed)
    {
        return replan_local(
            spec, req, fb, &cubes, &ev, &slots, &done, &remaining, active, ap,
        );
    }

    let mut p = Problem {
        target: fb.target.unwrap_or(spec.target),
        full: spec.full
            || done
                .iter()
                .chain(&remaining)
                .any(|x| x.role == Role::Equals),
        op: fb.op.or(spec.op),
        operands: if !fb.values.is_empty() {
            fb.values.clone()
        } else if fb.target.is_some() {
            Vec::new()
        } else {
            spec.operands.clone()
        },
        // An explicit equation stands until the user asks for something else.
        explicit: if fb.is_empty() { spec.explicit } else { None },
        ..Problem::default()
    };
    if p.explicit.is_some() && p.op.is_none() {
        p.op = spec.explicit.map(|(_, op, _)| op);
    }
    for d in &done {
        p.fixed.insert(d.role, (d.part, d.cube.clone()));
        p.exclude.insert(d.cube.clone());
        p.slots.insert(d.role, d.slot);
    }
    for r in &remaining {
        p.slots.insert(r.role, r.slot);
        p.prefer.insert(r.role, r.cube.clone());
    }
    p.exclude.extend(ev.lost.iter().cloned());
    p.not_values.extend(fb.not_values.iter().copied());
    for (id, n) in &ev.failures {
        if *n >= cfg.substitute_after {
            p.avoid.insert(id.clone());
        }
    }
    if let Some(ap) = &active_placed {
        if fb.other {
            p.exclude.insert(ap.cube.clone());
            p.prefer.remove(&ap.role);
        }
        if let Some(v) = fb.values.first()
            && matches!(ap.role, Role::Left | Role::Right)
        {
            p.hint = Some((ap.role, *v));
        }
        if let Some(n) = fb.slot.filter(|n| *n >= 1) {
            let to = n - 1;
            let from = ap.slot;
            // Whoever had that slot takes the active role's old one.
            for (role, slot) in p.slots.iter_mut() {
                if *slot == to && *role != ap.role && !p.fixed.contains_key(role) {
                    *slot = from;
                }
            }
            p.slots.insert(ap.role, to);
        }
    }
    // The current plan is tried first, so a failure re-issues it with a substitute cube.
    let whole: BTreeMap<Role, Part> = done
        .iter()
        .chain(&remaining)
        .map(|x| (x.role, x.part))
        .collect();
    if let (Some(Part::Num(a)), Some(Part::Op(op)), Some(Part::Num(b))) = (
        whole.get(&Role::Left),
        whole.get(&Role::Op),
        whole.get(&Role::Right),
    ) {
        p.first = Some((*a, *op, *b));
    }
    let old_ids: BTreeMap<Role, String> = remaining
        .iter()
        .map(|r| (r.role, r.step_id.clone()))
        .collect();
    let lost_ids: Vec<ObjectId> = remaining
        .iter()
        .filter(|r| ev.lost.contains(&r.cube))
        .map(|r| r.cube.clone())
        .collect();
    let why = reason(req, &cubes, &lost_ids);

    if let Some(e) = missing_numbers(&fb.values, &cubes) {
        // Asked for a cube that is not there: keep the plan and say so.
        return keep(req, &mut ids, e.message());
    }
    match solve(&p, &cubes, &cfg.prefer_operators) {
        Ok(sol) => {
            let steps = steps_for(&sol, &p, &slots, &mut ids, &old_ids)?;
            let before = check(
                &done
                    .iter()
                    .chain(&remaining)
                    .map(|x| (x.slot, x.part))
                    .collect::<Vec<_>>(),
                p.target,
            );
            let mut laid: Vec<(usize, Part)> = done.iter().map(|d| (d.slot, d.part)).collect();
            laid.extend(
                sol.picks
                    .iter()
                    .map(|(r, c)| (p.slots.get(r).copied().unwrap_or(r.default_slot()), c.part)),
            );
            let after = check(&laid, p.target).map_err(|w| {
                Error::unexpected(format!("the revised equation fails its check: {w}"))
            })?;
            let message = if steps.is_empty() {
                format!("{after} is complete.")
            } else {
                match before {
                    Ok(b) if b == after => {
                        format!("Re-issuing {} step(s) of {after} ({why}).", steps.len())
                    }
                    _ => format!("Revised to {after} ({why})."),
                }
            };
            Ok(Plan::new(steps).with_message(message))
        }
        Err(why_not) => {
            let user = matches!(
                req.delta,
                ace_core::Delta::UserMessage { .. } | ace_core::Delta::Feedback { .. }
            );
            if user && lost_ids.is_empty() {
                keep(req, &mut ids, &why_not)
            } else {
                Err(
                    Error::perception(format!("formula assembly cannot go on ({why}): {why_not}"))
                        .with_operation("Planner::replan"),
                )
            }
        }
    }
}

/// Re-issues the remaining steps unchanged (fresh ids) with a message saying why.
pub(crate) fn keep(req: &ReplanRequest, ids: &mut Ids, why: &str) -> Result<Plan> {
    let mut steps = Vec::new();
    for g in req.workflow.remaining() {
        let mut g = g.clone();
        g.id = ids.revise(&g.id);
        steps.push(g);
    }
    Ok(Plan::new(steps).with_message(format!("I kept the plan: {why}.")))
}

#[allow(clippy::too_many_arguments)]
fn replan_local(
    spec: &FormulaSpec,
    req: &ReplanRequest,
    fb: &Feedback,
    cubes: &[Cube],
    ev: &Evidence,
    slots: &Slots<'_>,
    done: &[Placed],
    remaining: &[Placed],
    active: &SubGoal,
    ap: &Placed,
) -> Result<Plan> {
    let mut ids = Ids::from_workflow(&req.workflow);
    let mut notes: Vec<String> = Vec::new();
    let mut part = ap.part;
    if let Some(v) = fb.values.first() {
        if ap.role.numeric() {
            if let Some(e) = missing_numbers(&[*v], cubes) {
                notes.push(e.message().to_string());
            } else {
                part = Part::Num(*v);
            }
        } else {
            notes.push(format!(
                "this step places the {}, not a number",
                ap.role.name()
            ));
        }
    }
    if let Some(op) = fb.op {
        if ap.role == Role::Op {
            part = Part::Op(op);
        } else if fb.values.is_empty() {
            notes.push(format!(
                "this step places the {}, not the operator",
                ap.role.name()
            ));
        }
    }
    let slot = fb
        .slot
        .filter(|n| *n >= 1)
        .map(|n| n - 1)
        .unwrap_or(ap.slot);
    // Cubes in the slots already and cubes later steps need are taken; a rejected cube is out
    // when the human asked for another (or said nothing the planner understands).
    let placed: BTreeSet<&ObjectId> = done.iter().map(|d| &d.cube).collect();
    let reserved: BTreeSet<&ObjectId> = remaining
        .iter()
        .filter(|r| r.step_id != ap.step_id)
        .map(|r| &r.cube)
        .collect();
    let different = fb.other || fb.is_empty();
    let options: Vec<&Cube> = cubes
        .iter()
        .filter(|c| c.part == part && !placed.contains(&c.id) && !ev.lost.contains(&c.id))
        .collect();
    let pick = |allow_same: bool, allow_reserved: bool| {
        options
            .iter()
            .filter(|c| allow_same || c.id != ap.cube)
            .filter(|c| allow_reserved || !reserved.contains(&c.id))
            .min_by_key(|c| (ev.rejected.contains(&c.id), c.id.clone()))
            .copied()
    };
    let chosen = if different {
        pick(false, false).or_else(|| {
            notes.push(format!(
                "there is no other {} cube on the table, so I am showing the same cube again",
                part.show()
            ));
            pick(true, false)
        })
    } else {
        // The current cube keeps its place when it already shows the wanted part.
        options
            .iter()
            .find(|c| c.id == ap.cube)
            .copied()
            .or_else(|| pick(true, false))
    };
    let chosen = match chosen.or_else(|| pick(true, true)) {
        Some(c) => {
            if reserved.contains(&c.id) {
                notes.push(format!("{} was meant for a later step", c.text()));
            }
            c.clone()
        }
        None => cubes
            .iter()
            .find(|c| c.id == ap.cube)
            .cloned()
            .ok_or_else(|| {
                Error::perception(format!(
                    "no {} cube is left on the table for the {}",
                    part.show(),
                    ap.role.name()
                ))
                .with_operation("Planner::replan")
            })?,
    };
    let zone = slots.zone(slot)?;
    // The symbolic check of what the slots will read once this and the later steps are done.
    let mut laid: Vec<(usize, Part)> = done.iter().map(|d| (d.slot, d.part)).collect();
    laid.push((slot, chosen.part));
    laid.extend(
        remaining
            .iter()
            .filter(|r| r.step_id != ap.step_id)
            .map(|r| (r.slot, r.part)),
    );
    let target = spec.target;
    let verdict = check(&laid, target);
    let rationale = match &verdict {
        Ok(eq) => format!(
            "{} of {eq}, into slot {} (revised)",
            ap.role.name(),
            slot + 1
        ),
        Err(_) => format!("{} into slot {} (as you asked)", ap.role.name(), slot + 1),
    };
    let step = scene::goal(ids.revise(&active.id), &chosen, &zone, rationale);
    let mut message = format!(
        "Revised this step: pick {}, place into {zone}.",
        chosen.text()
    );
    for n in &notes {
        message.push_str(&format!(" Note: {n}."));
    }
    if let Err(w) = verdict {
        message.push_str(&format!(
            " Warning: with the remaining steps the slots will read {w}; say \"fix the \
             equation\" while the task runs and I will revise the remaining steps."
        ));
    }
    Ok(Plan::new(vec![step]).with_message(message))
}
