//! Which task family an instruction is, and the refusal of what cannot be read exactly. The
//! rules planner's language is a small pipeline: the lexer (`lexer.rs`) → one grammar per
//! family (`formula_grammar.rs`, `retrieval_grammar.rs`) → per-family planning (`formula.rs`,
//! `retrieval.rs`) → `planner.rs`; feedback has its own reader (`feedback.rs`).
//!
//! Everything here is keyword matching over a normalised token stream, on purpose: it is
//! deterministic, needs no model, and every phrasing it accepts is listed in the tests.

use ace_core::{Error, Result};

pub(crate) use super::feedback::*;
pub(crate) use super::formula_grammar::*;
pub(crate) use super::lexer::*;

/// The rules planner's answer to "what is this instruction?".
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Family {
    Formula(FormulaSpec),
    Retrieval(Vec<super::retrieval_grammar::Rule>),
}

/// The error for an instruction outside the two families.
pub(crate) fn unsupported(instruction: &str, why: &str) -> Error {
    Error::unsupported(format!(
        "the rules planner cannot carry out \"{}\": {why}. It knows the paper's two task \
         families: semantic formula assembly (e.g. \"make an equation that equals 7\") and \
         constraint retrieval (e.g. \"put the cubes smaller than 4 on the left and the others \
         on the right\"). For other instructions use an LLM planner: [planner] kind = \"openai\"",
        instruction.trim()
    ))
    .with_operation("Planner::plan")
}

/// Classifies an instruction and parses it.
pub(crate) fn family(instruction: &str) -> Result<Family> {
    let toks = tokenize(instruction);
    if toks.is_empty() {
        return Err(unsupported(instruction, "the instruction is empty"));
    }
    if let Some(why) = inexact(instruction, &toks) {
        return Err(unsupported(instruction, &why));
    }
    let family = family_of(instruction, &toks)?;
    if let Family::Retrieval(rules) = &family {
        if let Some((_, n)) = counts(&toks).first() {
            return Err(unsupported(
                instruction,
                &format!(
                    "it asks for {n} cubes but not which; say which (e.g. \"the cubes smaller than 4\")"
                ),
            ));
        }
        let toks = super::retrieval_grammar::normalise(&toks);
        if let Some(words) = super::retrieval_grammar::dangling_comparison(&toks) {
            return Err(unsupported(
                instruction,
                &format!(
                    "\"{words}\" compares with no number; say which number (e.g. \"4 or more\")"
                ),
            ));
        }
        if let Some(n) = super::retrieval_grammar::unused_number(&toks, rules) {
            return Err(unsupported(
                instruction,
                &format!(
                    "it could not be read which cubes the number {n} selects (try \"put the cubes smaller than {n} on the left and the others on the right\")"
                ),
            ));
        }
    }
    Ok(family)
}

/// What the cube world cannot hold exactly: fractions, negative numbers, numbers too large
/// for any arithmetic here. The planner refuses rather than round, drop a sign or a bound.
pub(crate) fn inexact(instruction: &str, toks: &[Tok]) -> Option<String> {
    let chars: Vec<char> = instruction.chars().collect();
    for w in chars.windows(3) {
        if w[0].is_ascii_digit() && matches!(w[1], '.' | ',') && w[2].is_ascii_digit() {
            return Some("it has a fractional number; the cubes hold whole numbers".into());
        }
    }
    if has_word(toks, &["half", "halves", "quarter", "quarters", "point"]) {
        return Some("it has a fractional number; the cubes hold whole numbers".into());
    }
    for (i, t) in toks.iter().enumerate() {
        if let Tok::Word(w) = t
            && w.chars().all(|c| c.is_ascii_digit())
        {
            return Some(format!("the number {w} is too large"));
        }
        if let Tok::Num(n) = t
            && n.unsigned_abs() > 1_000_000
        {
            return Some(format!("the number {n} is too large"));
        }
        let sign = matches!(t, Tok::Sym('-')) || t.is_word("negative") || t.is_word("minus");
        let operand_before = i > 0 && toks[i - 1].num().is_some();
        if sign && !operand_before && toks.get(i + 1).is_some_and(|n| n.num().is_some()) {
            return Some("it has a negative number; the cubes hold 0 to 9 and the equations here are read as written".into());
        }
    }
    None
}

