//! `[tracker] kind = "tabletop"`: follows the picked object from RGB-D alone.
//!
//! Each frame, the object is searched for in a window around where it was last seen (grown by
//! its motion and by every frame it stayed unseen): the pixels that stand above the table plane
//! (depth) and have the object's colour (its face colour's chromaticity, with a wide brightness
//! band for shaded sides), split into 3-D connected regions as the proposals are. The region
//! that overlaps the prediction most (or, with no overlap, lies nearest it) is the object; its
//! holes (the printed symbol, dark like the gripper) are closed. While the gripper holds the
//! object, what it leaves visible is still the object's colour above the table, so the track
//! follows the carry; after release the object stands again and is found the same way.
//!
//! It never drifts onto something else silently: fewer pixels than `min_fraction` of the
//! object's first area is `Track::Lost`, and the returned mask carries a confidence (the seen
//! share of that area, at most 1) in its metadata. After a loss the window keeps growing until
//! it covers the frame. Two gates keep the track on its object when others look alike (the
//! operator cubes share one colour): a region centred where another object stood when the
//! track started is that object, and the object's centre cannot jump more than `max_jump` per
//! frame (more for every frame it stayed unseen).

use ace_core::{
    BBox, BackendInfo, BinaryMask, Channels, Error, ErrorKind, Frame, GoalMask, PixelPoint,
    Provenance, Result, Track, Tracker,
};
use async_trait::async_trait;
use nalgebra::{Isometry3, Point3};
use serde::Deserialize;

use super::proposals::{ProposalConfig, components, propose};

/// `[tracker] kind = "tabletop"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TabletopTrackerConfig {
    /// Height of the table plane in the world frame, metres.
    pub table_z: f64,
    /// A point this far above the table belongs to an object, metres.
    pub min_height: f64,
    /// Neighbouring points further apart than this belong to different objects, metres.
    pub max_step: f64,
    /// How far beyond the last box the object is searched for, pixels; the margin grows by this
    /// for every frame the object stayed unseen.
    pub search_px: u32,
    /// Largest chromaticity distance (L1 over r/(r+g+b), g/(r+g+b)) from the object's colour.
    pub chroma_tolerance: f32,
    /// Brightness range, as a ratio of the object's face brightness, that still matches (shaded
    /// side faces are darker, lit ones brighter).
    pub brightness: [f32; 2],
    /// A region smaller than this share of the object's first area is not the object.
    pub min_fraction: f32,
    /// Farthest the object's centre may move between two tracked frames, metres (a carry
    /// moves it a few centimetres per frame); the bound grows by this for every frame the
    /// object stayed unseen.
    pub max_jump: f64,
}

impl Default for TabletopTrackerConfig {
    fn default() -> Self {
        TabletopTrackerConfig {
            table_z: 0.0,
            min_height: 0.004,
            max_step: 0.012,
            search_px: 16,
            chroma_tolerance: 0.06,
            brightness: [0.35, 1.8],
            min_fraction: 0.15,
            max_jump: 0.05,
        }
    }
}

/// The object's colour: chromaticity and brightness (r + g + b) of its face.
#[derive(Debug, Clone, Copy)]
struct Colour {
    r: f32,
    g: f32,
    sum: f32,
    /// The chromaticity distance that still matches, narrowed at the start when other things
    /// in view share the colour.
    tolerance: f32,
}

/// What the tracker knows between frames.
#[derive(Debug, Clone)]
struct State {
    place: BinaryMask,
    colour: Colour,
    first_area: usize,
    last: BinaryMask,
    last_box: BBox,
    velocity: (f32, f32),
    unseen: u32,
    /// The object's centre (the mean of its points) when last seen, world frame.
    centre: Option<Point3<f64>>,
    /// Centres of the other objects at the start, which stand still while this one moves: a
    /// region there is that object, however alike it looks (operators share one colour).
    others: Vec<Point3<f64>>,
}

