//! Masks: [`BinaryMask`] for one region, [`GoalMask`] for the paper's unified pick-and-place mask.
//!
//! A [`GoalMask`] is an H×W 8-bit image whose pixels are exactly 0 (else), 127 (pick target) or
//! 255 (place target). It is built only through validated constructors, so every value that exists
//! is well formed: code downstream never re-checks.

use std::fmt;
use std::io::Cursor;

use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind, Result};

mod kernels;
use kernels::{Pixels, count_where, inter_union, moments};

/// Pixel value of the pick target in a [`GoalMask`].
pub const PICK_VALUE: u8 = 127;
/// Pixel value of the place target in a [`GoalMask`].
pub const PLACE_VALUE: u8 = 255;

/// Which region of a [`GoalMask`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskRole {
    /// The object to pick (value 127).
    Pick,
    /// Where it goes (value 255).
    Place,
}

impl MaskRole {
    /// The pixel value that encodes this role.
    pub fn value(self) -> u8 {
        match self {
            MaskRole::Pick => PICK_VALUE,
            MaskRole::Place => PLACE_VALUE,
        }
    }
}

/// An axis-aligned pixel box, `x0..x1` × `y0..y1` (end exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BBox {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl BBox {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.x1 - self.x0
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.y1 - self.y0
    }
}

/// A pixel position `(x, y)` with sub-pixel precision (column, row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelPoint {
    /// Column.
    pub x: f32,
    /// Row.
    pub y: f32,
}

impl PixelPoint {
    /// A point at column `x`, row `y`.
    pub fn new(x: f32, y: f32) -> Self {
        PixelPoint { x, y }
    }

    /// Euclidean distance in pixels.
    pub fn distance(&self, other: &PixelPoint) -> f32 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

/// One region: H×W pixels, each in or out (stored as 0/1 bytes so loops vectorise).
#[derive(Clone, PartialEq, Eq)]
pub struct BinaryMask {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl fmt::Debug for BinaryMask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BinaryMask")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("area", &self.area())
            .field("bbox", &self.bbox())
            .finish()
    }
}

fn check_len(width: u32, height: u32, len: usize, what: &str) -> Result<()> {
    let expected = width as usize * height as usize;
    if len != expected {
        return Err(Error::perception(format!(
            "{what}: {len} pixels given for a {width}×{height} mask, which needs {expected}"
        )));
    }
    Ok(())
}

fn check_same_size(a: (u32, u32), b: (u32, u32), what: &str) -> Result<()> {
    if a != b {
        // A broken contract between backends (every mask has the frame's size), not a
        // perception failure to retry or replan around.
        return Err(Error::unexpected(format!(
            "{what}: mask sizes differ: {}×{} vs {}×{}",
            a.0, a.1, b.0, b.1
        )));
    }
    Ok(())
}

impl BinaryMask {
    /// An empty mask.
    pub fn empty(width: u32, height: u32) -> Self {
        BinaryMask {
            width,
            height,
            data: vec![0; width as usize * height as usize],
        }
    }

    /// A mask from row-major booleans; errors when the length does not match the size.
    pub fn from_bools(width: u32, height: u32, pixels: &[bool]) -> Result<Self> {
        check_len(width, height, pixels.len(), "BinaryMask::from_bools")?;
        Ok(BinaryMask {
            width,
            height,
            data: pixels.iter().map(|&b| b as u8).collect(),
        })
    }

