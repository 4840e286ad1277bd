//! MuJoCo world speed: physics with the arm and 12 cubes, and rendering RGB, depth and
//! segmentation at 320×240 and 640×480 (criterion; EGL on whatever device is there).

use std::time::Duration;

use ace_core::{BuildContext, JointCommand, Registry, Slot, SlotConfig};
use criterion::{Criterion, criterion_group, criterion_main};

#[path = "support/arm_keys.rs"]
mod arm_keys;

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let arm_keys = arm_keys::arm_keys(12);
    let ctx = BuildContext::new(".", 1);
    let mut arm = r
        .build_arm(&SlotConfig::new(Slot::Arm, "mujoco", arm_keys), &ctx)
        .unwrap();
    rt.block_on(arm.connect()).unwrap();
    let mut g = c.benchmark_group("sim");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    // One send = one 20 ms control period = 10 physics steps of 2 ms.
    let hold = JointCommand {
        positions: vec![1.9, -1.0, 1.2, 1.0, 0.0],
        gripper: Some(1.0),
    };
    g.bench_function("send (20 ms of physics, arm + 12 cubes)", |b| {
        b.iter(|| rt.block_on(arm.send(&hold)).unwrap())
    });
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        for (name, depth, seg) in [
            ("rgb", false, false),
            ("rgb+depth", true, false),
            ("rgb+depth+segmentation", true, true),
        ] {
            let keys: toml::Table = toml::from_str(&format!(
                "width = {w}\nheight = {h}\ndepth = {depth}\nsegmentation = {seg}\n"
            ))
            .unwrap();
            let mut cam = r
                .build_camera(&SlotConfig::new(Slot::Camera, "mujoco", keys), &ctx)
                .unwrap();
            rt.block_on(cam.capture()).unwrap();
            g.bench_function(format!("capture {name} {w}x{h}"), |b| {
                b.iter(|| rt.block_on(cam.capture()).unwrap())
            });
        }
    }
    g.finish();
    rt.block_on(arm.stop()).unwrap();
}

criterion_group!(benches, bench);
criterion_main!(benches);
