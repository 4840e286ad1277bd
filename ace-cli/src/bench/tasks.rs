//! The seam between a finished run and the task it was asked: each task family the simulator's
//! ground truth can judge is a [`TaskCheck`]. `ace run` asks the checks in turn and the first
//! that reads the instruction as its own judges the final scene, so the run command names no
//! planner and no task; a lab's task is one more `TaskCheck`.

use ace_backends::sim::SimTruth;
use ace_core::{Event, Memory};

use super::trial::{GroundTruth, formula_score, in_zone};

/// A task family's ground-truth judge.
pub trait TaskCheck: Send + Sync {
    /// The family's name (`formula`, `retrieval`).
    fn family(&self) -> &'static str;

    /// What the instruction asks, when it is this family's (`None` otherwise).
    ///
    /// # Behavior
    /// Pure: reads only the text. Returns a short, human-readable statement of the goal.
    fn asked(&self, instruction: &str) -> Option<String>;

    /// Whether the final scene satisfies the instruction, and the fine-grained score out of 20
    /// where the family has one.
    ///
    /// # Behavior
    /// Reads the run's events and replayed memory and the simulator's ground truth; `None`
    /// when the instruction is not this family's.
    fn judge(
        &self,
        instruction: &str,
        events: &[Event],
        mem: &Memory,
        truth: &SimTruth,
    ) -> Option<(bool, Option<u32>)>;
}

/// Semantic formula assembly ("make an equation that equals 7"): satisfied when the three
/// slots hold a true equation; scored by the paper's 20-point rubric.
#[derive(Debug, Default)]
pub struct FormulaCheck;

impl TaskCheck for FormulaCheck {
    fn family(&self) -> &'static str {
        "formula"
    }

    fn asked(&self, instruction: &str) -> Option<String> {
        ace_backends::rules::formula_target(instruction).map(|t| format!("target {t}"))
    }

    fn judge(
        &self,
        instruction: &str,
        events: &[Event],
        mem: &Memory,
        truth: &SimTruth,
    ) -> Option<(bool, Option<u32>)> {
        let target = ace_backends::rules::formula_target(instruction)?;
        let fgs = formula_score(events, mem, truth, target);
        Some((fgs.equation == 2, Some(fgs.total)))
    }
}

/// Constraint retrieval ("put the cubes smaller than 4 on the left…"): satisfied when every
/// numbered cube the constraints name stands in its side's area.
#[derive(Debug, Default)]
pub struct RetrievalCheck;

impl TaskCheck for RetrievalCheck {
    fn family(&self) -> &'static str {
        "retrieval"
    }

    fn asked(&self, instruction: &str) -> Option<String> {
        let side_of = ace_backends::rules::retrieval_sides(instruction)?;
        let mut left = Vec::new();
        let mut right = Vec::new();
        for v in 0..=9 {
            match side_of(v) {
                Some("left") => left.push(v.to_string()),
                Some("right") => right.push(v.to_string()),
                _ => {}
            }
        }
        Some(format!(
            "left {{{}}}, right {{{}}}",
            left.join(","),
            right.join(",")
        ))
    }

    fn judge(
        &self,
        instruction: &str,
        _events: &[Event],
        _mem: &Memory,
        truth: &SimTruth,
    ) -> Option<(bool, Option<u32>)> {
        let side_of = ace_backends::rules::retrieval_sides(instruction)?;
        let ok = truth
            .objects
            .iter()
            .filter_map(|o| o.symbol.parse::<i64>().ok().map(|v| (o, v)))
            .all(|(o, v)| match side_of(v) {
                Some(side) => in_zone(truth, &o.id, &format!("{side}_area")),
                None => true,
            });
        Some((ok, None))
    }
}

/// The families ace ships: formula assembly and constraint retrieval.
pub fn builtin() -> Vec<Box<dyn TaskCheck>> {
    vec![Box::new(FormulaCheck), Box::new(RetrievalCheck)]
}

/// Judges a finished run with the first check that reads its instruction; `None` when none does.
pub fn judge(
    checks: &[Box<dyn TaskCheck>],
    events: &[Event],
    mem: &Memory,
    truth: &SimTruth,
    engine_succeeded: bool,
) -> Option<GroundTruth> {
    let instruction = &mem.live.instruction;
    checks.iter().find_map(|c| {
        let asked = c.asked(instruction)?;
        let (satisfied, score) = c.judge(instruction, events, mem, truth)?;
        Some(GroundTruth {
            task: c.family().to_string(),
            asked,
            satisfied,
            score,
            agrees: satisfied == engine_succeeded,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ace_backends::sim::{TruthObject, TruthZone};

    fn cube(symbol: &str, x: f64, y: f64) -> TruthObject {
        TruthObject {
            id: format!("cube_{symbol}"),
            symbol: symbol.into(),
            kind: "digit".into(),
            position: [x, y, 0.0125],
            yaw: 0.0,
            held: false,
        }
    }

    fn scene(two_at: f64) -> SimTruth {
        let area = |name: &str, y: f64| TruthZone {
            name: name.into(),
            centre: [0.14, y, 0.0],
            half: [0.07, 0.05],
        };
        SimTruth {
            objects: vec![cube("2", 0.14, two_at), cube("7", 0.14, 0.14)],
            zones: vec![area("left_area", -0.14), area("right_area", 0.14)],
            grasp_point: None,
        }
    }

    fn judged(instruction: &str, truth: &SimTruth) -> Option<GroundTruth> {
        let mut mem = Memory::default();
        mem.live.instruction = instruction.into();
        judge(&builtin(), &[], &mem, truth, true)
    }

    #[test]
    fn the_first_family_that_reads_the_instruction_judges_it() {
        let i = "put the cubes smaller than 5 on the left and the others on the right";
        let g = judged(i, &scene(-0.14)).unwrap();
        assert_eq!(g.task, "retrieval");
        assert!(g.asked.starts_with("left {0,1,2,3,4}"), "{}", g.asked);
        assert!(g.satisfied && g.agrees && g.score.is_none());
        // The 2 left on the right side: not satisfied, and the engine's success disagrees.
        let g = judged(i, &scene(0.0)).unwrap();
        assert!(!g.satisfied && !g.agrees);
        assert_eq!(
            FormulaCheck
                .asked("make an equation that equals 7")
                .as_deref(),
            Some("target 7")
        );
        assert!(judged("wave at the camera", &scene(0.0)).is_none());
    }
}
