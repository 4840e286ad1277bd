//! The CLI tools (scan, status, calibrate, teleop) and LeRobot calibration files, against the
//! bus simulator.
#![cfg(feature = "so101")]

mod so101_sim;

use std::path::PathBuf;
use std::time::Duration;

use ace_backends::so101::calibration::{Calibration, CalibrationSource, Role};
use ace_backends::so101::config::OnMismatch;
use ace_backends::so101::control_table as ct;
use ace_backends::so101::tools::{self, CalibrationUi, LeaderConfig, SweepProgress, TeleopOptions};
use ace_core::{Arm, ErrorKind};
use so101_sim::{LEROBOT_CALIBRATION, Sim, arm, calibrated_sim, config, temp_dir};

#[test]
fn lerobot_calibration_file_loads_unchanged_and_writes_back_identically() {
    let dir = temp_dir("lerobot");
    let path = dir.join("follower.json");
    std::fs::write(&path, LEROBOT_CALIBRATION).unwrap();
    let cal = Calibration::load(&path).unwrap();
    assert_eq!(cal.motors[0].homing_offset, 50);
    assert_eq!(cal.motors[1].homing_offset, -120);
    assert_eq!(
        (cal.motors[5].range_min, cal.motors[5].range_max),
        (2000, 3500)
    );
    // The same bytes LeRobot's json.dump(indent=4) writes.
    let out = dir.join("again.json");
    cal.save(&out).unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), LEROBOT_CALIBRATION);
}

#[test]
fn calibration_ids_are_searched_in_lerobot_folders() {
    let root = temp_dir("root");
    let older = root.join("robots/so101_follower/myarm.json");
    std::fs::create_dir_all(older.parent().unwrap()).unwrap();
    std::fs::write(&older, LEROBOT_CALIBRATION).unwrap();
    let r = root.display().to_string();
    let env = move |k: &str| (k == "HF_LEROBOT_CALIBRATION").then(|| r.clone());
    let src = CalibrationSource::parse("myarm");
    assert_eq!(src.locate(Role::Follower, &env).unwrap(), older);
    // The newest folder wins when both exist.
    let newer = root.join("robots/so_follower/myarm.json");
    std::fs::create_dir_all(newer.parent().unwrap()).unwrap();
    std::fs::write(&newer, LEROBOT_CALIBRATION).unwrap();
    assert_eq!(src.locate(Role::Follower, &env).unwrap(), newer);
    let e = CalibrationSource::parse("other")
        .locate(Role::Leader, &env)
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    assert!(
        e.message().contains("teleoperators/so_leader/other.json"),
        "{e}"
    );
}

#[tokio::test]
async fn eprom_mismatch_fails_or_writes_without_prompting() {
    let (sim, cal) = calibrated_sim(false);
    sim.state().servo(2).set(&ct::HOMING_OFFSET, 99);
    let mut a = arm(config(&sim, &cal), &cal);
    let e = a.connect().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid, "{e}");
    assert!(
        e.to_string()
            .contains("shoulder_lift Homing_Offset: file -120 motor 99"),
        "{e}"
    );
    assert!(sim.all_limp());

    let mut cfg = config(&sim, &cal);
    cfg.on_mismatch = OnMismatch::Write;
    let mut a = arm(cfg, &cal);
    a.connect().await.unwrap();
    assert_eq!(sim.state().servo(2).get(&ct::HOMING_OFFSET), -120);
    a.stop().await.unwrap();
}

#[test]
fn scan_finds_six_sts3215() {
    let sim = Sim::start(false);
    let r = tools::scan(&sim.path, 1_000_000, 1..=8).unwrap();
    assert_eq!(
        r.servos.iter().map(|s| s.id).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );
    assert!(
        r.servos
            .iter()
            .all(|s| s.model == 777 && s.model_name == "sts3215")
    );
    assert_eq!(r.servos[0].firmware, (3, 10));
    let text = r.to_string();
    assert!(
        text.contains("6 servo(s)") && text.contains("sts3215"),
        "{text}"
    );
}

