//! The counting kernels behind masks' area, IoU, centroid and bounding box.
//!
//! Written in the forms the compiler vectorises on baseline x86-64 (16-byte lanes); the
//! measurements that chose them are in docs/benchmarks.md.

use super::{BBox, PixelPoint};

// A byte counter per 255-byte run cannot overflow, and a u8 fold is the form the compiler turns
// into byte-wide compares and adds; wider accumulators measured 1.5–8× slower.
const RUN: usize = 255;

/// Pixels where `pred` holds.
#[inline(always)]
pub(super) fn count_where(data: &[u8], pred: impl Fn(u8) -> bool) -> usize {
    data.chunks(RUN)
        .map(|c| c.iter().fold(0u8, |a, &p| a.wrapping_add(pred(p) as u8)) as usize)
        .sum()
}

/// `(|a ∩ b|, |a ∪ b|)` of two same-sized masks under their predicates.
#[inline(always)]
pub(super) fn inter_union(
    a: &[u8],
    b: &[u8],
    in_a: impl Fn(u8) -> bool,
    in_b: impl Fn(u8) -> bool,
) -> (usize, usize) {
    // Two counters per lane over fixed 32-byte blocks, folded every 255 blocks: measured faster
    // than the single-counter fold here because both inputs are loaded once per block.
    const LANES: usize = 32;
    let mut inter = 0usize;
    let mut union = 0usize;
    for (ca, cb) in a.chunks(LANES * RUN).zip(b.chunks(LANES * RUN)) {
        let mut ai = [0u8; LANES];
        let mut au = [0u8; LANES];
        let (ba, ta) = ca.as_chunks::<LANES>();
        let (bb, tb) = cb.as_chunks::<LANES>();
        for (xa, xb) in ba.iter().zip(bb) {
            for i in 0..LANES {
                let p = in_a(xa[i]) as u8;
                let q = in_b(xb[i]) as u8;
                ai[i] = ai[i].wrapping_add(p & q);
                au[i] = au[i].wrapping_add(p | q);
            }
        }
        inter += ai.iter().map(|&v| v as usize).sum::<usize>();
        union += au.iter().map(|&v| v as usize).sum::<usize>();
        for (&x, &y) in ta.iter().zip(tb) {
            let (p, q) = (in_a(x), in_b(y));
            inter += (p && q) as usize;
            union += (p || q) as usize;
        }
    }
    (inter, union)
}

/// First-order moments and extent of the pixels where a predicate holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Moments {
    /// Pixel count.
    pub(super) n: u64,
    /// Σ x over those pixels.
    pub(super) sx: u64,
    /// Σ y over those pixels.
    pub(super) sy: u64,
    /// Their tight bounding box (meaningless when `n == 0`).
    pub(super) bbox: BBox,
}

impl Moments {
    /// No pixel yet: the bounding box inverted so the first pixel sets it.
    const NONE: Moments = Moments {
        n: 0,
        sx: 0,
        sy: 0,
        bbox: BBox {
            x0: u32::MAX,
            y0: u32::MAX,
            x1: 0,
            y1: 0,
        },
    };

    /// The mean pixel position, `None` when there is no pixel.
    pub(super) fn centroid(&self) -> Option<PixelPoint> {
        (self.n > 0).then(|| {
            PixelPoint::new(
                self.sx as f32 / self.n as f32,
                self.sy as f32 / self.n as f32,
            )
        })
    }

    /// The bounding box, `None` when there is no pixel.
    pub(super) fn bbox(&self) -> Option<BBox> {
        (self.n > 0).then_some(self.bbox)
    }
}

/// Which pixels a pass counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Pixels {
    /// Every non-zero byte (a binary mask's region).
    NonZero,
    /// Bytes of this value (one role of a goal mask).
    Equal(u8),
}

impl Pixels {
    #[inline(always)]
    fn holds(self, p: u8) -> bool {
        match self {
            Pixels::NonZero => p != 0,
            Pixels::Equal(v) => p == v,
        }
    }
}

/// Bit `j` set where byte `j` of the chunk is counted.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn chunk_bits(chunk: &[u8; 16], pixels: Pixels) -> u32 {
    use std::arch::x86_64::{
        __m128i, _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_set1_epi8,
    };
    // SAFETY: the load reads exactly the 16 bytes of `chunk` (unaligned); SSE2, the only
    // extension used, is part of the x86_64 baseline, so every x86_64 CPU has it.
    unsafe {
        let v = _mm_loadu_si128(chunk.as_ptr().cast::<__m128i>());
        match pixels {
            Pixels::NonZero => {
                !(_mm_movemask_epi8(_mm_cmpeq_epi8(v, _mm_set1_epi8(0))) as u32) & 0xffff
            }
            Pixels::Equal(x) => _mm_movemask_epi8(_mm_cmpeq_epi8(v, _mm_set1_epi8(x as i8))) as u32,
        }
    }
}

/// Bit `j` set where byte `j` of the chunk is counted.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn chunk_bits(chunk: &[u8; 16], pixels: Pixels) -> u32 {
    chunk_bits_portable(chunk, pixels)
}

#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn chunk_bits_portable(chunk: &[u8; 16], pixels: Pixels) -> u32 {
    chunk
        .iter()
        .enumerate()
        .fold(0u32, |bits, (j, &p)| bits | (pixels.holds(p) as u32) << j)
}

