//! `ace bench --score-tracker`: the stack's tracker scored frame by frame against the
//! simulator's labels. The probe wraps the tracker and passes every call through unchanged;
//! only the probe reads the truth (the world renders the labels of the frame the tracker was
//! given), and what it learns goes into the bench's record, never back into the loop.

use std::sync::{Arc, Mutex};

use ace_backends::sim::SimWorld;
use ace_core::async_trait::async_trait;
use ace_core::{BackendInfo, BinaryMask, Frame, GoalMask, Result, SegmentationMap, Track, Tracker};
use serde::{Deserialize, Serialize};

/// How the tracker did on one trial's frames.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingScore {
    /// Tracks started (one per executed attempt).
    pub tracks: u64,
    /// Frames the tracker stepped on.
    pub frames: u64,
    /// Of those, frames on which the object truly showed (at least [`SHOWN_PX`] pixels).
    pub shown: u64,
    /// Sum over shown frames of the IoU of the tracked pick region with the true one (a lost
    /// frame counts 0).
    pub iou_sum: f64,
    /// Shown frames the tracker called lost.
    pub lost_while_shown: u64,
    /// Frames whose tracked region lay mostly on another object (an identity switch).
    pub switches: u64,
}

impl TrackingScore {
    /// Adds another trial's counts.
    pub fn add(&mut self, o: &TrackingScore) {
        self.tracks += o.tracks;
        self.frames += o.frames;
        self.shown += o.shown;
        self.iou_sum += o.iou_sum;
        self.lost_while_shown += o.lost_while_shown;
        self.switches += o.switches;
    }

    /// Mean IoU over the frames on which the object showed.
    pub fn mean_iou(&self) -> f64 {
        self.iou_sum / self.shown.max(1) as f64
    }
}

/// Fewer true pixels than this: the object is hidden (behind the gripper) on that frame.
pub const SHOWN_PX: usize = 20;

/// The tracker, with its frames scored.
pub struct TrackerProbe {
    inner: Box<dyn Tracker>,
    world: Arc<dyn SimWorld>,
    target: Option<String>,
    score: Arc<Mutex<TrackingScore>>,
}

impl std::fmt::Debug for TrackerProbe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrackerProbe")
            .field("tracker", &self.inner.info().kind)
            .field("target", &self.target)
            .finish()
    }
}

impl TrackerProbe {
    /// Wraps `inner`; the counts go to `score`.
    pub fn new(
        inner: Box<dyn Tracker>,
        world: Arc<dyn SimWorld>,
        score: Arc<Mutex<TrackingScore>>,
    ) -> Self {
        TrackerProbe {
            inner,
            world,
            target: None,
            score,
        }
    }

    async fn labels(&self, frame: &Frame) -> Result<SegmentationMap> {
        match &frame.segmentation {
            Some(s) => Ok(s.clone()),
            None => self.world.labels(frame).await,
        }
    }

    fn count(&self, f: impl FnOnce(&mut TrackingScore)) {
        f(&mut self.score.lock().unwrap_or_else(|p| p.into_inner()));
    }
}

/// The label covering most of `m` (background 0 left out).
fn majority(seg: &SegmentationMap, m: &BinaryMask) -> Option<String> {
    let mut votes = std::collections::HashMap::<u32, usize>::new();
    for (i, &on) in m.as_bytes().iter().enumerate() {
        let id = seg.ids()[i];
        if on != 0 && id != 0 {
            *votes.entry(id).or_default() += 1;
        }
    }
    let (id, _) = votes.into_iter().max_by_key(|(_, n)| *n)?;
    seg.labels.get(&id).cloned()
}

fn mask_of(seg: &SegmentationMap, name: &str) -> Option<BinaryMask> {
    let id = seg.labels.iter().find(|(_, n)| n.as_str() == name)?.0;
    Some(seg.mask_of(*id))
}

/// Objects the scene names (the arm's links are not objects: a track on the jaw is a drift,
/// counted by its IoU, not a switch to another object).
fn is_object(label: &str) -> bool {
    label.starts_with("cube_") || label.starts_with("distractor_")
}

#[async_trait]
impl Tracker for TrackerProbe {
    fn info(&self) -> BackendInfo {
        self.inner.info()
    }

    /// The probed tracker's: the probe reads the truth from the world, not from the frame.
    fn reads(&self) -> ace_core::Channels {
        self.inner.reads()
    }

    async fn start(&mut self, frame: &Frame, mask: &GoalMask) -> Result<()> {
        self.inner.start(frame, mask).await?;
        let seg = self.labels(frame).await?;
        self.target = majority(&seg, &mask.pick()).filter(|l| is_object(l));
        self.count(|s| s.tracks += 1);
        Ok(())
    }

    async fn step(&mut self, frame: &Frame) -> Result<Track> {
        let track = self.inner.step(frame).await?;
        let Some(target) = self.target.clone() else {
            return Ok(track);
        };
        let seg = self.labels(frame).await?;
        let truth = mask_of(&seg, &target).unwrap_or_else(|| {
            let (w, h) = frame.size();
            BinaryMask::empty(w, h)
        });
        let shown = truth.area() >= SHOWN_PX;
        let (iou, switched) = match &track {
            Track::Visible { mask } => {
                let pick = mask.pick();
                let other = majority(&seg, &pick).filter(|l| is_object(l) && *l != target);
                (pick.iou(&truth).unwrap_or(0.0), other.is_some())
            }
            _ => (0.0, false),
        };
        let lost = !matches!(track, Track::Visible { .. });
        self.count(|s| {
            s.frames += 1;
            s.switches += u64::from(switched);
            if shown {
                s.shown += 1;
                s.iou_sum += f64::from(iou);
                s.lost_while_shown += u64::from(lost);
            }
        });
        Ok(track)
    }
}
