//! The relational prover's bound on the actions the `f32` network can choose: every value is an
//! affine form over the box's free variables plus an interval remainder (symbolic interval
//! propagation with the linear ReLU relaxation of Wong and Kolter / Neurify), so inputs that
//! move together, such as the ball's `x` and a paddle that follows the ball's landing point,
//! keep their correlation through the network.
//!
//! A form `c + g . e + [-r, r]` over `e` in `[-1, 1]^VARS` holds, for every point of the box,
//! the value there. Sums and scalings of forms are exact in real arithmetic; this module's own
//! `f64` rounding is covered by [`F64_SLACK`]; the `f32` forward pass's rounding by the same
//! `gamma(n + 1)` bound as [`super::bound`], added to each neuron's remainder.
//!
//! A box of variables may hold points no state has: a relative paddle span pairs every serve
//! with every offset, though the positions `A(s) + d` lie in the span's hull. A [`Constraint`]
//! `lo <= a . e <= hi` says so; the first layer's neuron bounds and the logit differences are
//! then bounded over the box cut by it (weak duality of the linear program, so any multiplier
//! gives a sound bound). Deeper layers are bounded over the whole box: sound, as every
//! relaxation holds over a superset of the points.

use multiversion::multiversion;

use crate::policy::Mlp;
use crate::pong::{NUM_ACTIONS, OBS_DIM};

use super::bound::{gamma, EXCLUSION_MARGIN};
use super::ActionSet;

/// Free variables of a form: ball `x0`, `vx`, `vy` and the paddle's variable.
pub const VARS: usize = 4;

/// Unit roundoff of `f32`.
pub const U32: f64 = 1.0 / 16_777_216.0;
/// Absolute error an `f32` operation may add by underflow.
const UNDERFLOW: f64 = 1.401_298_464_324_817e-45;
/// Relative slack for this module's own `f64` rounding.
const F64_SLACK: f64 = 1e-12;
/// Values this large might overflow `f32` on the way: no action is excluded then.
const OVERFLOW: f64 = 1e37;

/// `c + g . e + [-r, r]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Form {
    /// Centre.
    pub c: f64,
    /// Coefficients of the variables.
    pub g: [f64; VARS],
    /// Radius of the remainder.
    pub r: f64,
}

impl Form {
    /// A constant.
    pub fn constant(c: f64) -> Form {
        Form { c, g: [0.0; VARS], r: 0.0 }
    }

    /// Half the width of the range, without the remainder.
    pub fn spread(&self) -> f64 {
        self.g.iter().map(|v| v.abs()).sum()
    }

    /// `[lowest, highest]` over the box (outward by the `f64` slack).
    pub fn range(&self) -> [f64; 2] {
        let s = self.spread() + self.r;
        let slack = F64_SLACK * (self.c.abs() + s);
        [self.c - s - slack, self.c + s + slack]
    }

    /// `[lowest, highest]` over the part of the box where `constraint` holds (the whole box
    /// without one).
    pub fn range_within(&self, constraint: Option<&Constraint>) -> [f64; 2] {
        let Some(k) = constraint else { return self.range() };
        let (up, down) = k.max_both(&self.g);
        let slack = F64_SLACK * (self.c.abs() + up.abs() + down.abs() + self.r);
        [self.c - down - self.r - slack, self.c + up + self.r + slack]
    }

    /// `a * self + b * other`.
    pub fn combine(&self, a: f64, other: &Form, b: f64) -> Form {
        Form {
            c: a * self.c + b * other.c,
            g: std::array::from_fn(|i| a * self.g[i] + b * other.g[i]),
            r: a.abs() * self.r + b.abs() * other.r,
        }
    }
}

/// A linear constraint `lo <= a . e <= hi` on the variables: the part of the box that holds
/// reachable states (for a relative paddle span, the positions lie in their hull).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constraint {
    /// Coefficients.
    pub a: [f64; VARS],
    /// Lowest value of `a . e`.
    pub lo: f64,
    /// Highest value of `a . e`.
    pub hi: f64,
}

