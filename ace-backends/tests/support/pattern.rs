//! The synthetic frame of `tools/onnx/make_resize_reference.py::pattern` (blocks, stripes and a
//! diagonal: sharp edges at every scale), for tests whose Python references compute it too.

/// The pattern at `width × height`.
pub fn resize_pattern(width: u32, height: u32) -> ace_core::image::RgbImage {
    ace_core::image::RgbImage::from_fn(width, height, |x, y| {
        let (x, y) = (i64::from(x), i64::from(y));
        ace_core::image::Rgb(std::array::from_fn(|c| {
            let mut v = (x / 7) * 37 + (y / 5) * 101 + c as i64 * 59 + (x * y) / 97;
            if (x + 2 * y) % 23 < 3 {
                v = 255 - v % 256;
            }
            (v % 256) as u8
        }))
    })
}