#[test]
fn status_reports_every_motor() {
    let (sim, cal) = calibrated_sim(false);
    let r = tools::status(&config(&sim, &cal)).unwrap();
    assert_eq!(r.motors.len(), 6);
    assert_eq!(r.calibration.as_deref(), Some(cal.as_path()));
    let pan = &r.motors[0];
    assert_eq!(pan.joint, "shoulder_pan");
    assert!(pan.position.unwrap().abs() < 0.1);
    assert!(
        (r.motors[5].position.unwrap() - 50.0).abs() < 0.1,
        "gripper is 0..100"
    );
    assert_eq!(pan.voltage_v, 12.0);
    assert_eq!(pan.temperature_c, 31);
    assert!(!pan.torque);
    assert!(r.to_string().contains("wrist_roll"));
}

/// Centres the simulated arm at known positions, then sweeps each joint ±600 ticks.
struct SimHand<'a> {
    sim: &'a Sim,
    centre: [i32; 6],
    step: u32,
}

impl CalibrationUi for SimHand<'_> {
    fn centred(&mut self) -> ace_core::Result<()> {
        let mut st = self.sim.state();
        for (i, c) in self.centre.iter().enumerate() {
            st.servos[i].actual = *c;
        }
        Ok(())
    }

    fn sweep(&mut self, _: &SweepProgress) -> ace_core::Result<bool> {
        self.step += 1;
        let delta = match self.step {
            1 => -600,
            2 => 600,
            _ => 0,
        };
        let mut st = self.sim.state();
        for (i, c) in self.centre.iter().enumerate() {
            st.servos[i].actual = c + delta;
        }
        Ok(self.step > 3)
    }
}

#[tokio::test]
async fn calibrate_follows_lerobot_and_the_result_connects() {
    let sim = Sim::start(false);
    let path: PathBuf = temp_dir("calibrate").join("new.json");
    let centre = [1500, 2600, 2047, 1800, 3000, 2200];
    let mut hand = SimHand {
        sim: &sim,
        centre,
        step: 0,
    };
    let report = tools::calibrate(
        &sim.path,
        1_000_000,
        &path.display().to_string(),
        Role::Follower,
        &mut hand,
    )
    .unwrap();
    assert_eq!(report.path, path);
    let cal = Calibration::load(&path).unwrap();
    assert_eq!(cal, report.calibration);
    for (i, (&m, &c)) in cal.motors.iter().zip(&centre).enumerate() {
        assert_eq!(m.homing_offset, c - 2047, "joint {i}");
        if i == 4 {
            assert_eq!(
                (m.range_min, m.range_max),
                (0, 4095),
                "wrist_roll is forced full-turn"
            );
        } else {
            assert_eq!(
                (m.range_min, m.range_max),
                (2047 - 600, 2047 + 600),
                "joint {i}"
            );
        }
        let mut st = sim.state();
        let s = st.servo(m.id);
        assert_eq!(s.get(&ct::HOMING_OFFSET), m.homing_offset);
        assert_eq!(s.get(&ct::MIN_POSITION_LIMIT), m.range_min);
    }
    assert!(sim.all_limp());
    // The new calibration verifies against the EPROM: connect succeeds.
    let mut a = arm(config(&sim, &path), &path);
    a.connect().await.unwrap();
    a.stop().await.unwrap();
}

#[test]
fn teleop_copies_the_leader_and_leaves_the_follower_limp() {
    let (leader_sim, leader_cal) = calibrated_sim(false);
    let (follower_sim, follower_cal) = calibrated_sim(false);
    // The leader stands 3° off centre on the shoulder pan (34 ticks).
    leader_sim.state().servo(1).actual += 34;
    let leader = LeaderConfig::new(leader_sim.path.clone(), leader_cal.display().to_string());
    let follower = config(&follower_sim, &follower_cal);
    let opts = TeleopOptions {
        fps: 100.0,
        duration: Some(Duration::from_millis(200)),
        ..Default::default()
    };
    let report = tools::teleop(&leader, &follower, &opts).unwrap();
    assert!(report.cycles >= 5, "{report}");
    assert!(follower_sim.all_limp(), "follower stopped at the end");
    assert!(
        (1..=6).all(|id| !leader_sim.torque(id)),
        "leader never energised"
    );
    let goal = follower_sim.state().servo(1).get(&ct::GOAL_POSITION);
    let mid = (800 + 3300) / 2;
    assert!((goal - (mid + 34)).abs() <= 1, "follower goal {goal}");
}
