//! The rules planner against many phrasings, revisions, errors and symbolic checks.

use std::collections::BTreeMap;

use ace_core::{
    BuildContext, Delta, ErrorKind, ObjectRecord, Outcome, Plan, PlanRequest, Planner, Registry,
    ReplanRequest, ReplanScope, StackConfig, StepReport, SubGoal, Workflow,
};

use super::*;

fn cube(id: &str, value: &str, kind: &str) -> ObjectRecord {
    ObjectRecord {
        id: id.into(),
        name: format!("{value} cube"),
        attributes: [
            ("value".to_string(), value.to_string()),
            ("kind".to_string(), kind.to_string()),
        ]
        .into(),
        ..Default::default()
    }
}

/// The testkit's number-cubes table: digits 1–7, `+`, `-`, `=`.
pub(super) fn table() -> Vec<ObjectRecord> {
    let mut v: Vec<ObjectRecord> = (1..=7)
        .map(|n| cube(&format!("cube_{n}"), &n.to_string(), "digit"))
        .collect();
    v.push(cube("cube_plus", "+", "operator"));
    v.push(cube("cube_minus", "-", "operator"));
    v.push(cube("cube_equals", "=", "operator"));
    v
}

fn zones() -> Vec<String> {
    let mut z: Vec<String> = (1..=5).map(|i| format!("slot {i}")).collect();
    z.push("left area".into());
    z.push("right area".into());
    z
}

fn sim_zones() -> Vec<String> {
    let mut z: Vec<String> = (1..=5).map(|i| format!("slot_{i}")).collect();
    z.push("left_area".into());
    z.push("right_area".into());
    z
}

fn request(instruction: &str, objects: Vec<ObjectRecord>, zones: Vec<String>) -> PlanRequest {
    PlanRequest::new(instruction)
        .with_objects(objects)
        .with_zones(zones)
}

fn block_on<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .expect("a current-thread runtime")
        .block_on(f)
}

fn planner() -> RulesPlanner {
    RulesPlanner::new(RulesConfig::default()).unwrap()
}

fn plan_on(instruction: &str, objects: Vec<ObjectRecord>) -> ace_core::Result<Plan> {
    block_on(planner().plan(&request(instruction, objects, zones())))
}

pub(super) fn plan(instruction: &str) -> ace_core::Result<Plan> {
    plan_on(instruction, table())
}

fn value_of(objects: &[ObjectRecord], g: &SubGoal) -> String {
    let id = g
        .pick
        .object_id
        .as_deref()
        .expect("every step names its cube");
    objects
        .iter()
        .find(|o| o.id == id)
        .map(|o| o.attributes["value"].clone())
        .expect("the step names a cube on the table")
}

fn zone_of(g: &SubGoal) -> &str {
    match &g.place {
        ace_core::PlaceSpec::Zone { name } => name,
        other => panic!("expected a zone, got {other:?}"),
    }
}

/// What the slots read after the steps: `"1 + 6"`.
pub(super) fn reads(objects: &[ObjectRecord], steps: &[SubGoal]) -> String {
    let mut by_slot: BTreeMap<String, String> = BTreeMap::new();
    for g in steps {
        by_slot.insert(zone_of(g).to_string(), value_of(objects, g));
    }
    by_slot.into_values().collect::<Vec<_>>().join(" ")
}

fn ids(p: &Plan) -> Vec<&str> {
    p.steps.iter().map(|s| s.id.as_str()).collect()
}

// ---------------------------------------------------------------------------------------------
// Formula assembly