/// The pixel tracker.
#[derive(Debug)]
pub struct TabletopTracker {
    cfg: TabletopTrackerConfig,
    state: Option<State>,
}

impl TabletopTracker {
    /// A tracker with its config (checked).
    ///
    /// # Errors
    /// `ConfigInvalid` naming the key when a value is out of range.
    pub fn new(cfg: TabletopTrackerConfig) -> Result<Self> {
        let bad = |key: &str, why: &str| {
            Err(Error::config(format!(
                "[tracker] kind = \"tabletop\": `{key}` {why}"
            )))
        };
        if !(cfg.min_height > 0.0 && cfg.max_step > 0.0) {
            return bad("min_height` and `max_step", "must be positive metres");
        }
        if !(cfg.chroma_tolerance > 0.0 && cfg.chroma_tolerance < 1.0) {
            return bad("chroma_tolerance", "must be in (0, 1)");
        }
        if !(cfg.brightness[0] >= 0.0 && cfg.brightness[0] < 1.0 && cfg.brightness[1] > 1.0) {
            return bad("brightness", "must be [low < 1, high > 1]");
        }
        if !(cfg.min_fraction > 0.0 && cfg.min_fraction <= 1.0) {
            return bad("min_fraction", "must be in (0, 1]");
        }
        if cfg.search_px == 0 {
            return bad("search_px", "must be at least 1");
        }
        if !(cfg.max_jump.is_finite() && cfg.max_jump > 0.0) {
            return bad("max_jump", "must be positive metres");
        }
        Ok(TabletopTracker { cfg, state: None })
    }
}

/// The frame's depth and camera pose, or why the tracker cannot work on it.
fn geometry(frame: &Frame) -> Result<(&ace_core::DepthMap, Isometry3<f64>)> {
    let depth = frame.depth.as_ref().ok_or_else(|| {
        Error::unsupported("the tabletop tracker needs depth: enable it on the camera")
    })?;
    let ext = frame
        .extrinsics
        .ok_or_else(|| Error::unsupported("the tabletop tracker needs the camera's extrinsics"))?;
    Ok((depth, ext))
}

/// The object's face colour: the median chromaticity and brightness of its lit pixels (the
/// printed symbol and shadows are dark and left out).
fn colour_of(rgb: &image::RgbImage, region: &BinaryMask) -> Option<Colour> {
    let (mut rs, mut gs, mut sums) = (Vec::new(), Vec::new(), Vec::new());
    for (i, &m) in region.as_bytes().iter().enumerate() {
        if m == 0 {
            continue;
        }
        let (x, y) = (i as u32 % region.width(), i as u32 / region.width());
        let p = rgb.get_pixel(x, y).0.map(f32::from);
        let s = p[0] + p[1] + p[2];
        if s >= DARK {
            rs.push(p[0] / s);
            gs.push(p[1] / s);
            sums.push(s);
        }
    }
    if sums.len() < 4 {
        return None;
    }
    let median = |mut v: Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    // The top face is the brightest part of a cube lit from above; its brightness is the
    // reference the sides are darker than.
    let mut bright = sums.clone();
    bright.sort_by(f32::total_cmp);
    let sum = bright[bright.len() * 3 / 4];
    Some(Colour {
        r: median(rs),
        g: median(gs),
        sum,
        tolerance: 0.0,
    })
}

/// r + g + b below this is too dark to have a colour (ink, shadow, the gripper's black).
const DARK: f32 = 60.0;

impl TabletopTracker {
    fn matches(&self, c: &Colour, p: [u8; 3]) -> bool {
        let p = p.map(f32::from);
        let s = p[0] + p[1] + p[2];
        if s < DARK {
            return false;
        }
        let ratio = s / c.sum;
        ratio >= self.cfg.brightness[0]
            && ratio <= self.cfg.brightness[1]
            && (p[0] / s - c.r).abs() + (p[1] / s - c.g).abs() <= c.tolerance
    }

