//! A CPU 1-D convolution that streams each weight row once.
//!
//! The UNet's convolutions have huge weights and tiny activations: at real size a
//! Conv1d(2048, 2048, 5) holds 21 M weights and sees 4 time steps, so a UNet call reads ~1 GB of
//! weights and does little arithmetic on each. candle's im2col + gemm packs the weight matrix on
//! every call, which reads and writes it again; here each output channel's weight row is read
//! once from memory and dotted with every im2col column while it sits in cache, on all cores.
//! A transposed convolution runs as a convolution over the zero-dilated input with the kernel
//! flipped, its weight rearranged once at load.

use candle_core::{Device, Result, Tensor};
use rayon::prelude::*;

/// A Conv1d (or ConvTranspose1d) with its weight as (out, in·k) rows.
#[derive(Debug, Clone)]
pub struct StreamConv1d {
    weight: Vec<f32>,
    bias: Option<Vec<f32>>,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
    /// Zeros inserted between input samples, plus one (transposed convolutions).
    dilate: usize,
}

impl StreamConv1d {
    /// From a Conv1d weight (out, in, k) and bias.
    pub fn conv(
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        let (cout, cin, k) = weight.dims3()?;
        Ok(StreamConv1d {
            weight: weight.flatten_all()?.to_vec1()?,
            bias: bias.map(|b| b.to_vec1()).transpose()?,
            cin,
            cout,
            k,
            stride,
            padding,
            dilate: 1,
        })
    }

    /// From a ConvTranspose1d weight (in, out, k) and bias (no output padding, no dilation).
    pub fn transposed(
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        let (cin, cout, k) = weight.dims3()?;
        if padding > k - 1 {
            candle_core::bail!("transposed conv padding {padding} exceeds kernel {k} - 1");
        }
        let w: Vec<f32> = weight.flatten_all()?.to_vec1()?;
        // W'[o][i][j] = W[i][o][k-1-j]
        let mut rows = vec![0f32; cout * cin * k];
        for i in 0..cin {
            for o in 0..cout {
                for j in 0..k {
                    rows[(o * cin + i) * k + j] = w[(i * cout + o) * k + (k - 1 - j)];
                }
            }
        }
        Ok(StreamConv1d {
            weight: rows,
            bias: bias.map(|b| b.to_vec1()).transpose()?,
            cin,
            cout,
            k,
            stride: 1,
            padding: k - 1 - padding,
            dilate: stride,
        })
    }

    /// (B, in, T) → (B, out, T').
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, cin, t) = x.dims3()?;
        if cin != self.cin {
            candle_core::bail!("conv1d expects {} input channels, got {cin}", self.cin);
        }
        let virt = (t - 1) * self.dilate + 1;
        let padded = virt + 2 * self.padding;
        if padded < self.k {
            candle_core::bail!("conv1d input of length {t} is shorter than the kernel");
        }
        let t_out = (padded - self.k) / self.stride + 1;
        let xs: Vec<f32> = x.flatten_all()?.to_vec1()?;
        let kk = cin * self.k;
        // im2col: one contiguous column of in·k values per (batch, output step)
        let n = b * t_out;
        let mut cols = vec![0f32; n * kk];
        for bi in 0..b {
            for to in 0..t_out {
                let col = &mut cols[(bi * t_out + to) * kk..][..kk];
                for ci in 0..cin {
                    let row = &xs[(bi * cin + ci) * t..][..t];
                    for j in 0..self.k {
                        let pos = (to * self.stride + j) as isize - self.padding as isize;
                        if pos < 0
                            || pos as usize >= virt
                            || !(pos as usize).is_multiple_of(self.dilate)
                        {
                            continue;
                        }
                        col[ci * self.k + j] = row[pos as usize / self.dilate];
                    }
                }
            }
        }
        let mut res = vec![0f32; self.cout * n];
        let rows_per_task = (self.cout / (4 * rayon::current_num_threads().max(1))).max(1);
        // Reduction blocks small enough that every column's block stays in L1 while the weight
        // rows stream past: each weight is read from memory once and used n times from registers.
        let block = (4096 / n.max(1)).clamp(256, kk.max(256)).div_ceil(16) * 16;
        res.par_chunks_mut(rows_per_task * n)
            .enumerate()
            .for_each(|(task, out)| {
                let first = task * rows_per_task;
                let mut off = 0;
                while off < kk {
                    let len = block.min(kk - off);
                    let row = |r: usize| &self.weight[(first + r) * kk + off..][..len];
                    let mut pairs = out.chunks_exact_mut(2 * n);
                    let mut r = 0;
                    for pair in &mut pairs {
                        let (o0, o1) = pair.split_at_mut(n);
                        dots2([row(r), row(r + 1)], &cols, kk, off, [o0, o1]);
                        r += 2;
                    }
                    let rest = pairs.into_remainder();
                    if !rest.is_empty() {
                        dots(row(r), &cols, kk, off, rest);
                    }
                    off += len;
                }
                if let Some(bias) = &self.bias {
                    for (r, out_row) in out.chunks_exact_mut(n).enumerate() {
                        for v in out_row.iter_mut() {
                            *v += bias[first + r];
                        }
                    }
                }
            });
        // (out, B·T') → (B, out, T')
        let mut y = vec![0f32; b * self.cout * t_out];
        for o in 0..self.cout {
            for bi in 0..b {
                y[(bi * self.cout + o) * t_out..][..t_out]
                    .copy_from_slice(&res[o * n + bi * t_out..][..t_out]);
            }
        }
        Tensor::from_vec(y, (b, self.cout, t_out), &Device::Cpu)
    }
}

