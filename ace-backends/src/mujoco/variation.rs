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
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct VariationConfig {
    /// Give every cube a random face colour (light enough for its dark symbol) instead of the
    /// catalogue's, so a cube's colour says nothing about its symbol.
    pub cube_colours: bool,
    /// With `cube_colours`: the range the faces' saturation is drawn from (HSV, 0..1).
    /// Moving it and `cube_value` away from the defaults makes colours a policy never saw in
    /// demonstrations recorded with the defaults (the paper's unseen-colour ablation, #19).
    pub cube_saturation: Range,
    /// With `cube_colours`: the range the faces' brightness is drawn from (HSV value, 0..1).
    pub cube_value: Range,
    /// Shift each channel of the table's colour by up to ± this (0..1 scale).
    pub table_rgb: f64,
    /// Shift each channel of the table's colour by at least this (up to `table_rgb`, either
    /// sign): `table_rgb_min = 0.25, table_rgb = 0.45` gives tables that no demonstration
    /// recorded with `table_rgb ≤ 0.25` had.
    pub table_rgb_min: f64,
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
            ("table_rgb_min", self.table_rgb_min, 1.0),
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
        if self.table_rgb_min > self.table_rgb {
            return Err(Error::config(format!(
                "{source}: [arm.variation] `table_rgb_min` ({}) must be at most `table_rgb` ({})",
                self.table_rgb_min, self.table_rgb
            )));
        }
        self.cube_saturation.check(source, "cube_saturation")?;
        self.cube_value.check(source, "cube_value")?;
        if self.distractors > 8 {
            return Err(Error::config(format!(
                "{source}: [arm.variation] `distractors` must be at most 8 (found {})",
                self.distractors
            )));
        }
        Ok(())
    }
}

/// `[lo, hi]`, within 0..1.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(transparent)]
pub struct Range(pub [f64; 2]);

impl Range {
    fn check(&self, source: &str, key: &str) -> Result<()> {
        let [lo, hi] = self.0;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 1.0) {
            return Err(Error::config(format!(
                "{source}: [arm.variation] `{key}` must be [lo, hi] with 0 <= lo <= hi <= 1 (found [{lo}, {hi}])"
            )));
        }
        Ok(())
    }
}

/// The faces' colours of the demonstrations recorded before the ranges were keys: light
/// (value ≥ 0.7) and pale to mid (saturation 0.15–0.7), so the dark symbol stays legible.
const DEFAULT_SATURATION: Range = Range([0.15, 0.7]);
const DEFAULT_VALUE: Range = Range([0.7, 1.0]);

