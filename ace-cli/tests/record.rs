//! `ace record`: simulated demonstrations written as a LeRobot dataset that LeRobot itself
//! loads; failed demonstrations dropped or labelled by the ground truth; and a leader/follower
//! pair on the pty bus simulator recorded at 30 Hz.
#![cfg(feature = "record")]

#[macro_use]
mod common;
#[cfg(all(feature = "so101", feature = "remote", feature = "tabletop"))]
#[path = "../../ace-backends/tests/so101_sim/mod.rs"]
mod so101_sim;

use std::path::{Path, PathBuf};

use ace_backends::lerobot_dataset::DatasetReader;
use common::{ace, ace_json, root, variant_of};

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(common::fresh(&format!("ace-record-{tag}")));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn labels(root: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(root.join("meta/ace_episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

use ace_testkit::lerobot_python;

/// Runs one of `tools/lerobot/`'s scripts with LeRobot's interpreter, offline, and returns its
/// standard output; fails the test, with both outputs, when the script fails.
fn lerobot_tool(python: &Path, script: &str, args: &[&std::ffi::OsStr]) -> String {
    let run = std::process::Command::new(python)
        .arg(root().join("tools/lerobot").join(script))
        .args(args)
        .env("HF_HUB_OFFLINE", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{script} failed: {stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    stdout
}

#[test]
fn simulated_demonstrations_are_a_dataset_lerobot_reads() {
    let dir = temp("sim");
    let out = dir.join("demos");
    let s = ace_json(args![
        "record",
        "-c",
        "configs/record-sim.toml",
        "--episodes",
        "2",
        "--json",
        "--out",
        out
    ]);
    assert_eq!(s["episodes"], 2, "{s}");
    assert_eq!(s["fps"], 30, "{s}");
    assert!(s["wall_s"].is_f64(), "{s}");
    assert!(s["median_gripper_closest_mm"].is_f64(), "{s}");

    // Every saved episode is one the ground truth calls placed, and says where.
    let saved: Vec<_> = labels(&out)
        .into_iter()
        .filter(|l| !l["episode_index"].is_null())
        .collect();
    assert_eq!(saved.len(), 2);
    for l in &saved {
        assert_eq!(l["success"], true, "{l}");
        let (t, f) = (&l["target_xy"], &l["final_xy"]);
        let d = (t[0].as_f64().unwrap() - f[0].as_f64().unwrap())
            .hypot(t[1].as_f64().unwrap() - f[1].as_f64().unwrap());
        assert!(d <= 0.015, "{l}");
        // The expert centres the cube between the jaws (about 1 mm off), from a start well away.
        let (start, closest) = (
            l["gripper_start_mm"].as_f64().unwrap(),
            l["gripper_closest_mm"].as_f64().unwrap(),
        );
        assert!(closest < 10.0 && start > 100.0, "{l}");
    }

    // The dataset: SO-101 names, the two images at the camera's size, and the frames make sense:
    // the arm moved, the gripper closed on the cube and opened again.
    let r = DatasetReader::open(&out).unwrap();
    let info = r.info();
    assert_eq!(info.fps, 30);
    assert_eq!(info.robot_type.as_deref(), Some("so101_follower"));
    assert_eq!(
        info.features.get("observation.images.front").unwrap().shape,
        vec![240, 320, 3]
    );
    assert!(info.features.get("observation.images.mask").is_some());
    let state = r.vectors(0, "observation.state").unwrap();
    let action = r.vectors(0, "action").unwrap();
    assert_eq!(state.len() as u64, r.episodes()[0].length);
    assert_eq!(state.len(), action.len());
    let gripper: Vec<f32> = action.iter().map(|a| a[5]).collect();
    let (lo, hi) = gripper
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), g| (a.min(*g), b.max(*g)));
    assert!(
        lo < 30.0 && hi > 60.0,
        "the gripper closed and opened: {lo}..{hi}"
    );
    assert!(
        state
            .iter()
            .all(|s| s[..5].iter().all(|q| q.abs() <= 200.0)),
        "joints are in degrees"
    );
    let mask = r.images(0, "observation.images.mask").unwrap();
    let first = image::load_from_memory(&mask[0].1).unwrap().to_luma8();
    let values: std::collections::BTreeSet<u8> = first.as_raw().iter().copied().collect();
    assert_eq!(
        values,
        [0, 127, 255].into(),
        "the goal mask as the policy sees it"
    );

    let Some(python) = lerobot_python() else {
        eprintln!("skipped LeRobot's check: no .lerobot-venv (tools/setup-lerobot.sh makes it)");
        return;
    };
    let report = lerobot_tool(
        &python,
        "check_dataset.py",
        args![
            out,
            "--episodes",
            "2",
            "--fps",
            "30",
            "--rrd-dir",
            dir.join("rrd")
        ],
    );
    let v: serde_json::Value = serde_json::from_str(report.lines().last().unwrap()).unwrap();
    assert_eq!(v["frames"].as_u64(), Some(info.total_frames), "{v}");
    assert_eq!(v["mask_values"], serde_json::json!([0, 127, 255]), "{v}");

    // The training recipe on it, two steps: LeRobot's training step on frames decoded once,
    // whose samples are first checked against LeRobotDataset's own, writes LeRobot's
    // checkpoint layout, mask-only by default.
    let run = dir.join("policy");
    let train = std::process::Command::new("bash")
        .arg(root().join("tools/lerobot/train_mask_policy.sh"))
        .arg(&out)
        .arg(&run)
        .arg("2")
        .envs([
            ("BATCH", "4"),
            ("SAVE_FREQ", "2"),
            ("ACE_CHECK_FRAMES", "16"),
            ("STATE_NOISE", "2.5"),
            ("AMP", "true"),
        ])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&train.stdout);
    assert!(
        train.status.success(),
        "{log}\n{}",
        String::from_utf8_lossy(&train.stderr)
    );
    let checked: serde_json::Value = log
        .lines()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or_else(|| panic!("no check report: {log}"));
    assert_eq!(checked["checked_samples"], 16, "{checked}");
    // The state noise reached the trainer (it is not one of lerobot-train's arguments).
    let training: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("ace_training.json")).unwrap())
            .unwrap();
    assert_eq!(training["state_noise"], 2.5, "{training}");
    // LeRobot's own mixed-precision flag: on a CPU its autocast type, bfloat16.
    assert_eq!(training["autocast"], "torch.bfloat16", "{training}");
    let model = run.join("checkpoints/last/pretrained_model");
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("config.json")).unwrap()).unwrap();
    let inputs: Vec<&String> = config["input_features"]
        .as_object()
        .unwrap()
        .keys()
        .collect();
    assert_eq!(
        inputs,
        ["observation.images.mask", "observation.state"],
        "{config}"
    );
    assert_eq!(config["resize_shape"], serde_json::json!([72, 96]));
    assert_eq!(config["use_amp"], true, "{config}");
    assert!(
        std::fs::read_to_string(run.join("train_log.jsonl"))
            .unwrap()
            .contains("\"loss\"")
    );
    // The copycat test runs on it: one line per frame asked for, every distance a number.
    let episodes: Vec<PathBuf> = ["file-000.parquet", "file-001.parquet"]
        .iter()
        .map(|f| out.join("data/chunk-000").join(f))
        .collect();
    let report = lerobot_tool(
        &python,
        "mask_sensitivity.py",
        args![
            model,
            episodes[0],
            episodes[1],
            "--frames",
            "0,8",
            "--steps",
            "2"
        ],
    );
    let rows: Vec<serde_json::Value> = report
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(rows.len(), 2, "{report}");
    for r in &rows {
        assert_eq!(r["pairs"], 2, "{r}");
        for k in ["noise", "mask", "state", "expert", "features"] {
            assert!(r[k].as_f64().is_some_and(|d| d >= 0.0), "{r}");
        }
    }
    // The two demonstrations go to different places: the expert's chunks differ by the time
    // the arm has moved.
    assert!(rows[1]["expert"].as_f64().unwrap() > 0.1, "{report}");
    // ACE runs what it wrote.
    #[cfg(feature = "candle")]
    {
        let bench = ace()
            .args(["policy", "bench", "--iters", "1", "--steps", "2"])
            .arg(&model)
            .output()
            .unwrap();
        assert!(
            bench.status.success(),
            "{}",
            String::from_utf8_lossy(&bench.stderr)
        );
    }
}

