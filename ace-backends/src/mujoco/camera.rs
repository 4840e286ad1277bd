//! `Camera` over the MuJoCo world.

use ace_core::{BackendInfo, Camera, Capability, Channels, Frame, Result};
use async_trait::async_trait;

use super::config::MujocoCameraConfig;
use super::world::{CaptureRequest, WorldHandle};
use crate::cameras::CameraCalibration;
use crate::cameras::replay::apply_calibration;

/// An offscreen camera of the simulated scene: RGB, depth and segmentation.
#[derive(Debug)]
pub struct MujocoCamera {
    world: WorldHandle,
    config: MujocoCameraConfig,
    calibration: Option<CameraCalibration>,
}

impl MujocoCamera {
    /// A camera on `world`.
    pub fn new(world: WorldHandle, config: MujocoCameraConfig) -> Self {
        MujocoCamera {
            world,
            config,
            calibration: None,
        }
    }

    /// Frames carry this calibration's intrinsics and pose instead of the simulator's exact ones.
    pub fn with_calibration(mut self, calibration: CameraCalibration) -> Self {
        self.calibration = Some(calibration);
        self
    }
}

#[async_trait]
impl Camera for MujocoCamera {
    fn info(&self) -> BackendInfo {
        let mut caps = vec![];
        if self.config.depth {
            caps.push(Capability::Depth);
        }
        if self.config.segmentation {
            caps.push(Capability::Segmentation);
        }
        BackendInfo::new(
            "mujoco",
            format!("MuJoCo camera `{}`", self.config.name),
            caps,
        )
    }

    async fn capture(&mut self) -> Result<Frame> {
        self.capture_channels(Channels::ALL).await
    }

    /// Renders only what `want` names of what the camera is configured to give: one pass for
    /// depth + segmentation, none of the lit pass when no colour is wanted. A camera that
    /// renders segmentation reads depth from that pass every time (the same depth whatever is
    /// asked).
    async fn capture_channels(&mut self, want: Channels) -> Result<Frame> {
        let configured = Channels {
            rgb: true,
            depth: self.config.depth,
            segmentation: self.config.segmentation,
        };
        let mut frame = self
            .world
            .capture(CaptureRequest {
                camera: self.config.name.clone(),
                width: self.config.width,
                height: self.config.height,
                want: configured.intersection(want),
                flat_depth: self.config.segmentation,
            })
            .await?;
        if let Some(cal) = &self.calibration {
            apply_calibration(&mut frame, cal)?;
        }
        Ok(frame)
    }
}
