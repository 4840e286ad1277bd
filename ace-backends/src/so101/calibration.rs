//! LeRobot calibration files: the JSON format, where LeRobot keeps them, and writing them.
//!
//! The format is a draccus dump of `dict[str, MotorCalibration]`, one entry per motor name:
//!
//! ```json
//! {"shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": 50, "range_min": 1000, "range_max": 3000}, ...}
//! ```
//!
//! Values are raw encoder ticks; `homing_offset` is signed. A file LeRobot wrote loads here as it
//! is, and a file written here loads in LeRobot.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use ace_core::{Error, Result};

/// The SO-101 motors in bus order: `(name, id)`. Follower and leader share them.
pub const MOTORS: [(&str, u8); 6] = [
    ("shoulder_pan", 1),
    ("shoulder_lift", 2),
    ("elbow_flex", 3),
    ("wrist_flex", 4),
    ("wrist_roll", 5),
    ("gripper", 6),
];

/// Index of the gripper in [`MOTORS`].
pub const GRIPPER: usize = 5;

/// The servo ids in bus order.
pub const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

/// One motor's calibration, in raw ticks (LeRobot's `MotorCalibration`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MotorCalibration {
    /// Servo id on the bus.
    pub id: u8,
    /// 1 inverts the direction in the ranged normalisations (the SO-101 always writes 0).
    pub drive_mode: u8,
    /// `Homing_Offset` register value (signed, |x| ≤ 2047).
    pub homing_offset: i32,
    /// `Min_Position_Limit` register value.
    pub range_min: i32,
    /// `Max_Position_Limit` register value.
    pub range_max: i32,
}

impl MotorCalibration {
    /// A placeholder before a motor is calibrated: id 0, no offset, the full 12-bit range.
    pub const UNSET: MotorCalibration = MotorCalibration {
        id: 0,
        drive_mode: 0,
        homing_offset: 0,
        range_min: 0,
        range_max: 4095,
    };
}

/// A whole arm's calibration, one entry per motor in [`MOTORS`] order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    /// Per motor, in [`MOTORS`] order.
    pub motors: [MotorCalibration; 6],
}

impl Calibration {
    /// Parses LeRobot's JSON. Every SO-101 motor must be present, with its standard id;
    /// other names are an error (a file for another robot).
    pub fn from_json(text: &str) -> Result<Self> {
        let map: BTreeMap<String, MotorCalibration> = serde_json::from_str(text)
            .map_err(|e| Error::config(format!("calibration JSON: {e}")))?;
        if let Some(unknown) = map.keys().find(|k| !MOTORS.iter().any(|(n, _)| n == k)) {
            return Err(Error::config(format!(
                "calibration JSON: unknown motor `{unknown}` (an SO-101 has {})",
                motor_names()
            )));
        }
        let mut motors = [MotorCalibration::UNSET; 6];
        for (i, (name, id)) in MOTORS.iter().enumerate() {
            let m = map.get(*name).ok_or_else(|| {
                Error::config(format!("calibration JSON: motor `{name}` is missing"))
            })?;
            if m.id != *id {
                return Err(Error::config(format!(
                    "calibration JSON: `{name}` has id {}, the SO-101 uses {id}",
                    m.id
                )));
            }
            if m.range_min >= m.range_max {
                return Err(Error::config(format!(
                    "calibration JSON: `{name}` range_min {} is not below range_max {}",
                    m.range_min, m.range_max
                )));
            }
            motors[i] = *m;
        }
        Ok(Calibration { motors })
    }

