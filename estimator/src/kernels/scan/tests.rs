//! The scan kernel against a closed form, a plain `f64` reference, and burn
//! autodiff of the same recurrence written with tensor ops.

use burn::tensor::activation::{silu, softplus};
use burn::tensor::{Device, Gradients, Tensor, TensorData, s};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kernel::{
    ScanGradients, ScanInputs, ScanShape, selective_scan, selective_scan_backward,
    selective_scan_backward_on, selective_scan_on, selective_scan_reference,
};
use muse_core::simd::Simd;

/// Random scan inputs in Mamba's ranges: raw `delta` in (-7, 0) (steps
/// `softplus(delta)` from 9e-4 to 0.69), `A` in
/// (-8, -0.5) (`-exp(A_log)` with `A_log = log(1..16)`), `B`, `C`, `u`, `D`
/// roughly unit, the gate `z` in (-3, 3).
struct RandomScan {
    shape: ScanShape,
    values: [Vec<f32>; 7],
}

impl RandomScan {
    fn new(shape: ScanShape, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw = |len: usize, low: f32, high: f32| -> Vec<f32> {
            (0..len).map(|_| rng.random_range(low..high)).collect()
        };
        let u = draw(shape.sequence_len(), -1.0, 1.0);
        let delta = draw(shape.sequence_len(), -7.0, 0.0);
        let a = draw(shape.state_matrix_len(), -8.0, -0.5);
        let b = draw(shape.input_matrix_len(), -1.0, 1.0);
        let c = draw(shape.input_matrix_len(), -1.0, 1.0);
        let d = draw(shape.channels, -1.0, 1.0);
        let z = draw(shape.sequence_len(), -3.0, 3.0);
        Self {
            shape,
            values: [u, delta, a, b, c, d, z],
        }
    }

