//! What a step leaves in memory beside its records: the object's identity, region and
//! appearance reference (a PNG crop and its mean colour), and the masks and overlays it showed.

use super::Run;
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::mask::{BinaryMask, GoalMask};
use crate::memory::{AppearanceRef, ObjectRecord, Record};
use crate::workflow::ObjectId;

impl Run {
    /// Keeps the pick object's identity, region and an appearance reference in task memory.
    pub(super) async fn remember_object(
        &mut self,
        region: BinaryMask,
        object_id: Option<&ObjectId>,
        label: &str,
        frame: &Frame,
    ) -> Result<()> {
        let id = object_id
            .cloned()
            .unwrap_or_else(|| label.trim().to_lowercase().replace(' ', "_"));
        let mut object = self.mem.objects.get(&id).cloned().unwrap_or(ObjectRecord {
            id: id.clone(),
            name: label.to_string(),
            ..Default::default()
        });
        object.position = region.centroid();
        object.last_mask = Some(region.clone());
        self.commit(Record::ObjectUpserted { object }).await?;
        let rgb = frame.colour()?;
        let mean_rgb = mean_colour(rgb, &region);
        let artifact = match region.bbox() {
            Some(b) => {
                let crop =
                    image::imageops::crop_imm(rgb, b.x0, b.y0, b.width(), b.height()).to_image();
                let png = encode_png(&crop)?;
                let name = format!("appearance/{id}-{}.png", frame.sequence);
                self.parts
                    .store
                    .put_artifact(&self.task, &name, &png)
                    .await?
            }
            None => None,
        };
        self.commit(Record::AppearanceStored {
            appearance: AppearanceRef {
                object_id: id,
                frame_id: frame.sequence,
                artifact,
                mean_rgb,
            },
        })
        .await
    }

    /// Journals the mask as a PNG and, with `save_frames`, its review picture (the overlay
    /// scaled for a screen, with a legend and `caption`).
    pub(super) async fn save_mask(
        &self,
        step: &str,
        attempt: u32,
        tag: &str,
        mask: &GoalMask,
        frame: &Frame,
        caption: &str,
    ) -> Result<Option<String>> {
        let store = &self.parts.store;
        let base = format!("{step}-a{attempt}-{tag}");
        let path = store
            .put_artifact(&self.task, &format!("masks/{base}.png"), &mask.to_png()?)
            .await?;
        if self.parts.config.save_frames {
            let overlay = crate::picture::review_picture(
                mask,
                frame.colour()?,
                &format!("{step} attempt {attempt} {tag}: {caption}"),
            )?;
            store
                .put_artifact(
                    &self.task,
                    &format!("overlays/{base}.png"),
                    &encode_png(&overlay)?,
                )
                .await?;
        }
        Ok(path)
    }
}

pub(super) fn mean_colour(rgb: &image::RgbImage, region: &BinaryMask) -> [u8; 3] {
    let mut sum = [0u64; 3];
    let mut n = 0u64;
    if region.size() == rgb.dimensions() {
        for (x, y, px) in rgb.enumerate_pixels() {
            if region.get(x, y) {
                for (s, &v) in sum.iter_mut().zip(&px.0) {
                    *s += v as u64;
                }
                n += 1;
            }
        }
    }
    if n == 0 {
        return [0; 3];
    }
    [(sum[0] / n) as u8, (sum[1] / n) as u8, (sum[2] / n) as u8]
}

pub(crate) fn encode_png(img: &image::RgbImage) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| Error::backend("PNG encoding failed").with_source(e))?;
    Ok(out)
}
