//! The constraint-retrieval grammar: a token stream (`parse::tokenize`) read into rules — a
//! side and a predicate over a cube's number (comparisons with inclusive and exclusive bounds,
//! ranges, parity, primes, multiples, exceptions, "the rest") — and the checks that refuse what
//! cannot be read exactly (a dangling comparison, a number no rule uses). Planning with the
//! rules is `retrieval.rs`; this module knows nothing of cubes or zones.

use super::parse::{Side, Tok};

/// A numeric comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Cmp {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

/// A constraint on a cube's value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Pred {
    Cmp(Cmp, i64),
    Even,
    Odd,
    Prime,
    Between(i64, i64),
    Multiple(i64),
    Not(Box<Pred>),
    And(Vec<Pred>),
    Or(Vec<Pred>),
    All,
}

impl Pred {
    pub(crate) fn eval(&self, v: i64) -> bool {
        match self {
            Pred::Cmp(c, n) => match c {
                Cmp::Lt => v < *n,
                Cmp::Le => v <= *n,
                Cmp::Gt => v > *n,
                Cmp::Ge => v >= *n,
                Cmp::Eq => v == *n,
                Cmp::Ne => v != *n,
            },
            Pred::Even => v % 2 == 0,
            Pred::Odd => v % 2 != 0,
            Pred::Prime => v >= 2 && (2..v).take_while(|d| d * d <= v).all(|d| v % d != 0),
            Pred::Between(a, b) => (*a..=*b).contains(&v),
            Pred::Multiple(n) => *n != 0 && v % n == 0,
            Pred::Not(p) => !p.eval(v),
            Pred::And(ps) => ps.iter().all(|p| p.eval(v)),
            Pred::Or(ps) => ps.iter().any(|p| p.eval(v)),
            Pred::All => true,
        }
    }

    pub(crate) fn describe(&self) -> String {
        match self {
            Pred::Cmp(c, n) => match c {
                Cmp::Lt => format!("smaller than {n}"),
                Cmp::Le => format!("at most {n}"),
                Cmp::Gt => format!("greater than {n}"),
                Cmp::Ge => format!("at least {n}"),
                Cmp::Eq => format!("equal to {n}"),
                Cmp::Ne => format!("not equal to {n}"),
            },
            Pred::Even => "even".into(),
            Pred::Odd => "odd".into(),
            Pred::Prime => "prime".into(),
            Pred::Between(a, b) => format!("between {a} and {b}"),
            Pred::Multiple(n) => format!("a multiple of {n}"),
            Pred::Not(p) => format!("not {}", p.describe()),
            Pred::And(ps) => ps
                .iter()
                .map(Pred::describe)
                .collect::<Vec<_>>()
                .join(" and "),
            Pred::Or(ps) => ps
                .iter()
                .map(Pred::describe)
                .collect::<Vec<_>>()
                .join(" or "),
            Pred::All => "any value".into(),
        }
    }

    /// Whether some value a cube could show satisfies it (0..=100 covers any table).
    fn satisfiable(&self) -> bool {
        (0..=100).any(|v| self.eval(v))
    }
}

/// "Cubes satisfying `pred` go to `side`"; `pred == None` is "the rest".
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Rule {
    pub side: Side,
    pub pred: Option<Pred>,
}

impl Rule {
    /// "All cubes" or "the rest": no constraint of its own.
    pub(crate) fn is_blanket(&self) -> bool {
        matches!(self.pred, None | Some(Pred::All))
    }

