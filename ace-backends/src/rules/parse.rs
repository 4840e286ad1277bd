//! Language: tokens, numbers as words or digits, which task family an instruction is, the
//! formula an instruction asks for, and what a piece of feedback asks to change.
//!
//! Everything here is keyword matching over a normalised token stream, on purpose: it is
//! deterministic, needs no model, and every phrasing it accepts is listed in the tests.

use ace_core::{Error, Result};

use super::formula::Op;

/// One token of an instruction, lowercased.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Tok {
    /// A word.
    Word(String),
    /// A cardinal number, from digits or words (`7`, `seven`, `twenty one`).
    Num(i64),
    /// An ordinal (`first`, `4th`).
    Ord(i64),
    /// A symbol: `+ - × ÷ = < > ≤ ≥ ≠` or punctuation `, ; . ! ? :`.
    Sym(char),
}

impl Tok {
    pub(crate) fn is_word(&self, w: &str) -> bool {
        matches!(self, Tok::Word(x) if x == w)
    }

    pub(crate) fn word(&self) -> Option<&str> {
        match self {
            Tok::Word(w) => Some(w),
            _ => None,
        }
    }

    pub(crate) fn num(&self) -> Option<i64> {
        match self {
            Tok::Num(n) => Some(*n),
            _ => None,
        }
    }

    pub(crate) fn is_punct(&self) -> bool {
        matches!(self, Tok::Sym(',' | ';' | '.' | '!' | '?' | ':'))
    }
}

/// Which side of the table constraint retrieval sends a cube to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Side {
    Left,
    Right,
}

impl Side {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

const UNITS: [&str; 20] = [
    "zero",
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
    "thirteen",
    "fourteen",
    "fifteen",
    "sixteen",
    "seventeen",
    "eighteen",
    "nineteen",
];
const TENS: [&str; 8] = [
    "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety",
];
const ORDINALS: [&str; 10] = [
    "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth",
];

/// Words after which "one" is a pronoun ("that one", "the other one"), not the number 1.
const ONE_PRONOUN_AFTER: [&str; 17] = [
    "that",
    "this",
    "other",
    "another",
    "each",
    "every",
    "which",
    "wrong",
    "any",
    "same",
    "the",
    "a",
    "no",
    "only",
    "right",
    "correct",
    "different",
];

fn unit_value(w: &str) -> Option<i64> {
    UNITS.iter().position(|u| *u == w).map(|i| i as i64)
}

fn tens_value(w: &str) -> Option<i64> {
    TENS.iter()
        .position(|t| *t == w)
        .map(|i| 20 + 10 * i as i64)
}

/// Lowercases and splits an instruction into tokens; numbers in words become [`Tok::Num`].
pub(crate) fn tokenize(text: &str) -> Vec<Tok> {
    let chars: Vec<char> = text.chars().flat_map(char::to_lowercase).collect();
    let mut raw: Vec<Tok> = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        let prev = if i > 0 { Some(chars[i - 1]) } else { None };
        if c.is_ascii_digit() {
            let start = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            let s: String = chars[start..i].iter().collect();
            // Digit strings too long for i64 are not numbers anyone means here.
            match s.parse::<i64>() {
                Ok(n) => raw.push(Tok::Num(n)),
                Err(_) => raw.push(Tok::Word(s)),
            }
            continue;
        }
        if c.is_alphabetic() || c == '\'' || c == '’' {
            let start = i;
            while i < chars.len()
                && (chars[i].is_alphabetic() || chars[i] == '\'' || chars[i] == '’')
            {
                i += 1;
            }
            let w: String = chars[start..i]
                .iter()
                .map(|&c| if c == '’' { '\'' } else { c })
                .collect();
            push_word(&mut raw, &w);
            continue;
        }
        i += 1;
        match c {
            '-' | '−' | '–' | '—' => {
                // A hyphen inside a word ("twenty-one", "left-hand") joins words; elsewhere
                // it is a minus sign.
                let joins =
                    prev.is_some_and(char::is_alphabetic) && next.is_some_and(char::is_alphabetic);
                if !joins {
                    raw.push(Tok::Sym('-'));
                }
            }
            '+' => raw.push(Tok::Sym('+')),
            '*' | '×' | '·' | '✕' => raw.push(Tok::Sym('×')),
            '/' | '÷' => raw.push(Tok::Sym('÷')),
            '<' | '>' | '!' | '=' if next == Some('=') => {
                i += 1;
                raw.push(Tok::Sym(match c {
                    '<' => '≤',
                    '>' => '≥',
                    '!' => '≠',
                    _ => '=',
                }));
            }
            '=' | '<' | '>' | '≤' | '≥' | '≠' | ',' | ';' | '.' | '!' | '?' | ':' => {
                raw.push(Tok::Sym(c))
            }
            _ => {}
        }
    }
    numbers(raw)
}

