//! Scene assembly: the base scene file (arm include, table, zones, cameras) plus the number and
//! operator cubes of one episode, placed by a seeded layout generator, with generated textures.

use std::path::{Path, PathBuf};

use ace_core::{Error, Result};
use serde::Deserialize;

use crate::rng::SeededRng;

/// Side of a cube, metres.
pub const CUBE_SIZE: f64 = 0.025;

/// One cube the catalogue can place.
#[derive(Debug, Clone, PartialEq)]
pub struct CubeSpec {
    /// Body and geom name, e.g. `cube_7`, `cube_plus`.
    pub id: String,
    /// What is printed on it: `7`, `+`, `-`, `×`, `=`.
    pub symbol: String,
    /// `digit` or `operator`.
    pub kind: &'static str,
    /// Face colour.
    pub colour: [u8; 3],
}

/// Every cube the scene knows: digits 0–9 and + − × =.
pub fn catalogue() -> Vec<CubeSpec> {
    let digit_colours: [[u8; 3]; 10] = [
        [240, 240, 232],
        [242, 110, 110],
        [120, 205, 120],
        [120, 140, 242],
        [242, 216, 80],
        [228, 130, 228],
        [110, 216, 216],
        [255, 160, 70],
        [190, 170, 140],
        [170, 200, 90],
    ];
    let mut v: Vec<CubeSpec> = (0..10)
        .map(|d| CubeSpec {
            id: format!("cube_{d}"),
            symbol: d.to_string(),
            kind: "digit",
            colour: digit_colours[d],
        })
        .collect();
    for (id, symbol) in [
        ("plus", "+"),
        ("minus", "-"),
        ("times", "×"),
        ("equals", "="),
    ] {
        v.push(CubeSpec {
            id: format!("cube_{id}"),
            symbol: symbol.into(),
            kind: "operator",
            colour: [200, 200, 210],
        });
    }
    v
}

/// `[arm] layout`: which cubes an episode has and where they may lie.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LayoutConfig {
    /// Symbols of the cubes to place (`"0"`…`"9"`, `"+"`, `"-"`, `"×"`, `"="`); empty = all
    /// fourteen (which only fit with a smaller `min_spacing`). Default: 1–6, + and −.
    pub cubes: Vec<String>,
    /// Place only this many of them, chosen by the seed (0 = all listed).
    pub count: usize,
    /// Nearest and farthest cube centre from the shoulder axis, metres (reachable top-down).
    pub radius: [f64; 2],
    /// Largest azimuth from straight ahead, degrees.
    pub max_azimuth_deg: f64,
    /// Least distance between cube centres, metres.
    pub min_spacing: f64,
    /// Keep cubes out of the zones (assembly strip, left and right areas).
    pub avoid_zones: bool,
    /// Explicit start poses (`[[arm.layout.place]]`); when given they are the layout, every
    /// episode alike, and `cubes` / `count` must be left at their defaults. Each is checked like
    /// a drawn spot (reach, zones, spacing), so an impossible scene fails before anything moves.
    pub place: Vec<CubePlacement>,
}

/// One explicit start pose of `[[arm.layout.place]]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CubePlacement {
    /// Which cube: its symbol (`"7"`, `"+"`) or id (`"cube_7"`).
    pub cube: String,
    /// Centre x, y on the table, metres (world frame; the shoulder axis is at x = 0.0388).
    pub xy: [f64; 2],
    /// Rotation about z, degrees (default 0).
    #[serde(default)]
    pub yaw_deg: f64,
}

impl Default for LayoutConfig {
    fn default() -> Self {
        LayoutConfig {
            cubes: ["1", "2", "3", "4", "5", "6", "+", "-"]
                .map(String::from)
                .to_vec(),
            count: 0,
            radius: [0.12, 0.25],
            max_azimuth_deg: 75.0,
            min_spacing: 0.042,
            avoid_zones: true,
            place: Vec::new(),
        }
    }
}

/// A placed cube.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedCube {
    /// Which cube.
    pub spec: CubeSpec,
    /// Centre x, y on the table (z = half the size).
    pub xy: [f64; 2],
    /// Rotation about z, radians.
    pub yaw: f64,
}

/// Zones cubes must not start in: (centre x, centre y, half x, half y) plus a margin. The
/// areas sit inside the top-down reach (≤ 0.25 m from the shoulder) corner to corner.
const KEEP_OUT: [(f64, f64, f64, f64); 3] = [
    (0.22, 0.0, 0.025, 0.115),
    (0.14, 0.14, 0.07, 0.05),
    (0.14, -0.14, 0.07, 0.05),
];

