//! `[grounder] kind = "colour-cubes"`: finds cubes and zones by colour on the RGB frame.
//!
//! No model and no simulator ground truth: every pixel's chromaticity (`r/(r+g+b)`,
//! `g/(r+g+b)`) and brightness are compared with the colours in the config; matching pixels are
//! split into 4-connected blobs, small blobs are dropped and holes (the glyph printed on a cube)
//! are filled. It reads only the colour image — never `frame.segmentation` — so it works on a real
//! camera once the colours are measured there.

use std::collections::VecDeque;

use ace_core::{
    BackendInfo, BinaryMask, Candidate, Capability, Frame, GroundQuery, Grounder, ObjectRecord,
    PixelPoint, Result, TargetKind,
};
use async_trait::async_trait;
use serde::Deserialize;

/// One cube of the lab's colour-coded set.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CubeColour {
    /// Object id reported to task memory, e.g. `cube_2`.
    pub id: String,
    /// What the cube stands for (`value` attribute), e.g. `"2"`.
    pub value: String,
    /// Its colour, RGB as the camera sees a lit face.
    pub colour: [u8; 3],
    /// A colour word people use for it ("green"), so "the green cube" grounds.
    #[serde(default)]
    pub name: Option<String>,
}

/// One zone of the workspace, by colour.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ZoneColour {
    /// Its name as the planner says it, e.g. `"left area"`.
    pub name: String,
    /// Its colour, RGB.
    pub colour: [u8; 3],
}

/// `[grounder] kind = "colour-cubes"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ColourCubesConfig {
    /// The cubes, by colour (`[[grounder.cubes]]`).
    pub cubes: Vec<CubeColour>,
    /// The zones, by colour (`[[grounder.zones]]`).
    #[serde(default)]
    pub zones: Vec<ZoneColour>,
    /// Largest chromaticity distance from a cube's colour that still matches it.
    #[serde(default = "default_tolerance")]
    pub tolerance: f32,
    /// Largest chromaticity distance for zones (flat, evenly lit patches: tighter).
    #[serde(default = "default_zone_tolerance")]
    pub zone_tolerance: f32,
    /// Brightness range, as a fraction of the reference colour's, that still matches (shaded
    /// side faces are darker).
    #[serde(default = "default_brightness")]
    pub brightness: [f32; 2],
    /// Blobs with fewer pixels are noise.
    #[serde(default = "default_min_pixels")]
    pub min_pixels: usize,
}

fn default_tolerance() -> f32 {
    0.035
}
fn default_zone_tolerance() -> f32 {
    0.02
}
fn default_brightness() -> [f32; 2] {
    [0.35, 1.3]
}
fn default_min_pixels() -> usize {
    12
}

impl ColourCubesConfig {
    /// Checks the values a factory cannot accept; errors are config errors naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.cubes.is_empty() {
            return Err(ace_core::Error::config(
                "[grounder] kind = \"colour-cubes\": key `cubes`: list at least one cube",
            ));
        }
        if !(self.tolerance > 0.0 && self.zone_tolerance > 0.0) {
            return Err(ace_core::Error::config(
                "[grounder] kind = \"colour-cubes\": `tolerance` and `zone_tolerance` must be positive",
            ));
        }
        if !(self.brightness[0] >= 0.0 && self.brightness[0] < self.brightness[1]) {
            return Err(ace_core::Error::config(
                "[grounder] kind = \"colour-cubes\": key `brightness`: expected [low, high] with 0 <= low < high",
            ));
        }
        Ok(())
    }
}

/// The colour-threshold grounder.
#[derive(Debug, Clone)]
pub struct ColourCubesGrounder {
    cfg: ColourCubesConfig,
}

/// A colour to look for: chromaticity and brightness of the reference.
#[derive(Debug, Clone, Copy)]
struct Reference {
    chroma: [f32; 2],
    brightness: f32,
}

impl Reference {
    fn of(rgb: [u8; 3]) -> Self {
        let (r, g, b) = (rgb[0] as f32, rgb[1] as f32, rgb[2] as f32);
        let sum = (r + g + b).max(1.0);
        Reference {
            chroma: [r / sum, g / sum],
            brightness: sum / 3.0,
        }
    }
}

/// One blob: its region and how close its pixels were to the reference on average (0 best).
struct Blob {
    mask: BinaryMask,
    mean_distance: f32,
}

impl ColourCubesGrounder {
    /// A grounder with a validated config.
    pub fn new(cfg: ColourCubesConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(ColourCubesGrounder { cfg })
    }

