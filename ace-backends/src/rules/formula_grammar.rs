//! The formula grammar: what a formula instruction asks for — the target ("equals 7", "= 7",
//! "seven should be the result"), an operator or a number of cubes asked for, a full equation
//! spelled out ("3 + 4 = 7") — read from the lexer's tokens.

use ace_core::{Error, Result};

use super::formula::Op;
use super::lexer::*;
use super::parse::unsupported;

/// What a formula instruction asks for.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub(crate) struct FormulaSpec {
    /// The number the equation must equal.
    pub target: i64,
    /// `a op b`, when the instruction spells the equation out ("build 3 + 4").
    pub explicit: Option<(i64, Op, i64)>,
    /// Whether to lay out `= result` too (a full equation "3 + 4 = 7").
    pub full: bool,
    /// The operator the instruction insists on ("with minus", "a sum").
    pub op: Option<Op>,
    /// Operands the instruction insists on ("using the 5").
    pub operands: Vec<i64>,
}

/// "make 7", "3 + 4", "= 7", "seven should be the result": formula without the word "equation".
pub(crate) fn looks_like_formula(toks: &[Tok]) -> bool {
    let has_num = toks.iter().any(|t| t.num().is_some());
    if !has_num {
        return false;
    }
    let has_sym = toks
        .iter()
        .any(|t| matches!(t, Tok::Sym('+' | '×' | '÷' | '=')));
    let infix = toks.windows(3).any(|w| {
        w[0].num().is_some() && infix_op(&w[1]).is_some() && w[2].num().is_some()
            || w[0].num().is_some() && infix_op(&w[1]).is_some() && w[2].is_word("by")
    });
    let make = has_word(toks, &MAKE_VERBS) || toks.iter().any(|t| op_of(t).is_some());
    let cue = has_word(
        toks,
        &[
            "equals",
            "equal",
            "result",
            "total",
            "totals",
            "answer",
            "adds",
            "add",
            "evaluates",
        ],
    );
    has_sym || infix || make || cue
}

/// `a op b` (`3 + 4`, `three plus four`, `6 divided by 2`, `3 x 4`) starting at `i`: the
/// operands, the operator and the index after `b`.
pub(crate) fn infix_at(toks: &[Tok], i: usize) -> Option<(i64, Op, i64, usize)> {
    let a = toks.get(i)?.num()?;
    let op = infix_op(toks.get(i + 1)?)?;
    let mut j = i + 2;
    if toks.get(j).is_some_and(|t| t.is_word("by")) {
        j += 1;
    }
    let b = toks.get(j)?.num()?;
    Some((a, op, b, j + 1))
}

/// An `= c` / `equals c` / `is c` / `makes c` right after an infix expression.
pub(crate) fn result_at(toks: &[Tok], i: usize) -> Option<i64> {
    let mut j = i;
    let is_cue = |t: &Tok| {
        *t == Tok::Sym('=')
            || t.word().is_some_and(|w| {
                matches!(
                    w,
                    "equals" | "equal" | "is" | "makes" | "make" | "gives" | "give" | "to"
                )
            })
    };
    let mut seen = false;
    while toks.get(j).is_some_and(is_cue) {
        seen = true;
        j += 1;
    }
    if !seen {
        return None;
    }
    toks.get(j)?.num()
}