/// `out[c] += w · cols[c][off..off + w.len()]` for every column (columns `k` apart), the
/// fastest way the CPU allows.
fn dots(w: &[f32], cols: &[f32], k: usize, off: usize, out: &mut [f32]) {
    assert!(off + w.len() <= k && cols.len() >= out.len() * k);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA, checked just above; the bounds were asserted.
        unsafe { dots_avx2(w, cols, k, off, out) };
        return;
    }
    dots_generic(w, cols, k, off, out);
}

/// [`dots`] for two weight rows at once: each column block is loaded once for both rows, and
/// two weight streams keep more memory requests in flight.
fn dots2(w: [&[f32]; 2], cols: &[f32], k: usize, off: usize, out: [&mut [f32]; 2]) {
    let n = out[0].len();
    assert!(w[0].len() == w[1].len() && out[1].len() == n);
    assert!(off + w[0].len() <= k && cols.len() >= n * k);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA, checked just above; the bounds were asserted.
        unsafe { dots2_avx2(w, cols, k, off, out) };
        return;
    }
    let [o0, o1] = out;
    dots_generic(w[0], cols, k, off, o0);
    dots_generic(w[1], cols, k, off, o1);
}

/// Two rows × four columns of accumulators, eight lanes each; the weight streams are
/// prefetched a few cache lines ahead.
///
/// # Safety
/// As [`dots_avx2`], for both rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dots2_avx2(w: [&[f32]; 2], cols: &[f32], k: usize, off: usize, out: [&mut [f32]; 2]) {
    use std::arch::x86_64::*;
    let [o0, o1] = out;
    let n = o0.len();
    let len = w[0].len();
    let full = len / 8 * 8;
    let (w0, w1) = (w[0].as_ptr(), w[1].as_ptr());
    let mut c = 0;
    while c + 4 <= n {
        let col = |q: usize| &cols[(c + q) * k + off..][..len];
        let p = [
            col(0).as_ptr(),
            col(1).as_ptr(),
            col(2).as_ptr(),
            col(3).as_ptr(),
        ];
        let mut a = [_mm256_setzero_ps(); 8];
        let mut i = 0;
        while i < full {
            // SAFETY: i + 8 <= full <= len and every pointer starts a slice of `len` floats;
            // prefetches never fault.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(w0.wrapping_add(i + 128).cast());
                _mm_prefetch::<_MM_HINT_T0>(w1.wrapping_add(i + 128).cast());
                let x0 = _mm256_loadu_ps(w0.add(i));
                let x1 = _mm256_loadu_ps(w1.add(i));
                for q in 0..4 {
                    let v = _mm256_loadu_ps(p[q].add(i));
                    a[q] = _mm256_fmadd_ps(x0, v, a[q]);
                    a[4 + q] = _mm256_fmadd_ps(x1, v, a[4 + q]);
                }
            }
            i += 8;
        }
        for q in 0..4 {
            let cq = col(q);
            let mut lanes = [0f32; 8];
            // SAFETY: `lanes` holds eight f32.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), a[q]) };
            let mut s0: f32 = lanes.iter().sum();
            // SAFETY: as above.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), a[4 + q]) };
            let mut s1: f32 = lanes.iter().sum();
            for j in full..len {
                s0 = w[0][j].mul_add(cq[j], s0);
                s1 = w[1][j].mul_add(cq[j], s1);
            }
            o0[c + q] += s0;
            o1[c + q] += s1;
        }
        c += 4;
    }
    if c < n {
        // SAFETY: the caller's guarantees hold for the remaining columns.
        unsafe {
            dots_avx2(w[0], &cols[c * k..], k, off, &mut o0[c..]);
            dots_avx2(w[1], &cols[c * k..], k, off, &mut o1[c..]);
        }
    }
}

