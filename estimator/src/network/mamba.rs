//! Mamba (Gu and Dao 2023), as state-spaces/mamba `mamba_simple.py` builds
//! it, on burn tensors with the fused convolution of [`crate::kernels::conv`] and
//! the fused scan of [`crate::kernels::scan`].
//!
//! One mixer: `in_proj` splits into `x` and the gate `z`; `x` goes through a
//! depthwise causal conv1d (kernel 4) and SiLU (one op), then `x_proj`
//! gives the step-size rank vector and the per-step `B`, `C`; `delta =
//! softplus(dt_proj(.))` (the softplus inside the scan's kernel, as in
//! Mamba's); the selective scan runs with `A = -exp(A_log)`
//! and skip `D`; its output is gated by `SiLU(z)` (also in the kernel) and
//! projected back by `out_proj`. A block is pre-norm with a residual: `x + mixer(RMSNorm(x))`;
//! the stack ends with an RMSNorm.
//!
//! Tensors are `[batch, length, width]`; the scan is causal, so an output at
//! step `t` depends on inputs at steps `<= t` only.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig, RmsNorm, RmsNormConfig};
use burn::tensor::{Device, Distribution, Int, Tensor, s};
use serde::{Deserialize, Serialize};

use crate::kernels::conv::causal_conv_silu;
use crate::kernels::scan::selective_scan;
use crate::network::dense::{dense, linear_tokens};

/// Kernel size of the causal depthwise convolution.
pub const CONV_KERNEL: usize = 4;

/// Sizes of a Mamba stack.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MambaConfig {
    /// Width of the residual stream (`d_model`).
    pub width: usize,
    /// Blocks in the stack (the paper's `N = 4`).
    pub blocks: usize,
    /// State size per channel (`d_state`, 16 in Mamba).
    pub state: usize,
    /// Inner width over residual width (`expand`, 2 in Mamba).
    pub expand: usize,
}

impl MambaConfig {
    /// The paper's stack: `N = 4` blocks, `d_state = 16`, `expand = 2`.
    pub fn paper(width: usize) -> Self {
        Self {
            width,
            blocks: 4,
            state: 16,
            expand: 2,
        }
    }

    fn inner(&self) -> usize {
        self.expand * self.width
    }

    /// Rank of the step-size projection, `ceil(width / 16)` as in Mamba.
    fn dt_rank(&self) -> usize {
        self.width.div_ceil(16)
    }

    /// A stack with Mamba's initialisation: `A_log = log(1..=state)` for every
    /// channel, `D = 1`, the `dt_proj` bias at the inverse softplus of step
    /// sizes drawn log-uniformly in `[1e-3, 0.1]`, its weight uniform in
    /// `+-dt_rank^-0.5`. Draws come from the device's seeded generator.
    pub fn init(&self, device: &Device) -> Mamba {
        let blocks = (0..self.blocks).map(|_| self.init_block(device)).collect();
        Mamba {
            blocks,
            norm: RmsNormConfig::new(self.width).init(device),
        }
    }

    fn init_block(&self, device: &Device) -> MambaBlock {
        let inner = self.inner();
        let dt_rank = self.dt_rank();
        let dt_std = (dt_rank as f64).powf(-0.5);
        let mut dt_proj = LinearConfig::new(dt_rank, inner).init(device);
        dt_proj.weight = Param::from_tensor(Tensor::random(
            [dt_rank, inner],
            Distribution::Uniform(-dt_std, dt_std),
            device,
        ));
        let (dt_min, dt_max) = (1e-3f64, 0.1f64);
        let log_dt = Tensor::<1>::random(
            [inner],
            Distribution::Uniform(dt_min.ln(), dt_max.ln()),
            device,
        );
        let dt = log_dt.exp().clamp_min(1e-4);
        // softplus^-1(dt) = dt + log(1 - exp(-dt)).
        let inverse_softplus = dt.clone() + (-(dt.neg().exp()) + 1.0).log();
        dt_proj.bias = Some(Param::from_tensor(inverse_softplus));
        let a_log = Tensor::<1, Int>::arange(1..self.state as i64 + 1, device)
            .float()
            .log()
            .unsqueeze_dim::<2>(0)
            .repeat_dim(0, inner);
        let conv_bound = 1.0 / (CONV_KERNEL as f64).sqrt();
        MambaBlock {
            norm: RmsNormConfig::new(self.width).init(device),
            in_proj: LinearConfig::new(self.width, 2 * inner)
                .with_bias(false)
                .init(device),
            conv_weight: Param::from_tensor(Tensor::random(
                [CONV_KERNEL, inner],
                Distribution::Uniform(-conv_bound, conv_bound),
                device,
            )),
            conv_bias: Param::from_tensor(Tensor::random(
                [inner],
                Distribution::Uniform(-conv_bound, conv_bound),
                device,
            )),
            x_proj: LinearConfig::new(inner, dt_rank + 2 * self.state)
                .with_bias(false)
                .init(device),
            dt_proj,
            a_log: Param::from_tensor(a_log),
            d: Param::from_tensor(Tensor::ones([inner], device)),
            out_proj: LinearConfig::new(inner, self.width)
                .with_bias(false)
                .init(device),
            inner,
            dt_rank,
            state: self.state,
        }
    }
}