    /// The widest chromaticity tolerance (up to the configured one) at which what else stands
    /// above the table in `frame` and shares the object's colour (the arm's yellow for a yellow
    /// cube) is at most a tenth of the object's own matching pixels.
    fn tolerance_for(&self, frame: &Frame, pick: &BinaryMask, c: Colour) -> Result<f32> {
        let points = super::proposals::world_points(frame)?;
        let near = pick.dilated(3);
        let (w, _) = frame.size();
        let mut own = Vec::new();
        let mut other = Vec::new();
        for ((i, px), point) in frame.colour()?.pixels().enumerate().zip(&points) {
            let (x, y) = (i as u32 % w, i as u32 / w);
            let Some(point) = point else { continue };
            if point.z - self.cfg.table_z < self.cfg.min_height {
                continue;
            }
            let p = px.0.map(f32::from);
            let s = p[0] + p[1] + p[2];
            let ratio = s / c.sum;
            if s < DARK || ratio < self.cfg.brightness[0] || ratio > self.cfg.brightness[1] {
                continue;
            }
            let dist = (p[0] / s - c.r).abs() + (p[1] / s - c.g).abs();
            if pick.get(x, y) {
                own.push(dist);
            } else if !near.get(x, y) {
                other.push(dist);
            }
        }
        let mut tol = self.cfg.chroma_tolerance;
        while tol > 0.015 {
            let mine = own.iter().filter(|&&d| d <= tol).count();
            let theirs = other.iter().filter(|&&d| d <= tol).count();
            if theirs * 10 <= mine {
                break;
            }
            tol *= 0.8;
        }
        Ok(tol)
    }

    /// The object's region on `frame`, searched in `window`, with its centre.
    fn find(
        &self,
        frame: &Frame,
        st: &State,
        window: BBox,
    ) -> Result<Option<(BinaryMask, Point3<f64>)>> {
        let (depth, ext) = geometry(frame)?;
        let rgb = frame.colour()?;
        let (ww, wh) = (window.width() as usize, window.height() as usize);
        let n = ww * wh;
        let mut points: Vec<Option<Point3<f64>>> = vec![None; n];
        let mut above = vec![false; n];
        let mut member = vec![false; n];
        for wy in 0..wh {
            for wx in 0..ww {
                let (x, y) = (window.x0 + wx as u32, window.y0 + wy as u32);
                let Some(d) = depth.at(x, y) else { continue };
                let p = ext
                    * frame
                        .intrinsics
                        .unproject(PixelPoint::new(x as f32, y as f32), f64::from(d));
                let i = wy * ww + wx;
                points[i] = Some(p);
                above[i] = p.z - self.cfg.table_z >= self.cfg.min_height;
                member[i] = above[i] && self.matches(&st.colour, rgb.get_pixel(x, y).0);
            }
        }
        let regions = components(&member, &points, ww, wh, self.cfg.max_step);
        let min_px = ((st.first_area as f32 * self.cfg.min_fraction).ceil() as usize).max(4);
        // The prediction: the last mask moved by the last motion.
        let (vx, vy) = st.velocity;
        let predicted = st.last.translated(vx.round() as i32, vy.round() as i32);
        let centre = predicted.centroid().or(st.last.centroid());
        let mut best: Option<(usize, f32, &Vec<usize>, Point3<f64>)> = None;
        for r in regions.iter().filter(|r| r.len() >= min_px) {
            let at = |i: usize| (window.x0 + (i % ww) as u32, window.y0 + (i / ww) as u32);
            let overlap = r
                .iter()
                .filter(|&&i| {
                    let (x, y) = at(i);
                    predicted.get(x, y)
                })
                .count();
            let n_r = r.len() as f64;
            let c3 = r.iter().fold(Point3::origin(), |acc: Point3<f64>, &i| {
                acc + points[i].expect("members have points").coords / n_r
            });
            if st.others.iter().any(|o| {
                (o.x - c3.x).hypot(o.y - c3.y) < STILL_XY_M && (o.z - c3.z).abs() < STILL_Z_M
            }) {
                continue;
            }
            if let Some(last) = st.centre
                && (c3 - last).norm() > self.cfg.max_jump * f64::from(st.unseen + 1)
            {
                continue;
            }
            let (sx, sy) = r.iter().fold((0.0, 0.0), |(a, b), &i| {
                let (x, y) = at(i);
                (a + x as f32, b + y as f32)
            });
            let c = PixelPoint::new(sx / r.len() as f32, sy / r.len() as f32);
            let distance = centre.map_or(0.0, |p| p.distance(&c));
            let better = match best {
                None => true,
                Some((o, d, _, _)) => overlap > o || (overlap == o && distance < d),
            };
            if better {
                best = Some((overlap, distance, r, c3));
            }
        }
        let Some((_, _, region, c3)) = best else {
            return Ok(None);
        };
        // Close the region's holes (the symbol's ink) within the pixels above the table.
        let mut local = vec![false; n];
        for &i in region {
            local[i] = true;
        }
        let closed = close(&local, ww, wh, 2);
        let (fw, fh) = frame.size();
        let mut mask = BinaryMask::empty(fw, fh);
        for (i, on) in closed.iter().enumerate() {
            if *on && above[i] {
                mask.set(
                    window.x0 + (i % ww) as u32,
                    window.y0 + (i / ww) as u32,
                    true,
                );
            }
        }
        Ok(Some((mask, c3)))
    }
}

