//! torchvision's `Resize` on image tensors: bilinear with antialiasing (the default since
//! torchvision 0.17), as aten's `_upsample_bilinear2d_aa` computes it — separable, the width
//! first, each output pixel a normalised triangle-filter average whose support widens with the
//! downscale factor (plain bilinear when upscaling).

use candle_core::{Result, Tensor};

/// Per output index: the first input index and the normalised weights.
fn weights(input: usize, output: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = input as f64 / output as f64;
    let support = if scale >= 1.0 { scale } else { 1.0 };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    (0..output)
        .map(|i| {
            let center = scale * (i as f64 + 0.5);
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(input as i64) as usize;
            let mut w: Vec<f32> = (xmin..xmax)
                .map(|j| {
                    let x = ((j - xmin) as f64 + xmin as f64 - center + 0.5) * invscale;
                    (1.0 - x.abs()).max(0.0) as f32
                })
                .collect();
            let total: f32 = w.iter().sum();
            if total != 0.0 {
                for v in &mut w {
                    *v /= total;
                }
            }
            (xmin, w)
        })
        .collect()
}

/// Resamples one axis of a row-major (outer, n, inner) array to (outer, m, inner).
fn resample_axis(data: &[f32], outer: usize, n: usize, inner: usize, m: usize) -> Vec<f32> {
    let taps = weights(n, m);
    let mut out = vec![0f32; outer * m * inner];
    for o in 0..outer {
        for (i, (start, w)) in taps.iter().enumerate() {
            let dst = &mut out[(o * m + i) * inner..][..inner];
            for (j, wj) in w.iter().enumerate() {
                let src = &data[(o * n + start + j) * inner..][..inner];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += wj * s;
                }
            }
        }
    }
    out
}

/// (B, C, H, W) → (B, C, oh, ow); an axis whose size does not change is left untouched.
pub fn resize_bilinear_antialias(x: &Tensor, oh: usize, ow: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let mut data: Vec<f32> = x.flatten_all()?.to_vec1()?;
    if ow != w {
        data = resample_axis(&data, b * c * h, w, 1, ow);
    }
    if oh != h {
        data = resample_axis(&data, b * c, h, ow, oh);
    }
    Tensor::from_vec(data, (b, c, oh, ow), x.device())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_identity_is_identity() {
        for (n, m) in [(64, 40), (40, 64), (7, 3), (5, 5)] {
            for (_, w) in weights(n, m) {
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            }
        }
        let same = weights(5, 5);
        assert!(
            same.iter()
                .enumerate()
                .all(|(i, (s, w))| *s == i && (w[0] - 1.0).abs() < 1e-6)
        );
    }
}
