//! What a learned policy sees and emits, in the units LeRobot trains in.
//!
//! ACE's traits speak radians and a gripper opening in 0..1 (see [`JointState`]). A LeRobot
//! SO-101 checkpoint is trained on joint positions in degrees and a gripper in 0..100, so a
//! checkpoint runs here unchanged only if the state and actions are converted at this boundary.
//! Images are CHW `f32` in `[0, 1]` (what LeRobot's camera pipeline hands the normaliser); the
//! goal mask becomes such an image: pick pixels 127/255 ≈ 0.5, place pixels 1.0, the rest 0.

use std::borrow::Cow;
use std::time::Duration;

use ace_core::{ActionChunk, ArmInfo, Error, Frame, GoalMask, JointCommand, JointState, Result};
use image::RgbImage;
use serde::Deserialize;

/// The units of `observation.state` and `action` in a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Units {
    /// LeRobot's SO-101 units: joints in degrees, gripper 0 (closed) … 100 (open).
    #[default]
    Lerobot,
    /// ACE's own units: joints in radians, gripper 0 … 1.
    Radians,
}

impl Units {
    fn joint_scale(self) -> f64 {
        match self {
            Units::Lerobot => 180.0 / std::f64::consts::PI,
            Units::Radians => 1.0,
        }
    }

    fn gripper_scale(self) -> f64 {
        match self {
            Units::Lerobot => 100.0,
            Units::Radians => 1.0,
        }
    }
}

/// `observation.state`: the arm joints, then the gripper when the arm has one.
pub fn state_vector(joints: &JointState, units: Units) -> Vec<f32> {
    let mut v: Vec<f32> = joints
        .positions
        .iter()
        .map(|q| (q * units.joint_scale()) as f32)
        .collect();
    if let Some(g) = joints.gripper {
        v.push((g * units.gripper_scale()) as f32);
    }
    v
}

/// One action row back into a command for an arm with `n_joints` joints (plus the gripper).
///
/// # Errors
/// [`ace_core::ErrorKind::Backend`] when the row is not `n_joints (+1)` long or holds a
/// non-finite value.
pub fn command_from_action(
    action: &[f32],
    n_joints: usize,
    has_gripper: bool,
    units: Units,
) -> Result<JointCommand> {
    let want = n_joints + usize::from(has_gripper);
    if action.len() != want {
        return Err(Error::backend(format!(
            "the policy's action has {} values; this arm takes {want} ({n_joints} joints{})",
            action.len(),
            if has_gripper { " + gripper" } else { "" }
        )));
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(Error::backend(format!(
            "the policy's action {i} is {} (not finite)",
            action[i]
        )));
    }
    let positions = action[..n_joints]
        .iter()
        .map(|a| f64::from(*a) / units.joint_scale())
        .collect();
    let gripper =
        has_gripper.then(|| (f64::from(action[n_joints]) / units.gripper_scale()).clamp(0.0, 1.0));
    Ok(JointCommand { positions, gripper })
}

/// A primitive's action budget: the actions the engine reported executed (it runs a prefix of
/// each chunk, receding horizon) against an optional limit. A learned policy cannot tell when a
/// primitive is over, so the chunk that reaches the limit carries `done_hint`.
#[derive(Debug, Clone, Default)]
pub struct ActionBudget {
    limit: Option<usize>,
    executed: usize,
}

impl ActionBudget {
    /// A budget of `limit` executed actions per primitive (`None`: no limit).
    pub fn new(limit: Option<usize>) -> Self {
        ActionBudget { limit, executed: 0 }
    }

    /// A new primitive.
    pub fn reset(&mut self) {
        self.executed = 0;
    }

    /// Counts what ran of the previous chunk and returns how many actions the next one may
    /// hold: `None` without a limit, `Some(0)` once the budget is used up.
    pub fn record(&mut self, executed_last: usize) -> Option<usize> {
        self.executed += executed_last;
        self.limit.map(|m| m.saturating_sub(self.executed))
    }
}

