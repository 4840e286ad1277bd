//! Training and evaluation data for the tabletop classifier (#15), rendered from the project's
//! own MuJoCo scenes: every object proposal of every scene as the classifier's 32×32 crop, with
//! its label from the simulator's segmentation (the only place the simulator is read).
//!
//! ```sh
//! cargo run --release -p ace-backends --features mujoco,tabletop --example tabletop_dataset -- \
//!     --out data/tabletop/train --scenes 400 --seed 1 --variation train
//! ```
//!
//! Cubes stand where the tasks leave them too (in slots and areas), not only where layouts
//! start them: a classifier that never saw a cube on a slot's dark square fails on it.
//!
//! Writes `<out>/crops/<scene>_<k>.png` and `<out>/labels.jsonl` (one line per crop: file,
//! label, scene seed, proposal area and the share of its pixels the label covers). Labels: the
//! cube's symbol (`0`…`9`, `+`, `-`, `×`, `=`), `distractor`, or `none` (a proposal on nothing
//! the scene names: the arm, the table's edge).
//!
//! `--variation`: `none` (the default scene), `train` (what the model is trained on) or
//! `heldout` (settings outside the training ranges: stronger light and table changes, a larger
//! camera turn), each with 0–3 distractors per scene.

use std::io::Write;
use std::path::PathBuf;

use ace_backends::tabletop::{crops, proposals};
use ace_core::{BuildContext, Registry, Slot, SlotConfig};

fn arg(args: &[String], name: &str, default: &str) -> String {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_string())
}

fn variation(kind: &str, seed: u64) -> toml::Table {
    let distractors = seed % 4;
    let text = match kind {
        "none" => return toml::Table::new(),
        "train" => format!(
            "cube_colours = true\ntable_rgb = 0.15\nlight = 0.3\ncamera_m = 0.02\ncamera_deg = 3.0\ndistractors = {distractors}"
        ),
        "heldout" => format!(
            "cube_colours = true\ntable_rgb = 0.3\nlight = 0.5\ncamera_m = 0.03\ncamera_deg = 5.0\ndistractors = {distractors}"
        ),
        other => panic!("--variation must be none, train or heldout (found {other})"),
    };
    toml::from_str(&text).unwrap()
}

/// A seeded layout of 8 of the 14 cubes where the tasks leave them as well as where they start:
/// each cube in a free slot (40 %), in the left or right area (20 %), or anywhere in reach;
/// half of them turned by up to ±30° (how layouts start them), half by any angle (carrying
/// turns a cube by up to 160°, measured over the bench's episodes). The arm's own checks refuse
/// a spot it cannot reach (the scene is then skipped).
fn layout(seed: u64) -> String {
    let mut rng = ace_backends::rng::SeededRng::new(seed ^ 0x6461_7461);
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

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(arg(&args, "--out", "data/tabletop/train"));
    let scenes: u64 = arg(&args, "--scenes", "100").parse().expect("--scenes N");
    let seed: u64 = arg(&args, "--seed", "1").parse().expect("--seed N");
    let kind = arg(&args, "--variation", "train");
    std::fs::create_dir_all(out.join("crops")).unwrap();
    let mut labels = std::fs::File::create(out.join("labels.jsonl")).unwrap();
    let scene = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ));
    let mut registry = Registry::new();
    ace_backends::register_builtin(&mut registry);
    let cfg = proposals::ProposalConfig::default();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for i in 0..scenes {
        let s = seed * 1_000_003 + i;
        let mut arm: toml::Table = toml::from_str(&layout(s)).unwrap();
        arm.insert("variation".into(), toml::Value::Table(variation(&kind, s)));
        arm.insert(
            "scene".into(),
            toml::Value::String(scene.display().to_string()),
        );
        let ctx = BuildContext::new(".", s);
        let mut a = registry
            .build_arm(&SlotConfig::new(Slot::Arm, "mujoco", arm), &ctx)
            .unwrap();
        let mut cam = registry
            .build_camera(
                &SlotConfig::new(Slot::Camera, "mujoco", toml::Table::new()),
                &ctx,
            )
            .unwrap();
        if let Err(e) = a.connect().await {
            eprintln!("scene {s}: {e} (skipped)");
            continue;
        }
        let frame = cam.capture().await.unwrap();
        let seg = frame.segmentation.as_ref().unwrap();
        for (k, p) in proposals::propose(&frame, &cfg).unwrap().iter().enumerate() {
            // The label covering most of the proposal's pixels.
            let mut votes = std::collections::HashMap::<u32, usize>::new();
            let (w, h) = frame.size();
            for y in 0..h {
                for x in 0..w {
                    if p.mask.get(x, y) {
                        *votes.entry(seg.at(x, y)).or_default() += 1;
                    }
                }
            }
            let (id, n) = votes.into_iter().max_by_key(|(_, n)| *n).unwrap();
            let name = seg.labels.get(&id).map(String::as_str).unwrap_or("");
            let label = match ace_backends::names::symbol_of_cube(name) {
                Some(s) => s.to_string(),
                None if name.starts_with("distractor_") => "distractor".to_string(),
                None => "none".to_string(),
            };
            let file = format!("crops/{s}_{k}.png");
            crops::crop(&frame, p).save(out.join(&file)).unwrap();
            *counts.entry(label.clone()).or_default() += 1;
            writeln!(
                labels,
                "{}",
                serde_json::json!({
                    "file": file,
                    "label": label,
                    "scene": s,
                    "area": p.mask.area(),
                    "purity": n as f64 / p.mask.area() as f64,
                })
            )
            .unwrap();
        }
    }
    eprintln!("{}: {counts:?}", out.display());
}