    fn inputs(&self) -> ScanInputs<'_> {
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

const SHAPE: ScanShape = ScanShape {
    batch: 3,
    length: 37,
    channels: 5,
    state: 4,
};

#[test]
fn constant_single_state_scan_matches_its_closed_form() {
    // N = 1, constant delta, A, B, u: h_t = a h_{t-1} + k with a = exp(dt A),
    // k = dt B u, dt = softplus(delta) = 0.1, so h_t = k (1 - a^(t+1)) /
    // (1 - a); y_t = (C h_t + D u) SiLU(z) with a constant gate z.
    let (length, a, b, c, d, u, z) = (50, -2.0f32, 0.7f32, 1.3f32, 0.4f32, 0.9f32, 1.5f32);
    let delta = 0.1f64.exp_m1().ln() as f32;
    let shape = ScanShape {
        batch: 1,
        length,
        channels: 1,
        state: 1,
    };
    let (us, deltas, bs, cs, zs) = (
        vec![u; length],
        vec![delta; length],
        vec![b; length],
        vec![c; length],
        vec![z; length],
    );
    let inputs = ScanInputs {
        shape,
        u: &us,
        delta: &deltas,
        a: &[a],
        b: &bs,
        c: &cs,
        d: &[d],
        z: &zs,
    };
    let y = selective_scan(&inputs);
    let gate = f64::from(z) / (1.0 + (-f64::from(z)).exp());
    let dt = f64::from(delta).exp().ln_1p();
    let decay = (dt * f64::from(a)).exp();
    let gain = dt * f64::from(b) * f64::from(u);
    for (t, &y_t) in y.iter().enumerate() {
        let h = gain * (1.0 - decay.powi(t as i32 + 1)) / (1.0 - decay);
        let expected = (f64::from(c) * h + f64::from(d) * f64::from(u)) * gate;
        assert!(
            (f64::from(y_t) - expected).abs() < 1e-6,
            "t {t}: {y_t} vs {expected}"
        );
    }
}

#[test]
fn kernel_matches_the_sequential_reference() {
    let scan = RandomScan::new(SHAPE, 1);
    let y = selective_scan(&scan.inputs());
    let reference = selective_scan_reference(&scan.inputs());
    assert_eq!(y.len(), SHAPE.sequence_len());
    let worst = y
        .iter()
        .zip(&reference)
        .map(|(k, r)| (f64::from(*k) - r).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "worst |kernel - reference| = {worst:e}");
}

#[test]
fn changing_a_later_input_leaves_earlier_outputs_unchanged() {
    let scan = RandomScan::new(SHAPE, 2);
    let before = selective_scan(&scan.inputs());
    let k = 20;
    let mut changed = RandomScan {
        shape: SHAPE,
        values: scan.values.clone(),
    };
    for batch in 0..SHAPE.batch {
        for channel in 0..SHAPE.channels {
            let at = (batch * SHAPE.length + k) * SHAPE.channels + channel;
            changed.values[0][at] += 5.0;
            changed.values[1][at] *= 0.5;
            changed.values[6][at] -= 1.0;
        }
        for n in 0..SHAPE.state {
            let at = (batch * SHAPE.length + k) * SHAPE.state + n;
            changed.values[3][at] -= 2.0;
            changed.values[4][at] += 3.0;
        }
    }
    let after = selective_scan(&changed.inputs());
    for batch in 0..SHAPE.batch {
        for t in 0..SHAPE.length {
            for channel in 0..SHAPE.channels {
                let at = (batch * SHAPE.length + t) * SHAPE.channels + channel;
                if t < k {
                    assert_eq!(
                        before[at], after[at],
                        "output before the change moved at t {t}"
                    );
                } else if t == k {
                    assert_ne!(before[at], after[at], "the changed step must change");
                }
            }
        }
    }
}

/// The scan with burn tensor ops (burn's softplus on `delta`, its SiLU on
/// the gate), one time
/// step at a time: slow, but burn's autodiff differentiates it without any
/// hand-written derivative.
fn tensor_op_scan(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
    z: Tensor<3>,
) -> Tensor<3> {
    let [batch, length, channels] = u.dims();
    let state = a.dims()[1];
    let a = a.unsqueeze_dim::<3>(0);
    let delta = softplus(delta, 1.0);
    let mut h = Tensor::<3>::zeros([batch, channels, state], &u.device());
    let mut outputs = Vec::with_capacity(length);
    for t in 0..length {
        let u_t = u
            .clone()
            .slice(s![.., t..t + 1, ..])
            .reshape([batch, channels, 1]);
        let delta_t = delta
            .clone()
            .slice(s![.., t..t + 1, ..])
            .reshape([batch, channels, 1]);
        let b_t = b.clone().slice(s![.., t..t + 1, ..]);
        let c_t = c.clone().slice(s![.., t..t + 1, ..]);
        let decay = (delta_t.clone() * a.clone()).exp();
        h = decay * h + delta_t * b_t * u_t.clone();
        let y_t = (h.clone() * c_t).sum_dim(2).reshape([batch, 1, channels]);
        let skip = u_t.reshape([batch, 1, channels]) * d.clone().reshape([1, 1, channels]);
        outputs.push(y_t + skip);
    }
    Tensor::cat(outputs, 1) * silu(z)
}

fn tensor<const D: usize>(values: &[f32], dims: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values.to_vec(), dims), device)
}

fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Largest `|x - y| / max(|y|, floor)` over two gradient vectors.
fn worst_relative(kernel: &[f32], autodiff: &[f32], floor: f32) -> f32 {
    assert_eq!(kernel.len(), autodiff.len());
    kernel
        .iter()
        .zip(autodiff)
        .map(|(k, a)| (k - a).abs() / a.abs().max(floor))
        .fold(0.0, f32::max)
}

/// A scan's seven inputs as tensors autodiff tracks.
struct Leaves {
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
    z: Tensor<3>,
}

