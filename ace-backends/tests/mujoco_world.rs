//! The MuJoCo world: arm contract, camera geometry, grasping, determinism, bad input.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use ace_backends::mujoco::{MujocoArmConfig, MujocoCameraConfig};
use ace_backends::sim::SimWorld;
use ace_core::{Arm, BuildContext, Camera, Registry, Slot, SlotConfig};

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

fn sim(seed: u64, arm_cfg: toml::Table, cam_cfg: toml::Table) -> Sim {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(".", seed);
    let mut a = arm_cfg;
    a.entry("scene")
        .or_insert(toml::Value::String(scene().display().to_string()));
    let arm = SlotConfig::new(Slot::Arm, "mujoco", a);
    let cam = SlotConfig::new(Slot::Camera, "mujoco", cam_cfg);
    let _ = (MujocoArmConfig::default(), MujocoCameraConfig::default());
    let stack_arm = build_arm(&r, &arm, &ctx);
    let camera = build_camera(&r, &cam, &ctx);
    let world = ace_backends::sim::sim_world(&ctx, "test").unwrap();
    Sim {
        arm: stack_arm,
        camera,
        world,
    }
}

fn build_arm(r: &Registry, cfg: &SlotConfig, ctx: &BuildContext) -> Box<dyn Arm> {
    r.build_arm(cfg, ctx).unwrap()
}
fn build_camera(r: &Registry, cfg: &SlotConfig, ctx: &BuildContext) -> Box<dyn Camera> {
    r.build_camera(cfg, ctx).unwrap()
}

#[tokio::test]
async fn arm_passes_the_behavior_suite() {
    let mut s = sim(1, toml::Table::new(), toml::Table::new());
    ace_testkit::behavior::arm(s.arm.as_mut()).await;
}

#[tokio::test]
async fn camera_passes_the_behavior_suite_and_masks_sit_where_poses_project() {
    let mut s = sim(2, toml::Table::new(), toml::Table::new());
    s.arm.connect().await.unwrap();
    let frame = ace_testkit::behavior::camera(s.camera.as_mut()).await;
    frame
        .colour()
        .unwrap()
        .save(std::env::temp_dir().join("ace_mujoco_front.png"))
        .unwrap();
    let seg = frame.segmentation.as_ref().unwrap();
    let depth = frame.depth.as_ref().unwrap();
    let truth = s.world.truth().await.unwrap();
    let ext = frame.extrinsics.unwrap();
    let mut checked = 0;
    for o in &truth.objects {
        let id = *seg.labels.iter().find(|(_, n)| **n == o.id).unwrap().0;
        let mask = seg.mask_of(id);
        if mask.area() < 40 {
            continue; // mostly hidden behind the arm
        }
        // The 8 corners of the cube, projected: their box against the segmentation's box.
        let h = 0.0125;
        let (c, sn) = (o.yaw.cos(), o.yaw.sin());
        let mut xs = vec![];
        let mut ys = vec![];
        for (dx, dy, dz) in [
            (-h, -h, -h),
            (-h, -h, h),
            (-h, h, -h),
            (-h, h, h),
            (h, -h, -h),
            (h, -h, h),
            (h, h, -h),
            (h, h, h),
        ] {
            let p = [
                o.position[0] + c * dx - sn * dy,
                o.position[1] + sn * dx + c * dy,
                o.position[2] + dz,
            ];
            let px = s.world.project(&frame, p).unwrap();
            xs.push(px.x);
            ys.push(px.y);
        }
        let f = |v: &Vec<f32>, m: fn(f32, f32) -> f32, init: f32| v.iter().copied().fold(init, m);
        let projected = ace_core::BinaryMask::rect(
            frame.size().0,
            frame.size().1,
            ace_core::BBox {
                // Pixel i is covered when its centre (coordinate i) lies inside the projection.
                x0: f(&xs, f32::min, f32::MAX).ceil() as u32,
                y0: f(&ys, f32::min, f32::MAX).ceil() as u32,
                x1: f(&xs, f32::max, f32::MIN).floor() as u32 + 1,
                y1: f(&ys, f32::max, f32::MIN).floor() as u32 + 1,
            },
        );
        let bbox = mask.bbox().unwrap();
        let seg_box = ace_core::BinaryMask::rect(frame.size().0, frame.size().1, bbox);
        let iou = seg_box.iou(&projected).unwrap();
        assert!(
            iou >= 0.9,
            "{}: segmentation box vs projected box IoU {iou:.2}",
            o.id
        );
        // Depth at the pixel of the top face's centre equals that point's camera distance.
        let top = nalgebra::Point3::new(o.position[0], o.position[1], o.position[2] + h);
        let cam = ext.inverse() * top;
        let px = frame.intrinsics.project(&cam).unwrap();
        if seg.at(px.x.round() as u32, px.y.round() as u32) != id {
            continue; // something stands in front of the top face's centre
        }
        let d = depth.at(px.x.round() as u32, px.y.round() as u32).unwrap() as f64;
        assert!(
            (d - cam.z).abs() < 0.005,
            "{}: depth {d:.4} vs camera distance {:.4}",
            o.id,
            cam.z
        );
        checked += 1;
    }
    assert!(
        checked >= 5,
        "only {checked} cubes were visible enough to check"
    );
}