fn push_word(out: &mut Vec<Tok>, w: &str) {
    let w = w.trim_matches('\'');
    if w.is_empty() {
        return;
    }
    // Contractions: "isn't" → "is not", "don't" → "do not", "can't" → "can not".
    if let Some(stem) = w.strip_suffix("n't") {
        let stem = match stem {
            "ca" => "can",
            "wo" => "will",
            s => s,
        };
        if !stem.is_empty() {
            out.push(Tok::Word(stem.to_string()));
        }
        out.push(Tok::Word("not".into()));
        return;
    }
    let w = w.strip_suffix("'s").unwrap_or(w);
    out.push(Tok::Word(w.to_string()));
}

/// Folds number words into numbers: units, teens, tens, "twenty one", ordinals, "4th".
fn numbers(raw: Vec<Tok>) -> Vec<Tok> {
    let mut out: Vec<Tok> = Vec::with_capacity(raw.len());
    let mut i = 0;
    while i < raw.len() {
        let t = &raw[i];
        let prev_word = out.last().and_then(Tok::word).map(str::to_string);
        let next_word = raw.get(i + 1).and_then(Tok::word);
        match t {
            Tok::Word(w) => {
                if let Some(tens) = tens_value(w) {
                    let unit = next_word
                        .and_then(unit_value)
                        .filter(|u| (1..10).contains(u));
                    if let Some(u) = unit {
                        out.push(Tok::Num(tens + u));
                        i += 2;
                    } else {
                        out.push(Tok::Num(tens));
                        i += 1;
                    }
                    continue;
                }
                if let Some(u) = unit_value(w) {
                    let noun_follows = next_word
                        .is_some_and(|n| matches!(n, "cube" | "cubes" | "block" | "blocks"));
                    // "one number from another": a count, not the value 1.
                    let indefinite = w == "one"
                        && next_word.is_some_and(|n| {
                            matches!(n, "number" | "digit" | "operand" | "term" | "value")
                        });
                    let pronoun = w == "one"
                        && (indefinite
                            || !noun_follows
                                && prev_word
                                    .as_deref()
                                    .is_some_and(|p| ONE_PRONOUN_AFTER.contains(&p)));
                    if !pronoun {
                        out.push(Tok::Num(u));
                        i += 1;
                        continue;
                    }
                }
                if let Some(k) = ORDINALS.iter().position(|o| o == w) {
                    out.push(Tok::Ord(k as i64 + 1));
                    i += 1;
                    continue;
                }
                out.push(t.clone());
            }
            Tok::Num(n) => {
                // "4th", "1st": the digits then an ordinal suffix.
                if next_word.is_some_and(|s| matches!(s, "st" | "nd" | "rd" | "th")) {
                    out.push(Tok::Ord(*n));
                    i += 2;
                    continue;
                }
                out.push(t.clone());
            }
            _ => out.push(t.clone()),
        }
        i += 1;
    }
    out
}

/// Parses a cube's value text: a number (digits or a word) or an operator symbol.
pub(crate) fn number_from_str(s: &str) -> Option<i64> {
    match tokenize(s).as_slice() {
        [Tok::Num(n)] => Some(*n),
        _ => None,
    }
}