/// An action chunk from model rows in `units`: at most `remaining` of them (see
/// [`ActionBudget::record`]), `done_hint` set when they use the budget up.
///
/// # Errors
/// As [`command_from_action`], with the row's index as context `step`.
pub fn chunk_from_rows<'a>(
    rows: impl IntoIterator<Item = &'a [f32]>,
    remaining: Option<usize>,
    arm: &ArmInfo,
    units: Units,
    dt: Duration,
) -> Result<ActionChunk> {
    let actions = rows
        .into_iter()
        .take(remaining.unwrap_or(usize::MAX))
        .enumerate()
        .map(|(t, row)| {
            command_from_action(row, arm.joints.len(), arm.has_gripper, units)
                .map_err(|e| e.with_context("step", t))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ActionChunk {
        done_hint: remaining.is_some_and(|r| actions.len() >= r),
        actions,
        dt,
    })
}

/// The goal mask's pixels at a policy's input size, row-major: the mask's own when the sizes
/// agree, else the pixel nearest to each output pixel's centre, `floor((x + 0.5) · mw / width)`
/// (the `image` crate's `FilterType::Nearest` rule), so the three mask values stay exactly
/// three. `ace record` stores its masks with this very function and [`mask_image`] reads
/// through it, so a policy trained on a downsized dataset sees the mask where its
/// demonstrations had it (`floor(x · mw / width)` would shift it by up to one camera pixel).
pub fn resize_mask(mask: &GoalMask, width: u32, height: u32) -> Cow<'_, [u8]> {
    let (mw, mh) = (mask.width() as usize, mask.height() as usize);
    let bytes = mask.as_bytes();
    if (mw, mh) == (width as usize, height as usize) {
        return Cow::Borrowed(bytes);
    }
    let (w, h) = (width as usize, height as usize);
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let sy = ((2 * y + 1) * mh / (2 * h)).min(mh - 1);
        for x in 0..w {
            let sx = ((2 * x + 1) * mw / (2 * w)).min(mw - 1);
            out.push(bytes[sy * mw + sx]);
        }
    }
    Cow::Owned(out)
}

/// The goal mask as a `channels`×`height`×`width` image in `[0, 1]` (value / 255), sized by
/// [`resize_mask`].
pub fn mask_image(mask: &GoalMask, channels: usize, height: usize, width: usize) -> Vec<f32> {
    let plane = resize_mask(mask, width as u32, height as u32)
        .iter()
        .map(|&v| f32::from(v) / 255.0)
        .collect();
    repeat_plane(plane, channels)
}

/// A camera image at a policy's input size: unchanged when the sizes agree, else resized with
/// the `image` crate's triangle filter (bilinear, antialiased when shrinking). `ace record`
/// stores its colour images with this very function, so an RGB policy trained on a downsized
/// dataset sees at run time the pixels its demonstrations had.
pub fn resize_rgb(rgb: &RgbImage, width: u32, height: u32) -> Cow<'_, RgbImage> {
    if rgb.dimensions() == (width, height) {
        Cow::Borrowed(rgb)
    } else {
        Cow::Owned(image::imageops::resize(
            rgb,
            width,
            height,
            image::imageops::FilterType::Triangle,
        ))
    }
}

/// The frame's RGB as a 3×`height`×`width` image in `[0, 1]`, sized by [`resize_rgb`].
///
/// # Errors
/// As [`Frame::colour`], for a frame without colour.
pub fn rgb_image(frame: &Frame, height: usize, width: usize) -> Result<Vec<f32>> {
    let rgb = resize_rgb(frame.colour()?, width as u32, height as u32);
    let plane = height * width;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in rgb.pixels().enumerate() {
        for c in 0..3 {
            out[c * plane + i] = f32::from(px[c]) / 255.0;
        }
    }
    Ok(out)
}

