//! `[grounder] kind = "tabletop"`: objects from the camera's pixels alone (depth proposals +
//! the calibrated identity classifier), zones from their calibrated rectangles on the table.
//! Nothing here reads the simulator: the frame's RGB, depth, intrinsics and extrinsics are all.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use ace_core::{
    BackendInfo, BinaryMask, Candidate, Capability, Error, Frame, GroundQuery, Grounder,
    ObjectRecord, PixelPoint, Result, TargetKind,
};
use async_trait::async_trait;
use nalgebra::Point3;
use serde::Deserialize;

use super::classifier::Classifier;
use super::crops::crop;
use super::proposals::{Proposal, ProposalConfig, propose};
use crate::names::{
    canonical_zone, cube_id, cube_value_and_aliases, symbol_of_cube, symbols_in, zone_record,
};
use crate::onnx::frame_key::FrameKey;

/// One zone: a rectangle on the table in the world frame (what a lab measures once).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ZoneSpec {
    /// Its name (`slot_1`, `left_area`, …); people's names for it resolve to this.
    pub name: String,
    /// Centre `[x, y]`, metres.
    pub centre: [f64; 2],
    /// Half sizes `[x, y]`, metres.
    pub half: [f64; 2],
}

/// `[grounder] kind = "tabletop"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TabletopConfig {
    /// The classifier `.onnx` (its `manifest.json` beside it), relative to the config file.
    pub classifier: PathBuf,
    /// Candidates whose calibrated probability of being what was asked for is lower are not
    /// offered.
    #[serde(default = "default_min_probability")]
    pub min_probability: f32,
    /// The same bar for finding a known object again (a query with an `object_id`: the engine
    /// verifying or re-checking a placement). Lower, because a carry can turn a cube a quarter
    /// turn and a 6 on its side is as much a 9 (its probability is then about ½, and saying so
    /// is right); the score stays the calibrated probability.
    #[serde(default = "default_reidentify_probability")]
    pub reidentify_probability: f32,
    /// What counts as an object on the table.
    #[serde(default)]
    pub proposals: ProposalConfig,
    /// The zones, `[[grounder.zones]]`.
    #[serde(default)]
    pub zones: Vec<ZoneSpec>,
    /// ONNX Runtime threads for the classifier.
    #[serde(default = "one")]
    pub threads: usize,
    /// `libonnxruntime.so` to load (see `[grounder] kind = "onnx-sam"`).
    #[serde(default)]
    pub runtime_library: Option<PathBuf>,
}

fn default_min_probability() -> f32 {
    0.5
}

fn default_reidentify_probability() -> f32 {
    0.3
}

fn one() -> usize {
    1
}

/// An object the frame shows: its proposal and its class probabilities.
#[derive(Debug, Clone)]
struct Seen {
    proposal: Proposal,
    probabilities: Vec<f32>,
}

#[derive(Debug, Default)]
struct State {
    classifier: Option<Classifier>,
    last: Option<(FrameKey, Arc<Vec<Seen>>)>,
}

/// The tabletop grounder.
#[derive(Debug)]
pub struct TabletopGrounder {
    cfg: TabletopConfig,
    state: Mutex<State>,
}

impl TabletopGrounder {
    /// A grounder with its config (checked; no I/O).
    ///
    /// # Errors
    /// `ConfigInvalid` naming the key when a value is out of range.
    pub fn new(cfg: TabletopConfig) -> Result<Self> {
        for (key, v) in [
            ("min_probability", cfg.min_probability),
            ("reidentify_probability", cfg.reidentify_probability),
        ] {
            if !(v > 0.0 && v < 1.0) {
                return Err(Error::config(format!(
                    "[grounder] kind = \"tabletop\": `{key}` must be in (0, 1) (found {v})"
                )));
            }
        }
        for z in &cfg.zones {
            if !z.half.iter().all(|h| h.is_finite() && *h > 0.0) {
                return Err(Error::config(format!(
                    "[grounder] kind = \"tabletop\": zone `{}` needs positive half sizes (found {:?})",
                    z.name, z.half
                )));
            }
        }
        Ok(TabletopGrounder {
            cfg,
            state: Mutex::new(State::default()),
        })
    }