const SHOULDER_X: f64 = 0.0388;

/// Height above a cube of the approach point a reachable layout spot needs (`mask-ik`'s default
/// approach height), metres.
const APPROACH_M: f64 = 0.06;

/// A layout spot is reachable when the top-down grasp and its approach miss by no more than
/// this (a quarter of `mask-ik`'s 20 mm refusal limit), metres.
const MAX_REACH_ERROR_M: f64 = 0.005;

/// The catalogue's cube named by a symbol or id, or an error naming the key and what is known.
fn find_cube(name: &str, key: &str) -> Result<CubeSpec> {
    let all = catalogue();
    all.iter()
        .find(|c| c.symbol == name || c.id == name || c.id == format!("cube_{name}"))
        .cloned()
        .ok_or_else(|| {
            Error::config(format!(
                "[arm] {key}: unknown cube `{name}`; known: {}",
                all.iter()
                    .map(|c| c.symbol.clone())
                    .collect::<Vec<_>>()
                    .join(" ")
            ))
        })
}

// Clear of the zones by a cube's width (was ¾ of one): the open jaws reach past a cube placed
// in a zone and knocked cubes waiting next to it. The full jaw span (35 mm) leaves no room for
// seven cubes in the reachable annulus.
const ZONE_MARGIN_M: f64 = CUBE_SIZE;

/// Why a start spot cannot be used, or `None` when it can: inside (or too near) a zone, too
/// near a cube already placed, or where the arm cannot pick it top-down with margin to the
/// policy's limit (the wrist roll the yaw asks for hardly changes the reach).
fn spot_fault(cfg: &LayoutConfig, xy: [f64; 2], placed: &[PlacedCube]) -> Option<String> {
    spot_fault_among(cfg, xy, placed.iter().map(|p| (p.xy, p.spec.id.as_str())))
}

/// [`spot_fault`] among objects given by centre and name.
fn spot_fault_among<'a>(
    cfg: &LayoutConfig,
    xy: [f64; 2],
    mut others: impl Iterator<Item = ([f64; 2], &'a str)>,
) -> Option<String> {
    if !clear_of_zones(cfg, xy) {
        return Some(format!(
            "inside a zone or within {ZONE_MARGIN_M} m of one (avoid_zones = true)"
        ));
    }
    if let Some((_, id)) = others
        .find(|(p, _)| ((p[0] - xy[0]).powi(2) + (p[1] - xy[1]).powi(2)).sqrt() < cfg.min_spacing)
    {
        return Some(format!(
            "closer than min_spacing ({} m) to {id}",
            cfg.min_spacing
        ));
    }
    let centre = nalgebra::Point3::new(xy[0], xy[1], CUBE_SIZE / 2.0);
    let miss = crate::kinematics::top_down_reach_error(centre, 0.0, APPROACH_M);
    if miss > MAX_REACH_ERROR_M {
        let r = ((xy[0] - SHOULDER_X).powi(2) + xy[1].powi(2)).sqrt();
        return Some(format!(
            "out of the arm's top-down reach ({r:.3} m from the shoulder axis; the grasp misses by {:.0} mm, at most {:.0} mm allowed)",
            miss * 1000.0,
            MAX_REACH_ERROR_M * 1000.0
        ));
    }
    None
}

/// Whether a spot keeps the layout's distance from the zones (always, with `avoid_zones` off).
pub(crate) fn clear_of_zones(cfg: &LayoutConfig, xy: [f64; 2]) -> bool {
    !cfg.avoid_zones
        || !KEEP_OUT.iter().any(|&(cx, cy, hx, hy)| {
            (xy[0] - cx).abs() < hx + ZONE_MARGIN_M && (xy[1] - cy).abs() < hy + ZONE_MARGIN_M
        })
}

/// A spot drawn uniformly in area over the layout's annulus sector around the shoulder.
pub(crate) fn random_spot(cfg: &LayoutConfig, rng: &mut SeededRng) -> [f64; 2] {
    let r2 = rng.range(cfg.radius[0].powi(2), cfg.radius[1].powi(2));
    let r = r2.sqrt();
    let az = rng
        .range(-cfg.max_azimuth_deg, cfg.max_azimuth_deg)
        .to_radians();
    [SHOULDER_X + r * az.cos(), r * az.sin()]
}

