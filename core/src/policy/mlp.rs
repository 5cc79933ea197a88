//! The ReLU multilayer perceptron: forward passes (single and batched) and backpropagation.

use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand::Rng;

use super::lanes::{dense_chunk, CHUNK};
use super::PolicyError;

/// One affine layer `y = W x + b`, `W` stored row-major as `(outputs, inputs)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Weights, shape `(outputs, inputs)`.
    pub weights: Array2<f32>,
    /// Bias, length `outputs`.
    pub bias: Array1<f32>,
}

/// A feed-forward network: fixed input normalisation `(x - offset) * scale`, then affine layers
/// with ReLU between them and none after the last (its outputs are the action logits).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    input_offset: Array1<f32>,
    input_scale: Array1<f32>,
    layers: Vec<Dense>,
    /// Each layer's weights transposed to `(inputs, outputs)`, for the single-input forward
    /// pass; always derived from `layers` (see [`Mlp::update_layers`]).
    transposed: Vec<Vec<f32>>,
}

/// Reusable buffers of [`Mlp::forward_rows`].
#[derive(Clone, Debug, Default)]
pub struct BatchScratch {
    input: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    /// One chunk of games feature-major (see `lanes`): the input and two hidden layers.
    chunk_input: Vec<f32>,
    chunk_a: Vec<f32>,
    chunk_b: Vec<f32>,
    /// A remainder of rows padded to a whole chunk, in and out.
    padded_input: Vec<f32>,
    padded_out: Vec<f32>,
}

/// Parameter gradients, shaped like the network's layers.
#[derive(Clone, Debug)]
pub struct Gradients {
    /// `(dW, db)` per layer.
    pub layers: Vec<(Array2<f32>, Array1<f32>)>,
}

/// Largest width of any layer; guards allocations when a file's header is corrupt.
pub const MAX_LAYER_WIDTH: usize = 4096;

impl Mlp {
    /// A network with the given layer sizes (`[inputs, hidden.., outputs]`), He-uniform weights
    /// and zero biases.
    pub fn new_random(
        sizes: &[usize],
        input_offset: &[f32],
        input_scale: &[f32],
        rng: &mut impl Rng,
    ) -> Result<Mlp, PolicyError> {
        check_sizes(sizes)?;
        let layers = sizes
            .windows(2)
            .map(|pair| {
                let (inputs, outputs) = (pair[0], pair[1]);
                let limit = (6.0 / inputs as f32).sqrt();
                let weights =
                    Array2::from_shape_fn((outputs, inputs), |_| rng.random_range(-limit..limit));
                Dense { weights, bias: Array1::zeros(outputs) }
            })
            .collect();
        Mlp::from_parts(layers, input_offset.to_vec(), input_scale.to_vec())
    }

    /// Assembles a network, checking that shapes chain and every number is finite.
    pub fn from_parts(
        layers: Vec<Dense>,
        input_offset: Vec<f32>,
        input_scale: Vec<f32>,
    ) -> Result<Mlp, PolicyError> {
        let first = layers.first().ok_or_else(|| PolicyError::Shape("no layers".into()))?;
        let inputs = first.weights.ncols();
        if input_offset.len() != inputs || input_scale.len() != inputs {
            return Err(PolicyError::Shape(format!(
                "input normalisation has {} offsets and {} scales for {inputs} inputs",
                input_offset.len(),
                input_scale.len()
            )));
        }
        let mut sizes = vec![inputs];
        for (i, layer) in layers.iter().enumerate() {
            if layer.weights.ncols() != *sizes.last().unwrap_or(&0) {
                return Err(PolicyError::Shape(format!(
                    "layer {i} takes {} inputs but the previous layer gives {}",
                    layer.weights.ncols(),
                    sizes.last().unwrap_or(&0)
                )));
            }
            if layer.bias.len() != layer.weights.nrows() {
                return Err(PolicyError::Shape(format!(
                    "layer {i} has {} outputs but {} biases",
                    layer.weights.nrows(),
                    layer.bias.len()
                )));
            }
            sizes.push(layer.weights.nrows());
        }
        check_sizes(&sizes)?;
        if !all_finite(&input_offset) || !all_finite(&input_scale) {
            return Err(PolicyError::NonFinite("input normalisation".into()));
        }
        for (i, layer) in layers.iter().enumerate() {
            if !all_finite(&layer.weights) || !all_finite(&layer.bias) {
                return Err(PolicyError::NonFinite(format!("layer {i}")));
            }
        }
        let mut layers = layers;
        standard_layout(&mut layers);
        let transposed = layers.iter().map(transpose).collect();
        Ok(Mlp {
            input_offset: input_offset.into(),
            input_scale: input_scale.into(),
            layers,
            transposed,
        })
    }

