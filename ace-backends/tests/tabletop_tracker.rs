//! The pixel tracker on rendered MuJoCo frames through whole pick-and-place motions, scored
//! frame by frame against the simulator's segmentation (which only the test reads).
#![cfg(all(feature = "mujoco", feature = "tabletop", feature = "mask-ik"))]

use std::path::PathBuf;
use std::time::Instant;

use ace_backends::mask_ik::motion::{MotionConfig, plan};
use ace_backends::sim::{SimWorld, sim_world};
use ace_backends::tabletop::{TabletopTracker, TabletopTrackerConfig};
use ace_core::{
    Arm, BinaryMask, BuildContext, Camera, Frame, GoalMask, PixelPoint, Registry, Slot, SlotConfig,
    Track, Tracker,
};

fn scene() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ))
}

struct Sim {
    arm: Box<dyn Arm>,
    camera: Box<dyn Camera>,
    world: std::sync::Arc<dyn SimWorld>,
}

async fn sim(seed: u64, varied: bool) -> Sim {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(".", seed);
    let mut arm: toml::Table = if varied {
        toml::from_str(
            "[variation]\ncube_colours = true\ntable_rgb = 0.15\nlight = 0.3\ncamera_m = 0.02\ncamera_deg = 3.0\ndistractors = 2",
        )
        .unwrap()
    } else {
        toml::Table::new()
    };
    arm.insert(
        "scene".into(),
        toml::Value::String(scene().display().to_string()),
    );
    let mut arm = r
        .build_arm(&SlotConfig::new(Slot::Arm, "mujoco", arm), &ctx)
        .unwrap();
    let camera = r
        .build_camera(
            &SlotConfig::new(Slot::Camera, "mujoco", toml::Table::new()),
            &ctx,
        )
        .unwrap();
    arm.connect().await.unwrap();
    let world = sim_world(&ctx, "the tracker test").unwrap();
    Sim { arm, camera, world }
}

/// The object's true visible pixels (the test's ground truth).
fn truth_mask(frame: &Frame, id: &str) -> BinaryMask {
    let seg = frame.segmentation.as_ref().unwrap();
    match seg.labels.iter().find(|(_, n)| n.as_str() == id) {
        Some((&sid, _)) => seg.mask_of(sid),
        None => BinaryMask::empty(frame.size().0, frame.size().1),
    }
}

/// The label under most of a tracked mask.
fn majority_label(frame: &Frame, m: &BinaryMask) -> Option<String> {
    let seg = frame.segmentation.as_ref().unwrap();
    let mut votes = std::collections::HashMap::<u32, usize>::new();
    for (i, &on) in m.as_bytes().iter().enumerate() {
        if on != 0 {
            *votes.entry(seg.ids()[i]).or_default() += 1;
        }
    }
    let (id, _) = votes.into_iter().max_by_key(|(_, n)| *n)?;
    seg.labels.get(&id).cloned()
}

#[derive(Default, Debug)]
struct Score {
    frames: usize,
    lost: usize,
    iou_sum: f64,
    switches: usize,
    final_iou: f32,
    step_seconds: f64,
}

/// Picks the `k`-th cube of a seeded layout and sets it down 7 cm away, tracking it every 4
/// control ticks (the engine's `track_every`) from its ground-truth mask.
async fn carry(seed: u64, k: usize, varied: bool) -> Option<(String, Score)> {
    let mut s = sim(seed, varied).await;
    let truth = s.world.truth().await.unwrap();
    let cube = truth.objects[k % truth.objects.len()].clone();
    let frame = s.camera.capture().await.unwrap();
    let start = truth_mask(&frame, &cube.id);
    if start.area() < 80 {
        return None; // hidden behind another cube or the arm: no test of the tracker
    }
    let c = start.centroid().unwrap();
    let goal = GoalMask::compose(&start, PixelPoint::new(c.x + 30.0, c.y)).unwrap();
    let mut tracker = TabletopTracker::new(TabletopTrackerConfig::default()).unwrap();
    tracker.start(&frame, &goal).await.unwrap();

    let p = nalgebra::Point3::new(cube.position[0], cube.position[1], cube.position[2]);
    let place = nalgebra::Point3::new(p.x, if p.y > 0.0 { p.y - 0.07 } else { p.y + 0.07 }, p.z);
    let joints = s.arm.observe().await.unwrap();
    let mut q = [0.0; 5];
    q.copy_from_slice(&joints.positions);
    let traj = plan(&MotionConfig::default(), &q, 1.0, p, cube.yaw, place, 0.02);
    let mut score = Score::default();
    for (i, cmd) in traj.commands.iter().enumerate() {
        s.arm.send(cmd).await.unwrap();
        if (i + 1) % 4 != 0 && i + 1 != traj.commands.len() {
            continue;
        }
        let f = s.camera.capture().await.unwrap();
        let t = Instant::now();
        let track = tracker.step(&f).await.unwrap();
        score.step_seconds += t.elapsed().as_secs_f64();
        score.frames += 1;
        let truth = truth_mask(&f, &cube.id);
        match track {
            Track::Visible { mask } => {
                let m = mask.pick();
                let iou = m.iou(&truth).unwrap();
                score.iou_sum += f64::from(iou);
                score.final_iou = iou;
                if majority_label(&f, &m).as_deref() != Some(cube.id.as_str()) {
                    score.switches += 1;
                }
            }
            _ => {
                score.lost += 1;
                score.final_iou = 0.0;
            }
        }
    }
    let after = s.world.truth().await.unwrap();
    let moved = after.object(&cube.id).unwrap();
    // Only carries that set the cube down where asked test re-acquisition after release.
    let placed = ((moved.position[0] - place.x).powi(2) + (moved.position[1] - place.y).powi(2))
        .sqrt()
        < 0.02;
    placed.then(|| (cube.id.clone(), score))
}

#[tokio::test]
async fn follows_a_cube_through_grasp_carry_and_release() {
    let mut report = Vec::new();
    let (mut carries, mut good_end, mut switches, mut frames, mut lost) = (0, 0, 0, 0, 0);
    let (mut iou, mut seconds) = (0.0, 0.0);
    for seed in 0..8u64 {
        let Some((id, s)) = carry(seed, seed as usize * 3, seed % 2 == 1).await else {
            continue;
        };
        carries += 1;
        good_end += usize::from(s.final_iou >= 0.6);
        switches += s.switches;
        frames += s.frames;
        lost += s.lost;
        iou += s.iou_sum;
        seconds += s.step_seconds;
        report.push(format!("seed {seed} {id}: {s:?}"));
    }
    let report = report.join("\n");
    eprintln!(
        "{report}\n{carries} carries, {frames} frames, lost {lost}, mean IoU when visible {:.3}, {:.0} steps/s",
        iou / (frames - lost).max(1) as f64,
        frames as f64 / seconds
    );
    assert!(carries >= 5, "too few carries landed to judge:\n{report}");
    assert_eq!(switches, 0, "the track jumped to another object:\n{report}");
    assert!(
        good_end >= carries - 1,
        "after release the track found the cube (IoU ≥ 0.6) in {good_end}/{carries}:\n{report}"
    );
    assert!(
        lost * 4 <= frames,
        "lost in {lost} of {frames} frames:\n{report}"
    );
}