/// `[arm.variation] start_pose_deg`: the arm starts, and holds, a seeded pose near the rest
/// pose; the cubes stand where they stand without it.
#[tokio::test]
async fn the_arm_starts_near_the_rest_pose_when_asked() {
    async fn start(seed: u64, deg: f64) -> (Vec<f64>, Vec<[f64; 3]>) {
        let cfg: toml::Table =
            toml::from_str(&format!("[variation]\nstart_pose_deg = {deg}")).unwrap();
        let mut s = sim(seed, cfg, toml::Table::new());
        s.arm.connect().await.unwrap();
        let first = s.arm.observe().await.unwrap().positions;
        let truth = s.world.truth().await.unwrap();
        (first, truth.objects.iter().map(|o| o.position).collect())
    }
    let rest = MujocoArmConfig::default().rest_pose;
    let (at_rest, cubes) = start(3, 0.0).await;
    for (q, r) in at_rest.iter().zip(&rest) {
        assert!(
            (q - r).abs() < 0.02,
            "{at_rest:?} is not the rest pose {rest:?}"
        );
    }
    let (moved, same_cubes) = start(3, 15.0).await;
    assert_eq!(cubes, same_cubes, "the start pose moves no cube");
    let apart = moved
        .iter()
        .zip(&rest)
        .map(|(q, r)| (q - r).abs())
        .fold(0.0, f64::max);
    assert!(
        apart > 2f64.to_radians() && apart < 16f64.to_radians(),
        "{moved:?} from {rest:?}"
    );
    assert_ne!(start(4, 15.0).await.0, moved, "another seed, another pose");
}

/// The unseen-looks ablation's premise (#19): `configs/record-sim-dp-unseen.toml` changes the
/// colours and nothing else of a seed's scene. The layout, the camera's pose, the depth and the
/// segmentation (so every mask) are the evaluation config's; the pixels are not.
#[tokio::test]
async fn unseen_looks_change_the_colours_and_keep_the_scene() {
    async fn capture(file: &str) -> (ace_core::Frame, Vec<[f64; 3]>) {
        let path = format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"));
        let table: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let mut arm = toml::Table::new();
        for key in ["layout", "variation"] {
            arm.insert(key.into(), table["arm"][key].clone());
        }
        let mut camera = table["camera"].as_table().unwrap().clone();
        camera.remove("kind");
        let mut s = sim(7_000_049, arm, camera);
        s.arm.connect().await.unwrap();
        let frame = s.camera.capture().await.unwrap();
        let truth = s.world.truth().await.unwrap();
        (frame, truth.objects.iter().map(|o| o.position).collect())
    }
    let (seen, seen_cubes) = capture("record-sim-dp.toml").await;
    let (unseen, unseen_cubes) = capture("record-sim-dp-unseen.toml").await;
    assert_eq!(seen_cubes, unseen_cubes, "the same layout");
    assert_eq!(seen.extrinsics, unseen.extrinsics, "the same camera pose");
    assert!(seen.segmentation.is_some());
    assert!(seen.segmentation == unseen.segmentation, "the same masks");
    assert!(seen.depth == unseen.depth, "the same depth");
    let (a, b) = (seen.rgb.unwrap(), unseen.rgb.unwrap());
    let changed = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
    assert!(
        changed * 2 > a.pixels().len(),
        "most pixels change colour ({changed} of {})",
        a.pixels().len()
    );
}

