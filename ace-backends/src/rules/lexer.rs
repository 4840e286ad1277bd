//! The rules planner's lexer: an instruction as a lowercased token stream — words, cardinal and
//! ordinal numbers from digits or words ("seven", "twenty-one", "4th"), symbols — plus the
//! token-level readings both grammars share (sides, counts, the numbers asked to be used).
//! The grammars (`formula_grammar.rs`, `retrieval_grammar.rs`) read this stream; `parse.rs`
//! decides which family an instruction is.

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

pub(crate) const UNITS: [&str; 20] = [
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
pub(crate) const TENS: [&str; 8] = [
    "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety",
];
pub(crate) const ORDINALS: [&str; 10] = [
    "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth",
];

/// Words after which "one" is a pronoun ("that one", "the other one"), not the number 1.
pub(crate) const ONE_PRONOUN_AFTER: [&str; 17] = [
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

pub(crate) fn unit_value(w: &str) -> Option<i64> {
    UNITS.iter().position(|u| *u == w).map(|i| i as i64)
}

pub(crate) fn tens_value(w: &str) -> Option<i64> {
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

pub(crate) fn push_word(out: &mut Vec<Tok>, w: &str) {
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
pub(crate) fn numbers(raw: Vec<Tok>) -> Vec<Tok> {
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
pub(crate) fn infix_op(t: &Tok) -> Option<Op> {
    if t.is_word("x") {
        return Some(Op::Mul);
    }
    op_of(t)
}

/// Words that may sit between a verb and the number it governs.
pub(crate) const FILLER: [&str; 16] = [
    "the", "a", "an", "cube", "cubes", "block", "blocks", "number", "numbers", "digit", "digits",
    "with", "value", "of", "one", "ones",
];

pub(crate) const FORMULA_NOUNS: [&str; 14] = [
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

pub(crate) const MAKE_VERBS: [&str; 18] = [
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
pub(crate) const TARGET_CUES: [&str; 22] = [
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
pub(crate) const USE_CUES: [&str; 16] = [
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

pub(crate) fn has_word(toks: &[Tok], words: &[&str]) -> bool {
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
