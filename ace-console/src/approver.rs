//! `[approval] kind = "web"`: proposals go on the console's page and the first tab to answer
//! decides.

use std::io::Cursor;
use std::sync::Arc;

use ace_core::{Approver, BackendInfo, Error, ErrorKind, Proposal, Result, Verdict};
use async_trait::async_trait;
use serde::Deserialize;

use crate::hub::{Console, Pending, ReviewView};

/// `[approval] kind = "web"` keys: where `ace run` serves the console.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct WebConfig {
    /// The address to bind (default `127.0.0.1`; anything but loopback also needs
    /// `allow_remote`).
    pub bind: String,
    /// The port (0: any free one; the URL printed says which).
    pub port: u16,
    /// Allow binding to an address other machines can reach (see docs/console.md for why
    /// that is dangerous).
    pub allow_remote: bool,
}

impl Default for WebConfig {
    fn default() -> Self {
        WebConfig {
            bind: "127.0.0.1".into(),
            port: 0,
            allow_remote: false,
        }
    }
}

/// A person at the console's page.
#[derive(Debug, Clone)]
pub struct WebApprover {
    console: Console,
}

impl WebApprover {
    /// An approver putting its reviews on `console`.
    pub fn new(console: Console) -> Self {
        WebApprover { console }
    }
}

fn png(img: image::DynamicImage) -> Result<Arc<Vec<u8>>> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| Error::backend("encoding a review picture failed").with_source(e))?;
    Ok(Arc::new(out))
}

#[async_trait]
impl Approver for WebApprover {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "web",
            "a person approves, corrects or rejects on the console's web page",
            [],
        )
    }

    async fn review(&self, p: &Proposal) -> Result<Verdict> {
        let rgb = p.frame.colour()?;
        let overlay = p.mask.overlay(rgb)?;
        let pending = Pending {
            overlay_png: png(overlay.into())?,
            frame_png: png(rgb.clone().into())?,
            mask_png: Arc::new(p.mask.to_png()?),
            size: p.frame.size(),
            answer: None,
            answered: None,
        };
        let view = ReviewView {
            id: 0,
            step_id: p.step.id.clone(),
            text: p.step.describe(),
            rationale: p.step.rationale.clone(),
            attempt: p.attempt,
            round: p.round,
            width: p.frame.size().0,
            height: p.frame.size().1,
            pick_area: p.mask.pick().area(),
            place_area: p.mask.place().area(),
            marks: p
                .marks
                .iter()
                .map(|m| crate::hub::MarkView {
                    number: m.number,
                    name: m.name.clone(),
                    x: m.at.x,
                    y: m.at.y,
                    zone: m.zone,
                })
                .collect(),
        };
        let (_, rx) = self.console.open_review(view, pending);
        rx.await.map_err(|_| {
            Error::new(
                ErrorKind::Cancelled,
                "the console closed before anyone answered the review",
            )
        })
    }
}