#[test]
fn formula_phrasings_for_seven() {
    let phrasings = [
        "make an equation that equals 7",
        "Make an equation that equals seven.",
        "make an equation equal to 7",
        "build a formula whose result is 7",
        "form an expression that gives seven",
        "assemble a sum equal to 7",
        "create an equation of 7",
        "I want an equation that equals 7",
        "can you make 7?",
        "make seven",
        "equation = 7",
        "arrange the cubes so the formula equals seven",
        "please put together an expression whose value is 7",
        "Form the number 7 using an equation",
        "make an equation with the result 7",
        "show me an expression that evaluates to 7",
        "equals 7: build an equation",
        "use the cubes to build an equation whose answer is seven",
        "seven should be the result of the equation",
        "create a sum that adds up to 7",
        "make a formula that totals seven",
        "build an equation for 7",
        "Assemble an expression: 7",
        "make 7 with the blocks",
        "construct an equation that equals 7 from the numbers",
        "EQUATION THAT EQUALS SEVEN",
    ];
    for p in phrasings {
        let plan = plan(p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
        assert_eq!(plan.steps.len(), 3, "{p:?}: {plan:?}");
        assert_eq!(reads(&table(), &plan.steps), "1 + 6", "{p:?}");
        assert_eq!(ids(&plan), ["f1", "f2", "f3"], "{p:?}");
        let zones: Vec<&str> = plan.steps.iter().map(zone_of).collect();
        assert_eq!(zones, ["slot 1", "slot 2", "slot 3"], "{p:?}");
    }
}

#[test]
fn formula_other_targets_and_constraints() {
    let cases = [
        ("make twelve", "5 + 7"),
        ("make an equation that equals 12", "5 + 7"),
        ("make an equation that equals 1 with minus", "2 - 1"),
        ("make 1 using subtraction", "2 - 1"),
        ("form the difference 3", "4 - 1"),
        ("make an equation that equals 7 using the 3", "3 + 4"),
        ("build an equation equal to seven with the 5", "2 + 5"),
        ("build 3 + 4", "3 + 4"),
        ("assemble three plus four", "3 + 4"),
        ("make 6 - 2", "6 - 2"),
        ("make an expression that equals 13", "6 + 7"),
    ];
    for (p, want) in cases {
        let plan = plan(p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
        assert_eq!(reads(&table(), &plan.steps), want, "{p:?}");
    }
}

#[test]
fn two_of_a_digit_need_two_cubes() {
    // Only one 1 cube: 2 = 1 + 1 is impossible, so it is 2 = 3 - 1.
    let p = plan("make an equation that equals 2").unwrap();
    assert_eq!(reads(&table(), &p.steps), "3 - 1");
    let mut objects = table();
    objects.push(cube("cube_1b", "1", "digit"));
    let p = plan_on("make an equation that equals 2", objects.clone()).unwrap();
    assert_eq!(reads(&objects, &p.steps), "1 + 1");
    let picked: Vec<_> = p
        .steps
        .iter()
        .filter_map(|s| s.pick.object_id.clone())
        .collect();
    assert_eq!(picked, ["cube_1", "cube_plus", "cube_1b"]);
}

#[test]
fn full_equation_adds_equals_and_result() {
    let p = plan("make the equation 3 + 4 = 7").unwrap();
    assert_eq!(p.steps.len(), 5);
    assert_eq!(reads(&table(), &p.steps), "3 + 4 = 7");
    assert_eq!(zone_of(&p.steps[3]), "slot 4");
    assert_eq!(zone_of(&p.steps[4]), "slot 5");
    let p = plan("make a full equation that equals 7").unwrap();
    assert_eq!(reads(&table(), &p.steps), "1 + 6 = 7");
    // Not a true equation.
    let e = plan("make 3 + 4 = 8").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.message().contains("not 8"), "{e}");
    // No equals cube: the left side only, and the message says why.
    let objects: Vec<_> = table()
        .into_iter()
        .filter(|o| o.id != "cube_equals")
        .collect();
    let p = plan_on("make a complete equation that equals 7", objects).unwrap();
    assert_eq!(p.steps.len(), 3);
    assert!(p.message.unwrap().contains("full equation"));
}

#[test]
fn operators_spellings_and_preference() {
    let mut objects = table();
    objects.push(cube("cube_times", "×", "operator"));
    let p = plan_on("make 12 using multiplication", objects.clone()).unwrap();
    assert_eq!(reads(&objects, &p.steps), "2 × 6");
    assert_eq!(p.steps[1].pick.text, "the × cube");
    // "*" and "x" cubes count as times.
    for spelling in ["*", "x"] {
        let mut objects = table();
        objects.push(cube("cube_times", spelling, "operator"));
        let p = plan_on("make 12 with times", objects.clone()).unwrap();
        assert_eq!(p.steps[1].pick.object_id.as_deref(), Some("cube_times"));
    }
    // Preference order from the config.
    let cfg = RulesConfig {
        prefer_operators: vec![Op::Sub, Op::Add],
        ..RulesConfig::default()
    };
    let p = block_on(
        RulesPlanner::new(cfg)
            .unwrap()
            .plan(&request("make 3", table(), zones())),
    )
    .unwrap();
    assert_eq!(reads(&table(), &p.steps), "4 - 1");
}

#[test]
fn formula_errors() {
    let e = plan("make an equation that equals 20").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Perception);
    assert!(e.message().contains("20 cannot be made"), "{e}");
    let e = plan("make 12 with times").unwrap_err();
    assert!(e.message().contains("cannot be made"), "{e}");
    for p in [
        "use the 12",
        "make an equation that equals 7 using the 12",
        "build 12 + 1",
    ] {
        let e = plan(p).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Perception, "{p}");
        assert!(
            e.message().contains("12 cube is not on the table"),
            "{p}: {e}"
        );
    }
    let e = plan("make an equation").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.message().contains("should equal"), "{e}");
    let e = plan("make an equation with 3 and 9 and 4").unwrap_err();
    assert!(e.kind() == ErrorKind::Unsupported || e.kind() == ErrorKind::Perception);
}

