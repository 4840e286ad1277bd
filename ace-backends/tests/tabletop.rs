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

/// A seeded scene with its arm connected (kept alive so its world stays up), its simulator
/// truth (only tests read it) and one rendered frame.
struct Rendered {
    frame: ace_core::Frame,
    ctx: BuildContext,
    _arm: Box<dyn ace_core::Arm>,
}

async fn render(seed: u64, arm: toml::Table) -> Rendered {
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
    let frame = camera.capture().await.unwrap();
    Rendered {
        frame,
        ctx,
        _arm: arm,
    }
}

/// One rendered frame of a seeded layout.
async fn frame(seed: u64, arm: toml::Table) -> ace_core::Frame {
    render(seed, arm).await.frame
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
        a.colour()
            .unwrap()
            .pixels()
            .zip(b.colour().unwrap().pixels())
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

/// The scene's zones as a lab would measure them: `[[grounder.zones]]` of the pixel configs.
const ZONES: &str = r#"
[[zones]]
name = "left_area"
centre = [0.14, -0.14]
half = [0.07, 0.05]
[[zones]]
name = "right_area"
centre = [0.14, 0.14]
half = [0.07, 0.05]
[[zones]]
name = "assembly_strip"
centre = [0.22, 0.0]
half = [0.025, 0.115]
[[zones]]
name = "slot_1"
centre = [0.22, -0.09]
half = [0.016, 0.016]
[[zones]]
name = "slot_3"
centre = [0.22, 0.0]
half = [0.016, 0.016]
"#;

#[cfg(feature = "sim-oracle")]
#[tokio::test]
async fn zones_project_where_the_simulator_draws_them_even_from_a_moved_camera() {
    use ace_core::{GroundQuery, Grounder, TargetKind};
    let mut t: toml::Table = toml::from_str(ZONES).unwrap();
    t.insert(
        "classifier".into(),
        toml::Value::String("unused.onnx".into()),
    );
    let cfg: ace_backends::tabletop::TabletopConfig = t.try_into().unwrap();
    let g = ace_backends::tabletop::TabletopGrounder::new(cfg).unwrap();
    for (seed, arm) in [(1, toml::Table::new()), (2, varied())] {
        // The simulator's own zone masks, from its truth (only the test reads it).
        let Rendered { frame, ctx, _arm } = render(seed, arm).await;
        let world = ace_backends::sim::sim_world(&ctx, "test").unwrap();
        let truth = world.truth().await.unwrap();
        for (name, text) in [
            ("left_area", "the left side"),
            ("slot_1", "slot 1"),
            ("slot_3", "Slot 3"),
            ("assembly_strip", "the strip"),
        ] {
            let z = truth.zones.iter().find(|z| z.name == name).unwrap();
            let want = ace_backends::sim_oracle::zone_region(world.as_ref(), &frame, z).unwrap();
            let got = g
                .segment(&frame, &GroundQuery::new(text, TargetKind::Zone))
                .await
                .unwrap();
            assert_eq!(got.len(), 1, "{name}");
            let iou = got[0].mask.iou(&want).unwrap();
            assert!(iou > 0.97, "seed {seed} {name}: IoU {iou}");
        }
        let none = g
            .segment(&frame, &GroundQuery::new("slot 9", TargetKind::Zone))
            .await
            .unwrap();
        assert!(none.is_empty(), "an unknown zone is nothing found");
    }
}

#[test]
fn tabletop_config_errors_name_the_key() {
    let mut t: toml::Table = toml::from_str("min_probability = 1.5").unwrap();
    t.insert("classifier".into(), toml::Value::String("c.onnx".into()));
    let cfg: ace_backends::tabletop::TabletopConfig = t.try_into().unwrap();
    let e = ace_backends::tabletop::TabletopGrounder::new(cfg).unwrap_err();
    assert!(e.to_string().contains("min_probability"), "{e}");
    let bad: Result<ace_backends::tabletop::TabletopConfig, _> =
        toml::from_str("classifier = \"c.onnx\"\nthreshold = 0.5");
    assert!(bad.unwrap_err().to_string().contains("threshold"));
}

/// The committed classifier, with the zones above.
fn tabletop() -> ace_backends::tabletop::TabletopGrounder {
    let mut t: toml::Table = toml::from_str(ZONES).unwrap();
    t.insert(
        "classifier".into(),
        toml::Value::String(
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../assets/models/tabletop/classifier.onnx"
            )
            .into(),
        ),
    );
    ace_backends::tabletop::TabletopGrounder::new(t.try_into().unwrap()).unwrap()
}

