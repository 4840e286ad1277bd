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

/// The scene's looks for a seed: none (the default), or all of `[arm.variation]`.
fn varied() -> toml::Table {
    toml::from_str(
        "[variation]\ncube_colours = true\ntable_rgb = 0.15\nlight = 0.3\ncamera_m = 0.02\ncamera_deg = 3.0\ndistractors = 3",
    )
    .unwrap()
}

/// One rendered frame of a seeded layout with the default cubes.
async fn frame(seed: u64, arm: toml::Table) -> ace_core::Frame {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(".", seed);
    let mut arm = arm;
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
async fn every_visible_object_has_one_proposal_and_nothing_else_does() {
    let cfg = ProposalConfig::default();
    let (mut cubes, mut found, mut proposals, mut stray) = (0, 0, 0, 0);
    let mut ious = Vec::new();
    // Plain scenes, then scenes with every variation (moved camera, other lights, distractors).
    for (seed, arm) in (0..4)
        .map(|s| (s, toml::Table::new()))
        .chain((10..14).map(|s| (s, varied())))
    {
        let frame = frame(seed, arm).await;
        let seg = frame.segmentation.as_ref().unwrap();
        let props = propose(&frame, &cfg).unwrap();
        proposals += props.len();
        for (&id, name) in &seg.labels {
            if !(name.starts_with("cube_") || name.starts_with("distractor_")) {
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
        // A proposal that is no object's (the arm, the table's edge) is a stray.
        for p in &props {
            let on_cube = seg.labels.iter().any(|(&id, n)| {
                (n.starts_with("cube_") || n.starts_with("distractor_"))
                    && seg.mask_of(id).iou(&p.mask).unwrap() >= 0.3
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
        "{found}/{cubes} objects found, {proposals} proposals, {stray} stray; median IoU {:.3}, worst {:.3}",
        ious[ious.len() / 2],
        ious[0]
    );
    assert!(found * 100 >= cubes * 95, "{found}/{cubes} objects found");
    assert_eq!(stray, 0, "proposals on nothing");
}

#[tokio::test]
async fn variation_changes_the_looks_not_the_layout() {
    let plain = frame(5, toml::Table::new()).await;
    let varied_a = frame(5, varied()).await;
    let varied_b = frame(6, varied()).await;
    // The camera moved (a few cm, a few degrees), within the asked bounds.
    let (pa, pb) = (plain.extrinsics.unwrap(), varied_a.extrinsics.unwrap());
    let moved = (pa.translation.vector - pb.translation.vector).norm();
    let turned = pa.rotation.angle_to(&pb.rotation).to_degrees();
    assert!(
        moved > 1e-4 && moved <= 0.02 * 3f64.sqrt() + 1e-9,
        "moved {moved}"
    );
    assert!(turned > 0.01 && turned <= 3.0 + 1e-6, "turned {turned}°");
    // The pictures differ, between seeds too; distractors are in the scene.
    let differ = |a: &ace_core::Frame, b: &ace_core::Frame| {
        a.rgb
            .pixels()
            .zip(b.rgb.pixels())
            .filter(|(p, q)| p != q)
            .count()
    };
    assert!(differ(&plain, &varied_a) > 10_000);
    assert!(differ(&varied_a, &varied_b) > 10_000);
    let seg = varied_a.segmentation.as_ref().unwrap();
    let n = seg
        .labels
        .values()
        .filter(|n| n.starts_with("distractor_"))
        .count();
    assert_eq!(n, 3, "{:?}", seg.labels);
    // Same seed, same layout: every cube the plain scene has stands in the varied one too.
    let cubes = |f: &ace_core::Frame| {
        let mut v: Vec<String> = f
            .segmentation
            .as_ref()
            .unwrap()
            .labels
            .values()
            .filter(|n| n.starts_with("cube_"))
            .cloned()
            .collect();
        v.sort();
        v
    };
    assert_eq!(cubes(&plain), cubes(&varied_a));
}

#[test]
fn a_variation_out_of_range_is_a_config_error_naming_the_key() {
    use ace_backends::mujoco::MujocoArmConfig;
    let mut cfg = MujocoArmConfig {
        scene: scene(),
        ..MujocoArmConfig::default()
    };
    cfg.check("t.toml", std::path::Path::new(".")).unwrap();
    cfg.variation.camera_deg = 45.0;
    let e = cfg.check("t.toml", std::path::Path::new(".")).unwrap_err();
    assert!(
        e.to_string().contains("t.toml") && e.to_string().contains("camera_deg"),
        "{e}"
    );
}