    /// The blobs of one colour, largest first.
    fn blobs(&self, frame: &Frame, colour: [u8; 3], tolerance: f32) -> Vec<Blob> {
        let (w, h) = frame.size();
        let reference = Reference::of(colour);
        let Ok(rgb) = frame.colour() else {
            return Vec::new();
        };
        let raw = rgb.as_raw();
        let n = (w * h) as usize;
        // Distance to the reference where a pixel matches, else NaN.
        let mut dist = vec![f32::NAN; n];
        for (i, px) in raw.chunks_exact(3).enumerate().take(n) {
            let p = Reference::of([px[0], px[1], px[2]]);
            let ratio = p.brightness / reference.brightness.max(1.0);
            if ratio < self.cfg.brightness[0] || ratio > self.cfg.brightness[1] {
                continue;
            }
            let d = ((p.chroma[0] - reference.chroma[0]).powi(2)
                + (p.chroma[1] - reference.chroma[1]).powi(2))
            .sqrt();
            if d <= tolerance {
                dist[i] = d;
            }
        }
        let mut label = vec![0u32; n];
        let mut out = Vec::new();
        let mut next = 0u32;
        for start in 0..n {
            if dist[start].is_nan() || label[start] != 0 {
                continue;
            }
            next += 1;
            let mut pixels = Vec::new();
            let mut queue = VecDeque::from([start]);
            label[start] = next;
            while let Some(i) = queue.pop_front() {
                pixels.push(i);
                let (x, y) = ((i as u32) % w, (i as u32) / w);
                let mut visit = |j: usize| {
                    if !dist[j].is_nan() && label[j] == 0 {
                        label[j] = next;
                        queue.push_back(j);
                    }
                };
                if x > 0 {
                    visit(i - 1);
                }
                if x + 1 < w {
                    visit(i + 1);
                }
                if y > 0 {
                    visit(i - w as usize);
                }
                if y + 1 < h {
                    visit(i + w as usize);
                }
            }
            if pixels.len() < self.cfg.min_pixels {
                continue;
            }
            let mean_distance = pixels.iter().map(|&i| dist[i]).sum::<f32>() / pixels.len() as f32;
            let id = next;
            let region = fill_holes(w, h, |x, y| label[(y * w + x) as usize] == id);
            out.push(Blob {
                mask: region,
                mean_distance,
            });
        }
        out.sort_by_key(|b| std::cmp::Reverse(b.mask.area()));
        out
    }

    /// The cubes a query means.
    fn cubes_for(&self, q: &GroundQuery) -> Vec<&CubeColour> {
        if let Some(id) = &q.object_id
            && let Some(c) = self.cfg.cubes.iter().find(|c| &c.id == id)
        {
            return vec![c];
        }
        let text = q.text.to_lowercase();
        let words: Vec<&str> = text
            .split(|c: char| !c.is_alphanumeric() && c != '_')
            .filter(|w| !w.is_empty())
            .collect();
        let named: Vec<&CubeColour> = self
            .cfg
            .cubes
            .iter()
            .filter(|c| {
                words.iter().any(|w| {
                    *w == c.id.to_lowercase()
                        || *w == c.value.to_lowercase()
                        || c.name.as_deref().is_some_and(|n| n.eq_ignore_ascii_case(w))
                })
            })
            .collect();
        if !named.is_empty() {
            return named;
        }
        // "a cube", "any cube", "the cubes": every cube it knows.
        if words
            .iter()
            .any(|w| matches!(*w, "cube" | "cubes" | "block" | "blocks"))
        {
            return self.cfg.cubes.iter().collect();
        }
        Vec::new()
    }

    fn zone_for(&self, text: &str) -> Option<&ZoneColour> {
        let norm = |s: &str| {
            s.to_lowercase()
                .replace('_', " ")
                .split_whitespace()
                .filter(|w| *w != "the")
                .collect::<Vec<_>>()
                .join(" ")
        };
        let t = norm(text);
        self.cfg
            .zones
            .iter()
            .find(|z| norm(&z.name) == t)
            .or_else(|| {
                // "the left side" → "left area": the first word decides.
                let first = t.split_whitespace().next()?;
                self.cfg
                    .zones
                    .iter()
                    .find(|z| norm(&z.name).split_whitespace().next() == Some(first))
            })
    }

    fn score(&self, blob: &Blob, largest: usize, tolerance: f32) -> f32 {
        let closeness = 1.0 - (blob.mean_distance / tolerance).clamp(0.0, 1.0);
        let size = blob.mask.area() as f32 / largest.max(1) as f32;
        (0.2 + 0.4 * closeness + 0.4 * size).clamp(0.0, 1.0)
    }
}

