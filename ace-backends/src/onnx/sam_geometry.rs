//! Where a frame sits in a SAM encoder's input, and the way back: image pre-processing, point
//! prompts in input pixels, and mask pixels for frame pixels.

use ace_core::PixelPoint;
use serde::Deserialize;

/// How a frame is fitted into the encoder's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Resize {
    /// SAM's `ResizeLongestSide`: keep the aspect ratio, scale until the image touches the
    /// input's border, pad the rest (bottom and right) with zeros after normalising. What the
    /// official SAM decoder assumes when it maps its masks back to `orig_im_size`.
    #[default]
    LongestSide,
    /// Stretch the frame to the input's size.
    Stretch,
}

/// A frame of `frame` pixels placed into an encoder input of `input` pixels (both
/// `(width, height)`): the image covers the top-left `resized` pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The frame's `(width, height)`.
    pub frame: (usize, usize),
    /// The encoder input's `(width, height)`.
    pub input: (usize, usize),
    /// The resized image's `(width, height)` inside the input.
    pub resized: (usize, usize),
}

impl Placement {
    /// The placement of a `frame`-sized image in an `input`-sized encoder input.
    pub fn new(frame: (usize, usize), input: (usize, usize), resize: Resize) -> Self {
        let resized = match resize {
            Resize::Stretch => input,
            Resize::LongestSide => {
                let scale = (input.0 as f64 / frame.0 as f64).min(input.1 as f64 / frame.1 as f64);
                let fit = |n: usize, max: usize| ((n as f64 * scale + 0.5) as usize).clamp(1, max);
                (fit(frame.0, input.0), fit(frame.1, input.1))
            }
        };
        Placement {
            frame,
            input,
            resized,
        }
    }

    /// The encoder input `f32[3, H, W]`: the frame resized as SAM's preprocessing does
    /// (Pillow's antialiased bilinear, rounded to bytes: [`super::sam_resize`]), then
    /// `(v − mean) / std` per channel on the 0..255 scale, zero padding after normalising.
    pub fn image(&self, rgb: &image::RgbImage, mean: [f32; 3], std: [f32; 3]) -> Vec<f32> {
        let (iw, ih) = self.input;
        let (rw, rh) = self.resized;
        let resized = super::sam_resize::resize_bilinear(rgb, rw, rh);
        let mut out = vec![0f32; 3 * iw * ih];
        for y in 0..rh {
            for x in 0..rw {
                for c in 0..3 {
                    let v = f32::from(resized[(y * rw + x) * 3 + c]);
                    out[c * iw * ih + y * iw + x] = (v - mean[c]) / std[c];
                }
            }
        }
        out
    }

    /// A frame point in encoder-input pixels (SAM's `apply_coords`).
    pub fn point(&self, p: PixelPoint) -> [f32; 2] {
        [
            (f64::from(p.x) * self.resized.0 as f64 / self.frame.0 as f64) as f32,
            (f64::from(p.y) * self.resized.1 as f64 / self.frame.1 as f64) as f32,
        ]
    }

    /// For a decoder mask of `mask` = `(width, height)` pixels, the mask pixel a frame pixel
    /// reads (nearest neighbour). A frame-sized mask (the official SAM decoder, which resizes
    /// to `orig_im_size` itself) is read as it is; any other covers the encoder input, so the
    /// padding is cropped first.
    pub fn mask_lookup(&self, mask: (usize, usize)) -> MaskLookup {
        let (mw, mh) = mask;
        let (fw, fh) = self.frame;
        // Frame pixel i of n reads mask pixel i·(m·resized/input)/n: the image part of the
        // mask (resized/input of its m pixels) stretched over the frame's n pixels.
        let axis = |n: usize, m: usize, resized: usize, input: usize| -> Vec<usize> {
            (0..n)
                .map(|i| {
                    let j = (i as u64 * m as u64 * resized as u64) / (n as u64 * input as u64);
                    (j as usize).min(m - 1)
                })
                .collect()
        };
        let frame_sized = (mw, mh) == self.frame;
        let xs = if frame_sized {
            (0..fw).collect()
        } else {
            axis(fw, mw, self.resized.0, self.input.0)
        };
        let ys = if frame_sized {
            (0..fh).collect()
        } else {
            axis(fh, mh, self.resized.1, self.input.1)
        };
        MaskLookup { xs, ys, width: mw }
    }
}

/// Precomputed nearest-neighbour indices from frame pixels into one decoder mask.
#[derive(Debug, Clone)]
pub struct MaskLookup {
    xs: Vec<usize>,
    ys: Vec<usize>,
    width: usize,
}

impl MaskLookup {
    /// The index into a row-major mask plane for frame pixel `(x, y)`.
    pub fn index(&self, x: u32, y: u32) -> usize {
        self.ys[y as usize] * self.width + self.xs[x as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn longest_side_keeps_the_aspect_ratio_and_pads() {
        let p = Placement::new((640, 480), (1024, 1024), Resize::LongestSide);
        assert_eq!(p.resized, (1024, 768));
        let q = p.point(PixelPoint::new(320.0, 240.0));
        assert_eq!(q, [512.0, 384.0]);
        let s = Placement::new((640, 480), (1024, 1024), Resize::Stretch);
        assert_eq!(s.point(PixelPoint::new(320.0, 240.0)), [512.0, 512.0]);
    }

    #[test]
    fn a_low_res_mask_is_cropped_to_the_image_then_read_nearest() {
        // 80x60 frame in a 64x64 input: the image covers 64x48; a 16x16 mask covers the input.
        let p = Placement::new((80, 60), (64, 64), Resize::LongestSide);
        let l = p.mask_lookup((16, 16));
        // The frame's last row reads mask row 11 (48/64 of 16 rows = 12 rows of image).
        assert_eq!(l.index(0, 59), 11 * 16);
        assert_eq!(l.index(79, 0), 15);
        // A frame-sized mask is read as it is.
        let l = p.mask_lookup((80, 60));
        assert_eq!(l.index(79, 59), 59 * 80 + 79);
        // Stretch: the whole mask is the image.
        let s = Placement::new((80, 60), (64, 64), Resize::Stretch);
        assert_eq!(s.mask_lookup((16, 16)).index(0, 59), 15 * 16);
    }
}
