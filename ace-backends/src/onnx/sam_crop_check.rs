//! Does a SAM decoder crop its masks for this frame? segment-anything 1.0's exporter (the PyPI
//! release) bakes the export's dummy image size into the decoder's crop
//! (facebookresearch/segment-anything#56): such a graph answers with masks stretched from the
//! wrong region for every frame whose shape differs from the dummy's 2:3. Nothing in its
//! signature shows it, but its third output does: `low_res_masks`, the masks before
//! post-processing. Redoing SAM's post-processing on them (bilinear to the input size, crop to
//! the resized image, bilinear to the frame; `align_corners = false`, as `F.interpolate`) and
//! comparing with the decoder's own masks tells a good graph (IoU ≈ 1) from a baked one: its
//! masks come from the wrong rows, so an object's mask lands beside where it should.

use super::model::TensorData;
use super::sam_geometry::Placement;

/// The name of the decoder's low-resolution output in SAM's export.
pub const LOW_RES_MASKS: &str = "low_res_masks";

/// Below this IoU the decoder is taken for a baked-crop export. A good export differs only
/// where logits are within float error of 0 (IoU > 0.99); a crop baked for 2:3 shifts a 4:3
/// frame's masks by up to 11 % of its height.
pub const MIN_IOU: f64 = 0.9;

/// PyTorch's source coordinate for `align_corners = false`: clamped at 0, split into the two
/// neighbours and the weight of the second.
fn source(dst: usize, scale: f64, len: usize) -> (usize, usize, f64) {
    let s = ((dst as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (s as usize).min(len - 1);
    let i1 = if i0 + 1 < len { i0 + 1 } else { i0 };
    (i0, i1, s - i0 as f64)
}

/// The IoU, over sampled frame pixels and all K masks together, of the decoder's masks and
/// SAM's post-processing of its low-res masks (1 when both are empty). `masks` is
/// `[1, K, frame h, frame w]`, `low` is `[1, K, l, l]` covering the encoder input; `None` when
/// the shapes are not those.
pub fn agreement(masks: &TensorData, low: &TensorData, placement: &Placement) -> Option<f64> {
    let (&[1, k, fh, fw], &[1, k2, lh, lw]) = (masks.shape.as_slice(), low.shape.as_slice()) else {
        return None;
    };
    if k != k2 {
        return None;
    }
    let (iw, ih) = placement.input;
    let (rw, rh) = placement.resized;
    if (fw, fh) != placement.frame || lw == 0 || lh == 0 || rw == 0 || rh == 0 {
        return None;
    }
    let step = (fw.min(fh) / 120).max(1);
    let (mut both, mut either) = (0usize, 0usize);
    for t in 0..k {
        let low = &low.data[t * lw * lh..(t + 1) * lw * lh];
        let masks = &masks.data[t * fw * fh..(t + 1) * fw * fh];
        // The input-sized upsampling of the low-res mask, at integer input pixel (X, Y).
        let up = |x: usize, y: usize| -> f64 {
            let (x0, x1, ax) = source(x, lw as f64 / iw as f64, lw);
            let (y0, y1, ay) = source(y, lh as f64 / ih as f64, lh);
            let at = |x: usize, y: usize| f64::from(low[y * lw + x]);
            let top = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
            let bottom = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
            top * (1.0 - ay) + bottom * ay
        };
        for y in (0..fh).step_by(step) {
            let (y0, y1, ay) = source(y, rh as f64 / fh as f64, rh);
            for x in (0..fw).step_by(step) {
                let (x0, x1, ax) = source(x, rw as f64 / fw as f64, rw);
                let top = up(x0, y0) * (1.0 - ax) + up(x1, y0) * ax;
                let bottom = up(x0, y1) * (1.0 - ax) + up(x1, y1) * ax;
                let ours = top * (1.0 - ay) + bottom * ay > 0.0;
                let theirs = masks[y * fw + x] > 0.0;
                both += usize::from(ours && theirs);
                either += usize::from(ours || theirs);
            }
        }
    }
    Some(if either == 0 {
        1.0
    } else {
        both as f64 / either as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::sam_geometry::Resize;

    /// A low-res mask and the frame masks SAM's post-processing makes of it, at full precision.
    fn postprocessed(low: &[f32], l: usize, p: &Placement) -> Vec<f32> {
        let (fw, fh) = p.frame;
        let (rw, rh) = p.resized;
        let (iw, ih) = p.input;
        let lerp = |a: f64, b: f64, t: f64| a * (1.0 - t) + b * t;
        let mut input = vec![0f64; iw * ih];
        for y in 0..ih {
            let (y0, y1, ay) = source(y, l as f64 / ih as f64, l);
            for x in 0..iw {
                let (x0, x1, ax) = source(x, l as f64 / iw as f64, l);
                let at = |x: usize, y: usize| f64::from(low[y * l + x]);
                input[y * iw + x] = lerp(
                    lerp(at(x0, y0), at(x1, y0), ax),
                    lerp(at(x0, y1), at(x1, y1), ax),
                    ay,
                );
            }
        }
        let mut out = vec![0f32; fw * fh];
        for y in 0..fh {
            let (y0, y1, ay) = source(y, rh as f64 / fh as f64, rh);
            for x in 0..fw {
                let (x0, x1, ax) = source(x, rw as f64 / fw as f64, rw);
                let at = |x: usize, y: usize| input[y * iw + x];
                out[y * fw + x] = lerp(
                    lerp(at(x0, y0), at(x1, y0), ax),
                    lerp(at(x0, y1), at(x1, y1), ax),
                    ay,
                ) as f32;
            }
        }
        out
    }

    #[test]
    fn a_right_crop_agrees_and_a_baked_one_does_not() {
        // A 64x48 frame in a 64x64 input (resized 64x48), low-res 16x16: a disc low in the image.
        let p = Placement::new((64, 48), (64, 64), Resize::LongestSide);
        let l = 16;
        let low: Vec<f32> = (0..l * l)
            .map(|i| {
                let (x, y) = ((i % l) as f32, (i / l) as f32);
                9.0 - ((x - 8.0).powi(2) + (y - 8.0).powi(2)).sqrt() * 2.0
            })
            .collect();
        let low_t = TensorData::new([1, 1, l, l], low.clone());
        let good = TensorData::new([1, 1, 48, 64], postprocessed(&low, l, &p));
        assert!(agreement(&good, &low_t, &p).unwrap() > 0.999);
        // Baked for a 2:3 dummy: the crop keeps 43 of 64 rows instead of 48.
        let baked_p = Placement {
            resized: (64, 43),
            ..p
        };
        let baked = TensorData::new([1, 1, 48, 64], postprocessed(&low, l, &baked_p));
        let a = agreement(&baked, &low_t, &p).unwrap();
        assert!(a < MIN_IOU, "{a}");
        // Masks that cover the input, not the frame, are not this check's business.
        let input_sized = TensorData::new([1, 1, 64, 64], vec![0.0; 64 * 64]);
        assert_eq!(agreement(&input_sized, &low_t, &p), None);
    }
}
