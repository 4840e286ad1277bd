//! LeRobot's `DiffusionRgbEncoder`: resize → centre crop → ResNet18 → SpatialSoftmax → Linear → ReLU.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Conv2d, Linear, VarBuilder};

use super::resnet::{self, ResNet18};

/// Keypoints from feature maps: a 1×1 conv to K channels, a softmax over each map, and the
/// expected (x, y) under that distribution on a [-1, 1] grid.
#[derive(Debug, Clone)]
struct SpatialSoftmax {
    nets: Conv2d,
    /// (h·w, 2), x first: the checkpoint's own buffer.
    pos_grid: Tensor,
    keypoints: usize,
}

impl SpatialSoftmax {
    fn load(keypoints: usize, hw: (usize, usize), vb: VarBuilder) -> Result<Self> {
        let nets = candle_nn::conv2d(
            resnet::FEATURES,
            keypoints,
            1,
            Default::default(),
            vb.pp("nets"),
        )?;
        // The buffer's shape tells the feature-map size the checkpoint was built for; a
        // different image size would silently mis-place every keypoint, so it must match.
        let pos_grid = vb.get((hw.0 * hw.1, 2), "pos_grid")?;
        Ok(SpatialSoftmax {
            nets,
            pos_grid,
            keypoints,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.nets.forward(x)?;
        let (b, k, h, w) = x.dims4()?;
        let attention = candle_nn::ops::softmax_last_dim(&x.reshape((b * k, h * w))?)?;
        attention
            .matmul(&self.pos_grid)?
            .reshape((b, self.keypoints, 2))
    }
}

/// One camera's encoder.
#[derive(Debug, Clone)]
pub struct RgbEncoder {
    resize: Option<(usize, usize)>,
    crop: Option<(usize, usize)>,
    backbone: ResNet18,
    pool: SpatialSoftmax,
    out: Linear,
}

impl RgbEncoder {
    /// Loads `backbone`, `pool` and `out` under `vb` for images resized to `resize` (when
    /// set) and then centre-cropped to `crop` (when set).
    pub fn load(
        group_norm: bool,
        keypoints: usize,
        input_hw: (usize, usize),
        resize: Option<(usize, usize)>,
        crop: Option<(usize, usize)>,
        vb: VarBuilder,
    ) -> Result<Self> {
        let (h, w) = crop.or(resize).unwrap_or(input_hw);
        Ok(RgbEncoder {
            resize,
            crop,
            backbone: ResNet18::load(group_norm, vb.pp("backbone"))?,
            pool: SpatialSoftmax::load(keypoints, ResNet18::output_hw(h, w), vb.pp("pool"))?,
            out: candle_nn::linear(2 * keypoints, 2 * keypoints, vb.pp("out"))?,
        })
    }

    /// The crop the encoder applies: torchvision's `CenterCrop` (offsets rounded half to even,
    /// as Python's `round`).
    pub fn center_crop(&self, x: &Tensor) -> Result<Tensor> {
        let Some((ch, cw)) = self.crop else {
            return Ok(x.clone());
        };
        let (_, _, h, w) = x.dims4()?;
        let top = ((h as f64 - ch as f64) / 2.0).round_ties_even() as usize;
        let left = ((w as f64 - cw as f64) / 2.0).round_ties_even() as usize;
        x.narrow(2, top, ch)?.narrow(3, left, cw)
    }

    /// (B, 3, H, W) normalised images → the backbone's feature maps (for parity checks).
    pub fn backbone_features(&self, x: &Tensor) -> Result<Tensor> {
        let x = match self.resize {
            Some((h, w)) => super::resize::resize_bilinear_antialias(x, h, w)?,
            None => x.clone(),
        };
        self.backbone.forward(&self.center_crop(&x)?)
    }

    /// (B, 3, H, W) normalised images → (B, 2K) features.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let keypoints = self.pool.forward(&self.backbone_features(x)?)?;
        self.out
            .forward(&keypoints.flatten_from(D::Minus2)?)?
            .relu()
    }

    /// The keypoints alone (for parity checks).
    pub fn keypoints(&self, x: &Tensor) -> Result<Tensor> {
        self.pool.forward(&self.backbone_features(x)?)
    }
}
