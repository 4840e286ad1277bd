//! The shared behavior suites of `ace_testkit::behavior`, run on this package's backends —
//! what a lab's CI runs on its own.

use ace_testkit::behavior;
use ace_core::{Frame, GroundQuery, Grounder, TargetKind};
use custom_backend::{ColourCubesConfig, ColourCubesGrounder, CubeColour, ZoneColour};

const TABLE: [u8; 3] = [255, 216, 162];
const GREEN: [u8; 3] = [120, 205, 120];
const ZONE: [u8; 3] = [176, 201, 216];

/// A 64×48 frame: table, a blue-grey zone on the left, a green cube with a dark glyph.
fn synthetic_frame() -> Frame {
    let img = image::RgbImage::from_fn(64, 48, |x, y| {
        let px = if (30..42).contains(&x) && (20..32).contains(&y) {
            if (35..37).contains(&x) && (24..28).contains(&y) {
                [30, 30, 30] // the glyph
            } else if y >= 29 {
                [70, 120, 70] // the shaded side face: darker, same hue
            } else {
                GREEN
            }
        } else if x < 20 && (10..40).contains(&y) {
            ZONE
        } else {
            TABLE
        };
        image::Rgb(px)
    });
    Frame::from_rgb("synthetic", 1, img)
}

fn grounder() -> ColourCubesGrounder {
    ColourCubesGrounder::new(ColourCubesConfig {
        cubes: vec![CubeColour {
            id: "cube_2".into(),
            value: "2".into(),
            colour: GREEN,
            name: Some("green".into()),
        }],
        zones: vec![ZoneColour {
            name: "left area".into(),
            colour: ZONE,
        }],
        tolerance: 0.035,
        zone_tolerance: 0.02,
        brightness: [0.35, 1.3],
        min_pixels: 12,
    })
    .unwrap()
}

#[tokio::test]
async fn colour_grounder_passes_the_grounder_suite() {
    let frame = synthetic_frame();
    let g = grounder();
    behavior::grounder(&g, &frame, "the green cube").await;
    behavior::grounder(&g, &frame, "any cube").await;
    behavior::grounder(&g, &frame, "the 2 cube").await;
}

#[tokio::test]
async fn colour_grounder_fills_the_glyph_and_finds_zones() {
    let frame = synthetic_frame();
    let g = grounder();
    let c = g
        .segment(
            &frame,
            &GroundQuery::new("cube_2", ace_core::TargetKind::Object),
        )
        .await
        .unwrap();
    // 12×12 cube, glyph filled, side face included.
    assert_eq!(c[0].mask.area(), 144, "{}", c[0].mask.area());
    assert_eq!(c[0].object_id.as_deref(), Some("cube_2"));
    let z = g
        .segment(
            &frame,
            &GroundQuery::new("the left area", TargetKind::Zone),
        )
        .await
        .unwrap();
    assert_eq!(z[0].mask.area(), 20 * 30);
    let objects = g.survey(&frame).await.unwrap();
    assert_eq!(objects[0].attributes["value"], "2");
    assert!(
        objects
            .iter()
            .any(|o| o.attributes.get("kind").map(String::as_str) == Some("zone"))
    );
}

/// The policy suite needs depth and a calibrated camera: it runs on a MuJoCo frame of the
/// package's fast stack, with the goal mask this package's grounder makes.
#[cfg(feature = "cli")]
#[tokio::test(flavor = "multi_thread")]
async fn reach_ik_passes_the_policy_suite_on_a_mujoco_frame() {
    use ace_core::{BuildContext, GoalMask, PolicyInput, Slot, StackConfig};

    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let cfg = StackConfig::from_file(dir.join("configs/fast.toml")).unwrap();
    let mut registry = ace_cli::builtin_registry();
    custom_backend::register(&mut registry);
    registry.validate(&cfg).unwrap();
    let ctx = BuildContext::new(cfg.base_dir.clone(), 0);
    let mut arm = registry.build_arm(cfg.slot(Slot::Arm), &ctx).unwrap();
    let mut camera = registry.build_camera(cfg.slot(Slot::Camera), &ctx).unwrap();
    let grounder = registry
        .build_grounder(cfg.slot(Slot::Grounder), &ctx)
        .unwrap();
    let mut policy = registry.build_policy(cfg.slot(Slot::Policy), &ctx).unwrap();
    arm.connect().await.unwrap();
    let frame = camera.capture().await.unwrap();
    let pick = grounder
        .segment(
            &frame,
            &GroundQuery::new("the 2 cube", ace_core::TargetKind::Object),
        )
        .await
        .unwrap();
    let place = grounder
        .segment(
            &frame,
            &GroundQuery::new("left area", TargetKind::Zone),
        )
        .await
        .unwrap();
    assert!(
        !pick.is_empty() && !place.is_empty(),
        "cube 2 and the left area must be found"
    );
    // A footprint the size of the cube in the middle of the zone.
    let centre = place[0].mask.centroid().unwrap();
    let from = pick[0].mask.centroid().unwrap();
    let footprint = pick[0].mask.translated(
        (centre.x - from.x).round() as i32,
        (centre.y - from.y).round() as i32,
    );
    let mask = GoalMask::from_regions(&pick[0].mask, &footprint).unwrap();
    let joints = arm.observe().await.unwrap();
    let info = arm.info();
    let input = PolicyInput::new(&frame, &joints, &mask, &info);
    let chunks = behavior::policy(policy.as_mut(), &input, 500).await;
    assert!(
        chunks.len() > 5,
        "a pick and place takes more than a few chunks"
    );
    arm.stop().await.unwrap();
}