/// The explicit layout of `[[arm.layout.place]]`, every spot checked.
fn explicit_layout(cfg: &LayoutConfig) -> Result<Vec<PlacedCube>> {
    let defaults = LayoutConfig::default();
    if cfg.cubes != defaults.cubes || cfg.count != 0 {
        return Err(Error::config(
            "[arm] layout: `place` lists the cubes itself; leave `cubes` and `count` out when it is given",
        ));
    }
    let mut placed: Vec<PlacedCube> = Vec::new();
    for (i, p) in cfg.place.iter().enumerate() {
        let key = format!("layout.place[{i}]");
        let spec = find_cube(&p.cube, &format!("{key}.cube"))?;
        if placed.iter().any(|q| q.spec.id == spec.id) {
            return Err(Error::config(format!(
                "[arm] {key}: cube `{}` is placed twice (the scene has one of each)",
                p.cube
            )));
        }
        if !(p.xy.iter().all(|v| v.is_finite()) && p.yaw_deg.is_finite()) {
            return Err(Error::config(format!(
                "[arm] {key}: expected finite xy metres and yaw_deg, found {:?} and {}",
                p.xy, p.yaw_deg
            )));
        }
        if let Some(why) = spot_fault(cfg, p.xy, &placed) {
            return Err(Error::config(format!(
                "[arm] {key}: cube `{}` at [{:.3}, {:.3}] is {why}",
                p.cube, p.xy[0], p.xy[1]
            )));
        }
        placed.push(PlacedCube {
            spec,
            xy: p.xy,
            yaw: p.yaw_deg.to_radians(),
        });
    }
    Ok(placed)
}

/// Places the episode's cubes: no overlaps, all reachable, seeded — or the explicit
/// `place` list, checked the same way.
pub fn layout(cfg: &LayoutConfig, seed: u64) -> Result<Vec<PlacedCube>> {
    if !cfg.place.is_empty() {
        return explicit_layout(cfg);
    }
    let mut chosen: Vec<CubeSpec> = if cfg.cubes.is_empty() {
        catalogue()
    } else {
        cfg.cubes
            .iter()
            .map(|s| find_cube(s, "layout.cubes"))
            .collect::<Result<_>>()?
    };
    let mut rng = SeededRng::new(seed);
    if cfg.count > 0 && cfg.count < chosen.len() {
        rng.shuffle(&mut chosen);
        chosen.truncate(cfg.count);
    }
    let mut placed: Vec<PlacedCube> = Vec::new();
    for spec in chosen {
        let mut ok = None;
        for _ in 0..5000 {
            let xy = random_spot(cfg, &mut rng);
            if spot_fault(cfg, xy, &placed).is_none() {
                ok = Some(xy);
                break;
            }
        }
        let xy = ok.ok_or_else(|| {
            Error::config(format!(
                "[arm] layout: no free spot within the arm's reach for {} after 5000 tries; place fewer cubes, lower min_spacing or narrow radius / max_azimuth_deg",
                spec.id
            ))
        })?;
        // Yaw within ±30°: the gripper aligns its roll to the nearest face anyway.
        let yaw = rng.range(-0.5, 0.5);
        placed.push(PlacedCube { spec, xy, yaw });
    }
    Ok(placed)
}

/// A free spot for an object among `others` (centres on the table, with names), drawn like a
/// layout's and held to the same rules (reach, zones, `min_spacing`): a random place target for
/// generic pick-and-place demonstrations. `None` when 5000 draws find none.
pub fn free_spot(
    cfg: &LayoutConfig,
    others: &[([f64; 2], String)],
    rng: &mut SeededRng,
) -> Option<[f64; 2]> {
    (0..5000).map(|_| random_spot(cfg, rng)).find(|xy| {
        spot_fault_among(cfg, *xy, others.iter().map(|(p, id)| (*p, id.as_str()))).is_none()
    })
}