#[tokio::test]
async fn the_same_seed_gives_the_same_trajectory() {
    async fn trace(seed: u64) -> Vec<f64> {
        let mut s = sim(seed, toml::Table::new(), toml::Table::new());
        s.arm.connect().await.unwrap();
        let mut out = vec![];
        for k in 0..60 {
            let t = (k as f64) * 0.02;
            let cmd = ace_core::JointCommand {
                positions: vec![0.3 * t, -1.2 + t, 1.0, 1.0 - t, 0.2],
                gripper: Some(0.5),
            };
            s.arm.send(&cmd).await.unwrap();
            out.extend(s.arm.observe().await.unwrap().positions);
        }
        let truth = s.world.truth().await.unwrap();
        out.extend(truth.objects.iter().flat_map(|o| o.position));
        out
    }
    assert_eq!(trace(5).await, trace(5).await);
    assert_ne!(trace(5).await, trace(6).await);
}

#[tokio::test]
async fn bad_scene_and_camera_are_clear_errors() {
    let mut t = toml::Table::new();
    t.insert(
        "scene".into(),
        toml::Value::String("/nonexistent/scene.xml".into()),
    );
    let mut s = sim(1, t, toml::Table::new());
    let e = s.arm.connect().await.unwrap_err().to_string();
    assert!(e.contains("/nonexistent/scene.xml"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.xml");
    std::fs::write(
        &bad,
        "<mujoco><worldbody><geom type='box'/></worldbody><asset></asset></mujoco>",
    )
    .unwrap();
    let mut t = toml::Table::new();
    t.insert(
        "scene".into(),
        toml::Value::String(bad.display().to_string()),
    );
    let mut s = sim(1, t, toml::Table::new());
    let e = s.arm.connect().await.unwrap_err().to_string();
    assert!(e.contains("bad.xml") && e.contains("MuJoCo"), "{e}");

    let mut c = toml::Table::new();
    c.insert("name".into(), toml::Value::String("nope".into()));
    let mut s = sim(1, toml::Table::new(), c);
    s.arm.connect().await.unwrap();
    let e = s.camera.capture().await.unwrap_err().to_string();
    assert!(
        e.contains("nope") && e.contains("front") && e.contains("top"),
        "{e}"
    );
}

/// Runs commands on the arm (lock-step).
async fn run(arm: &mut Box<dyn Arm>, cmds: &[ace_core::JointCommand]) {
    for c in cmds {
        arm.send(c).await.unwrap();
    }
}

#[tokio::test]
async fn scripted_ik_grasp_and_lift_succeeds_across_seeded_layouts() {
    use ace_backends::mask_ik::motion::{MotionConfig, plan};
    let mut ok = 0;
    let mut report = Vec::new();
    for seed in 0..20u64 {
        let mut s = sim(seed, toml::Table::new(), toml::Table::new());
        s.arm.connect().await.unwrap();
        let truth = s.world.truth().await.unwrap();
        // A different cube each seed, anywhere the layout put it.
        let cube = &truth.objects[seed as usize % truth.objects.len()];
        let p = nalgebra::Point3::new(cube.position[0], cube.position[1], cube.position[2]);
        let joints = s.arm.observe().await.unwrap();
        let mut q = [0.0; 5];
        q.copy_from_slice(&joints.positions);
        let traj = plan(&MotionConfig::default(), &q, 1.0, p, cube.yaw, p, 0.02);
        // Approach, descend, close, lift; then hold still for a second.
        run(&mut s.arm, &traj.commands[..traj.phase_start[4]]).await;
        let hold = traj.commands[traj.phase_start[4] - 1].clone();
        run(&mut s.arm, &vec![hold; 50]).await;
        let after = s.world.truth().await.unwrap();
        let c = after.object(&cube.id).unwrap();
        let lifted = c.position[2] - cube.position[2];
        if lifted > 0.06 && c.held {
            ok += 1;
        }
        report.push(format!(
            "seed {seed} {} lifted {:.3} held {} ik {:.4}",
            cube.id, lifted, c.held, traj.worst_ik_error
        ));
    }
    eprintln!("{}", report.join("\n"));
    assert!(
        ok >= 19,
        "grasp-and-lift succeeded on {ok}/20 layouts:\n{}",
        report.join("\n")
    );
}

#[cfg(feature = "mask-ik")]
#[tokio::test]
async fn mask_geometry_recovers_cube_centres() {
    let layout: toml::Table =
        toml::from_str("[layout]\ncubes = [\"1\", \"2\", \"3\", \"4\", \"+\", \"-\"]").unwrap();
    let mut s = sim(1, layout, toml::Table::new());
    s.arm.connect().await.unwrap();
    let frame = s.camera.capture().await.unwrap();
    let truth = s.world.truth().await.unwrap();
    let seg = frame.segmentation.as_ref().unwrap();
    let mut checked = 0;
    for o in &truth.objects {
        let id = *seg.labels.iter().find(|(_, n)| **n == o.id).unwrap().0;
        let m = seg.mask_of(id);
        if m.area() < 40 {
            continue;
        }
        let c = m.centroid().unwrap();
        let mask =
            ace_core::GoalMask::compose(&m, ace_core::PixelPoint::new(c.x + 30.0, c.y)).unwrap();
        let t = ace_backends::mask_ik::geometry::targets(&frame, &mask, 0.0).unwrap();
        let err = ((t.pick.x - o.position[0]).powi(2)
            + (t.pick.y - o.position[1]).powi(2)
            + (t.pick.z - o.position[2]).powi(2))
        .sqrt();
        eprintln!(
            "{} truth {:?} est {:?} err {err:.4} yaw {:.2}/{:.2}",
            o.id, o.position, t.pick, t.yaw, o.yaw
        );
        assert!(err < 0.006, "{}: estimated centre off by {err:.4} m", o.id);
        // Without depth, from the footprint of a 25 mm cube.
        let mut rgb = frame.clone();
        rgb.depth = None;
        let r = ace_backends::mask_ik::geometry::targets_rgb(&rgb, &mask, 0.0, 0.025).unwrap();
        let err_rgb =
            ((r.pick.x - o.position[0]).powi(2) + (r.pick.y - o.position[1]).powi(2)).sqrt();
        let quarter = std::f64::consts::FRAC_PI_2;
        let dyaw = (r.yaw - o.yaw).rem_euclid(quarter);
        let dyaw = dyaw.min(quarter - dyaw);
        eprintln!(
            "  rgb-only est {:?} err {err_rgb:.4} yaw err {dyaw:.3}",
            r.pick
        );
        assert!(
            err_rgb < 0.006,
            "{}: RGB-only centre off by {err_rgb:.4} m",
            o.id
        );
        assert!(dyaw < 0.1, "{}: RGB-only yaw off by {dyaw:.3} rad", o.id);
        assert!(
            (r.place - r.pick).norm() > 0.01,
            "the place moved with the footprint"
        );
        // The engine's depth-free standing point (where it aims and verifies) matches the
        // depth-lifted one.
        use ace_core::engine::place::{Upright, standing_point, standing_point_of};
        let lifted = standing_point(&m, &frame).unwrap();
        let up = Upright {
            height_m: 0.025,
            table_z_m: 0.0,
        };
        let foot = standing_point_of(&m, &rgb, Some(up)).unwrap();
        let d = ((lifted.x - foot.x).powi(2) + (lifted.y - foot.y).powi(2)).sqrt();
        eprintln!("  standing point: lifted {lifted:?} footprint {foot:?} ({d:.2} px)");
        assert!(d < 1.5, "{}: standing points {d:.2} px apart", o.id);
        checked += 1;
    }
    assert!(checked >= 4);
}

/// One mask-derived grasp-and-lift of the cube `sym` in `layout`; whether it ended held.
#[cfg(feature = "mask-ik")]
async fn mask_grasp(
    layout: toml::Table,
    sym: &str,
    motion: &ace_backends::mask_ik::motion::MotionConfig,
) -> Option<bool> {
    use ace_backends::mask_ik::motion::plan;
    let mut s = sim(1, layout, toml::Table::new());
    // A spot the layout checker refuses (out of reach) is no test of the grasp.
    s.arm.connect().await.ok()?;
    let frame = s.camera.capture().await.unwrap();
    let truth = s.world.truth().await.unwrap();
    let o = truth
        .objects
        .iter()
        .find(|o| o.symbol == sym)
        .unwrap()
        .clone();
    let seg = frame.segmentation.as_ref().unwrap();
    let sid = *seg.labels.iter().find(|(_, n)| **n == o.id).unwrap().0;
    let m = seg.mask_of(sid);
    let c = m.centroid().unwrap();
    let mask = ace_core::GoalMask::compose(&m, ace_core::PixelPoint::new(c.x + 30.0, c.y)).unwrap();
    let t = ace_backends::mask_ik::geometry::targets(&frame, &mask, 0.0).unwrap();
    let joints = s.arm.observe().await.unwrap();
    let mut q = [0.0; 5];
    q.copy_from_slice(&joints.positions);
    let traj = plan(motion, &q, 1.0, t.pick, t.yaw, t.pick, 0.02);
    run(&mut s.arm, &traj.commands[..traj.phase_start[4]]).await;
    let hold = traj.commands[traj.phase_start[4] - 1].clone();
    run(&mut s.arm, &vec![hold; 50]).await;
    let after = s.world.truth().await.unwrap();
    let a = after.object(&o.id).unwrap();
    Some(a.held && a.position[2] - o.position[2] > 0.05)
}

/// A neighbour at the layout's spacing, on any side, must not stop the grasp (a fully open
/// moving jaw, closing, struck a cube 6 cm away and the grasp missed on every retry).
#[cfg(feature = "mask-ik")]
#[tokio::test]
async fn a_neighbour_on_any_side_does_not_stop_the_grasp() {
    let motion = ace_backends::mask_ik::motion::MotionConfig::default();
    let spacing: Vec<f64> = std::env::var("DIAG_SPACING")
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or_else(|_| vec![0.045]);
    // The first is bench formula seed 4242147350's 7 cube, missed 13 times beside the `+`.
    let centres = [
        (0.165, -0.012, -18.0),
        (0.21, -0.1, 25.0),
        (0.2, 0.12, 5.0),
        (0.14, 0.09, 40.0),
    ];
    let mut missed = Vec::new();
    let mut n = 0;
    for (x, y, yaw) in centres {
        for &d in &spacing {
            for k in 0..8 {
                let a = k as f64 * std::f64::consts::FRAC_PI_4;
                let (nx, ny) = (x + d * a.cos(), y + d * a.sin());
                let layout: toml::Table = toml::from_str(&format!(
                    "[layout]\navoid_zones = false\nplace = [{{cube = \"7\", xy = [{x}, {y}], yaw_deg = {yaw}}}, {{cube = \"+\", xy = [{nx:.4}, {ny:.4}], yaw_deg = 10.0}}]"
                ))
                .unwrap();
                let Some(held) = mask_grasp(layout, "7", &motion).await else {
                    continue;
                };
                n += 1;
                if !held {
                    missed.push(format!(
                        "7 at ({x}, {y}) yaw {yaw}°, + {d} m at {}°",
                        k * 45
                    ));
                }
            }
        }
    }
    eprintln!("missed {}/{n}:\n{}", missed.len(), missed.join("\n"));
    assert!(
        missed.is_empty(),
        "missed {}/{n}:\n{}",
        missed.len(),
        missed.join("\n")
    );
}

/// The exported episode MJCF is the world's model: it loads on its own (textures beside it,
/// no temporary directory), with the layout the world uses for that seed.
#[test]
fn an_exported_episode_scene_loads_alone_with_the_worlds_layout() {
    use ace_backends::mujoco::scene;
    use mujoco_rs::prelude::*;
    let config: MujocoArmConfig = toml::from_str(&format!(
        "scene = {:?}\n[layout]\ncubes = [\"1\", \"2\", \"+\", \"=\"]\n",
        scene().display().to_string()
    ))
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = {
        let (assembled, _) = scene::episode(&config, &scene(), 5).unwrap();
        assembled.export(dir.path()).unwrap()
        // `assembled` (and its texture directory) is gone from here on.
    };
    let model = MjModel::from_xml(&file).expect("the exported MJCF loads");
    let (again, _) = scene::episode(&config, &scene(), 5).unwrap();
    for c in &again.cubes {
        let b = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, &c.spec.id)
            .unwrap_or_else(|| panic!("{} is in the export", c.spec.id));
        let pos = model.body_pos()[b];
        assert!((pos[0] - c.xy[0]).abs() < 1e-4 && (pos[1] - c.xy[1]).abs() < 1e-4);
    }
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        again.cubes.len() + 1,
        "one texture per cube and the MJCF"
    );
}