/// The operator a token names, if any (`+`, `plus`, `minus`, `times`, `×`, `divided`, …).
pub(crate) fn op_of(t: &Tok) -> Option<Op> {
    match t {
        Tok::Sym('+') => Some(Op::Add),
        Tok::Sym('-') => Some(Op::Sub),
        Tok::Sym('×') => Some(Op::Mul),
        Tok::Sym('÷') => Some(Op::Div),
        Tok::Word(w) => match w.as_str() {
            "plus" | "add" | "adding" | "addition" | "sum" | "sums" => Some(Op::Add),
            "minus" | "subtract" | "subtracting" | "subtraction" | "difference" => Some(Op::Sub),
            "times" | "multiply" | "multiplied" | "multiplying" | "multiplication" | "product" => {
                Some(Op::Mul)
            }
            "divide" | "divided" | "dividing" | "division" | "quotient" => Some(Op::Div),
            _ => None,
        },
        _ => None,
    }
}

/// An operator between two numbers, where `x` also means times ("3 x 4").
fn infix_op(t: &Tok) -> Option<Op> {
    if t.is_word("x") {
        return Some(Op::Mul);
    }
    op_of(t)
}

/// Words that may sit between a verb and the number it governs.
const FILLER: [&str; 16] = [
    "the", "a", "an", "cube", "cubes", "block", "blocks", "number", "numbers", "digit", "digits",
    "with", "value", "of", "one", "ones",
];

const FORMULA_NOUNS: [&str; 14] = [
    "equation",
    "equations",
    "formula",
    "formulas",
    "formulae",
    "expression",
    "expressions",
    "sum",
    "math",
    "arithmetic",
    "calculation",
    "product",
    "difference",
    "quotient",
];

const MAKE_VERBS: [&str; 18] = [
    "make",
    "express",
    "represent",
    "build",
    "form",
    "assemble",
    "create",
    "compose",
    "produce",
    "construct",
    "write",
    "spell",
    "show",
    "get",
    "arrange",
    "reach",
    "lay",
    "set",
];

/// Words that introduce the number an equation should equal.
const TARGET_CUES: [&str; 22] = [
    "equals",
    "equal",
    "equalling",
    "equaling",
    "is",
    "be",
    "gives",
    "give",
    "giving",
    "makes",
    "make",
    "result",
    "total",
    "totals",
    "totalling",
    "answer",
    "value",
    "to",
    "of",
    "yields",
    "get",
    "reach",
];

/// Words that introduce a cube the user wants used.
const USE_CUES: [&str; 16] = [
    "use",
    "uses",
    "using",
    "contains",
    "includes",
    "involving",
    "involves",
    "featuring",
    "with",
    "include",
    "including",
    "containing",
    "take",
    "pick",
    "from",
    "want",
];

fn has_word(toks: &[Tok], words: &[&str]) -> bool {
    toks.iter()
        .any(|t| t.word().is_some_and(|w| words.contains(&w)))
}

/// Whether the instruction mentions a side of the table.
pub(crate) fn mentions_side(toks: &[Tok]) -> bool {
    has_word(toks, &["left", "right", "lefthand", "righthand"])
}

/// Numbers that count things rather than name a cube ("out of two numbers", "with 3
/// cubes", "two cubes to the left"): `(token index, count)`.
pub(crate) fn counts(toks: &[Tok]) -> Vec<(usize, i64)> {
    const PLURAL: [&str; 7] = [
        "numbers", "cubes", "digits", "operands", "terms", "values", "blocks",
    ];
    const BEFORE: [&str; 21] = [
        "of", "with", "using", "use", "uses", "from", "only", "just", "exactly", "out", "pick",
        "take", "choose", "move", "put", "place", "any", "select", "grab", "arrange", "into",
    ];
    toks.iter()
        .enumerate()
        .filter_map(|(i, t)| {
            let n = t.num()?;
            let noun = toks.get(i + 1)?.word().is_some_and(|w| PLURAL.contains(&w));
            let counted = i == 0 || toks[i - 1].word().is_some_and(|w| BEFORE.contains(&w));
            (noun && counted).then_some((i, n))
        })
        .collect()
}