    /// A mask of the pixels for which `f(x, y)` is true.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> bool) -> Self {
        let mut data = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y) as u8);
            }
        }
        BinaryMask {
            width,
            height,
            data,
        }
    }

    /// A filled rectangle `x0..x1` × `y0..y1`, clipped to the image.
    pub fn rect(width: u32, height: u32, b: BBox) -> Self {
        Self::from_fn(width, height, |x, y| {
            x >= b.x0 && x < b.x1 && y >= b.y0 && y < b.y1
        })
    }

    /// Mask width.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Mask height.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Whether pixel `(x, y)` is in the region (false outside the image).
    pub fn get(&self, x: u32, y: u32) -> bool {
        x < self.width && y < self.height && self.data[(y * self.width + x) as usize] != 0
    }

    /// Sets pixel `(x, y)`; ignored outside the image.
    pub fn set(&mut self, x: u32, y: u32, on: bool) {
        if x < self.width && y < self.height {
            self.data[(y * self.width + x) as usize] = on as u8;
        }
    }

    /// The raw 0/1 bytes, row-major.
    pub fn as_bytes(&self) -> &[u8] {
        &self.data
    }

    /// Number of pixels in the region.
    pub fn area(&self) -> usize {
        count_where(&self.data, |v| v != 0)
    }

    /// Whether the region has no pixel.
    pub fn is_empty(&self) -> bool {
        count_where(&self.data, |v| v != 0) == 0
    }

    /// Mean pixel position, or `None` when empty.
    pub fn centroid(&self) -> Option<PixelPoint> {
        moments(&self.data, self.width, Pixels::NonZero).centroid()
    }

    /// Tight bounding box, or `None` when empty.
    pub fn bbox(&self) -> Option<BBox> {
        moments(&self.data, self.width, Pixels::NonZero).bbox()
    }

    /// Intersection over union with another mask of the same size (0 when both are empty).
    pub fn iou(&self, other: &BinaryMask) -> Result<f32> {
        check_same_size(self.size(), other.size(), "BinaryMask::iou")?;
        let (inter, union) = inter_union(&self.data, &other.data, |v| v != 0, |v| v != 0);
        Ok(ratio(inter, union))
    }

    /// Number of pixels in both masks.
    pub fn intersection_area(&self, other: &BinaryMask) -> Result<usize> {
        check_same_size(self.size(), other.size(), "BinaryMask::intersection_area")?;
        Ok(inter_union(&self.data, &other.data, |v| v != 0, |v| v != 0).0)
    }

    /// The region moved by `(dx, dy)` pixels; what leaves the image is dropped.
    pub fn translated(&self, dx: i32, dy: i32) -> BinaryMask {
        let mut out = BinaryMask::empty(self.width, self.height);
        let w = self.width as i64;
        let h = self.height as i64;
        for y in 0..h {
            let ny = y + dy as i64;
            if ny < 0 || ny >= h {
                continue;
            }
            let src = &self.data[(y * w) as usize..((y + 1) * w) as usize];
            let dst = &mut out.data[(ny * w) as usize..((ny + 1) * w) as usize];
            let (sx0, dx0, n) = if dx >= 0 {
                (0, dx as i64, w - dx as i64)
            } else {
                (-(dx as i64), 0, w + dx as i64)
            };
            if n > 0 {
                dst[dx0 as usize..(dx0 + n) as usize]
                    .copy_from_slice(&src[sx0 as usize..(sx0 + n) as usize]);
            }
        }
        out
    }

    /// The region moved so that its centroid lands on `target` (rounded to whole pixels).
    pub fn moved_to(&self, target: PixelPoint) -> Result<BinaryMask> {
        let c = self
            .centroid()
            .ok_or_else(|| Error::perception("cannot move an empty mask"))?;
        Ok(self.translated(
            (target.x - c.x).round() as i32,
            (target.y - c.y).round() as i32,
        ))
    }

    /// The region shrunk by `radius` pixels (4-neighbourhood, applied `radius` times).
    pub fn eroded(&self, radius: u32) -> BinaryMask {
        let mut cur = self.clone();
        for _ in 0..radius {
            let prev = cur.clone();
            for y in 0..self.height {
                for x in 0..self.width {
                    if prev.get(x, y) {
                        let keep = x > 0
                            && y > 0
                            && prev.get(x - 1, y)
                            && prev.get(x + 1, y)
                            && prev.get(x, y - 1)
                            && prev.get(x, y + 1);
                        cur.set(x, y, keep);
                    }
                }
            }
        }
        cur
    }

    /// The region grown by `radius` pixels in every direction (a square neighbourhood: a
    /// pixel is set when any pixel within `radius` along both axes is), in two linear passes.
    pub fn dilated(&self, radius: u32) -> BinaryMask {
        if radius == 0 {
            return self.clone();
        }
        let (w, h, r) = (self.width as usize, self.height as usize, radius as usize);
        // Along rows, then along columns: a running count of set pixels in the window.
        let pass = |src: &[u8], len: usize, lines: usize, at: &dyn Fn(usize, usize) -> usize| {
            let mut out = vec![0u8; src.len()];
            for line in 0..lines {
                let mut count = 0usize;
                for i in 0..len.min(r) {
                    count += (src[at(line, i)] != 0) as usize;
                }
                for i in 0..len {
                    if i + r < len {
                        count += (src[at(line, i + r)] != 0) as usize;
                    }
                    if i > r {
                        count -= (src[at(line, i - r - 1)] != 0) as usize;
                    }
                    out[at(line, i)] = (count > 0) as u8;
                }
            }
            out
        };
        let rows = pass(&self.data, w, h, &|y, x| y * w + x);
        let data = pass(&rows, h, w, &|x, y| y * w + x);
        BinaryMask {
            width: self.width,
            height: self.height,
            data,
        }
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

fn ratio(inter: usize, union: usize) -> f32 {
    if union == 0 {
        0.0
    } else {
        inter as f32 / union as f32
    }
}

impl BinaryMask {
    /// Run-length form `WxH:v*n …` with `v` in {0, 1}, for journals.
    pub fn to_rle(&self) -> String {
        rle(self.width, self.height, &self.data, |v| {
            if v == 0 { '0' } else { '1' }
        })
    }

    /// Parses [`BinaryMask::to_rle`]'s form, checking the runs add up to the size.
    pub fn from_rle(s: &str) -> Result<Self> {
        let (width, height, data) = unrle(s, |v| match v {
            "0" => Some(0),
            "1" => Some(1),
            _ => None,
        })?;
        Ok(BinaryMask {
            width,
            height,
            data,
        })
    }
}

impl Serialize for BinaryMask {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_rle())
    }
}

