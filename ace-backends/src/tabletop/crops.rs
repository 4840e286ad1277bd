//! The classifier's view of a proposal: a square RGB crop around it, resized to a fixed size.
//! The dataset generator writes exactly these crops, so what the model is trained on is what
//! it sees at run time.

use ace_core::Frame;
use ace_core::image::{RgbImage, imageops};

use super::proposals::Proposal;

/// Side of a crop fed to the classifier, pixels.
pub const CROP_SIZE: u32 = 32;

/// How much context around the proposal's bounding box the crop keeps (its side is this
/// times the box's larger side).
const CONTEXT: f32 = 1.3;

/// The proposal's crop: a square centred on its bounding box, `CONTEXT` × its larger side,
/// clamped into the frame, resized to [`CROP_SIZE`] (triangle filter).
pub fn crop(frame: &Frame, proposal: &Proposal) -> RgbImage {
    let b = proposal
        .mask
        .bbox()
        .expect("a proposal has at least min_pixels pixels");
    let (fw, fh) = frame.size();
    let side = ((b.x1 - b.x0).max(b.y1 - b.y0) as f32 * CONTEXT)
        .ceil()
        .max(4.0) as u32;
    let side = side.min(fw).min(fh);
    let (cx, cy) = ((b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2);
    let x0 = cx.saturating_sub(side / 2).min(fw - side);
    let y0 = cy.saturating_sub(side / 2).min(fh - side);
    let region = imageops::crop_imm(&frame.rgb, x0, y0, side, side).to_image();
    imageops::resize(
        &region,
        CROP_SIZE,
        CROP_SIZE,
        imageops::FilterType::Triangle,
    )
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