/// The AVX2 kernel: four columns per pass over the weight block, two accumulators per column
/// (eight independent FMA chains hide the FMA latency).
///
/// # Safety
/// The CPU has AVX2 and FMA; `off + w.len() <= k` and `cols.len() >= out.len() * k`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dots_avx2(w: &[f32], cols: &[f32], k: usize, off: usize, out: &mut [f32]) {
    use std::arch::x86_64::*;
    let n = out.len();
    let len = w.len();
    let full = len / 16 * 16;
    let wp = w.as_ptr();
    let hsum = |v: __m256| -> f32 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds eight f32.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
        lanes.iter().sum()
    };
    let mut c = 0;
    while c + 4 <= n {
        let col = |q: usize| &cols[(c + q) * k + off..][..len];
        let p = [
            col(0).as_ptr(),
            col(1).as_ptr(),
            col(2).as_ptr(),
            col(3).as_ptr(),
        ];
        let mut acc = [_mm256_setzero_ps(); 8];
        let mut i = 0;
        while i < full {
            // SAFETY: i + 16 <= full <= len, and every pointer starts a slice of `len` floats.
            unsafe {
                let w0 = _mm256_loadu_ps(wp.add(i));
                let w1 = _mm256_loadu_ps(wp.add(i + 8));
                for q in 0..4 {
                    acc[2 * q] = _mm256_fmadd_ps(w0, _mm256_loadu_ps(p[q].add(i)), acc[2 * q]);
                    acc[2 * q + 1] =
                        _mm256_fmadd_ps(w1, _mm256_loadu_ps(p[q].add(i + 8)), acc[2 * q + 1]);
                }
            }
            i += 16;
        }
        for q in 0..4 {
            let cq = col(q);
            let mut s = hsum(_mm256_add_ps(acc[2 * q], acc[2 * q + 1]));
            for j in full..len {
                s = w[j].mul_add(cq[j], s);
            }
            out[c + q] += s;
        }
        c += 4;
    }
    while c < n {
        let cq = &cols[c * k + off..][..len];
        let pc = cq.as_ptr();
        let (mut a0, mut a1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let mut i = 0;
        while i < full {
            // SAFETY: as above.
            unsafe {
                a0 = _mm256_fmadd_ps(_mm256_loadu_ps(wp.add(i)), _mm256_loadu_ps(pc.add(i)), a0);
                a1 = _mm256_fmadd_ps(
                    _mm256_loadu_ps(wp.add(i + 8)),
                    _mm256_loadu_ps(pc.add(i + 8)),
                    a1,
                );
            }
            i += 16;
        }
        let mut s = hsum(_mm256_add_ps(a0, a1));
        for j in full..len {
            s = w[j].mul_add(cq[j], s);
        }
        out[c] += s;
        c += 1;
    }
}