/// The numbers an instruction says to use ("use the 5", "with the 3 and 4", "the 7 cube"):
/// `(token index, value)`.
pub(crate) fn used_numbers(toks: &[Tok]) -> Vec<(usize, i64)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < toks.len() {
        let cue = toks[i].word().is_some_and(|w| USE_CUES.contains(&w));
        if cue {
            let mut j = i + 1;
            loop {
                let start = j;
                while toks
                    .get(j)
                    .and_then(Tok::word)
                    .is_some_and(|w| FILLER.contains(&w) && w != "of")
                {
                    j += 1;
                }
                // "with the value 4" names the target, not a cube to use.
                if toks[start..j].iter().any(|t| t.is_word("value")) {
                    break;
                }
                match toks.get(j) {
                    Some(Tok::Num(n)) => {
                        out.push((j, *n));
                        j += 1;
                    }
                    _ => break,
                }
                // "the 3 and the 4", "3, 4"
                if toks
                    .get(j)
                    .is_some_and(|t| t.is_word("and") || t.is_word("or") || *t == Tok::Sym(','))
                {
                    j += 1;
                } else {
                    break;
                }
            }
            i = j.max(i + 1);
            continue;
        }
        // "the 7 cube"
        if let (Some(Tok::Num(n)), Some(next)) = (toks.get(i), toks.get(i + 1)) {
            let before_the = i > 0 && toks[i - 1].is_word("the");
            if before_the && next.word().is_some_and(|w| matches!(w, "cube" | "block")) {
                out.push((i, *n));
            }
        }
        i += 1;
    }
    out.sort();
    out.dedup();
    out
}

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