/// Per byte value: how many bits are set, and the sum of their positions.
const BYTE_SUMS: ([u8; 256], [u8; 256]) = {
    let (mut count, mut sum) = ([0u8; 256], [0u8; 256]);
    let mut b = 0;
    while b < 256 {
        let mut j = 0;
        while j < 8 {
            if b & (1 << j) != 0 {
                count[b] += 1;
                sum[b] += j as u8;
            }
            j += 1;
        }
        b += 1;
    }
    (count, sum)
};

/// Count, Σx, Σy and bounding box of the counted pixels, in one pass.
///
/// A goal mask is mostly zeros (an object covers a few per cent of a frame): one vectorised
/// OR-fold rules out each empty row, and the others go 16 bytes at a time as a bitmask (SSE2
/// compare + movemask on x86_64), whose count, position sum and first/last bit give the
/// chunk's share of every sum. Measured ~1× a memcpy of the mask for a typical goal mask at
/// 640×480 (docs/benchmarks.md).
pub(super) fn moments(data: &[u8], width: u32, pixels: Pixels) -> Moments {
    let w = width as usize;
    let mut m = Moments::NONE;
    if w == 0 {
        return m;
    }
    let (count, sum) = (&BYTE_SUMS.0, &BYTE_SUMS.1);
    for (y, row) in data.chunks_exact(w).enumerate() {
        // Neither role counts a zero byte, so an all-zero row holds nothing.
        if row.iter().fold(0u8, |a, &p| a | p) == 0 {
            continue;
        }
        let (chunks, tail) = row.as_chunks::<16>();
        let (mut n, mut sx) = (0u64, 0u64);
        let (mut first, mut last) = (usize::MAX, 0usize);
        for (c, chunk) in chunks.iter().enumerate() {
            let bits = chunk_bits(chunk, pixels);
            if bits == 0 {
                continue;
            }
            let (lo, hi) = ((bits & 0xff) as usize, (bits >> 8) as usize);
            let k = (count[lo] + count[hi]) as u64;
            let x = c * 16;
            n += k;
            sx += k * x as u64 + sum[lo] as u64 + sum[hi] as u64 + 8 * count[hi] as u64;
            first = first.min(x + bits.trailing_zeros() as usize);
            last = x + 31 - bits.leading_zeros() as usize;
        }
        let x = chunks.len() * 16;
        for (j, &p) in tail.iter().enumerate() {
            if pixels.holds(p) {
                n += 1;
                sx += (x + j) as u64;
                first = first.min(x + j);
                last = x + j;
            }
        }
        if n == 0 {
            continue;
        }
        m.n += n;
        m.sx += sx;
        m.sy += n * y as u64;
        let b = &mut m.bbox;
        b.x0 = b.x0.min(first as u32);
        b.x1 = b.x1.max(last as u32 + 1);
        b.y0 = b.y0.min(y as u32);
        b.y1 = y as u32 + 1;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small xorshift so the masks differ in every way that matters (no dev-dependency).
    fn noise(seed: u64) -> impl FnMut() -> u64 {
        let mut s = seed | 1;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        }
    }

    fn brute(data: &[u8], w: usize, inside: impl Fn(u8) -> bool) -> Moments {
        let mut m = Moments::NONE;
        for (i, &p) in data.iter().enumerate() {
            if inside(p) {
                let (x, y) = ((i % w) as u32, (i / w) as u32);
                m.n += 1;
                m.sx += x as u64;
                m.sy += y as u64;
                m.bbox.x0 = m.bbox.x0.min(x);
                m.bbox.x1 = m.bbox.x1.max(x + 1);
                m.bbox.y0 = m.bbox.y0.min(y);
                m.bbox.y1 = m.bbox.y1.max(y + 1);
            }
        }
        m
    }

    #[test]
    fn the_simd_chunk_test_is_the_portable_one() {
        let mut rnd = noise(3);
        for _ in 0..2000 {
            let chunk: [u8; 16] = std::array::from_fn(|_| [0u8, 1, 127, 255][(rnd() % 4) as usize]);
            for pixels in [Pixels::NonZero, Pixels::Equal(127), Pixels::Equal(255)] {
                assert_eq!(
                    chunk_bits(&chunk, pixels),
                    chunk_bits_portable(&chunk, pixels)
                );
            }
        }
    }

    #[test]
    fn moments_agree_with_brute_force_on_sparse_dense_and_ragged_masks() {
        let mut rnd = noise(7);
        // Widths below, at and off the block size; densities from one pixel to all pixels.
        for &(w, h) in &[
            (1, 5),
            (31, 7),
            (32, 3),
            (33, 9),
            (64, 4),
            (100, 13),
            (640, 48),
        ] {
            for density in [0u64, 1, 8, 50, 100] {
                let data: Vec<u8> = (0..w * h)
                    .map(|_| {
                        if rnd() % 100 < density {
                            [127u8, 255][(rnd() % 2) as usize]
                        } else {
                            0
                        }
                    })
                    .collect();
                for pixels in [Pixels::NonZero, Pixels::Equal(127), Pixels::Equal(255)] {
                    let want = brute(&data, w, |p| pixels.holds(p));
                    let got = moments(&data, w as u32, pixels);
                    assert_eq!(got.n, want.n, "{w}×{h} at {density} %");
                    if want.n > 0 {
                        assert_eq!(got, want, "{w}×{h} at {density} %");
                    }
                }
            }
        }
        // A lone pixel in the last column of a ragged row and in the last full block.
        for x in [31usize, 32, 95, 99] {
            let mut data = vec![0u8; 100 * 3];
            data[100 + x] = 1;
            assert_eq!(
                moments(&data, 100, Pixels::NonZero),
                brute(&data, 100, |v| v != 0)
            );
        }
        assert_eq!(moments(&[], 0, Pixels::NonZero).n, 0);
    }
}