#[tokio::test]
async fn the_tabletop_grounder_names_and_finds_cubes_from_pixels() {
    use ace_core::{GroundQuery, Grounder, TargetKind};
    let g = tabletop();
    g.connect().await.unwrap();
    let (mut named, mut visible, mut found, mut clicked) = (0, 0, 0, 0);
    // Scenes the classifier was not trained on (its data seeds are 1–4 × 1 000 003 + i).
    for (seed, arm) in (100..104)
        .map(|s| (s, toml::Table::new()))
        .chain((200..204).map(|s| (s, varied())))
    {
        let frame = frame(seed, arm).await;
        let seg = frame.segmentation.as_ref().unwrap();
        let records = g.survey(&frame).await.unwrap();
        for (&id, name) in &seg.labels {
            if !name.starts_with("cube_") {
                continue;
            }
            let truth = seg.mask_of(id);
            if truth.area() < 120 {
                continue; // mostly hidden: no fair test of identity
            }
            visible += 1;
            if records.iter().any(|r| {
                &r.id == name
                    && r.last_mask
                        .as_ref()
                        .is_some_and(|m| m.iou(&truth).unwrap() > 0.6)
            }) {
                named += 1;
            }
            let symbol = &records
                .iter()
                .find(|r| &r.id == name)
                .map(|r| r.attributes["value"].clone());
            let text = format!(
                "the {} cube",
                symbol
                    .clone()
                    .unwrap_or_else(|| name.trim_start_matches("cube_").to_string())
            );
            let q = GroundQuery::new(text, TargetKind::Object).with_object_id(name.clone());
            let c = g.segment(&frame, &q).await.unwrap();
            if c.first().is_some_and(|c| {
                c.mask.iou(&truth).unwrap() > 0.6 && c.score > 0.5 && c.score <= 1.0
            }) {
                found += 1;
            }
            // A click on it names it, whatever the text.
            let centre = truth.centroid().unwrap();
            let q = GroundQuery::new("that one", TargetKind::Object).with_points(vec![centre]);
            let c = g.segment(&frame, &q).await.unwrap();
            if c.first()
                .is_some_and(|c| c.object_id.as_deref() == Some(name.as_str()))
            {
                clicked += 1;
            }
        }
    }
    eprintln!(
        "{named}/{visible} named by survey, {found}/{visible} found by query, {clicked}/{visible} by click"
    );
    assert!(named * 100 >= visible * 90, "{named}/{visible} named");
    assert!(found * 100 >= visible * 90, "{found}/{visible} found");
    assert!(clicked * 100 >= visible * 90, "{clicked}/{visible} clicked");
}

#[tokio::test]
async fn what_the_tabletop_grounder_cannot_read_is_said_not_guessed() {
    use ace_core::{ErrorKind, GroundQuery, Grounder, TargetKind};
    let g = tabletop();
    let frame = frame(100, toml::Table::new()).await;
    let e = g
        .segment(
            &frame,
            &GroundQuery::new("the red block", TargetKind::Object),
        )
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.to_string().contains("symbol"), "{e}");
    // A cube the scene does not have is nothing found, not another cube.
    let seg = frame.segmentation.as_ref().unwrap();
    let absent = ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9"]
        .into_iter()
        .find(|d| !seg.labels.values().any(|n| n == &format!("cube_{d}")))
        .unwrap();
    let c = g
        .segment(
            &frame,
            &GroundQuery::new(format!("the {absent} cube"), TargetKind::Object),
        )
        .await
        .unwrap();
    assert!(
        c.is_empty() || c[0].score < 0.9,
        "{absent}: {:?}",
        c.iter().map(|c| c.score).collect::<Vec<_>>()
    );
    // A missing model is named at connect.
    let mut t: toml::Table = toml::from_str(ZONES).unwrap();
    t.insert(
        "classifier".into(),
        toml::Value::String("/nonexistent/classifier.onnx".into()),
    );
    let g = ace_backends::tabletop::TabletopGrounder::new(t.try_into().unwrap()).unwrap();
    let e = g.connect().await.unwrap_err();
    assert!(e.to_string().contains("/nonexistent/"), "{e}");
}

