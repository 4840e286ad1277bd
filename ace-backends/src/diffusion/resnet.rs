//! torchvision's ResNet18 without its pooling and classifier, under LeRobot's key names.
//!
//! LeRobot keeps `resnet18().children()[:-2]` as an `nn.Sequential`, so the stem is
//! `backbone.0` (conv1), `backbone.1` (bn1) and the four stages are `backbone.4` … `backbone.7`.
//! With `use_group_norm` every BatchNorm2d is a `GroupNorm(C / 16, C)` under the same names.

use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::{BatchNorm, GroupNorm, VarBuilder};

use super::conv2d::Conv2dLayer;

/// BatchNorm (running statistics, eval mode) or GroupNorm.
#[derive(Debug, Clone)]
enum Norm {
    Batch(BatchNorm),
    Group(GroupNorm),
}

impl Norm {
    fn load(channels: usize, group: bool, vb: VarBuilder) -> Result<Self> {
        // torch's default eps for both
        Ok(if group {
            Norm::Group(candle_nn::group_norm(channels / 16, channels, 1e-5, vb)?)
        } else {
            Norm::Batch(candle_nn::batch_norm(channels, 1e-5, vb)?)
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Norm::Batch(b) => b.forward_t(x, false),
            Norm::Group(g) => g.forward(x),
        }
    }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder) -> Result<Conv2dLayer> {
    Conv2dLayer::load(cin, cout, k, stride, vb)
}

#[derive(Debug, Clone)]
struct BasicBlock {
    conv1: Conv2dLayer,
    bn1: Norm,
    conv2: Conv2dLayer,
    bn2: Norm,
    downsample: Option<(Conv2dLayer, Norm)>,
}

impl BasicBlock {
    fn load(cin: usize, cout: usize, stride: usize, group: bool, vb: VarBuilder) -> Result<Self> {
        let downsample = if stride != 1 || cin != cout {
            Some((
                conv(cin, cout, 1, stride, vb.pp("downsample.0"))?,
                Norm::load(cout, group, vb.pp("downsample.1"))?,
            ))
        } else {
            None
        };
        Ok(BasicBlock {
            conv1: conv(cin, cout, 3, stride, vb.pp("conv1"))?,
            bn1: Norm::load(cout, group, vb.pp("bn1"))?,
            conv2: conv(cout, cout, 3, 1, vb.pp("conv2"))?,
            bn2: Norm::load(cout, group, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.bn1.forward(&self.conv1.forward(x)?)?.relu()?;
        let y = self.bn2.forward(&self.conv2.forward(&y)?)?;
        let skip = match &self.downsample {
            Some((c, n)) => n.forward(&c.forward(x)?)?,
            None => x.clone(),
        };
        (y + skip)?.relu()
    }
}

/// The ResNet18 feature extractor: (B, 3, H, W) → (B, 512, ⌈H/32⌉, ⌈W/32⌉).
#[derive(Debug, Clone)]
pub struct ResNet18 {
    conv1: Conv2dLayer,
    bn1: Norm,
    blocks: Vec<BasicBlock>,
}

/// Channels out of the backbone.
pub const FEATURES: usize = 512;

impl ResNet18 {
    /// Loads `backbone.*` from `vb`.
    pub fn load(group_norm: bool, vb: VarBuilder) -> Result<Self> {
        let mut blocks = Vec::with_capacity(8);
        let mut cin = 64;
        for (stage, cout) in [64usize, 128, 256, 512].into_iter().enumerate() {
            let stride = if stage == 0 { 1 } else { 2 };
            let vb_stage = vb.pp((stage + 4).to_string());
            blocks.push(BasicBlock::load(
                cin,
                cout,
                stride,
                group_norm,
                vb_stage.pp("0"),
            )?);
            blocks.push(BasicBlock::load(
                cout,
                cout,
                1,
                group_norm,
                vb_stage.pp("1"),
            )?);
            cin = cout;
        }
        Ok(ResNet18 {
            conv1: conv(3, 64, 7, 2, vb.pp("0"))?,
            bn1: Norm::load(64, group_norm, vb.pp("1"))?,
            blocks,
        })
    }

    /// The feature map.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.bn1.forward(&self.conv1.forward(x)?)?.relu()?;
        // MaxPool2d(3, 2, padding 1) pads with -inf; replicating the edge gives the same maxima
        // because the replicated pixel is always inside the window.
        let x = x.pad_with_same(2, 1, 1)?.pad_with_same(3, 1, 1)?;
        let mut x = x.max_pool2d_with_stride(3, 2)?;
        for b in &self.blocks {
            x = b.forward(&x)?;
        }
        Ok(x)
    }

    /// The feature map's (h, w) for an (H, W) input.
    pub fn output_hw(h: usize, w: usize) -> (usize, usize) {
        let down = |n: usize, k: usize, p: usize| (n + 2 * p - k) / 2 + 1;
        let f = |n: usize| {
            let mut n = down(n, 7, 3);
            n = down(n, 3, 1);
            for _ in 0..3 {
                n = down(n, 3, 1);
            }
            n
        };
        (f(h), f(w))
    }
}