#[test]
fn sim_zone_names_are_used_as_spelled() {
    let p = block_on(planner().plan(&request(
        "make an equation that equals 7",
        table(),
        sim_zones(),
    )))
    .unwrap();
    let z: Vec<&str> = p.steps.iter().map(zone_of).collect();
    assert_eq!(z, ["slot_1", "slot_2", "slot_3"]);
    assert_eq!(p.steps[0].pick.text, "the 1 cube");
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    let p = block_on(planner().plan(&request(
        "put the cubes smaller than 4 on the left",
        table(),
        sim_zones(),
    )))
    .unwrap();
    assert!(p.steps.iter().all(|s| zone_of(s) == "left_area"));
    // A scene without the slots is a clear error.
    let e = block_on(planner().plan(&request("make 7", table(), vec!["left area".into()])))
        .unwrap_err();
    assert!(e.message().contains("no zone `slot 1`"), "{e}");
}

#[test]
fn outside_the_families_is_unsupported() {
    for p in [
        "wave hello",
        "stack the red block on the blue one",
        "what time is it",
        "",
        "open the drawer",
    ] {
        let e = plan(p).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unsupported, "{p:?}: {e}");
        let m = e.message();
        assert!(m.contains("formula assembly"), "{m}");
        assert!(m.contains("constraint retrieval"), "{m}");
        assert!(m.contains("[planner] kind = \"openai\""), "{m}");
    }
    let e = plan("pick the cubes smaller than 4").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.message().contains("not where"), "{e}");
    let e = plan_on("make 7", Vec::new()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Perception);
}

// ---------------------------------------------------------------------------------------------
// Constraint retrieval

/// (values to the left, values to the right).
pub(super) fn sides(p: &Plan) -> (Vec<String>, Vec<String>) {
    let mut l = Vec::new();
    let mut r = Vec::new();
    for s in &p.steps {
        let v = value_of(&table(), s);
        match zone_of(s) {
            "left area" => l.push(v),
            "right area" => r.push(v),
            z => panic!("unexpected zone {z}"),
        }
    }
    l.sort();
    r.sort();
    (l, r)
}

/// Values expected on the left and on the right.
type Sides = (Vec<&'static str>, Vec<&'static str>);

#[test]
fn retrieval_phrasings() {
    let split = (vec!["1", "2", "3"], vec!["4", "5", "6", "7"]);
    let cases: Vec<(&str, Sides)> = vec![
        (
            "put the cubes smaller than 4 on the left and the others on the right",
            split.clone(),
        ),
        (
            "Move the blocks less than four to the left area, and the rest to the right area.",
            split.clone(),
        ),
        (
            "put the numbers greater than 3 on the right and the rest on the left",
            split.clone(),
        ),
        (
            "cubes below 4 go left, everything else goes right",
            split.clone(),
        ),
        (
            "on the left put the cubes under 4; on the right, the remaining ones",
            split.clone(),
        ),
        ("left: below four; right: everything else", split.clone()),
        (
            "put cubes < 4 on the left and >= 4 on the right",
            split.clone(),
        ),
        (
            "put the cubes that are at most 3 on the left, others on the right",
            split.clone(),
        ),
        (
            "at least 4 on the right, the rest on the left",
            split.clone(),
        ),
        (
            "Put all cubes less than 4 to the left. Others to the right.",
            split.clone(),
        ),
        (
            "put cubes with a value of 3 or less on the left and the others on the right",
            split.clone(),
        ),
        (
            "put the cubes that are not smaller than 4 on the right and the rest on the left",
            split.clone(),
        ),
        (
            "sort the blocks: bigger than 3 right, otherwise left",
            split.clone(),
        ),
        (
            "put the cubes greater than three on the right side and the remaining cubes on the left side",
            split.clone(),
        ),
        (
            "Place the blocks which are more than 3 on the right, all other cubes on the left",
            split.clone(),
        ),
        (
            "put the cubes smaller than or equal to 3 on the left and the rest on the right",
            split.clone(),
        ),
        (
            "put the cubes equal to or greater than 4 on the right, the rest left",
            split.clone(),
        ),
        (
            "the numbers no more than 3 go to the left area and the others to the right area",
            split.clone(),
        ),
        (
            "move the small cubes, those under 4, to the left and the rest to the right",
            split.clone(),
        ),
        (
            "put even cubes on the left and odd cubes on the right",
            (vec!["2", "4", "6"], vec!["1", "3", "5", "7"]),
        ),
        (
            "put the odd numbers to the right",
            (vec![], vec!["1", "3", "5", "7"]),
        ),
        (
            "move the cubes between 2 and 5 to the left",
            (vec!["2", "3", "4", "5"], vec![]),
        ),
        (
            "put the cubes from 2 to 4 on the left and the others on the right",
            (vec!["2", "3", "4"], vec!["1", "5", "6", "7"]),
        ),
        ("put the cube equal to 4 on the right", (vec![], vec!["4"])),
        ("put the 4 on the right", (vec![], vec!["4"])),
        (
            "move every cube over 5 to the right side",
            (vec![], vec!["6", "7"]),
        ),
        (
            "put cubes larger than 2 and smaller than 6 on the right",
            (vec![], vec!["3", "4", "5"]),
        ),
        (
            "put the cubes smaller than 2 or bigger than 6 on the left",
            (vec!["1", "7"], vec![]),
        ),
        (
            "move cubes smaller than 4 to the left and larger than 4 to the right",
            (vec!["1", "2", "3"], vec!["5", "6", "7"]),
        ),
        ("put the 3 and the 5 on the left", (vec!["3", "5"], vec![])),
        (
            "put the cubes that aren't even on the left",
            (vec!["1", "3", "5", "7"], vec![]),
        ),
        (
            "put twelve and smaller on the left",
            (vec!["1", "2", "3", "4", "5", "6", "7"], vec![]),
        ),
        (
            "cubes other than 4 go to the right",
            (vec![], vec!["1", "2", "3", "5", "6", "7"]),
        ),
        (
            "put the blocks smaller than 4 on the right and the rest on the left",
            (vec!["4", "5", "6", "7"], vec!["1", "2", "3"]),
        ),
    ];
    assert!(cases.len() >= 20);
    for (p, (l, r)) in cases {
        let plan = plan(p).unwrap_or_else(|e| panic!("{p:?}: {e}"));
        let (gl, gr) = sides(&plan);
        assert_eq!(
            (gl, gr),
            (
                l.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
                r.iter().map(|s| s.to_string()).collect::<Vec<_>>()
            ),
            "{p:?}"
        );
        for (i, s) in plan.steps.iter().enumerate() {
            assert_eq!(s.id, format!("r{}", i + 1));
            assert!(s.pick.object_id.is_some());
        }
    }
}