impl<'de> Deserialize<'de> for BinaryMask {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        BinaryMask::from_rle(&s).map_err(serde::de::Error::custom)
    }
}

/// Decodes [`rle`]'s form: each run's symbol through `value`, the runs adding up to `W×H`.
/// The decoded bytes are only ever `value`'s, so callers need not check them again (journal
/// resume decodes every mask it replays; a second pass over each was a third of its time).
fn unrle(s: &str, value: impl Fn(&str) -> Option<u8>) -> Result<(u32, u32, Vec<u8>)> {
    let bad = |why: String| Error::new(ErrorKind::Perception, format!("bad mask RLE: {why}"));
    let (size, runs) = s
        .split_once(':')
        .ok_or_else(|| bad("missing `WxH:` prefix".into()))?;
    let (w, h) = size
        .split_once('x')
        .ok_or_else(|| bad(format!("size `{size}` is not WxH")))?;
    let w: u32 = w.parse().map_err(|_| bad(format!("width `{w}`")))?;
    let h: u32 = h.parse().map_err(|_| bad(format!("height `{h}`")))?;
    let len = w as usize * h as usize;
    let mut data = Vec::with_capacity(len);
    for run in runs.split_whitespace() {
        let (v, n) = run
            .split_once('*')
            .ok_or_else(|| bad(format!("run `{run}`")))?;
        let v = value(v).ok_or_else(|| bad(format!("value `{v}`")))?;
        let n: usize = n.parse().map_err(|_| bad(format!("count in `{run}`")))?;
        if data.len() + n > len {
            return Err(bad("runs exceed the mask size".into()));
        }
        data.resize(data.len() + n, v);
    }
    if data.len() != len {
        return Err(bad(format!(
            "runs cover {} of the {w}×{h} mask's {len} pixels",
            data.len()
        )));
    }
    Ok((w, h, data))
}

