//! The prover's bound on the actions the `f32` network can choose over an input box.
//!
//! Interval arithmetic in centre-radius form on the exact real values, in `f64`, plus the
//! rounding the `f32` forward pass may add (see the module doc of [`super`]). The `f64`
//! arithmetic here rounds to nearest; its own error, below `1e-13` of the sum of magnitudes
//! for these sizes, is covered by adding that much to every bound. Speed matters here: this is
//! the inner loop of certification.

use crate::policy::Mlp;
use crate::pong::{NUM_ACTIONS, OBS_DIM};

use super::ActionSet;

/// Unit roundoff of `f32`.
const U32: f64 = 1.0 / 16_777_216.0;
/// Absolute error an `f32` operation may add by underflow (half the smallest subnormal).
const UNDERFLOW: f64 = 1.401_298_464_324_817e-45;
/// Relative slack for this module's own `f64` rounding (far above `gamma_64(n)` for n <= 4096).
const F64_SLACK: f64 = 1e-13;
/// An action is excluded only if its logit trails by more than this (relative to the
/// magnitudes involved), so the checker's outward-rounded bounds reach the same verdict.
pub const EXCLUSION_MARGIN: f64 = 1e-9;

/// Pre-activations this large might overflow `f32` on the way (its largest value is about
/// 3.4e38): no action is excluded then.
const OVERFLOW: f64 = 1e37;

/// `gamma(m) = m u / (1 - m u)` for `f32`.
pub fn gamma(m: usize) -> f64 {
    let mu = m as f64 * U32;
    mu / (1.0 - mu)
}

/// The network prepared for bounds: `f64` copies of the weights and their magnitudes.
#[derive(Clone, Debug)]
pub struct NetBound {
    offset: Vec<f32>,
    scale: Vec<f32>,
    layers: Vec<LayerF64>,
    /// `w_a - w_b` and `b_a - b_b` of the last layer for every ordered pair `(a, b)`.
    differences: Vec<Difference>,
    widest: usize,
}

/// `(a, b, w_a - w_b, b_a - b_b, |w_a - w_b|)`.
type Difference = (usize, usize, Vec<f64>, f64, Vec<f64>);

#[derive(Clone, Debug)]
struct LayerF64 {
    inputs: usize,
    outputs: usize,
    w: Vec<f64>,
    abs_w: Vec<f64>,
    b: Vec<f64>,
    abs_b: Vec<f64>,
    gamma: f64,
}

/// Reusable buffers of [`NetBound::actions`].
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    centre: Vec<f64>,
    radius: Vec<f64>,
    magnitude: Vec<f64>,
    next_centre: Vec<f64>,
    next_radius: Vec<f64>,
}

impl NetBound {
    /// Prepares `net`, which must map the Pong observation to the Pong actions.
    pub fn new(net: &Mlp) -> NetBound {
        let layers: Vec<LayerF64> = net
            .layers()
            .iter()
            .map(|l| {
                let w: Vec<f64> = l.weights.iter().map(|&v| f64::from(v)).collect();
                let b: Vec<f64> = l.bias.iter().map(|&v| f64::from(v)).collect();
                LayerF64 {
                    inputs: l.weights.ncols(),
                    outputs: l.weights.nrows(),
                    abs_w: w.iter().map(|v| v.abs()).collect(),
                    abs_b: b.iter().map(|v| v.abs()).collect(),
                    w,
                    b,
                    gamma: gamma(l.weights.ncols() + 1),
                }
            })
            .collect();
        let last = layers.last().expect("a network has layers");
        let mut differences = Vec::new();
        for a in 0..last.outputs {
            for b in 0..last.outputs {
                if a != b {
                    let row = |j: usize| &last.w[j * last.inputs..(j + 1) * last.inputs];
                    // Differences of two f32 values are exact in f64.
                    let w: Vec<f64> = row(a).iter().zip(row(b)).map(|(x, y)| x - y).collect();
                    let abs = w.iter().map(|v| v.abs()).collect();
                    differences.push((a, b, w, last.b[a] - last.b[b], abs));
                }
            }
        }
        let widest = layers.iter().map(|l| l.outputs.max(l.inputs)).max().unwrap_or(0);
        NetBound {
            offset: net.input_offset().to_vec(),
            scale: net.input_scale().to_vec(),
            layers,
            differences,
            widest,
        }
    }

