//! The causal depthwise convolution and SiLU of a Mamba block as one burn
//! operation: the CPU kernel of [`kernel`] for the forward and its analytic
//! backward, hooked into burn's autodiff through a backend extension, as
//! [`crate::kernels::scan`] is (with the `wgpu` feature also on burn's GPU backend,
//! through the cubecl kernels of `cube`).

#[cfg(feature = "wgpu")]
mod cube;
pub mod kernel;

#[cfg(test)]
mod tests;

use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, AutodiffBackend, Backend, Dispatch, ExtensionType, Flex, TensorMetadata,
    backend_extension,
};
use burn::tensor::Tensor;

use crate::kernels::kernel_op::{flex_tensor, flex_values, register_gradients, tracked};
use kernel::{ConvInputs, ConvShape};

/// The three inputs of a convolution as backend primitives (layouts in
/// [`kernel`]); also their gradients, in the same layouts.
#[derive(ExtensionType)]
pub struct ConvTensors<B: Backend> {
    /// `x`, `[batch, length, channels]`.
    pub x: FloatTensor<B>,
    /// Taps, `[taps, channels]`.
    pub weight: FloatTensor<B>,
    /// Bias, `[channels]`.
    pub bias: FloatTensor<B>,
}

/// A backend that can run the causal convolution with its SiLU.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "wgpu"))]
pub trait CausalConvBackend: Backend {
    /// `y = SiLU(causal_conv(x))`, `[batch, length, channels]`.
    fn causal_conv_silu(#[extension_type] inputs: ConvTensors<Self>) -> FloatTensor<Self>;

    /// The gradients of every input given `grad_y` = d loss / d y.
    fn causal_conv_silu_backward(
        #[extension_type] inputs: ConvTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ConvTensors<Self>;
}

/// The inputs' values and their shape.
struct FlexConvInputs<'a> {
    shape: ConvShape,
    values: [Cow<'a, [f32]>; 3],
}

impl<'a> FlexConvInputs<'a> {
    fn new(inputs: &'a ConvTensors<Flex>) -> Self {
        let [batch, length, channels] = inputs.x.shape().dims::<3>();
        let [taps, _] = inputs.weight.shape().dims::<2>();
        let shape = ConvShape {
            batch,
            length,
            channels,
            taps,
        };
        let values = [&inputs.x, &inputs.weight, &inputs.bias].map(flex_values);
        Self { shape, values }
    }

    fn borrow(&self) -> ConvInputs<'_> {
        let [x, weight, bias] = &self.values;
        ConvInputs {
            shape: self.shape,
            x,
            weight,
            bias,
        }
    }
}

impl CausalConvBackend for Flex {
    fn causal_conv_silu(inputs: ConvTensors<Self>) -> FloatTensor<Self> {
        let shape = inputs.x.shape();
        let values = FlexConvInputs::new(&inputs);
        flex_tensor(kernel::causal_conv_silu(&values.borrow()), shape)
    }

    fn causal_conv_silu_backward(
        inputs: ConvTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ConvTensors<Self> {
        let [x, weight, bias] =
            [&inputs.x, &inputs.weight, &inputs.bias].map(TensorMetadata::shape);
        let values = FlexConvInputs::new(&inputs);
        let grads = kernel::causal_conv_silu_backward(&values.borrow(), &flex_values(&grad_y));
        ConvTensors {
            x: flex_tensor(grads.x, x),
            weight: flex_tensor(grads.weight, weight),
            bias: flex_tensor(grads.bias, bias),
        }
    }
}

/// The backward step autodiff records for one convolution.
#[derive(Debug)]
struct CausalConvStep;

impl<B: Backend + CausalConvBackend> Backward<B, 3> for CausalConvStep {
    type State = [FloatTensor<B>; 3];

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        register_gradients::<B, 3>(ops, grads, |[x, weight, bias], grad_y| {
            let g = B::causal_conv_silu_backward(ConvTensors { x, weight, bias }, grad_y);
            [g.x, g.weight, g.bias]
        });
    }
}

impl<B: Backend + CausalConvBackend, C: CheckpointStrategy> CausalConvBackend for Autodiff<B, C> {
    fn causal_conv_silu(inputs: ConvTensors<Self>) -> FloatTensor<Self> {
        let ConvTensors { x, weight, bias } = inputs;
        tracked::<B, C, _, 3>(CausalConvStep, [x, weight, bias], |[x, weight, bias]| {
            B::causal_conv_silu(ConvTensors { x, weight, bias })
        })
    }

    /// The gradients as constants: the backward itself is not
    /// differentiated (no second-order training here).
    fn causal_conv_silu_backward(
        inputs: ConvTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ConvTensors<Self> {
        let ConvTensors { x, weight, bias } = inputs;
        let inner = ConvTensors {
            x: x.into_primitive(),
            weight: weight.into_primitive(),
            bias: bias.into_primitive(),
        };
        let g = B::causal_conv_silu_backward(inner, grad_y.into_primitive());
        ConvTensors {
            x: Self::from_inner(g.x),
            weight: Self::from_inner(g.weight),
            bias: Self::from_inner(g.bias),
        }
    }
}

/// `SiLU(causal depthwise conv(x))` on tensors ([`kernel`]): `x`: `[batch,
/// length, channels]`, `weight`: `[taps, channels]` (the last tap on the
/// current step), `bias`: `[channels]`; returns `[batch, length,
/// channels]`. Differentiable in every input when the tensors are on an
/// autodiff device.
pub fn causal_conv_silu(x: Tensor<3>, weight: Tensor<2>, bias: Tensor<1>) -> Tensor<3> {
    let inputs = ConvTensors {
        x: x.into_dispatch(),
        weight: weight.into_dispatch(),
        bias: bias.into_dispatch(),
    };
    Tensor::from_dispatch(<Dispatch as CausalConvBackend>::causal_conv_silu(inputs))
}