#[test]
fn failed_demonstrations_are_dropped_or_kept_labelled() {
    // Every grasp slips: the cube never reaches its spot.
    let cfg = variant_of(
        "configs/record-sim.toml",
        "record-slips",
        &[(
            "[camera]",
            "[arm.faults]\nslip_after_ticks = 5\nslip_times = 100\n\n[camera]",
        )],
    );
    let dir = temp("fail");
    let dropped = dir.join("dropped");
    let run = ace()
        .args([
            "record",
            "--episodes",
            "1",
            "--max-attempts",
            "1",
            "--json",
            "-c",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&dropped)
        .output()
        .unwrap();
    assert!(!run.status.success(), "no demonstration succeeded: exit 1");
    let s: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(
        (&s["episodes"], &s["failed"], &s["dropped"]),
        (&0.into(), &1.into(), &1.into()),
        "{s}"
    );
    let l = &labels(&dropped)[0];
    assert_eq!(l["success"], false, "{l}");
    assert!(l["episode_index"].is_null(), "{l}");
    assert!(
        !dropped.join("meta/info.json").exists(),
        "no episode, no dataset"
    );

    let kept = dir.join("kept");
    let run = ace()
        .args(["record", "--episodes", "1", "--keep-failed", "--json", "-c"])
        .arg(&cfg)
        .arg("--out")
        .arg(&kept)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let l = &labels(&kept)[0];
    assert_eq!(
        (&l["success"], &l["episode_index"]),
        (&false.into(), &0.into()),
        "{l}"
    );
    assert!(l["why"].is_string(), "{l}");
    assert_eq!(DatasetReader::open(&kept).unwrap().info().total_episodes, 1);
}

/// `--action-noise`: on the same seed as a clean run, the arm went elsewhere (the states differ)
/// while the actions are still the expert's (its plan from the same start). LeRobot's own tools
/// then merge the two, keeping the grasped episodes.
#[test]
fn noisy_demonstrations_move_the_arm_but_record_the_experts_commands() {
    let dir = temp("noise");
    let record = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut a: Vec<std::ffi::OsString> = [
            "record",
            "-c",
            "configs/record-sim.toml",
            "--episodes",
            "1",
            "--seed",
            "11",
            "--keep-failed",
            "--json",
        ]
        .iter()
        .chain(extra)
        .map(Into::into)
        .collect();
        a.extend(["--out".into(), out.clone().into()]);
        let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
        assert_eq!(ace_json(&refs)["episodes"], 1);
        out
    };
    let clean = record("clean", &[]);
    // 1.5°: enough to move the arm, little enough that the grasp usually survives (and then
    // LeRobot's merge has two episodes to merge).
    let noisy = record("noisy", &["--action-noise", "1.5"]);
    let label = &labels(&noisy)[0];
    assert_eq!(label["action_noise_deg"], 1.5, "{label}");
    assert!(labels(&clean)[0]["action_noise_deg"].is_null());

    let (c, n) = (
        DatasetReader::open(&clean).unwrap(),
        DatasetReader::open(&noisy).unwrap(),
    );
    let (cs, ns) = (
        c.vectors(0, "observation.state").unwrap(),
        n.vectors(0, "observation.state").unwrap(),
    );
    let (ca, na) = (
        c.vectors(0, "action").unwrap(),
        n.vectors(0, "action").unwrap(),
    );
    // The approach (the first 1.5 s) is planned once from the rest pose: the same commands.
    for (k, (a, b)) in ca.iter().zip(&na).take(40).enumerate() {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-3, "frame {k}: {a:?} vs {b:?}");
        }
    }
    // ... while the arm followed the perturbed ones: degrees away from the clean run.
    let apart = cs
        .iter()
        .zip(&ns)
        .take(40)
        .flat_map(|(a, b)| a[..5].iter().zip(&b[..5]).map(|(x, y)| (x - y).abs()))
        .fold(0.0f32, f32::max);
    assert!(apart > 0.5, "the states moved by at most {apart}°");

    let Some(python) = lerobot_python() else {
        eprintln!("skipped LeRobot's merge: no .lerobot-venv (tools/setup-lerobot.sh makes it)");
        return;
    };
    let merged = dir.join("merged");
    let stdout = lerobot_tool(&python, "merge_grasped.py", args![merged, clean, noisy]);
    let report: serde_json::Value = serde_json::from_str(stdout.trim().lines().last().unwrap())
        .unwrap_or_else(|e| panic!("{e}: {stdout}"));
    let grasped = usize::from(label["grasped"] == true);
    assert_eq!(report["episodes"], 1 + grasped, "{report}");
    let m = DatasetReader::open(&merged).unwrap();
    assert_eq!(m.info().total_episodes as usize, 1 + grasped);
}