#[test]
fn retrieval_errors_and_skips() {
    // A constraint no cube meets: nothing to move, said plainly; not an error.
    let p = plan("put the cubes greater than 9 on the left").unwrap();
    assert!(p.steps.is_empty());
    let m = p.message.unwrap();
    assert!(
        m.contains("nothing to move") && m.contains("no cube on the table is greater than 9"),
        "{m}"
    );
    let e = plan("put the 12 on the left").unwrap_err();
    assert!(e.message().contains("12 cube is not on the table"), "{e}");
    let e =
        plan("put the cubes smaller than 5 on the left and the cubes greater than 3 on the right")
            .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.message().contains("overlap"), "{e}");
    let e = plan("put the rest on the left").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    // Cubes already in their zone do not move.
    let mut objects = table();
    objects[0].zone = Some("left_area".into());
    let p = plan_on("put the cubes smaller than 3 on the left", objects.clone()).unwrap();
    assert_eq!(reads(&objects, &p.steps), "2");
    objects[1].zone = Some("left area".into());
    let p = plan_on("put the cubes smaller than 3 on the left", objects).unwrap();
    assert!(p.steps.is_empty());
    assert!(p.message.unwrap().contains("already in place"));
}

/// Instructions the rules planner cannot read exactly are refused, saying why, never guessed.
#[test]
fn inexact_instructions_are_refused_not_guessed() {
    let refused: Vec<(&str, &str)> = vec![
        ("build an equation equal to 2.25", "fractional"),
        (
            "put the cubes smaller than on the left",
            "compares with no number",
        ),
        ("make an equation that equals -5", "negative"),
        ("make an equation that equals − 5", "negative"),
        ("build a formula equal to minus 3", "negative"),
        ("make an equation that equals negative 2", "negative"),
        ("make an equation that equals 7.5", "fractional"),
        ("make an equation that equals 7,5", "fractional"),
        (
            "make an equation that equals seven and a half",
            "fractional",
        ),
        ("create an expression that totals 3.0", "fractional"),
        (
            "make an equation that equals 99999999999999999999999",
            "too large",
        ),
        ("make an equation that equals 5000000", "too large"),
        (
            "put the cubes smaller than 99999999999999999999 on the left",
            "too large",
        ),
        ("put the cubes greater than -1 on the right", "negative"),
        ("put the cubes smaller than 2.5 on the left", "fractional"),
        (
            "put the cubes below 4.5 on the left and the rest on the right",
            "fractional",
        ),
        (
            "put the bigger or equal ones on the right",
            "compares with no number",
        ),
        (
            "put the smaller ones on the left",
            "compares with no number",
        ),
        (
            "move the larger cubes to the right",
            "compares with no number",
        ),
        (
            "put the cubes that are at least as big on the left",
            "compares with no number",
        ),
        (
            "put the cubes at most on the left",
            "compares with no number",
        ),
        (
            "put the cubes greater or equal on the right",
            "compares with no number",
        ),
        (
            "put the higher numbers on the right and the rest on the left",
            "compares with no number",
        ),
        (
            "put everything except on the left",
            "compares with no number",
        ),
        (
            "put the cubes other than on the right",
            "compares with no number",
        ),
        ("put the cubes under half on the left", "fractional"),
        ("make an equation that equals a quarter", "fractional"),
        ("make a formula whose result is -7", "negative"),
        ("make the equation 3 + 4 = 7.0", "fractional"),
        ("put cubes less than minus 2 on the left", "negative"),
        ("put the cubes between -2 and 3 on the left", "negative"),
        ("put the cubes from 1.5 to 4 on the right", "fractional"),
        ("make an equation that equals 10000000000", "too large"),
        (
            "put the cubes smaller than 4000000 on the left",
            "too large",
        ),
    ];
    assert!(refused.len() >= 30);
    for (instruction, why) in refused {
        let e = plan(instruction)
            .err()
            .unwrap_or_else(|| panic!("{instruction}: planned"));
        assert_eq!(e.kind(), ErrorKind::Unsupported, "{instruction}: {e}");
        assert!(e.message().contains(why), "{instruction}: {e}");
        assert!(
            formula_target(instruction).is_none() && retrieval_sides(instruction).is_none(),
            "{instruction}: scorers must not read it either"
        );
    }
    // What stays exact still plans: subtraction, ranges with a hyphen, bounds with numbers.
    for ok in [
        "make an equation that equals 5 using 7 - 2",
        "make 7 minus 2",
        "put the cubes from 2-4 on the left and the rest on the right",
        "put the cubes 4 or more on the right and the rest on the left",
        "put the cubes greater than or equal to 4 on the right and the others on the left",
        "put the cubes at least 4 on the right and the rest on the left",
        "put every cube except the 3 on the left",
    ] {
        assert!(plan(ok).is_ok(), "{ok}: {:?}", plan(ok).err());
    }
    // The colon form and a bound that takes the number of the one before it.
    let p = plan("cubes below four: left. the others: right").unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["1", "2", "3"]), svec(&["4", "5", "6", "7"]))
    );
    let p = plan("cubes below 4: right. the others: left").unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["4", "5", "6", "7"]), svec(&["1", "2", "3"]))
    );
    let p = plan("put numbers smaller than 4 to the left and bigger or equal ones to the right")
        .unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["1", "2", "3"]), svec(&["4", "5", "6", "7"]))
    );
    let p = plan("put numbers smaller than 4 to the right and bigger or equal ones to the left")
        .unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["4", "5", "6", "7"]), svec(&["1", "2", "3"]))
    );
    // "greater than or equal to 4" means 4 too: it goes right.
    let p =
        plan("put the cubes greater than or equal to 4 on the right and the others on the left")
            .unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["1", "2", "3"]), svec(&["4", "5", "6", "7"]))
    );
    let p = plan("put the cubes at most 4 on the left and the others on the right").unwrap();
    assert_eq!(
        sides(&p),
        (svec(&["1", "2", "3", "4"]), svec(&["5", "6", "7"]))
    );
}

