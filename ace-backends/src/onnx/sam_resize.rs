//! Bilinear resizing as Pillow does it, because that is what Segment Anything's preprocessing
//! feeds its encoder (`ResizeLongestSide.apply_image`: torchvision's `resize` on a PIL image).
//!
//! Pillow's filter is antialiased: when shrinking, the triangle widens with the scale, so every
//! input pixel counts (a plain bilinear sample reads 4 pixels and skips the rest: at
//! 1920×1080 → 1024×576 ace's inputs differed from SAM's by up to 67/255 at edges). It runs in
//! two separable passes, horizontal then vertical, with 22-bit fixed-point weights, and rounds
//! to 8 bits after each pass. Reproducing those steps gives SAM's bytes exactly
//! (`tests/sam_resize.rs` against Pillow's own output).

use ace_core::image::RgbImage;

/// Fixed-point precision of Pillow's 8-bit resampling weights.
const PRECISION_BITS: u32 = 32 - 8 - 2;

/// For each output pixel of one axis: the first input pixel it reads and its weights.
struct Taps {
    first: Vec<usize>,
    weights: Vec<Vec<i32>>,
}

fn triangle(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 { 1.0 - x } else { 0.0 }
}

impl Taps {
    fn new(input: usize, output: usize) -> Taps {
        let scale = input as f64 / output as f64;
        let filter_scale = scale.max(1.0);
        let support = filter_scale; // the triangle's support (1) widened when shrinking
        let mut first = Vec::with_capacity(output);
        let mut weights = Vec::with_capacity(output);
        for o in 0..output {
            let centre = (o as f64 + 0.5) * scale;
            // Truncation toward zero, then clamping, as Pillow rounds the window's ends.
            let lo = ((centre - support + 0.5) as i64).max(0) as usize;
            let hi = ((centre + support + 0.5) as i64).min(input as i64) as usize;
            let raw: Vec<f64> = (lo..hi)
                .map(|i| triangle((i as f64 - centre + 0.5) / filter_scale))
                .collect();
            let sum: f64 = raw.iter().sum();
            let fixed = raw
                .iter()
                .map(|w| {
                    let w = if sum != 0.0 { w / sum } else { *w };
                    let v = w * f64::from(1u32 << PRECISION_BITS);
                    (if v < 0.0 { v - 0.5 } else { v + 0.5 }) as i32
                })
                .collect();
            first.push(lo);
            weights.push(fixed);
        }
        Taps { first, weights }
    }
}

/// Rounds a fixed-point sum (which started at one half) to a byte.
fn to_byte(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// `rgb` resized to `width × height` with Pillow's `Image.resize(…, BILINEAR)`: interleaved
/// RGB bytes, row-major. An axis whose size does not change is not resampled.
pub fn resize_bilinear(rgb: &RgbImage, width: usize, height: usize) -> Vec<u8> {
    let (iw, ih) = (rgb.width() as usize, rgb.height() as usize);
    let src = rgb.as_raw();
    let half = 1i64 << (PRECISION_BITS - 1);
    // Horizontal pass: ih rows of `width` pixels.
    let horizontal = if width != iw {
        let taps = Taps::new(iw, width);
        let mut out = vec![0u8; ih * width * 3];
        for y in 0..ih {
            let row = &src[y * iw * 3..(y + 1) * iw * 3];
            for x in 0..width {
                let (lo, w) = (taps.first[x], &taps.weights[x]);
                for c in 0..3 {
                    let mut acc = half;
                    for (k, wk) in w.iter().enumerate() {
                        acc += i64::from(row[(lo + k) * 3 + c]) * i64::from(*wk);
                    }
                    out[(y * width + x) * 3 + c] = to_byte(acc);
                }
            }
        }
        out
    } else {
        src.to_vec()
    };
    if height == ih {
        return horizontal;
    }
    // Vertical pass over the horizontally resized rows.
    let taps = Taps::new(ih, height);
    let mut out = vec![0u8; height * width * 3];
    for y in 0..height {
        let (lo, w) = (taps.first[y], &taps.weights[y]);
        for x in 0..width * 3 {
            let mut acc = half;
            for (k, wk) in w.iter().enumerate() {
                acc += i64::from(horizontal[(lo + k) * width * 3 + x]) * i64::from(*wk);
            }
            out[y * width * 3 + x] = to_byte(acc);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_size_is_the_identity_and_flat_stays_flat() {
        let img = RgbImage::from_fn(7, 5, |x, y| {
            ace_core::image::Rgb([x as u8 * 30, y as u8 * 40, 9])
        });
        assert_eq!(resize_bilinear(&img, 7, 5), img.as_raw().clone());
        let flat = RgbImage::from_pixel(33, 17, ace_core::image::Rgb([200, 13, 77]));
        for (w, h) in [(64, 48), (5, 3), (33, 40)] {
            let out = resize_bilinear(&flat, w, h);
            assert!(out.chunks(3).all(|p| p == [200, 13, 77]), "{w}x{h}");
        }
    }

    #[test]
    fn shrinking_averages_every_input_pixel() {
        // One bright column in four, shrunk 4×: about a quarter grey everywhere, where a
        // bilinear point sample (between columns 1 and 2 of each four) reads only black.
        let img = RgbImage::from_fn(64, 4, |x, _| {
            image::Rgb([if x % 4 == 0 { 255 } else { 0 }; 3])
        });
        let out = resize_bilinear(&img, 16, 4);
        for p in out.chunks(3) {
            assert!((40..=90).contains(&p[0]), "{p:?}");
        }
    }
}