    /// Reads and parses a calibration file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::config(format!("cannot read calibration {}: {e}", path.display()))
        })?;
        Self::from_json(&text)
            .map_err(|e| Error::config(format!("{}: {}", path.display(), e.message())))
    }

    /// The JSON LeRobot writes: motors in bus order, 4-space indent.
    pub fn to_json(&self) -> String {
        let mut out = String::from("{\n");
        for (i, ((name, _), m)) in MOTORS.iter().zip(&self.motors).enumerate() {
            out.push_str(&format!(
                "    \"{name}\": {{\n        \"id\": {},\n        \"drive_mode\": {},\n        \"homing_offset\": {},\n        \"range_min\": {},\n        \"range_max\": {}\n    }}{}\n",
                m.id,
                m.drive_mode,
                m.homing_offset,
                m.range_min,
                m.range_max,
                if i + 1 < MOTORS.len() { "," } else { "" }
            ));
        }
        out.push('}');
        out
    }

    /// Writes the file (through a temporary file and a rename, so a crash never leaves half a
    /// calibration), creating parent directories.
    pub fn save(&self, path: &Path) -> Result<()> {
        let io = |e: std::io::Error| {
            Error::backend(format!("cannot write calibration {}: {e}", path.display()))
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, self.to_json()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// The motor calibration by joint index.
    pub fn motor(&self, index: usize) -> &MotorCalibration {
        &self.motors[index]
    }
}

fn motor_names() -> String {
    MOTORS.map(|(n, _)| n).join(", ")
}

/// Which side of a teleoperation pair a calibration belongs to (LeRobot keeps them apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Role {
    /// The driven arm (`robots/so_follower/`).
    #[default]
    Follower,
    /// The hand-moved arm (`teleoperators/so_leader/`).
    Leader,
}

impl Role {
    /// Sub-directories of the calibration root LeRobot has used for this role, newest first:
    /// `so_*` since the SO-100/SO-101 merge (2026-01), `so101_*` and `so100_*` before.
    pub fn subdirs(self) -> [&'static str; 3] {
        match self {
            Role::Follower => [
                "robots/so_follower",
                "robots/so101_follower",
                "robots/so100_follower",
            ],
            Role::Leader => [
                "teleoperators/so_leader",
                "teleoperators/so101_leader",
                "teleoperators/so100_leader",
            ],
        }
    }
}

/// LeRobot's calibration root: `$HF_LEROBOT_CALIBRATION`, else `$HF_LEROBOT_HOME/calibration`,
/// else `$HF_HOME/lerobot/calibration`, else `$XDG_CACHE_HOME/huggingface/lerobot/calibration`,
/// else `~/.cache/huggingface/lerobot/calibration`. `env` looks a variable up (pass
/// `|k| std::env::var(k).ok()`).
pub fn calibration_root(env: &dyn Fn(&str) -> Option<String>) -> PathBuf {
    let set = |k: &str| env(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(p) = set("HF_LEROBOT_CALIBRATION") {
        return p;
    }
    if let Some(p) = set("HF_LEROBOT_HOME") {
        return p.join("calibration");
    }
    let hf_home = set("HF_HOME").unwrap_or_else(|| {
        set("XDG_CACHE_HOME")
            .unwrap_or_else(|| {
                set("HOME")
                    .unwrap_or_else(|| PathBuf::from("."))
                    .join(".cache")
            })
            .join("huggingface")
    });
    hf_home.join("lerobot").join("calibration")
}

/// Where a calibration with this id may be, in search order.
pub fn search_paths(id: &str, role: Role, env: &dyn Fn(&str) -> Option<String>) -> Vec<PathBuf> {
    let root = calibration_root(env);
    role.subdirs()
        .iter()
        .map(|d| root.join(d).join(format!("{id}.json")))
        .collect()
}

/// A `calibration` config value: a file path, or a LeRobot id searched in LeRobot's folders.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CalibrationSource {
    /// An explicit file.
    Path(PathBuf),
    /// A LeRobot robot id (`--robot.id`), searched with [`search_paths`].
    Id(String),
}

impl CalibrationSource {
    /// A value ending in `.json` or containing a path separator is a path; anything else an id.
    pub fn parse(value: &str) -> Self {
        if value.ends_with(".json") || value.contains('/') || value.contains('\\') {
            CalibrationSource::Path(PathBuf::from(value))
        } else {
            CalibrationSource::Id(value.to_string())
        }
    }