    pub(crate) fn describe(&self) -> String {
        match &self.pred {
            Some(p) => p.describe(),
            None => "the rest".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Item {
    Atom(Pred),
    Side(Side),
    Rest,
    Split,
    Or,
}

fn cmp_word(toks: &[Tok], i: usize) -> Option<(Cmp, usize)> {
    let w = toks.get(i)?;
    let next = toks.get(i + 1);
    let next_is = |x: &str| next.is_some_and(|t| t.is_word(x));
    // "move them over to the left": a direction, not "more than".
    if w.is_word("over")
        && ["to", "into", "onto", "there", "here"]
            .into_iter()
            .any(next_is)
    {
        return None;
    }
    Some(match w {
        Tok::Sym('<') => (Cmp::Lt, 1),
        Tok::Sym('>') => (Cmp::Gt, 1),
        Tok::Sym('≤') => (Cmp::Le, 1),
        Tok::Sym('≥') => (Cmp::Ge, 1),
        Tok::Sym('=') => (Cmp::Eq, 1),
        Tok::Sym('≠') => (Cmp::Ne, 1),
        Tok::Word(w) => match w.as_str() {
            "less" | "smaller" | "lower" | "fewer" | "below" | "under" | "beneath"
            | "underneath" => (Cmp::Lt, 1),
            "greater" | "larger" | "bigger" | "more" | "higher" | "above" | "over"
            | "exceeding" | "exceed" | "exceeds" => (Cmp::Gt, 1),
            "at" if next_is("most") => (Cmp::Le, 2),
            "at" if next_is("least") => (Cmp::Ge, 2),
            "up" if next_is("to") => (Cmp::Le, 2),
            "maximum" | "max" => (Cmp::Le, 1),
            "minimum" | "min" => (Cmp::Ge, 1),
            "equal" | "equals" | "exactly" | "equalling" | "equaling" => (Cmp::Eq, 1),
            "other" if next_is("than") => (Cmp::Ne, 2),
            "except" | "excluding" => (Cmp::Ne, 1),
            // "all cubes but the 7", "everything but 4": an exception, not a new clause.
            "but"
                if i > 0
                    && toks[i - 1].word().is_some_and(|p| {
                        matches!(
                            p,
                            "all"
                                | "every"
                                | "everything"
                                | "anything"
                                | "cubes"
                                | "blocks"
                                | "numbers"
                                | "ones"
                                | "cube"
                                | "block"
                        )
                    }) =>
            {
                (Cmp::Ne, 1)
            }
            "apart" if next_is("from") => (Cmp::Ne, 2),
            _ => return None,
        },
        _ => return None,
    })
}

impl Pred {
    /// The numbers this predicate compares with.
    fn numbers(&self, out: &mut Vec<i64>) {
        match self {
            Pred::Cmp(_, n) | Pred::Multiple(n) => out.push(*n),
            Pred::Between(a, b) => out.extend([*a, *b]),
            Pred::Not(p) => p.numbers(out),
            Pred::And(ps) | Pred::Or(ps) => ps.iter().for_each(|p| p.numbers(out)),
            Pred::Even | Pred::Odd | Pred::Prime | Pred::All => {}
        }
    }
}

/// A number the instruction says that no parsed constraint uses ("cubes below two: left"
/// read as "any cube"), so the plan would mean something else than what was said.
pub(crate) fn unused_number(toks: &[Tok], rules: &[Rule]) -> Option<i64> {
    let mut used = Vec::new();
    for r in rules {
        if let Some(p) = &r.pred {
            p.numbers(&mut used);
        }
    }
    toks.iter().filter_map(Tok::num).find(|n| !used.contains(n))
}

/// A comparison word with no number to compare with ("the bigger or equal ones"), described;
/// the planner refuses such instructions rather than guess a bound.
pub(crate) fn dangling_comparison(toks: &[Tok]) -> Option<String> {
    let mut i = 0;
    while i < toks.len() {
        let Some((cmp, len)) = cmp_word(toks, i) else {
            i += 1;
            continue;
        };
        let after = toks[i + len..].iter().take(5).any(|t| t.num().is_some());
        let before = bound_before(toks, i);
        // "except the 3", "other than 4": only a number after counts; bounds ("4 or more")
        // may have theirs before.
        let ok = after || (before && !matches!(cmp, Cmp::Ne));
        if !ok {
            let words: Vec<String> = toks[i..(i + len + 2).min(toks.len())]
                .iter()
                .filter_map(|t| t.word().map(str::to_string))
                .collect();
            return Some(words.join(" "));
        }
        i += len;
    }
    None
}

/// Whether the comparison word at `i` closes a bound on the number before it: "4 or more",
/// "4 and above", "3 or less" — the number, then `or`/`and`, then the word.
fn bound_before(toks: &[Tok], i: usize) -> bool {
    i >= 2
        && toks[i - 2].num().is_some()
        && (toks[i - 1].is_word("or") || toks[i - 1].is_word("and"))
}

/// `lower` → "or less"; `upper` → "or more".
fn bound_word(t: Option<&Tok>) -> Option<bool> {
    let w = t?.word()?;
    match w {
        "less" | "smaller" | "lower" | "fewer" | "below" | "under" | "down" | "beneath" => {
            Some(false)
        }
        "more" | "greater" | "larger" | "bigger" | "higher" | "above" | "over" | "up" => Some(true),
        _ => None,
    }
}

fn is_range_joiner(t: Option<&Tok>) -> bool {
    t.is_some_and(|t| {
        t.is_word("to") || t.is_word("through") || t.is_word("and") || *t == Tok::Sym('-')
    })
}

fn items(toks: &[Tok]) -> Vec<Item> {
    let mut out = Vec::new();
    let mut pending: Vec<Cmp> = Vec::new();
    let mut negate_at: Option<usize> = None;
    let mut i = 0;
    let push = |out: &mut Vec<Item>, negate_at: &mut Option<usize>, at: usize, p: Pred| {
        let p = match negate_at.take() {
            Some(k) if at - k <= 4 => Pred::Not(Box::new(p)),
            _ => p,
        };
        out.push(Item::Atom(p));
    };
    while i < toks.len() {
        let t = &toks[i];
        let num = |k: usize| toks.get(k).and_then(Tok::num);
        // Ranges: "between 2 and 5", "from 2 to 4", "in the range 2 to 4".
        if t.is_word("between") || t.is_word("from") || t.is_word("range") {
            let mut j = i + 1;
            if toks.get(j).is_some_and(|t| t.is_word("of")) {
                j += 1;
            }
            if let (Some(a), true, Some(b)) = (num(j), is_range_joiner(toks.get(j + 1)), num(j + 2))
            {
                push(
                    &mut out,
                    &mut negate_at,
                    i,
                    Pred::Between(a.min(b), a.max(b)),
                );
                pending.clear();
                i = j + 3;
                continue;
            }
        }
        if let Tok::Num(n) = t {
            let n = *n;
            // "2 to 4", "2-4"
            if pending.is_empty()
                && toks
                    .get(i + 1)
                    .is_some_and(|t| t.is_word("to") || t.is_word("through") || *t == Tok::Sym('-'))
                && let Some(b) = num(i + 2)
            {
                push(
                    &mut out,
                    &mut negate_at,
                    i,
                    Pred::Between(n.min(b), n.max(b)),
                );
                i += 3;
                continue;
            }
            // "4 or less", "4 and above"
            let joined = toks
                .get(i + 1)
                .is_some_and(|t| t.is_word("or") || t.is_word("and"));
            let than_follows = toks.get(i + 3).is_some_and(|t| t.is_word("than"));
            if joined
                && pending.is_empty()
                && !than_follows
                && let Some(upper) = bound_word(toks.get(i + 2))
            {
                let c = if upper { Cmp::Ge } else { Cmp::Le };
                pending.clear();
                push(&mut out, &mut negate_at, i, Pred::Cmp(c, n));
                i += 3;
                continue;
            }
            let p = match pending.len() {
                // A bare number means the cube showing it ("put the 4 on the left").
                0 => Pred::Cmp(Cmp::Eq, n),
                1 => Pred::Cmp(pending[0], n),
                _ => Pred::Or(pending.iter().map(|c| Pred::Cmp(*c, n)).collect()),
            };
            pending.clear();
            push(&mut out, &mut negate_at, i, p);
            i += 1;
            continue;
        }
        if let Some((c, len)) = cmp_word(toks, i) {
            pending.push(c);
            i += len;
            continue;
        }
        match t {
            Tok::Word(w) => match w.as_str() {
                "even" | "evens" => push(&mut out, &mut negate_at, i, Pred::Even),
                "odd" | "odds" => push(&mut out, &mut negate_at, i, Pred::Odd),
                "prime" | "primes" => push(&mut out, &mut negate_at, i, Pred::Prime),
                "multiple" | "multiples" | "divisible" => {
                    let j = i + 1;
                    let j = if toks
                        .get(j)
                        .is_some_and(|t| t.is_word("of") || t.is_word("by"))
                    {
                        j + 1
                    } else {
                        j
                    };
                    if let Some(n) = num(j) {
                        push(&mut out, &mut negate_at, i, Pred::Multiple(n));
                        i = j + 1;
                        continue;
                    }
                }
                "left" | "lefthand" => out.push(Item::Side(Side::Left)),
                "right" | "righthand" => out.push(Item::Side(Side::Right)),
                "rest" | "others" | "remaining" | "remainder" | "else" | "otherwise" | "other" => {
                    out.push(Item::Rest)
                }
                "not" | "no" | "non" | "never" => negate_at = Some(i),
                "or" if pending.is_empty() => out.push(Item::Or),
                "and" | "then" | "while" | "whereas" | "but" | "also" | "plus"
                    if pending.is_empty() =>
                {
                    negate_at = None;
                    out.push(Item::Split);
                }
                _ => {}
            },
            _ if t.is_punct() => {
                negate_at = None;
                pending.clear();
                out.push(Item::Split);
            }
            _ => {}
        }
        i += 1;
    }
    out
}

#[derive(Debug, Default)]
struct Clause {
    side: Option<Side>,
    preds: Vec<(bool, Pred)>,
    rest: bool,
}

impl Clause {
    fn has_content(&self) -> bool {
        self.rest || !self.preds.is_empty()
    }

    fn pred(&self) -> Option<Pred> {
        let mut it = self.preds.iter();
        let (_, first) = it.next()?;
        Some(it.fold(first.clone(), |acc, (or, p)| {
            if *or {
                Pred::Or(vec![acc, p.clone()])
            } else {
                and(acc, p.clone())
            }
        }))
    }
}

/// `a and b`; when nothing could satisfy both ("the 3 and the 5"), English means either.
fn and(a: Pred, b: Pred) -> Pred {
    match (a, b) {
        (Pred::All, p) | (p, Pred::All) => p,
        (a, b) => {
            let both = Pred::And(vec![a.clone(), b.clone()]);
            if both.satisfiable() {
                both
            } else {
                Pred::Or(vec![a, b])
            }
        }
    }
}

/// Parses the side rules of a retrieval instruction; `Ok(empty)` when it names no side.
/// Two common forms read as their plain equivalents before parsing:
/// - a colon before a side ("cubes below 5: left. the others: right") joins the constraint and
///   its side instead of splitting them;
/// - a bound with no number of its own that follows one with a number ("smaller than 6 to the
///   right and bigger or equal ones to the left") takes that number ("bigger or equal 6").
pub(crate) fn normalise(toks: &[Tok]) -> Vec<Tok> {
    let is_side = |t: &Tok| t.is_word("left") || t.is_word("right");
    let mut out: Vec<Tok> = Vec::with_capacity(toks.len() + 2);
    for (i, t) in toks.iter().enumerate() {
        if *t == Tok::Sym(':')
            && toks[i + 1..]
                .iter()
                .take(3)
                .take_while(|t| !t.is_punct())
                .any(is_side)
        {
            continue;
        }
        out.push(t.clone());
    }
    // "split the cubes at 4: smaller ones left": the threshold the comparisons that follow
    // take; "at 4" itself names no cube.
    let mut last_number: Option<i64> = None;
    let split_verb = |t: &Tok| {
        ["split", "divide", "separate", "partition", "cut", "sort"]
            .iter()
            .any(|w| t.is_word(w))
    };
    if let Some(k) = out.iter().position(|t| t.is_word("at")).filter(|&k| {
        out[..k].iter().any(split_verb)
            && out.get(k + 1).and_then(Tok::num).is_some()
            && !out
                .get(k + 2)
                .is_some_and(|t| t.is_word("or") || t.is_word("and"))
    }) {
        last_number = out[k + 1].num();
        out.drain(k..k + 2);
    }
    let mut i = 0;
    while i < out.len() {
        if let Some(n) = out[i].num() {
            last_number = Some(n);
            i += 1;
            continue;
        }
        let Some((cmp, len)) = cmp_word(&out, i) else {
            i += 1;
            continue;
        };
        let bound = !matches!(cmp, Cmp::Eq | Cmp::Ne);
        let after = out[i + len..].iter().take(5).any(|t| t.num().is_some());
        let before = bound_before(&out, i);
        if let (true, false, false, Some(n)) = (bound, after, before, last_number) {
            let mut j = i + len;
            while out.get(j).is_some_and(|t| {
                ["or", "equal", "equals", "than", "to"]
                    .iter()
                    .any(|w| t.is_word(w))
            }) {
                j += 1;
            }
            out.insert(j, Tok::Num(n));
            i = j + 1;
            continue;
        }
        i += len;
    }
    out
}

pub(crate) fn parse_rules(toks: &[Tok]) -> std::result::Result<Vec<Rule>, String> {
    let toks = &normalise(toks);
    let mut clauses: Vec<Clause> = Vec::new();
    let mut cur = Clause::default();
    let mut or_next = false;
    for item in items(toks) {
        match item {
            Item::Split => {
                clauses.push(std::mem::take(&mut cur));
                or_next = false;
            }
            Item::Or => or_next = true,
            Item::Side(s) => {
                if cur.side.is_some() && cur.has_content() {
                    clauses.push(std::mem::take(&mut cur));
                }
                if cur.side.is_none() {
                    cur.side = Some(s);
                }
            }
            Item::Atom(p) => {
                if cur.side.is_some() && cur.has_content() && !or_next {
                    clauses.push(std::mem::take(&mut cur));
                }
                cur.preds.push((or_next, p));
                or_next = false;
            }
            Item::Rest => {
                if cur.side.is_some() && cur.has_content() {
                    clauses.push(std::mem::take(&mut cur));
                }
                cur.rest = true;
            }
        }
    }
    clauses.push(cur);
    // "on the right, the remaining ones": a bare side takes the side-less clause after it.
    let mut k = 0;
    while k + 1 < clauses.len() {
        if clauses[k].side.is_some()
            && !clauses[k].has_content()
            && clauses[k + 1].side.is_none()
            && clauses[k + 1].has_content()
        {
            let next = clauses.remove(k + 1);
            clauses[k].preds = next.preds;
            clauses[k].rest = next.rest;
        }
        k += 1;
    }
    // Side-less clauses qualify the next clause with a side ("smaller than 4, put them on
    // the left"), or the last one when they trail ("on the left, if even").
    let mut rules: Vec<Rule> = Vec::new();
    let mut carry: Option<Pred> = None;
    for c in clauses {
        if c.side.is_none() && !c.has_content() {
            continue;
        }
        let Some(side) = c.side else {
            if let Some(p) = c.pred() {
                carry = Some(match carry.take() {
                    Some(q) => and(q, p),
                    None => p,
                });
            }
            continue;
        };
        let pred = if c.rest && c.preds.is_empty() {
            None
        } else {
            let own = c.pred().unwrap_or(Pred::All);
            Some(match carry.take() {
                Some(q) => and(q, own),
                None => own,
            })
        };
        if pred.is_none() {
            carry = None;
        }
        rules.push(Rule { side, pred });
    }
    if let Some(q) = carry {
        match rules.last_mut() {
            Some(Rule { pred: Some(p), .. }) => *p = and(p.clone(), q),
            Some(Rule { pred: None, .. }) => {
                return Err("a constraint follows \"the rest\"".into());
            }
            None => return Ok(Vec::new()),
        }
    }
    let rests = rules.iter().filter(|r| r.pred.is_none()).count();
    if rests > 1 {
        return Err("\"the rest\" is sent to more than one side".into());
    }
    if rests == 1 && rules.len() == 1 {
        return Err("it says where \"the rest\" go but not which cubes come first".into());
    }
    Ok(rules)
}

/// Whether the tokens name any constraint ("smaller than 4", "even"), side or not.
pub(crate) fn mentions_constraint(toks: &[Tok]) -> bool {
    items(toks).iter().any(|i| {
        matches!(
            i,
            Item::Atom(
                Pred::Cmp(Cmp::Lt | Cmp::Le | Cmp::Gt | Cmp::Ge, _)
                    | Pred::Even
                    | Pred::Odd
                    | Pred::Between(..)
                    | Pred::Not(_)
            )
        )
    })
}

/// The side a cube of value `v` belongs on under `rules`, if any rule moves it.
pub(crate) fn side_for(rules: &[Rule], v: i64) -> Option<&'static str> {
    rules
        .iter()
        .find(|r| r.pred.as_ref().is_some_and(|p| p.eval(v)))
        .or_else(|| rules.iter().find(|r| r.pred.is_none()))
        .map(|r| r.side.name())
}