#[test]
fn an_existing_dataset_is_never_overwritten() {
    let dir = temp("exists");
    std::fs::write(dir.join("keep.txt"), "mine").unwrap();
    let run = ace()
        .args([
            "record",
            "-c",
            "configs/record-sim.toml",
            "--episodes",
            "1",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("not empty"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("keep.txt")).unwrap(),
        "mine"
    );
}

/// A leader/follower pair: two simulated buses, a replayed camera, the grounder and tracker on
/// `ace perception serve`. The leader holds a pose; every recorded action is that pose in
/// LeRobot's degrees, and the follower was driven towards it over its bus.
#[cfg(all(feature = "so101", feature = "remote", feature = "tabletop"))]
#[test]
fn a_leader_teleoperates_the_follower_and_the_pair_is_recorded_at_30_hz() {
    use ace_backends::so101::control_table as ct;

    let dir = temp("teleop");
    let rec = dir.join("recording");
    common::record_table(&rec, 3);
    let server = common::PerceptionServer::start("configs/sim-formula-pixels.toml", None);

    let (follower, calibration) = so101_sim::calibrated_sim(false);
    let (leader, _) = so101_sim::calibrated_sim(false);
    // The leader's pose: each joint 150 ticks (13°) past the middle of its calibrated range.
    let ids = ace_backends::so101::calibration::IDS;
    for (m, &id) in so101_sim::calibration().motors.iter().zip(&ids) {
        leader
            .state()
            .servo(id)
            .move_by_hand((m.range_min + m.range_max) / 2 + 150);
    }
    let follower_start: Vec<i32> = ids
        .iter()
        .map(|&id| follower.state().servo(id).get(&ct::PRESENT_POSITION))
        .collect();
    let stack = dir.join("teleop.toml");
    std::fs::write(
        &stack,
        format!(
            r#"[planner]
kind = "rules"

[grounder]
kind = "remote"
url = "{url}"
depth = true

[tracker]
kind = "remote"
url = "{url}"
depth = true

[policy]
kind = "mask-ik"

[arm]
kind = "so101"
port = "{port}"
calibration = "{cal}"
watchdog_ms = 0

[camera]
kind = "replay"
path = "{rec}"
pace = "step"
at_end = "loop"

[approval]
kind = "auto"

[memory]
kind = "in-memory"
"#,
            url = server.url,
            port = follower.path,
            cal = calibration.display(),
            rec = rec.display(),
        ),
    )
    .unwrap();
    let demos = dir.join("demos");
    let s = ace_json(args![
        "record",
        "--json",
        "--episodes",
        "1",
        "--seconds",
        "1",
        "--fps",
        "30",
        "--leader-port",
        leader.path,
        "--leader-calibration",
        calibration,
        "--pick",
        "the 3",
        "--place",
        "slot 1",
        "-c",
        stack,
        "--out",
        demos
    ]);
    assert_eq!(
        (&s["episodes"], &s["frames"]),
        (&1.into(), &30.into()),
        "{s}"
    );
    // 30 cycles paced at 30 Hz: about a second (a lower bound only; the machine may be slow).
    assert!(s["wall_s"].as_f64().unwrap() >= 29.0 / 30.0, "{s}");

    // The leader's pose as LeRobot would record it, read through the same driver afterwards.
    let mut lead =
        ace_backends::so101::tools::Leader::open(&ace_backends::so101::tools::LeaderConfig::new(
            leader.path.clone(),
            calibration.display().to_string(),
        ))
        .unwrap();
    let pose = lead.command().unwrap();
    let want: Vec<f32> = pose
        .positions
        .iter()
        .map(|q| q.to_degrees() as f32)
        .chain([(pose.gripper.unwrap() * 100.0) as f32])
        .collect();
    let r = DatasetReader::open(&demos).unwrap();
    assert_eq!(r.info().fps, 30);
    let actions = r.vectors(0, "action").unwrap();
    let states = r.vectors(0, "observation.state").unwrap();
    assert_eq!(actions.len(), 30);
    // The follower's safety may shorten the first steps; once there, the action is the pose.
    let last = actions.last().unwrap();
    for (a, w) in last.iter().zip(&want) {
        assert!(
            (a - w).abs() < 0.5,
            "action {last:?} vs the leader's {want:?}"
        );
    }
    let gap = |s: &[f32]| s.iter().zip(&want).map(|(a, b)| (a - b).abs()).sum::<f32>();
    assert!(
        gap(states.last().unwrap()) < gap(&states[0]),
        "the follower moved towards the leader: {:?} → {:?} (leader {want:?})",
        states[0],
        states.last().unwrap()
    );
    let moved: Vec<i32> = ids
        .iter()
        .map(|&id| follower.state().servo(id).get(&ct::PRESENT_POSITION))
        .collect();
    assert_ne!(
        moved, follower_start,
        "the follower was driven over its bus"
    );
    assert!(follower.all_limp(), "the follower is limp after recording");
    assert!(
        !ids.iter().any(|&id| leader.torque(id)),
        "the leader was never energised"
    );
    let l = &labels(&demos)[0];
    assert_eq!(
        (&l["source"], &l["success"]),
        (&"teleop".into(), &serde_json::Value::Null)
    );
    assert!(server.stop().success());
}

/// The learned policy on a generic primitive, when its checkpoint has been trained
/// (docs/datasets.md; not in git, so CI skips this): it runs through `ace record`'s loop and
/// every attempt is judged by the ground truth.
#[cfg(feature = "candle")]
#[test]
fn the_trained_mask_policy_runs_a_primitive_judged_by_the_truth() {
    if !root().join("data/policies/mask-dp/config.json").exists() {
        eprintln!(
            "skipped: no trained checkpoint at data/policies/mask-dp (docs/datasets.md trains one)"
        );
        return;
    }
    let dir = temp("dp");
    let out = dir.join("eval");
    let s = ace_json(args![
        "record",
        "-c",
        "configs/record-sim-dp.toml",
        "--episodes",
        "1",
        "--keep-failed",
        "--seed",
        "7",
        "--json",
        "--out",
        out
    ]);
    assert_eq!(s["attempts"], 1, "{s}");
    let l = &labels(&out)[0];
    assert!(
        l["success"].is_boolean() && l["grasped"].is_boolean(),
        "{l}"
    );
    assert_eq!(
        s["failed"].as_u64().unwrap(),
        u64::from(l["success"] == false),
        "{s} {l}"
    );
}