    /// The actions the `f32` network may choose (argmax, lowest index on ties) for some input
    /// in the box `lo..=hi` of raw observations.
    pub fn actions(
        &self,
        lo: &[f32; OBS_DIM],
        hi: &[f32; OBS_DIM],
        scratch: &mut Scratch,
    ) -> ActionSet {
        let Scratch { centre, radius, magnitude, next_centre, next_radius } = scratch;
        for v in [&mut *centre, &mut *radius, &mut *magnitude, &mut *next_centre, &mut *next_radius]
        {
            v.clear();
            v.resize(self.widest, 0.0);
        }
        // The normalised input: monotone roundings, evaluated at the ends.
        for d in 0..OBS_DIM {
            let a = (lo[d] - self.offset[d]) * self.scale[d];
            let b = (hi[d] - self.offset[d]) * self.scale[d];
            let (a, b) = (f64::from(a.min(b)), f64::from(a.max(b)));
            centre[d] = 0.5 * (a + b);
            radius[d] = 0.5 * (b - a);
            magnitude[d] = a.abs().max(b.abs());
        }
        let hidden = self.layers.len() - 1;
        for layer in &self.layers[..hidden] {
            let n = layer.inputs;
            for j in 0..layer.outputs {
                let row = &layer.w[j * n..(j + 1) * n];
                let abs_row = &layer.abs_w[j * n..(j + 1) * n];
                let mut c = layer.b[j];
                let mut r = 0.0;
                let mut s = layer.abs_b[j];
                for k in 0..n {
                    c += row[k] * centre[k];
                    r += abs_row[k] * radius[k];
                    s += abs_row[k] * magnitude[k];
                }
                let error = layer.gamma * s + F64_SLACK * (s + r) + (n + 1) as f64 * UNDERFLOW;
                // The f32 pre-activation lies in [c - r - error, c + r + error]; ReLU after.
                let low = (c - r - error).max(0.0);
                let high = (c + r + error).max(0.0);
                let size = c.abs() + r + error;
                if size.is_nan() || size >= OVERFLOW {
                    // The f32 pass may overflow, which the rounding model does not cover.
                    return ActionSet::ALL;
                }
                next_centre[j] = 0.5 * (low + high);
                next_radius[j] = 0.5 * (high - low);
            }
            for j in 0..layer.outputs {
                centre[j] = next_centre[j];
                radius[j] = next_radius[j];
                magnitude[j] = centre[j] + radius[j];
            }
        }
        let last = &self.layers[hidden];
        let n = last.inputs;
        // Rounding error of each logit alone.
        let mut logit_error = [0.0f64; NUM_ACTIONS];
        for (j, e) in logit_error.iter_mut().enumerate().take(last.outputs) {
            let abs_row = &last.abs_w[j * n..(j + 1) * n];
            let s: f64 = last.abs_b[j] + (0..n).map(|k| abs_row[k] * magnitude[k]).sum::<f64>();
            *e = last.gamma * s + (n + 1) as f64 * UNDERFLOW + F64_SLACK * s;
        }
        if logit_error.iter().any(|e| !e.is_finite() || *e >= OVERFLOW) {
            return ActionSet::ALL;
        }
        let mut possible = ActionSet::ALL;
        for (a, b, w, bias, abs_w) in &self.differences {
            let (a, b) = (*a, *b);
            let mut c = *bias;
            let mut r = 0.0;
            let mut s = bias.abs();
            for k in 0..n {
                c += w[k] * centre[k];
                r += abs_w[k] * radius[k];
                s += abs_w[k] * magnitude[k];
            }
            // Upper bound of the computed logit[a] - logit[b].
            let upper = c + r + logit_error[a] + logit_error[b] + F64_SLACK * (s + r);
            let margin = EXCLUSION_MARGIN * (1.0 + s + r);
            // a loses to a lower index b on ties, to a higher one only when strictly below.
            let excluded = if b < a { upper + margin <= 0.0 } else { upper + margin < 0.0 };
            if excluded {
                possible.0 &= !(1 << a);
            }
        }
        possible
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{BatchScratch, Policy};
    use crate::pong::{Action, PongConfig};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_action_the_network_takes_in_a_box_is_allowed() {
        let config = PongConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for seed in 0..6 {
            let policy = Policy::new_random(&config, &[32, 32], seed).unwrap();
            let bound = NetBound::new(&policy.net);
            let mut scratch = Scratch::default();
            for _ in 0..60 {
                let centre: [f32; OBS_DIM] = [
                    rng.random(),
                    rng.random(),
                    0.06 * rng.random::<f32>() - 0.03,
                    -0.015,
                    rng.random(),
                ];
                let width = 10f32.powi(-rng.random_range(1..5));
                let lo = centre.map(|c| c - width * 0.01);
                let hi = centre.map(|c| c + width * 0.01);
                let allowed = bound.actions(&lo, &hi, &mut scratch);
                assert!(!allowed.is_empty());
                let points: Vec<[f32; OBS_DIM]> = (0..256)
                    .map(|_| std::array::from_fn(|d| lo[d] + (hi[d] - lo[d]) * rng.random::<f32>()))
                    .collect();
                let mut logits = Vec::new();
                let mut actions = Vec::new();
                policy.act_rows(&points, &mut BatchScratch::default(), &mut logits, &mut actions);
                for (p, a) in points.iter().zip(&actions) {
                    assert!(allowed.contains(*a), "{a:?} at {p:?} not in {allowed:?}");
                    let mut single = crate::policy::ForwardScratch::default();
                    assert_eq!(policy.act(p, &mut single), *a);
                }
                // A single point's box allows exactly its action unless it is a near tie.
                let only = bound.actions(&centre, &centre, &mut scratch);
                let mut single = crate::policy::ForwardScratch::default();
                let a = policy.act(&centre, &mut single);
                assert!(only.contains(a));
                if only.len() == 1 {
                    assert_eq!(only.iter().next(), Some(a));
                }
                let _ = Action::Stay;
            }
        }
    }
}