/// The region `inside` with every enclosed hole filled (what is not reachable from the border
/// without crossing the region).
fn fill_holes(w: u32, h: u32, inside: impl Fn(u32, u32) -> bool) -> BinaryMask {
    let n = (w * h) as usize;
    let mut outside = vec![false; n];
    let mut queue = VecDeque::new();
    for x in 0..w {
        for y in [0, h - 1] {
            queue.push_back((x, y));
        }
    }
    for y in 0..h {
        for x in [0, w - 1] {
            queue.push_back((x, y));
        }
    }
    while let Some((x, y)) = queue.pop_front() {
        let i = (y * w + x) as usize;
        if outside[i] || inside(x, y) {
            continue;
        }
        outside[i] = true;
        if x > 0 {
            queue.push_back((x - 1, y));
        }
        if x + 1 < w {
            queue.push_back((x + 1, y));
        }
        if y > 0 {
            queue.push_back((x, y - 1));
        }
        if y + 1 < h {
            queue.push_back((x, y + 1));
        }
    }
    BinaryMask::from_fn(w, h, |x, y| !outside[(y * w + x) as usize])
}

fn contains(mask: &BinaryMask, p: &PixelPoint) -> bool {
    let (w, h) = mask.size();
    let (x, y) = (p.x.round(), p.y.round());
    x >= 0.0 && y >= 0.0 && (x as u32) < w && (y as u32) < h && mask.get(x as u32, y as u32)
}

#[async_trait]
impl Grounder for ColourCubesGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "colour-cubes",
            "colour-threshold segmentation of the RGB frame (cubes and zones by colour)",
            [Capability::Survey, Capability::PointPrompts],
        )
    }

    async fn segment(&self, frame: &Frame, q: &GroundQuery) -> Result<Vec<Candidate>> {
        let mut out = Vec::new();
        match q.target {
            TargetKind::Zone => {
                let Some(z) = self.zone_for(&q.text) else {
                    return Ok(Vec::new());
                };
                let tol = self.cfg.zone_tolerance;
                let blobs = self.blobs(frame, z.colour, tol);
                // A zone is one patch: the largest blob (cubes on it are filled in as holes).
                if let Some(b) = blobs.into_iter().next() {
                    let score = 1.0 - 0.5 * (b.mean_distance / tol).clamp(0.0, 1.0);
                    out.push(Candidate::new(b.mask, score, z.name.clone()));
                }
            }
            TargetKind::Object => {
                for cube in self.cubes_for(q) {
                    let blobs = self.blobs(frame, cube.colour, self.cfg.tolerance);
                    let largest = blobs.first().map(|b| b.mask.area()).unwrap_or(0);
                    for b in blobs {
                        let score = self.score(&b, largest, self.cfg.tolerance);
                        out.push(
                            Candidate::new(b.mask, score, format!("{} cube", cube.value))
                                .with_object_id(cube.id.clone()),
                        );
                    }
                }
            }
            // A kind of target a newer ace-core may add: nothing this grounder can find.
            _ => {}
        }
        // A click on a candidate puts it first.
        if let Some(p) = q.points.first() {
            for c in &mut out {
                if contains(&c.mask, p) {
                    c.score = 1.0;
                }
            }
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        Ok(out)
    }

    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        let mut out = Vec::new();
        for c in &self.cfg.cubes {
            let Some(b) = self
                .blobs(frame, c.colour, self.cfg.tolerance)
                .into_iter()
                .next()
            else {
                continue; // not on the table (or hidden): not in this scene
            };
            let mut attributes = std::collections::BTreeMap::new();
            attributes.insert("value".to_string(), c.value.clone());
            attributes.insert("kind".to_string(), "digit".to_string());
            let mut aliases = vec![format!("the {}", c.value)];
            if let Some(n) = &c.name {
                attributes.insert("colour".to_string(), n.clone());
                aliases.push(format!("the {n} cube"));
            }
            out.push(ObjectRecord {
                id: c.id.clone(),
                name: format!("{} cube", c.value),
                aliases,
                attributes,
                position: b.mask.centroid(),
                last_mask: Some(b.mask),
                ..Default::default()
            });
        }
        for z in &self.cfg.zones {
            out.push(ObjectRecord {
                id: z.name.replace(' ', "_"),
                name: z.name.clone(),
                attributes: [("kind".to_string(), "zone".to_string())].into(),
                ..Default::default()
            });
        }
        Ok(out)
    }
}