pub(crate) fn family_of(instruction: &str, toks: &[Tok]) -> Result<Family> {
    let toks = toks.to_vec();
    let formula_noun = has_word(&toks, &FORMULA_NOUNS);
    let rules = super::retrieval_grammar::parse_rules(&toks);
    let has_constraint = rules
        .as_ref()
        .is_ok_and(|r| r.iter().any(|r| !r.is_blanket()));
    // A side of the table means retrieval, unless the sides only say where the cubes for an
    // equation lie ("make an equation from the cubes on the left").
    if mentions_side(&toks) && (has_constraint || !formula_noun) {
        return match rules {
            Ok(r) if !r.is_empty() => Ok(Family::Retrieval(r)),
            Ok(_) => Err(unsupported(
                instruction,
                "it names a side of the table but no cubes to move there",
            )),
            Err(why) => Err(unsupported(instruction, &why)),
        };
    }
    if formula_noun || looks_like_formula(&toks) {
        return formula_spec(instruction, &toks).map(Family::Formula);
    }
    if has_constraint || super::retrieval_grammar::mentions_constraint(&toks) {
        return Err(unsupported(
            instruction,
            "it says which cubes but not where they go (say \"on the left\" or \"on the right\")",
        ));
    }
    Err(unsupported(
        instruction,
        "it is neither an equation to assemble nor cubes to sort by a constraint",
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rules::formula::Op;

    #[test]
    fn tokens_and_numbers() {
        assert_eq!(
            tokenize("3+4=7"),
            [
                Tok::Num(3),
                Tok::Sym('+'),
                Tok::Num(4),
                Tok::Sym('='),
                Tok::Num(7)
            ]
        );
        assert_eq!(tokenize("twenty-one")[0], Tok::Num(21));
        assert_eq!(tokenize("Twelve")[0], Tok::Num(12));
        assert_eq!(tokenize("the 4th slot")[1], Tok::Ord(4));
        assert_eq!(tokenize("not that one").len(), 3);
        assert!(matches!(tokenize("not that one")[2], Tok::Word(_)));
        assert_eq!(tokenize("the one cube")[1], Tok::Num(1));
        assert_eq!(tokenize("equals one")[1], Tok::Num(1));
        assert_eq!(tokenize("isn't")[1], Tok::Word("not".into()));
        assert_eq!(tokenize("x <= 4")[1], Tok::Sym('≤'));
        assert_eq!(tokenize("left-hand side")[0], Tok::Word("left".into()));
        assert_eq!(number_from_str("7"), Some(7));
        assert_eq!(number_from_str("seven"), Some(7));
        assert_eq!(number_from_str("+"), None);
    }

    #[test]
    fn feedback_parses() {
        let f = feedback("use the 5 instead");
        assert_eq!(f.values, [5]);
        let f = feedback("no, the other one");
        assert!(f.other && f.values.is_empty(), "{f:?}");
        assert!(feedback("not that one").other);
        assert_eq!(feedback("put it in slot 4").slot, Some(4));
        assert_eq!(feedback("put it in the fourth slot").slot, Some(4));
        assert_eq!(feedback("use minus").op, Some(Op::Sub));
        assert_eq!(feedback("not the 3, the 5").not_values, [3]);
        assert_eq!(feedback("not the 3, the 5").values, [5]);
        assert_eq!(feedback("put it on the right").side, Some(Side::Right));
        assert!(feedback("skip it").skip);
        assert_eq!(feedback("skip the 3").not_values, [3]);
        assert_eq!(feedback("make it equal 5").target, Some(5));
        assert!(feedback("hello there").is_empty());
    }
}
