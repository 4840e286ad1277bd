//! Filling a convex quadrilateral of image points: how a rectangle on the table (a zone) becomes
//! a mask once its corners are projected.

use ace_core::{BinaryMask, PixelPoint};

/// The pixels of a `width × height` image inside the convex quad `corners` (in order, either
/// winding): a pixel is inside when it lies on the same side of all four edges.
pub fn fill_convex_quad(width: u32, height: u32, corners: &[PixelPoint; 4]) -> BinaryMask {
    let inside = |x: f32, y: f32| {
        let mut sign = 0.0f32;
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let cross = (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x);
            if cross != 0.0 {
                if sign == 0.0 {
                    sign = cross.signum();
                } else if cross.signum() != sign {
                    return false;
                }
            }
        }
        true
    };
    BinaryMask::from_fn(width, height, |x, y| inside(x as f32, y as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_fills_its_pixels_either_winding() {
        let c =
            [(2.0, 2.0), (6.0, 2.0), (6.0, 5.0), (2.0, 5.0)].map(|(x, y)| PixelPoint::new(x, y));
        let m = fill_convex_quad(10, 8, &c);
        assert_eq!(m.area(), 5 * 4);
        let mut r = c;
        r.reverse();
        assert_eq!(fill_convex_quad(10, 8, &r), m);
    }
}
