//! Camera frames: RGB, optional depth and segmentation, and the camera model that made them.
//!
//! Camera coordinates follow the OpenCV convention: x right, y down, z forward (metres).

use std::collections::BTreeMap;
use std::time::Duration;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mask::{BinaryMask, PixelPoint};

/// Pinhole intrinsics of an image of `width`×`height` pixels; pixel `(i, j)`'s centre is at
/// coordinates `(i, j)` (the OpenCV convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point column.
    pub cx: f64,
    /// Principal point row.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics of an ideal camera with a vertical field of view `fovy_deg` (as MuJoCo defines it).
    pub fn from_fovy(width: u32, height: u32, fovy_deg: f64) -> Self {
        let f = 0.5 * height as f64 / (0.5 * fovy_deg.to_radians()).tan();
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            // Pixel centres sit at integer coordinates (OpenCV), so the optical axis passes
            // through (w - 1) / 2, (h - 1) / 2.
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        }
    }

    /// Projects a point in camera coordinates to a pixel; `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<PixelPoint> {
        (p.z > 1e-9).then(|| {
            PixelPoint::new(
                (self.fx * p.x / p.z + self.cx) as f32,
                (self.fy * p.y / p.z + self.cy) as f32,
            )
        })
    }

    /// The camera-frame point at pixel `px` and depth `z` metres along the optical axis.
    pub fn unproject(&self, px: PixelPoint, z: f64) -> Point3<f64> {
        Point3::new(
            (px.x as f64 - self.cx) * z / self.fx,
            (px.y as f64 - self.cy) * z / self.fy,
            z,
        )
    }
}

/// Per-pixel depth in metres along the optical axis; 0 or non-finite means no reading.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    width: u32,
    height: u32,
    data: Vec<f32>,
}

impl DepthMap {
    /// A depth map from row-major metres; errors when the length does not match.
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<Self> {
        if data.len() != width as usize * height as usize {
            return Err(Error::perception(format!(
                "depth map of {width}×{height} needs {} values, got {}",
                width as usize * height as usize,
                data.len()
            )));
        }
        Ok(DepthMap {
            width,
            height,
            data,
        })
    }

    /// Depth at a pixel, `None` outside the image or without a reading.
    pub fn at(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let d = self.data[(y * self.width + x) as usize];
        (d.is_finite() && d > 0.0).then_some(d)
    }

    /// Median depth over a region (robust to edge pixels that see the table behind).
    pub fn median_in(&self, region: &BinaryMask) -> Option<f32> {
        if region.size() != (self.width, self.height) {
            return None;
        }
        let mut v: Vec<f32> = region
            .as_bytes()
            .iter()
            .zip(&self.data)
            .filter(|(m, d)| **m != 0 && d.is_finite() && **d > 0.0)
            .map(|(_, d)| *d)
            .collect();
        if v.is_empty() {
            return None;
        }
        let mid = v.len() / 2;
        v.select_nth_unstable_by(mid, f32::total_cmp);
        Some(v[mid])
    }

    /// The raw values, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

/// Per-pixel object ids (simulation only), with the id → name table.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentationMap {
    width: u32,
    height: u32,
    ids: Vec<u32>,
    /// Names of the ids that appear; 0 is background.
    pub labels: BTreeMap<u32, String>,
}

impl SegmentationMap {
    /// A segmentation map from row-major ids; errors when the length does not match.
    pub fn new(
        width: u32,
        height: u32,
        ids: Vec<u32>,
        labels: BTreeMap<u32, String>,
    ) -> Result<Self> {
        if ids.len() != width as usize * height as usize {
            return Err(Error::perception(format!(
                "segmentation map of {width}×{height} needs {} ids, got {}",
                width as usize * height as usize,
                ids.len()
            )));
        }
        Ok(SegmentationMap {
            width,
            height,
            ids,
            labels,
        })
    }

    /// The id at a pixel (0 outside the image).
    pub fn at(&self, x: u32, y: u32) -> u32 {
        if x >= self.width || y >= self.height {
            0
        } else {
            self.ids[(y * self.width + x) as usize]
        }
    }

    /// The region of one id.
    pub fn mask_of(&self, id: u32) -> BinaryMask {
        let bools: Vec<bool> = self.ids.iter().map(|&i| i == id).collect();
        BinaryMask::from_bools(self.width, self.height, &bools)
            .unwrap_or_else(|_| BinaryMask::empty(self.width, self.height))
    }

    /// The raw ids, row-major.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

/// One image from a camera, with everything needed to reason about it geometrically.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Which camera.
    pub camera: String,
    /// Increasing per camera; masks name the frame they were made on by this number.
    pub sequence: u64,
    /// Time since the camera started.
    pub timestamp: Duration,
    /// The colour image; `None` when the capture was asked only for depth or segmentation
    /// (see [`Channels`]). Read it with [`Frame::colour`].
    pub rgb: Option<image::RgbImage>,
    /// Depth in metres, when the camera has it.
    pub depth: Option<DepthMap>,
    /// Object ids per pixel (simulation only).
    pub segmentation: Option<SegmentationMap>,
    /// The pinhole model.
    pub intrinsics: Intrinsics,
    /// Pose of the camera in the world (`world_from_camera`), when calibrated.
    pub extrinsics: Option<Isometry3<f64>>,
}

impl Frame {
    /// A frame of just an RGB image, with ideal intrinsics (60° vertical field of view).
    pub fn from_rgb(camera: impl Into<String>, sequence: u64, rgb: image::RgbImage) -> Self {
        let (w, h) = rgb.dimensions();
        Frame {
            camera: camera.into(),
            sequence,
            timestamp: Duration::ZERO,
            rgb: Some(rgb),
            depth: None,
            segmentation: None,
            intrinsics: Intrinsics::from_fovy(w, h, 60.0),
            extrinsics: None,
        }
    }

