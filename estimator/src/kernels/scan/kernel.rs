//! The selective scan of Mamba (Gu and Dao 2023, `selective_scan_ref` in
//! state-spaces/mamba) as one CPU kernel with its analytic backward.
//!
//! For every batch element `b`, channel `d` and state `n`, with the
//! discretisation of Mamba's reference implementation (zero-order hold on
//! `A`, Euler on `B`):
//!
//! ```text
//! dt[t,d]   = softplus(delta[t,d])
//! dA[t,n]   = exp(dt[t,d] * A[d,n])
//! h[t,d,n]  = dA[t,n] * h[t-1,d,n] + dt[t,d] * B[t,n] * u[t,d],  h[-1] = 0
//! s[t,d]    = sum_n C[t,n] * h[t,d,n] + D[d] * u[t,d]
//! y[t,d]    = s[t,d] * SiLU(z[t,d])
//! ```
//!
//! `delta` is the raw step (`dt_proj`'s output, its bias included) and the
//! kernel takes its softplus and gates its output by `SiLU(z)`, as Mamba's
//! kernel does with `delta_softplus = True` and `z`: vectorised here, where
//! burn's softplus, SiLU and their backwards were libm calls an element and
//! the gate two more tensors.
//!
//! Layout (row-major, `f32`): `u`, `delta`, `z`, `y`: `[batch, length, channels]`;
//! `a`: `[channels, state]`; `b`, `c`: `[batch, length, state]` (shared by
//! all channels, as in Mamba); `d`: `[channels]`.
//!
//! The forward keeps only the running state; the backward recomputes the
//! states of one batch element at a time (`length x channels x state`
//! floats), so nothing the size of the whole batch's states is stored
//! between the passes. Batch elements run in parallel on rayon.

use rayon::prelude::*;

use muse_core::simd::{Simd, with_simd};

/// Sizes of one selective scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanShape {
    /// Sequences in the batch.
    pub batch: usize,
    /// Time steps per sequence.
    pub length: usize,
    /// Channels (`d_inner` of the Mamba block).
    pub channels: usize,
    /// State size per channel (`d_state`).
    pub state: usize,
}

impl ScanShape {
    /// Elements of `u`, `delta` and `y`.
    pub fn sequence_len(&self) -> usize {
        self.batch * self.length * self.channels
    }

    /// Elements of `b` and `c`.
    pub fn input_matrix_len(&self) -> usize {
        self.batch * self.length * self.state
    }

    /// Elements of `a`.
    pub fn state_matrix_len(&self) -> usize {
        self.channels * self.state
    }
}

/// The inputs of a scan, borrowed; layout in the module doc.
#[derive(Debug, Clone, Copy)]
pub struct ScanInputs<'a> {
    /// Sizes.
    pub shape: ScanShape,
    /// Input sequence `u`.
    pub u: &'a [f32],
    /// Raw step sizes `delta`: the kernel steps by `softplus(delta)`.
    pub delta: &'a [f32],
    /// State matrix `A` (negative for a stable scan).
    pub a: &'a [f32],
    /// Input matrix `B` per step.
    pub b: &'a [f32],
    /// Output matrix `C` per step.
    pub c: &'a [f32],
    /// Skip gain `D` per channel.
    pub d: &'a [f32],
    /// Gate `z`: the output is multiplied by `SiLU(z)`.
    pub z: &'a [f32],
}

/// Gradients of a scalar loss with respect to each scan input, in the
/// inputs' layouts.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanGradients {
    /// d loss / d u.
    pub u: Vec<f32>,
    /// d loss / d delta.
    pub delta: Vec<f32>,
    /// d loss / d A.
    pub a: Vec<f32>,
    /// d loss / d B.
    pub b: Vec<f32>,
    /// d loss / d C.
    pub c: Vec<f32>,
    /// d loss / d D.
    pub d: Vec<f32>,
    /// d loss / d z.
    pub z: Vec<f32>,
}

