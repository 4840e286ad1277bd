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
        .rgb
        .save(&rgb)
        .with_context(|| format!("cannot write {}", rgb.display()))?;
    println!("{}", rgb.display());
    let (w, h) = frame.size();
    if let Some(d) = &frame.depth {
        let v = d.as_slice();
        let (lo, hi) = v
            .iter()
            .filter(|x| x.is_finite())
            .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let img = image::GrayImage::from_fn(w, h, |x, y| {
            let z = v[(y * w + x) as usize];
            image::Luma([(255.0 * (1.0 - (z - lo) / (hi - lo).max(1e-6))).clamp(0.0, 255.0) as u8])
        });
        let p = out.join("depth.png");
        img.save(&p)
            .with_context(|| format!("cannot write {}", p.display()))?;
        println!("{}  (near bright, {lo:.3}–{hi:.3} m)", p.display());
    }
    if let Some(s) = &frame.segmentation {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb(colour(s.at(x, y))));
        let p = out.join("segmentation.png");
        img.save(&p)
            .with_context(|| format!("cannot write {}", p.display()))?;
        let names: Vec<&str> = s
            .labels
            .values()
            .filter(|n| n.starts_with("cube"))
            .map(String::as_str)
            .collect();
        println!("{}  (objects: {})", p.display(), names.join(", "));
    }
    Ok(())
}
