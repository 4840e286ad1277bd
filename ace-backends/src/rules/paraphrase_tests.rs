//! Paraphrases written for the tests, none of them in the bench's phrasing banks (a test below
//! checks): the rules planner must read the two families as a language, not a list.

use super::tests::{plan, reads, sides, svec, table};

/// Formula instructions and what the slots must read on the test table (digits 1–7, `+`,
/// `-`, `=`; `+` preferred, then the smallest first operand).
const FORMULA: &[(&str, &str)] = &[
    ("give me an equation equalling 7", "1 + 6"),
    (
        "could you please lay out an equation whose result equals seven",
        "1 + 6",
    ),
    (
        "I'd like the cubes to spell an equation equal to 7",
        "1 + 6",
    ),
    ("put an expression in the slots that comes to 7", "1 + 6"),
    ("let's build something that equals seven", "1 + 6"),
    ("the answer should be 7; make the equation", "1 + 6"),
    ("show an equation for the number seven", "1 + 6"),
    ("compose a sum whose total is 7", "1 + 6"),
    ("produce a formula yielding 7", "1 + 6"),
    ("get me to seven with the cubes", "1 + 6"),
    ("write 7 as a sum", "1 + 6"),
    ("express seven as an addition", "1 + 6"),
    ("make seven out of two numbers", "1 + 6"),
    ("Equation, result 7.", "1 + 6"),
    ("an equation that is equal to 7, please", "1 + 6"),
    ("make an equation resulting in 7", "1 + 6"),
    ("put together an equation adding up to seven", "1 + 6"),
    ("set up a formula equal to 7 in the assembly slots", "1 + 6"),
    ("would you make a formula that's equal to 7", "1 + 6"),
    ("equation equalling seven", "1 + 6"),
    ("an equation which equals eight", "1 + 7"),
    ("build a sum of nine", "2 + 7"),
    ("form a formula equal to ten", "3 + 7"),
    ("eleven is what the equation should equal", "4 + 7"),
    ("an expression worth 13", "6 + 7"),
    ("make me a sum equal to 5", "1 + 4"),
    ("i need an equation equal to three", "1 + 2"),
    ("make a subtraction that gives 3", "4 - 1"),
    ("use minus to make five", "6 - 1"),
    ("make an equation equal to 2 with a minus sign", "3 - 1"),
    ("build a difference equal to 6", "7 - 1"),
    ("take one number from another to get 4", "5 - 1"),
    ("make 4 by subtracting", "5 - 1"),
    ("make an equation that equals 7 and uses the 2", "2 + 5"),
    ("make seven including the four", "3 + 4"),
    ("build an equation that equals 9 with the 3 in it", "3 + 6"),
    ("using the six, make an equation equal to eight", "2 + 6"),
    (
        "make an equation that equals 6 using the plus sign",
        "1 + 5",
    ),
    ("make an equation with an addition that equals 7", "1 + 6"),
    ("set out 2 + 5", "2 + 5"),
    ("build five plus two", "5 + 2"),
    ("put 7 - 3 in the slots", "7 - 3"),
    ("lay out seven minus four", "7 - 4"),
    ("arrange 1 + 2", "1 + 2"),
    ("build the full equation 2 + 3 = 5", "2 + 3 = 5"),
    (
        "make a complete equation equal to 7, equals sign and result included",
        "1 + 6 = 7",
    ),
    ("build a whole equation that equals six", "1 + 5 = 6"),
    ("make an equation that equals 12 with the five", "5 + 7"),
    ("make an equation totalling twelve", "5 + 7"),
    ("can you make an equation for thirteen?", "6 + 7"),
];

/// Values that must go left, and right.
type Sides = (&'static [&'static str], &'static [&'static str]);

