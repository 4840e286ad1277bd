//! LeRobot's position normalisation (`motors_bus.py` `_normalize` / `_unnormalize`), so that
//! numbers match LeRobot datasets and policies, and the radians the `Arm` trait speaks.
//!
//! - [`NormMode::Degrees`]: `deg = (raw − (min+max)/2) · 360 / 4095`; drive_mode is ignored.
//! - [`NormMode::RangeM100_100`]: raw clamped to `[min, max]`, mapped to −100..100, negated
//!   with drive_mode 1.
//! - [`NormMode::Range0_100`]: raw clamped, mapped to 0..100, `100 − x` with drive_mode 1.
//!
//! Back to raw truncates toward zero like Python's `int()`, so a round trip may lose a tick.
//!
//! At the trait: joints are LeRobot degrees in radians; the gripper is LeRobot's 0..100
//! divided by 100 (0 at `range_min`, which the SO-101 calibration puts at the closed jaw).

use super::calibration::MotorCalibration;

/// `MODEL_RESOLUTION − 1` for the STS3215.
const MAX_RES: f64 = 4095.0;

/// LeRobot's normalisation modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormMode {
    /// Degrees about the middle of the calibrated range (LeRobot's default since 2026-02).
    Degrees,
    /// −100..100 over the calibrated range (older datasets).
    #[serde(rename = "range_m100_100")]
    RangeM100_100,
    /// 0..100 over the calibrated range (the gripper, always).
    #[serde(rename = "range_0_100")]
    Range0_100,
}

fn mid(c: &MotorCalibration) -> f64 {
    f64::from(c.range_min + c.range_max) / 2.0
}

fn span(c: &MotorCalibration) -> f64 {
    // Calibration::from_json guarantees min < max; never divide by zero anyway.
    f64::from(c.range_max - c.range_min).max(1.0)
}

/// A raw `Present_Position` in LeRobot's units.
pub fn normalize(raw: i32, c: &MotorCalibration, mode: NormMode) -> f64 {
    let bounded = f64::from(raw.clamp(c.range_min, c.range_max));
    match mode {
        NormMode::Degrees => (f64::from(raw) - mid(c)) * 360.0 / MAX_RES,
        NormMode::RangeM100_100 => {
            let n = (bounded - f64::from(c.range_min)) / span(c) * 200.0 - 100.0;
            if c.drive_mode != 0 { -n } else { n }
        }
        NormMode::Range0_100 => {
            let n = (bounded - f64::from(c.range_min)) / span(c) * 100.0;
            if c.drive_mode != 0 { 100.0 - n } else { n }
        }
    }
}

/// A value in LeRobot's units back to a raw `Goal_Position` (truncating like `int()`).
pub fn unnormalize(value: f64, c: &MotorCalibration, mode: NormMode) -> i32 {
    let raw = match mode {
        NormMode::Degrees => value * MAX_RES / 360.0 + mid(c),
        NormMode::RangeM100_100 => {
            let v = if c.drive_mode != 0 { -value } else { value };
            (v.clamp(-100.0, 100.0) + 100.0) / 200.0 * span(c) + f64::from(c.range_min)
        }
        NormMode::Range0_100 => {
            let v = if c.drive_mode != 0 {
                100.0 - value
            } else {
                value
            };
            v.clamp(0.0, 100.0) / 100.0 * span(c) + f64::from(c.range_min)
        }
    };
    // `as` truncates toward zero and saturates, like int() within the register's range.
    raw as i32
}

/// A raw arm-joint position in radians (LeRobot degrees, converted).
pub fn raw_to_radians(raw: i32, c: &MotorCalibration) -> f64 {
    normalize(raw, c, NormMode::Degrees).to_radians()
}

/// Radians to a raw goal for an arm joint.
pub fn radians_to_raw(rad: f64, c: &MotorCalibration) -> i32 {
    unnormalize(rad.to_degrees(), c, NormMode::Degrees)
}

/// A raw gripper position as the trait's opening, 0 closed … 1 open.
pub fn raw_to_gripper(raw: i32, c: &MotorCalibration) -> f64 {
    normalize(raw, c, NormMode::Range0_100) / 100.0
}

/// The trait's gripper opening (clamped to 0..1) to a raw goal.
pub fn gripper_to_raw(opening: f64, c: &MotorCalibration) -> i32 {
    unnormalize(opening.clamp(0.0, 1.0) * 100.0, c, NormMode::Range0_100)
}

/// The mode LeRobot uses for motor `index` (0..6): the gripper is always 0..100.
pub fn lerobot_mode(index: usize, use_degrees: bool) -> NormMode {
    if index == super::calibration::GRIPPER {
        NormMode::Range0_100
    } else if use_degrees {
        NormMode::Degrees
    } else {
        NormMode::RangeM100_100
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal(min: i32, max: i32, drive_mode: u8) -> MotorCalibration {
        MotorCalibration {
            id: 1,
            drive_mode,
            homing_offset: 0,
            range_min: min,
            range_max: max,
        }
    }

    #[test]
    fn matches_lerobot_formulas() {
        let c = cal(1000, 3000, 0);
        assert_eq!(normalize(2000, &c, NormMode::Degrees), 0.0);
        assert!((normalize(3000, &c, NormMode::Degrees) - 1000.0 * 360.0 / 4095.0).abs() < 1e-12);
        assert_eq!(normalize(1000, &c, NormMode::RangeM100_100), -100.0);
        assert_eq!(normalize(500, &c, NormMode::RangeM100_100), -100.0);
        assert_eq!(normalize(2500, &c, NormMode::Range0_100), 75.0);
        let inv = cal(1000, 3000, 1);
        assert_eq!(normalize(1000, &inv, NormMode::RangeM100_100), 100.0);
        assert_eq!(normalize(2500, &inv, NormMode::Range0_100), 25.0);
        assert_eq!(
            normalize(2500, &inv, NormMode::Degrees),
            normalize(2500, &c, NormMode::Degrees)
        );
    }

    #[test]
    fn unnormalize_truncates_like_int() {
        let c = cal(1000, 3000, 0);
        // 14.22° → 2000 + 161.75.. = 2161.75 → 2161 → 14.15°, the drift seen with LeRobot.
        let raw = unnormalize(14.22, &c, NormMode::Degrees);
        assert_eq!(raw, 2161);
        assert!((normalize(raw, &c, NormMode::Degrees) - 14.15).abs() < 0.01);
        assert_eq!(unnormalize(-100.0, &c, NormMode::RangeM100_100), 1000);
        assert_eq!(unnormalize(250.0, &c, NormMode::Range0_100), 3000);
        assert_eq!(
            unnormalize(25.0, &cal(1000, 3000, 1), NormMode::Range0_100),
            2500
        );
        for raw in [1000, 1500, 2999] {
            for mode in [
                NormMode::Degrees,
                NormMode::RangeM100_100,
                NormMode::Range0_100,
            ] {
                let back = unnormalize(normalize(raw, &c, mode), &c, mode);
                assert!((back - raw).abs() <= 1, "{mode:?} {raw} -> {back}");
            }
        }
    }

    #[test]
    fn trait_units() {
        let c = cal(1000, 3000, 0);
        assert_eq!(raw_to_gripper(1000, &c), 0.0);
        assert_eq!(raw_to_gripper(3000, &c), 1.0);
        assert_eq!(gripper_to_raw(2.0, &c), 3000);
        let r = raw_to_radians(2500, &c);
        assert!((radians_to_raw(r, &c) - 2500).abs() <= 1);
    }
}
