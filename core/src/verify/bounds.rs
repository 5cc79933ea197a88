//! Sound bounds on the network over an input box: interval propagation for the first layer
//! (exact for an affine map of a box) and CROWN-style backward linear relaxation for deeper
//! layers and for logit differences.
//!
//! Each ReLU whose pre-activation interval `[l, u]` straddles zero is relaxed by the triangle's
//! upper line `y <= u (z - l) / (u - l)` and the lower line `y >= a z` with `a = 1` if `u > -l`
//! else `0` (CROWN's adaptive choice). A linear objective over the logits is pushed backward
//! through the layers, choosing the upper or lower line by the sign of each coefficient, until
//! it is a linear function of the input, which is then maximised over the box exactly.
//!
//! Arithmetic is `f64` on the exact values of the `f32` weights; the results bound the
//! network in exact real arithmetic (the semantics Z3 decides), up to `f64` rounding, which
//! callers absorb with [`SOUNDNESS_MARGIN`].

use crate::policy::Mlp;

/// Absolute slack subtracted from every proof obligation, far above the `f64` rounding error
/// of these computations (about 1e-13 for fmrl's network sizes).
pub const SOUNDNESS_MARGIN: f64 = 1e-7;

/// The network in `f64`, laid out for bound computations.
#[derive(Clone, Debug)]
pub struct BoundNet {
    offset: Vec<f64>,
    scale: Vec<f64>,
    /// Row-major `(outputs, inputs)` weights per layer.
    weights: Vec<Vec<f64>>,
    biases: Vec<Vec<f64>>,
    sizes: Vec<usize>,
}

/// Pre-activation bounds of every hidden layer (not the output layer).
#[derive(Clone, Debug, PartialEq)]
pub struct LayerBounds {
    /// `lower[l][j]`, `upper[l][j]` for hidden layer `l`, neuron `j`.
    pub lower: Vec<Vec<f64>>,
    /// See `lower`.
    pub upper: Vec<Vec<f64>>,
}

/// How a ReLU behaves over the box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Always `z >= 0`: the ReLU is the identity.
    Active,
    /// Always `z <= 0`: the ReLU is zero.
    Inactive,
    /// Both signs possible.
    Unstable,
}

impl LayerBounds {
    /// Phase of neuron `j` of hidden layer `l`.
    pub fn phase(&self, l: usize, j: usize) -> Phase {
        if self.lower[l][j] >= 0.0 {
            Phase::Active
        } else if self.upper[l][j] <= 0.0 {
            Phase::Inactive
        } else {
            Phase::Unstable
        }
    }

    /// Number of unstable ReLUs.
    pub fn unstable(&self) -> usize {
        (0..self.lower.len())
            .map(|l| {
                (0..self.lower[l].len()).filter(|&j| self.phase(l, j) == Phase::Unstable).count()
            })
            .sum()
    }
}

impl BoundNet {
    /// Converts the network (exactly: every `f32` is an `f64`).
    pub fn new(net: &Mlp) -> BoundNet {
        let f = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        BoundNet {
            offset: f(net.input_offset()),
            scale: f(net.input_scale()),
            weights: net
                .layers()
                .iter()
                .map(|l| l.weights.iter().map(|&w| f64::from(w)).collect())
                .collect(),
            biases: net
                .layers()
                .iter()
                .map(|l| l.bias.iter().map(|&b| f64::from(b)).collect())
                .collect(),
            sizes: net.layer_sizes(),
        }
    }

    fn hidden_layers(&self) -> usize {
        self.sizes.len() - 2
    }

    /// The normalised-input box of a raw-input box.
    fn normalised_box(&self, lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut nl = Vec::with_capacity(lo.len());
        let mut nu = Vec::with_capacity(lo.len());
        for d in 0..lo.len() {
            let a = (lo[d] - self.offset[d]) * self.scale[d];
            let b = (hi[d] - self.offset[d]) * self.scale[d];
            nl.push(a.min(b));
            nu.push(a.max(b));
        }
        (nl, nu)
    }

    /// Bounds of every hidden pre-activation over the box `[lo, hi]` (raw inputs).
    pub fn layer_bounds(&self, lo: &[f64], hi: &[f64]) -> LayerBounds {
        let (nl, nu) = self.normalised_box(lo, hi);
        let mut bounds = LayerBounds { lower: Vec::new(), upper: Vec::new() };
        // Layer 0: interval arithmetic is exact for an affine image of a box.
        let (inputs, outputs) = (self.sizes[0], self.sizes[1]);
        let mut l0 = vec![0.0; outputs];
        let mut u0 = vec![0.0; outputs];
        for j in 0..outputs {
            let (mut lo_j, mut hi_j) = (self.biases[0][j], self.biases[0][j]);
            for k in 0..inputs {
                let w = self.weights[0][j * inputs + k];
                let (a, b) = (w * nl[k], w * nu[k]);
                lo_j += a.min(b);
                hi_j += a.max(b);
            }
            l0[j] = lo_j;
            u0[j] = hi_j;
        }
        bounds.lower.push(l0);
        bounds.upper.push(u0);
        for layer in 1..self.hidden_layers() {
            let n = self.sizes[layer + 1];
            let mut lower = vec![0.0; n];
            let mut upper = vec![0.0; n];
            for j in 0..n {
                let mut c = vec![0.0; n];
                c[j] = 1.0;
                upper[j] = self.backward_upper(layer, &c, &bounds, &nl, &nu);
                c[j] = -1.0;
                lower[j] = -self.backward_upper(layer, &c, &bounds, &nl, &nu);
                // Interval bounds are never tighter than CROWN's here, but keep the meet sound.
                lower[j] = lower[j].min(upper[j]);
            }
            bounds.lower.push(lower);
            bounds.upper.push(upper);
        }
        bounds
    }