    /// The first existing file, or a config error listing every place searched.
    pub fn locate(&self, role: Role, env: &dyn Fn(&str) -> Option<String>) -> Result<PathBuf> {
        let candidates = match self {
            CalibrationSource::Path(p) => vec![p.clone()],
            CalibrationSource::Id(id) => search_paths(id, role, env),
        };
        candidates
            .iter()
            .find(|p| p.is_file())
            .cloned()
            .ok_or_else(|| {
                Error::config(format!(
                    "no calibration file found (searched {}); run the so101 calibration first",
                    candidates
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
    }

    /// Where a new calibration goes: the path itself, or LeRobot's current folder for the id.
    pub fn save_path(&self, role: Role, env: &dyn Fn(&str) -> Option<String>) -> PathBuf {
        match self {
            CalibrationSource::Path(p) => p.clone(),
            CalibrationSource::Id(id) => search_paths(id, role, env).remove(0),
        }
    }
}

/// A calibration value the motor's EPROM disagrees with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// The joint.
    pub joint: &'static str,
    /// The register (`Homing_Offset`, `Min_Position_Limit`, `Max_Position_Limit`).
    pub register: &'static str,
    /// The file's value.
    pub file: i32,
    /// The motor's value.
    pub motor: i32,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}: file {} motor {}",
            self.joint, self.register, self.file, self.motor
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LEROBOT: &str = r#"{
    "shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": 50, "range_min": 1000, "range_max": 3000},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": -120, "range_min": 800, "range_max": 3300},
    "elbow_flex": {"id": 3, "drive_mode": 0, "homing_offset": 7, "range_min": 900, "range_max": 3100},
    "wrist_flex": {"id": 4, "drive_mode": 0, "homing_offset": -2047, "range_min": 850, "range_max": 3200},
    "wrist_roll": {"id": 5, "drive_mode": 0, "homing_offset": 250, "range_min": 0, "range_max": 4095},
    "gripper": {"id": 6, "drive_mode": 0, "homing_offset": 1000, "range_min": 2000, "range_max": 3500}
}"#;

    #[test]
    fn round_trips_lerobot_json() {
        let c = Calibration::from_json(LEROBOT).unwrap();
        assert_eq!(c.motors[1].homing_offset, -120);
        assert_eq!(c.motors[GRIPPER].range_max, 3500);
        let again = Calibration::from_json(&c.to_json()).unwrap();
        assert_eq!(again, c);
        let v: serde_json::Value = serde_json::from_str(&c.to_json()).unwrap();
        let w: serde_json::Value = serde_json::from_str(LEROBOT).unwrap();
        assert_eq!(v, w);
    }

    #[test]
    fn rejects_other_robots() {
        let bad = LEROBOT.replace("gripper", "jaw");
        assert!(Calibration::from_json(&bad).is_err());
        let bad = LEROBOT.replace("\"id\": 6", "\"id\": 9");
        assert!(
            Calibration::from_json(&bad)
                .unwrap_err()
                .message()
                .contains("id 9")
        );
    }

    #[test]
    fn search_order_follows_lerobot() {
        let env = |k: &str| match k {
            "HOME" => Some("/home/u".to_string()),
            _ => None,
        };
        let p = search_paths("arm", Role::Follower, &env);
        assert_eq!(
            p[0],
            PathBuf::from(
                "/home/u/.cache/huggingface/lerobot/calibration/robots/so_follower/arm.json"
            )
        );
        assert!(p[1].ends_with("robots/so101_follower/arm.json"));
        assert!(p[2].ends_with("robots/so100_follower/arm.json"));
        let env = |k: &str| (k == "HF_LEROBOT_CALIBRATION").then(|| "/c".to_string());
        assert_eq!(
            search_paths("x", Role::Leader, &env)[0],
            PathBuf::from("/c/teleoperators/so_leader/x.json")
        );
        assert_eq!(
            CalibrationSource::parse("my_arm"),
            CalibrationSource::Id("my_arm".into())
        );
        assert!(matches!(
            CalibrationSource::parse("a/b.json"),
            CalibrationSource::Path(_)
        ));
    }
}
