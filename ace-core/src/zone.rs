//! Zone names: one normal form for every crate, so `slot_1`, `Slot 1`, `slot-1` and
//! `the slot 1` name the same zone wherever they are compared.

/// A zone name in normal form: lower case, words joined by `_` (spaces, `-` and `_` alike,
/// repeats folded), a leading article `the` dropped. `"The Left  Area"` → `left_area`.
pub fn zone_key(name: &str) -> String {
    let lower = name.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| c.is_whitespace() || c == '_' || c == '-')
        .filter(|w| !w.is_empty())
        .collect();
    let words = match words.as_slice() {
        ["the", rest @ ..] if !rest.is_empty() => rest,
        all => all,
    };
    words.join("_")
}

/// Whether two zone names mean the same zone ([`zone_key`] of both agree).
pub fn same_zone(a: &str, b: &str) -> bool {
    zone_key(a) == zone_key(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spellings_of_one_zone_agree() {
        for n in [
            "slot_1",
            "Slot 1",
            "slot-1",
            "the slot 1",
            "  SLOT__1 ",
            "The_Slot_1",
        ] {
            assert_eq!(zone_key(n), "slot_1", "{n:?}");
        }
        assert_eq!(zone_key("The Left  Area"), "left_area");
        assert_eq!(zone_key("the"), "the");
        assert_eq!(zone_key("theatre"), "theatre");
        assert!(same_zone("left area", "left_area"));
        assert!(!same_zone("slot 1", "slot 10"));
    }
}
