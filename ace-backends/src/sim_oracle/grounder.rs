//! `[grounder] kind = "sim-oracle"`: grounding from the simulator's segmentation and object
//! metadata, with seeded noise that stands in for a real segmenter's mistakes.

use std::sync::{Arc, Mutex};

use ace_core::{
    BackendInfo, BinaryMask, Candidate, Capability, Error, Frame, GroundQuery, Grounder,
    ObjectRecord, PixelPoint, Result, TargetKind,
};
use async_trait::async_trait;
use serde::Deserialize;

use crate::names::{canonical_zone, cube_value_and_aliases, symbols_in, zone_record};
use crate::rng::SeededRng;
use crate::sim::{SimTruth, SimWorld, TruthZone};

/// Segmenter-like noise, all off by default.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Probability that the best candidate is another object.
    pub wrong_object_rate: f64,
    /// Probability that nothing is found.
    pub miss_rate: f64,
    /// Largest shift of a mask, pixels (uniform in ±).
    pub shift_px: i32,
    /// Erosion of every mask, pixels.
    pub erode_px: u32,
    /// Probability that a zone's mask is shifted by `zone_shift_px` (a misplaced place target).
    pub zone_error_rate: f64,
    /// Shift of an erroneous zone mask, pixels.
    pub zone_shift_px: i32,
}

impl NoiseConfig {
    /// Whether any noise is configured.
    pub fn is_noisy(&self) -> bool {
        self.wrong_object_rate > 0.0
            || self.miss_rate > 0.0
            || self.shift_px > 0
            || self.erode_px > 0
            || self.zone_error_rate > 0.0
    }
}

/// `[grounder] kind = "sim-oracle"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimGrounderConfig {
    /// Segmenter-like noise.
    pub noise: NoiseConfig,
    /// Objects with fewer visible pixels are not reported.
    pub min_pixels: usize,
}

impl Default for SimGrounderConfig {
    fn default() -> Self {
        SimGrounderConfig {
            noise: NoiseConfig::default(),
            min_pixels: 6,
        }
    }
}

/// The oracle grounder.
pub struct SimOracleGrounder {
    world: Arc<dyn SimWorld>,
    cfg: SimGrounderConfig,
    rng: Mutex<SeededRng>,
}

impl std::fmt::Debug for SimOracleGrounder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimOracleGrounder")
            .field("cfg", &self.cfg)
            .finish()
    }
}

/// The segmentation id of an object id in a frame.
pub(crate) fn seg_id(frame: &Frame, object: &str) -> Option<u32> {
    frame
        .segmentation
        .as_ref()?
        .labels
        .iter()
        .find(|(_, n)| n.as_str() == object)
        .map(|(i, _)| *i)
}

/// The object's visible region in a frame (empty when hidden).
pub(crate) fn object_mask(frame: &Frame, object: &str) -> Option<BinaryMask> {
    let seg = frame.segmentation.as_ref()?;
    Some(seg.mask_of(seg_id(frame, object)?))
}

/// A zone's rectangle projected into a frame's image and filled (for checks and benches).
pub fn zone_region(world: &dyn SimWorld, frame: &Frame, z: &TruthZone) -> Option<BinaryMask> {
    zone_mask(world, frame, z)
}

/// A zone's rectangle projected into the image and filled.
pub(crate) fn zone_mask(world: &dyn SimWorld, frame: &Frame, z: &TruthZone) -> Option<BinaryMask> {
    let c = z.centre;
    let corners: Vec<PixelPoint> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|(sx, sy)| world.project(frame, [c[0] + sx * z.half[0], c[1] + sy * z.half[1], c[2]]))
        .collect::<Option<Vec<_>>>()?;
    let (w, h) = frame.size();
    let corners: [PixelPoint; 4] = corners.try_into().ok()?;
    Some(crate::quad::fill_convex_quad(w, h, &corners))
}

/// The objects a query means, by id, symbol or text.
pub(crate) fn matching_objects(truth: &SimTruth, q: &GroundQuery) -> Vec<String> {
    if let Some(id) = &q.object_id
        && truth.object(id).is_some()
    {
        return vec![id.clone()];
    }
    let text = q.text.to_lowercase();
    if let Some(o) = truth
        .objects
        .iter()
        .find(|o| text.split_whitespace().any(|w| w == o.id))
    {
        return vec![o.id.clone()];
    }
    let symbols = symbols_in(&text);
    truth
        .objects
        .iter()
        .filter(|o| symbols.contains(&o.symbol.as_str()))
        .map(|o| o.id.clone())
        .collect()
}

impl SimOracleGrounder {
    /// A grounder over a simulated world, seeded.
    pub fn new(world: Arc<dyn SimWorld>, cfg: SimGrounderConfig, seed: u64) -> Self {
        SimOracleGrounder {
            world,
            cfg,
            rng: Mutex::new(SeededRng::new(seed ^ 0x6772_6f75_6e64)),
        }
    }