    /// `(width, height)` of the image (every channel of a frame has this size).
    pub fn size(&self) -> (u32, u32) {
        match &self.rgb {
            Some(rgb) => rgb.dimensions(),
            None => (self.intrinsics.width, self.intrinsics.height),
        }
    }

    /// The colour image.
    ///
    /// # Errors
    /// [`ErrorKind::Perception`](crate::ErrorKind) when this frame carries none: it was captured
    /// for readers that declared they need no colour ([`Channels`]).
    pub fn colour(&self) -> Result<&image::RgbImage> {
        self.rgb.as_ref().ok_or_else(|| {
            Error::perception(format!(
                "frame {} of camera `{}` carries no colour image: it was captured for readers that need only {}",
                self.sequence,
                self.camera,
                self.channels()
            ))
        })
    }

    /// The channels this frame carries.
    pub fn channels(&self) -> Channels {
        Channels {
            rgb: self.rgb.is_some(),
            depth: self.depth.is_some(),
            segmentation: self.segmentation.is_some(),
        }
    }

    /// Where the camera ray through `px` meets the horizontal world plane at height `z`; `None`
    /// without extrinsics, or when the ray runs parallel to the plane or meets it behind the
    /// camera.
    pub fn ray_at_height(&self, px: PixelPoint, z: f64) -> Option<Point3<f64>> {
        let ext = self.extrinsics?;
        let origin = ext * Point3::origin();
        let dir = ext * self.intrinsics.unproject(px, 1.0) - origin;
        if dir.z.abs() < 1e-9 {
            return None;
        }
        let t = (z - origin.z) / dir.z;
        (t > 0.0).then(|| origin + dir * t)
    }

    /// The world point seen at `px` with depth from this frame; needs depth and extrinsics.
    pub fn world_point(&self, px: PixelPoint, depth: f32) -> Option<Point3<f64>> {
        let cam = self.intrinsics.unproject(px, depth as f64);
        self.extrinsics.map(|t| t * cam)
    }
}

/// Which images a capture must carry: what a tracker or policy reads from a frame, so a camera
/// renders (or decodes, or sends) nothing more.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Channels {
    /// The colour image.
    pub rgb: bool,
    /// Depth in metres.
    pub depth: bool,
    /// Per-pixel object ids (simulation only).
    pub segmentation: bool,
}

impl Channels {
    /// Everything a camera can give: what a reader that declares nothing gets.
    pub const ALL: Channels = Channels {
        rgb: true,
        depth: true,
        segmentation: true,
    };
    /// Nothing.
    pub const NONE: Channels = Channels {
        rgb: false,
        depth: false,
        segmentation: false,
    };
    /// The colour image only.
    pub const RGB: Channels = Channels {
        rgb: true,
        ..Channels::NONE
    };
    /// Depth only.
    pub const DEPTH: Channels = Channels {
        depth: true,
        ..Channels::NONE
    };
    /// Segmentation only.
    pub const SEGMENTATION: Channels = Channels {
        segmentation: true,
        ..Channels::NONE
    };

    /// What either needs.
    pub const fn union(self, other: Channels) -> Channels {
        Channels {
            rgb: self.rgb || other.rgb,
            depth: self.depth || other.depth,
            segmentation: self.segmentation || other.segmentation,
        }
    }

    /// What both have.
    pub const fn intersection(self, other: Channels) -> Channels {
        Channels {
            rgb: self.rgb && other.rgb,
            depth: self.depth && other.depth,
            segmentation: self.segmentation && other.segmentation,
        }
    }
}

impl std::fmt::Display for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = [
            (self.rgb, "rgb"),
            (self.depth, "depth"),
            (self.segmentation, "segmentation"),
        ]
        .into_iter()
        .filter_map(|(on, n)| on.then_some(n))
        .collect();
        if names.is_empty() {
            f.write_str("nothing")
        } else {
            f.write_str(&names.join(" + "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_round_trip() {
        let k = Intrinsics::from_fovy(320, 240, 55.0);
        let p = Point3::new(0.1, -0.05, 0.7);
        let px = k.project(&p).unwrap();
        let back = k.unproject(px, 0.7);
        assert!((back - p).norm() < 1e-6);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn a_ray_meets_the_table_below_a_downward_camera() {
        let mut f = Frame::from_rgb("c", 0, image::RgbImage::new(101, 81));
        assert!(
            f.ray_at_height(PixelPoint::new(50.0, 40.0), 0.0).is_none(),
            "no pose"
        );
        // 1 m above the origin, looking straight down (camera z = world -z).
        let down = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::x_axis(),
            std::f64::consts::PI,
        );
        f.extrinsics = Some(Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 1.0),
            down,
        ));
        let p = f.ray_at_height(PixelPoint::new(50.0, 40.0), 0.0).unwrap();
        assert!(p.coords.norm() < 1e-9, "{p:?}");
        assert!(
            f.ray_at_height(PixelPoint::new(50.0, 40.0), 2.0).is_none(),
            "behind the camera"
        );
    }

    #[test]
    fn depth_median_ignores_invalid() {
        let d = DepthMap::new(2, 2, vec![0.5, f32::NAN, 0.0, 0.7]).unwrap();
        let all = BinaryMask::from_bools(2, 2, &[true; 4]).unwrap();
        assert_eq!(d.median_in(&all), Some(0.7));
        assert!(DepthMap::new(2, 2, vec![0.0; 3]).is_err());
    }
}