/// `WxH:` then `symbol*count` runs, the run-length form both mask types write.
fn rle(width: u32, height: u32, data: &[u8], symbol: impl Fn(u8) -> char) -> String {
    let mut s = format!("{width}x{height}:");
    let mut iter = data.iter().copied().peekable();
    let mut first = true;
    while let Some(v) = iter.next() {
        let mut n = 1usize;
        while iter.peek() == Some(&v) {
            iter.next();
            n += 1;
        }
        if !first {
            s.push(' ');
        }
        first = false;
        s.push(symbol(v));
        s.push('*');
        s.push_str(&n.to_string());
    }
    s
}

/// Who made a mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Provenance {
    /// A grounder (segmenter) proposed it.
    #[default]
    Grounder,
    /// A tracker propagated it to a new frame.
    Tracker,
    /// A human drew or corrected it.
    HumanEdit,
    /// Re-grounded from where the object is now after a failed step.
    Repair,
}

/// The unified 8-bit pick-and-place mask `M_k ∈ {0, 127, 255}^{H×W}`.
#[derive(Clone, PartialEq)]
pub struct GoalMask {
    width: u32,
    height: u32,
    data: Vec<u8>,
    /// Who made it.
    pub provenance: Provenance,
    /// How sure its maker is, in `[0, 1]`.
    pub confidence: f32,
    /// The [`Frame`](crate::frame::Frame) sequence number it was made on.
    pub frame_id: u64,
}

impl fmt::Debug for GoalMask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GoalMask")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("pick_area", &self.area(MaskRole::Pick))
            .field("place_area", &self.area(MaskRole::Place))
            .field("provenance", &self.provenance)
            .field("confidence", &self.confidence)
            .field("frame_id", &self.frame_id)
            .finish()
    }
}

impl GoalMask {
    /// A mask of already valid values, with the metadata every constructor starts from
    /// (a grounder's, full confidence, frame 0; [`GoalMask::with_meta`] changes it).
    fn grounded(width: u32, height: u32, data: Vec<u8>) -> Self {
        GoalMask {
            width,
            height,
            data,
            provenance: Provenance::Grounder,
            confidence: 1.0,
            frame_id: 0,
        }
    }

    /// Validates a row-major 8-bit image: the size must match and every pixel be 0, 127 or 255.
    ///
    /// The error names the first offending pixel and its value, or both sizes.
    pub fn from_gray(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        check_len(width, height, data.len(), "GoalMask::from_gray")?;
        if let Some(i) = data
            .iter()
            .position(|&v| v != 0 && v != PICK_VALUE && v != PLACE_VALUE)
        {
            let x = i as u32 % width.max(1);
            let y = i as u32 / width.max(1);
            return Err(Error::perception(format!(
                "GoalMask::from_gray: pixel ({x}, {y}) has value {}; a goal mask holds only 0, 127 (pick) and 255 (place)",
                data[i]
            )));
        }
        Ok(GoalMask::grounded(width, height, data))
    }

    /// Composes a goal mask from a pick region and a place region of the same size.
    ///
    /// Where the two overlap the pixel is pick: the object to grasp must stay whole.
    pub fn from_regions(pick: &BinaryMask, place: &BinaryMask) -> Result<Self> {
        check_same_size(pick.size(), place.size(), "GoalMask::from_regions")?;
        let data = pick
            .data
            .iter()
            .zip(&place.data)
            // Branch-free select on 0/1 bytes: pick wins, then place, else 0.
            .map(|(&p, &q)| (p * PICK_VALUE) | ((q * PLACE_VALUE) & !(p * PLACE_VALUE)))
            .collect();
        Ok(GoalMask::grounded(pick.width, pick.height, data))
    }

