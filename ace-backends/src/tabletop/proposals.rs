//! Object proposals from one RGB-D frame, without any simulator input: every pixel whose depth
//! puts it above the table plane, split into connected regions, kept when the region's size in
//! the world is that of a tabletop object (not the arm, not a speck of noise).
//!
//! The table is the plane `z = table_z` of the camera's calibrated world frame (the frame's
//! extrinsics). A pixel belongs to an object when the point its depth reading gives stands at
//! least `min_height` above that plane; neighbours (4-connected) whose points are within
//! `max_step` of each other belong to the same object, so two objects that touch in the image
//! but stand apart in depth are two proposals.

use ace_core::{BinaryMask, Error, Frame, PixelPoint, Result};
use nalgebra::Point3;
use serde::Deserialize;

/// `[grounder.proposals]` keys: what counts as a tabletop object.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ProposalConfig {
    /// Height of the table plane in the world frame, metres.
    pub table_z: f64,
    /// A point this far above the table is part of an object, metres (depth noise and the
    /// table's own texture stay below it).
    pub min_height: f64,
    /// Neighbouring points further apart than this are different objects, metres.
    pub max_step: f64,
    /// Regions with fewer pixels are noise.
    pub min_pixels: usize,
    /// Largest horizontal extent of an object, metres (the arm is larger).
    pub max_extent: f64,
    /// Highest top of an object above the table, metres (the arm stands taller).
    pub max_top: f64,
}

impl Default for ProposalConfig {
    fn default() -> Self {
        ProposalConfig {
            table_z: 0.0,
            min_height: 0.004,
            max_step: 0.012,
            min_pixels: 12,
            max_extent: 0.06,
            max_top: 0.045,
        }
    }
}

/// One region that looks like an object standing on the table.
#[derive(Debug, Clone)]
pub struct Proposal {
    /// Its pixels.
    pub mask: BinaryMask,
    /// The mean of its points, world frame, metres.
    pub centre: Point3<f64>,
    /// Its highest point above the table, metres.
    pub top: f64,
    /// Its horizontal extent (the larger side of its world bounding box), metres.
    pub extent: f64,
    /// Its top face, where the classifier looks.
    pub face: TopFace,
}

/// The top face of a proposal, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopFace {
    /// Centre of the face, metres (its height is the proposal's highest point).
    pub centre: Point3<f64>,
    /// Its yaw, radians in [−π/4, π/4) (a square's yaw up to quarter turns).
    pub yaw: f64,
    /// The larger side of the face along its own axes, metres.
    pub side: f64,
}

impl Proposal {
    /// Its image centroid.
    pub fn centroid(&self) -> PixelPoint {
        self.mask
            .centroid()
            .expect("a proposal has at least min_pixels pixels")
    }
}

/// The world point of every pixel with a depth reading (row-major; `None` without one).
pub fn world_points(frame: &Frame) -> Result<Vec<Option<Point3<f64>>>> {
    let depth = frame.depth.as_ref().ok_or_else(|| {
        Error::unsupported("tabletop proposals need depth: enable it on the camera")
    })?;
    let ext = frame
        .extrinsics
        .ok_or_else(|| Error::unsupported("tabletop proposals need the camera's extrinsics"))?;
    let (w, h) = frame.size();
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            out.push(depth.at(x, y).map(|d| {
                ext * frame
                    .intrinsics
                    .unproject(PixelPoint::new(x as f32, y as f32), f64::from(d))
            }));
        }
    }
    Ok(out)
}

/// Every proposal in the frame, largest first.
///
/// # Errors
/// [`ace_core::ErrorKind::Unsupported`] when the frame has no depth or no extrinsics.
pub fn propose(frame: &Frame, cfg: &ProposalConfig) -> Result<Vec<Proposal>> {
    let (w, h) = frame.size();
    let (w, h) = (w as usize, h as usize);
    let points = world_points(frame)?;
    let above: Vec<bool> = points
        .iter()
        .map(|p| p.is_some_and(|p| p.z - cfg.table_z >= cfg.min_height))
        .collect();
    let mut out = Vec::new();
    for region_pixels in components(&above, &points, w, h, cfg.max_step) {
        for part in split_by_top_faces(&region_pixels, &points, w, h, cfg) {
            out.push(region(&part, &points, w, h, cfg));
        }
    }
    let mut kept: Vec<Proposal> = out
        .into_iter()
        .flatten()
        .filter(|p| p.extent <= cfg.max_extent && p.top <= cfg.max_top)
        .collect();
    kept.sort_by_key(|p| std::cmp::Reverse(p.mask.area()));
    Ok(kept)
}