    /// `[inputs, hidden.., outputs]`.
    pub fn layer_sizes(&self) -> Vec<usize> {
        let mut sizes = vec![self.input_dim()];
        sizes.extend(self.layers.iter().map(|l| l.weights.nrows()));
        sizes
    }

    /// The widths of the hidden layers, in order.
    pub fn hidden_sizes(&self) -> Vec<usize> {
        let n = self.layers.len();
        self.layers[..n.saturating_sub(1)].iter().map(|l| l.weights.nrows()).collect()
    }

    /// ReLUs in all: the hidden layers' widths summed.
    pub fn hidden_units(&self) -> usize {
        self.hidden_sizes().iter().sum()
    }

    /// Number of inputs.
    pub fn input_dim(&self) -> usize {
        self.input_offset.len()
    }

    /// Number of outputs (actions).
    pub fn output_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.weights.nrows())
    }

    /// The affine layers.
    pub fn layers(&self) -> &[Dense] {
        &self.layers
    }

    /// Input normalisation offset.
    pub fn input_offset(&self) -> &[f32] {
        self.input_offset.as_slice().unwrap_or(&[])
    }

    /// Input normalisation scale.
    pub fn input_scale(&self) -> &[f32] {
        self.input_scale.as_slice().unwrap_or(&[])
    }

    /// Number of trainable parameters.
    pub fn parameter_count(&self) -> usize {
        self.layers.iter().map(|l| l.weights.len() + l.bias.len()).sum()
    }

    /// Logits for one input, written to `out` (length `output_dim`). `scratch` is reused
    /// between calls to avoid allocating on the hot path. The same kernel as
    /// [`Mlp::forward_rows`], so one input and a batch give bit-identical logits (an actor may
    /// batch its games and still act exactly like an in-process evaluation).
    pub fn forward_into(&self, x: &[f32], scratch: &mut ForwardScratch, out: &mut [f32]) {
        assert_eq!(x.len(), self.input_dim(), "input length");
        assert_eq!(out.len(), self.output_dim(), "output length");
        self.forward_buffers(x, &mut scratch.input, &mut scratch.a, &mut scratch.b, out);
    }

    /// Logits for one input and the gradient of `sum_k c_k * logit_k` with respect to the
    /// input (for gradient attacks).
    pub fn input_gradient(&self, x: &[f32], c: &[f32]) -> (Vec<f32>, Vec<f32>) {
        assert_eq!(x.len(), self.input_dim(), "input length");
        assert_eq!(c.len(), self.output_dim(), "coefficient length");
        let mut pre = Vec::with_capacity(self.layers.len());
        let mut h: Vec<f32> = x
            .iter()
            .zip(&self.input_offset)
            .zip(&self.input_scale)
            .map(|((&x, &o), &s)| normalise(x, o, s))
            .collect();
        for (i, (layer, wt)) in self.layers.iter().zip(&self.transposed).enumerate() {
            // The forward kernel, so the logits are exactly `forward`'s.
            let mut z = vec![0.0; layer.bias.len()];
            let bias = layer.bias.as_slice().unwrap_or(&[]);
            let dense = super::kernel::Layer { wt, bias, relu: false };
            super::kernel::dense_rows(&h, layer.weights.ncols(), dense, &mut z);
            h = if i + 1 < self.layers.len() {
                z.iter().map(|v| v.max(0.0)).collect()
            } else {
                z.clone()
            };
            pre.push(z);
        }
        let logits = h;
        let mut g = c.to_vec();
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let mut back = vec![0.0f32; layer.weights.ncols()];
            for (row, gj) in layer.weights.rows().into_iter().zip(&g) {
                for (bk, w) in back.iter_mut().zip(row.iter()) {
                    *bk += w * gj;
                }
            }
            if l > 0 {
                for (bk, z) in back.iter_mut().zip(&pre[l - 1]) {
                    if *z <= 0.0 {
                        *bk = 0.0;
                    }
                }
            }
            g = back;
        }
        let grad = g.iter().zip(&self.input_scale).map(|(g, s)| g * s).collect();
        (logits, grad)
    }

    /// Logits for one input.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; self.output_dim()];
        self.forward_into(x, &mut ForwardScratch::default(), &mut out);
        out
    }

    /// Logits for a batch, one input per row.
    pub fn forward_batch(&self, x: ArrayView2<f32>) -> Array2<f32> {
        let rows = x.nrows();
        let flat: Vec<f32> = x.iter().copied().collect();
        let mut out = vec![0.0; rows * self.output_dim()];
        self.forward_rows(&flat, &mut BatchScratch::default(), &mut out);
        Array2::from_shape_vec((rows, self.output_dim()), out).unwrap_or_default()
    }

    /// Logits for `x.len() / input_dim` inputs laid out row after row, written the same way to
    /// `out`: the batched hot path (see `lanes`), allocation-free once `scratch` has grown.
    pub fn forward_rows(&self, x: &[f32], scratch: &mut BatchScratch, out: &mut [f32]) {
        let inputs = self.input_dim();
        let rows = x.len() / inputs;
        assert_eq!(x.len(), rows * inputs, "input length");
        assert_eq!(out.len(), rows * self.output_dim(), "output length");
        // Whole chunks with games as lanes, the rest row by row: the same bits either way. A
        // remainder of more than a quarter chunk costs less as a chunk padded with copies of
        // its last row, whose outputs are dropped.
        let chunked = rows - rows % CHUNK;
        let outputs = self.output_dim();
        for (x, out) in x[..chunked * inputs]
            .chunks_exact(CHUNK * inputs)
            .zip(out[..chunked * outputs].chunks_exact_mut(CHUNK * outputs))
        {
            self.forward_chunk(x, scratch, out);
        }
        let (x, out) = (&x[chunked * inputs..], &mut out[chunked * outputs..]);
        let rest = rows - chunked;
        if rest > CHUNK / 4 {
            let (mut padded, mut logits) = (
                std::mem::take(&mut scratch.padded_input),
                std::mem::take(&mut scratch.padded_out),
            );
            padded.clear();
            padded.extend_from_slice(x);
            let last = x.len() - inputs;
            while padded.len() < CHUNK * inputs {
                padded.extend_from_within(last..last + inputs);
            }
            logits.resize(CHUNK * outputs, 0.0);
            self.forward_chunk(&padded, scratch, &mut logits);
            out.copy_from_slice(&logits[..rest * outputs]);
            (scratch.padded_input, scratch.padded_out) = (padded, logits);
        } else {
            self.forward_buffers(x, &mut scratch.input, &mut scratch.a, &mut scratch.b, out);
        }
    }

    /// CHUNK rows of `x` through the network into `out` with games as vector lanes: transposed
    /// on the way in (normalised alike), every layer over the chunk, transposed on the way out.
    fn forward_chunk(&self, x: &[f32], scratch: &mut BatchScratch, out: &mut [f32]) {
        let inputs = self.input_dim();
        let widest = self.layers.iter().map(|l| l.bias.len()).max().unwrap_or(0);
        let BatchScratch { chunk_input, chunk_a, chunk_b, .. } = scratch;
        chunk_input.resize(inputs * CHUNK, 0.0);
        chunk_a.resize(widest * CHUNK, 0.0);
        chunk_b.resize(widest * CHUNK, 0.0);
        let (offset, scale) = (self.input_offset(), self.input_scale());
        for (g, row) in x.chunks_exact(inputs).enumerate() {
            for (k, ((&v, &o), &s)) in row.iter().zip(offset).zip(scale).enumerate() {
                chunk_input[k * CHUNK + g] = normalise(v, o, s);
            }
        }
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let width = layer.bias.len();
            let (source, target): (&[f32], &mut [f32]) = match i {
                0 => (chunk_input, chunk_a),
                i if i % 2 == 1 => (chunk_a, chunk_b),
                _ => (chunk_b, chunk_a),
            };
            let weights = layer.weights.as_slice().expect("weights are kept row-major");
            let bias = layer.bias.as_slice().unwrap_or(&[]);
            dense_chunk(source, weights, bias, i < last, &mut target[..width * CHUNK]);
        }
        let logits = if last.is_multiple_of(2) { &chunk_a[..] } else { &chunk_b[..] };
        let outputs = self.output_dim();
        for (g, row) in out.chunks_exact_mut(outputs).enumerate() {
            for (j, o) in row.iter_mut().enumerate() {
                *o = logits[j * CHUNK + g];
            }
        }
    }

    /// Rows of `x` through the network into `out`: the normalised input in `input`, hidden
    /// layers in `a` and `b` alternately. Each buffer keeps its length from call to call (a
    /// buffer that shrank for the input and grew again for a layer cost a tenth of the pass in
    /// zero-filling).
    fn forward_buffers(
        &self,
        x: &[f32],
        input: &mut Vec<f32>,
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        let inputs = self.input_dim();
        let rows = x.len() / inputs;
        input.resize(x.len(), 0.0);
        let (offset, scale) = (self.input_offset.as_slice(), self.input_scale.as_slice());
        let (offset, scale) = (offset.unwrap_or(&[]), scale.unwrap_or(&[]));
        for (row, normalised) in x.chunks_exact(inputs).zip(input.chunks_exact_mut(inputs)) {
            for ((n, &v), (&o, &s)) in normalised.iter_mut().zip(row).zip(offset.iter().zip(scale))
            {
                *n = normalise(v, o, s);
            }
        }
        let last = self.layers.len() - 1;
        for (i, (layer, wt)) in self.layers.iter().zip(&self.transposed).enumerate() {
            let width = layer.bias.len();
            let (source, target): (&[f32], &mut [f32]) = match (i, i == last) {
                (0, true) => (input, out),
                (0, false) => {
                    a.resize(rows * width, 0.0);
                    (input, a)
                }
                (i, true) => (if i % 2 == 1 { a } else { b }, out),
                (i, false) if i % 2 == 1 => {
                    b.resize(rows * width, 0.0);
                    (a, b)
                }
                (_, false) => {
                    a.resize(rows * width, 0.0);
                    (b, a)
                }
            };
            let bias = layer.bias.as_slice().unwrap_or(&[]);
            let dense = super::kernel::Layer { wt, bias, relu: i < last };
            super::kernel::dense_rows(source, layer.weights.ncols(), dense, target);
        }
    }

    /// The normalised input followed by the pre-activation of every layer (the last entry is
    /// the logits): `trace[0]` feeds layer 0, `relu(trace[l])` feeds layer `l > 0`.
    fn forward_batch_trace(&self, x: ArrayView2<f32>) -> Vec<Array2<f32>> {
        let mut trace = Vec::with_capacity(self.layers.len() + 1);
        trace.push((&x - &self.input_offset) * &self.input_scale);
        for (l, layer) in self.layers.iter().enumerate() {
            let previous = &trace[l];
            let mut z = if l == 0 {
                previous.dot(&layer.weights.t())
            } else {
                previous.mapv(|v| v.max(0.0)).dot(&layer.weights.t())
            };
            z += &layer.bias;
            trace.push(z);
        }
        trace
    }

    /// Weighted cross-entropy `L = (1/N) sum_i w_i * -log softmax(f(x_i))[a_i]` and its
    /// gradient. With `w_i = 1` this is supervised imitation; with `w_i` an advantage it is the
    /// REINFORCE policy-gradient surrogate (negative weights push an action down).
    pub fn weighted_cross_entropy(
        &self,
        x: ArrayView2<f32>,
        actions: &[usize],
        weights: &[f32],
    ) -> (f64, Gradients) {
        self.policy_loss(x, actions, weights, 0.0)
    }

    /// [`Mlp::weighted_cross_entropy`] minus `entropy_bonus` times the mean entropy of the
    /// action distributions, and its gradient. The bonus keeps a policy-gradient learner from
    /// collapsing onto one action before it has learnt anything.
    pub fn policy_loss(
        &self,
        x: ArrayView2<f32>,
        actions: &[usize],
        weights: &[f32],
        entropy_bonus: f32,
    ) -> (f64, Gradients) {
        let n = x.nrows();
        assert_eq!(actions.len(), n, "one action per row");
        assert_eq!(weights.len(), n, "one weight per row");
        let trace = self.forward_batch_trace(x);
        let logits = &trace[trace.len() - 1];
        let mut loss = 0.0f64;
        let mut delta = Array2::<f32>::zeros(logits.raw_dim());
        let beta = f64::from(entropy_bonus);
        for (i, (row, mut d)) in logits.rows().into_iter().zip(delta.rows_mut()).enumerate() {
            let max = row.fold(f32::NEG_INFINITY, |m, &v| m.max(v));
            let sum: f64 = row.iter().map(|&v| f64::from(v - max).exp()).sum();
            let log_sum = sum.ln() + f64::from(max);
            let log_p: Vec<f64> = row.iter().map(|&v| f64::from(v) - log_sum).collect();
            let entropy: f64 = -log_p.iter().map(|&lp| lp.exp() * lp).sum::<f64>();
            loss += f64::from(weights[i]) * -log_p[actions[i]] - beta * entropy;
            let w = f64::from(weights[i]);
            for (k, (dk, &lp)) in d.iter_mut().zip(&log_p).enumerate() {
                let p = lp.exp();
                let ce = w * (p - if k == actions[i] { 1.0 } else { 0.0 });
                // d(-H)/dz_k = p_k (log p_k + H)
                let ent = beta * p * (lp + entropy);
                *dk = ((ce + ent) / n as f64) as f32;
            }
        }
        loss /= n.max(1) as f64;
        let mut grads = Vec::with_capacity(self.layers.len());
        for l in (0..self.layers.len()).rev() {
            // Activation feeding layer l: the normalised input, or ReLU of the previous layer.
            let input = if l == 0 { trace[0].clone() } else { trace[l].mapv(|v| v.max(0.0)) };
            let dw = delta.t().dot(&input);
            let db = delta.sum_axis(Axis(0));
            if l > 0 {
                let mut back = delta.dot(&self.layers[l].weights);
                back.zip_mut_with(&trace[l], |g, &z| {
                    if z <= 0.0 {
                        *g = 0.0
                    }
                });
                delta = back;
            }
            grads.push((dw, db));
        }
        grads.reverse();
        (loss, Gradients { layers: grads })
    }

    /// Changes the parameters in place (optimisers, tests) and refreshes what is derived from
    /// them. Shapes must not change.
    pub(crate) fn update_layers<R>(&mut self, f: impl FnOnce(&mut [Dense]) -> R) -> R {
        let result = f(&mut self.layers);
        standard_layout(&mut self.layers);
        self.transposed = self.layers.iter().map(transpose).collect();
        result
    }
}

