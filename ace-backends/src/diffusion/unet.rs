//! LeRobot's `DiffusionConditionalUnet1d`: a 1-D convolutional UNet over the action sequence,
//! conditioned on the timestep embedding and the observation features by FiLM.

use candle_core::{D, DType, Module, Result, Tensor};
use candle_nn::{GroupNorm, Linear, VarBuilder};

use super::conv1d::Conv1dLayer;

/// The shape of a UNet, from `config.json`.
#[derive(Debug, Clone)]
pub struct UnetShape {
    /// Action dimension (input and output channels).
    pub action_dim: usize,
    /// Channel widths per level.
    pub down_dims: Vec<usize>,
    /// Convolution kernel size.
    pub kernel_size: usize,
    /// GroupNorm groups in the residual blocks.
    pub n_groups: usize,
    /// Timestep embedding width.
    pub step_embed_dim: usize,
    /// Observation features fed as global conditioning.
    pub global_cond_dim: usize,
    /// FiLM scale and bias (else bias only).
    pub film_scale: bool,
}

/// Conv1d → GroupNorm → Mish.
#[derive(Debug, Clone)]
struct ConvBlock {
    conv: Conv1dLayer,
    norm: GroupNorm,
}

impl ConvBlock {
    fn load(cin: usize, cout: usize, k: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        Ok(ConvBlock {
            conv: Conv1dLayer::conv(cin, cout, k, 1, k / 2, vb.pp("block.0"))?,
            norm: candle_nn::group_norm(groups, cout, 1e-5, vb.pp("block.1"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        candle_nn::ops::mish(&self.norm.forward(&self.conv.forward(x)?)?)
    }
}

/// Two conv blocks with FiLM between them and a residual connection.
#[derive(Debug, Clone)]
struct ResBlock {
    conv1: ConvBlock,
    conv2: ConvBlock,
    cond: Linear,
    residual: Option<Conv1dLayer>,
    out_channels: usize,
    film_scale: bool,
}

impl ResBlock {
    fn load(
        cin: usize,
        cout: usize,
        s: &UnetShape,
        cond_dim: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let cond_out = if s.film_scale { 2 * cout } else { cout };
        let residual = (cin != cout)
            .then(|| Conv1dLayer::conv(cin, cout, 1, 1, 0, vb.pp("residual_conv")))
            .transpose()?;
        Ok(ResBlock {
            conv1: ConvBlock::load(cin, cout, s.kernel_size, s.n_groups, vb.pp("conv1"))?,
            conv2: ConvBlock::load(cout, cout, s.kernel_size, s.n_groups, vb.pp("conv2"))?,
            cond: candle_nn::linear(cond_dim, cond_out, vb.pp("cond_encoder.1"))?,
            residual,
            out_channels: cout,
            film_scale: s.film_scale,
        })
    }

    fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let out = self.conv1.forward(x)?;
        let embed = self
            .cond
            .forward(&candle_nn::ops::mish(cond)?)?
            .unsqueeze(D::Minus1)?;
        let out = if self.film_scale {
            let scale = embed.narrow(1, 0, self.out_channels)?;
            let bias = embed.narrow(1, self.out_channels, self.out_channels)?;
            out.broadcast_mul(&scale)?.broadcast_add(&bias)?
        } else {
            out.broadcast_add(&embed)?
        };
        let out = self.conv2.forward(&out)?;
        let skip = match &self.residual {
            Some(c) => c.forward(x)?,
            None => x.clone(),
        };
        out + skip
    }
}

#[derive(Debug, Clone)]
struct Level {
    res1: ResBlock,
    res2: ResBlock,
    /// Down: stride-2 Conv1d (none on the last level). Up: stride-2 ConvTranspose1d.
    resample: Resample,
}

#[derive(Debug, Clone)]
enum Resample {
    Identity,
    Down(Conv1dLayer),
    Up(Conv1dLayer),
}

impl Resample {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Resample::Identity => Ok(x.clone()),
            Resample::Down(c) => c.forward(x),
            Resample::Up(c) => c.forward(x),
        }
    }
}

/// The UNet.
#[derive(Debug, Clone)]
pub struct Unet1d {
    step_embed_dim: usize,
    step_fc1: Linear,
    step_fc2: Linear,
    down: Vec<Level>,
    mid: Vec<ResBlock>,
    up: Vec<Level>,
    final_block: ConvBlock,
    final_conv: Conv1dLayer,
}

impl Unet1d {
    /// Loads `diffusion.unet.*` from `vb`.
    pub fn load(s: &UnetShape, vb: VarBuilder) -> Result<Self> {
        let d = s.step_embed_dim;
        let cond_dim = d + s.global_cond_dim;
        let mut in_out = vec![(s.action_dim, s.down_dims[0])];
        in_out.extend(s.down_dims.windows(2).map(|w| (w[0], w[1])));
        let mut down = Vec::new();
        for (i, &(cin, cout)) in in_out.iter().enumerate() {
            let vb = vb.pp(format!("down_modules.{i}"));
            let last = i + 1 == in_out.len();
            let resample = if last {
                Resample::Identity
            } else {
                Resample::Down(Conv1dLayer::conv(cout, cout, 3, 2, 1, vb.pp("2"))?)
            };
            down.push(Level {
                res1: ResBlock::load(cin, cout, s, cond_dim, vb.pp("0"))?,
                res2: ResBlock::load(cout, cout, s, cond_dim, vb.pp("1"))?,
                resample,
            });
        }
        let top = *s.down_dims.last().unwrap_or(&0);
        let mid = (0..2)
            .map(|i| ResBlock::load(top, top, s, cond_dim, vb.pp(format!("mid_modules.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        let mut up = Vec::new();
        // LeRobot's `is_last` test never fires on the way up: every level upsamples.
        for (i, &(cout, cin)) in in_out[1..].iter().rev().enumerate() {
            let vb = vb.pp(format!("up_modules.{i}"));
            up.push(Level {
                res1: ResBlock::load(2 * cin, cout, s, cond_dim, vb.pp("0"))?,
                res2: ResBlock::load(cout, cout, s, cond_dim, vb.pp("1"))?,
                resample: Resample::Up(Conv1dLayer::transposed(cout, cout, 4, 2, 1, vb.pp("2"))?),
            });
        }
        let d0 = s.down_dims[0];
        Ok(Unet1d {
            step_embed_dim: d,
            step_fc1: candle_nn::linear(d, 4 * d, vb.pp("diffusion_step_encoder.1"))?,
            step_fc2: candle_nn::linear(4 * d, d, vb.pp("diffusion_step_encoder.3"))?,
            down,
            mid,
            up,
            // LeRobot's final block uses the default 8 groups whatever `n_groups` says.
            final_block: ConvBlock::load(d0, d0, s.kernel_size, 8, vb.pp("final_conv.0"))?,
            final_conv: Conv1dLayer::conv(d0, s.action_dim, 1, 1, 0, vb.pp("final_conv.1"))?,
        })
    }

    /// Sinusoidal timestep embedding, computed in f32 like torch.
    fn timestep_embedding(&self, t: usize, batch: usize, x: &Tensor) -> Result<Tensor> {
        let half = self.step_embed_dim / 2;
        let scale = -((10000f64).ln() / (half as f64 - 1.0)) as f32;
        let mut row = Vec::with_capacity(2 * half);
        let args: Vec<f32> = (0..half)
            .map(|i| t as f32 * (i as f32 * scale).exp())
            .collect();
        row.extend(args.iter().map(|a| a.sin()));
        row.extend(args.iter().map(|a| a.cos()));
        Tensor::from_vec(row, (1, 2 * half), x.device())?
            .to_dtype(x.dtype())?
            .repeat((batch, 1))
    }

    /// One denoising prediction: `x` (B, T, A) at timestep `t` → (B, T, A).
    pub fn forward(&self, x: &Tensor, t: usize, global_cond: &Tensor) -> Result<Tensor> {
        let b = x.dim(0)?;
        let mut x = x.transpose(1, 2)?.contiguous()?;
        let temb = self.timestep_embedding(t, b, &x)?;
        let temb = self
            .step_fc2
            .forward(&candle_nn::ops::mish(&self.step_fc1.forward(&temb)?)?)?;
        let cond = Tensor::cat(&[&temb, global_cond], D::Minus1)?;
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.res1.forward(&x, &cond)?;
            x = level.res2.forward(&x, &cond)?;
            skips.push(x.clone());
            x = level.resample.forward(&x)?;
        }
        for m in &self.mid {
            x = m.forward(&x, &cond)?;
        }
        for level in &self.up {
            let skip = skips
                .pop()
                .ok_or_else(|| candle_core::Error::Msg("unet skip".into()))?;
            x = Tensor::cat(&[&x, &skip], 1)?;
            x = level.res1.forward(&x, &cond)?;
            x = level.res2.forward(&x, &cond)?;
            x = level.resample.forward(&x)?;
        }
        let x = self.final_conv.forward(&self.final_block.forward(&x)?)?;
        x.transpose(1, 2)?.contiguous()?.to_dtype(DType::F32)
    }
}