pub(super) fn svec(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

// ---------------------------------------------------------------------------------------------
// Revisions

fn report(step: &str, outcome: Outcome, attempt: u32) -> StepReport {
    StepReport {
        step_id: step.into(),
        description: String::new(),
        outcome,
        attempt,
        ticks: 0,
        grounding_score: 1.0,
    }
}

struct Task {
    instruction: String,
    objects: Vec<ObjectRecord>,
    workflow: Workflow,
    history: Vec<StepReport>,
}

impl Task {
    fn new(instruction: &str, objects: Vec<ObjectRecord>) -> Task {
        let p = plan_on(instruction, objects.clone()).unwrap();
        Task {
            instruction: instruction.into(),
            objects,
            workflow: Workflow::new(p.steps),
            history: Vec::new(),
        }
    }

    fn succeed(&mut self) {
        let id = self.workflow.active().unwrap().id.clone();
        self.history
            .push(report(&id, Outcome::Succeeded { iou: 0.9 }, 1));
        self.workflow.advance().unwrap();
    }

    fn fail(&mut self, outcome: Outcome, times: u32) {
        let id = self.workflow.active().unwrap().id.clone();
        for a in 1..=times {
            self.history.push(report(&id, outcome.clone(), a));
        }
    }

    fn replan(&mut self, delta: Delta, scope: ReplanScope) -> ace_core::Result<Plan> {
        let req = ReplanRequest::new(
            request(&self.instruction, self.objects.clone(), zones()),
            self.workflow.clone(),
            delta,
            scope,
        )
        .with_history(self.history.clone());
        let p = block_on(planner().replan(&req))?;
        match scope {
            ReplanScope::Local => self.workflow.replace_active(p.steps.clone()),
            ReplanScope::Global => self.workflow.replace_remaining(p.steps.clone()),
        }
        // Ids stay unique across the whole task.
        let mut all: Vec<&str> = self
            .workflow
            .steps()
            .iter()
            .map(|s| s.goal.id.as_str())
            .collect();
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!(
            all.len(),
            n,
            "duplicate step ids: {:?}",
            self.workflow.steps()
        );
        Ok(p)
    }

    fn reads(&self) -> String {
        let steps: Vec<SubGoal> = self
            .workflow
            .done()
            .chain(self.workflow.remaining())
            .cloned()
            .collect();
        reads(&self.objects, &steps)
    }

    fn lose(&mut self, id: &str) {
        let active = self.workflow.active().unwrap().id.clone();
        self.history.push(report(&active, Outcome::TargetLost, 1));
        self.objects.retain(|o| o.id != id);
    }

    fn feedback(&self, text: &str) -> Delta {
        Delta::Feedback {
            step_id: self.workflow.active().unwrap().id.clone(),
            text: text.into(),
        }
    }
}

fn said(text: &str) -> Delta {
    Delta::UserMessage { text: text.into() }
}

fn scene_change(step: &str) -> Delta {
    Delta::SceneChange {
        description: format!("the object for step `{step}` (x) cannot be found"),
    }
}

fn with_twins() -> Vec<ObjectRecord> {
    let mut v = table();
    v.push(cube("cube_6b", "6", "digit"));
    v.push(cube("cube_plus_b", "+", "operator"));
    v
}

#[test]
fn failure_reissues_remaining_with_a_substitute() {
    let mut t = Task::new("make an equation that equals 7", with_twins());
    t.succeed();
    t.succeed();
    // The 6 missed three times: the twin 6 takes over.
    t.fail(Outcome::GraspMissed, 3);
    let last = t.history.last().unwrap().clone();
    let p = t
        .replan(Delta::Outcome { report: last }, ReplanScope::Global)
        .unwrap();
    assert_eq!(ids(&p), ["f3-r1"]);
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_6b"));
    assert_eq!(zone_of(&p.steps[0]), "slot 3");
    assert_eq!(t.reads(), "1 + 6");
    assert!(p.message.unwrap().contains("Re-issuing"));
}

#[test]
fn one_failure_or_no_twin_reissues_the_same_cube() {
    let mut t = Task::new("make an equation that equals 7", table());
    t.fail(Outcome::Dropped, 1);
    let last = t.history.last().unwrap().clone();
    let p = t
        .replan(Delta::Outcome { report: last }, ReplanScope::Global)
        .unwrap();
    assert_eq!(ids(&p), ["f1-r1", "f2-r1", "f3-r1"]);
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    // Repeated failures and no other 1: the same cube again.
    t.fail(Outcome::GraspMissed, 3);
    let last = t.history.last().unwrap().clone();
    let p = t
        .replan(Delta::Outcome { report: last }, ReplanScope::Global)
        .unwrap();
    assert_eq!(ids(&p), ["f1-r2", "f2-r2", "f3-r2"]);
    assert_eq!(t.reads(), "1 + 6");
}

#[test]
fn lost_cube_is_replaced_or_the_equation_rechosen() {
    // A twin exists: it replaces the lost cube.
    let mut t = Task::new("make an equation that equals 7", with_twins());
    t.succeed();
    t.lose("cube_plus");
    let p = t.replan(scene_change("f2"), ReplanScope::Global).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_plus_b"));
    assert_eq!(t.reads(), "1 + 6");

    // No twin, nothing placed yet: another equation.
    let mut t = Task::new("make an equation that equals 7", table());
    t.lose("cube_1");
    let p = t.replan(scene_change("f1"), ReplanScope::Global).unwrap();
    assert_eq!(t.reads(), "2 + 5");
    assert!(p.message.unwrap().contains("Revised to 2 + 5 = 7"));

    // The lost cube is still in memory: the history says it is gone.
    let mut t = Task::new("make an equation that equals 7", table());
    let active = t.workflow.active().unwrap().id.clone();
    t.history.push(report(&active, Outcome::TargetLost, 1));
    t.replan(scene_change(&active), ReplanScope::Global)
        .unwrap();
    assert_eq!(t.reads(), "2 + 5");

    // The operand after "1 +" is gone and no other 6 exists: a clear error.
    let mut t = Task::new("make an equation that equals 7", table());
    t.succeed();
    t.succeed();
    t.lose("cube_6");
    let e = t
        .replan(scene_change("f3"), ReplanScope::Global)
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Perception);
    assert!(e.message().contains("cannot go on"), "{e}");
    assert!(e.message().contains("already placed"), "{e}");
}

