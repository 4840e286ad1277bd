//! Cube face textures drawn from a 5×7 bitmap font the project defines, so no font file is
//! needed: digits 0–9 and the operators + − × =.

/// 5×7 glyphs, one `u8` per row, bit 4 = leftmost column.
fn glyph(symbol: &str) -> Option<[u8; 7]> {
    Some(match symbol {
        "0" => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        "1" => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        "2" => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        "3" => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        "4" => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        "5" => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        "6" => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        "7" => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        "8" => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        "9" => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        "+" => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        "-" => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        "×" => [0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x00],
        "=" => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        _ => return None,
    })
}

/// A square RGB face: the symbol in dark ink, centred on `background`, `size` pixels wide.
pub(crate) fn face(symbol: &str, background: [u8; 3], size: u32) -> Option<image::RgbImage> {
    let rows = glyph(symbol)?;
    let mut img = image::RgbImage::from_pixel(size, size, image::Rgb(background));
    // 7 rows plus a margin of 1.5 cells on each side.
    let cell = (size as f32 / 10.0).floor().max(1.0) as u32;
    let x0 = (size - 5 * cell) / 2;
    let y0 = (size - 7 * cell) / 2;
    for (r, bits) in rows.iter().enumerate() {
        for c in 0..5u32 {
            if bits & (0x10 >> c) != 0 {
                for dy in 0..cell {
                    for dx in 0..cell {
                        img.put_pixel(
                            x0 + c * cell + dx,
                            y0 + r as u32 * cell + dy,
                            image::Rgb([20, 20, 20]),
                        );
                    }
                }
            }
        }
    }
    Some(img)
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_symbol_has_ink() {
        for s in [
            "0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "+", "-", "×", "=",
        ] {
            let img = super::face(s, [250, 250, 250], 64).unwrap();
            let ink = img.pixels().filter(|p| p.0 == [20, 20, 20]).count();
            assert!(ink > 30, "{s}: {ink}");
        }
        assert!(super::face("?", [0, 0, 0], 64).is_none());
    }
}
