//! The encoder's 2-D convolution on the CPU: im2col in the weight's own (in, kh, kw) order,
//! then one matrix product.
//!
//! candle 0.11's CPU conv2d re-orders the whole kernel and converts the input to NHWC on every
//! call; for ResNet18's 3×3 layers that copying costs more than the arithmetic on small images.
//! Here the weight is flattened once at load and only the (small) input patches are gathered.

use candle_core::{DType, Module, Result, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

/// A bias-free Conv2d with square kernel, stride and padding.
#[derive(Debug, Clone)]
pub enum Conv2dLayer {
    /// Our im2col + matmul.
    Im2col(Im2colConv2d),
    /// candle's own (CUDA, Metal).
    Candle(candle_nn::Conv2d),
}

impl Conv2dLayer {
    /// `Conv2d(cin, cout, k, stride, padding = k / 2, bias = False)` from `vb` (`weight`).
    pub fn load(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let w = vb.get((cout, cin, k, k), "weight")?;
        Ok(if vb.device().is_cpu() {
            Conv2dLayer::Im2col(Im2colConv2d {
                weight: w.reshape((cout, cin * k * k))?.contiguous()?,
                cin,
                k,
                stride,
                padding: k / 2,
            })
        } else {
            let cfg = candle_nn::Conv2dConfig {
                padding: k / 2,
                stride,
                ..Default::default()
            };
            Conv2dLayer::Candle(candle_nn::Conv2d::new(w, None, cfg))
        })
    }

    /// (B, in, H, W) → (B, out, H', W').
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Conv2dLayer::Im2col(c) => c.forward(x),
            Conv2dLayer::Candle(c) => c.forward(x),
        }
    }
}

/// The CPU path.
#[derive(Debug, Clone)]
pub struct Im2colConv2d {
    /// (out, in·k·k), row-major.
    weight: Tensor,
    cin: usize,
    k: usize,
    stride: usize,
    padding: usize,
}

impl Im2colConv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, cin, h, w) = x.dims4()?;
        if cin != self.cin {
            candle_core::bail!("conv2d expects {} input channels, got {cin}", self.cin);
        }
        let (k, s, p) = (self.k, self.stride, self.padding);
        let oh = (h + 2 * p - k) / s + 1;
        let ow = (w + 2 * p - k) / s + 1;
        let pixels = oh * ow;
        let rows = cin * k * k;
        let xs: Vec<f32> = x.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
        let mut cols = vec![0f32; b * rows * pixels];
        // one (in-channel, kernel row, kernel column) row of patches per task
        cols.par_chunks_mut(pixels)
            .enumerate()
            .for_each(|(r, out)| {
                let (bi, r) = (r / rows, r % rows);
                let (ci, ki, kj) = (r / (k * k), (r / k) % k, r % k);
                let plane = &xs[(bi * cin + ci) * h * w..][..h * w];
                for y in 0..oh {
                    let iy = (y * s + ki) as isize - p as isize;
                    let dst = &mut out[y * ow..][..ow];
                    if iy < 0 || iy as usize >= h {
                        continue;
                    }
                    let src = &plane[iy as usize * w..][..w];
                    for (xo, d) in dst.iter_mut().enumerate() {
                        let ix = (xo * s + kj) as isize - p as isize;
                        if ix >= 0 && (ix as usize) < w {
                            *d = src[ix as usize];
                        }
                    }
                }
            });
        let cols = Tensor::from_vec(cols, (b, rows, pixels), x.device())?;
        let out = self.weight.broadcast_left(b)?.matmul(&cols)?;
        out.reshape((b, self.weight.dim(0)?, oh, ow))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn matches_candles_conv2d() {
        let mut rng = crate::rng::SeededRng::new(9);
        let mut rand = |shape: &[usize]| {
            let n = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
            Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
        };
        for (cin, cout, k, s, h, w, b) in [
            (3, 8, 7, 2, 17, 20, 1),
            (4, 5, 3, 1, 9, 7, 2),
            (6, 4, 1, 2, 8, 8, 1),
            (5, 6, 3, 2, 5, 6, 2),
        ] {
            let wt = rand(&[cout, cin, k, k]);
            let x = rand(&[b, cin, h, w]);
            let cfg = candle_nn::Conv2dConfig {
                padding: k / 2,
                stride: s,
                ..Default::default()
            };
            let want = candle_nn::Conv2d::new(wt.clone(), None, cfg)
                .forward(&x)
                .unwrap();
            let ours = Im2colConv2d {
                weight: wt.reshape((cout, cin * k * k)).unwrap(),
                cin,
                k,
                stride: s,
                padding: k / 2,
            };
            let got = ours.forward(&x).unwrap();
            assert_eq!(got.dims(), want.dims());
            let d = crate::diffusion::fixtures::max_abs_diff(&got, &want).unwrap();
            assert!(d < 1e-5, "k{k} s{s}: {d}");
        }
    }
}