/// One pre-norm residual Mamba block.
#[derive(Module, Debug)]
pub struct MambaBlock {
    pub(crate) norm: RmsNorm,
    pub(crate) in_proj: Linear,
    /// Causal depthwise conv taps, `[kernel, inner]`; tap `k` multiplies the
    /// input `kernel - 1 - k` steps back.
    pub(crate) conv_weight: Param<Tensor<2>>,
    pub(crate) conv_bias: Param<Tensor<1>>,
    pub(crate) x_proj: Linear,
    pub(crate) dt_proj: Linear,
    /// `log(-A)`, `[inner, state]`.
    pub(crate) a_log: Param<Tensor<2>>,
    /// Skip gain per channel, `[inner]`.
    pub(crate) d: Param<Tensor<1>>,
    pub(crate) out_proj: Linear,
    pub(crate) inner: usize,
    pub(crate) dt_rank: usize,
    pub(crate) state: usize,
}

impl MambaBlock {
    fn mixer(&self, hidden: Tensor<3>) -> Tensor<3> {
        let inner = self.inner;
        // `in_proj` as two products with the halves of its weight, so that
        // `x` and `z` come out contiguous: slices of one product would be
        // copied out by the kernels, and their backward would write each
        // gradient into a zeroed tensor of both halves.
        let weight = self.in_proj.weight.val();
        let x = linear_tokens(hidden.clone(), weight.clone().slice(s![.., 0..inner]), None);
        let z = linear_tokens(hidden, weight.slice(s![.., inner..2 * inner]), None);
        let x = causal_conv_silu(x, self.conv_weight.val(), self.conv_bias.val());
        let parameters = dense(&self.x_proj, x.clone());
        let (rank, state) = (self.dt_rank, self.state);
        let dt = parameters.clone().slice(s![.., .., 0..rank]);
        let b = parameters.clone().slice(s![.., .., rank..rank + state]);
        let c = parameters.slice(s![.., .., rank + state..rank + 2 * state]);
        // The scan steps by softplus(delta) (it takes the softplus itself).
        let delta = dense(&self.dt_proj, dt);
        let a = self.a_log.val().exp().neg();
        let y = selective_scan(x, delta, a, b, c, self.d.val(), z);
        dense(&self.out_proj, y)
    }

    /// `x + mixer(RMSNorm(x))`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x.clone() + self.mixer(self.norm.forward(x))
    }
}

/// A stack of Mamba blocks with a final RMSNorm.
#[derive(Module, Debug)]
pub struct Mamba {
    pub(crate) blocks: Vec<MambaBlock>,
    pub(crate) norm: RmsNorm,
}

impl Mamba {
    /// `[batch, length, width]` to `[batch, length, width]`, causal in time.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = self.blocks.iter().fold(x, |x, block| block.forward(x));
        self.norm.forward(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::seeded;
    use burn::tensor::TensorData;
    use burn::tensor::activation::softplus;

    fn values(t: Tensor<3>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().expect("f32")
    }

    #[test]
    fn stack_is_causal_in_time() {
        let device = Device::flex();
        let (batch, length, width) = (2, 12, 16);
        let (mamba, x) = seeded(&device, 7, |device| {
            let mamba = MambaConfig::paper(16).init(device);
            let x = Tensor::<3>::random(
                [batch, length, width],
                Distribution::Normal(0.0, 1.0),
                device,
            );
            (mamba, x)
        });
        let k = 5;
        let bump = Tensor::<3>::zeros([batch, length, width], &device).slice_assign(
            s![.., k..k + 1, ..],
            Tensor::ones([batch, 1, width], &device),
        );
        let before = values(mamba.forward(x.clone()));
        let after = values(mamba.forward(x + bump));
        for b in 0..batch {
            for t in 0..length {
                let row = (b * length + t) * width..(b * length + t + 1) * width;
                let moved = before[row.clone()]
                    .iter()
                    .zip(&after[row])
                    .any(|(p, q)| p != q);
                assert_eq!(moved, t >= k, "batch {b} step {t}: moved {moved}");
            }
        }
    }

    #[test]
    fn initialisation_follows_mamba() {
        let device = Device::flex();
        let config = MambaConfig::paper(32);
        let mamba = seeded(&device, 3, |device| config.init(device));
        let block = &mamba.blocks[0];
        let a_log = block
            .a_log
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        let state = config.state;
        assert_eq!(a_log.len(), config.inner() * state);
        for (i, value) in a_log.iter().enumerate() {
            assert!((value - ((i % state + 1) as f32).ln()).abs() < 1e-6);
        }
        let bias = block.dt_proj.bias.as_ref().expect("bias").val();
        let dt = softplus(bias, 1.0)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        assert!(
            dt.iter().all(|&v| (0.99e-3..=0.101).contains(&v)),
            "dt outside [1e-3, 0.1]"
        );
        let d = block.d.val().into_data();
        d.assert_eq(&TensorData::ones::<f32, _>([config.inner()]), true);
        assert_eq!(mamba.blocks.len(), 4);
    }
}