    fn with_classifier<T>(&self, f: impl FnOnce(&mut Classifier) -> Result<T>) -> Result<T> {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if s.classifier.is_none() {
            s.classifier = Some(Classifier::load(
                &self.cfg.classifier,
                self.cfg.threads,
                self.cfg.runtime_library.as_deref(),
            )?);
        }
        f(s.classifier.as_mut().expect("loaded above"))
    }

    /// Every object the frame shows, classified (cached for the last image).
    fn analyse(&self, frame: &Frame) -> Result<Arc<Vec<Seen>>> {
        let key = FrameKey::of(frame);
        if let Some((k, seen)) = &self.state.lock().unwrap_or_else(|p| p.into_inner()).last
            && *k == key
        {
            return Ok(seen.clone());
        }
        let proposals = propose(frame, &self.cfg.proposals)?;
        let crops = proposals
            .iter()
            .map(|p| crop(frame, p))
            .collect::<Result<Vec<_>>>()?;
        let probabilities = self.with_classifier(|c| c.classify(&crops))?;
        let seen = Arc::new(
            proposals
                .into_iter()
                .zip(probabilities)
                .map(|(proposal, probabilities)| Seen {
                    proposal,
                    probabilities,
                })
                .collect::<Vec<_>>(),
        );
        self.state.lock().unwrap_or_else(|p| p.into_inner()).last = Some((key, seen.clone()));
        Ok(seen)
    }

    fn classes(&self) -> Result<Vec<String>> {
        self.with_classifier(|c| Ok(c.classes().to_vec()))
    }

    fn zone_mask(&self, frame: &Frame, z: &ZoneSpec) -> Option<BinaryMask> {
        let ext = frame.extrinsics?;
        let inv = ext.inverse();
        let corners: Vec<PixelPoint> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|(sx, sy)| {
                let p = Point3::new(
                    z.centre[0] + sx * z.half[0],
                    z.centre[1] + sy * z.half[1],
                    self.cfg.proposals.table_z,
                );
                frame.intrinsics.project(&(inv * p))
            })
            .collect::<Option<Vec<_>>>()?;
        let (w, h) = frame.size();
        Some(crate::quad::fill_convex_quad(
            w,
            h,
            &corners.try_into().ok()?,
        ))
    }

    fn zone_of(&self, p: &Point3<f64>) -> Option<&ZoneSpec> {
        self.cfg.zones.iter().find(|z| {
            (p.x - z.centre[0]).abs() <= z.half[0] && (p.y - z.centre[1]).abs() <= z.half[1]
        })
    }
}