impl Constraint {
    /// An upper bound of `g . e` over `e` in `[-1, 1]^VARS` with `lo <= a . e <= hi`, by weak
    /// duality: for every `t`, `g . e = (g - t a) . e + t a . e <= sum |g - t a| + t (hi or lo)`.
    /// The least such bound lies at `t = 0` or where a term `|g_i - t a_i|` vanishes. The
    /// bound's own `f64` rounding is covered by a slack on the terms' magnitudes. The pass uses
    /// [`Self::max_both`], which a test holds to this plain form bit for bit.
    pub fn max_of(&self, g: &[f64; VARS]) -> f64 {
        let value = |t: f64| {
            let mut spread = 0.0;
            let mut mag = 0.0;
            for (&gi, &ai) in g.iter().zip(&self.a) {
                spread += (gi - t * ai).abs();
                mag += gi.abs() + (t * ai).abs();
            }
            let end = if t >= 0.0 { t * self.hi } else { t * self.lo };
            spread + end + F64_SLACK * (mag + end.abs())
        };
        let mut best = value(0.0);
        for (&gi, &ai) in g.iter().zip(&self.a) {
            let t = gi / ai;
            if ai != 0.0 && t.is_finite() {
                best = best.min(value(t));
            }
        }
        best
    }

    /// `(max_of(g), max_of(-g))` at once, with the same operations: the candidate `-t` for
    /// `-g` has the same terms `|g_i - t a_i|` as `t` for `g` (negation and division are
    /// exact in sign), so each is computed once.
    #[inline(always)]
    pub fn max_both(&self, g: &[f64; VARS]) -> (f64, f64) {
        let terms = |t: f64| {
            let mut spread = 0.0;
            let mut mag = 0.0;
            for (&gi, &ai) in g.iter().zip(&self.a) {
                spread += (gi - t * ai).abs();
                mag += gi.abs() + (t * ai).abs();
            }
            (spread, mag)
        };
        let bound = |t: f64, spread: f64, mag: f64| {
            let end = if t >= 0.0 { t * self.hi } else { t * self.lo };
            spread + end + F64_SLACK * (mag + end.abs())
        };
        let (spread, mag) = terms(0.0);
        let (mut up, mut down) = (bound(0.0, spread, mag), bound(0.0, spread, mag));
        for (&gi, &ai) in g.iter().zip(&self.a) {
            let t = gi / ai;
            if ai != 0.0 && t.is_finite() {
                let (spread, mag) = terms(t);
                up = up.min(bound(t, spread, mag));
                down = down.min(bound(-t, spread, mag));
            }
        }
        (up, down)
    }
}

/// The network prepared for symbolic bounds.
#[derive(Clone, Debug)]
pub struct SymbolicNet {
    offset: [f64; OBS_DIM],
    scale: [f64; OBS_DIM],
    layers: Vec<Layer>,
    /// `(a, b, w_a - w_b, b_a - b_b)` of the last layer.
    differences: Vec<(usize, usize, Vec<f64>, f64)>,
}

#[derive(Clone, Debug)]
struct Layer {
    inputs: usize,
    outputs: usize,
    w: Vec<f64>,
    /// `w` transposed, `(inputs, outputs)` row-major, and its magnitudes: the inner loop runs
    /// over outputs, contiguous, so it vectorises.
    wt: Vec<f64>,
    abs_wt: Vec<f64>,
    b: Vec<f64>,
    gamma: f64,
}

/// Reusable buffers of [`SymbolicNet::actions`].
#[derive(Clone, Debug, Default)]
pub struct SymScratch {
    forms: Forms,
    next: Forms,
    sums: Sums,
}

