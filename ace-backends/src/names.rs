//! How people name cubes and zones: digits as words, operator words, zone aliases.

/// The symbol a word stands for, if it names one (`"seven"` → `7`, `"plus"` → `+`).
pub fn symbol_of(word: &str) -> Option<&'static str> {
    Some(
        match word.trim_matches(|c: char| !c.is_alphanumeric() && !"+-×*=x−".contains(c)) {
            "0" | "zero" => "0",
            "1" | "one" => "1",
            "2" | "two" => "2",
            "3" | "three" => "3",
            "4" | "four" => "4",
            "5" | "five" => "5",
            "6" | "six" => "6",
            "7" | "seven" => "7",
            "8" | "eight" => "8",
            "9" | "nine" => "9",
            "+" | "plus" | "add" | "addition" => "+",
            "-" | "−" | "minus" | "subtract" | "subtraction" => "-",
            "×" | "*" | "x" | "times" | "multiply" | "multiplication" => "×",
            "=" | "equals" | "equal" | "equality" => "=",
            _ => return None,
        },
    )
}

/// Every symbol a query mentions, in order.
pub fn symbols_in(text: &str) -> Vec<&'static str> {
    let lower = text.to_lowercase();
    let mut out = Vec::new();
    for w in lower.split(|c: char| c.is_whitespace() || c == ',' || c == '"' || c == '\'') {
        if let Some(s) = symbol_of(w) {
            out.push(s);
        }
    }
    out
}

/// The scene's id of a symbol's cube (`7` → `cube_7`, `+` → `cube_plus`).
pub fn cube_id(symbol: &str) -> String {
    let name = match symbol {
        "+" => "plus",
        "-" => "minus",
        "×" => "times",
        "=" => "equals",
        s => s,
    };
    format!("cube_{name}")
}

/// The symbol of a cube's id (`cube_7` → `7`, `cube_plus` → `+`); `None` for anything else.
pub fn symbol_of_cube(id: &str) -> Option<&'static str> {
    symbol_of(id.strip_prefix("cube_")?)
}

/// A cube's `value` attribute and the aliases a survey gives it (`+` → `plus`, `7` → `the 7`).
pub fn cube_value_and_aliases(symbol: &str) -> (String, Vec<String>) {
    let alias = match symbol {
        "+" => "plus".to_string(),
        "-" => "minus".to_string(),
        "×" => "times".to_string(),
        "=" => "equals".to_string(),
        s => format!("the {s}"),
    };
    (symbol.to_string(), vec![alias])
}

/// The memory record a survey gives a zone.
pub fn zone_record(name: &str) -> ace_core::ObjectRecord {
    ace_core::ObjectRecord {
        id: name.to_string(),
        name: name.replace('_', " "),
        kind: ace_core::ObjectKind::Zone,
        ..Default::default()
    }
}

/// A zone name in canonical form: lower case, words joined by `_`, aliases resolved
/// (`"Slot 1"` → `slot_1`, `"the left side"` → `left_area`).
pub fn canonical_zone(text: &str) -> String {
    let t = crate::sim::normalise_zone(text);
    let t = t.trim_start_matches("the_");
    match t {
        "left" | "left_side" | "left_zone" | "left_region" => "left_area".into(),
        "right" | "right_side" | "right_zone" | "right_region" => "right_area".into(),
        "strip" | "assembly" | "assembly_area" => "assembly_strip".into(),
        _ => {
            // "slot1" → "slot_1"
            if let Some(n) = t.strip_prefix("slot")
                && let Some(d) = n.trim_start_matches('_').parse::<u32>().ok()
            {
                return format!("slot_{d}");
            }
            t.to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert_eq!(symbols_in("the cube with the digit seven"), ["7"]);
        assert_eq!(symbols_in("the '+' cube"), ["+"]);
        assert_eq!(symbols_in("minus sign"), ["-"]);
        assert_eq!(canonical_zone("Slot 3"), "slot_3");
        assert_eq!(canonical_zone("slot_3"), "slot_3");
        assert_eq!(canonical_zone("the left area"), "left_area");
        assert_eq!(canonical_zone("left"), "left_area");
        for s in ["0", "7", "+", "-", "×", "="] {
            assert_eq!(symbol_of_cube(&cube_id(s)), Some(s));
        }
        assert_eq!(cube_id("+"), "cube_plus");
        assert_eq!(symbol_of_cube("distractor_1"), None);
    }
}