/// The rules planner's answer to "what is this instruction?".
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Family {
    Formula(FormulaSpec),
    Retrieval(Vec<super::retrieval::Rule>),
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
        let toks = super::retrieval::normalise(&toks);
        if let Some(words) = super::retrieval::dangling_comparison(&toks) {
            return Err(unsupported(
                instruction,
                &format!(
                    "\"{words}\" compares with no number; say which number (e.g. \"4 or more\")"
                ),
            ));
        }
        if let Some(n) = super::retrieval::unused_number(&toks, rules) {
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
fn inexact(instruction: &str, toks: &[Tok]) -> Option<String> {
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

fn family_of(instruction: &str, toks: &[Tok]) -> Result<Family> {
    let toks = toks.to_vec();
    let formula_noun = has_word(&toks, &FORMULA_NOUNS);
    let rules = super::retrieval::parse_rules(&toks);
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
    if has_constraint || super::retrieval::mentions_constraint(&toks) {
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

/// "make 7", "3 + 4", "= 7", "seven should be the result": formula without the word "equation".
fn looks_like_formula(toks: &[Tok]) -> bool {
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
fn infix_at(toks: &[Tok], i: usize) -> Option<(i64, Op, i64, usize)> {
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
fn result_at(toks: &[Tok], i: usize) -> Option<i64> {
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

fn formula_spec(instruction: &str, toks: &[Tok]) -> Result<FormulaSpec> {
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
fn cued(toks: &[Tok], i: usize) -> bool {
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

/// What a piece of feedback (a rejection or a user message) asks to change.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub(crate) struct Feedback {
    /// Numbers the user wants used ("use the 5 instead").
    pub values: Vec<i64>,
    /// Numbers the user does not want ("not the 3", "skip the 3").
    pub not_values: Vec<i64>,
    /// An operator the user wants ("use minus").
    pub op: Option<Op>,
    /// A slot the active step should go to ("put it in slot 4"), 1-based.
    pub slot: Option<usize>,
    /// A side the active step should go to ("put it on the right").
    pub side: Option<Side>,
    /// "the other one", "not that one", "wrong cube": a different cube than the active one.
    pub other: bool,
    /// "skip it", "leave it": do not move the active cube.
    pub skip: bool,
    /// A new number the equation should equal ("make it 5").
    pub target: Option<i64>,
}

impl Feedback {
    /// Whether the feedback asked for anything the planner understands.
    pub(crate) fn is_empty(&self) -> bool {
        *self == Feedback::default()
    }
}

const NEGATIONS: [&str; 8] = [
    "not", "no", "skip", "leave", "without", "except", "ignore", "dont",
];

/// Parses feedback text.
pub(crate) fn feedback(text: &str) -> Feedback {
    let toks = tokenize(text);
    let mut f = Feedback::default();
    let mut ops = Vec::new();
    let mut slot_nums = Vec::new();
    for (i, t) in toks.iter().enumerate() {
        let prev = |k: usize| if i >= k { toks.get(i - k) } else { None };
        match t {
            Tok::Word(w) if w == "slot" || w == "position" || w == "place" => {
                let mut j = i + 1;
                while toks
                    .get(j)
                    .is_some_and(|t| t.is_word("number") || t.is_word("no"))
                {
                    j += 1;
                }
                if let Some(Tok::Num(n) | Tok::Ord(n)) = toks.get(j) {
                    f.slot = usize::try_from(*n).ok();
                    slot_nums.push(j);
                }
            }
            Tok::Ord(n) => {
                if toks.get(i + 1).is_some_and(|t| t.is_word("slot")) {
                    f.slot = usize::try_from(*n).ok();
                }
            }
            Tok::Word(w) if w == "left" || w == "right" => {
                // "right" as in "that's right" is not a side; a side comes after a
                // preposition or article.
                let placed = prev(1).and_then(Tok::word).is_some_and(|p| {
                    matches!(
                        p,
                        "the" | "to" | "on" | "onto" | "into" | "in" | "at" | "go"
                    )
                });
                if placed {
                    f.side = Some(if w == "left" { Side::Left } else { Side::Right });
                }
            }
            Tok::Word(w)
                if matches!(
                    w.as_str(),
                    "other" | "another" | "different" | "wrong" | "else"
                ) =>
            {
                f.other = true;
            }
            Tok::Word(w) if w == "that" || w == "this" || w == "it" => {
                if prev(1).is_some_and(|p| p.is_word("not")) {
                    f.other = true;
                }
                if prev(1).is_some_and(|p| p.is_word("skip") || p.is_word("leave")) {
                    f.skip = true;
                }
            }
            Tok::Word(w) if w == "skip" => {
                if toks.get(i + 1).is_none_or(|t| t.num().is_none())
                    && !toks
                        .get(i + 2)
                        .is_some_and(|t| t.num().is_some() && toks[i + 1].is_word("the"))
                {
                    f.skip = true;
                }
            }
            Tok::Num(n) => {
                if slot_nums.contains(&i) {
                    continue;
                }
                let mut negated = false;
                let mut target = false;
                for k in 1..=3 {
                    match prev(k) {
                        Some(Tok::Word(p)) if NEGATIONS.contains(&p.as_str()) => {
                            negated = true;
                            break;
                        }
                        Some(Tok::Word(p))
                            if matches!(
                                p.as_str(),
                                "equals"
                                    | "equal"
                                    | "make"
                                    | "makes"
                                    | "total"
                                    | "result"
                                    | "answer"
                            ) =>
                        {
                            target = true;
                            break;
                        }
                        Some(Tok::Sym('=')) => {
                            target = true;
                            break;
                        }
                        Some(Tok::Word(p)) if FILLER.contains(&p.as_str()) || p == "it" => {}
                        _ => break,
                    }
                }
                if negated {
                    f.not_values.push(*n);
                } else if target {
                    f.target = Some(*n);
                } else {
                    f.values.push(*n);
                }
            }
            _ => {
                if let Some(op) = op_of(t) {
                    ops.push(op);
                } else if t.is_word("x") && i > 0 && toks[i - 1].is_word("use") {
                    ops.push(Op::Mul);
                }
            }
        }
    }
    if let Some(op) = ops.last() {
        f.op = Some(*op);
    }
    // "don't move it" / "do not move it"
    if toks
        .windows(3)
        .any(|w| w[0].is_word("not") && w[1].is_word("move") && w[2].is_word("it"))
    {
        f.skip = true;
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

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