/// One layer's forms, one array per part (the loops over neurons vectorise), with an upper
/// bound of each value's magnitude.
#[derive(Clone, Debug, Default)]
struct Forms {
    c: Vec<f64>,
    g: [Vec<f64>; VARS],
    r: Vec<f64>,
    magnitude: Vec<f64>,
}

impl Forms {
    fn clear(&mut self) {
        self.resize(0);
    }

    fn resize(&mut self, n: usize) {
        for v in
            [&mut self.c, &mut self.r, &mut self.magnitude].into_iter().chain(self.g.iter_mut())
        {
            v.clear();
            v.resize(n, 0.0);
        }
    }

    fn push(&mut self, form: Form, magnitude: f64) {
        self.c.push(form.c);
        for (v, g) in self.g.iter_mut().zip(form.g) {
            v.push(g);
        }
        self.r.push(form.r);
        self.magnitude.push(magnitude);
    }

    fn len(&self) -> usize {
        self.c.len()
    }
}

impl SymbolicNet {
    /// Prepares `net`, which must map the Pong observation to the Pong actions.
    pub fn new(net: &Mlp) -> SymbolicNet {
        let layers: Vec<Layer> = net
            .layers()
            .iter()
            .map(|l| {
                let wt: Vec<f64> = l.weights.t().iter().map(|&v| f64::from(v)).collect();
                Layer {
                    inputs: l.weights.ncols(),
                    outputs: l.weights.nrows(),
                    w: l.weights.iter().map(|&v| f64::from(v)).collect(),
                    abs_wt: wt.iter().map(|v| v.abs()).collect(),
                    wt,
                    b: l.bias.iter().map(|&v| f64::from(v)).collect(),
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
                    let w = row(a).iter().zip(row(b)).map(|(x, y)| x - y).collect();
                    differences.push((a, b, w, last.b[a] - last.b[b]));
                }
            }
        }
        SymbolicNet {
            offset: std::array::from_fn(|d| f64::from(net.input_offset()[d])),
            scale: std::array::from_fn(|d| f64::from(net.input_scale()[d])),
            layers,
            differences,
        }
    }

    /// The actions the `f32` network may choose (argmax, lowest index on ties) at some point
    /// of the box, where raw observation `d` (the `f32` value the network is given) lies in
    /// `inputs[d]`.
    pub fn actions(&self, inputs: &[Form; OBS_DIM], scratch: &mut SymScratch) -> ActionSet {
        self.actions_within(inputs, None, scratch)
    }

    /// [`Self::actions`] over the part of the box where `constraint` holds.
    pub fn actions_within(
        &self,
        inputs: &[Form; OBS_DIM],
        constraint: Option<&Constraint>,
        scratch: &mut SymScratch,
    ) -> ActionSet {
        actions_within(self, inputs, constraint, scratch)
    }
}

/// [`SymbolicNet::actions_within`], compiled for the widest vectors the machine has (picked at
/// run time). Wider vectors change no result: Rust never fuses a multiplication and an addition
/// on its own, so each operation rounds as in plain code.
#[multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn actions_within(
    net: &SymbolicNet,
    inputs: &[Form; OBS_DIM],
    constraint: Option<&Constraint>,
    scratch: &mut SymScratch,
) -> ActionSet {
    net.pass(inputs, constraint, scratch)
}