/// A capture asked for less renders less and loses nothing it was asked for: a camera that
/// renders segmentation gives the same depth (from that pass) and labels whatever is asked, and
/// colour is absent only when not asked for (with an error that says why). Without
/// segmentation, depth comes from the lit, anti-aliased pass: within a few millimetres of the
/// other at the median.
#[tokio::test]
async fn a_capture_carries_what_is_asked_and_the_same_depth_from_either_pass() {
    use ace_core::Channels;
    let mut s = sim(4, toml::Table::new(), toml::Table::new());
    s.arm.connect().await.unwrap();
    let full = s.camera.capture().await.unwrap();
    assert_eq!(full.channels(), Channels::ALL);
    let want = Channels::DEPTH.union(Channels::SEGMENTATION);
    let lean = s.camera.capture_channels(want).await.unwrap();
    assert_eq!(lean.channels(), want);
    assert_eq!(lean.size(), full.size());
    let err = lean.colour().unwrap_err().to_string();
    assert!(err.contains("no colour image"), "{err}");
    let (a, b) = (full.depth.unwrap(), lean.depth.unwrap());
    let worst = a
        .as_slice()
        .iter()
        .zip(b.as_slice())
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(
        worst < 1e-6,
        "depth differs by up to {worst} m between the passes"
    );
    assert_eq!(
        full.segmentation.unwrap().ids(),
        lean.segmentation.unwrap().ids()
    );
    let depth_only = s.camera.capture_channels(Channels::DEPTH).await.unwrap();
    assert_eq!(depth_only.channels(), Channels::DEPTH);
    assert_eq!(depth_only.depth.unwrap().as_slice(), a.as_slice());
    // A camera configured without depth gives none, whatever is asked.
    let mut keys = toml::Table::new();
    keys.insert("depth".into(), toml::Value::Boolean(false));
    let mut s = sim(4, toml::Table::new(), keys);
    s.arm.connect().await.unwrap();
    let f = s.camera.capture_channels(Channels::ALL).await.unwrap();
    assert_eq!(f.channels(), Channels::RGB.union(Channels::SEGMENTATION));
    // Without segmentation: the lit pass's depth, the same scene (same seed).
    let mut keys = toml::Table::new();
    keys.insert("segmentation".into(), toml::Value::Boolean(false));
    let mut s = sim(4, toml::Table::new(), keys);
    s.arm.connect().await.unwrap();
    let lit = s.camera.capture_channels(Channels::DEPTH).await.unwrap();
    let mut diffs: Vec<f32> = lit
        .depth
        .unwrap()
        .as_slice()
        .iter()
        .zip(a.as_slice())
        .map(|(x, y)| (x - y).abs())
        .collect();
    diffs.sort_by(f32::total_cmp);
    let median = diffs[diffs.len() / 2];
    assert!(
        median > 0.0 && median < 0.003,
        "lit vs flat depth, median {median} m"
    );
}