    /// The paper's composition: the place footprint is the pick region moved to `place_at`.
    ///
    /// The same mask as `from_regions(pick, &pick.moved_to(place_at)?)`, in one pass over the
    /// pick region's rows instead of three over the frame.
    pub fn compose(pick: &BinaryMask, place_at: PixelPoint) -> Result<Self> {
        let m = moments(&pick.data, pick.width, Pixels::NonZero);
        let (Some(c), Some(b)) = (m.centroid(), m.bbox()) else {
            return Err(Error::perception("cannot move an empty mask"));
        };
        let (dx, dy) = (
            (place_at.x - c.x).round() as i64,
            (place_at.y - c.y).round() as i64,
        );
        let (w, h) = (pick.width as i64, pick.height as i64);
        let mut data = vec![0u8; pick.data.len()];
        // The footprint first, then the pick over it: where they overlap the pixel is pick.
        let (x0, x1) = ((b.x0 as i64).max(-dx), (b.x1 as i64).min(w - dx));
        for y in b.y0 as i64..b.y1 as i64 {
            let ny = y + dy;
            if ny < 0 || ny >= h || x0 >= x1 {
                continue;
            }
            let src = &pick.data[(y * w + x0) as usize..(y * w + x1) as usize];
            let dst = &mut data[(ny * w + x0 + dx) as usize..(ny * w + x1 + dx) as usize];
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = s * PLACE_VALUE;
            }
        }
        for y in b.y0 as i64..b.y1 as i64 {
            let row = (y * w) as usize;
            let span = row + b.x0 as usize..row + b.x1 as usize;
            for (d, &s) in data[span.clone()].iter_mut().zip(&pick.data[span]) {
                // Branch-free select on a 0/1 byte: pick, else what the footprint left.
                *d = (s * PICK_VALUE) | (*d & (s.wrapping_sub(1)));
            }
        }
        Ok(GoalMask::grounded(pick.width, pick.height, data))
    }

    /// Sets provenance, confidence and frame id in one go.
    pub fn with_meta(mut self, provenance: Provenance, confidence: f32, frame_id: u64) -> Self {
        self.provenance = provenance;
        self.confidence = confidence;
        self.frame_id = frame_id;
        self
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The raw 8-bit pixels, row-major.
    pub fn as_bytes(&self) -> &[u8] {
        &self.data
    }

    /// The region of one role as its own mask.
    pub fn region(&self, role: MaskRole) -> BinaryMask {
        let v = role.value();
        BinaryMask {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&p| (p == v) as u8).collect(),
        }
    }

    /// The pick region (value 127).
    pub fn pick(&self) -> BinaryMask {
        self.region(MaskRole::Pick)
    }

    /// The place region (value 255).
    pub fn place(&self) -> BinaryMask {
        self.region(MaskRole::Place)
    }

    /// Number of pixels of a role.
    pub fn area(&self, role: MaskRole) -> usize {
        let v = role.value();
        count_where(&self.data, |p| p == v)
    }

    /// Mean pixel position of a role, or `None` when that region is empty.
    pub fn centroid(&self, role: MaskRole) -> Option<PixelPoint> {
        let v = role.value();
        moments(&self.data, self.width, Pixels::Equal(v)).centroid()
    }

    /// Bounding box of a role, or `None` when that region is empty.
    pub fn bbox(&self, role: MaskRole) -> Option<BBox> {
        let v = role.value();
        moments(&self.data, self.width, Pixels::Equal(v)).bbox()
    }

    /// IoU of one role's region with a binary mask of the same size.
    pub fn iou(&self, role: MaskRole, other: &BinaryMask) -> Result<f32> {
        check_same_size(self.size(), other.size(), "GoalMask::iou")?;
        let v = role.value();
        let (i, u) = inter_union(&self.data, &other.data, |p| p == v, |q| q != 0);
        Ok(ratio(i, u))
    }

    /// IoU of the same role in two goal masks of the same size.
    pub fn iou_with(&self, role: MaskRole, other: &GoalMask) -> Result<f32> {
        check_same_size(self.size(), other.size(), "GoalMask::iou_with")?;
        let v = role.value();
        let (i, u) = inter_union(&self.data, &other.data, |p| p == v, |q| q == v);
        Ok(ratio(i, u))
    }

    /// Blends the mask over an RGB frame for review: pick in orange, place in cyan, outlines solid.
    pub fn overlay(&self, rgb: &image::RgbImage) -> Result<image::RgbImage> {
        check_same_size(self.size(), rgb.dimensions(), "GoalMask::overlay")?;
        let mut out = rgb.clone();
        let w = self.width;
        let at = |x: u32, y: u32| self.data[(y * w + x) as usize];
        for (x, y, px) in out.enumerate_pixels_mut() {
            let v = at(x, y);
            if v == 0 {
                continue;
            }
            let colour = if v == PICK_VALUE {
                crate::picture::PICK_RGB
            } else {
                crate::picture::PLACE_RGB
            };
            let edge = x == 0
                || y == 0
                || x + 1 == self.width
                || y + 1 == self.height
                || at(x - 1, y) != v
                || at(x + 1, y) != v
                || at(x, y - 1) != v
                || at(x, y + 1) != v;
            let alpha = if edge { 1.0 } else { 0.45 };
            for (p, &c) in px.0.iter_mut().zip(&colour) {
                *p = (*p as f32 * (1.0 - alpha) + c as f32 * alpha) as u8;
            }
        }
        Ok(out)
    }

    /// Encodes as an 8-bit grayscale PNG (lossless: decoding gives the same pixels).
    pub fn to_png(&self) -> Result<Vec<u8>> {
        let img = image::GrayImage::from_raw(self.width, self.height, self.data.clone())
            .ok_or_else(|| Error::unexpected("GoalMask buffer does not match its size"))?;
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
            .map_err(|e| Error::backend("encoding a goal mask as PNG failed").with_source(e))?;
        Ok(out)
    }

    /// Decodes an 8-bit grayscale PNG and validates it like [`GoalMask::from_gray`].
    pub fn from_png(bytes: &[u8]) -> Result<Self> {
        let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
            .map_err(|e| Error::perception("not a readable PNG goal mask").with_source(e))?;
        let gray = match img {
            image::DynamicImage::ImageLuma8(g) => g,
            other => {
                return Err(Error::perception(format!(
                    "a goal mask PNG must be 8-bit grayscale, found {:?}",
                    other.color()
                )));
            }
        };
        let (w, h) = gray.dimensions();
        Self::from_gray(w, h, gray.into_raw())
    }

    /// A compact run-length form for logs and journals: `WxH:` then `value*count` runs.
    ///
    /// Values are written as `0`, `p` (pick) and `P` (place), e.g. `4x2:0*3 p*2 P*3`.
    pub fn to_rle(&self) -> String {
        rle(self.width, self.height, &self.data, |v| match v {
            PICK_VALUE => 'p',
            PLACE_VALUE => 'P',
            _ => '0',
        })
    }

    /// Parses [`GoalMask::to_rle`]'s form back, checking the runs add up to the size.
    pub fn from_rle(s: &str) -> Result<Self> {
        let (width, height, data) = unrle(s, |v| match v {
            "0" => Some(0),
            "p" => Some(PICK_VALUE),
            "P" => Some(PLACE_VALUE),
            _ => None,
        })?;
        Ok(GoalMask::grounded(width, height, data))
    }
}

