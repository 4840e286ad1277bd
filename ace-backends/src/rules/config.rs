//! `[planner] kind = "rules"` keys.

use serde::Deserialize;

use super::formula::Op;

/// The keys of `[planner] kind = "rules"`. Every key is optional.
///
/// ```toml
/// [planner]
/// kind = "rules"
/// prefer_operators = ["+", "-", "×"]
/// slots = ["slot 1", "slot 2", "slot 3", "slot 4", "slot 5"]
/// left_zone = "left area"
/// right_zone = "right area"
/// substitute_after = 2
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RulesConfig {
    /// Operators formula assembly may use, most preferred first (`"+"`, `"-"`, `"×"`, `"÷"`;
    /// `"−"`, `"*"`, `"x"` and `"/"` are accepted spellings). An operator left out is never
    /// chosen unless the instruction asks for it. Default `["+", "-", "×"]`.
    pub prefer_operators: Vec<Op>,
    /// The assembly slots, left to right, as zone names. Matched against the workspace's zones
    /// by normalised name (case, `_` and `-` ignored), so `"slot 1"` also finds `slot_1`.
    /// Three are needed for `a op b`, five for a full `a op b = c`.
    /// Default `["slot 1", "slot 2", "slot 3", "slot 4", "slot 5"]`.
    pub slots: Vec<String>,
    /// The zone "left" means in constraint retrieval (matched like `slots`). Default `"left area"`.
    pub left_zone: String,
    /// The zone "right" means in constraint retrieval (matched like `slots`). Default
    /// `"right area"`.
    pub right_zone: String,
    /// Failed executions of one cube (in the step reports) after which a revision substitutes
    /// another cube of the same value, when the table has one. A lost cube is always
    /// substituted. Default `2`.
    pub substitute_after: u32,
}

impl Default for RulesConfig {
    fn default() -> Self {
        RulesConfig {
            prefer_operators: vec![Op::Add, Op::Sub, Op::Mul],
            slots: (1..=5).map(|i| format!("slot {i}")).collect(),
            left_zone: "left area".into(),
            right_zone: "right area".into(),
            substitute_after: 2,
        }
    }
}

impl RulesConfig {
    /// Checks what serde cannot: enough slots, no empty names, at least one operator.
    pub fn validate(&self) -> ace_core::Result<()> {
        let bad = |key: &str, why: &str| {
            Err(ace_core::Error::config(format!(
                "[planner] (kind = \"rules\"): key `{key}`: {why}"
            )))
        };
        if self.prefer_operators.is_empty() {
            return bad("prefer_operators", "name at least one operator");
        }
        if self.slots.len() < 3 {
            return bad(
                "slots",
                "name at least three zones (first operand, operator, second operand)",
            );
        }
        if self.slots.iter().any(|s| s.trim().is_empty()) {
            return bad("slots", "zone names must not be empty");
        }
        if self.left_zone.trim().is_empty() {
            return bad("left_zone", "must not be empty");
        }
        if self.right_zone.trim().is_empty() {
            return bad("right_zone", "must not be empty");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(v: serde_json::Value) -> Result<RulesConfig, serde_json::Error> {
        serde_json::from_value(v)
    }

    #[test]
    fn defaults_and_spellings() {
        let c = decode(serde_json::json!({})).unwrap();
        assert_eq!(c, RulesConfig::default());
        c.validate().unwrap();
        let c = decode(serde_json::json!({"prefer_operators": ["*", "−", "plus", "/"]})).unwrap();
        assert_eq!(c.prefer_operators, [Op::Mul, Op::Sub, Op::Add, Op::Div]);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors() {
        let e = decode(serde_json::json!({"slot": ["a"]})).unwrap_err();
        assert!(e.to_string().contains("unknown field `slot`"), "{e}");
        let e = decode(serde_json::json!({"prefer_operators": ["%"]})).unwrap_err();
        assert!(e.to_string().contains("`%`"), "{e}");
        let c = decode(serde_json::json!({"slots": ["a", "b"]})).unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.message().contains("slots"), "{e}");
        let c = decode(serde_json::json!({"prefer_operators": []})).unwrap();
        assert!(c.validate().is_err());
    }
}