#[test]
fn local_feedback_revises_the_active_step() {
    // "use the 5 instead" on the first operand: honoured, with a warning about the sum.
    let mut t = Task::new("make an equation that equals 7", table());
    let d = t.feedback("use the 5 instead");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(ids(&p), ["f1-r1"]);
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_5"));
    assert_eq!(p.steps[0].pick.text, "the 5 cube");
    assert_eq!(zone_of(&p.steps[0]), "slot 1");
    assert!(p.message.unwrap().contains("makes 11, not 7"));
    // …and a later global revision fixes the rest around it.
    t.succeed();
    let p = t
        .replan(said("fix the equation"), ReplanScope::Global)
        .unwrap();
    assert_eq!(t.reads(), "5 + 2");
    assert_eq!(ids(&p), ["f2-r1", "f3-r1"]);

    // "no, the other one" with a twin picks the twin; without one, the same cube again.
    let mut t = Task::new("make an equation that equals 7", with_twins());
    t.succeed();
    let d = t.feedback("no, the other one");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_plus_b"));
    assert!(!p.message.unwrap().contains("Warning"));
    let mut t = Task::new("make an equation that equals 7", table());
    let d = t.feedback("not that one");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    assert!(p.message.unwrap().contains("no other 1 cube"));

    // "put it in slot 4": the slots read "1 + _ 6" → still 1 + 6.
    let mut t = Task::new("make an equation that equals 7", table());
    t.succeed();
    t.succeed();
    let d = t.feedback("put it in slot 4");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(zone_of(&p.steps[0]), "slot 4");
    assert_eq!(t.reads(), "1 + 6");

    // "use minus" on the operator.
    let mut t = Task::new("make an equation that equals 7", table());
    t.succeed();
    let d = t.feedback("use minus");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_minus"));
    assert!(p.message.unwrap().contains("Warning"));

    // "use the 12": not on the table, so the step stays and the message says so.
    let mut t = Task::new("make an equation that equals 7", table());
    let d = t.feedback("use the 12");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    assert!(p.message.unwrap().contains("12 cube is not on the table"));
}

