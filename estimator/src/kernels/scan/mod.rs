//! The selective scan as a burn operation: the hand-written CPU kernel of
//! [`kernel`] for the forward and its analytic backward, hooked into burn's
//! autodiff through a backend extension: Flex on the CPU, and with the
//! `wgpu` feature burn's GPU backend, through the cubecl kernels of
//! `cube`.
//!
//! A scan written with tensor ops slices one time step at a time, and each
//! slice's backward writes a zero tensor the size of the whole sequence;
//! that is what made a plain tensor-op Mamba 5-8 s a training step on two
//! cores. One fused op avoids it.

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
use kernel::{ScanInputs, ScanShape};

/// The seven inputs of a scan as backend primitives (layouts in [`kernel`]);
/// also their gradients, in the same layouts.
#[derive(ExtensionType)]
pub struct ScanTensors<B: Backend> {
    /// `u`, `[batch, length, channels]`.
    pub u: FloatTensor<B>,
    /// Raw `delta`, `[batch, length, channels]`: the scan steps by its
    /// softplus.
    pub delta: FloatTensor<B>,
    /// `A`, `[channels, state]`.
    pub a: FloatTensor<B>,
    /// `B`, `[batch, length, state]`.
    pub b: FloatTensor<B>,
    /// `C`, `[batch, length, state]`.
    pub c: FloatTensor<B>,
    /// `D`, `[channels]`.
    pub d: FloatTensor<B>,
    /// The gate `z`, `[batch, length, channels]`.
    pub z: FloatTensor<B>,
}

/// A backend that can run the selective scan.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "wgpu"))]
pub trait SelectiveScanBackend: Backend {
    /// `y = scan(u, delta, A, B, C, D) * SiLU(z)`, `[batch, length, channels]`.
    fn selective_scan(#[extension_type] inputs: ScanTensors<Self>) -> FloatTensor<Self>;

    /// The gradients of every input given `grad_y` = d loss / d y.
    fn selective_scan_backward(
        #[extension_type] inputs: ScanTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ScanTensors<Self>;
}

/// The inputs' values and their shape, checked against each other.
struct FlexScanInputs<'a> {
    shape: ScanShape,
    values: [Cow<'a, [f32]>; 7],
}

impl<'a> FlexScanInputs<'a> {
    fn new(inputs: &'a ScanTensors<Flex>) -> Self {
        let [batch, length, channels] = inputs.u.shape().dims::<3>();
        let [_, state] = inputs.a.shape().dims::<2>();
        let shape = ScanShape {
            batch,
            length,
            channels,
            state,
        };
        let values = [
            &inputs.u,
            &inputs.delta,
            &inputs.a,
            &inputs.b,
            &inputs.c,
            &inputs.d,
            &inputs.z,
        ]
        .map(flex_values);
        Self { shape, values }
    }

    fn borrow(&self) -> ScanInputs<'_> {
        let [u, delta, a, b, c, d, z] = &self.values;
        ScanInputs {
            shape: self.shape,
            u,
            delta,
            a,
            b,
            c,
            d,
            z,
        }
    }
}

impl SelectiveScanBackend for Flex {
    fn selective_scan(inputs: ScanTensors<Self>) -> FloatTensor<Self> {
        let shape = inputs.u.shape();
        let values = FlexScanInputs::new(&inputs);
        flex_tensor(kernel::selective_scan(&values.borrow()), shape)
    }

    fn selective_scan_backward(
        inputs: ScanTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ScanTensors<Self> {
        let shapes = [
            &inputs.u,
            &inputs.delta,
            &inputs.a,
            &inputs.b,
            &inputs.c,
            &inputs.d,
            &inputs.z,
        ]
        .map(TensorMetadata::shape);
        let values = FlexScanInputs::new(&inputs);
        let grads = kernel::selective_scan_backward(&values.borrow(), &flex_values(&grad_y));
        let [u, delta, a, b, c, d, z] = shapes;
        ScanTensors {
            u: flex_tensor(grads.u, u),
            delta: flex_tensor(grads.delta, delta),
            a: flex_tensor(grads.a, a),
            b: flex_tensor(grads.b, b),
            c: flex_tensor(grads.c, c),
            d: flex_tensor(grads.d, d),
            z: flex_tensor(grads.z, z),
        }
    }
}

/// The backward step autodiff records for one scan.
#[derive(Debug)]
struct SelectiveScanStep;

impl<B: Backend + SelectiveScanBackend> Backward<B, 7> for SelectiveScanStep {
    type State = [FloatTensor<B>; 7];

    fn backward(
        self,
        ops: Ops<Self::State, 7>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        register_gradients::<B, 7>(ops, grads, |[u, delta, a, b, c, d, z], grad_y| {
            let inputs = ScanTensors {
                u,
                delta,
                a,
                b,
                c,
                d,
                z,
            };
            let g = B::selective_scan_backward(inputs, grad_y);
            [g.u, g.delta, g.a, g.b, g.c, g.d, g.z]
        });
    }
}

impl<B: Backend + SelectiveScanBackend, C: CheckpointStrategy> SelectiveScanBackend
    for Autodiff<B, C>
{
    fn selective_scan(inputs: ScanTensors<Self>) -> FloatTensor<Self> {
        let ScanTensors {
            u,
            delta,
            a,
            b,
            c,
            d,
            z,
        } = inputs;
        tracked::<B, C, _, 7>(
            SelectiveScanStep,
            [u, delta, a, b, c, d, z],
            |[u, delta, a, b, c, d, z]| {
                B::selective_scan(ScanTensors {
                    u,
                    delta,
                    a,
                    b,
                    c,
                    d,
                    z,
                })
            },
        )
    }

    /// The gradients as constants: the backward itself is not
    /// differentiated (no second-order training here).
    fn selective_scan_backward(
        inputs: ScanTensors<Self>,
        grad_y: FloatTensor<Self>,
    ) -> ScanTensors<Self> {
        let ScanTensors {
            u,
            delta,
            a,
            b,
            c,
            d,
            z,
        } = inputs;
        let inner = ScanTensors {
            u: u.into_primitive(),
            delta: delta.into_primitive(),
            a: a.into_primitive(),
            b: b.into_primitive(),
            c: c.into_primitive(),
            d: d.into_primitive(),
            z: z.into_primitive(),
        };
        let g = B::selective_scan_backward(inner, grad_y.into_primitive());
        ScanTensors {
            u: Self::from_inner(g.u),
            delta: Self::from_inner(g.delta),
            a: Self::from_inner(g.a),
            b: Self::from_inner(g.b),
            c: Self::from_inner(g.c),
            d: Self::from_inner(g.d),
            z: Self::from_inner(g.z),
        }
    }
}

/// The selective scan on tensors, stepping by `softplus(delta)` and gated by
/// `SiLU(z)` ([`kernel`]): `u`, `delta`, `z`: `[batch, length, channels]`,
/// `a`: `[channels, state]`, `b`, `c`: `[batch, length, state]`, `d`:
/// `[channels]`; returns `y`, `[batch, length, channels]`. Differentiable in
/// every input when the tensors are on an autodiff device.
pub fn selective_scan(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
    z: Tensor<3>,
) -> Tensor<3> {
    let inputs = ScanTensors {
        u: u.into_dispatch(),
        delta: delta.into_dispatch(),
        a: a.into_dispatch(),
        b: b.into_dispatch(),
        c: c.into_dispatch(),
        d: d.into_dispatch(),
        z: z.into_dispatch(),
    };
    Tensor::from_dispatch(<Dispatch as SelectiveScanBackend>::selective_scan(inputs))
}