impl Default for VariationConfig {
    fn default() -> Self {
        VariationConfig {
            cube_colours: false,
            cube_saturation: DEFAULT_SATURATION,
            cube_value: DEFAULT_VALUE,
            table_rgb: 0.0,
            table_rgb_min: 0.0,
            light: 0.0,
            camera_m: 0.0,
            camera_deg: 0.0,
            distractors: 0,
            start_pose_deg: 0.0,
        }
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
        let ([s0, s1], [v0, v1]) = (cfg.cube_saturation.0, cfg.cube_value.0);
        c.spec.colour = hsv(rng.unit(), rng.range(s0, s1), rng.range(v0, v1));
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

/// One channel's shift of the table's colour: one draw either way, so that the lights and the
/// cameras after it are drawn as without a minimum (a config that changes only the looks keeps
/// each seed's camera pose and light). Without a minimum, uniform in ± `table_rgb`, as before the
/// minimum was a key (the same seed gives the same table); with one, a magnitude in
/// [`table_rgb_min`, `table_rgb`] and either sign.
fn table_shift(cfg: &VariationConfig, rng: &mut SeededRng) -> f64 {
    if cfg.table_rgb_min == 0.0 {
        return rng.range(-cfg.table_rgb, cfg.table_rgb);
    }
    let u = rng.range(-1.0, 1.0);
    u.signum() * (cfg.table_rgb_min + u.abs() * (cfg.table_rgb - cfg.table_rgb_min))
}

/// The table's colour, the lights and the cameras' poses, on the compiled model.
pub fn apply(cfg: &VariationConfig, model: &mut MjModel, rng: &mut SeededRng) {
    if cfg.table_rgb > 0.0
        && let Some(id) = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, "mat_table")
    {
        let rgba = &mut model.mat_rgba_mut()[id];
        for c in rgba.iter_mut().take(3) {
            *c = (f64::from(*c) + table_shift(cfg, rng)).clamp(0.0, 1.0) as f32;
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

    fn shipped(file: &str) -> VariationConfig {
        let path = format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"));
        let table: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let cfg: VariationConfig = table["arm"]["variation"].clone().try_into().unwrap();
        cfg.check(&path).unwrap();
        cfg
    }

    #[test]
    fn the_unseen_looks_config_has_no_colour_or_table_of_the_demonstrations() {
        let demos = shipped("record-sim.toml");
        let unseen = shipped("record-sim-dp-unseen.toml");
        assert!(demos.cube_colours && unseen.cube_colours);
        let [dv0, _] = demos.cube_value.0;
        let [_, uv1] = unseen.cube_value.0;
        let [_, ds1] = demos.cube_saturation.0;
        let [us0, _] = unseen.cube_saturation.0;
        assert!(uv1 < dv0 && us0 > ds1, "{demos:?} vs {unseen:?}");
        assert!(
            unseen.table_rgb_min > demos.table_rgb,
            "{demos:?} vs {unseen:?}"
        );
        // The rest of the looks as in the demonstrations' evaluation config.
        let seen = shipped("record-sim-dp.toml");
        assert_eq!(
            (seen.light, seen.camera_m, seen.camera_deg, seen.distractors),
            (
                unseen.light,
                unseen.camera_m,
                unseen.camera_deg,
                unseen.distractors
            )
        );
    }

    #[test]
    fn held_out_colour_ranges_are_kept_and_checked() {
        let cfg = VariationConfig {
            cube_colours: true,
            cube_saturation: Range([0.8, 1.0]),
            cube_value: Range([0.35, 0.6]),
            table_rgb: 0.45,
            table_rgb_min: 0.25,
            ..VariationConfig::default()
        };
        cfg.check("x.toml").unwrap();
        let cube = PlacedCube {
            spec: crate::mujoco::scene::CubeSpec {
                id: "cube_7".into(),
                symbol: "7".into(),
                kind: "digit",
                colour: [255, 255, 255],
            },
            xy: [0.2, 0.0],
            yaw: 0.0,
        };
        let mut cubes = vec![cube; 200];
        let mut stream = rng(3);
        recolour(&cfg, &mut cubes, &mut stream);
        for c in &cubes {
            let [r, g, b] = c.spec.colour;
            let (max, min) = (r.max(g).max(b), r.min(g).min(b));
            let v = f64::from(max) / 255.0;
            let s = f64::from(max - min) / f64::from(max);
            assert!((0.35 - 0.01..=0.6 + 0.01).contains(&v), "value {v}");
            assert!((0.8 - 0.01..=1.0).contains(&s), "saturation {s}");
            let shift = table_shift(&cfg, &mut stream).abs();
            assert!((0.25..=0.45).contains(&shift), "table shift {shift}");
        }
        // Without a minimum the table takes one draw per channel, as before the key existed;
        // with one, one draw too, so the lights and cameras after it do not move.
        let plain = VariationConfig {
            table_rgb: 0.15,
            ..VariationConfig::default()
        };
        let (mut a, mut b, mut c) = (rng(9), rng(9), rng(9));
        assert_eq!(table_shift(&plain, &mut a), b.range(-0.15, 0.15));
        table_shift(&cfg, &mut c);
        let next = b.unit();
        assert_eq!(
            (a.unit(), c.unit()),
            (next, next),
            "the same stream afterwards"
        );
        let bad = VariationConfig {
            cube_value: Range([0.9, 0.2]),
            ..VariationConfig::default()
        };
        let e = bad.check("x.toml").unwrap_err().to_string();
        assert!(e.contains("cube_value") && e.contains("x.toml"), "{e}");
        let bad = VariationConfig {
            table_rgb: 0.1,
            table_rgb_min: 0.2,
            ..VariationConfig::default()
        };
        let e = bad.check("x.toml").unwrap_err().to_string();
        assert!(e.contains("table_rgb_min"), "{e}");
    }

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
