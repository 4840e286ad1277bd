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

use ace_backends::mujoco::perception_scenes::{self, Looks};
use ace_backends::tabletop::{crops, proposals};
use ace_core::{BuildContext, Registry, Slot, SlotConfig};

fn arg(args: &[String], name: &str, default: &str) -> String {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_string())
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(arg(&args, "--out", "data/tabletop/train"));
    let scenes: u64 = arg(&args, "--scenes", "100").parse().expect("--scenes N");
    let seed: u64 = arg(&args, "--seed", "1").parse().expect("--seed N");
    let looks: Looks = arg(&args, "--variation", "train")
        .parse()
        .expect("--variation none | train | heldout");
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
        let mut arm = perception_scenes::arm_keys(s, looks);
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
            crops::crop(&frame, p)
                .unwrap()
                .save(out.join(&file))
                .unwrap();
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