impl SymbolicNet {
    #[inline(always)]
    fn pass(
        &self,
        inputs: &[Form; OBS_DIM],
        constraint: Option<&Constraint>,
        scratch: &mut SymScratch,
    ) -> ActionSet {
        let SymScratch { forms, next, sums } = scratch;
        forms.clear();
        // Normalised input fl(fl(v - o) * s) = (v - o) s + error, |error| <= (2u + u^2)|v - o||s|.
        for (d, input) in inputs.iter().enumerate() {
            let [lo, hi] = input.range();
            if !(lo.is_finite() && hi.is_finite()) {
                return ActionSet::ALL;
            }
            let s = self.scale[d];
            let shifted = (lo - self.offset[d]).abs().max((hi - self.offset[d]).abs());
            let rounding = (2.0 * U32 + U32 * U32) * shifted * s.abs() + 2.0 * UNDERFLOW;
            let mut form = Form {
                c: (input.c - self.offset[d]) * s,
                g: input.g.map(|v| v * s),
                r: input.r * s.abs() + rounding,
            };
            form.r += F64_SLACK * (form.c.abs() + form.spread() + form.r);
            let [a, b] = form.range();
            forms.push(form, a.abs().max(b.abs()));
        }
        let hidden = self.layers.len() - 1;
        for (depth, layer) in self.layers[..hidden].iter().enumerate() {
            // Deeper layers gain too little from the constraint to pay for it.
            let constraint = if depth == 0 { constraint } else { None };
            let n = layer.outputs;
            let acc = &mut *sums;
            acc.resize(n);
            layer_forms(layer, forms, acc);
            let under = (layer.inputs + 1) as f64 * UNDERFLOW;
            if !relu_forms(acc, layer.gamma, under, constraint, next) {
                return ActionSet::ALL;
            }
            std::mem::swap(forms, next);
        }
        let last = &self.layers[hidden];
        let mut logit_error = [0.0f64; NUM_ACTIONS];
        for (j, e) in logit_error.iter_mut().enumerate().take(last.outputs) {
            let row = &last.w[j * last.inputs..(j + 1) * last.inputs];
            let s: f64 = last.b[j].abs()
                + row.iter().zip(forms.magnitude.iter()).map(|(w, m)| w.abs() * m).sum::<f64>();
            *e = last.gamma * s + (last.inputs + 1) as f64 * UNDERFLOW + F64_SLACK * s;
        }
        if logit_error.iter().any(|e| !e.is_finite() || *e >= OVERFLOW) {
            return ActionSet::ALL;
        }
        let mut possible = ActionSet::ALL;
        for (a, b, w, bias) in &self.differences {
            let (a, b) = (*a, *b);
            let mut diff = Form::constant(*bias);
            let mut s = bias.abs();
            for (k, &wk) in w.iter().enumerate() {
                diff.c += wk * forms.c[k];
                for v in 0..VARS {
                    diff.g[v] += wk * forms.g[v][k];
                }
                diff.r += wk.abs() * forms.r[k];
                s += wk.abs() * forms.magnitude[k];
            }
            let upper =
                diff.range_within(constraint)[1] + logit_error[a] + logit_error[b] + F64_SLACK * s;
            let margin = EXCLUSION_MARGIN * (1.0 + s);
            let excluded = if b < a { upper + margin <= 0.0 } else { upper + margin < 0.0 };
            if excluded {
                possible.0 &= !(1 << a);
            }
        }
        possible
    }
}

/// Per-output sums of one layer, one array per part of the form.
#[derive(Clone, Debug, Default)]
struct Sums {
    c: Vec<f64>,
    g: [Vec<f64>; VARS],
    r: Vec<f64>,
    s: Vec<f64>,
    /// Per neuron: the lowest and highest value.
    l: Vec<f64>,
    u: Vec<f64>,
}

impl Sums {
    fn bounds(&mut self, n: usize) {
        for v in [&mut self.l, &mut self.u] {
            v.clear();
            v.resize(n, 0.0);
        }
    }

    fn resize(&mut self, n: usize) {
        for v in [&mut self.c, &mut self.r, &mut self.s].into_iter().chain(self.g.iter_mut()) {
            v.clear();
            v.resize(n, 0.0);
        }
    }
}