/// One batch element's slices of the per-element inputs.
struct ElementInputs<'a> {
    u: &'a [f32],
    delta: &'a [f32],
    b: &'a [f32],
    c: &'a [f32],
    z: &'a [f32],
}

impl ScanInputs<'_> {
    /// Panics unless every slice has the length its shape implies: a wrong
    /// length is a programming error of the caller, never user input.
    fn check(&self) {
        let shape = self.shape;
        let lengths = [
            ("u", self.u.len(), shape.sequence_len()),
            ("delta", self.delta.len(), shape.sequence_len()),
            ("a", self.a.len(), shape.state_matrix_len()),
            ("b", self.b.len(), shape.input_matrix_len()),
            ("c", self.c.len(), shape.input_matrix_len()),
            ("d", self.d.len(), shape.channels),
            ("z", self.z.len(), shape.sequence_len()),
        ];
        for (name, actual, expected) in lengths {
            assert_eq!(
                actual, expected,
                "selective scan: `{name}` has {actual} elements, its shape {shape:?} needs {expected}"
            );
        }
    }

    /// The slices of batch element `batch`.
    fn element(&self, batch: usize) -> ElementInputs<'_> {
        let ScanShape {
            length,
            channels,
            state,
            ..
        } = self.shape;
        let sequence = batch * length * channels..(batch + 1) * length * channels;
        let matrix = batch * length * state..(batch + 1) * length * state;
        ElementInputs {
            u: &self.u[sequence.clone()],
            delta: &self.delta[sequence.clone()],
            b: &self.b[matrix.clone()],
            c: &self.c[matrix],
            z: &self.z[sequence],
        }
    }
}

/// `exp(x)` for `x <= 0`, accurate to a few f32 ulps, branch-free so that
/// the state loop vectorises (the scan spends most of its time here):
/// `x = k ln 2 + r` with `|r| <= ln 2 / 2`, `e^r` by its degree-6 Taylor
/// polynomial (truncation below 1.2e-7 relative) in Horner's form with
/// fused multiply-adds (one instruction each at the AVX2 and AVX-512
/// levels, a library call at the baseline one), `2^k` by the exponent bits. `k` is
/// rounded by adding and subtracting `1.5 * 2^23`, which needs no rounding
/// instruction (SSE2 has none). Inputs below -87 (results under f32's
/// normal range) return `exp(-87)`, about 1.6e-38, which is zero for the
/// scan.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f32) -> f32 {
    const LN_2_HI: f32 = 0.693_145_75;
    const LN_2_LO: f32 = 1.428_606_8e-6;
    const ROUNDING: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 0.0);
    let shifted = x.mul_add(std::f32::consts::LOG2_E, ROUNDING);
    let k = shifted - ROUNDING;
    let r = (-k).mul_add(LN_2_LO, (-k).mul_add(LN_2_HI, x));
    let mut p = r.mul_add(1.0 / 720.0, 1.0 / 120.0);
    for coefficient in [1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p.mul_add(r, coefficient);
    }
    // `ROUNDING + k + 127` is an integer below 2^22 above `1.5 * 2^23`, so
    // its low mantissa bits are `k + 127`, the biased exponent of `2^k`
    // (a float-to-int cast would not vectorise: Rust's saturates).
    let biased_exponent = (shifted + 127.0).to_bits().wrapping_sub(ROUNDING.to_bits());
    let two_to_k = f32::from_bits(biased_exponent << 23);
    p * two_to_k
}

/// `1 / (1 + exp(-x))` from `exp(-|x|)`, which never overflows.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    let e = exp_nonpositive(-x.abs());
    let positive = 1.0 / (1.0 + e);
    if x >= 0.0 { positive } else { e * positive }
}

/// `ln(1 + e)` for `e` in `[0, 1]`, as `2 atanh(s)` with `s = e / (2 + e)`
/// in `[0, 1/3]`: the odd series to `s^13` is off by under 1e-8.
#[inline(always)]
fn ln_1p_unit(e: f32) -> f32 {
    let s = e / (2.0 + e);
    let s2 = s * s;
    let series = 1.0
        + s2 * (1.0 / 3.0
            + s2 * (1.0 / 5.0
                + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0 + s2 / 13.0)))));
    2.0 * s * series
}