/// A region whose centre is this close to where another object stood at the start (on the
/// table, metres) is that object.
const STILL_XY_M: f64 = 0.02;
/// … and this close in height, metres (the carried object passes above others).
const STILL_Z_M: f64 = 0.015;

/// Morphological closing (square structuring element of half-side `r`) of a local bitmap.
fn close(m: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    let dilate = |src: &[bool]| -> Vec<bool> {
        let mut out = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                if src[y * w + x] {
                    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                        for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                            out[yy * w + xx] = true;
                        }
                    }
                }
            }
        }
        out
    };
    let grown = dilate(m);
    // Erosion of the grown bitmap; beyond the window counts as on, so closing only adds pixels.
    let mut out = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = (y.saturating_sub(r)..(y + r + 1).min(h))
                .all(|yy| (x.saturating_sub(r)..(x + r + 1).min(w)).all(|xx| grown[yy * w + xx]));
        }
    }
    out
}

/// `b` grown by `margin` on every side and shifted by `shift`, within a `w`×`h` frame.
fn window(b: BBox, margin: u32, shift: (f32, f32), w: u32, h: u32) -> BBox {
    let grow = |lo: u32, hi: u32, d: f32, max: u32| {
        let lo = (lo as f32 + d.min(0.0)).floor() as i64 - i64::from(margin);
        let hi = (hi as f32 + d.max(0.0)).ceil() as i64 + i64::from(margin);
        (
            lo.clamp(0, i64::from(max)) as u32,
            hi.clamp(0, i64::from(max)) as u32,
        )
    };
    let (x0, x1) = grow(b.x0, b.x1, shift.0, w);
    let (y0, y1) = grow(b.y0, b.y1, shift.1, h);
    BBox { x0, y0, x1, y1 }
}