/// Reads a scene file and inlines its `<include file=…/>` elements (one level, relative to it).
fn read_with_includes(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        Error::config(format!("cannot read scene file {}", path.display())).with_source(e)
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut out = String::with_capacity(text.len() * 2);
    let mut rest = text.as_str();
    while let Some(i) = rest.find("<include") {
        out.push_str(&rest[..i]);
        let end = rest[i..]
            .find("/>")
            .ok_or_else(|| Error::config(format!("{}: unterminated <include>", path.display())))?;
        let tag = &rest[i..i + end + 2];
        let file = tag
            .split("file=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .ok_or_else(|| Error::config(format!("{}: <include> without file=", path.display())))?;
        let inc_path = dir.join(file);
        let inc = std::fs::read_to_string(&inc_path).map_err(|e| {
            Error::config(format!(
                "{}: cannot read included file {}",
                path.display(),
                inc_path.display()
            ))
            .with_source(e)
        })?;
        out.push_str(&strip_root(&inc));
        rest = &rest[i + end + 2..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The children of an MJCF file's `<mujoco>` root (what MuJoCo's include inserts).
fn strip_root(xml: &str) -> String {
    let start = xml
        .find("<mujoco")
        .and_then(|i| xml[i..].find('>').map(|j| i + j + 1));
    let end = xml.rfind("</mujoco>");
    match (start, end) {
        (Some(s), Some(e)) if s < e => xml[s..e].to_string(),
        _ => xml.to_string(),
    }
}

/// The assembled scene: MJCF text plus the directory holding its generated textures.
#[derive(Debug)]
pub struct AssembledScene {
    /// The MJCF, ready for `MjModel::from_xml_string`.
    pub xml: String,
    /// The cubes in it.
    pub cubes: Vec<PlacedCube>,
    // Owns the generated textures for as long as the model may reload them.
    _textures: tempfile::TempDir,
}

/// Builds the episode's MJCF from the base scene and a layout; `extra_bodies` (MJCF `<body>`
/// elements, e.g. [`super::variation::distractors`]) go in after the cubes.
pub fn assemble(
    scene: &Path,
    cubes: Vec<PlacedCube>,
    extra_bodies: &str,
    board: Option<&super::config::BoardPlacement>,
) -> Result<AssembledScene> {
    let mut xml = read_with_includes(scene)?;
    let textures = tempfile::Builder::new()
        .prefix("ace-cube-textures-")
        .tempdir()
        .map_err(|e| Error::backend("cannot create a texture directory").with_source(e))?;
    let mut assets = String::new();
    let mut bodies = String::new();
    for c in &cubes {
        let img = super::font::face(&c.spec.symbol, c.spec.colour, 64)
            .ok_or_else(|| Error::unexpected(format!("no glyph for {}", c.spec.symbol)))?;
        let file: PathBuf = textures.path().join(format!("{}.png", c.spec.id));
        img.save(&file).map_err(|e| {
            Error::backend(format!("cannot write {}", file.display())).with_source(e)
        })?;
        let f = file.display();
        assets.push_str(&format!(
            "    <texture name=\"tex_{id}\" type=\"cube\" fileright=\"{f}\" fileleft=\"{f}\" fileup=\"{f}\" filedown=\"{f}\" filefront=\"{f}\" fileback=\"{f}\"/>\n    <material name=\"mat_{id}\" texture=\"tex_{id}\" rgba=\"1 1 1 1\" specular=\"0.1\"/>\n",
            id = c.spec.id
        ));
        let half = CUBE_SIZE / 2.0;
        let (s, co) = ((c.yaw / 2.0).sin(), (c.yaw / 2.0).cos());
        bodies.push_str(&format!(
            "    <body name=\"{id}\" pos=\"{x:.5} {y:.5} {z:.5}\" quat=\"{co:.6} 0 0 {s:.6}\"><freejoint name=\"{id}_joint\"/><geom name=\"{id}\" type=\"box\" size=\"{half} {half} {half}\" mass=\"0.02\" condim=\"4\" friction=\"1.5 0.005 0.0001\" material=\"mat_{id}\"/></body>\n",
            id = c.spec.id,
            x = c.xy[0],
            y = c.xy[1],
            z = half,
        ));
    }
    if let Some(b) = board {
        let (a, body) = board_mjcf(b);
        assets.push_str(&a);
        bodies.push_str(&body);
    }
    insert_before_last(&mut xml, "</asset>", &assets, scene)?;
    bodies.push_str(extra_bodies);
    insert_before_last(&mut xml, "</worldbody>", &bodies, scene)?;
    Ok(AssembledScene {
        xml,
        cubes,
        _textures: textures,
    })
}

/// The MJCF of a calibration board: a 2 mm plate whose top face shows the print. MuJoCo
/// stretches a 2-D texture over each face of a box, image rows running towards -y.
fn board_mjcf(b: &super::config::BoardPlacement) -> (String, String) {
    let [w, h] = b.size_m;
    let [x, y, z] = b.pos;
    // The scenes compile angles in radians.
    let [ex, ey, ez] = b.euler_deg.map(f64::to_radians);
    (
        format!(
            "    <texture name=\"tex_board\" type=\"2d\" file=\"{}\"/>\n    <material name=\"mat_board\" texture=\"tex_board\" rgba=\"1 1 1 1\" specular=\"0\" shininess=\"0\"/>\n",
            b.image.display()
        ),
        format!(
            "    <body name=\"calibration_board\" pos=\"{x} {y} {z}\" euler=\"{ex} {ey} {ez}\"><geom name=\"calibration_board\" type=\"box\" size=\"{} {} 0.001\" material=\"mat_board\" contype=\"0\" conaffinity=\"0\"/></body>\n",
            w / 2.0,
            h / 2.0
        ),
    )
}

fn insert_before_last(xml: &mut String, tag: &str, what: &str, scene: &Path) -> Result<()> {
    let i = xml.rfind(tag).ok_or_else(|| {
        Error::config(format!(
            "{}: the scene needs a {tag} element",
            scene.display()
        ))
    })?;
    xml.insert_str(i, what);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_seeded_spaced_and_reachable() {
        let cfg = LayoutConfig::default();
        let a = layout(&cfg, 3).unwrap();
        let b = layout(&cfg, 3).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 8);
        for (i, p) in a.iter().enumerate() {
            let r = ((p.xy[0] - SHOULDER_X).powi(2) + p.xy[1].powi(2)).sqrt();
            assert!((0.12..=0.25).contains(&r), "{} at r {r}", p.spec.id);
            for q in &a[i + 1..] {
                let d = ((p.xy[0] - q.xy[0]).powi(2) + (p.xy[1] - q.xy[1]).powi(2)).sqrt();
                assert!(d >= cfg.min_spacing, "{} and {} {d}", p.spec.id, q.spec.id);
            }
        }
        assert_ne!(layout(&cfg, 4).unwrap(), a);
        // Every cube of every layout is where the arm reaches it top-down: 200 seeds of the
        // bench's draw (5 digits of 0–9 plus two operators).
        let bench = LayoutConfig {
            cubes: ["0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "+", "-"]
                .map(String::from)
                .to_vec(),
            count: 7,
            ..cfg.clone()
        };
        for seed in 0..200 {
            for p in layout(&bench, seed).unwrap() {
                let c = nalgebra::Point3::new(p.xy[0], p.xy[1], CUBE_SIZE / 2.0);
                let e = crate::kinematics::top_down_reach_error(c, p.yaw, APPROACH_M);
                assert!(
                    e <= 0.01,
                    "seed {seed}: {} at {:?} misses by {e}",
                    p.spec.id,
                    p.xy
                );
            }
        }
        let sub = LayoutConfig {
            cubes: vec!["3".into(), "+".into(), "4".into()],
            ..cfg.clone()
        };
        assert_eq!(layout(&sub, 1).unwrap().len(), 3);
        let bad = LayoutConfig {
            cubes: vec!["12".into()],
            ..cfg
        };
        assert!(
            layout(&bad, 1)
                .unwrap_err()
                .to_string()
                .contains("unknown cube `12`")
        );
    }
}

#[cfg(test)]
mod explicit {
    use super::*;

    fn with(place: &[(&str, [f64; 2])]) -> LayoutConfig {
        LayoutConfig {
            place: place
                .iter()
                .map(|&(cube, xy)| CubePlacement {
                    cube: cube.into(),
                    xy,
                    yaw_deg: 10.0,
                })
                .collect(),
            ..LayoutConfig::default()
        }
    }

    #[test]
    fn explicit_places_are_the_layout_for_every_seed() {
        let cfg = with(&[("3", [0.168, 0.016]), ("+", [0.151, -0.045])]);
        let a = layout(&cfg, 1).unwrap();
        assert_eq!(a, layout(&cfg, 99).unwrap());
        assert_eq!(a.len(), 2);
        assert_eq!(a[0].spec.id, "cube_3");
        assert_eq!(a[1].xy, [0.151, -0.045]);
        assert!((a[1].yaw - 10f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn impossible_explicit_places_are_refused_with_the_reason() {
        let err = |place: &[(&str, [f64; 2])]| layout(&with(place), 0).unwrap_err().to_string();
        // The case: a pick at y = −0.244, out of reach.
        let e = err(&[("7", [0.1, -0.30])]);
        assert!(e.contains("layout.place[0]") && e.contains("reach"), "{e}");
        let e = err(&[("7", [0.168, 0.016]), ("8", [0.16, 0.035])]);
        assert!(
            e.contains("layout.place[1]") && e.contains("min_spacing") && e.contains("cube_7"),
            "{e}"
        );
        let e = err(&[("7", [0.22, 0.0])]);
        assert!(e.contains("zone"), "{e}");
        let e = err(&[("7", [0.168, 0.016]), ("cube_7", [0.151, -0.045])]);
        assert!(e.contains("twice"), "{e}");
        let e = err(&[("12", [0.168, 0.016])]);
        assert!(
            e.contains("layout.place[0].cube") && e.contains("unknown cube"),
            "{e}"
        );
        let mut both = with(&[("7", [0.168, 0.016])]);
        both.count = 3;
        assert!(
            layout(&both, 0)
                .unwrap_err()
                .to_string()
                .contains("leave `cubes`")
        );
    }
}

impl AssembledScene {
    /// Writes the MJCF to `dir/scene.xml` with copies of its generated textures beside it, so
    /// another program (e.g. MuJoCo's Python bindings) can load the very model the world runs.
    pub fn export(&self, dir: &Path) -> Result<PathBuf> {
        let io = |what: &str, p: &Path, e: std::io::Error| {
            Error::backend(format!("cannot {what} {}", p.display())).with_source(e)
        };
        std::fs::create_dir_all(dir).map_err(|e| io("create", dir, e))?;
        let from = self._textures.path();
        for entry in std::fs::read_dir(from).map_err(|e| io("read", from, e))? {
            let entry = entry.map_err(|e| io("read", from, e))?;
            let to = dir.join(entry.file_name());
            std::fs::copy(entry.path(), &to).map_err(|e| io("write", &to, e))?;
        }
        let xml = self
            .xml
            .replace(&from.display().to_string(), &dir.display().to_string());
        let file = dir.join("scene.xml");
        std::fs::write(&file, xml).map_err(|e| io("write", &file, e))?;
        Ok(file)
    }
}

/// The episode's scene for `seed` as the world builds it: the layout, the variation's colours
/// and distractors, assembled into one MJCF. Also returns the variation's random stream, which
/// [`super::variation::apply`] goes on with once the model is loaded (what it changes lives in
/// the model, not in the MJCF).
pub fn episode(
    config: &super::config::MujocoArmConfig,
    path: &Path,
    seed: u64,
) -> Result<(AssembledScene, SeededRng)> {
    let mut cubes = layout(&config.layout, seed)?;
    let mut looks = super::variation::rng(seed);
    super::variation::recolour(&config.variation, &mut cubes, &mut looks);
    let extra =
        super::variation::distractors(&config.variation, &config.layout, &cubes, &mut looks)?;
    let scene = assemble(path, cubes, &extra, config.board.as_ref())?;
    Ok((scene, looks))
}

#[cfg(test)]
mod zone_reach {
    use super::*;

    /// Everywhere the tasks may place a cube — every zone, 5 mm in from its edges (placement
    /// aims further in), at any yaw — is where the arm reaches top-down: the same bound as
    /// for the cubes of a layout.
    #[test]
    fn every_zone_is_reachable_everywhere() {
        const INSET: f64 = 0.005;
        for &(cx, cy, hx, hy) in &KEEP_OUT {
            let n = 8;
            for i in 0..=n {
                for j in 0..=n {
                    let x = cx - hx + INSET + 2.0 * (hx - INSET) * i as f64 / n as f64;
                    let y = cy - hy + INSET + 2.0 * (hy - INSET) * j as f64 / n as f64;
                    for yaw in [-0.6f64, -0.3, 0.0, 0.3, 0.6] {
                        let c = nalgebra::Point3::new(x, y, CUBE_SIZE / 2.0);
                        let e = crate::kinematics::top_down_reach_error(c, yaw, APPROACH_M);
                        assert!(
                            e <= 0.01,
                            "zone at ({cx}, {cy}): ({x:.3}, {y:.3}) yaw {yaw} misses by {e}"
                        );
                    }
                }
            }
        }
    }
}