/// The portable kernel: one column at a time, eight lanes.
fn dots_generic(w: &[f32], cols: &[f32], k: usize, off: usize, out: &mut [f32]) {
    const LANES: usize = 8;
    let len = w.len();
    for (c, o) in out.iter_mut().enumerate() {
        let cq = &cols[c * k + off..][..len];
        let mut acc = [0f32; LANES];
        for (wv, xv) in w.chunks_exact(LANES).zip(cq.chunks_exact(LANES)) {
            for l in 0..LANES {
                acc[l] += wv[l] * xv[l];
            }
        }
        let tail = len / LANES * LANES;
        let mut s: f32 = acc.iter().sum();
        for j in tail..len {
            s += w[j] * cq[j];
        }
        *o += s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Module;

    fn close(a: &Tensor, b: &Tensor) -> f32 {
        crate::diffusion::fixtures::max_abs_diff(a, b).unwrap()
    }

    fn rand(shape: &[usize], seed: u64) -> Tensor {
        let mut rng = crate::rng::SeededRng::new(seed);
        let n = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn matches_candles_conv1d_and_conv_transpose1d() {
        for (cin, cout, k, stride, pad, t, b) in [
            (5, 7, 5, 1, 2, 16, 1),
            (8, 9, 3, 2, 1, 9, 2),
            (3, 4, 1, 1, 0, 4, 1),
        ] {
            let w = rand(&[cout, cin, k], 1);
            let bias = rand(&[cout], 2);
            let x = rand(&[b, cin, t], 3);
            let cfg = candle_nn::Conv1dConfig {
                padding: pad,
                stride,
                ..Default::default()
            };
            let want = candle_nn::Conv1d::new(w.clone(), Some(bias.clone()), cfg)
                .forward(&x)
                .unwrap();
            let got = StreamConv1d::conv(&w, Some(&bias), stride, pad)
                .unwrap()
                .forward(&x)
                .unwrap();
            assert!(
                close(&want, &got) < 1e-5,
                "conv {cin}->{cout} k{k} s{stride}"
            );
        }
        for (c, t, b) in [(6, 8, 1), (16, 4, 2)] {
            let w = rand(&[c, c, 4], 4);
            let bias = rand(&[c], 5);
            let x = rand(&[b, c, t], 6);
            let cfg = candle_nn::ConvTranspose1dConfig {
                padding: 1,
                stride: 2,
                ..Default::default()
            };
            let want = candle_nn::ConvTranspose1d::new(w.clone(), Some(bias.clone()), cfg)
                .forward(&x)
                .unwrap();
            let got = StreamConv1d::transposed(&w, Some(&bias), 2, 1)
                .unwrap()
                .forward(&x)
                .unwrap();
            assert_eq!(got.dims(), [b, c, 2 * t]);
            assert!(close(&want, &got) < 1e-5, "transposed {c} t{t}");
        }
    }
}

/// A UNet convolution: the streaming kernel on the CPU, candle's own elsewhere (CUDA, Metal).
#[derive(Debug, Clone)]
pub enum Conv1dLayer {
    /// The streaming CPU kernel.
    Stream(StreamConv1d),
    /// candle's convolution.
    Candle(candle_nn::Conv1d),
    /// candle's transposed convolution.
    CandleTransposed(candle_nn::ConvTranspose1d),
}

impl Conv1dLayer {
    /// `Conv1d(cin, cout, k, stride, padding)` from `vb` (`weight`, `bias`).
    pub fn conv(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        padding: usize,
        vb: candle_nn::VarBuilder,
    ) -> Result<Self> {
        let w = vb.get((cout, cin, k), "weight")?;
        let b = vb.get(cout, "bias")?;
        Ok(if vb.device().is_cpu() {
            Conv1dLayer::Stream(StreamConv1d::conv(&w, Some(&b), stride, padding)?)
        } else {
            let cfg = candle_nn::Conv1dConfig {
                padding,
                stride,
                ..Default::default()
            };
            Conv1dLayer::Candle(candle_nn::Conv1d::new(w, Some(b), cfg))
        })
    }

    /// `ConvTranspose1d(cin, cout, k, stride, padding)` from `vb` (`weight`, `bias`).
    pub fn transposed(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        padding: usize,
        vb: candle_nn::VarBuilder,
    ) -> Result<Self> {
        let w = vb.get((cin, cout, k), "weight")?;
        let b = vb.get(cout, "bias")?;
        Ok(if vb.device().is_cpu() {
            Conv1dLayer::Stream(StreamConv1d::transposed(&w, Some(&b), stride, padding)?)
        } else {
            let cfg = candle_nn::ConvTranspose1dConfig {
                padding,
                stride,
                ..Default::default()
            };
            Conv1dLayer::CandleTransposed(candle_nn::ConvTranspose1d::new(w, Some(b), cfg))
        })
    }

    /// (B, in, T) → (B, out, T').
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        use candle_core::Module;
        match self {
            Conv1dLayer::Stream(c) => c.forward(x),
            Conv1dLayer::Candle(c) => c.forward(x),
            Conv1dLayer::CandleTransposed(c) => c.forward(x),
        }
    }
}

#[cfg(test)]
mod timing {
    use super::*;
    use candle_core::Module;

    #[test]
    #[ignore]
    fn time_big_conv() {
        let w = Tensor::ones((2048, 2048, 5), candle_core::DType::F32, &Device::Cpu).unwrap();
        let b = Tensor::ones(2048, candle_core::DType::F32, &Device::Cpu).unwrap();
        let t: usize = std::env::var("T").map(|v| v.parse().unwrap()).unwrap_or(4);
        let x = Tensor::ones((1, 2048, t), candle_core::DType::F32, &Device::Cpu).unwrap();
        let s = StreamConv1d::conv(&w, Some(&b), 1, 2).unwrap();
        let cfg = candle_nn::Conv1dConfig {
            padding: 2,
            ..Default::default()
        };
        let c = candle_nn::Conv1d::new(w.clone(), Some(b.clone()), cfg);
        for _ in 0..3 {
            let t = std::time::Instant::now();
            for _ in 0..10 {
                s.forward(&x).unwrap();
            }
            let st = t.elapsed().as_secs_f64() * 100.0;
            let t = std::time::Instant::now();
            for _ in 0..10 {
                c.forward(&x).unwrap();
            }
            let ct = t.elapsed().as_secs_f64() * 100.0;
            eprintln!(
                "stream {st:.2} ms ({:.1} GB/s) candle {ct:.2} ms",
                2048.0 * 10240.0 * 4.0 / st / 1e6
            );
        }
    }
}