    fn noisy(&self, mut m: BinaryMask) -> BinaryMask {
        let n = &self.cfg.noise;
        if n.erode_px > 0 {
            m = m.eroded(n.erode_px);
        }
        if n.shift_px > 0 {
            let mut rng = self.rng.lock().unwrap();
            let dx = rng
                .range(-(n.shift_px as f64), n.shift_px as f64 + 1.0)
                .floor() as i32;
            let dy = rng
                .range(-(n.shift_px as f64), n.shift_px as f64 + 1.0)
                .floor() as i32;
            m = m.translated(dx, dy);
        }
        m
    }
}

#[async_trait]
impl Grounder for SimOracleGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "sim-oracle",
            "simulator segmentation + object metadata, with configurable noise",
            [
                Capability::Survey,
                Capability::PointPrompts,
                Capability::GroundTruth,
            ],
        )
    }

    async fn segment(&self, frame: &Frame, q: &GroundQuery) -> Result<Vec<Candidate>> {
        if frame.segmentation.is_none() {
            return Err(Error::unsupported(
                "sim-oracle grounding needs the camera's segmentation ([camera] segmentation = true)",
            ));
        }
        let truth = self.world.truth().await?;
        match q.target {
            TargetKind::Zone => {
                let want = canonical_zone(&q.text);
                let Some(z) = truth.zones.iter().find(|z| canonical_zone(&z.name) == want) else {
                    return Ok(Vec::new());
                };
                let Some(mut m) = zone_mask(self.world.as_ref(), frame, z) else {
                    return Ok(Vec::new());
                };
                let n = &self.cfg.noise;
                if n.zone_error_rate > 0.0 && self.rng.lock().unwrap().chance(n.zone_error_rate) {
                    m = m.translated(n.zone_shift_px, n.zone_shift_px / 2);
                }
                Ok(vec![Candidate::new(m, 1.0, z.name.replace('_', " "))])
            }
            TargetKind::Object => {
                if self.cfg.noise.miss_rate > 0.0
                    && self.rng.lock().unwrap().chance(self.cfg.noise.miss_rate)
                {
                    return Ok(Vec::new());
                }
                let mut ids = matching_objects(&truth, q);
                // A click on an object means that object, whatever the text says.
                if let Some(p) = q.points.first()
                    && let Some(seg) = &frame.segmentation
                {
                    let at = seg.at(p.x.round() as u32, p.y.round() as u32);
                    if let Some(name) = seg.labels.get(&at)
                        && truth.object(name).is_some()
                    {
                        ids = vec![name.clone()];
                    }
                }
                let mut out = Vec::new();
                for id in ids {
                    let Some(mask) = object_mask(frame, &id) else {
                        continue;
                    };
                    if mask.area() < self.cfg.min_pixels {
                        continue;
                    }
                    out.push(Candidate::new(self.noisy(mask), 0.9, id.clone()).with_object_id(id));
                }
                let wrong = self.cfg.noise.wrong_object_rate;
                if !out.is_empty() && wrong > 0.0 && self.rng.lock().unwrap().chance(wrong) {
                    // A segmenter mistake: another visible object outranks the right one.
                    let others: Vec<_> = truth
                        .objects
                        .iter()
                        .filter(|o| out.iter().all(|c| c.object_id.as_deref() != Some(&o.id)))
                        .filter_map(|o| {
                            object_mask(frame, &o.id)
                                .filter(|m| m.area() >= self.cfg.min_pixels)
                                .map(|m| (o.id.clone(), m))
                        })
                        .collect();
                    if !others.is_empty() {
                        let i = self.rng.lock().unwrap().below(others.len());
                        let (id, m) = others[i].clone();
                        out.insert(
                            0,
                            Candidate::new(self.noisy(m), 0.95, id.clone()).with_object_id(id),
                        );
                    }
                }
                Ok(out)
            }
            other => Err(Error::unsupported(format!(
                "sim-oracle grounding knows objects and zones, not {other:?} targets"
            ))),
        }
    }

    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        let truth = self.world.truth().await?;
        let mut out = Vec::new();
        for o in &truth.objects {
            let mask = object_mask(frame, &o.id).filter(|m| m.area() >= self.cfg.min_pixels);
            let (value, aliases) = cube_value_and_aliases(&o.symbol);
            out.push(ObjectRecord {
                id: o.id.clone(),
                name: format!("{} cube", o.symbol),
                aliases,
                role: None,
                kind: ace_core::ObjectKind::Object,
                attributes: [
                    ("value".to_string(), value),
                    ("kind".to_string(), o.kind.clone()),
                ]
                .into(),
                position: mask.as_ref().and_then(|m| m.centroid()),
                last_mask: mask,
                zone: truth
                    .zones
                    .iter()
                    .find(|z| z.contains(o.position))
                    .map(|z| z.name.replace('_', " ")),
            });
        }
        out.extend(truth.zones.iter().map(|z| zone_record(&z.name)));
        Ok(out)
    }
}