/// `b + W h` of `layer` over the forms `h`: centres, coefficients, remainders, and `|b| + |W|
/// magnitude` for the rounding bound.
#[inline(always)]
fn layer_forms(layer: &Layer, forms: &Forms, acc: &mut Sums) {
    let n = layer.outputs;
    acc.c.copy_from_slice(&layer.b);
    for (s, b) in acc.s.iter_mut().zip(&layer.b) {
        *s = b.abs();
    }
    for k in 0..forms.len() {
        let w = &layer.wt[k * n..(k + 1) * n];
        let aw = &layer.abs_wt[k * n..(k + 1) * n];
        let (hc, hr, m) = (forms.c[k], forms.r[k], forms.magnitude[k]);
        let (c, r, s) = (&mut acc.c[..n], &mut acc.r[..n], &mut acc.s[..n]);
        for j in 0..n {
            c[j] += w[j] * hc;
            r[j] += aw[j] * hr;
            s[j] += aw[j] * m;
        }
        for v in 0..VARS {
            let g = forms.g[v][k];
            if g != 0.0 {
                for (a, &wj) in acc.g[v][..n].iter_mut().zip(w) {
                    *a += wj * g;
                }
            }
        }
    }
}

/// The hidden layer's forms after ReLU from the sums `acc` of its pre-activations: each gains
/// the `f32` pass's rounding bound `gamma s + under` in its remainder, is bounded (over the
/// part of the box where `constraint` holds, if one is given) and relaxed. Every neuron is
/// computed by the same operations, in the same order, as [`Form::range`],
/// [`Form::range_within`] and [`Form::combine`] would; written per part so that the loop
/// vectorises. False if a value may overflow `f32`.
#[inline(always)]
fn relu_forms(
    acc: &mut Sums,
    gamma: f64,
    under: f64,
    constraint: Option<&Constraint>,
    out: &mut Forms,
) -> bool {
    let n = acc.c.len();
    out.resize(n);
    acc.bounds(n);
    let Sums { c, g, r, s, l, u } = acc;
    let (c, s, r, l, u) = (&c[..n], &s[..n], &mut r[..n], &mut l[..n], &mut u[..n]);
    let [g0, g1, g2, g3] = g;
    let (g0, g1, g2, g3) = (&g0[..n], &g1[..n], &g2[..n], &g3[..n]);
    let mut finite = true;
    for j in 0..n {
        let sp = g0[j].abs() + g1[j].abs() + g2[j].abs() + g3[j].abs();
        let rj = r[j] + (gamma * s[j] + under + F64_SLACK * (s[j] + sp + r[j]));
        let size = c[j].abs() + sp + rj;
        finite &= size.is_finite() && size < OVERFLOW;
        let wide = sp + rj;
        let slack = F64_SLACK * (c[j].abs() + wide);
        (r[j], l[j], u[j]) = (rj, c[j] - wide - slack, c[j] + wide + slack);
    }
    if !finite {
        return false;
    }
    if let Some(k) = constraint {
        for j in 0..n {
            let (up, down) = k.max_both(&[g0[j], g1[j], g2[j], g3[j]]);
            let slack = F64_SLACK * (c[j].abs() + up.abs() + down.abs() + r[j]);
            (l[j], u[j]) = (c[j] - down - r[j] - slack, c[j] + up + r[j] + slack);
        }
    }
    let Forms { c: oc, g: og, r: or, magnitude: om } = out;
    let (oc, or, om) = (&mut oc[..n], &mut or[..n], &mut om[..n]);
    let [o0, o1, o2, o3] = og;
    let (o0, o1, o2, o3) = (&mut o0[..n], &mut o1[..n], &mut o2[..n], &mut o3[..n]);
    for j in 0..n {
        // ReLU: exact where stable; else between lambda z and the chord lambda (z - l).
        let (lj, uj) = (l[j], u[j]);
        let lambda = uj / (uj - lj);
        let cut = 0.5 * lambda * lj;
        let hg = [
            lambda * g0[j] + 0.0,
            lambda * g1[j] + 0.0,
            lambda * g2[j] + 0.0,
            lambda * g3[j] + 0.0,
        ];
        let hc = lambda * c[j] + 0.0 - cut;
        let mut hr = lambda.abs() * r[j] + 0.0 - cut;
        hr += F64_SLACK * (hc.abs() + (hg[0].abs() + hg[1].abs() + hg[2].abs() + hg[3].abs()) + hr);
        let (stable, dead) = (lj >= 0.0, uj <= 0.0);
        let pick = |z: f64, h: f64| {
            if stable {
                z
            } else if dead {
                0.0
            } else {
                h
            }
        };
        oc[j] = pick(c[j], hc);
        o0[j] = pick(g0[j], hg[0]);
        o1[j] = pick(g1[j], hg[1]);
        o2[j] = pick(g2[j], hg[2]);
        o3[j] = pick(g3[j], hg[3]);
        or[j] = pick(r[j], hr);
        om[j] = if dead { 0.0 } else { uj.max(0.0) };
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{ForwardScratch, Policy};
    use crate::pong::PongConfig;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Inputs as random affine forms over four variables; every point drawn from them, rounded
    /// to `f32` (the remainder covers that rounding), must have its action allowed.
    #[test]
    fn every_action_the_network_takes_over_affine_inputs_is_allowed() {
        let config = PongConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut decided = 0;
        for seed in 0..6 {
            let policy = Policy::new_random(&config, &[32, 32], seed).unwrap();
            let net = SymbolicNet::new(&policy.net);
            let mut scratch = SymScratch::default();
            let mut forward = ForwardScratch::default();
            for _ in 0..60 {
                let centre: [f64; OBS_DIM] = [
                    rng.random(),
                    rng.random(),
                    0.06 * rng.random::<f64>() - 0.03,
                    -0.015,
                    rng.random(),
                ];
                let size = 10f64.powi(-rng.random_range(1..5));
                let inputs: [Form; OBS_DIM] = std::array::from_fn(|d| {
                    let scale = if d == 2 || d == 3 { 0.01 } else { 1.0 };
                    Form {
                        c: centre[d],
                        g: std::array::from_fn(|_| (rng.random::<f64>() - 0.5) * size * scale),
                        r: 1e-7 + rng.random::<f64>() * size * scale * 0.1,
                    }
                });
                let allowed = net.actions(&inputs, &mut scratch);
                assert!(!allowed.is_empty());
                if allowed.len() == 1 {
                    decided += 1;
                }
                for _ in 0..256 {
                    let e: [f64; VARS] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                    let point: [f32; OBS_DIM] = std::array::from_fn(|d| {
                        let f = &inputs[d];
                        let noise = rng.random_range(-1.0..=1.0) * (f.r - 1e-7);
                        let v = f.c + (0..VARS).map(|v| f.g[v] * e[v]).sum::<f64>() + noise;
                        v as f32
                    });
                    let a = policy.act(&point, &mut forward);
                    assert!(allowed.contains(a), "{a:?} at {point:?} not in {allowed:?}");
                }
            }
        }
        assert!(decided > 0, "some boxes are decided, so the test can fail");
    }

    /// The bound over a box cut by a constraint holds at every point of the cut box, never
    /// exceeds the box's own bound, and is strictly tighter where the cut removes the corner
    /// that attains the box's maximum.
    #[test]
    fn the_bound_under_a_constraint_holds_on_the_cut_box_and_is_tighter() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut tighter = 0;
        for _ in 0..2_000 {
            let g: [f64; VARS] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let a: [f64; VARS] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let reach: f64 = a.iter().map(|v| v.abs()).sum();
            let lo = rng.random_range(-reach..reach);
            let hi = rng.random_range(lo..=reach);
            let k = Constraint { a, lo, hi };
            let bound = k.max_of(&g);
            let whole: f64 = g.iter().map(|v| v.abs()).sum();
            assert!(bound <= whole * (1.0 + 1e-9) + 1e-12, "{bound} above the box's {whole}");
            let corner = g.map(|v| v.signum());
            let at_corner: f64 = (0..VARS).map(|i| a[i] * corner[i]).sum();
            if at_corner > hi + 1e-6 || at_corner < lo - 1e-6 {
                tighter += usize::from(bound < whole - 1e-9);
            }
            for _ in 0..200 {
                let e: [f64; VARS] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                let ae: f64 = (0..VARS).map(|i| a[i] * e[i]).sum();
                if lo <= ae && ae <= hi {
                    let ge: f64 = (0..VARS).map(|i| g[i] * e[i]).sum();
                    assert!(ge <= bound + 1e-12, "{ge} at {e:?} above {bound}");
                }
            }
        }
        assert!(tighter > 100, "the cut tightens the bound ({tighter} cases)");
    }

    /// The fused bound of both signs is the two bounds, bit for bit (random and degenerate
    /// coefficients: zeros, ties).
    #[test]
    fn max_both_is_max_of_each_sign_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for case in 0..5_000 {
            let pick = |rng: &mut ChaCha8Rng| match rng.random_range(0..4) {
                0 => 0.0,
                1 => 0.5,
                _ => rng.random_range(-1.0..1.0),
            };
            let g: [f64; VARS] = std::array::from_fn(|_| pick(&mut rng));
            let a: [f64; VARS] = std::array::from_fn(|_| pick(&mut rng));
            let lo = rng.random_range(-1.0..0.5);
            let k = Constraint { a, lo, hi: lo + rng.random_range(0.0..1.0) };
            let (up, down) = k.max_both(&g);
            assert_eq!(up.to_bits(), k.max_of(&g).to_bits(), "case {case}: {g:?} {k:?}");
            assert_eq!(down.to_bits(), k.max_of(&g.map(|v| -v)).to_bits(), "case {case}");
        }
    }

    /// The network's actions over the points of affine inputs where a constraint holds: every
    /// such point's action is allowed, and the cut box never allows more than the whole box.
    #[test]
    fn every_action_the_network_takes_where_a_constraint_holds_is_allowed() {
        let config = PongConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let policy = Policy::new_random(&config, &[32, 32], 3).unwrap();
        let net = SymbolicNet::new(&policy.net);
        let mut scratch = SymScratch::default();
        let mut forward = ForwardScratch::default();
        let mut narrower = 0;
        for _ in 0..300 {
            let size = 10f64.powi(-rng.random_range(1..3));
            let centre: [f64; OBS_DIM] = [rng.random(), rng.random(), 0.0, -0.015, rng.random()];
            let inputs: [Form; OBS_DIM] = std::array::from_fn(|d| {
                let scale = if d == 2 || d == 3 { 0.01 } else { 1.0 };
                Form {
                    c: centre[d],
                    g: std::array::from_fn(|_| (rng.random::<f64>() - 0.5) * size * scale),
                    r: 1e-7,
                }
            });
            // The paddle input confined to the middle half of its range.
            let p = &inputs[4];
            let half = p.spread() * 0.25;
            let k = Constraint { a: p.g, lo: -half, hi: half };
            let whole = net.actions(&inputs, &mut scratch);
            let cut = net.actions_within(&inputs, Some(&k), &mut scratch);
            assert!(cut.is_subset(whole), "{cut:?} not within {whole:?}");
            narrower += usize::from(cut.len() < whole.len());
            let mut kept = 0;
            while kept < 64 {
                let e: [f64; VARS] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                let ae: f64 = (0..VARS).map(|i| k.a[i] * e[i]).sum();
                if ae < k.lo || ae > k.hi {
                    continue;
                }
                kept += 1;
                let point: [f32; OBS_DIM] = std::array::from_fn(|d| {
                    let f = &inputs[d];
                    (f.c + (0..VARS).map(|v| f.g[v] * e[v]).sum::<f64>()) as f32
                });
                let a = policy.act(&point, &mut forward);
                assert!(cut.contains(a), "{a:?} at {point:?} not in {cut:?}");
            }
        }
        assert!(narrower > 0, "the constraint decides some boxes the whole box does not");
    }
}