/// Retrieval instructions and the values that must go left and right.
const RETRIEVAL: &[(&str, Sides)] = &[
    (
        "move the cubes below 4 to the left side, everything else to the right side",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "anything smaller than four goes on the left; the others go on the right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "cubes less than 4 left, remaining cubes right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "put cubes with values under four in the left area, put the others in the right area",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "I want the numbers lower than 4 on the left and all the rest on the right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "split the cubes at 4: smaller ones left, the others right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "those below 4 go to the left zone and the other ones to the right zone",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "the right side gets 4 and up, the left side gets the rest",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "put the cubes of at least 4 on the right and all others on the left",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "numbers bigger than 3 on the right please, the rest left",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "put everything greater than or equal to 4 on the right and everything else on the left",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "the cubes with 3 or less go left and the cubes with 4 or more go right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "move cubes not greater than 3 to the left and the remaining ones to the right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "left for anything up to 3, right for the others",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
    (
        "could you put the blocks that are less than five on the left and the others on the right?",
        (&["1", "2", "3", "4"], &["5", "6", "7"]),
    ),
    (
        "put the numbers under 6 on the right and the rest on the left",
        (&["6", "7"], &["1", "2", "3", "4", "5"]),
    ),
    (
        "smaller than two to the left, the others to the right",
        (&["1"], &["2", "3", "4", "5", "6", "7"]),
    ),
    (
        "place cubes below 7 on the left side and the others on the right side",
        (&["1", "2", "3", "4", "5", "6"], &["7"]),
    ),
    (
        "put cubes exceeding 5 on the right and the rest on the left",
        (&["1", "2", "3", "4", "5"], &["6", "7"]),
    ),
    (
        "cubes higher than 2 to the right, others to the left",
        (&["1", "2"], &["3", "4", "5", "6", "7"]),
    ),
    (
        "the even numbers go on the left and the odd numbers on the right",
        (&["2", "4", "6"], &["1", "3", "5", "7"]),
    ),
    (
        "put odd cubes left and even cubes right",
        (&["1", "3", "5", "7"], &["2", "4", "6"]),
    ),
    ("move the even cubes to the right", (&[], &["2", "4", "6"])),
    (
        "put every odd block on the left side",
        (&["1", "3", "5", "7"], &[]),
    ),
    (
        "put the prime numbers on the left and the rest on the right",
        (&["2", "3", "5", "7"], &["1", "4", "6"]),
    ),
    (
        "move the cubes from 3 to 5 to the right",
        (&[], &["3", "4", "5"]),
    ),
    (
        "put the numbers between 1 and 3 on the left",
        (&["1", "2", "3"], &[]),
    ),
    (
        "cubes between two and six on the right, the others on the left",
        (&["1", "7"], &["2", "3", "4", "5", "6"]),
    ),
    (
        "place the cubes greater than 1 and less than 4 on the left",
        (&["2", "3"], &[]),
    ),
    (
        "put cubes bigger than 5 or smaller than 2 on the right",
        (&[], &["1", "6", "7"]),
    ),
    (
        "everything except the 4 goes to the left",
        (&["1", "2", "3", "5", "6", "7"], &[]),
    ),
    (
        "all cubes but the 7 go right",
        (&[], &["1", "2", "3", "4", "5", "6"]),
    ),
    ("put only the 2 on the left", (&["2"], &[])),
    ("move the 6 to the right side", (&[], &["6"])),
    ("put the 1 and the 7 on the right", (&[], &["1", "7"])),
    ("put the cubes equal to 3 on the left", (&["3"], &[])),
    ("put the multiples of 3 on the right", (&[], &["3", "6"])),
    (
        "move multiples of two to the left and the others to the right",
        (&["2", "4", "6"], &["1", "3", "5", "7"]),
    ),
    ("the cubes above five go on the right", (&[], &["6", "7"])),
    ("cubes over three to the left", (&["4", "5", "6", "7"], &[])),
    (
        "put numbers no less than 6 on the right",
        (&[], &["6", "7"]),
    ),
    (
        "put the cubes that are not less than 5 on the left",
        (&["5", "6", "7"], &[]),
    ),
    ("put cubes at most two on the right", (&[], &["1", "2"])),
    (
        "place the blocks of value 4 or above on the left and the others on the right",
        (&["4", "5", "6", "7"], &["1", "2", "3"]),
    ),
    (
        "put cubes smaller than 3 on the left and cubes bigger than 5 on the right",
        (&["1", "2"], &["6", "7"]),
    ),
    (
        "put the cubes which aren't odd on the right",
        (&[], &["2", "4", "6"]),
    ),
    (
        "on the right: everything under 4. on the left: the rest.",
        (&["4", "5", "6", "7"], &["1", "2", "3"]),
    ),
    (
        "send the cubes less than three to the left area",
        (&["1", "2"], &[]),
    ),
    (
        "put the cubes lower than 5 on the left-hand side and the others on the right-hand side",
        (&["1", "2", "3", "4"], &["5", "6", "7"]),
    ),
    (
        "cubes smaller than 4 to the left please, and the rest to the right",
        (&["1", "2", "3"], &["4", "5", "6", "7"]),
    ),
];

#[test]
fn at_least_a_hundred_paraphrases() {
    assert!(FORMULA.len() + RETRIEVAL.len() >= 100);
}

#[test]
fn formula_paraphrases() {
    let mut failed = Vec::new();
    for (p, want) in FORMULA {
        match plan(p) {
            Ok(plan) if reads(&table(), &plan.steps) == *want => {}
            Ok(plan) => failed.push(format!(
                "{p:?}: reads {:?}, want {want:?}",
                reads(&table(), &plan.steps)
            )),
            Err(e) => failed.push(format!("{p:?}: {e}")),
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} failed:\n{}",
        failed.len(),
        FORMULA.len(),
        failed.join("\n")
    );
}

#[test]
fn retrieval_paraphrases() {
    let mut failed = Vec::new();
    for (p, (l, r)) in RETRIEVAL {
        let want = (
            l.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
            r.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        );
        match plan(p) {
            Ok(plan) => {
                let got = sides(&plan);
                if got != want {
                    failed.push(format!("{p:?}: {got:?}, want {want:?}"));
                }
            }
            Err(e) => failed.push(format!("{p:?}: {e}")),
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} failed:\n{}",
        failed.len(),
        RETRIEVAL.len(),
        failed.join("\n")
    );
}

/// Lowercased words with every number (digits or words) and side name replaced, so a test
/// phrasing and a bank template compare as forms.
fn form(text: &str) -> String {
    let numbers = [
        "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
        "twelve", "thirteen",
    ];
    text.to_lowercase()
        .split(|c: char| !c.is_alphanumeric() && c != '{' && c != '}')
        .filter(|w| !w.is_empty())
        .map(|w| {
            if w.chars().all(|c| c.is_ascii_digit())
                || numbers.contains(&w)
                || w == "{n}"
                || w == "{t}"
            {
                "N"
            } else if ["left", "right", "{a}", "{b}"].contains(&w) {
                "S"
            } else {
                w
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn none_of_them_is_in_a_bench_bank() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/bench");
    let mut bank = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let t: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            for key in ["formula", "retrieval"] {
                for v in t[key].as_array().unwrap() {
                    bank.push(form(v.as_str().unwrap()));
                }
            }
        }
    }
    assert!(bank.len() >= 40);
    let tests = FORMULA
        .iter()
        .map(|(p, _)| *p)
        .chain(RETRIEVAL.iter().map(|(p, _)| *p));
    let found: Vec<&str> = tests.filter(|p| bank.contains(&form(p))).collect();
    assert!(found.is_empty(), "bench phrasings: {found:?}");
}

/// Found by the held-out bench bank (seed 9090: "move the blocks below 6 over to the left…"
/// was refused as overlapping constraints), fixed after: "over to" is a direction.
#[test]
fn over_to_is_a_direction() {
    let p =
        plan("move the blocks below 6 over to the left and the others over to the right").unwrap();
    let want = (svec(&["1", "2", "3", "4", "5"]), svec(&["6", "7"]));
    assert_eq!(sides(&p), want);
    let p = plan("move the cubes over 5 to the right").unwrap();
    assert_eq!(sides(&p), (svec(&[]), svec(&["6", "7"])));
}

/// A number that counts cubes is not a cube's value: refused where it cannot be honoured.
#[test]
fn counts_are_not_values() {
    for p in [
        "make seven out of three numbers",
        "make an equation that equals 9 with 4 cubes",
        "put two cubes on the left",
        "move 3 blocks to the right side",
    ] {
        let e = plan(p).expect_err(p);
        assert_eq!(e.kind(), ace_core::ErrorKind::Unsupported, "{p}: {e}");
        assert!(e.message().contains("asks for"), "{p}: {e}");
    }
    // Two numbers, three cubes: what every equation here has.
    for p in [
        "make 7 using exactly two numbers",
        "arrange three cubes so they equal 7",
    ] {
        let p = plan(p).unwrap_or_else(|e| panic!("{p}: {e}"));
        assert_eq!(reads(&table(), &p.steps), "1 + 6");
    }
    let p = plan("build a full equation for 7 out of five cubes").unwrap();
    assert_eq!(reads(&table(), &p.steps), "1 + 6 = 7");
    // "split … at N" is the threshold, and names no cube.
    let p = plan("split the cubes at 5: bigger ones right, the rest left").unwrap();
    let want = (svec(&["1", "2", "3", "4", "5"]), svec(&["6", "7"]));
    assert_eq!(sides(&p), want);
}
