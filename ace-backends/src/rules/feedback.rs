//! Feedback: what a rejection or a user message asks to change ("use the 5 instead", "not that
//! one", "put it in slot 4", "use minus", "skip the 3"), read from the lexer's tokens.

use super::formula::Op;
use super::lexer::*;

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

pub(crate) const NEGATIONS: [&str; 8] = [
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
