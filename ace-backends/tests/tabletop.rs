//! Pixel perception on rendered MuJoCo frames, scored against the simulator's segmentation
//! (which only the test reads).
#![cfg(all(feature = "mujoco", feature = "tabletop"))]

use std::path::PathBuf;

use ace_backends::tabletop::proposals::{ProposalConfig, propose};
use ace_core::{BuildContext, Registry, Slot, SlotConfig};

fn scene() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ))
}

/// One rendered frame of a seeded layout with every cube of the formula task.
async fn frame(seed: u64) -> ace_core::Frame {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(".", seed);
    let mut arm = toml::Table::new();
    arm.insert(
        "scene".into(),
        toml::Value::String(scene().display().to_string()),
    );
    let mut arm = r
        .build_arm(&SlotConfig::new(Slot::Arm, "mujoco", arm), &ctx)
        .unwrap();
    let mut camera = r
        .build_camera(
            &SlotConfig::new(Slot::Camera, "mujoco", toml::Table::new()),
            &ctx,
        )
        .unwrap();
    arm.connect().await.unwrap();
    camera.capture().await.unwrap()
}

#[tokio::test]
async fn every_visible_cube_has_one_proposal_and_nothing_else_does() {
    let cfg = ProposalConfig::default();
    let (mut cubes, mut found, mut proposals, mut stray) = (0, 0, 0, 0);
    let mut ious = Vec::new();
    for seed in 0..6 {
        let frame = frame(seed).await;
        let seg = frame.segmentation.as_ref().unwrap();
        let props = propose(&frame, &cfg).unwrap();
        proposals += props.len();
        for (&id, name) in &seg.labels {
            if !name.starts_with("cube_") {
                continue;
            }
            let truth = seg.mask_of(id);
            if truth.area() < 40 {
                continue; // mostly hidden
            }
            cubes += 1;
            let best = props
                .iter()
                .map(|p| p.mask.iou(&truth).unwrap())
                .fold(0.0f32, f32::max);
            ious.push(best);
            if best >= 0.7 {
                found += 1;
            } else {
                eprintln!("seed {seed} {name}: best proposal IoU {best:.2}");
            }
        }
        // A proposal that is no cube's (the arm, the table's edge) is a stray.
        for p in &props {
            let on_cube = seg.labels.iter().any(|(&id, n)| {
                n.starts_with("cube_") && seg.mask_of(id).iou(&p.mask).unwrap() >= 0.3
            });
            if !on_cube {
                stray += 1;
                eprintln!(
                    "seed {seed}: stray proposal of {} px at {:?}",
                    p.mask.area(),
                    p.centroid()
                );
            }
        }
    }
    ious.sort_by(f32::total_cmp);
    eprintln!(
        "{found}/{cubes} cubes found, {proposals} proposals, {stray} stray; median IoU {:.3}, worst {:.3}",
        ious[ious.len() / 2],
        ious[0]
    );
    assert!(found * 100 >= cubes * 95, "{found}/{cubes} cubes found");
    assert_eq!(stray, 0, "proposals on nothing");
}
