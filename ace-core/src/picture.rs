//! Review pictures that explain themselves: the mask's overlay scaled up for a screen, with a
//! legend strip under it (the two roles' colours named, and a caption: the step, the stage, a
//! score). The same colours mean the same thing in every picture ace writes.

use image::{Rgb, RgbImage};

use crate::error::Result;
use crate::mask::GoalMask;

/// The pick region's colour in every picture.
pub const PICK_RGB: [u8; 3] = [255, 140, 0];
/// The place region's colour in every picture.
pub const PLACE_RGB: [u8; 3] = [0, 200, 255];

/// Pictures smaller than this on their longer side are scaled up by the least whole factor
/// that reaches it.
const SCREEN_PX: u32 = 900;
/// Height of the legend strip, pixels (two text lines of the 8 × 8 font at scale 2, and room).
const STRIP_PX: u32 = 48;
const INK: Rgb<u8> = Rgb([235, 235, 235]);
const PAPER: Rgb<u8> = Rgb([24, 24, 24]);

/// The overlay of `mask` on `rgb` (see [`GoalMask::overlay`]), scaled up by a whole factor
/// (nearest neighbour, so pixels stay pixels) to at least 900 px on its longer side, over a
/// strip with a legend — a swatch of each role's colour named "pick" and "place" — and
/// `caption` (wrapped once onto a smaller line, then cut with "..."; non-ASCII shown as `?`).
///
/// # Errors
/// When the mask and the frame differ in size.
pub fn review_picture(mask: &GoalMask, rgb: &RgbImage, caption: &str) -> Result<RgbImage> {
    let overlay = mask.overlay(rgb)?;
    let (w, h) = overlay.dimensions();
    let k = SCREEN_PX.div_ceil(w.max(h).max(1)).max(1);
    let (sw, sh) = (w * k, h * k);
    let mut out = RgbImage::from_pixel(sw, sh + STRIP_PX, PAPER);
    for (x, y, p) in overlay.enumerate_pixels() {
        for dy in 0..k {
            for dx in 0..k {
                out.put_pixel(x * k + dx, y * k + dy, *p);
            }
        }
    }
    let top = sh + 6;
    let mut x = 8;
    for (colour, name) in [(PICK_RGB, "pick"), (PLACE_RGB, "place")] {
        fill(&mut out, x, top, 16, 16, Rgb(colour));
        x = text(&mut out, x + 22, top, name, 2, INK) + 16;
    }
    // The caption at scale 2 after the legend; what does not fit goes on a smaller second line.
    let room = (sw.saturating_sub(x + 8) / 16) as usize;
    let chars: Vec<char> = caption.chars().collect();
    if chars.len() <= room {
        text(&mut out, x, top, caption, 2, INK);
    } else {
        let first: String = chars[..room].iter().collect();
        let rest: String = chars[room..].iter().collect();
        text(&mut out, x, top, &first, 2, INK);
        let room2 = (sw.saturating_sub(x + 8) / 8) as usize;
        text(&mut out, x, top + 22, &fit(&rest, room2), 1, INK);
    }
    Ok(out)
}

/// [`review_picture`] with each of `marks` numbered where it was last seen: a white number on
/// a dark tab just above the object (the pick and place colours stay the mask's alone).
///
/// # Errors
/// When the mask and the frame differ in size.
pub fn review_picture_marked(
    mask: &GoalMask,
    rgb: &RgbImage,
    caption: &str,
    marks: &[crate::traits::Mark],
) -> Result<RgbImage> {
    let mut out = review_picture(mask, rgb, caption)?;
    let (w, h) = rgb.dimensions();
    let k = SCREEN_PX.div_ceil(w.max(h).max(1)).max(1);
    for m in marks {
        let label = m.number.to_string();
        let tw = 16 * label.len() as u32 + 6;
        let x = ((m.at.x.max(0.0) as u32) * k).saturating_sub(tw / 2);
        // An object's number sits above it (its top face stays visible), a place's on it.
        let lift = if m.zone { 11 } else { 26 + 6 * k };
        let y = ((m.at.y.max(0.0) as u32) * k).saturating_sub(lift);
        if x + tw > w * k || y + 22 > h * k {
            continue;
        }
        // Places on a tab in the place colour's dark shade, objects on a black one.
        let tab = if m.zone {
            Rgb([0, 70, 95])
        } else {
            Rgb([20, 20, 20])
        };
        fill(&mut out, x, y, tw, 22, tab);
        text(&mut out, x + 3, y + 3, &label, 2, Rgb([255, 255, 255]));
    }
    Ok(out)
}

