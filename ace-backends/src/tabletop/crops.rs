//! The classifier's view of a proposal: its top face seen straight from above, in the face's
//! own frame. The dataset generator writes exactly these crops, so what the model is trained on
//! is what it sees at run time.
//!
//! Why rectify instead of cropping the image: a cube turned on the table turns its symbol, and
//! seen obliquely it is also foreshortened. Sampling the face along its own edges (its yaw is
//! known up to quarter turns) takes away the camera's pose and all but four orientations of the
//! symbol, so a `+` turned 45° stays a `+` (its arms run along the edges; a `×`'s run along the
//! diagonals) and the classifier has four views per symbol to learn instead of a continuum.

use ace_core::image::{Rgb, RgbImage};
use ace_core::{Frame, Result};
use nalgebra::{Point3, Vector3};

use super::proposals::Proposal;

/// Side of a crop fed to the classifier, pixels.
pub const CROP_SIZE: u32 = 32;

/// How much of the table around the face the crop keeps (its side is this times the face's).
const CONTEXT: f64 = 1.3;

/// The face's side is taken within these bounds, metres (a speck or a merged region would
/// otherwise zoom the crop to nothing or to the whole table).
const SIDE_RANGE: (f64, f64) = (0.01, 0.06);

/// The proposal's top face, `CONTEXT` × its side, sampled bilinearly from the frame on a
/// [`CROP_SIZE`]² grid along the face's axes at the face's height. Points that project outside
/// the frame are black. A frame without extrinsics gives a black crop (proposals need them);
/// one without colour is an error.
pub fn crop(frame: &Frame, proposal: &Proposal) -> Result<RgbImage> {
    let rgb = frame.colour()?;
    let mut out = RgbImage::new(CROP_SIZE, CROP_SIZE);
    let Some(ext) = frame.extrinsics else {
        return Ok(out);
    };
    let to_camera = ext.inverse();
    let f = proposal.face;
    let span = CONTEXT * f.side.clamp(SIDE_RANGE.0, SIDE_RANGE.1);
    let (c, s) = (f.yaw.cos(), f.yaw.sin());
    let (e1, e2) = (Vector3::new(c, s, 0.0), Vector3::new(-s, c, 0.0));
    let n = f64::from(CROP_SIZE);
    for j in 0..CROP_SIZE {
        for i in 0..CROP_SIZE {
            let u = (f64::from(i) + 0.5) / n - 0.5;
            let v = (f64::from(j) + 0.5) / n - 0.5;
            // Crop rows run along −e2: the face as seen from above (x right, y up), not mirrored.
            let p: Point3<f64> = f.centre + e1 * (u * span) - e2 * (v * span);
            if let Some(px) = frame.intrinsics.project(&(to_camera * p)) {
                out.put_pixel(i, j, bilinear(rgb, px.x, px.y));
            }
        }
    }
    Ok(out)
}

/// The colour at a sub-pixel position (pixel centres at integer coordinates); black outside.
fn bilinear(img: &RgbImage, x: f32, y: f32) -> Rgb<u8> {
    let (w, h) = img.dimensions();
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32) {
        return Rgb([0, 0, 0]);
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let mut out = [0u8; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let at = |xx: u32, yy: u32| f32::from(img.get_pixel(xx, yy).0[k]);
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        *o = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
    }
    Rgb(out)
}

/// A crop as the classifier's input: `f32[3, CROP_SIZE, CROP_SIZE]`, channels first, 0..1.
pub fn tensor(crop: &RgbImage) -> Vec<f32> {
    let n = (CROP_SIZE * CROP_SIZE) as usize;
    let mut out = vec![0f32; 3 * n];
    for (i, p) in crop.pixels().enumerate() {
        for c in 0..3 {
            out[c * n + i] = f32::from(p.0[c]) / 255.0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_interpolates_between_pixel_centres() {
        let mut img = RgbImage::new(2, 1);
        img.put_pixel(0, 0, Rgb([0, 0, 0]));
        img.put_pixel(1, 0, Rgb([200, 100, 50]));
        assert_eq!(bilinear(&img, 0.5, 0.0), Rgb([100, 50, 25]));
        assert_eq!(bilinear(&img, 1.0, 0.0), Rgb([200, 100, 50]));
        assert_eq!(bilinear(&img, -0.1, 0.0), Rgb([0, 0, 0]));
    }
}
