//! `[tracker] kind = "sim-oracle"`: follows the picked object through the segmentation.

use ace_core::{
    BackendInfo, Capability, Channels, Error, ErrorKind, Frame, GoalMask, Result, Track, Tracker,
};
use async_trait::async_trait;
use serde::Deserialize;

/// `[tracker] kind = "sim-oracle"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimTrackerConfig {
    /// Fewer visible pixels than this count as lost.
    pub min_pixels: usize,
}

impl Default for SimTrackerConfig {
    fn default() -> Self {
        SimTrackerConfig { min_pixels: 4 }
    }
}

/// The oracle tracker: identity from the segmentation id under the started pick region.
#[derive(Debug)]
pub struct SimOracleTracker {
    cfg: SimTrackerConfig,
    track: Option<(String, ace_core::BinaryMask)>,
}

impl SimOracleTracker {
    /// A tracker.
    pub fn new(cfg: SimTrackerConfig) -> Self {
        SimOracleTracker { cfg, track: None }
    }
}

#[async_trait]
impl Tracker for SimOracleTracker {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "sim-oracle",
            "follows objects through simulator segmentation",
            [Capability::GroundTruth],
        )
    }

    fn reads(&self) -> Channels {
        Channels::SEGMENTATION
    }

    async fn start(&mut self, frame: &Frame, mask: &GoalMask) -> Result<()> {
        let seg = frame.segmentation.as_ref().ok_or_else(|| {
            Error::unsupported("sim-oracle tracking needs the camera's segmentation")
        })?;
        let pick = mask.pick();
        if pick.is_empty() {
            return Err(Error::perception("cannot track an empty pick region"));
        }
        // The id covering most of the pick region is the object.
        let mut counts = std::collections::BTreeMap::<u32, usize>::new();
        for (i, &m) in pick.as_bytes().iter().enumerate() {
            if m != 0 {
                let id = seg.ids()[i];
                if id != 0 {
                    *counts.entry(id).or_default() += 1;
                }
            }
        }
        let (id, _) = counts
            .into_iter()
            .max_by_key(|(_, n)| *n)
            .ok_or_else(|| Error::perception("no object under the pick region"))?;
        let name = seg
            .labels
            .get(&id)
            .cloned()
            .unwrap_or_else(|| id.to_string());
        self.track = Some((name, mask.place()));
        Ok(())
    }

    async fn step(&mut self, frame: &Frame) -> Result<Track> {
        let (name, place) = self
            .track
            .as_ref()
            .ok_or_else(|| Error::new(ErrorKind::NotReady, "tracker not started"))?;
        let Some(m) =
            super::grounder::object_mask(frame, name).filter(|m| m.area() >= self.cfg.min_pixels)
        else {
            return Ok(Track::Lost);
        };
        Ok(Track::Visible {
            mask: GoalMask::from_regions(&m, place)?,
        })
    }
}