#[async_trait]
impl Grounder for TabletopGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "tabletop",
            format!(
                "depth proposals + a calibrated CNN classifier ({}), from pixels only",
                self.cfg.classifier.display()
            ),
            [Capability::Survey, Capability::PointPrompts],
        )
    }

    async fn connect(&self) -> Result<()> {
        self.classes().map(|_| ())
    }

    async fn segment(&self, frame: &Frame, q: &GroundQuery) -> Result<Vec<Candidate>> {
        match q.target {
            TargetKind::Zone => {
                let want = canonical_zone(&q.text);
                let Some(z) = self
                    .cfg
                    .zones
                    .iter()
                    .find(|z| canonical_zone(&z.name) == want)
                else {
                    return Ok(Vec::new());
                };
                Ok(self
                    .zone_mask(frame, z)
                    .filter(|m| !m.is_empty())
                    .map(|m| Candidate::new(m, 1.0, z.name.replace('_', " ")))
                    .into_iter()
                    .collect())
            }
            TargetKind::Object => {
                let seen = self.analyse(frame)?;
                let classes = self.classes()?;
                // A click names the object under it, whatever the text says.
                if let Some(p) = q.points.first() {
                    let (x, y) = (p.x.round().max(0.0) as u32, p.y.round().max(0.0) as u32);
                    let hit = seen.iter().find(|s| s.proposal.mask.get(x, y)).or_else(|| {
                        // Near an edge: the closest proposal within 4 px.
                        seen.iter()
                            .map(|s| (s, s.proposal.mask.dilated(4)))
                            .find(|(_, m)| m.get(x, y))
                            .map(|(s, _)| s)
                    });
                    return Ok(hit
                        .map(|s| {
                            let (k, p) = best(&s.probabilities);
                            let mut c =
                                Candidate::new(s.proposal.mask.clone(), p, "clicked object")
                                    .with_metadata("class", classes[k].clone());
                            if let Some(sym) = cube_symbol(&classes[k]) {
                                c.object_id = Some(cube_id(sym));
                            }
                            c
                        })
                        .into_iter()
                        .collect());
                }
                let mut wanted: Vec<String> = match q.object_id.as_deref().and_then(symbol_of_cube)
                {
                    Some(s) => vec![s.to_string()],
                    None => symbols_in(&q.text).into_iter().map(String::from).collect(),
                };
                wanted.dedup();
                if wanted.is_empty() {
                    return Err(Error::unsupported(format!(
                        "tabletop grounds cubes by their symbol (a digit or an operator) or by a click; \"{}\" names neither",
                        q.text
                    ))
                    .with_operation("Grounder::segment"));
                }
                let bar = if q.object_id.is_some() {
                    self.cfg.reidentify_probability
                } else {
                    self.cfg.min_probability
                };
                let mut out = Vec::new();
                for sym in &wanted {
                    let Some(k) = classes.iter().position(|c| c == sym) else {
                        return Err(Error::unsupported(format!(
                            "the tabletop classifier knows {}; not `{sym}`",
                            classes.join(" ")
                        )));
                    };
                    for s in seen.iter() {
                        let p = s.probabilities[k];
                        if p >= bar {
                            out.push(
                                Candidate::new(s.proposal.mask.clone(), p, format!("{sym} cube"))
                                    .with_object_id(cube_id(sym))
                                    .with_metadata("class", sym.clone()),
                            );
                        }
                    }
                }
                out.sort_by(|a, b| b.score.total_cmp(&a.score));
                Ok(out)
            }
            other => Err(Error::unsupported(format!(
                "tabletop grounding knows objects and zones, not {other:?} targets"
            ))),
        }
    }

    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        let seen = self.analyse(frame)?;
        let classes = self.classes()?;
        // Each symbol once: the most probable proposal for it (the task's cubes are distinct).
        let mut best_for: std::collections::BTreeMap<&str, (f32, &Seen)> = Default::default();
        for s in seen.iter() {
            let (k, p) = best(&s.probabilities);
            if p < self.cfg.min_probability {
                continue;
            }
            if let Some(sym) = cube_symbol(&classes[k]) {
                let e = best_for.entry(sym).or_insert((p, s));
                if p > e.0 {
                    *e = (p, s);
                }
            }
        }
        let mut out: Vec<ObjectRecord> = best_for
            .into_iter()
            .map(|(sym, (p, s))| {
                let (value, aliases) = cube_value_and_aliases(sym);
                let kind = if sym.chars().all(|c| c.is_ascii_digit()) {
                    "digit"
                } else {
                    "operator"
                };
                ObjectRecord {
                    id: cube_id(sym),
                    name: format!("{sym} cube"),
                    aliases,
                    role: None,
                    kind: ace_core::ObjectKind::Object,
                    attributes: [
                        ("value".to_string(), value),
                        ("kind".to_string(), kind.to_string()),
                        ("probability".to_string(), format!("{p:.3}")),
                    ]
                    .into(),
                    position: s.proposal.mask.centroid(),
                    last_mask: Some(s.proposal.mask.clone()),
                    zone: self
                        .zone_of(&s.proposal.centre)
                        .map(|z| z.name.replace('_', " ")),
                }
            })
            .collect();
        out.extend(self.cfg.zones.iter().map(|z| zone_record(&z.name)));
        Ok(out)
    }
}

/// The most probable class and its probability.
fn best(p: &[f32]) -> (usize, f32) {
    p.iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, 0.0))
}

/// The class as a cube symbol (not `distractor` / `none`).
fn cube_symbol(class: &str) -> Option<&str> {
    (class != "distractor" && class != "none").then_some(class)
}
