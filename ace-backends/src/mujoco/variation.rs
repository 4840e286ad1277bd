//! `[arm.variation]`: seeded changes to how a scene looks, so that perception trained or tuned
//! on rendered frames is not fit to one picture (#15): cube colours, the table's colour, the
//! lights, the camera's pose, and objects that are not cubes; and where the arm starts, so that
//! demonstrations do not all begin from one pose (#19). All off by default; what the arm can do
//! is never changed (the same layout rules, the same physics).

use mujoco_rs::prelude::*;
use serde::Deserialize;

use super::scene::{LayoutConfig, PlacedCube};
use crate::rng::SeededRng;
use ace_core::{Error, Result};

/// `[arm.variation]` keys.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct VariationConfig {
    /// Give every cube a random face colour (light enough for its dark symbol) instead of the
    /// catalogue's, so a cube's colour says nothing about its symbol.
    pub cube_colours: bool,
    /// Shift each channel of the table's colour by up to ± this (0..1 scale).
    pub table_rgb: f64,
    /// Scale the lights' diffuse and ambient intensity by a factor in [1 − light, 1 + light].
    pub light: f64,
    /// Move the cameras by up to ± this along each world axis, metres.
    pub camera_m: f64,
    /// Turn the cameras by up to this about a random axis, degrees.
    pub camera_deg: f64,
    /// How many objects that are not cubes (cylinders and spheres of random colours) to place
    /// among the cubes.
    pub distractors: usize,
    /// Start each joint of the arm up to ± this from the rest pose, degrees (the gripper open
    /// as always). Why: a policy cloned from demonstrations that all start at one pose learns to
    /// read where an approach is heading from the joint angles alone and ignores its mask
    /// (docs/benchmarks.md, the third learned-policy run).
    pub start_pose_deg: f64,
}

impl VariationConfig {
    /// Ranges serde cannot check, naming the key.
    pub fn check(&self, source: &str) -> Result<()> {
        for (key, v, max) in [
            ("table_rgb", self.table_rgb, 1.0),
            ("light", self.light, 1.0),
            ("camera_m", self.camera_m, 0.1),
            ("camera_deg", self.camera_deg, 20.0),
            ("start_pose_deg", self.start_pose_deg, 30.0),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(Error::config(format!(
                    "{source}: [arm.variation] `{key}` must be in [0, {max}] (found {v})"
                )));
            }
        }
        if self.distractors > 8 {
            return Err(Error::config(format!(
                "{source}: [arm.variation] `distractors` must be at most 8 (found {})",
                self.distractors
            )));
        }
        Ok(())
    }
}

/// The variation's own random stream, apart from the layout's (turning variation on does not
/// move the cubes).
pub fn rng(seed: u64) -> SeededRng {
    SeededRng::new(seed ^ 0x7661_7269_6174_696f)
}

fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    let c = v * s;
    let hp = (h * 6.0) % 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|u| ((u + m) * 255.0).round() as u8)
}

/// Where the arm starts for `seed`: `rest` with each joint moved by up to ± `start_pose_deg`,
/// from a stream of its own (turning it on moves no cube and changes no colour).
pub fn start_pose(cfg: &VariationConfig, rest: &[f64; 5], seed: u64) -> [f64; 5] {
    if cfg.start_pose_deg == 0.0 {
        return *rest;
    }
    let mut rng = SeededRng::new(seed ^ 0x7374_6172_7470_6f73);
    let span = cfg.start_pose_deg.to_radians();
    rest.map(|q| q + rng.range(-span, span))
}

/// Random face colours, when asked for.
pub fn recolour(cfg: &VariationConfig, cubes: &mut [PlacedCube], rng: &mut SeededRng) {
    if !cfg.cube_colours {
        return;
    }
    for c in cubes {
        c.spec.colour = hsv(rng.unit(), rng.range(0.15, 0.7), rng.range(0.7, 1.0));
    }
}

/// How close a distractor may stand to a cube or another distractor, metres (at most the
/// layout's spacing): nothing grasps a distractor, so it only needs to stay off the cubes'
/// grasps (a 25 mm cube, a ≤ 32 mm distractor and a jaw's width between them).
const DISTRACTOR_SPACING_M: f64 = 0.036;