/// Reusable buffers for [`Mlp::forward_into`].
#[derive(Clone, Debug, Default)]
pub struct ForwardScratch {
    input: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

/// Index of the largest value; ties go to the lowest index (the verifier encodes the same rule).
pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = i;
        }
    }
    best
}

fn check_sizes(sizes: &[usize]) -> Result<(), PolicyError> {
    if sizes.len() < 2 {
        return Err(PolicyError::Shape(format!(
            "need at least input and output sizes, got {sizes:?}"
        )));
    }
    if let Some(bad) = sizes.iter().find(|&&s| s == 0 || s > MAX_LAYER_WIDTH) {
        return Err(PolicyError::Shape(format!(
            "layer width {bad} is outside 1..={MAX_LAYER_WIDTH} in {sizes:?}"
        )));
    }
    Ok(())
}

fn all_finite<'a>(values: impl IntoIterator<Item = &'a f32>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}

/// The input normalisation of one value. Every forward path uses it: one input and a batch,
/// in either kernel's layout, must see the same bits.
#[inline(always)]
fn normalise(value: f32, offset: f32, scale: f32) -> f32 {
    (value - offset) * scale
}

/// Makes every weight matrix contiguous row-major, which the lanes kernel reads as a slice.
fn standard_layout(layers: &mut [Dense]) {
    for layer in layers {
        if !layer.weights.is_standard_layout() {
            layer.weights = layer.weights.as_standard_layout().into_owned();
        }
    }
}

fn transpose(layer: &Dense) -> Vec<f32> {
    layer.weights.t().iter().copied().collect()
}
