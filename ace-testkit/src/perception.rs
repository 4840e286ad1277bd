//! Test doubles for the camera, the grounder and the tracker, over a [`FakeWorld`].

use std::collections::BTreeMap;
use std::time::Duration;

use async_trait::async_trait;

use super::world::FakeWorld;
use ace_core::error::{Error, ErrorKind, Result};
use ace_core::frame::{Channels, DepthMap, Frame, Intrinsics, SegmentationMap};
use ace_core::mask::{BinaryMask, GoalMask, MaskRole};
use ace_core::memory::ObjectRecord;
use ace_core::traits::{
    BackendInfo, Camera, Candidate, Capability, GroundQuery, Grounder, TargetKind, Track, Tracker,
};

/// A camera that renders the fake world: flat-coloured squares, depth 0.5 m, segmentation.
#[derive(Debug)]
pub struct FakeCamera {
    world: FakeWorld,
    drop_frames: Vec<u64>,
}

impl FakeCamera {
    /// A camera on `world`.
    pub fn new(world: FakeWorld) -> Self {
        FakeCamera {
            world,
            drop_frames: Vec::new(),
        }
    }

    /// Makes capture number `n` (1-based) fail with a temporary error once.
    pub fn drop_frame(mut self, n: u64) -> Self {
        self.drop_frames.push(n);
        self
    }
}

#[async_trait]
impl Camera for FakeCamera {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "fake",
            "renders the testkit's fake world",
            [Capability::Depth, Capability::Segmentation],
        )
    }

    async fn capture(&mut self) -> Result<Frame> {
        self.capture_channels(Channels::ALL).await
    }

    /// Gives exactly what `want` names (a real camera may give more; this one checks that
    /// readers get by with what they declared).
    async fn capture_channels(&mut self, want: Channels) -> Result<Frame> {
        let mut s = self.world.0.lock().unwrap();
        s.asked.push(want);
        s.frames += 1;
        let n = s.frames;
        if let Some(i) = self.drop_frames.iter().position(|&d| d == n) {
            self.drop_frames.remove(i);
            return Err(Error::perception("frame dropped").temporary());
        }
        let (w, h) = (s.width, s.height);
        let mut rgb =
            ace_core::image::RgbImage::from_pixel(w, h, ace_core::image::Rgb([30, 30, 30]));
        let mut ids = vec![0u32; (w * h) as usize];
        let mut labels = BTreeMap::new();
        for (i, o) in s.objects.iter().enumerate().filter(|(_, o)| o.visible) {
            let id = i as u32 + 1;
            labels.insert(id, o.id.clone());
            let m = o.mask(w, h);
            for y in 0..h {
                for x in 0..w {
                    if m.get(x, y) {
                        rgb.put_pixel(x, y, ace_core::image::Rgb(o.rgb));
                        ids[(y * w + x) as usize] = id;
                    }
                }
            }
        }
        Ok(Frame {
            camera: "fake".into(),
            sequence: n,
            timestamp: Duration::from_millis(n * 33),
            rgb: want.rgb.then_some(rgb),
            depth: want
                .depth
                .then(|| DepthMap::new(w, h, vec![0.5; (w * h) as usize]))
                .transpose()?,
            segmentation: want
                .segmentation
                .then(|| SegmentationMap::new(w, h, ids, labels))
                .transpose()?,
            intrinsics: Intrinsics::from_fovy(w, h, 60.0),
            extrinsics: None,
        })
    }
}

/// A grounder that reads the fake world: text matches labels, ids and attribute values.
#[derive(Debug)]
pub struct FakeGrounder {
    world: FakeWorld,
}

impl FakeGrounder {
    /// A grounder on `world`.
    pub fn new(world: FakeWorld) -> Self {
        FakeGrounder { world }
    }
}

fn matches(text: &str, candidates: &[&str]) -> bool {
    let t = text.to_lowercase();
    candidates.iter().any(|c| {
        let c = c.to_lowercase();
        t == c || t.split(|ch: char| ch.is_whitespace()).any(|w| w == c)
    })
}

