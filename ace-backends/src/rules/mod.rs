//! `[planner] kind = "rules"`: the built-in planner for the paper's two task families, so the
//! closed loop runs with no LLM.
//!
//! - **Semantic formula assembly** — "make an equation that equals 7": two operands and an
//!   operator are chosen from the cubes on the table (objects with `kind = "digit"` or
//!   `"operator"` and a `value` such as `"7"`, `"+"`, `"-"`, `"×"`, `"="`) and placed left to
//!   right into the assembly slots: first operand → slot 1, operator → slot 2, second operand →
//!   slot 3. An instruction that spells out a full equation ("3 + 4 = 7", "a full equation")
//!   adds `=` → slot 4 and the result → slot 5 when the table has those cubes. The choice is
//!   deterministic: operators in `prefer_operators` order, then the smallest first operand.
//! - **Constraint retrieval** — "put the cubes smaller than 4 on the left and the others on
//!   the right": one step per numbered cube that a constraint selects, onto the left or the
//!   right zone. Constraints: smaller/less/below/under/fewer, larger/greater/bigger/more/
//!   above/over, at most/at least/up to, "4 or less"/"4 or more", equal/exactly, not/other
//!   than/except, even/odd/prime, between/from…to, multiples of, combined with and/or; "the
//!   rest"/"the others"/"everything else"/"otherwise" for the complement; either side first;
//!   one side only (then only the cubes it selects move).
//!
//! Numbers may be digits or words ("seven", "twelve", "twenty-one"); the nouns and verbs have
//! synonyms (equation/formula/expression/sum; make/build/form/assemble/create;
//! cubes/blocks/numbers). Zones are matched by normalised name, so `slot_1` and `slot 1`
//! are the same zone, and every step names the zone as the workspace spells it.
//!
//! Every plan passes a symbolic check before it is returned (the slots read an equation that
//! evaluates to the target; each cube satisfies the constraint of its side), and revisions
//! check the done steps again. An instruction outside both families is an
//! [`ErrorKind::Unsupported`](ace_core::ErrorKind) error that names them and points at
//! `[planner] kind = "openai"`; a cube the instruction names that is not on the table ("use
//! the 12") is an [`ErrorKind::Perception`](ace_core::ErrorKind) error saying so.
//!
//! **Revisions** (`replan`) are worked out from the request alone:
//! - after a failure or a lost cube (global scope) the remaining steps are re-issued, with
//!   another cube of the same value for a cube that is gone or failed `substitute_after`
//!   times; when no twin exists the equation is chosen again around the done steps;
//! - after feedback — "use the 5 instead", "no, the other one", "not that one", "put it in
//!   slot 4", "use minus", "put it on the right", "skip the 3" — the active step (local
//!   scope) or every remaining step (global scope) is revised. A local correction that breaks
//!   the equation is honoured (the human decides) and the message warns and says how to get
//!   the rest revised.
//!
//! Sub-goal ids are `f1`, `f2`, … (formula) and `r1`, `r2`, … (retrieval); a revision of `f2`
//! is `f2-r1`, then `f2-r2`.

mod config;
mod feedback;
mod formula;
mod formula_grammar;
mod lexer;
#[cfg(test)]
mod paraphrase_tests;
mod parse;
mod planner;
mod retrieval;
mod retrieval_grammar;
mod scene;
#[cfg(test)]
mod tests;

use ace_core::Registry;

pub use config::RulesConfig;
pub use formula::Op;
pub use planner::RulesPlanner;

/// The value a formula-assembly instruction asks for ("make an equation that equals 7" → 7);
/// `None` for other instructions. Scorers use it to judge an episode.
pub fn formula_target(instruction: &str) -> Option<i64> {
    match parse::family(instruction) {
        Ok(parse::Family::Formula(spec)) => Some(spec.target),
        _ => None,
    }
}

/// For a constraint-retrieval instruction, the side (`"left"` or `"right"`) each numbered cube
/// must end on, by value (`None`: the instruction does not move it); `None` for other
/// instructions. Scorers use it to judge an episode against the ground truth.
pub fn retrieval_sides(instruction: &str) -> Option<impl Fn(i64) -> Option<&'static str>> {
    match parse::family(instruction) {
        Ok(parse::Family::Retrieval(rules)) => {
            Some(move |v: i64| retrieval_grammar::side_for(&rules, v))
        }
        _ => None,
    }
}

/// Registers `[planner] kind = "rules"` with its typed config, [`RulesConfig`].
pub fn register(registry: &mut Registry) {
    registry.planner("rules", |cfg: RulesConfig, _| {
        Ok(Box::new(RulesPlanner::new(cfg)?))
    });
}