#[async_trait]
impl Tracker for TabletopTracker {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "tabletop",
            "follows the object's colour above the table plane, from RGB-D only",
            [],
        )
    }

    fn reads(&self) -> Channels {
        Channels::RGB.union(Channels::DEPTH)
    }

    async fn start(&mut self, frame: &Frame, mask: &GoalMask) -> Result<()> {
        geometry(frame)?;
        let pick = mask.pick();
        let b = pick
            .bbox()
            .ok_or_else(|| Error::perception("cannot track an empty pick region"))?;
        let mut colour = colour_of(frame.colour()?, &pick).ok_or_else(|| {
            Error::perception("the pick region shows too few lit pixels to learn its colour")
        })?;
        colour.tolerance = self.tolerance_for(frame, &pick, colour)?;
        let cfg = ProposalConfig {
            table_z: self.cfg.table_z,
            min_height: self.cfg.min_height,
            max_step: self.cfg.max_step,
            ..ProposalConfig::default()
        };
        let mut others = Vec::new();
        let mut centre = None;
        for p in propose(frame, &cfg)? {
            if p.mask.iou(&pick)? < 0.3 {
                others.push(p.centre);
            } else if centre.is_none() {
                centre = Some(p.centre);
            }
        }
        self.state = Some(State {
            place: mask.place(),
            colour,
            first_area: pick.area(),
            last: pick,
            last_box: b,
            velocity: (0.0, 0.0),
            unseen: 0,
            centre,
            others,
        });
        Ok(())
    }

    async fn step(&mut self, frame: &Frame) -> Result<Track> {
        let st = self
            .state
            .as_ref()
            .ok_or_else(|| Error::new(ErrorKind::NotReady, "tracker not started"))?;
        let (w, h) = frame.size();
        if st.last.size() != (w, h) {
            return Err(Error::perception(format!(
                "the frame is {w}×{h}; tracking started on {}×{}",
                st.last.width(),
                st.last.height()
            )));
        }
        let margin = self.cfg.search_px.saturating_mul(st.unseen + 1);
        let win = window(st.last_box, margin, st.velocity, w, h);
        let found = if win.width() == 0 || win.height() == 0 {
            None
        } else {
            self.find(frame, st, win)?
        };
        let st = self.state.as_mut().expect("checked above");
        let Some((found, c3)) = found.filter(|(m, _)| !m.is_empty()) else {
            st.unseen += 1;
            st.velocity = (0.0, 0.0);
            return Ok(Track::Lost);
        };
        let (old, new) = (st.last.centroid(), found.centroid());
        // A centroid shift is motion only when the view is about as large as before; under a
        // closing gripper it is the occlusion moving, and predicting from it led the search
        // onto the jaw.
        let steady = {
            let r = found.area() as f32 / st.last.area().max(1) as f32;
            (0.7..=1.4).contains(&r)
        };
        st.velocity = match (old, new, st.unseen, steady) {
            (Some(a), Some(b), 0, true) => (b.x - a.x, b.y - a.y),
            _ => (0.0, 0.0),
        };
        st.unseen = 0;
        st.centre = Some(c3);
        st.last_box = found.bbox().expect("not empty");
        let seen = (found.area() as f32 / st.first_area as f32).min(1.0);
        st.last = found.clone();
        let mask = GoalMask::from_regions(&found, &st.place)?.with_meta(
            Provenance::Tracker,
            seen,
            frame.sequence,
        );
        Ok(Track::Visible { mask })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closing_fills_a_hole_and_keeps_the_region() {
        let (w, h) = (12, 12);
        let mut m = vec![false; w * h];
        for y in 3..9 {
            for x in 3..9 {
                m[y * w + x] = !(x == 5 && y == 5);
            }
        }
        let c = close(&m, w, h, 2);
        assert!(c[5 * w + 5]);
        assert_eq!(c.iter().filter(|&&b| b).count(), 36);
    }

    #[test]
    fn the_window_grows_and_follows_the_motion() {
        let b = BBox {
            x0: 10,
            y0: 10,
            x1: 20,
            y1: 20,
        };
        let w = window(b, 5, (4.0, -3.0), 100, 100);
        assert_eq!((w.x0, w.y0, w.x1, w.y1), (5, 2, 29, 25));
        let w = window(b, 500, (0.0, 0.0), 100, 100);
        assert_eq!((w.x0, w.y0, w.x1, w.y1), (0, 0, 100, 100));
    }

    #[test]
    fn bad_keys_are_named() {
        let cfg = TabletopTrackerConfig {
            min_fraction: 0.0,
            ..Default::default()
        };
        let e = TabletopTracker::new(cfg).unwrap_err();
        assert!(e.to_string().contains("min_fraction"), "{e}");
    }
}