#[async_trait]
impl Grounder for FakeGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "fake",
            "grounds queries against the testkit's fake world",
            [
                Capability::Survey,
                Capability::PointPrompts,
                Capability::GroundTruth,
            ],
        )
    }

    async fn segment(&self, frame: &Frame, query: &GroundQuery) -> Result<Vec<Candidate>> {
        let s = self.world.0.lock().unwrap();
        let (w, h) = frame.size();
        let mut out = Vec::new();
        match query.target {
            TargetKind::Zone => {
                for z in s
                    .zones
                    .iter()
                    .filter(|z| z.name.eq_ignore_ascii_case(&query.text))
                {
                    out.push(Candidate::new(
                        BinaryMask::rect(w, h, z.rect),
                        1.0,
                        z.name.clone(),
                    ));
                }
            }
            TargetKind::Object => {
                for o in s.objects.iter().filter(|o| o.visible) {
                    let mut names: Vec<&str> = vec![&o.id, &o.label];
                    names.extend(o.attributes.get("value").map(String::as_str));
                    let by_point = query
                        .points
                        .iter()
                        .any(|p| o.mask(w, h).get(p.x as u32, p.y as u32));
                    let by_id = query.object_id.as_deref() == Some(o.id.as_str());
                    if by_point || by_id || matches(&query.text, &names) {
                        out.push(
                            Candidate::new(
                                o.mask(w, h),
                                if by_point { 1.0 } else { 0.9 },
                                o.label.clone(),
                            )
                            .with_object_id(o.id.clone()),
                        );
                    }
                }
            }
            other => {
                return Err(Error::unsupported(format!(
                    "the fake grounder grounds objects and zones, not {other:?}"
                )));
            }
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        Ok(out)
    }

    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        let s = self.world.0.lock().unwrap();
        let (w, h) = frame.size();
        let mut out: Vec<ObjectRecord> = s
            .objects
            .iter()
            .filter(|o| o.visible)
            .map(|o| ObjectRecord {
                id: o.id.clone(),
                name: o.label.clone(),
                attributes: o.attributes.clone(),
                position: Some(o.centre()),
                last_mask: Some(o.mask(w, h)),
                ..Default::default()
            })
            .collect();
        out.extend(s.zones.iter().map(|z| ObjectRecord {
            id: z.name.replace(' ', "_"),
            name: z.name.clone(),
            kind: ace_core::memory::ObjectKind::Zone,
            ..Default::default()
        }));
        Ok(out)
    }
}

/// A grounder that returns one fixed mask for every object query (and for every zone query).
#[derive(Debug, Clone)]
pub struct FixedMaskGrounder {
    /// Returned for object queries.
    pub object: BinaryMask,
    /// Returned for zone queries.
    pub zone: BinaryMask,
}

#[async_trait]
impl Grounder for FixedMaskGrounder {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("fixed", "returns the same masks for every query", [])
    }

    async fn segment(&self, _frame: &Frame, query: &GroundQuery) -> Result<Vec<Candidate>> {
        let mask = match query.target {
            TargetKind::Object => self.object.clone(),
            TargetKind::Zone => self.zone.clone(),
            other => {
                return Err(Error::unsupported(format!(
                    "the fixed-mask grounder has masks for objects and zones, not {other:?}"
                )));
            }
        };
        Ok(vec![Candidate::new(mask, 1.0, query.text.clone())])
    }
}

/// A tracker that follows the fake world's object under the started pick region.
#[derive(Debug)]
pub struct FakeTracker {
    world: FakeWorld,
    track: Option<(String, BinaryMask)>,
}

impl FakeTracker {
    /// A tracker on `world`.
    pub fn new(world: FakeWorld) -> Self {
        FakeTracker { world, track: None }
    }
}

#[async_trait]
impl Tracker for FakeTracker {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "fake",
            "follows fake-world objects by identity",
            [Capability::GroundTruth],
        )
    }

    /// Nothing: it follows the fake world itself (only the frame's size).
    fn reads(&self) -> Channels {
        Channels::NONE
    }

    async fn start(&mut self, _frame: &Frame, mask: &GoalMask) -> Result<()> {
        let pick = mask.pick();
        if pick.is_empty() {
            return Err(Error::perception("cannot track an empty pick region"));
        }
        let id = self
            .world
            .object_under(&pick)
            .ok_or_else(|| Error::perception("no object under the pick region"))?;
        self.track = Some((id, mask.place()));
        Ok(())
    }

    async fn step(&mut self, frame: &Frame) -> Result<Track> {
        let (id, place) = self
            .track
            .as_ref()
            .ok_or_else(|| Error::new(ErrorKind::NotReady, "tracker not started"))?;
        let Some(o) = self.world.object(id).filter(|o| o.visible) else {
            return Ok(Track::Lost);
        };
        let (w, h) = frame.size();
        let mask = GoalMask::from_regions(&o.mask(w, h), place)?;
        debug_assert!(mask.area(MaskRole::Pick) > 0);
        Ok(Track::Visible { mask })
    }
}