impl Leaves {
    fn new(scan: &RandomScan, device: &Device) -> Self {
        let ScanShape {
            batch,
            length,
            channels,
            state,
        } = scan.shape;
        let [u, delta, a, b, c, d, z] = &scan.values;
        let sequence = [batch, length, channels];
        let matrix = [batch, length, state];
        Self {
            u: tensor(u, sequence, device).require_grad(),
            delta: tensor(delta, sequence, device).require_grad(),
            a: tensor(a, [channels, state], device).require_grad(),
            b: tensor(b, matrix, device).require_grad(),
            c: tensor(c, matrix, device).require_grad(),
            d: tensor(d, [channels], device).require_grad(),
            z: tensor(z, sequence, device).require_grad(),
        }
    }

    /// `y` of `scan` on the leaves.
    fn scan(&self, scan: ScanFn) -> Tensor<3> {
        scan(
            self.u.clone(),
            self.delta.clone(),
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
            self.z.clone(),
        )
    }

    /// Each input's name and `d loss / d input`, paired with `expected`'s,
    /// in the order u, delta, A, B, C, D, z.
    fn paired_with(
        &self,
        grads: &Gradients,
        expected: ScanGradients,
    ) -> [(&'static str, Vec<f32>, Vec<f32>); 7] {
        let grad = |name: &'static str, found: Option<Vec<f32>>, expected: Vec<f32>| {
            (
                name,
                expected,
                found.unwrap_or_else(|| panic!("no gradient of {name}")),
            )
        };
        [
            grad("u", self.u.grad(grads).map(values), expected.u),
            grad("delta", self.delta.grad(grads).map(values), expected.delta),
            grad("A", self.a.grad(grads).map(values), expected.a),
            grad("B", self.b.grad(grads).map(values), expected.b),
            grad("C", self.c.grad(grads).map(values), expected.c),
            grad("D", self.d.grad(grads).map(values), expected.d),
            grad("z", self.z.grad(grads).map(values), expected.z),
        ]
    }
}

/// A scan on tensors: [`super::selective_scan`] or [`tensor_op_scan`].
type ScanFn =
    fn(Tensor<3>, Tensor<3>, Tensor<2>, Tensor<3>, Tensor<3>, Tensor<1>, Tensor<3>) -> Tensor<3>;