/// `ln(1 + exp(x))`, as `max(x, 0) + ln(1 + exp(-|x|))`.
#[inline(always)]
pub(crate) fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln_1p_unit(exp_nonpositive(-x.abs()))
}

/// Lanes of the partial sums of [`lane_dot`]: sums are kept per lane and
/// added at the end, so that the compiler can vectorise them (it may not
/// reorder a single f32 sum); one AVX-512 register, two AVX2 ones.
const LANES: usize = 16;

/// `sum_d a[d] * b[d]` in [`LANES`] partial sums (fused multiply-adds), in
/// the same order at every SIMD level.
#[inline(always)]
pub(crate) fn lane_dot(a: &[f32], b: &[f32]) -> f32 {
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail = a_chunks
        .remainder()
        .iter()
        .zip(b_chunks.remainder())
        .fold(0.0f32, |sum, (x, y)| x.mul_add(*y, sum));
    let mut lanes = [0.0f32; LANES];
    for (a_chunk, b_chunk) in a_chunks.zip(b_chunks) {
        for ((sum, x), y) in lanes.iter_mut().zip(a_chunk).zip(b_chunk) {
            *sum = x.mul_add(*y, *sum);
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// Runs the scan of one batch element, writing its `y`.
fn scan_element(simd: Simd, inputs: &ScanInputs, batch: usize, y: &mut [f32]) {
    with_simd!(simd, scan_element_body, (inputs: &ScanInputs, batch: usize, y: &mut [f32]) -> ())
}

/// The forward keeps the state channel-major, `[state][channels]`, so that
/// the inner loops run over the channels (contiguous in `u`, `delta` and
/// `y`, 256 of them in the paper's model) and vectorise fully; one
/// channel's 16 states are too short a loop for that.
#[inline(always)]
fn scan_element_body(inputs: &ScanInputs, batch: usize, y: &mut [f32]) {
    let ScanShape {
        length,
        channels,
        state,
        ..
    } = inputs.shape;
    let ElementInputs { u, delta, b, c, z } = inputs.element(batch);
    let a_by_state = transpose(inputs.a, state);
    let mut h = vec![0.0f32; state * channels];
    let mut delta_t = vec![0.0f32; channels];
    let mut delta_u = vec![0.0f32; channels];
    for t in 0..length {
        let row = t * channels..(t + 1) * channels;
        let (u_t, y_t) = (&u[row.clone()], &mut y[row.clone()]);
        steps(&delta[row.clone()], u_t, &mut delta_t, &mut delta_u);
        for ((out, d), x) in y_t.iter_mut().zip(inputs.d).zip(u_t) {
            *out = d * x;
        }
        for n in 0..state {
            let (b_n, c_n) = (b[t * state + n], c[t * state + n]);
            let h_n = &mut h[n * channels..(n + 1) * channels];
            let a_n = &a_by_state[n * channels..(n + 1) * channels];
            for ((((h, a), dt), du), out) in h_n
                .iter_mut()
                .zip(a_n)
                .zip(&delta_t)
                .zip(&delta_u)
                .zip(y_t.iter_mut())
            {
                *h = exp_nonpositive(dt * a).mul_add(*h, du * b_n);
                *out = c_n.mul_add(*h, *out);
            }
        }
        for (out, z) in y_t.iter_mut().zip(&z[row]) {
            *out *= z * sigmoid(*z);
        }
    }
}

/// The transpose of a row-major matrix of `columns` columns: `A`
/// `[channels][state]` to state-major `[state][channels]`, and back.
pub(crate) fn transpose(matrix: &[f32], columns: usize) -> Vec<f32> {
    let rows = matrix.len() / columns;
    (0..rows * columns)
        .map(|k| matrix[(k % rows) * columns + k / rows])
        .collect()
}

/// One step's `dt = softplus(delta)` and `dt * u` over the channels, from
/// its raw `delta` and `u`.
#[inline(always)]
fn steps(delta: &[f32], u: &[f32], dt: &mut [f32], dt_u: &mut [f32]) {
    for (((dt, du), raw), x) in dt.iter_mut().zip(dt_u.iter_mut()).zip(delta).zip(u) {
        *dt = softplus(*raw);
        *du = *dt * x;
    }
}

/// Every state of one batch element after its step, `history` `[length]
/// [state][channels]` (state-major, as the forward keeps it): what the
/// backward recomputes. `a_by_state` is `A` state-major; `zeros`, one
/// step's states of zeros, is the state before the first step.
#[inline(always)]
fn element_states(
    inputs: &ScanInputs,
    batch: usize,
    a_by_state: &[f32],
    zeros: &[f32],
    history: &mut [f32],
) {
    let ScanShape {
        length,
        channels,
        state,
        ..
    } = inputs.shape;
    let ElementInputs { u, delta, b, .. } = inputs.element(batch);
    let step = channels * state;
    let mut delta_t = vec![0.0f32; channels];
    let mut delta_u = vec![0.0f32; channels];
    for t in 0..length {
        let (done, rest) = history.split_at_mut(t * step);
        let previous = match t {
            0 => zeros,
            _ => &done[(t - 1) * step..],
        };
        let row = t * channels..(t + 1) * channels;
        steps(&delta[row.clone()], &u[row], &mut delta_t, &mut delta_u);
        for (n, (h_n, previous_n)) in rest[..step]
            .chunks_exact_mut(channels)
            .zip(previous.chunks_exact(channels))
            .enumerate()
        {
            let b_n = b[t * state + n];
            let a_n = &a_by_state[n * channels..(n + 1) * channels];
            for ((((h, previous), a), dt), du) in h_n
                .iter_mut()
                .zip(previous_n)
                .zip(a_n)
                .zip(&delta_t)
                .zip(&delta_u)
            {
                *h = exp_nonpositive(dt * a).mul_add(*previous, du * b_n);
            }
        }
    }
}

/// The scan's output `y`, `[batch, length, channels]`, on the widest
/// [`Simd`] level the CPU runs.
///
/// # Panics
/// When a slice's length does not match `inputs.shape`.
pub fn selective_scan(inputs: &ScanInputs) -> Vec<f32> {
    selective_scan_on(Simd::best(), inputs)
}

/// [`selective_scan`] on `simd` (or the widest level below it the CPU
/// runs).
pub fn selective_scan_on(simd: Simd, inputs: &ScanInputs) -> Vec<f32> {
    inputs.check();
    let ScanShape {
        length, channels, ..
    } = inputs.shape;
    let mut y = vec![0.0f32; inputs.shape.sequence_len()];
    if y.is_empty() {
        return y;
    }
    y.par_chunks_mut(length * channels)
        .enumerate()
        .for_each(|(batch, y_batch)| scan_element(simd, inputs, batch, y_batch));
    y
}

/// The gradients of one batch element: `(u, delta, b, c)` slices written in
/// place, `A` and `D` returned (they are summed over the batch).
struct ElementGradients<'a> {
    u: &'a mut [f32],
    delta: &'a mut [f32],
    b: &'a mut [f32],
    c: &'a mut [f32],
    z: &'a mut [f32],
}

/// Backward of one batch element by reverse-mode through the recurrence;
/// returns its contributions to `dA` and `dD`. `history` is scratch for
/// the recomputed states, `length * channels * state` long (a worker's,
/// reused across its batch elements: it is several MB, and fresh pages
/// each time cost their zeroing by the kernel).
fn backward_element(
    simd: Simd,
    inputs: &ScanInputs,
    batch: usize,
    grad_y: &[f32],
    grads: ElementGradients,
    history: &mut [f32],
) -> (Vec<f32>, Vec<f32>) {
    with_simd!(simd, backward_element_body, (inputs: &ScanInputs, batch: usize, grad_y: &[f32], grads: ElementGradients, history: &mut [f32]) -> (Vec<f32>, Vec<f32>))
}

/// State-major, as the forward: at each step, backwards, the loops over
/// the state run outermost and the inner loops over the channels (256 in
/// the paper's model) vectorise fully; `dL/d delta` and `dL/d u` of each
/// channel accumulate over the states in vectors, and only `dB` and `dC`
/// (shared by the channels) are sums across them, two a state and step.
#[inline(always)]
fn backward_element_body(
    inputs: &ScanInputs,
    batch: usize,
    grad_y: &[f32],
    grads: ElementGradients,
    history: &mut [f32],
) -> (Vec<f32>, Vec<f32>) {
    let ScanShape {
        length,
        channels,
        state,
        ..
    } = inputs.shape;
    let ElementInputs { u, delta, b, c, z } = inputs.element(batch);
    let a_by_state = transpose(inputs.a, state);
    let step = channels * state;
    let zeros = vec![0.0f32; step];
    element_states(inputs, batch, &a_by_state, &zeros, history);

    let mut grad_a = vec![0.0f32; step];
    let mut grad_d = vec![0.0f32; channels];
    // d loss / d h[t, n, d], carried backwards through the decay.
    let mut grad_h = vec![0.0f32; step];
    let mut grad_dt_decay = vec![0.0f32; channels];
    let mut grad_dt_u = vec![0.0f32; channels];
    let mut dt = vec![0.0f32; channels];
    let mut delta_u = vec![0.0f32; channels];
    // d loss / d h[t, n, .] before the decay, for `dB`.
    let mut g_n = vec![0.0f32; channels];
    let mut ungated = vec![0.0f32; channels];
    let mut gy = vec![0.0f32; channels];
    for t in (0..length).rev() {
        let states = &history[t * step..(t + 1) * step];
        let previous = if t > 0 {
            &history[(t - 1) * step..t * step]
        } else {
            &zeros[..]
        };
        let row = t * channels..(t + 1) * channels;
        let (x, raw, z_t) = (&u[row.clone()], &delta[row.clone()], &z[row.clone()]);
        steps(raw, x, &mut dt, &mut delta_u);
        // The gate's backward needs the output before it, s = C h + D u.
        for ((s, d), x) in ungated.iter_mut().zip(inputs.d).zip(x) {
            *s = d * x;
        }
        for n in 0..state {
            let c_n = c[t * state + n];
            for (s, h) in ungated
                .iter_mut()
                .zip(&states[n * channels..(n + 1) * channels])
            {
                *s = c_n.mul_add(*h, *s);
            }
        }
        // y = s SiLU(z): dL/ds = dL/dy SiLU(z), dL/dz = dL/dy s SiLU'(z),
        // SiLU'(z) = sigmoid(z) (1 + z (1 - sigmoid(z))).
        for ((gy, grad_z), ((grad_out, s), z)) in gy
            .iter_mut()
            .zip(grads.z[row.clone()].iter_mut())
            .zip(grad_y[row.clone()].iter().zip(&ungated).zip(z_t))
        {
            let sigma = sigmoid(*z);
            *gy = grad_out * z * sigma;
            *grad_z = grad_out * s * sigma * (1.0 + z * (1.0 - sigma));
        }
        for ((grad_d, gy), x) in grad_d.iter_mut().zip(&gy).zip(x) {
            *grad_d += gy * x;
        }
        grad_dt_decay.fill(0.0);
        grad_dt_u.fill(0.0);
        for n in 0..state {
            let span = n * channels..(n + 1) * channels;
            let (b_n, c_n) = (b[t * state + n], c[t * state + n]);
            let (h, h_previous, a_n) = (
                &states[span.clone()],
                &previous[span.clone()],
                &a_by_state[span.clone()],
            );
            let (grad_a_n, grad_h_n) = (&mut grad_a[span.clone()], &mut grad_h[span]);
            grads.c[t * state + n] = lane_dot(&gy, h);
            for d in 0..channels {
                // dL/dh[t, n, d]: from later steps and from y[t, d].
                let g = gy[d].mul_add(c_n, grad_h_n[d]);
                let decay = exp_nonpositive(dt[d] * a_n[d]);
                let g_decayed = g * (h_previous[d] * decay);
                grad_a_n[d] = g_decayed.mul_add(dt[d], grad_a_n[d]);
                grad_h_n[d] = g * decay;
                // dL/d dt through the decay; through the input it is
                // u sum_n g B_n = u dL/d(dt u), added once after the states.
                grad_dt_decay[d] = g_decayed.mul_add(a_n[d], grad_dt_decay[d]);
                grad_dt_u[d] = g.mul_add(b_n, grad_dt_u[d]);
                g_n[d] = g;
            }
            grads.b[t * state + n] = lane_dot(&g_n, &delta_u);
        }
        // d softplus(delta) / d delta = sigmoid(delta).
        for (((grad_delta, through_decay), (grad_input, x)), raw) in grads.delta[row.clone()]
            .iter_mut()
            .zip(&grad_dt_decay)
            .zip(grad_dt_u.iter().zip(x))
            .zip(raw)
        {
            *grad_delta = x.mul_add(*grad_input, *through_decay) * sigmoid(*raw);
        }
        for ((grad_u, (sum, gy)), (dt, d)) in grads.u[row]
            .iter_mut()
            .zip(grad_dt_u.iter().zip(&gy))
            .zip(dt.iter().zip(inputs.d))
        {
            *grad_u = dt.mul_add(*sum, gy * d);
        }
    }
    (transpose(&grad_a, channels), grad_d)
}

/// Gradients of a loss with respect to every input, given `grad_y` =
/// d loss / d y (`[batch, length, channels]`), on the widest [`Simd`] level
/// the CPU runs.
///
/// # Panics
/// When a slice's length does not match `inputs.shape`.
pub fn selective_scan_backward(inputs: &ScanInputs, grad_y: &[f32]) -> ScanGradients {
    selective_scan_backward_on(Simd::best(), inputs, grad_y)
}

/// [`selective_scan_backward`] on `simd` (or the widest level below it the
/// CPU runs).
pub fn selective_scan_backward_on(
    simd: Simd,
    inputs: &ScanInputs,
    grad_y: &[f32],
) -> ScanGradients {
    inputs.check();
    let shape = inputs.shape;
    assert_eq!(
        grad_y.len(),
        shape.sequence_len(),
        "selective scan backward: grad_y has {} elements, {shape:?} needs {}",
        grad_y.len(),
        shape.sequence_len()
    );
    let sequence = shape.length * shape.channels;
    let matrix = shape.length * shape.state;
    let mut grad_u = vec![0.0f32; shape.sequence_len()];
    let mut grad_delta = vec![0.0f32; shape.sequence_len()];
    let mut grad_b = vec![0.0f32; shape.input_matrix_len()];
    let mut grad_c = vec![0.0f32; shape.input_matrix_len()];
    let mut grad_a = vec![0.0f32; shape.state_matrix_len()];
    let mut grad_d = vec![0.0f32; shape.channels];
    let mut grad_z = vec![0.0f32; shape.sequence_len()];
    if shape.batch == 0 || sequence == 0 {
        return ScanGradients {
            u: grad_u,
            delta: grad_delta,
            a: grad_a,
            b: grad_b,
            c: grad_c,
            d: grad_d,
            z: grad_z,
        };
    }
    let partials: Vec<(Vec<f32>, Vec<f32>)> = grad_u
        .par_chunks_mut(sequence)
        .zip(grad_delta.par_chunks_mut(sequence))
        .zip(grad_b.par_chunks_mut(matrix.max(1)))
        .zip(grad_c.par_chunks_mut(matrix.max(1)))
        .zip(grad_z.par_chunks_mut(sequence))
        .enumerate()
        .map_init(
            || vec![0.0f32; sequence * shape.state],
            |history, (batch, ((((u, delta), b), c), z))| {
                let grad_y_batch = &grad_y[batch * sequence..(batch + 1) * sequence];
                backward_element(
                    simd,
                    inputs,
                    batch,
                    grad_y_batch,
                    ElementGradients { u, delta, b, c, z },
                    history,
                )
            },
        )
        .collect();
    for (partial_a, partial_d) in partials {
        grad_a
            .iter_mut()
            .zip(partial_a)
            .for_each(|(total, part)| *total += part);
        grad_d
            .iter_mut()
            .zip(partial_d)
            .for_each(|(total, part)| *total += part);
    }
    ScanGradients {
        u: grad_u,
        delta: grad_delta,
        a: grad_a,
        b: grad_b,
        c: grad_c,
        d: grad_d,
        z: grad_z,
    }
}

/// The scan written as plainly as possible in `f64`, one `(batch, channel)`
/// at a time with `std` `exp`: the reference the kernel is checked against.
pub fn selective_scan_reference(inputs: &ScanInputs) -> Vec<f64> {
    inputs.check();
    let ScanShape {
        batch,
        length,
        channels,
        state,
    } = inputs.shape;
    let mut y = vec![0.0f64; inputs.shape.sequence_len()];
    for bi in 0..batch {
        for di in 0..channels {
            let mut h = vec![0.0f64; state];
            for t in 0..length {
                let at = (bi * length + t) * channels + di;
                let (x, raw) = (f64::from(inputs.u[at]), f64::from(inputs.delta[at]));
                let dt = raw.max(0.0) + (-raw.abs()).exp().ln_1p();
                let mut out = f64::from(inputs.d[di]) * x;
                for (n, h_n) in h.iter_mut().enumerate() {
                    let bc = (bi * length + t) * state + n;
                    let decay = (dt * f64::from(inputs.a[di * state + n])).exp();
                    *h_n = decay * *h_n + dt * f64::from(inputs.b[bc]) * x;
                    out += f64::from(inputs.c[bc]) * *h_n;
                }
                let gate = f64::from(inputs.z[at]);
                y[at] = out * gate / (1.0 + (-gate).exp());
            }
        }
    }
    y
}

/// The worst error of each activation against its `f64` definition over
/// [-30, 30] in steps of 0.005, relative to `max(|f|, 1)`: how the
/// kernel's and the stream's activations are checked.
#[cfg(test)]
pub(crate) fn worst_activation_errors<const N: usize>(
    activations: [fn(f32) -> f32; N],
    definitions: [fn(f64) -> f64; N],
) -> [f64; N] {
    let mut worst = [0.0f64; N];
    for k in -6000..=6000 {
        let x = k as f32 * 0.005;
        for ((worst, activation), definition) in worst.iter_mut().zip(activations).zip(definitions)
        {
            let expected = definition(f64::from(x));
            let error = (f64::from(activation(x)) - expected).abs() / expected.abs().max(1.0);
            *worst = worst.max(error);
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_matches_std_exp_over_the_scan_range() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -80.0 * f64::from(i) / 200_000.0;
            let fast = f64::from(exp_nonpositive(x as f32));
            let exact = (x as f32 as f64).exp();
            worst = worst.max((fast - exact).abs() / exact);
        }
        assert!(worst < 5e-7, "worst relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-1e6) < 1e-37);
    }

    #[test]
    fn softplus_and_sigmoid_match_their_definitions_in_f64() {
        let worst = worst_activation_errors(
            [softplus, sigmoid],
            [
                |v| v.max(0.0) + (-v.abs()).exp().ln_1p(),
                |v| 1.0 / (1.0 + (-v).exp()),
            ],
        );
        assert!(
            worst.iter().all(|&e| e < 1e-6),
            "worst error relative to max(|f|, 1) of softplus, sigmoid: {worst:?}"
        );
    }
}