#[test]
fn global_feedback_revises_every_remaining_step() {
    let mut t = Task::new("make 3", table());
    assert_eq!(t.reads(), "1 + 2");
    t.replan(said("use minus"), ReplanScope::Global).unwrap();
    assert_eq!(t.reads(), "4 - 1");

    let mut t = Task::new("make an equation that equals 7", table());
    t.replan(said("use the 5 instead"), ReplanScope::Global)
        .unwrap();
    assert_eq!(t.reads(), "5 + 2");

    let mut t = Task::new("make an equation that equals 7", table());
    t.replan(said("not the 1"), ReplanScope::Global).unwrap();
    assert_eq!(t.reads(), "2 + 5");

    let mut t = Task::new("make an equation that equals 7", table());
    t.replan(said("no, the other one"), ReplanScope::Global)
        .unwrap();
    assert_eq!(t.reads(), "2 + 5");

    let mut t = Task::new("make an equation that equals 7", table());
    t.succeed();
    t.succeed();
    t.replan(said("put it in slot 4"), ReplanScope::Global)
        .unwrap();
    assert_eq!(zone_of(t.workflow.active().unwrap()), "slot 4");

    // Impossible requests keep the plan and say why.
    let mut t = Task::new("make an equation that equals 7", table());
    let p = t.replan(said("use minus"), ReplanScope::Global).unwrap();
    assert_eq!(t.reads(), "1 + 6");
    assert!(p.message.unwrap().contains("kept the plan"));
    let p = t.replan(said("use the 12"), ReplanScope::Global).unwrap();
    assert!(p.message.unwrap().contains("12 cube is not on the table"));

    // A new target during the run.
    let mut t = Task::new("make an equation that equals 7", table());
    t.replan(said("actually, make it equal 5"), ReplanScope::Global)
        .unwrap();
    assert_eq!(t.reads(), "1 + 4");

    // Everything done: nothing left, the check passes.
    let mut t = Task::new("make an equation that equals 7", table());
    t.succeed();
    t.succeed();
    t.succeed();
    let p = t.replan(said("thanks"), ReplanScope::Global).unwrap();
    assert!(p.steps.is_empty());
    assert!(p.message.unwrap().contains("1 + 6 = 7 is complete"));
}

/// A false success the pixel grounder found: the last cube to move could not be found, the
/// planner skipped it and said "Every cube is where its constraint says", and the run ended
/// Succeeded with that cube on the wrong side.
#[test]
fn a_lost_cube_leaves_a_retrieval_task_unfinished_not_done() {
    let instr = "put the cubes smaller than 4 on the left and the others on the right";
    let mut t = Task::new(instr, table());
    while t.workflow.remaining().count() > 1 {
        t.succeed();
    }
    let last = t.workflow.active().unwrap().pick.object_id.clone().unwrap();
    t.lose(&last);
    let e = t
        .replan(scene_change("the last cube"), ReplanScope::Global)
        .unwrap_err();
    assert_eq!(e.kind(), ace_core::ErrorKind::Unsupported);
    let text = e.to_string();
    assert!(
        text.contains("cannot be found") && text.contains("not finished"),
        "{text}"
    );
}