#[test]
fn kernel_gradients_match_autodiff_of_the_tensor_op_scan() {
    let shape = ScanShape {
        batch: 2,
        length: 24,
        channels: 3,
        state: 4,
    };
    let scan = RandomScan::new(shape, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let weights: Vec<f32> = (0..shape.sequence_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let device = Device::flex().autodiff();
    let leaves = Leaves::new(&scan, &device);
    let y = leaves.scan(tensor_op_scan);
    let loss_weights = tensor(
        &weights,
        [shape.batch, shape.length, shape.channels],
        &device,
    );
    let grads = (y * loss_weights).sum().backward();
    let kernel = selective_scan_backward(&scan.inputs(), &weights);
    for (name, from_kernel, from_autodiff) in leaves.paired_with(&grads, kernel) {
        let worst = worst_relative(&from_kernel, &from_autodiff, 1e-2);
        assert!(
            worst < 1e-4,
            "d loss / d {name}: worst relative difference {worst:e}"
        );
    }
}

#[test]
fn burn_op_runs_the_kernel_forward_and_backward() {
    let shape = ScanShape {
        batch: 2,
        length: 16,
        channels: 3,
        state: 2,
    };
    let scan = RandomScan::new(shape, 5);
    let ScanShape {
        batch,
        length,
        channels,
        state,
    } = shape;
    let device = Device::flex().autodiff();
    let [u, delta, a, b, c, d, z] = &scan.values;
    let u_t = tensor(u, [batch, length, channels], &device).require_grad();
    let a_t = tensor(a, [channels, state], &device).require_grad();
    let y = super::selective_scan(
        u_t.clone(),
        tensor(delta, [batch, length, channels], &device),
        a_t.clone(),
        tensor(b, [batch, length, state], &device),
        tensor(c, [batch, length, state], &device),
        tensor(d, [channels], &device),
        tensor(z, [batch, length, channels], &device),
    );
    assert_eq!(values(y.clone()), selective_scan(&scan.inputs()));
    let grads = y.sum().backward();
    let expected = selective_scan_backward(&scan.inputs(), &vec![1.0; shape.sequence_len()]);
    assert_eq!(values(u_t.grad(&grads).expect("grad u")), expected.u);
    assert_eq!(values(a_t.grad(&grads).expect("grad A")), expected.a);
}

#[test]
fn every_simd_level_gives_the_same_bits() {
    // 37 channels: the 4-, 8- and 16-lane loops all run their tails.
    let shape = ScanShape {
        channels: 37,
        ..SHAPE
    };
    let scan = RandomScan::new(shape, 6);
    let grad_y = RandomScan::new(shape, 7).values[0].clone();
    let baseline = (
        selective_scan_on(Simd::Baseline, &scan.inputs()),
        selective_scan_backward_on(Simd::Baseline, &scan.inputs(), &grad_y),
    );
    for simd in Simd::available() {
        let y = selective_scan_on(simd, &scan.inputs());
        let grads = selective_scan_backward_on(simd, &scan.inputs(), &grad_y);
        let bits = |values: &[f32]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&y), bits(&baseline.0), "{simd:?}: y");
        let pairs = [
            (&grads.u, &baseline.1.u),
            (&grads.delta, &baseline.1.delta),
            (&grads.a, &baseline.1.a),
            (&grads.b, &baseline.1.b),
            (&grads.c, &baseline.1.c),
            (&grads.d, &baseline.1.d),
            (&grads.z, &baseline.1.z),
        ];
        for (k, (got, expected)) in pairs.into_iter().enumerate() {
            assert_eq!(bits(got), bits(expected), "{simd:?}: gradient {k}");
        }
    }
}

/// 17 sequences of a Mamba block's size (300 tokens, 256 channels, 16
/// states: 4.9 MB of states each): the GPU backward runs them in two
/// chunks (13 and 4) to keep its buffers under wgpu's limit.
#[cfg(feature = "wgpu")]
#[test]
fn gpu_op_matches_the_cpu_kernel_forward_and_backward() {
    let shape = ScanShape {
        batch: 17,
        length: 300,
        channels: 256,
        state: 16,
    };
    let scan = RandomScan::new(shape, 8);
    let loss_weights = RandomScan::new(shape, 9).values[0].clone();
    let device = crate::compute::ComputeDevice::Wgpu
        .device()
        .unwrap_or_else(|error| panic!("{error}"))
        .autodiff();
    let leaves = Leaves::new(&scan, &device);
    let y = leaves.scan(super::selective_scan);
    let sequence = [shape.batch, shape.length, shape.channels];
    let grads = (y.clone() * tensor(&loss_weights, sequence, &device))
        .sum()
        .backward();
    let worst = values(y)
        .iter()
        .zip(&selective_scan_reference(&scan.inputs()))
        .map(|(k, r)| (f64::from(*k) - r).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "worst |gpu y - reference| = {worst:e}");
    let cpu = selective_scan_backward(&scan.inputs(), &loss_weights);
    let pairs = leaves.paired_with(&grads, cpu);
    // Relative to each gradient's largest magnitude (up to 79 here): the
    // sums over 256 channels or 5100 steps run in another order on the GPU.
    for (name, from_cpu, from_gpu) in pairs {
        let scale = from_cpu.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = worst_relative(&from_gpu, &from_cpu, scale);
        assert!(
            worst < 1e-5,
            "d loss / d {name}: worst difference {worst:e} of the largest, {scale}"
        );
    }
}