/// Cubes set down side by side in one area (5 mm apart) are two objects, not one: found when
/// the pixel grounder lost the 6 of a retrieval run (merged with the 5 beside it).
#[tokio::test]
async fn cubes_standing_close_together_are_separate_proposals() {
    let cfg = ProposalConfig::default();
    for (dx, dy) in [(0.03, 0.0), (0.0, 0.03), (0.03, 0.03)] {
        let layout: toml::Table = toml::from_str(&format!(
            "[layout]\navoid_zones = false\nmin_spacing = 0.02\nplace = [{{ cube = \"5\", xy = [0.14, 0.13] }}, {{ cube = \"6\", xy = [{}, {}] }}]",
            0.14 + dx,
            0.13 + dy
        ))
        .unwrap();
        let frame = frame(1, layout).await;
        let seg = frame.segmentation.as_ref().unwrap();
        let props = propose(&frame, &cfg).unwrap();
        for name in ["cube_5", "cube_6"] {
            let id = *seg.labels.iter().find(|(_, n)| *n == name).unwrap().0;
            let truth = seg.mask_of(id);
            let best = props
                .iter()
                .map(|p| p.mask.iou(&truth).unwrap())
                .fold(0.0f32, f32::max);
            assert!(
                best >= 0.7,
                "({dx}, {dy}) {name}: best proposal IoU {best:.2} of {} proposals",
                props.len()
            );
        }
    }
}

/// Carries turn cubes by up to ~160°. The crop is taken along the cube's own edges, so a `+`
/// turned 45° stays a `+` and not a `×`, and digits on their side are still read; a 6 and a 9
/// a half turn apart are the same picture, so the classifier must not be sure of either.
#[tokio::test]
async fn turned_cubes_keep_their_names_and_a_turned_six_is_not_claimed_with_certainty() {
    use ace_core::{GroundQuery, Grounder, TargetKind};
    let g = tabletop();
    g.connect().await.unwrap();
    let layout = |plus: f64, seven: f64, six: f64| -> toml::Table {
        toml::from_str(&format!(
            "[layout]\navoid_zones = false\nplace = [{{cube = \"+\", xy = [0.20, -0.08], yaw_deg = {plus}}}, {{cube = \"×\", xy = [0.20, 0.0], yaw_deg = 0.0}}, {{cube = \"7\", xy = [0.20, 0.08], yaw_deg = {seven}}}, {{cube = \"6\", xy = [0.14, 0.12], yaw_deg = {six}}}]"
        ))
        .unwrap()
    };
    for (plus, seven, six) in [
        (45.0, 90.0, 0.0),
        (-40.0, 170.0, 180.0),
        (135.0, -95.0, 90.0),
    ] {
        let frame = frame(7, layout(plus, seven, six)).await;
        for (sym, id) in [("+", "cube_plus"), ("×", "cube_times"), ("7", "cube_7")] {
            let q = GroundQuery::new(format!("the {sym} cube"), TargetKind::Object);
            let c = g.segment(&frame, &q).await.unwrap();
            assert!(
                c.first()
                    .is_some_and(|c| c.object_id.as_deref() == Some(id) && c.score > 0.9),
                "+ at {plus}°, 7 at {seven}°: `{sym}` gave {:?}",
                c.iter()
                    .map(|c| (&c.object_id, c.score))
                    .collect::<Vec<_>>()
            );
        }
        let q = GroundQuery::new("the 6 cube", TargetKind::Object);
        let six_score = g
            .segment(&frame, &q)
            .await
            .unwrap()
            .first()
            .map_or(0.0, |c| c.score);
        if six == 0.0 {
            assert!(six_score > 0.5, "an upright 6: {six_score}");
        } else {
            assert!(six_score < 0.95, "a 6 turned {six}° claimed at {six_score}");
        }
    }
}