/// `s` in at most `n` characters, "..." marking a cut.
fn fit(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        return s.to_string();
    }
    let keep = n.saturating_sub(3);
    s.chars().take(keep).chain("...".chars()).take(n).collect()
}

fn fill(img: &mut RgbImage, x0: u32, y0: u32, w: u32, h: u32, c: Rgb<u8>) {
    for y in y0..(y0 + h).min(img.height()) {
        for x in x0..(x0 + w).min(img.width()) {
            img.put_pixel(x, y, c);
        }
    }
}

/// Draws `s` with the 8 × 8 public-domain font at `scale`; returns the x after it.
fn text(img: &mut RgbImage, x0: u32, y0: u32, s: &str, scale: u32, c: Rgb<u8>) -> u32 {
    let mut x = x0;
    for ch in s.chars() {
        let code = if ch.is_ascii() && !ch.is_ascii_control() {
            ch as usize
        } else {
            '?' as usize
        };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8u32 {
                if bits & (1 << col) != 0 {
                    fill(
                        img,
                        x + col * scale,
                        y0 + row as u32 * scale,
                        scale,
                        scale,
                        c,
                    );
                }
            }
        }
        x += 8 * scale;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mask::{BBox, BinaryMask, PixelPoint};

    #[test]
    fn marks_are_numbered_above_their_objects() {
        let pick = BinaryMask::rect(
            320,
            240,
            BBox {
                x0: 40,
                y0: 40,
                x1: 60,
                y1: 60,
            },
        );
        let mask = GoalMask::compose(&pick, PixelPoint::new(200.0, 120.0)).unwrap();
        let rgb = RgbImage::from_pixel(320, 240, Rgb([90, 90, 90]));
        let mark = crate::traits::Mark {
            number: 7,
            object_id: "cube_7".into(),
            name: "7 cube".into(),
            at: PixelPoint::new(100.0, 100.0),
            zone: false,
        };
        let plain = review_picture(&mask, &rgb, "s1").unwrap();
        let marked = review_picture_marked(&mask, &rgb, "s1", &[mark]).unwrap();
        let white = |p: &RgbImage, ys: std::ops::Range<u32>| {
            ys.flat_map(|y| (250..350).map(move |x| (x, y)))
                .filter(|&(x, y)| p.get_pixel(x, y).0 == [255, 255, 255])
                .count()
        };
        // A white numeral on its tab just above (100, 100) × 3, none in the plain picture.
        assert!(white(&marked, 240..300) > 20);
        assert_eq!(white(&plain, 240..300), 0);
    }

    #[test]
    fn the_picture_is_scaled_for_a_screen_and_has_its_legend() {
        let pick = BinaryMask::rect(
            320,
            240,
            BBox {
                x0: 40,
                y0: 40,
                x1: 60,
                y1: 60,
            },
        );
        let mask = GoalMask::compose(&pick, PixelPoint::new(200.0, 120.0)).unwrap();
        let rgb = RgbImage::from_pixel(320, 240, Rgb([90, 90, 90]));
        let p = review_picture(&mask, &rgb, "s1 pick the 7 cube, place into slot 1").unwrap();
        assert_eq!(p.dimensions(), (960, 720 + STRIP_PX));
        // The pick region's outline, scaled 3×, in the pick colour.
        assert_eq!(p.get_pixel(40 * 3, 50 * 3).0, PICK_RGB);
        // The legend's two swatches in the roles' colours, and text in the strip.
        let strip = |c: [u8; 3]| {
            (720..720 + STRIP_PX)
                .flat_map(|y| (0..960).map(move |x| (x, y)))
                .filter(|&(x, y)| p.get_pixel(x, y).0 == c)
                .count()
        };
        assert_eq!(strip(PICK_RGB), 256);
        assert_eq!(strip(PLACE_RGB), 256);
        assert!(strip(INK.0) > 500, "caption and names drawn");
    }

    #[test]
    fn a_long_caption_is_cut_visibly() {
        assert_eq!(fit("abcdefghij", 6), "abc...");
        assert_eq!(fit("abc", 6), "abc");
    }
}
