//! The paper's metrics: the 20-point fine-grained score, success, grounding accuracy, and
//! Wilson intervals. Pure functions over episode records, so the rubric is unit-tested.

use serde::{Deserialize, Serialize};

/// One of the three formula steps (first operand, operator, second operand).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RoleRecord {
    /// The symbol the plan chose for this slot.
    pub planned: Option<String>,
    /// The symbol of the cube the arm actually went for (last execution for this slot).
    pub executed: Option<String>,
    /// Whether that cube was grasped (it left its place on some attempt).
    pub grasped: bool,
    /// Whether that cube ended in this slot.
    pub placed: bool,
}

/// Points per role and for correctness.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Fgs {
    /// Selection, grasp and place points per role (2 each).
    pub roles: [[u32; 3]; 3],
    /// 2 for a correct final equation.
    pub equation: u32,
    /// Out of 20.
    pub total: u32,
}

/// Evaluates `a op b`; `None` for non-digits, unknown operators or a remainder in division.
pub fn evaluate(a: &str, op: &str, b: &str) -> Option<i64> {
    let (a, b): (i64, i64) = (a.parse().ok()?, b.parse().ok()?);
    match op {
        "+" => Some(a + b),
        "-" | "−" => Some(a - b),
        "×" | "*" | "x" => Some(a * b),
        "÷" | "/" if b != 0 && a % b == 0 => Some(a / b),
        _ => None,
    }
}

/// The fine-grained score of a formula episode (appendix: 3 × (2 + 2 + 2) + 2 = 20).
///
/// Selection counts when the plan's equation is right and the arm went for the planned symbol;
/// grasp and place count for the cube the arm went for, right or wrong; the last 2 points for
/// a final arrangement that evaluates to the target.
pub fn fine_grained(
    target: i64,
    roles: &[RoleRecord; 3],
    final_slots: &[Option<String>; 3],
) -> Fgs {
    let planned_ok = match (&roles[0].planned, &roles[1].planned, &roles[2].planned) {
        (Some(a), Some(op), Some(b)) => evaluate(a, op, b) == Some(target),
        _ => false,
    };
    let mut s = Fgs::default();
    for (k, r) in roles.iter().enumerate() {
        let selected = planned_ok && r.executed.is_some() && r.executed == r.planned;
        s.roles[k] = [
            if selected { 2 } else { 0 },
            if r.executed.is_some() && r.grasped {
                2
            } else {
                0
            },
            if r.executed.is_some() && r.grasped && r.placed {
                2
            } else {
                0
            },
        ];
    }
    if let (Some(a), Some(op), Some(b)) = (&final_slots[0], &final_slots[1], &final_slots[2])
        && evaluate(a, op, b) == Some(target)
    {
        s.equation = 2;
    }
    s.total = s.roles.iter().flatten().sum::<u32>() + s.equation;
    s
}

/// Wilson score interval (95 %) of `k` successes in `n`.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 0.0);
    }
    let z = 1.96f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn role(p: &str, e: &str, grasped: bool, placed: bool) -> RoleRecord {
        RoleRecord {
            planned: Some(p.into()),
            executed: Some(e.into()),
            grasped,
            placed,
        }
    }

    fn slots(a: &str, b: &str, c: &str) -> [Option<String>; 3] {
        [Some(a.into()), Some(b.into()), Some(c.into())]
    }

    #[test]
    fn a_perfect_episode_scores_20() {
        let roles = [
            role("3", "3", true, true),
            role("+", "+", true, true),
            role("4", "4", true, true),
        ];
        let s = fine_grained(7, &roles, &slots("3", "+", "4"));
        assert_eq!(s.total, 20);
    }

    #[test]
    fn a_wrong_operator_cube_loses_selection_and_correctness() {
        let roles = [
            role("3", "3", true, true),
            role("+", "-", true, true),
            role("4", "4", true, true),
        ];
        let s = fine_grained(7, &roles, &slots("3", "-", "4"));
        assert_eq!(s.roles[1], [0, 2, 2]);
        assert_eq!(s.equation, 0);
        assert_eq!(s.total, 16);
    }

    #[test]
    fn a_dropped_cube_loses_place_and_a_missed_one_grasp_and_place() {
        let roles = [
            role("3", "3", true, false),
            role("+", "+", true, true),
            role("4", "4", false, false),
        ];
        let s = fine_grained(7, &roles, &[None, Some("+".into()), None]);
        assert_eq!(s.roles[0], [2, 2, 0]);
        assert_eq!(s.roles[2], [2, 0, 0]);
        assert_eq!(s.total, 2 + 2 + 6 + 2);
    }

    #[test]
    fn a_wrong_plan_loses_every_selection() {
        let roles = [
            role("3", "3", true, true),
            role("+", "+", true, true),
            role("5", "5", true, true),
        ];
        let s = fine_grained(7, &roles, &slots("3", "+", "5"));
        assert_eq!(s.total, 12);
    }

    #[test]
    fn wilson_interval() {
        let (lo, hi) = wilson(5, 10);
        assert!(
            (lo - 0.237).abs() < 0.01 && (hi - 0.763).abs() < 0.01,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0), (0.0, 0.0));
        assert_eq!(evaluate("8", "÷", "3"), None);
        assert_eq!(evaluate("6", "×", "1"), Some(6));
    }
}