    /// Upper bound of `sum_j c_j * z_j` over the box, where `z` is the pre-activation of layer
    /// `layer` (the last layer gives logits), using `bounds` for the ReLUs before it.
    pub fn backward_upper(
        &self,
        layer: usize,
        c: &[f64],
        bounds: &LayerBounds,
        nl: &[f64],
        nu: &[f64],
    ) -> f64 {
        let mut constant: f64 = c.iter().zip(&self.biases[layer]).map(|(c, b)| c * b).sum();
        let mut coeff = self.transpose_times(layer, c);
        for l in (0..layer).rev() {
            // coeff is on y_l = relu(z_l); turn it into coefficients on z_l.
            for ((m, &lo), &hi) in coeff.iter_mut().zip(&bounds.lower[l]).zip(&bounds.upper[l]) {
                *m = if lo >= 0.0 {
                    *m
                } else if hi <= 0.0 {
                    0.0
                } else if *m >= 0.0 {
                    let slope = hi / (hi - lo);
                    constant += *m * (-slope * lo);
                    *m * slope
                } else {
                    let slope = if hi > -lo { 1.0 } else { 0.0 };
                    *m * slope
                };
            }
            constant += coeff.iter().zip(&self.biases[l]).map(|(c, b)| c * b).sum::<f64>();
            coeff = self.transpose_times(l, &coeff);
        }
        constant
            + coeff.iter().zip(nl.iter().zip(nu)).map(|(m, (a, b))| (m * a).max(m * b)).sum::<f64>()
    }

    /// `W_layer^T c`.
    fn transpose_times(&self, layer: usize, c: &[f64]) -> Vec<f64> {
        let inputs = self.sizes[layer];
        let mut out = vec![0.0; inputs];
        for (j, cj) in c.iter().enumerate() {
            if *cj != 0.0 {
                let row = &self.weights[layer][j * inputs..(j + 1) * inputs];
                for (o, w) in out.iter_mut().zip(row) {
                    *o += cj * w;
                }
            }
        }
        out
    }

    /// Upper bound of `logit[a] - logit[b]` over the box.
    pub fn logit_gap_upper(
        &self,
        a: usize,
        b: usize,
        bounds: &LayerBounds,
        lo: &[f64],
        hi: &[f64],
    ) -> f64 {
        let (nl, nu) = self.normalised_box(lo, hi);
        let mut c = vec![0.0; *self.sizes.last().unwrap_or(&0)];
        c[a] += 1.0;
        c[b] -= 1.0;
        self.backward_upper(self.sizes.len() - 2, &c, bounds, &nl, &nu)
    }

    /// Pure interval propagation of the logits over the box (for comparison and tests).
    pub fn interval_logits(&self, lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (mut l, mut u) = self.normalised_box(lo, hi);
        for layer in 0..self.weights.len() {
            let (inputs, outputs) = (self.sizes[layer], self.sizes[layer + 1]);
            let mut nl = self.biases[layer].clone();
            let mut nu = self.biases[layer].clone();
            for j in 0..outputs {
                for k in 0..inputs {
                    let w = self.weights[layer][j * inputs + k];
                    let (a, b) = (w * l[k], w * u[k]);
                    nl[j] += a.min(b);
                    nu[j] += a.max(b);
                }
            }
            if layer + 1 < self.weights.len() {
                nl.iter_mut().for_each(|v| *v = v.max(0.0));
                nu.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            l = nl;
            u = nu;
        }
        (l, u)
    }

    /// Exact-real evaluation in `f64` (rounding aside) of the logits at `x`.
    pub fn logits(&self, x: &[f64]) -> Vec<f64> {
        let mut h: Vec<f64> =
            x.iter().zip(&self.offset).zip(&self.scale).map(|((x, o), s)| (x - o) * s).collect();
        for layer in 0..self.weights.len() {
            let inputs = self.sizes[layer];
            let mut z = self.biases[layer].clone();
            for (j, zj) in z.iter_mut().enumerate() {
                *zj += self.weights[layer][j * inputs..(j + 1) * inputs]
                    .iter()
                    .zip(&h)
                    .map(|(w, v)| w * v)
                    .sum::<f64>();
            }
            if layer + 1 < self.weights.len() {
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = z;
        }
        h
    }
}