#[test]
fn retrieval_revisions() {
    let instr = "put the cubes smaller than 4 on the left and the others on the right";
    // A lost cube is dropped; the others stay.
    let mut t = Task::new(instr, table());
    t.succeed();
    t.lose("cube_2");
    let p = t.replan(scene_change("r2"), ReplanScope::Global).unwrap();
    assert_eq!(p.steps.len(), 5);
    assert!(
        p.steps
            .iter()
            .all(|s| s.pick.object_id.as_deref() != Some("cube_2"))
    );
    assert!(p.message.unwrap().contains("cannot be found"));
    // A cube that keeps failing goes last.
    let mut t = Task::new(instr, table());
    t.fail(Outcome::GraspMissed, 3);
    let last = t.history.last().unwrap().clone();
    let p = t
        .replan(Delta::Outcome { report: last }, ReplanScope::Global)
        .unwrap();
    assert_eq!(
        p.steps.last().unwrap().pick.object_id.as_deref(),
        Some("cube_1")
    );
    assert_eq!(p.steps[0].id, "r2-r1");
    // Local: "put it on the right" is honoured with a note.
    let mut t = Task::new(instr, table());
    let d = t.feedback("put it on the right");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps.len(), 1);
    assert_eq!(zone_of(&p.steps[0]), "right area");
    assert!(p.message.unwrap().contains("as you asked"));
    // Local: "not that one" with no twin shows the same cube again.
    let d = t.feedback("not that one");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    // Local: "use the 3 instead" moves the 3 now and drops its later step.
    let mut t = Task::new(instr, table());
    let d = t.feedback("use the 3 instead");
    let p = t.replan(d, ReplanScope::Local).unwrap();
    assert_eq!(p.steps[0].pick.object_id.as_deref(), Some("cube_3"));
    assert_eq!(zone_of(&p.steps[0]), "left area");
    // Global: "skip the 3" leaves it.
    let mut t = Task::new(instr, table());
    let p = t.replan(said("skip the 3"), ReplanScope::Global).unwrap();
    assert_eq!(p.steps.len(), 6);
    assert!(
        p.steps
            .iter()
            .all(|s| s.pick.object_id.as_deref() != Some("cube_3"))
    );
    // Global: a new constraint replaces the remaining steps.
    let mut t = Task::new(instr, table());
    t.succeed();
    let p = t
        .replan(
            said("now put the even ones on the right"),
            ReplanScope::Global,
        )
        .unwrap();
    let moved: Vec<_> = p.steps.iter().map(|s| value_of(&table(), s)).collect();
    assert_eq!(moved, ["2", "4", "6"]);
    assert!(p.steps.iter().all(|s| zone_of(s) == "right area"));
    // All done: empty.
    let mut t = Task::new("put the 4 on the right", table());
    t.succeed();
    let p = t.replan(said("ok"), ReplanScope::Global).unwrap();
    assert!(p.steps.is_empty());
}

#[test]
fn unsupported_instruction_is_an_error_in_replan_too() {
    let req = ReplanRequest::new(
        request("dance", table(), zones()),
        Workflow::default(),
        said("hi"),
        ReplanScope::Global,
    );
    let e = block_on(planner().replan(&req)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
}

// ---------------------------------------------------------------------------------------------
// Registry

#[test]
fn registers_with_a_typed_config() {
    let mut r = Registry::new();
    register(&mut r);
    ace_testkit::register(&mut r);
    assert!(
        r.kinds(ace_core::Slot::Planner)
            .contains(&"rules".to_string())
    );
    let stack = |planner: &str| {
        format!(
            "[planner]\nkind = \"rules\"\n{planner}\n[grounder]\nkind = \"fake\"\n[tracker]\nkind = \"fake\"\n\
             [policy]\nkind = \"scripted\"\n[arm]\nkind = \"recording\"\n[camera]\nkind = \"fake\"\n\
             [approval]\nkind = \"auto\"\n[memory]\nkind = \"in-memory\"\n"
        )
    };
    let ok = StackConfig::parse(
        &stack("prefer_operators = [\"-\", \"+\"]\nleft_zone = \"left_area\""),
        "test.toml",
        ".".into(),
    )
    .unwrap();
    r.validate(&ok).unwrap();
    let built = r.build(&ok, &BuildContext::new(".", 0)).unwrap();
    assert_eq!(built.planner.info().kind, "rules");
    let bad = StackConfig::parse(&stack("prefer = [\"-\"]"), "test.toml", ".".into()).unwrap();
    let e = r.validate(&bad).unwrap_err();
    assert!(e.to_string().contains("prefer"), "{e}");
    let bad = StackConfig::parse(&stack("slots = [\"a\"]"), "test.toml", ".".into()).unwrap();
    let e = r.build(&bad, &BuildContext::new(".", 0)).unwrap_err();
    assert!(e.to_string().contains("slots"), "{e}");
}
