//! Seeded scenes for training and evaluating perception (#15): cubes where the tasks leave
//! them as well as where layouts start them, turned, with the looks of `[arm.variation]`
//! varied. The tabletop classifier's data (`examples/tabletop_dataset.rs`) and `ace eval`
//! draw from here, on disjoint seeds.

use ace_core::{Error, Result, toml};

/// Which looks a scene gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Looks {
    /// The default scene.
    Plain,
    /// What the classifier is trained on: random cube colours, table colour ± 0.15, lights
    /// ± 30 %, camera ± 2 cm and ± 3°, 0–3 distractors.
    Train,
    /// Outside every training range: table ± 0.3, lights ± 50 %, camera ± 3 cm and ± 5°.
    HeldOut,
}

impl std::str::FromStr for Looks {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" | "plain" => Ok(Looks::Plain),
            "train" => Ok(Looks::Train),
            "heldout" | "held-out" => Ok(Looks::HeldOut),
            other => Err(Error::config(format!(
                "looks must be none, train or heldout (found `{other}`)"
            ))),
        }
    }
}

/// `[arm]` keys (`layout` and `variation`) of the scene for `seed`.
pub fn arm_keys(seed: u64, looks: Looks) -> toml::Table {
    let mut t: toml::Table = toml::from_str(&layout(seed)).expect("the layout is valid TOML");
    t.insert(
        "variation".into(),
        toml::Value::Table(variation(looks, seed)),
    );
    t
}

fn variation(looks: Looks, seed: u64) -> toml::Table {
    let distractors = seed % 4;
    let text = match looks {
        Looks::Plain => return toml::Table::new(),
        Looks::Train => format!(
            "cube_colours = true\ntable_rgb = 0.15\nlight = 0.3\ncamera_m = 0.02\ncamera_deg = 3.0\ndistractors = {distractors}"
        ),
        Looks::HeldOut => format!(
            "cube_colours = true\ntable_rgb = 0.3\nlight = 0.5\ncamera_m = 0.03\ncamera_deg = 5.0\ndistractors = {distractors}"
        ),
    };
    toml::from_str(&text).expect("the variation is valid TOML")
}

/// A seeded layout of 8 of the 14 cubes where the tasks leave them as well as where they start:
/// each cube in a free slot (40 %), in the left or right area (20 %), or anywhere in reach;
/// half of them turned by up to ±30° (how layouts start them), half by any angle (carrying
/// turns a cube by up to 160°, measured over the bench's episodes). The arm's own checks refuse
/// a spot it cannot reach (the scene is then skipped).
fn layout(seed: u64) -> String {
    let mut rng = crate::rng::SeededRng::new(seed ^ 0x6461_7461);
    let mut symbols = [
        "0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "+", "-", "×", "=",
    ];
    rng.shuffle(&mut symbols);
    let mut slots = vec![-0.09, -0.045, 0.0, 0.045, 0.09];
    rng.shuffle(&mut slots);
    let mut spots: Vec<[f64; 2]> = Vec::new();
    let mut place = Vec::new();
    for sym in &symbols[..8] {
        for _ in 0..200 {
            let u = rng.unit();
            let xy = if u < 0.4 && !slots.is_empty() {
                let y = slots[slots.len() - 1];
                [
                    0.22 + rng.range(-0.004, 0.004),
                    y + rng.range(-0.004, 0.004),
                ]
            } else if u < 0.6 {
                let side = if rng.chance(0.5) { -0.14 } else { 0.14 };
                [0.14 + rng.range(-0.05, 0.05), side + rng.range(-0.03, 0.03)]
            } else {
                let r = rng.range(0.13, 0.24);
                let a = rng.range(-1.2, 1.2);
                [0.0388 + r * f64::cos(a), r * f64::sin(a)]
            };
            let free = spots
                .iter()
                .all(|p| ((p[0] - xy[0]).powi(2) + (p[1] - xy[1]).powi(2)).sqrt() >= 0.043);
            if free {
                if u < 0.4 && !slots.is_empty() {
                    slots.pop();
                }
                spots.push(xy);
                place.push(format!(
                    "{{ cube = \"{sym}\", xy = [{:.4}, {:.4}], yaw_deg = {:.1} }}",
                    xy[0],
                    xy[1],
                    if rng.chance(0.5) {
                        rng.range(-30.0, 30.0)
                    } else {
                        rng.range(-180.0, 180.0)
                    }
                ));
                break;
            }
        }
    }
    format!(
        "[layout]\navoid_zones = false\nplace = [{}]",
        place.join(", ")
    )
}
