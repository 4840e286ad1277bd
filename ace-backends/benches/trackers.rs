//! Tracker speed on a recorded carry (#15): the `tabletop` pixel tracker against the
//! `sim-oracle` tracker, one thread, 320×240 RGB-D frames of a whole pick-and-place (every
//! 4th control tick, as the engine tracks). Throughput is frames per second.

use std::path::PathBuf;
use std::time::Duration;

use ace_backends::mask_ik::motion::{MotionConfig, plan};
use ace_backends::sim::sim_world;
use ace_backends::sim_oracle::{SimOracleTracker, SimTrackerConfig};
use ace_backends::tabletop::{TabletopTracker, TabletopTrackerConfig};
use ace_core::{BuildContext, Frame, GoalMask, PixelPoint, Registry, Slot, SlotConfig, Tracker};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn carry(rt: &tokio::runtime::Runtime) -> (Vec<Frame>, GoalMask) {
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let scene = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ));
    let keys: toml::Table =
        toml::from_str(&format!("scene = {:?}", scene.display().to_string())).unwrap();
    let ctx = BuildContext::new(".", 4);
    let mut arm = r
        .build_arm(&SlotConfig::new(Slot::Arm, "mujoco", keys), &ctx)
        .unwrap();
    let mut cam = r
        .build_camera(
            &SlotConfig::new(Slot::Camera, "mujoco", toml::Table::new()),
            &ctx,
        )
        .unwrap();
    rt.block_on(async {
        arm.connect().await.unwrap();
        let world = sim_world(&ctx, "the tracker bench").unwrap();
        let cube = world.truth().await.unwrap().objects[0].clone();
        let first = cam.capture().await.unwrap();
        let seg = first.segmentation.as_ref().unwrap();
        let id = *seg.labels.iter().find(|(_, n)| **n == cube.id).unwrap().0;
        let m = seg.mask_of(id);
        let c = m.centroid().unwrap();
        let mask = GoalMask::compose(&m, PixelPoint::new(c.x + 30.0, c.y)).unwrap();
        let p = nalgebra::Point3::new(cube.position[0], cube.position[1], cube.position[2]);
        let place = nalgebra::Point3::new(p.x, p.y + if p.y > 0.0 { -0.07 } else { 0.07 }, p.z);
        let joints = arm.observe().await.unwrap();
        let mut q = [0.0; 5];
        q.copy_from_slice(&joints.positions);
        let traj = plan(&MotionConfig::default(), &q, 1.0, p, cube.yaw, place, 0.02);
        let mut frames = vec![first];
        for (i, cmd) in traj.commands.iter().enumerate() {
            arm.send(cmd).await.unwrap();
            if (i + 1) % 4 == 0 {
                frames.push(cam.capture().await.unwrap());
            }
        }
        (frames, mask)
    })
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (frames, mask) = carry(&rt);
    let mut g = c.benchmark_group("tracker");
    g.sample_size(20).measurement_time(Duration::from_secs(6));
    g.throughput(Throughput::Elements(frames.len() as u64 - 1));
    let mut run = |name: &str, t: &mut dyn Tracker| {
        g.bench_function(
            format!("{name}: one carry at 320x240 ({} frames)", frames.len() - 1),
            |b| {
                b.iter(|| {
                    rt.block_on(async {
                        t.start(&frames[0], &mask).await.unwrap();
                        for f in &frames[1..] {
                            std::hint::black_box(t.step(f).await.unwrap());
                        }
                    })
                })
            },
        );
    };
    run(
        "tabletop",
        &mut TabletopTracker::new(TabletopTrackerConfig::default()).unwrap(),
    );
    run(
        "sim-oracle",
        &mut SimOracleTracker::new(SimTrackerConfig::default()),
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
