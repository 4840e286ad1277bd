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
async fn renders_a_frame() {
    let mut s = sim(1, toml::Table::new(), toml::Table::new());
    s.arm.connect().await.unwrap();
    let f = s.camera.capture().await.unwrap();
    f.rgb.save("/tmp/ace_mj_front.png").unwrap();
    let seg = f.segmentation.as_ref().unwrap();
    let truth = s.world.truth().await.unwrap();
    eprintln!("labels {:?}", seg.labels.len());
    for o in &truth.objects {
        eprintln!("{} at {:?}", o.id, o.position);
    }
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
