//! Times ace's MuJoCo world on its own path (the arm's `send`, the camera's `capture`), and
//! exports the episode's MJCF so `tools/sim/bench_side_by_side.py` can time MuJoCo's Python
//! bindings on the very same model. Prints JSON: milliseconds per operation (median).
//!
//!     cargo build --release -p ace-backends --features mujoco --example mujoco_bench
//!     target/release/examples/mujoco_bench export DIR [--cubes N] [--seed S]
//!     target/release/examples/mujoco_bench run [--cubes N] [--seed S] [--width W] [--height H] \
//!         [--frames N] [--sends N]

use std::path::{Path, PathBuf};
use std::time::Instant;

use ace_backends::kinematics::{GRIPPER_RANGE, JOINT_NAMES};
use ace_backends::mujoco::{MujocoArmConfig, scene};
use ace_core::{BuildContext, Channels, JointCommand, Registry, Slot, SlotConfig};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

#[path = "../benches/support/arm_keys.rs"]
mod arm_keys;
use arm_keys::arm_keys;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn export(dir: &Path, n: usize, seed: u64) -> Res<()> {
    let keys = arm_keys(n);
    let config: MujocoArmConfig = keys.clone().try_into()?;
    let path = PathBuf::from(keys["scene"].as_str().ok_or("scene")?);
    let (assembled, _) = scene::episode(&config, &path, seed)?;
    let file = assembled.export(dir)?;
    // What the world sets before the first command, so the Python side starts where ace does.
    let state = serde_json::json!({
        "mjcf": file,
        "joints": JOINT_NAMES,
        "rest_pose": config.rest_pose,
        "gripper_ctrl": config.gripper_open_rad,
        "gripper_closed": GRIPPER_RANGE.0,
        "control_period_ms": config.control_period_ms,
        "settle_steps": 100,
    });
    std::fs::write(
        dir.join("state.json"),
        serde_json::to_string_pretty(&state)?,
    )?;
    println!("{}", serde_json::to_string(&state)?);
    Ok(())
}

fn run(n: usize, seed: u64, (w, h): (u32, u32), frames: usize, sends: usize) -> Res<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(".", seed);
    let config: MujocoArmConfig = arm_keys(n).try_into()?;
    let mut arm = r.build_arm(&SlotConfig::new(Slot::Arm, "mujoco", arm_keys(n)), &ctx)?;
    rt.block_on(arm.connect())?;
    let hold = JointCommand {
        positions: config.rest_pose.to_vec(),
        gripper: Some(1.0),
    };
    let mut out = serde_json::Map::new();
    let mut times = Vec::with_capacity(sends);
    for i in 0..sends + 10 {
        let t = Instant::now();
        rt.block_on(arm.send(&hold))?;
        if i >= 10 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    out.insert("send_ms".into(), median(times).into());
    // (row, camera keys, what a capture asks for): the last row is the oracle stack's
    // execution frame (no colour: one flat pass gives labels and depth).
    let lean = Channels::DEPTH.union(Channels::SEGMENTATION);
    for (name, depth, seg, want) in [
        ("rgb", false, false, Channels::ALL),
        ("rgb+depth", true, false, Channels::ALL),
        ("rgb+segmentation", false, true, Channels::ALL),
        ("rgb+depth+segmentation", true, true, Channels::ALL),
        ("depth+segmentation", true, true, lean),
    ] {
        let keys: toml::Table = toml::from_str(&format!(
            "width = {w}\nheight = {h}\ndepth = {depth}\nsegmentation = {seg}\n"
        ))?;
        let mut cam = r.build_camera(&SlotConfig::new(Slot::Camera, "mujoco", keys), &ctx)?;
        rt.block_on(cam.capture_channels(want))?;
        let mut times = Vec::with_capacity(frames);
        for _ in 0..frames {
            let t = Instant::now();
            rt.block_on(cam.capture_channels(want))?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        out.insert(format!("{name}_ms"), median(times).into());
    }
    rt.block_on(arm.stop())?;
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}

fn main() -> Res<()> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: mujoco_bench export DIR | run [--cubes N] [--seed S] [--width W] [--height H] [--frames N] [--sends N]";
    let mode = args.next().ok_or(usage)?;
    let dir = if mode == "export" {
        Some(PathBuf::from(args.next().ok_or(usage)?))
    } else {
        None
    };
    let (mut n, mut seed, mut w, mut h, mut frames, mut sends) = (12, 1u64, 320, 240, 30, 300);
    while let Some(flag) = args.next() {
        let value: u64 = args.next().ok_or("a flag needs a value")?.parse()?;
        match flag.as_str() {
            "--cubes" => n = value as usize,
            "--seed" => seed = value,
            "--width" => w = value as u32,
            "--height" => h = value as u32,
            "--frames" => frames = value as usize,
            "--sends" => sends = value as usize,
            other => return Err(format!("unknown flag {other}; {usage}").into()),
        }
    }
    match (mode.as_str(), dir) {
        ("export", Some(d)) => export(&d, n, seed),
        ("run", _) => run(n, seed, (w, h), frames, sends),
        _ => Err(usage.into()),
    }
}
