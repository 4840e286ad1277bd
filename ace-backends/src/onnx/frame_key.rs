//! Cache keys for per-frame results.

use ace_core::Frame;

/// Which image a cached result (an embedding, an analysis) was computed for: its size and a
/// hash of every pixel. Not the camera's name and sequence number: a replay, a lab's own camera or a restarted count repeats
/// those for different images, and an embedding of the wrong image is a silent wrong answer.
/// Hashing a 320×240 frame takes ~0.1 ms, against ~1 s (MobileSAM) to ~12 s (vit_b) of
/// encoding; a 64-bit hash makes a collision between two frames of one run negligible.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct FrameKey {
    /// The image's `(width, height)`.
    pub(crate) size: (u32, u32),
    pixels: u64,
}

impl FrameKey {
    /// The key of a frame's image.
    pub(crate) fn of(frame: &Frame) -> Self {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        frame.rgb.as_ref().map(|rgb| rgb.as_raw()).hash(&mut h);
        FrameKey {
            size: frame.size(),
            pixels: h.finish(),
        }
    }
}
