//! Injected bus faults: each gives an error within the deadline (never a hang) and leaves
//! torque off; transient ones are absorbed by retries and resync; servo status bits become a
//! hardware fault naming the joint.
#![cfg(feature = "so101")]

mod so101_sim;

use std::time::{Duration, Instant};

use ace_backends::so101::protocol::StatusFlags;
use ace_core::{Arm, Error, ErrorKind, JointCommand};
use so101_sim::{Sim, arm, calibrated_sim, config};

/// Generous bound: (1 + retries) × 20 ms per transaction plus the torque-off sequence.
const BOUND: Duration = Duration::from_millis(1000);

async fn connected() -> (Sim, ace_backends::so101::So101Arm) {
    let (sim, cal) = calibrated_sim(false);
    let mut a = arm(config(&sim, &cal), &cal);
    a.connect().await.unwrap();
    (sim, a)
}

async fn timed<T>(f: impl std::future::Future<Output = ace_core::Result<T>>) -> (Error, Duration) {
    let t = Instant::now();
    let r = f.await;
    let took = t.elapsed();
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => {
            assert!(took < BOUND, "error took {took:?}: {e}");
            (e, took)
        }
    }
}

fn joint(e: &Error) -> Option<&str> {
    e.context()
        .iter()
        .find(|(k, _)| *k == "joint")
        .map(|(_, v)| v.as_str())
}

fn limp_except(sim: &Sim, silent: u8) {
    for id in 1..=6 {
        if id != silent {
            assert!(!sim.torque(id), "servo {id} still has torque");
        }
    }
}

#[tokio::test]
async fn silent_servo_times_out_naming_the_joint() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.silent = vec![3];
    let (e, _) = timed(arm.observe()).await;
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert_eq!(joint(&e), Some("elbow_flex"), "{e}");
    // The silent servo cannot hear the torque-off; every other servo is limp.
    limp_except(&sim, 3);
    let e = arm
        .send(&JointCommand {
            positions: vec![0.0; 5],
            gripper: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotReady, "{e}");
    arm.stop().await.unwrap();
}

#[tokio::test]
async fn silent_servo_fails_connect_with_torque_off() {
    let (sim, cal) = calibrated_sim(false);
    sim.state().faults.silent = vec![5];
    let mut a = arm(config(&sim, &cal), &cal);
    let (e, _) = timed(a.connect()).await;
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert_eq!(joint(&e), Some("wrist_roll"));
    limp_except(&sim, 5);
}

#[tokio::test]
async fn persistent_checksum_errors_fail_and_torque_off() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.corrupt_always = true;
    let (e, took) = timed(arm.observe()).await;
    assert_eq!(e.kind(), ErrorKind::Backend, "{e}");
    assert!(e.to_string().contains("checksum"), "{e}");
    // Corrupt replies fail the attempt at once, without waiting for the deadline.
    assert!(took < Duration::from_millis(500), "{took:?}");
    // The torque-off broadcast needs no reply, so it lands even on a corrupt line.
    assert!(sim.all_limp());
}

#[tokio::test]
async fn one_bad_checksum_or_short_reply_is_retried() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.corrupt_next = 1;
    arm.observe().await.unwrap();
    sim.state().faults.short_next = 1;
    arm.observe().await.unwrap();
    let s = arm.observe().await.unwrap();
    arm.send(&JointCommand::hold(&s)).await.unwrap();
    assert!((1..=6).all(|id| sim.torque(id)));
    arm.stop().await.unwrap();
}

#[tokio::test]
async fn short_replies_every_time_time_out() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.short_next = 100;
    let (e, _) = timed(arm.observe()).await;
    assert!(
        matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Backend),
        "{e}"
    );
    sim.state().faults.short_next = 0;
    assert!(sim.all_limp());
}

#[tokio::test]
async fn garbage_before_replies_is_skipped() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.garbage_next = 12;
    for _ in 0..3 {
        arm.observe().await.unwrap();
    }
    assert_eq!(sim.state().faults.garbage_next, 0);
    arm.stop().await.unwrap();
}

#[tokio::test]
async fn vanished_port_is_a_hardware_fault() {
    let (sim, mut arm) = connected().await;
    sim.vanish();
    let (e, _) = timed(arm.observe()).await;
    assert_eq!(e.kind(), ErrorKind::HardwareFault, "{e}");
    assert!(!e.is_retryable());
    // stop after the fault succeeds (nothing left to energise).
    arm.stop().await.unwrap();
    let (e, _) = timed(arm.connect()).await;
    assert!(
        matches!(
            e.kind(),
            ErrorKind::HardwareFault | ErrorKind::ConfigInvalid
        ),
        "{e}"
    );
}

#[tokio::test]
async fn overload_bit_is_a_hardware_fault_naming_the_joint() {
    let (sim, mut arm) = connected().await;
    sim.state().faults.status[3] = StatusFlags::OVERLOAD.bits();
    let (e, _) = timed(arm.observe()).await;
    assert_eq!(e.kind(), ErrorKind::HardwareFault, "{e}");
    assert_eq!(joint(&e), Some("elbow_flex"));
    assert!(e.to_string().contains("overload"), "{e}");
    assert!(sim.all_limp());
}

#[tokio::test]
async fn overheat_during_send_backs_off_and_faults() {
    let (sim, mut arm) = connected().await;
    let s = arm.observe().await.unwrap();
    sim.state().faults.status[6] = StatusFlags::OVERHEAT.bits();
    let mut cmd = JointCommand::hold(&s);
    cmd.gripper = Some(0.0);
    let (e, _) = timed(arm.send(&cmd)).await;
    assert_eq!(e.kind(), ErrorKind::HardwareFault, "{e}");
    assert_eq!(joint(&e), Some("gripper"));
    assert!(e.to_string().contains("overheat"), "{e}");
    assert!(sim.all_limp());
    // The gripper goal was not sent: the back-off wrote the present position instead.
    let mut st = sim.state();
    let g = st.servo(6);
    use ace_backends::so101::control_table as ct;
    assert_eq!(g.get(&ct::GOAL_POSITION), g.get(&ct::PRESENT_POSITION));
}

#[tokio::test]
async fn voltage_fault_while_idle_is_reported_by_the_next_call() {
    let (sim, cal) = calibrated_sim(false);
    let mut cfg = config(&sim, &cal);
    cfg.watchdog_ms = 40;
    let mut arm = arm(cfg, &cal);
    arm.connect().await.unwrap();
    sim.state().faults.status[2] = StatusFlags::VOLTAGE.bits();
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(sim.all_limp(), "the idle check turned torque off");
    let e = arm.observe().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotReady, "{e}");
    assert!(e.to_string().contains("shoulder_lift"), "{e}");
}

#[tokio::test]
async fn wrong_joint_count_and_nan_are_safety_limits_and_nothing_moves() {
    let (sim, mut arm) = connected().await;
    let n = sim.state().log.len();
    for positions in [vec![0.0; 6], vec![0.0, f64::NAN, 0.0, 0.0, 0.0]] {
        let e = arm
            .send(&JointCommand {
                positions,
                gripper: None,
            })
            .await
            .unwrap_err();
        assert_eq!(e.kind(), ErrorKind::SafetyLimit, "{e}");
    }
    assert_eq!(sim.state().log.len(), n, "nothing was sent");
    arm.stop().await.unwrap();
}