/// The 4-connected regions of `member` pixels whose neighbouring points are within `max_step`
/// (every member pixel has a point).
pub(crate) fn components(
    member: &[bool],
    points: &[Option<Point3<f64>>],
    w: usize,
    h: usize,
    max_step: f64,
) -> Vec<Vec<usize>> {
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !member[start] || seen[start] {
            continue;
        }
        let mut pixels = Vec::new();
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            pixels.push(i);
            let p = points[i].expect("members have points");
            let (x, y) = (i % w, i / w);
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < w).then(|| i + 1),
                (y > 0).then(|| i - w),
                (y + 1 < h).then(|| i + w),
            ];
            for j in neighbours.into_iter().flatten() {
                if member[j]
                    && !seen[j]
                    && (points[j].expect("members have points") - p).norm() <= max_step
                {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        out.push(pixels);
    }
    out
}

/// Points within this of a region's highest point are its top faces, metres.
const TOP_BAND_M: f64 = 0.006;

/// Objects standing close together can join into one region through their side faces, but
/// their top faces stay apart: a region with two or more separate top faces is split, each of
/// its pixels going to the top face nearest it on the table.
fn split_by_top_faces(
    pixels: &[usize],
    points: &[Option<Point3<f64>>],
    w: usize,
    h: usize,
    cfg: &ProposalConfig,
) -> Vec<Vec<usize>> {
    let z = |i: usize| points[i].expect("region pixels have points").z;
    let top = pixels.iter().map(|&i| z(i)).fold(f64::MIN, f64::max);
    let mut member = vec![false; w * h];
    for &i in pixels {
        member[i] = z(i) >= top - TOP_BAND_M;
    }
    let faces: Vec<Vec<usize>> = components(&member, points, w, h, cfg.max_step.min(0.004))
        .into_iter()
        .filter(|f| f.len() >= cfg.min_pixels)
        .collect();
    if faces.len() < 2 {
        return vec![pixels.to_vec()];
    }
    let centres: Vec<(f64, f64)> = faces
        .iter()
        .map(|f| {
            let n = f.len() as f64;
            f.iter().fold((0.0, 0.0), |(x, y), &i| {
                let p = points[i].expect("region pixels have points");
                (x + p.x / n, y + p.y / n)
            })
        })
        .collect();
    let mut parts = vec![Vec::new(); faces.len()];
    for &i in pixels {
        let p = points[i].expect("region pixels have points");
        let k = (0..centres.len())
            .min_by(|&a, &b| {
                let d = |c: (f64, f64)| (c.0 - p.x).powi(2) + (c.1 - p.y).powi(2);
                d(centres[a]).total_cmp(&d(centres[b]))
            })
            .expect("two or more faces");
        parts[k].push(i);
    }
    // Every part must be object-sized; otherwise the "faces" were one object's (a tilted cube's
    // two upper edges, a sphere's cap) and the region stays whole.
    if parts.iter().any(|p| p.len() < 3 * cfg.min_pixels) {
        return vec![pixels.to_vec()];
    }
    parts
}

fn region(
    pixels: &[usize],
    points: &[Option<Point3<f64>>],
    w: usize,
    h: usize,
    cfg: &ProposalConfig,
) -> Option<Proposal> {
    if pixels.len() < cfg.min_pixels {
        return None;
    }
    let mut sum = nalgebra::Vector3::zeros();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut top = f64::MIN;
    for &i in pixels {
        let p = points[i].expect("region pixels have points");
        sum += p.coords;
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
        top = top.max(p.z - cfg.table_z);
    }
    let mut bits = vec![false; w * h];
    for &i in pixels {
        bits[i] = true;
    }
    let mask = BinaryMask::from_bools(w as u32, h as u32, &bits).ok()?;
    let top_z = top + cfg.table_z;
    let face_points: Vec<Point3<f64>> = pixels
        .iter()
        .map(|&i| points[i].expect("region pixels have points"))
        .filter(|p| p.z >= top_z - TOP_BAND_M)
        .collect();
    let yaw = crate::top_face::face_yaw(&face_points);
    let (u0, u1, v0, v1) = crate::top_face::extent_along(&face_points, yaw);
    let (c, s) = (yaw.cos(), yaw.sin());
    let (u, v) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
    Some(Proposal {
        mask,
        centre: Point3::from(sum / pixels.len() as f64),
        top,
        extent: (x1 - x0).max(y1 - y0),
        face: TopFace {
            centre: Point3::new(c * u - s * v, s * u + c * v, top_z),
            yaw,
            side: (u1 - u0).max(v1 - v0),
        },
    })
}
