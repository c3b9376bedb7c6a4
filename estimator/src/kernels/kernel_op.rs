//! What every burn op built on a hand-written CPU kernel shares ([`crate::kernels::scan`],
//! [`crate::kernels::conv`]): Flex tensors to and from `f32` values, and recording
//! the op for autodiff with its analytic backward.

use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend};
use burn::tensor::{Shape, TensorData};

/// An `f32` Flex tensor's values in row-major order: borrowed when the
/// tensor is contiguous (most are), else copied once into that order (a
/// slice or a transposed view). Copying
/// every input out and back (twice: a clone and a vector) was a tenth of a
/// training step.
///
/// # Panics
/// When the tensor is not `f32` (the MUSE network runs in f32).
pub(crate) fn flex_values(tensor: &FlexTensor) -> Cow<'_, [f32]> {
    if let Some(values) = tensor.as_slice::<f32>() {
        return Cow::Borrowed(values);
    }
    let contiguous = tensor.to_contiguous();
    let values = contiguous.as_slice::<f32>().unwrap_or_else(|| {
        panic!(
            "the MUSE kernels need f32 tensors, got {:?}",
            tensor.dtype()
        )
    });
    Cow::Owned(values.to_vec())
}

/// A Flex tensor of `values` in row-major order.
pub(crate) fn flex_tensor(values: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// Runs an op of `N` inputs on the inner backend and, when any input is
/// tracked, records `step` with the inputs as its state, so that the
/// backward can recompute what it needs instead of keeping it.
pub(crate) fn tracked<B, C, S, const N: usize>(
    step: S,
    inputs: [FloatTensor<Autodiff<B, C>>; N],
    run: impl Fn([FloatTensor<B>; N]) -> FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>>
where
    B: Backend,
    C: CheckpointStrategy,
    S: Backward<B, N, State = [FloatTensor<B>; N]>,
{
    let nodes = inputs.each_ref().map(|tensor| tensor.node());
    let primitives = inputs.map(|tensor| tensor.into_primitive());
    match step.prepare::<C>(nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let output = run(primitives.clone());
            prep.finish(primitives, output)
        }
        OpsKind::UnTracked(prep) => prep.finish(run(primitives)),
    }
}

/// The backward of a recorded op: `gradients` maps its inputs and `d loss /
/// d output` to `d loss / d input` for each input, which are handed to the
/// inputs autodiff tracks.
pub(crate) fn register_gradients<B: Backend, const N: usize>(
    ops: Ops<[FloatTensor<B>; N], N>,
    grads: &mut Gradients,
    gradients: impl FnOnce([FloatTensor<B>; N], FloatTensor<B>) -> [FloatTensor<B>; N],
) {
    let grad_y = grads.consume::<B>(&ops.node);
    let input_grads = gradients(ops.state, grad_y);
    for (parent, grad) in ops.parents.into_iter().zip(input_grads) {
        if let Some(node) = parent {
            grads.register::<B>(node.id, grad);
        }
    }
}