fn repeat_plane(plane: Vec<f32>, channels: usize) -> Vec<f32> {
    if channels == 1 {
        return plane;
    }
    let mut out = Vec::with_capacity(plane.len() * channels);
    for _ in 0..channels {
        out.extend_from_slice(&plane);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ace_core::BinaryMask;
    use std::time::Duration;

    #[test]
    fn state_and_action_round_trip_in_lerobot_units() {
        let joints = JointState {
            positions: vec![std::f64::consts::FRAC_PI_2, -0.5],
            gripper: Some(0.25),
            velocities: None,
            timestamp: Duration::ZERO,
        };
        let s = state_vector(&joints, Units::Lerobot);
        assert!(
            (s[0] - 90.0).abs() < 1e-4 && (s[2] - 25.0).abs() < 1e-5,
            "{s:?}"
        );
        let cmd = command_from_action(&s, 2, true, Units::Lerobot).unwrap();
        assert!((cmd.positions[1] + 0.5).abs() < 1e-6);
        assert!((cmd.gripper.unwrap() - 0.25).abs() < 1e-6);
    }

    #[test]
    fn a_short_or_nan_action_is_a_clear_error() {
        let e = command_from_action(&[1.0, 2.0], 5, true, Units::Lerobot).unwrap_err();
        assert!(
            e.to_string().contains("has 2 values; this arm takes 6"),
            "{e}"
        );
        let e = command_from_action(&[1.0, f32::NAN], 1, true, Units::Lerobot).unwrap_err();
        assert!(e.to_string().contains("action 1 is NaN"), "{e}");
    }

    #[test]
    fn mask_image_keeps_the_three_values() {
        let pick = BinaryMask::from_fn(8, 4, |x, _| x < 2);
        let place = BinaryMask::from_fn(8, 4, |x, _| x >= 6);
        let mask = GoalMask::from_regions(&pick, &place).unwrap();
        let img = mask_image(&mask, 3, 2, 4);
        assert_eq!(img.len(), 24);
        assert_eq!(&img[..4], &[127.0 / 255.0, 0.0, 0.0, 1.0]);
        assert_eq!(&img[..8], &img[8..16]);
    }

    #[test]
    fn mask_image_samples_as_images_nearest() {
        // A 320×240 camera mask downsized by `resize_mask` (what `ace record` stores, and the
        // policy's input) must be the pixels of image's Nearest, the rule of every dataset
        // recorded before `resize_mask` existed.
        let pick = BinaryMask::from_fn(320, 240, |x, y| (x * 7 + y * 3) % 11 < 3);
        let place = BinaryMask::from_fn(320, 240, |x, y| {
            (x + y * 5) % 13 == 0 && (x * 7 + y * 3) % 11 >= 3
        });
        let mask = GoalMask::from_regions(&pick, &place).unwrap();
        let gray = image::GrayImage::from_raw(320, 240, mask.as_bytes().to_vec()).unwrap();
        for (w, h) in [(128, 96), (96, 72), (320, 240), (333, 250)] {
            let stored = image::imageops::resize(&gray, w, h, image::imageops::FilterType::Nearest);
            let img = mask_image(&mask, 1, h as usize, w as usize);
            let ours: Vec<u8> = img.iter().map(|v| (v * 255.0).round() as u8).collect();
            assert!(ours == stored.as_raw().as_slice(), "{w}×{h}");
        }
    }

    #[test]
    fn rgb_image_is_chw_of_the_recorders_pixels() {
        let rgb =
            image::RgbImage::from_fn(40, 30, |x, y| image::Rgb([x as u8 * 6, y as u8 * 8, 7]));
        let frame = Frame::from_rgb("cam", 0, rgb.clone());
        let same = rgb_image(&frame, 30, 40).unwrap();
        assert_eq!(same[41], 6.0 / 255.0, "channel 0 at (1, 1)");
        assert_eq!(same[1200 + 41], 8.0 / 255.0, "channel 1 at (1, 1)");
        assert_eq!(same[2400], 7.0 / 255.0, "channel 2 at (0, 0)");
        let small = rgb_image(&frame, 12, 16).unwrap();
        let stored = resize_rgb(&rgb, 16, 12);
        assert_eq!(stored.dimensions(), (16, 12));
        for (i, px) in stored.pixels().enumerate() {
            for c in 0..3 {
                assert_eq!(small[c * 192 + i], f32::from(px[c]) / 255.0);
            }
        }
    }
}
