//! `ace render`: one frame of the configured camera as PNG files.

use std::path::Path;

use ace_core::{BuildContext, Registry, Slot, StackConfig};
use anyhow::Context;

/// A distinct colour per segmentation id (0 stays black).
fn colour(id: u32) -> [u8; 3] {
    if id == 0 {
        return [0, 0, 0];
    }
    let h = id.wrapping_mul(2_654_435_761);
    [
        (h >> 24) as u8 | 0x40,
        (h >> 16) as u8 | 0x40,
        (h >> 8) as u8 | 0x40,
    ]
}

/// The depth range a picture spreads over black to white: the 2nd to 98th percentile of the
/// valid readings, so the far floor or a stray near pixel does not wash out the table.
fn depth_range(v: &[f32]) -> (f32, f32) {
    let mut d: Vec<f32> = v
        .iter()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    if d.is_empty() {
        return (0.0, 1.0);
    }
    d.sort_by(f32::total_cmp);
    let at = |q: f64| d[((d.len() - 1) as f64 * q).round() as usize];
    (at(0.02), at(0.98))
}

pub(crate) async fn render(
    cfg: &StackConfig,
    registry: &Registry,
    out: &Path,
    seed: u64,
) -> anyhow::Result<()> {
    let ctx = BuildContext::new(cfg.base_dir.clone(), seed);
    // The arm first: a simulator's camera shares the arm's world.
    let mut arm = registry.build_arm(cfg.slot(Slot::Arm), &ctx)?;
    let mut camera = registry.build_camera(cfg.slot(Slot::Camera), &ctx)?;
    arm.connect().await?;
    let frame = camera.capture().await;
    arm.stop().await?;
    let frame = frame?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let rgb = out.join("rgb.png");
    frame
        .colour()?
        .save(&rgb)
        .with_context(|| format!("cannot write {}", rgb.display()))?;
    println!("{}", rgb.display());
    let (w, h) = frame.size();
    if let Some(d) = &frame.depth {
        let v = d.as_slice();
        // The table's range: with the camera's pose, only readings on or above the table
        // plane (z ≥ −2 cm) set it, so the floor and the far background go black.
        let on_table: Vec<f32> = match frame.extrinsics {
            Some(ext) => (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter_map(|(x, y)| {
                    let z = d.at(x, y)?;
                    let p = ext
                        * frame
                            .intrinsics
                            .unproject(ace_core::PixelPoint::new(x as f32, y as f32), f64::from(z));
                    (p.z >= -0.02).then_some(z)
                })
                .collect(),
            None => v.to_vec(),
        };
        let (lo, hi) = depth_range(&on_table);
        let img = image::GrayImage::from_fn(w, h, |x, y| {
            let z = v[(y * w + x) as usize];
            image::Luma([(255.0 * (1.0 - (z - lo) / (hi - lo).max(1e-6))).clamp(0.0, 255.0) as u8])
        });
        let p = out.join("depth.png");
        img.save(&p)
            .with_context(|| format!("cannot write {}", p.display()))?;
        println!(
            "{}  (near bright: {lo:.3} m white … {hi:.3} m black, the 2nd–98th percentiles of the readings on the table)",
            p.display()
        );
    }
    if let Some(s) = &frame.segmentation {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb(colour(s.at(x, y))));
        let p = out.join("segmentation.png");
        img.save(&p)
            .with_context(|| format!("cannot write {}", p.display()))?;
        // The legend: which colour is which object, on stdout and beside the picture.
        let legend: String = s
            .labels
            .iter()
            .map(|(&id, name)| {
                let [r, g, b] = colour(id);
                format!("#{r:02x}{g:02x}{b:02x}  {id:>4}  {name}\n")
            })
            .collect();
        let lp = out.join("segmentation-legend.txt");
        std::fs::write(&lp, &legend).with_context(|| format!("cannot write {}", lp.display()))?;
        println!("{}  (legend: {})", p.display(), lp.display());
        print!("{legend}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_depth_range_ignores_outliers_and_missing_readings() {
        let mut v: Vec<f32> = (0..100).map(|i| 0.5 + i as f32 * 0.001).collect();
        v.extend([0.0, f32::NAN, 50.0]);
        let (lo, hi) = super::depth_range(&v);
        assert!(
            (lo - 0.502).abs() < 0.002 && (hi - 0.597).abs() < 0.003,
            "{lo} {hi}"
        );
    }
}