#[derive(Serialize, Deserialize)]
struct GoalMaskWire {
    rle: String,
    provenance: Provenance,
    confidence: f32,
    frame_id: u64,
}

impl Serialize for GoalMask {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        GoalMaskWire {
            rle: self.to_rle(),
            provenance: self.provenance,
            confidence: self.confidence,
            frame_id: self.frame_id,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for GoalMask {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let w = GoalMaskWire::deserialize(d)?;
        let m = GoalMask::from_rle(&w.rle).map_err(serde::de::Error::custom)?;
        Ok(m.with_meta(w.provenance, w.confidence, w.frame_id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilation_grows_by_the_radius_and_agrees_with_brute_force() {
        let mut m = BinaryMask::empty(30, 20);
        m.set(0, 0, true);
        m.set(10, 10, true);
        m.set(29, 19, true);
        m.set(12, 10, true);
        for r in 0..4u32 {
            let d = m.dilated(r);
            for y in 0..20u32 {
                for x in 0..30u32 {
                    let near = (0..20u32).any(|v| {
                        (0..30u32).any(|u| m.get(u, v) && u.abs_diff(x) <= r && v.abs_diff(y) <= r)
                    });
                    assert_eq!(d.get(x, y), near, "r {r} at ({x}, {y})");
                }
            }
        }
        assert_eq!(
            square(40, 40, 10, 10, 5).dilated(2).bbox().unwrap().width(),
            9
        );
    }

    fn square(w: u32, h: u32, x0: u32, y0: u32, s: u32) -> BinaryMask {
        BinaryMask::rect(
            w,
            h,
            BBox {
                x0,
                y0,
                x1: x0 + s,
                y1: y0 + s,
            },
        )
    }

    #[test]
    fn rejects_other_values_naming_the_pixel() {
        let mut data = vec![0u8; 12];
        data[7] = 126;
        let err = GoalMask::from_gray(4, 3, data).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Perception);
        let msg = err.to_string();
        assert!(msg.contains("pixel (3, 1)"), "{msg}");
        assert!(msg.contains("value 126"), "{msg}");
    }

    #[test]
    fn rejects_wrong_sizes_naming_both() {
        let err = GoalMask::from_gray(4, 3, vec![0; 11]).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("11 pixels") && msg.contains("4×3") && msg.contains("12"),
            "{msg}"
        );
        let err =
            GoalMask::from_regions(&BinaryMask::empty(4, 3), &BinaryMask::empty(3, 4)).unwrap_err();
        assert!(err.to_string().contains("4×3 vs 3×4"), "{err}");
    }

    #[test]
    fn png_round_trip_is_exact() {
        let pick = square(64, 48, 5, 5, 10);
        let m = GoalMask::compose(&pick, PixelPoint::new(40.0, 30.0)).unwrap();
        let png = m.to_png().unwrap();
        let back = GoalMask::from_png(&png).unwrap();
        assert_eq!(back.as_bytes(), m.as_bytes());
        assert_eq!(back.size(), m.size());
    }

    #[test]
    fn png_of_rgb_or_bad_values_is_rejected() {
        let img = image::GrayImage::from_raw(2, 1, vec![0, 3]).unwrap();
        let mut png = Vec::new();
        img.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        assert!(
            GoalMask::from_png(&png)
                .unwrap_err()
                .to_string()
                .contains("value 3")
        );
        let rgb = image::RgbImage::new(2, 2);
        let mut png = Vec::new();
        rgb.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        assert!(
            GoalMask::from_png(&png)
                .unwrap_err()
                .to_string()
                .contains("grayscale")
        );
    }

    #[test]
    fn compose_moves_the_footprint_and_views_agree() {
        let pick = square(64, 48, 5, 5, 10);
        let m = GoalMask::compose(&pick, PixelPoint::new(40.5, 30.5)).unwrap();
        assert_eq!(m.area(MaskRole::Pick), 100);
        assert_eq!(m.area(MaskRole::Place), 100);
        let c = m.centroid(MaskRole::Place).unwrap();
        assert!(
            (c.x - 40.5).abs() < 0.51 && (c.y - 30.5).abs() < 0.51,
            "{c:?}"
        );
        assert_eq!(m.pick(), pick);
        assert_eq!(
            m.bbox(MaskRole::Pick),
            Some(BBox {
                x0: 5,
                y0: 5,
                x1: 15,
                y1: 15
            })
        );
        assert!((m.iou(MaskRole::Pick, &pick).unwrap() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn compose_is_from_regions_of_the_moved_pick_everywhere_including_the_borders() {
        let shapes = [
            square(64, 48, 10, 10, 6),
            square(64, 48, 0, 0, 9),
            square(64, 48, 55, 40, 8),
            BinaryMask::from_fn(70, 33, |x, y| (x * 7 + y * 3) % 11 == 0 && x > 20),
        ];
        for pick in &shapes {
            let (w, h) = (pick.width() as f32, pick.height() as f32);
            for at in [
                PixelPoint::new(w / 2.0, h / 2.0),
                PixelPoint::new(0.0, 0.0),
                PixelPoint::new(w - 1.0, h - 1.0),
                PixelPoint::new(-30.0, h + 40.0),
                PixelPoint::new(13.4, 17.6),
                pick.centroid().unwrap(),
            ] {
                let want = GoalMask::from_regions(pick, &pick.moved_to(at).unwrap()).unwrap();
                let got = GoalMask::compose(pick, at).unwrap();
                assert_eq!(got.as_bytes(), want.as_bytes(), "{pick:?} to {at:?}");
            }
        }
        assert!(GoalMask::compose(&BinaryMask::empty(8, 8), PixelPoint::new(1.0, 1.0)).is_err());
    }

    #[test]
    fn overlap_keeps_pick() {
        let pick = square(20, 20, 0, 0, 10);
        let place = square(20, 20, 5, 5, 10);
        let m = GoalMask::from_regions(&pick, &place).unwrap();
        assert_eq!(m.area(MaskRole::Pick), 100);
        assert_eq!(m.area(MaskRole::Place), 100 - 25);
    }

    #[test]
    fn iou_of_half_overlap() {
        let a = square(20, 20, 0, 0, 10);
        let b = square(20, 20, 5, 0, 10);
        let iou = a.iou(&b).unwrap();
        assert!((iou - 50.0 / 150.0).abs() < 1e-6, "{iou}");
        assert_eq!(a.iou(&BinaryMask::empty(20, 20)).unwrap(), 0.0);
    }

    #[test]
    fn rle_round_trip_and_errors() {
        let pick = square(16, 8, 1, 1, 3);
        let m = GoalMask::compose(&pick, PixelPoint::new(10.0, 4.0)).unwrap();
        let rle = m.to_rle();
        assert!(rle.starts_with("16x8:0*"), "{rle}");
        assert_eq!(GoalMask::from_rle(&rle).unwrap().as_bytes(), m.as_bytes());
        assert!(GoalMask::from_rle("2x2:0*5").is_err());
        assert!(GoalMask::from_rle("2x2:0*3").is_err());
        assert!(GoalMask::from_rle("2x2:q*4").is_err());
        assert!(
            GoalMask::from_rle("2x2:1*4").is_err(),
            "binary symbols are not goal ones"
        );
        let b = m.pick();
        assert_eq!(BinaryMask::from_rle(&b.to_rle()).unwrap(), b);
        assert!(BinaryMask::from_rle("2x2:p*4").is_err());
        assert!(BinaryMask::from_rle("2x2:1*3").is_err());
        assert!(BinaryMask::from_rle("2x2:1*2 0*3").is_err());
        let json = serde_json::to_string(&m).unwrap();
        let back: GoalMask = serde_json::from_str(&json).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn translation_clips_at_the_border() {
        let a = square(10, 10, 7, 7, 3);
        assert_eq!(a.translated(2, 0).area(), 3);
        assert_eq!(a.translated(-7, -7).area(), 9);
        assert_eq!(a.translated(5, 5).area(), 0);
    }

    #[test]
    fn overlay_marks_pixels() {
        let pick = square(8, 8, 1, 1, 2);
        let m = GoalMask::compose(&pick, PixelPoint::new(6.0, 6.0)).unwrap();
        let rgb = image::RgbImage::new(8, 8);
        let o = m.overlay(&rgb).unwrap();
        assert_eq!(o.get_pixel(1, 1).0, [255, 140, 0]);
        assert_eq!(o.get_pixel(0, 7).0, [0, 0, 0]);
        assert!(m.overlay(&image::RgbImage::new(4, 4)).is_err());
    }
}