pub(crate) fn formula_spec(instruction: &str, toks: &[Tok]) -> Result<FormulaSpec> {
    let mut spec = FormulaSpec::default();
    let mut consumed = vec![false; toks.len()];
    // The full equation: an explicit "= c", or words asking for the equals sign and result.
    let full_words = has_word(toks, &["full", "complete", "whole", "entire"])
        || toks.windows(2).any(|w| {
            w[0].word().is_some_and(|x| x == "equals" || x == "equal")
                && w[1].word().is_some_and(|x| x == "sign")
        })
        || toks
            .windows(2)
            .any(|w| w[0].is_word("including") && w[1].is_word("result"));
    spec.full = full_words;
    for (i, n) in counts(toks) {
        // An equation here is two numbers and an operator: three cubes ("3 + 4"), or five
        // with the equals sign and the result ("3 + 4 = 7", three numbers).
        let cubes = toks[i + 1].is_word("cubes") || toks[i + 1].is_word("blocks");
        let fits = match (cubes, spec.full) {
            (true, false) => n == 3,
            (true, true) => n == 5,
            (false, false) => n == 2,
            (false, true) => n == 3,
        };
        if !fits {
            let noun = toks[i + 1].word().unwrap_or("numbers");
            return Err(unsupported(
                instruction,
                &format!(
                    "it asks for {n} {noun}; the equations here are two numbers and an \
                     operator (three cubes, e.g. \"3 + 4\"), or five cubes with the equals \
                     sign and the result"
                ),
            ));
        }
        consumed[i] = true;
    }
    for i in 0..toks.len() {
        if let Some((a, op, b, end)) = infix_at(toks, i) {
            spec.explicit = Some((a, op, b));
            consumed[i..end].iter_mut().for_each(|c| *c = true);
            if let Some(c) = result_at(toks, end) {
                let value = op.apply(a, b);
                if value != Some(c) {
                    return Err(Error::unsupported(format!(
                        "\"{}\" is not a true equation: {a} {} {b} is {}, not {c}",
                        instruction.trim(),
                        op.symbol(),
                        value.map_or("undefined".to_string(), |v| v.to_string()),
                    ))
                    .with_operation("Planner::plan"));
                }
                spec.full = true;
                // Mark the result number consumed.
                for (k, t) in toks.iter().enumerate().skip(end) {
                    consumed[k] = true;
                    if t.num().is_some() {
                        break;
                    }
                }
            }
            break;
        }
    }
    // "= 7" / "7 =" without operands: the equals sign names the target, not a full equation.
    let ops: Vec<Op> = toks
        .iter()
        .enumerate()
        .filter(|(i, _)| !consumed[*i])
        .filter_map(|(i, t)| {
            // "add up to" names a total, which is a sum.
            let _ = i;
            op_of(t)
        })
        .collect();
    // "take one number from another": subtraction, said without an operator word.
    let take_from = toks
        .iter()
        .enumerate()
        .any(|(i, t)| t.is_word("take") && toks[i + 1..].iter().take(6).any(|t| t.is_word("from")));
    let ops = if ops.is_empty() && take_from {
        vec![Op::Sub]
    } else {
        ops
    };
    let mut distinct = ops.clone();
    distinct.sort();
    distinct.dedup();
    if distinct.len() == 1 {
        spec.op = Some(distinct[0]);
    }
    for (i, n) in used_numbers(toks) {
        if !consumed[i] {
            consumed[i] = true;
            spec.operands.push(n);
        }
    }
    if let Some((a, op, b)) = spec.explicit {
        spec.target = op.apply(a, b).ok_or_else(|| {
            Error::unsupported(format!("{a} {} {b} has no whole-number value", op.symbol()))
        })?;
        return Ok(spec);
    }
    let free: Vec<(usize, i64)> = toks
        .iter()
        .enumerate()
        .filter(|(i, t)| !consumed[*i] && t.num().is_some())
        .filter(|(i, _)| !(*i > 0 && toks[*i - 1].is_word("slot")))
        .filter_map(|(i, t)| t.num().map(|n| (i, n)))
        .collect();
    let target = match free.as_slice() {
        [] => {
            return Err(unsupported(
                instruction,
                "it does not say what the equation should equal (e.g. \"that equals 7\")",
            ));
        }
        [(_, n)] => *n,
        many => {
            let cued: Vec<i64> = many
                .iter()
                .filter(|(i, _)| cued(toks, *i))
                .map(|(_, n)| *n)
                .collect();
            match cued.as_slice() {
                [n] => *n,
                _ => {
                    return Err(unsupported(
                        instruction,
                        &format!(
                            "it names several numbers ({}) and it is unclear which one the \
                             equation should equal",
                            many.iter()
                                .map(|(_, n)| n.to_string())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
            }
        }
    };
    spec.target = target;
    Ok(spec)
}

/// Whether the number at `i` follows a target cue ("equals 7", "adds up to 7", "= 7").
pub(crate) fn cued(toks: &[Tok], i: usize) -> bool {
    let mut j = i;
    let mut hops = 0;
    while j > 0 && hops < 3 {
        j -= 1;
        hops += 1;
        match &toks[j] {
            Tok::Sym('=') => return true,
            Tok::Word(w) if TARGET_CUES.contains(&w.as_str()) => return true,
            Tok::Word(w) if matches!(w.as_str(), "the" | "a" | "up" | "number" | "exactly") => {}
            _ => return false,
        }
    }
    false
}