/// MJCF bodies of the distractors: free spots in the layout's annulus, clear of the zones and
/// 36 mm (`DISTRACTOR_SPACING_M`) from everything placed, named `distractor_<k>`.
pub fn distractors(
    cfg: &VariationConfig,
    layout: &LayoutConfig,
    cubes: &[PlacedCube],
    rng: &mut SeededRng,
) -> Result<String> {
    let mut taken: Vec<[f64; 2]> = cubes.iter().map(|c| c.xy).collect();
    let mut xml = String::new();
    for k in 0..cfg.distractors {
        let xy = (0..5000)
            .map(|_| super::scene::random_spot(layout, rng))
            .find(|xy| {
                super::scene::clear_of_zones(layout, *xy)
                    && taken.iter().all(|t| {
                        ((t[0] - xy[0]).powi(2) + (t[1] - xy[1]).powi(2)).sqrt()
                            >= DISTRACTOR_SPACING_M.min(layout.min_spacing)
                    })
            })
            .ok_or_else(|| {
                Error::config(format!(
                    "[arm.variation] no free spot for distractor {k} after 5000 tries; ask for fewer"
                ))
            })?;
        taken.push(xy);
        let [r, g, b] =
            hsv(rng.unit(), rng.range(0.3, 0.9), rng.range(0.4, 1.0)).map(|u| f64::from(u) / 255.0);
        let geom = if rng.chance(0.5) {
            let radius = rng.range(0.009, 0.015);
            let half = rng.range(0.008, 0.02);
            format!("type=\"cylinder\" size=\"{radius:.4} {half:.4}\" pos=\"0 0 {half:.4}\"")
        } else {
            let radius = rng.range(0.01, 0.016);
            format!("type=\"sphere\" size=\"{radius:.4}\" pos=\"0 0 {radius:.4}\"")
        };
        xml.push_str(&format!(
            "    <body name=\"distractor_{k}\" pos=\"{x:.5} {y:.5} 0\"><geom name=\"distractor_{k}\" {geom} rgba=\"{r:.3} {g:.3} {b:.3} 1\" contype=\"1\" conaffinity=\"1\"/></body>\n",
            x = xy[0],
            y = xy[1],
        ));
    }
    Ok(xml)
}

/// The table's colour, the lights and the cameras' poses, on the compiled model.
pub fn apply(cfg: &VariationConfig, model: &mut MjModel, rng: &mut SeededRng) {
    if cfg.table_rgb > 0.0
        && let Some(id) = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "mat_table")
    {
        let rgba = &mut model.mat_rgba_mut()[id];
        for c in rgba.iter_mut().take(3) {
            *c = (f64::from(*c) + rng.range(-cfg.table_rgb, cfg.table_rgb)).clamp(0.0, 1.0) as f32;
        }
    }
    if cfg.light > 0.0 {
        let n = model.light_diffuse().len();
        for i in 0..n {
            let f = rng.range(1.0 - cfg.light, 1.0 + cfg.light) as f32;
            for c in model.light_diffuse_mut()[i].iter_mut() {
                *c *= f;
            }
            for c in model.light_ambient_mut()[i].iter_mut() {
                *c *= f;
            }
        }
    }
    if cfg.camera_m > 0.0 || cfg.camera_deg > 0.0 {
        let n = model.cam_pos().len();
        for i in 0..n {
            for c in model.cam_pos_mut()[i].iter_mut() {
                *c += rng.range(-cfg.camera_m, cfg.camera_m);
            }
            // A small rotation about a random axis, composed onto the camera's orientation.
            let axis = nalgebra::Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            let angle = rng.range(-cfg.camera_deg, cfg.camera_deg).to_radians();
            let [w, x, y, z] = model.cam_quat()[i];
            let q =
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let turn = nalgebra::Unit::try_new(axis, 1e-9)
                .map(|a| nalgebra::UnitQuaternion::from_axis_angle(&a, angle))
                .unwrap_or_else(nalgebra::UnitQuaternion::identity);
            let out = turn * q;
            model.cam_quat_mut()[i] = [out.w, out.i, out.j, out.k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_pose_is_the_rest_pose_unless_asked_and_then_near_it() {
        let rest = [1.9, -1.0, 1.2, 1.0, 0.0];
        let off = VariationConfig::default();
        assert_eq!(start_pose(&off, &rest, 7), rest);
        let on = VariationConfig {
            start_pose_deg: 10.0,
            ..VariationConfig::default()
        };
        let a = start_pose(&on, &rest, 7);
        assert_eq!(a, start_pose(&on, &rest, 7), "the same seed, the same pose");
        assert_ne!(a, start_pose(&on, &rest, 8), "another seed, another pose");
        assert_ne!(a, rest);
        for (q, r) in a.iter().zip(&rest) {
            assert!((q - r).abs() <= 10f64.to_radians(), "{q} from {r}");
        }
        let bad = VariationConfig {
            start_pose_deg: 45.0,
            ..VariationConfig::default()
        };
        let e = bad.check("x.toml").unwrap_err().to_string();
        assert!(e.contains("start_pose_deg"), "{e}");
    }
}
