//! The checker's re-proof of a box certified by the relational method: paddle spans relative to
//! the landing map recorded with the box, network inputs as affine forms over the serve and the
//! span's offset. Written apart from the prover's [`crate::certify::symbolic`] and
//! [`crate::certify::relational`], and plainer: every `f64` operation's rounding error is
//! bounded by one unit in the last place of its result and added to the form's remainder (a
//! sum of nonnegative terms at once, by the summation error bound), and every bound is
//! rounded outward. It cuts paddle spans by the prover's rule (which only decides precision).
//! Like the prover, it bounds the first layer and the logit differences only where a relative
//! span's positions lie in their hull, by weak duality with its own multipliers and rounding.
//!
//! A layer's forms are summed a block of outputs at a time, in registers, each output's terms
//! in input order: the values are those of one dot product per output, computed faster.

use crate::pong::{Action, PongConfig};

use super::{down, meets, track, up, Ball, IntervalNet, MAX_INTERVALS};
use crate::certify::relational::{oracle_switches, STALLED_CUTS};
use crate::certify::ActionSet;
use crate::certify::ServeBox;

/// One unit in the last place, relative, for `f64`.
const ULP: f64 = f64::EPSILON;
/// `f32` unit roundoff.
const U: f64 = 1.0 / 16_777_216.0;
/// Half the smallest `f32` subnormal.
const TINY: f64 = 1.401_298_464_324_817e-45;
/// Beyond this an `f32` pass may overflow.
const HUGE: f64 = 1e37;

/// `c + g . e + [-r, r]` for `e` in `[-1, 1]^4`.
#[derive(Clone, Copy, Debug, Default)]
struct Aff {
    c: f64,
    g: [f64; 4],
    r: f64,
}

impl Aff {
    /// Outward bounds.
    fn bounds(&self) -> [f64; 2] {
        let s = sum5_up(self.r + self.g.iter().map(|v| v.abs()).sum::<f64>());
        [down(self.c - s), up(self.c + s)]
    }

    /// Outward bounds over the part of the box where `cut` holds.
    fn bounds_within(&self, cut: Option<&Cut>) -> [f64; 2] {
        let Some(cut) = cut else { return self.bounds() };
        let high = cut.most(&self.g);
        let low = cut.most(&self.g.map(|v| -v));
        [down(down(self.c - low) - self.r), up(up(self.c + high) + self.r)]
    }

    /// `|c| + sum |g|`, rounded up.
    fn size(&self) -> f64 {
        sum5_up(self.c.abs() + self.g.iter().map(|v| v.abs()).sum::<f64>())
    }

    /// The rounding this form's `f64` centre and coefficients may carry, one ulp each.
    fn own_error(&self) -> f64 {
        up(self.size() * ULP)
    }

    /// `self` with its rounding added to the remainder.
    fn settled(mut self) -> Aff {
        self.r = up(self.r + self.own_error());
        self
    }
}

/// An upper bound of the real sum of five nonnegative `f64` values from `sum`, their sum in
/// plain `f64` (any order): that is within `gamma(4) s` of the real sum `s` (Higham, section
/// 4.2), so `s <= sum (1 + 5 u)`, `u = ULP / 2`; the product with `1 + 8 u` is rounded up.
/// Additions are exact where they underflow.
fn sum5_up(sum: f64) -> f64 {
    above(sum * (1.0 + 4.0 * ULP))
}

/// The `f64` after `|x|`: at least `x`, and `x.next_up()` for `x >= 0` (the quantities it
/// rounds are nonnegative); without `next_up`'s branches. NaN and infinity give NaN, which
/// every later test reads as "cannot exclude".
fn above(x: f64) -> f64 {
    f64::from_bits(x.abs().to_bits() + 1)
}

/// The states of a relative span: `lo <= a . e <= hi`, where `a . e` is the variable part of
/// the paddle input and `[lo, hi]` the span's positions less its centre.
#[derive(Clone, Copy, Debug)]
struct Cut {
    a: [f64; 4],
    lo: f64,
    hi: f64,
}

impl Cut {
    /// Where the paddle input `p`'s positions lie in `hull`, unless that cuts nothing.
    fn of(p: &Aff, hull: [f32; 2]) -> Option<Cut> {
        let [a, b] = p.bounds();
        let [lo, hi] = hull.map(f64::from);
        (a < lo || b > hi).then(|| Cut {
            a: p.g,
            lo: down(down(lo - p.c) - p.r),
            hi: up(up(hi - p.c) + p.r),
        })
    }

    /// An upper bound of `g . e` over the box where the cut holds: for any real `t`,
    /// `g . e = (g - t a) . e + t (a . e) <= sum |g - t a| + t hi` (`t lo` for `t < 0`). Tried at
    /// `t = 0` and where a term vanishes.
    fn most(&self, g: &[f64; 4]) -> f64 {
        let at = |t: f64| {
            let base = if t >= 0.0 { up(t * self.hi) } else { up(t * self.lo) };
            // With m = fl(t a_i) and d = fl(g_i - m), |g_i - t a_i| <= |d| + u (|m| + |d|). The
            // plain sums `d_sum` of |d| and `both` of |m| + |d| (4 and 8 nonnegative terms) are
            // within gamma(3) and gamma(7) of the real ones, so those are at most
            // d_sum (1 + 4 u) and both (1 + 8 u), and the real bound at most
            // d_sum (1 + 4 u) + both 2 u; `u = ULP / 2`.
            let (mut d_sum, mut both) = (0.0, 0.0);
            for (&gi, &ai) in g.iter().zip(&self.a) {
                let m = t * ai;
                let d = (gi - m).abs();
                d_sum += d;
                both += m.abs() + d;
            }
            up(base + above(above(d_sum * (1.0 + 2.0 * ULP)) + above(both * ULP)))
        };
        // The multiplier is chosen in plain arithmetic (any one gives a bound); only the chosen
        // one's bound is rounded.
        let estimate = |t: f64| {
            let base = if t >= 0.0 { t * self.hi } else { t * self.lo };
            g.iter().zip(&self.a).fold(base, |total, (&gi, &ai)| total + (gi - t * ai).abs())
        };
        let (mut best, mut least) = (0.0, estimate(0.0));
        for (&gi, &ai) in g.iter().zip(&self.a) {
            let t = gi / ai;
            if ai != 0.0 && t.is_finite() {
                let e = estimate(t);
                if e < least {
                    (best, least) = (t, e);
                }
            }
        }
        at(best)
    }
}

/// `sign (x0 + k vx) + shift` over the box, serve `vx` in `vx`.
fn path(serves: &ServeBox, vx: [f64; 2], sign: f64, shift: f64, k: f64) -> Aff {
    let (a, b) = (f64::from(serves.lo[0]), f64::from(serves.hi[0]));
    let (xc, xr) = ((a + b) * 0.5, up((b - a) * 0.5));
    let (vc, vr) = ((vx[0] + vx[1]) * 0.5, up((vx[1] - vx[0]) * 0.5));
    // The centres may be off by an ulp each; the radii are rounded up.
    let slack = up((xc.abs() + k * vc.abs()) * 4.0 * ULP);
    Aff { c: sign * (xc + k * vc) + shift, g: [sign * xr, sign * up(k * vr), 0.0, 0.0], r: slack }
        .settled()
}

fn serve_vx(ball: &Ball) -> [f64; 2] {
    let [a, b] = ball.v.map(f64::from);
    if ball.sign > 0.0 {
        [a, b]
    } else {
        [-b, -a]
    }
}

/// A paddle span: positions, or offsets from the landing map.
#[derive(Clone, Copy, Debug)]
struct Span {
    relative: bool,
    lo: f64,
    hi: f64,
    /// The positions' hull, kept for relative spans too.
    p: [f32; 2],
}

impl Span {
    fn at(lo: f32, hi: f32) -> Span {
        Span { relative: false, lo: f64::from(lo), hi: f64::from(hi), p: [lo, hi] }
    }
}

/// The network's bound over affine inputs, where `cut` holds (it bounds the first layer and
/// the logit differences; deeper layers bound over the box).
fn actions(net: &IntervalNet, inputs: &[Aff; 5], cut: Option<&Cut>) -> ActionSet {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
    }
    SCRATCH.with(|scratch| pass(net, inputs, cut, &mut scratch.borrow_mut()))
}

/// Reusable buffers of one network pass.
#[derive(Default)]
struct Scratch {
    layer: Forms,
    next: Forms,
    sums: Sums,
}

fn pass(
    net: &IntervalNet,
    inputs: &[Aff; 5],
    cut: Option<&Cut>,
    scratch: &mut Scratch,
) -> ActionSet {
    let Scratch { layer, next, sums } = scratch;
    layer.clear();
    for (d, v) in inputs.iter().enumerate() {
        let [lo, hi] = v.bounds();
        if !(lo.abs() < HUGE && hi.abs() < HUGE) {
            return ActionSet::ALL;
        }
        let (o, s) = (f64::from(net.offset[d]), f64::from(net.scale[d]));
        let far = (lo - o).abs().max((hi - o).abs());
        // fl(fl(v - o) * s): two roundings of at most u each.
        let rounding = up(up(up(far * s.abs()) * up(2.0 * U + U * U)) + 2.0 * TINY);
        let n =
            Aff { c: (v.c - o) * s, g: v.g.map(|g| g * s), r: up(up(v.r * s.abs()) + rounding) };
        let n =
            Aff { r: up(n.r + up(up(v.c.abs() + o.abs()) * s.abs() * 2.0 * ULP)), ..n }.settled();
        let [a, b] = n.bounds();
        layer.push(n, a.abs().max(b.abs()));
    }
    let (hidden, [output]) = net.columns.split_at(net.columns.len() - 1) else {
        return ActionSet::ALL;
    };
    for (depth, columns) in hidden.iter().enumerate() {
        let cut = if depth == 0 { cut } else { None };
        layer_sums(columns, layer, sums);
        next.clear();
        for j in 0..columns.outputs {
            let Some(z) = sums.neuron(columns, j) else {
                return ActionSet::ALL;
            };
            let [l, u] = z.within(cut);
            if l >= 0.0 {
                next.push(z.form, u);
            } else if u <= 0.0 {
                next.push(Aff::default(), 0.0);
            } else {
                // relu(z) lies between lambda z and lambda (z - l) for u / (u - l) <= lambda <= 1.
                let lambda = up(u / down(u - l)).min(1.0);
                let lift = up(-l * lambda * 0.5);
                let relaxed = Aff {
                    c: lambda * z.form.c + lift,
                    g: z.g.map(|g| lambda * g),
                    r: up(up(lambda * z.r) + lift),
                };
                let relaxed = Aff { r: up(relaxed.r + up(lift * 2.0 * ULP)), ..relaxed }.settled();
                next.push(relaxed, u);
            }
        }
        std::mem::swap(layer, next);
    }
    layer_sums(output, layer, sums);
    let mut logit_error = [0.0; 8];
    if output.outputs > logit_error.len() {
        return ActionSet::ALL;
    }
    for (j, error) in logit_error.iter_mut().enumerate().take(output.outputs) {
        match sums.neuron(output, j) {
            Some(z) => *error = z.rounding,
            None => return ActionSet::ALL,
        }
    }
    layer_sums(&net.difference_columns, layer, sums);
    let mut possible = ActionSet::ALL;
    for (pair, &(a, other, _, _)) in net.differences.iter().enumerate() {
        let Some(z) = sums.neuron(&net.difference_columns, pair) else {
            return ActionSet::ALL;
        };
        // The form of `other - a` is this one negated, exactly, with the same remainder and
        // rounding: its upper bound is this one's lower bound negated.
        let [lower, upper] = z.within(cut);
        // The difference of the computed logits: the real one plus both logits' rounding
        // (the form's own rounding term is that of a single dot product, so it is removed).
        let above = |bound: f64, first: usize, second: usize| {
            up(up(up(bound - z.rounding) + logit_error[first]) + logit_error[second])
        };
        // `a` below `other` loses ties to it only where it is strictly smaller; `other` loses
        // ties to `a`.
        if above(upper, a, other) < 0.0 {
            possible.0 &= !(1 << a);
        }
        if above(-lower, other, a) <= 0.0 {
            possible.0 &= !(1 << other);
        }
    }
    possible
}

/// Outputs summed together, in registers.
const LANES: usize = 8;

/// A layer with its weights transposed, `(inputs, outputs)` row-major, beside their
/// magnitudes: the sums run over the outputs innermost, contiguous, so they vectorise.
pub(super) struct Columns {
    inputs: usize,
    outputs: usize,
    wt: Vec<f64>,
    abs_wt: Vec<f64>,
    b: Vec<f64>,
    /// `outputs` rounded up to whole blocks of [`LANES`]; the padding's weights are zero.
    stride: usize,
    /// Terms of each dot product, the bias included.
    count: f64,
    /// At most two `f64` ulps per term of the magnitudes summed.
    f64_factor: f64,
    /// `gamma(count)` of `f32`.
    gamma: f64,
    /// A sum of `count` nonnegative products computed in `f64` (round to nearest, any order)
    /// is within `gamma(count) < count ULP` of the real sum relatively (Higham, *Accuracy and
    /// Stability of Numerical Algorithms*, 2nd ed., section 3.1), plus at most the smallest
    /// subnormal per product for underflow: `sum * widen + underflow`, rounded up, bounds it.
    widen: f64,
    underflow: f64,
}

impl Columns {
    /// From weights `w`, `(outputs, inputs)` row-major, and biases `b`.
    pub(super) fn of(w: &[f64], b: &[f64], inputs: usize) -> Columns {
        let outputs = b.len();
        let count = (inputs + 1) as f64;
        let stride = outputs.div_ceil(LANES) * LANES;
        let mut wt = vec![0.0; inputs * stride];
        for j in 0..outputs {
            for k in 0..inputs {
                wt[k * stride + j] = w[j * inputs + k];
            }
        }
        let mut b = b.to_vec();
        b.resize(stride, 0.0);
        let abs_wt = wt.iter().map(|v| v.abs()).collect();
        Columns {
            inputs,
            outputs,
            wt,
            abs_wt,
            b,
            stride,
            count,
            f64_factor: up(2.0 * count * ULP),
            gamma: up(up(count * U) / down(1.0 - up(count * U))),
            widen: up(1.0 + 2.0 * count * ULP),
            underflow: count * f64::from_bits(1),
        }
    }
}

/// A neuron's pre-activation as the `f32` pass computes it, and the `f32` rounding included.
struct Neuron {
    form: Aff,
    rounding: f64,
    /// The form's outward bounds.
    bounds: [f64; 2],
}

impl Neuron {
    /// Its bounds where `cut` holds.
    fn within(&self, cut: Option<&Cut>) -> [f64; 2] {
        if cut.is_some() {
            self.form.bounds_within(cut)
        } else {
            self.bounds
        }
    }
}

impl std::ops::Deref for Neuron {
    type Target = Aff;
    fn deref(&self) -> &Aff {
        &self.form
    }
}

/// A layer's values: their forms, one array per part, the largest magnitude of each, and each
/// form's size ([`Aff::size`]).
#[derive(Default)]
struct Forms {
    c: Vec<f64>,
    g: [Vec<f64>; 4],
    r: Vec<f64>,
    mags: Vec<f64>,
    sizes: Vec<f64>,
}

impl Forms {
    fn clear(&mut self) {
        for v in [&mut self.c, &mut self.r, &mut self.mags, &mut self.sizes]
            .into_iter()
            .chain(self.g.iter_mut())
        {
            v.clear();
        }
    }

    fn push(&mut self, form: Aff, mag: f64) {
        self.c.push(form.c);
        for (v, g) in self.g.iter_mut().zip(form.g) {
            v.push(g);
        }
        self.r.push(form.r);
        self.mags.push(mag);
        self.sizes.push(form.size());
    }
}

/// Per output of a layer, over its inputs: the form `b + w . h` (centre and coefficients summed
/// in plain `f64`), and the sums of nonnegative products `|w| . r`, `|b| + |w| . mag` and
/// `|b| + |w| . size`.
#[derive(Default)]
struct Sums {
    c: Vec<f64>,
    g: [Vec<f64>; 4],
    r: Vec<f64>,
    mag: Vec<f64>,
    terms: Vec<f64>,
}

/// Wider vectors where the machine has them: the same operations in the same order (no fused
/// multiply-add), so the same values.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn layer_sums(layer: &Columns, h: &Forms, out: &mut Sums) {
    let stride = layer.stride;
    for v in out.g.iter_mut().chain([&mut out.c, &mut out.r, &mut out.mag, &mut out.terms]) {
        v.clear();
        v.resize(stride, 0.0);
    }
    let inputs = layer.inputs.min(h.c.len());
    // Each block of outputs is summed in registers over all inputs, in input order.
    for block in (0..stride).step_by(LANES) {
        let lanes = block..block + LANES;
        let mut c: [f64; LANES] = std::array::from_fn(|l| layer.b[block + l]);
        let mut mag: [f64; LANES] = std::array::from_fn(|l| layer.b[block + l].abs());
        let mut terms = mag;
        let (mut g, mut r) = ([[0.0; LANES]; 4], [0.0; LANES]);
        for k in 0..inputs {
            let at = k * stride + block;
            let w: &[f64; LANES] = layer.wt[at..at + LANES].try_into().expect("a block of lanes");
            let a: &[f64; LANES] =
                layer.abs_wt[at..at + LANES].try_into().expect("a block of lanes");
            let (hc, hr, hm, hs) = (h.c[k], h.r[k], h.mags[k], h.sizes[k]);
            let hg: [f64; 4] = std::array::from_fn(|v| h.g[v][k]);
            for l in 0..LANES {
                c[l] += w[l] * hc;
                for (gv, &x) in g.iter_mut().zip(&hg) {
                    gv[l] += w[l] * x;
                }
                r[l] += a[l] * hr;
                mag[l] += a[l] * hm;
                terms[l] += a[l] * hs;
            }
        }
        out.c[lanes.clone()].copy_from_slice(&c);
        for (into, gv) in out.g.iter_mut().zip(&g) {
            into[lanes.clone()].copy_from_slice(gv);
        }
        out.r[lanes.clone()].copy_from_slice(&r);
        out.mag[lanes.clone()].copy_from_slice(&mag);
        out.terms[lanes].copy_from_slice(&terms);
    }
}

impl Sums {
    /// Output `j`'s form, of the sums of `layer`, with every rounding in its remainder, unless
    /// it may overflow.
    fn neuron(&self, layer: &Columns, j: usize) -> Option<Neuron> {
        // Every quantity here is nonnegative.
        let widened = |sum: f64| above(above(sum * layer.widen) + layer.underflow);
        let (r, mag, terms) = (widened(self.r[j]), widened(self.mag[j]), widened(self.terms[j]));
        // f64 rounding of the form's own sums: at most two ulps per term of the magnitudes summed.
        let f64_error = above(layer.f64_factor * terms);
        let rounding = above(above(layer.gamma * mag) + layer.count * TINY);
        let z = Aff {
            c: self.c[j],
            g: std::array::from_fn(|v| self.g[v][j]),
            r: above(above(r + f64_error) + rounding),
        };
        let bounds = z.bounds();
        (bounds[0].abs() < HUGE && bounds[1].abs() < HUGE).then_some(Neuron {
            form: z,
            rounding,
            bounds,
        })
    }
}

/// Re-proves one box certified by the relational method.
pub(super) fn reprove(
    config: &PongConfig,
    resolution: f32,
    serves: &ServeBox,
    net: Option<&IntervalNet>,
    evidence: &[ActionSet],
    anchor: [f32; 2],
) -> Result<(), String> {
    let track = track(config, serves, evidence)?;
    let k_land = track.landing_tick;
    let (w, vmax, h) =
        (f64::from(config.width), f64::from(config.ball_speed_x_max), f64::from(config.height));
    let speed = f64::from(config.paddle_speed);
    if !(anchor[0] == 1.0 || anchor[0] == -1.0) || !anchor[1].is_finite() {
        return Err(format!("its landing map {anchor:?} is not a reflection"));
    }
    let (a_sign, a_shift) = (f64::from(anchor[0]), f64::from(anchor[1]));
    let box_vx = [f64::from(serves.lo[1]), f64::from(serves.hi[1])];
    let anchor_at = |vx: [f64; 2]| path(serves, vx, a_sign, a_shift, k_land as f64);
    let a_range = anchor_at(box_vx).bounds();
    let ball_error = |k: usize| up(up(k as f64 * U) * up(w + vmax) * (1.0 + 1e-9));
    let landing_x = {
        let xs: Vec<f32> = track.balls[k_land].iter().flat_map(|b| b.x).collect();
        [
            xs.iter().copied().fold(f32::INFINITY, f32::min),
            xs.iter().copied().fold(f32::NEG_INFINITY, f32::max),
        ]
    };
    let hull = |s: &Span| -> [f32; 2] {
        if !s.relative {
            return s.p;
        }
        let a = down(a_range[0] + s.lo);
        let b = up(a_range[1] + s.hi);
        let (mut a32, mut b32) = (a as f32, b as f32);
        if f64::from(a32) > a {
            a32 = a32.next_down();
        }
        if f64::from(b32) < b {
            b32 = b32.next_up();
        }
        let (a32, b32) = (a32.max(s.p[0]), b32.min(s.p[1]));
        if a32 <= b32 {
            [a32, b32]
        } else {
            s.p
        }
    };
    let relative = |s: Span| -> Span {
        if s.relative {
            return s;
        }
        Span { relative: true, lo: down(s.lo - a_range[1]), hi: up(s.hi - a_range[0]), p: s.p }
    };
    let inputs = |k: usize, ball: &Ball, s: &Span| -> [Aff; 5] {
        let vx = serve_vx(ball);
        let sign = f64::from(ball.sign);
        let mut x = path(serves, vx, sign, f64::from(ball.shift), k as f64);
        x.r = up(x.r + ball_error(k));
        let (yl, yh) = (f64::from(serves.lo[2]), f64::from(serves.hi[2]));
        let (yc, yr) = ((yl + yh) * 0.5, up((yh - yl) * 0.5));
        let kf = k as f64;
        let y = Aff {
            c: h + kf * yc,
            g: [0.0, 0.0, up(kf * yr), 0.0],
            r: up(up(kf * U) * h * (1.0 + 1e-9)),
        }
        .settled();
        let (vc, vr) = ((vx[0] + vx[1]) * 0.5, up((vx[1] - vx[0]) * 0.5));
        let bvx = Aff { c: sign * vc, g: [0.0, sign * vr, 0.0, 0.0], r: 0.0 }.settled();
        let bvy = Aff { c: yc, g: [0.0, 0.0, yr, 0.0], r: 0.0 }.settled();
        let (dc, dr) = ((s.lo + s.hi) * 0.5, up((s.hi - s.lo) * 0.5));
        let p = if s.relative {
            let mut a = anchor_at(vx);
            a.c += dc;
            a.g[3] = dr;
            a.settled()
        } else {
            Aff { c: dc, g: [0.0, 0.0, 0.0, dr], r: 0.0 }.settled()
        };
        [x, y, bvx, bvy, p]
    };
    // The range of x - p on landing for a relative span, over one landing ball box, and over
    // all of them.
    let ball_gap = |ball: &Ball, s: &Span| -> [f64; 2] {
        let vx = serve_vx(ball);
        let x = path(serves, vx, f64::from(ball.sign), f64::from(ball.shift), k_land as f64);
        let a = anchor_at(vx);
        let gap =
            Aff { c: x.c - a.c, g: std::array::from_fn(|v| x.g[v] - a.g[v]), r: up(x.r + a.r) }
                .settled();
        let [g_lo, g_hi] = gap.bounds();
        let e = ball_error(k_land);
        [down(down(g_lo - s.hi) - e), up(up(g_hi - s.lo) + e)]
    };
    let landing_gap = |s: &Span| -> [f64; 2] {
        track.balls[k_land].iter().fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], ball| {
            let [a, b] = ball_gap(ball, s);
            [lo.min(a), hi.max(b)]
        })
    };
    // The network is bounded once per reflection map of each tick (the prover's rule).
    let joined: Vec<Vec<Ball>> = track.balls.iter().map(|balls| join_by_map(balls)).collect();
    let step_error = up(U * up(w + speed) * (1.0 + 1e-9));
    let reach = 2.0 * speed;
    let start = Span::at(serves.lo[3], serves.hi[3]);
    // Offsets, from the start and for spans inside the range after every tick, when the
    // landing points spread wider than the resolution (the prover's rule, on the box's corners).
    let spread = (f64::from(serves.hi[0]) - f64::from(serves.lo[0]))
        + k_land as f64 * (f64::from(serves.hi[1]) - f64::from(serves.lo[1]));
    let offsets = spread > f64::from(resolution);
    let mut spans = vec![if offsets { relative(start) } else { start }];
    let oracle_cuts = oracle_switches(config, k_land);
    let switches: &[f64] = if net.is_none() { &oracle_cuts } else { &[] };
    for (k, recorded) in evidence.iter().enumerate() {
        let mut next: Vec<Span> = Vec::new();
        // The actions on a part, and the end of the range where the oracle stands still.
        let bound = |part: &Span| -> (ActionSet, Vec<[f32; 2]>) {
            match net {
                Some(net) => {
                    let possible = joined[k].iter().fold(ActionSet::EMPTY, |acc, b| {
                        let inputs = inputs(k, b, part);
                        let cut =
                            if part.relative { Cut::of(&inputs[4], hull(part)) } else { None };
                        acc.union(actions(net, &inputs, cut.as_ref()))
                    });
                    (possible, Vec::new())
                }
                None => {
                    // x - p from the positions and the landing hull; for a relative span also
                    // from the offsets; both hold.
                    let p = hull(part);
                    let mut gap = [
                        f64::from(landing_x[0]) - f64::from(p[1]),
                        f64::from(landing_x[1]) - f64::from(p[0]),
                    ];
                    if part.relative {
                        let [g_lo, g_hi] = landing_gap(part);
                        gap = [gap[0].max(g_lo), gap[1].min(g_hi)];
                    }
                    oracle_relative(config, gap, p, landing_x)
                }
            }
        };
        for &whole in &spans {
            // Each part with its bound and how many cuts in a row narrowed no half's actions
            // (the prover's rule: after STALLED_CUTS such cuts a part is not halved again).
            let (possible, held) = bound(&whole);
            let mut parts = vec![(whole, possible, held, 0)];
            while let Some((part, possible, held, stalls)) = parts.pop() {
                let inner = part.lo >= whole.lo + reach && part.hi <= whole.hi - reach;
                if possible.len() > 1
                    && part.hi - part.lo > f64::from(resolution)
                    && !inner
                    && stalls < STALLED_CUTS
                {
                    let halves = if part.relative {
                        // The oracle's spans are cut at its switching offsets (the prover's
                        // rule), other spans halved.
                        let mid = 0.5 * (part.lo + part.hi);
                        let m = switches
                            .iter()
                            .copied()
                            .filter(|&v| part.lo < v && v < part.hi)
                            .min_by(|a, b| (a - mid).abs().total_cmp(&(b - mid).abs()))
                            .unwrap_or(mid);
                        (part.lo < m && m < part.hi)
                            .then_some((Span { hi: m, ..part }, Span { lo: m, ..part }))
                    } else {
                        let [a, b] = part.p;
                        let m = a + (b - a) * 0.5;
                        (a < m && m < b).then_some((Span::at(a, m), Span::at(m, b)))
                    };
                    if let Some((low, high)) = halves {
                        let (in_low, in_high) = (bound(&low), bound(&high));
                        let narrowed = in_low.0 != possible || in_high.0 != possible;
                        let stalls = if narrowed { 0 } else { stalls + 1 };
                        parts.push((high, in_high.0, in_high.1, stalls));
                        parts.push((low, in_low.0, in_low.1, stalls));
                        continue;
                    }
                }
                let chosen = if held.is_empty() { possible } else { possible.with(Action::Stay) };
                if !chosen.is_subset(*recorded) {
                    return Err(format!(
                        "on tick {k} the controller may choose {:?}, the evidence allows only {:?}",
                        chosen.iter().collect::<Vec<_>>(),
                        recorded.iter().collect::<Vec<_>>()
                    ));
                }
                for a in possible.iter() {
                    move_span(config, &part, hull(&part), a, a_range, step_error, &mut next);
                }
                next.extend(held.iter().map(|&[a, b]| Span::at(a, b)));
            }
        }
        if offsets {
            next = next.into_iter().map(relative).collect();
        }
        spans = merge(next);
        if spans.len() > MAX_INTERVALS {
            return Err(format!(
                "on tick {k} the paddle may be in more than {MAX_INTERVALS} places"
            ));
        }
    }
    let half = f64::from(config.catch_half_width());
    for ball in &track.balls[k_land] {
        for s in &spans {
            if s.relative {
                let [g_lo, g_hi] = ball_gap(ball, s);
                if g_lo >= -half && g_hi <= half {
                    continue;
                }
            }
            let p = hull(s);
            if !meets(config, ball.x, p) {
                return Err(format!(
                    "on landing the ball may be in {:?} and the paddle in {p:?}",
                    ball.x
                ));
            }
        }
    }
    Ok(())
}

/// The balls of one tick with the same reflection map as one, over the hull of their positions
/// and velocities: its inputs hold those of every serve of each.
fn join_by_map(balls: &[Ball]) -> Vec<Ball> {
    let mut joined: Vec<Ball> = Vec::new();
    for b in balls {
        if let Some(j) = joined.iter_mut().find(|j| j.sign == b.sign && j.shift == b.shift) {
            j.x = [j.x[0].min(b.x[0]), j.x[1].max(b.x[1])];
            j.v = [j.v[0].min(b.v[0]), j.v[1].max(b.v[1])];
        } else {
            joined.push(*b);
        }
    }
    joined
}

/// The oracle's actions when `x - p` on landing lies in `gap`, the paddle in `p` and the
/// landing point `x` in `x`: it picks the nearest of `clamp(p)`, `clamp(p - speed)`,
/// `clamp(p + speed)` to `t = clamp(x)`, Stay then Left then Right on ties. With `d = p - t`
/// the three distances are `|d|`, `|d - s|`, `|d + s|`, each computed within two `f32`
/// roundings `e`:
/// * `d` is the median of `p - hi`, `p - x` and `p - lo`;
/// * Left never lands nearer than Stay where `d <= 0` (its position is `<= p`, and `fl` is
///   monotone), and unclamped beats it only where `d > s/2 - e`; Right mirrors it;
/// * Stay loses for sure where `|d| > s/2 + e` to the move toward `t` (a clamped move ends
///   between `p` and where the unclamped one would, on the same side of `t`);
/// * with every `x` at or beyond an end, `t` is that end: positions short of it move toward
///   it (distance `0` ties only with `0`), and only the end itself stands still. That position
///   comes back apart from the actions.
fn oracle_relative(
    config: &PongConfig,
    gap: [f64; 2],
    p: [f32; 2],
    x: [f32; 2],
) -> (ActionSet, Vec<[f32; 2]>) {
    let (lo, hi) = config.paddle_range();
    let mut out = ActionSet::EMPTY;
    let mut held = Vec::new();
    if x[0] >= hi || x[1] <= lo {
        let (end, toward, short) =
            if x[0] >= hi { (hi, Action::Right, p[0] < hi) } else { (lo, Action::Left, p[1] > lo) };
        if short {
            out = out.with(toward);
        }
        if p[0] <= end && end <= p[1] {
            held.push([end, end]);
        }
        return (out, held);
    }
    let s = f64::from(config.paddle_speed);
    let e = up(up(up(2.0 * f64::from(config.width)) + s) * U * (1.0 + 1e-9));
    let speed = config.paddle_speed;
    let (left_clamps, right_clamps) = (p[0] - speed < lo, p[1] + speed > hi);
    let median = |a: f64, b: f64, c: f64| a.max(b.min(c));
    let (p_lo, p_hi) = (f64::from(p[0]), f64::from(p[1]));
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    // f32 differences are exact in f64.
    let d_lo = median(p_lo - hi, -gap[1], p_lo - lo);
    let d_hi = median(p_hi - hi, -gap[0], p_hi - lo);
    // Thresholds rounded to let more actions through.
    let (inner, outer) = (down(s * 0.5 - e), up(s * 0.5 + e));
    if d_lo <= outer && d_hi >= -outer {
        out = out.with(Action::Stay);
    }
    if d_hi > 0.0 && (left_clamps || d_hi > inner) {
        out = out.with(Action::Left);
    }
    if d_lo < 0.0 && (right_clamps || d_lo < -inner) {
        out = out.with(Action::Right);
    }
    (out, held)
}

/// The spans after `action` from `span` (whose positions lie in `hull`): absolute ones move
/// exactly; relative ones by the step with its rounding, cut to the offsets the moved positions
/// allow, joined by the paddles at the end of the range where the clamp may act.
fn move_span(
    config: &PongConfig,
    span: &Span,
    hull: [f32; 2],
    action: Action,
    a_range: [f64; 2],
    step_error: f64,
    out: &mut Vec<Span>,
) {
    let (lo, hi) = config.paddle_range();
    let step32 = action.direction() * config.paddle_speed;
    let moved = [(hull[0] + step32).clamp(lo, hi), (hull[1] + step32).clamp(lo, hi)];
    if !span.relative {
        out.push(Span::at(moved[0], moved[1]));
        return;
    }
    let step = f64::from(step32);
    if step == 0.0 {
        out.push(*span);
        return;
    }
    let next = Span {
        relative: true,
        lo: down(down(span.lo + step) - step_error).max(down(f64::from(moved[0]) - a_range[1])),
        hi: up(up(span.hi + step) + step_error).min(up(f64::from(moved[1]) - a_range[0])),
        p: moved,
    };
    let (first, last) = (hull[0] + step32, hull[1] + step32);
    // A paddle at the end it moves toward stays there; paddles the clamp stops there end with
    // offsets `end - A(s)`, between their old ones and the moved ones.
    let (end, held, some, all) = if step > 0.0 {
        (hi, hull[0] >= hi, last > hi, first >= hi)
    } else {
        (lo, hull[1] <= lo, first < lo, last <= lo)
    };
    if held {
        out.push(*span);
        return;
    }
    if some {
        let (a, b) = if step > 0.0 {
            (span.lo, up(up(span.hi + step) + step_error))
        } else {
            (down(down(span.lo + step) - step_error), span.hi)
        };
        let at = f64::from(end);
        let clamped = Span {
            relative: true,
            lo: a.max(down(at - a_range[1])),
            hi: b.min(up(at - a_range[0])),
            p: [end, end],
        };
        if clamped.lo <= clamped.hi {
            out.push(clamped);
        }
        if all {
            return;
        }
    }
    if next.lo <= next.hi {
        out.push(next);
    }
}

/// Sorted, with overlapping spans of a kind merged (absolute ones also when no `f32` lies
/// between them).
fn merge(mut spans: Vec<Span>) -> Vec<Span> {
    spans.sort_by(|a, b| {
        a.relative.cmp(&b.relative).then(a.lo.total_cmp(&b.lo)).then(a.hi.total_cmp(&b.hi))
    });
    let mut out: Vec<Span> = Vec::with_capacity(spans.len());
    for s in spans {
        match out.last_mut() {
            Some(q)
                if q.relative == s.relative
                    && s.lo
                        <= if s.relative { q.hi } else { f64::from((q.hi as f32).next_up()) } =>
            {
                q.hi = q.hi.max(s.hi);
                q.p = [q.p[0].min(s.p[0]), q.p[1].max(s.p[1])];
            }
            _ => out.push(s),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{ForwardScratch, Policy};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Raw observations as random affine forms; their remainders cover `f32` rounding.
    fn random_inputs(rng: &mut ChaCha8Rng) -> [Aff; 5] {
        let size = 10f64.powi(-rng.random_range(1..4));
        let centre =
            [rng.random(), rng.random(), rng.random_range(-0.03..0.03), -0.015, rng.random()];
        std::array::from_fn(|d| {
            let scale = if d == 2 || d == 3 { 0.01 } else { 1.0 };
            Aff {
                c: centre[d],
                g: std::array::from_fn(|_| rng.random_range(-0.5..0.5) * size * scale),
                r: 1e-7 + rng.random::<f64>() * size * scale * 0.1,
            }
        })
    }

    /// Every action the `f32` network takes at a point of affine inputs is allowed by the
    /// checker's bound over the box, and, where a cut on the paddle input holds, by its bound
    /// under the cut; the cut never allows more than the box.
    #[test]
    fn every_action_the_network_takes_is_allowed_over_the_box_and_under_a_cut() {
        let config = PongConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut forward = ForwardScratch::default();
        let (mut decided, mut narrower, mut inside) = (0, 0, 0);
        for seed in 0..4 {
            let policy = Policy::new_random(&config, &[32, 32], seed).unwrap();
            let net = IntervalNet::new(&policy);
            for _ in 0..80 {
                let inputs = random_inputs(&mut rng);
                let whole = actions(&net, &inputs, None);
                decided += usize::from(whole.len() == 1);
                // The paddle input's variable part confined to the middle half of its range.
                let p = &inputs[4];
                let quarter = p.g.iter().map(|v| v.abs()).sum::<f64>() * 0.25;
                let cut = Cut { a: p.g, lo: -quarter, hi: quarter };
                let within = actions(&net, &inputs, Some(&cut));
                assert!(within.is_subset(whole), "{within:?} not within {whole:?}");
                narrower += usize::from(within.len() < whole.len());
                for _ in 0..200 {
                    let e: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                    let point: [f32; 5] = std::array::from_fn(|d| {
                        let f = &inputs[d];
                        let noise = rng.random_range(-1.0..=1.0) * (f.r - 1e-7);
                        (f.c + (0..4).map(|v| f.g[v] * e[v]).sum::<f64>() + noise) as f32
                    });
                    let a = policy.act(&point, &mut forward);
                    assert!(whole.contains(a), "{a:?} at {point:?} not in {whole:?}");
                    let ae: f64 = (0..4).map(|v| cut.a[v] * e[v]).sum();
                    if cut.lo < ae && ae < cut.hi {
                        inside += 1;
                        assert!(within.contains(a), "{a:?} at {point:?} not in {within:?}");
                    }
                }
            }
        }
        assert!(decided > 0 && narrower > 0 && inside > 0, "{decided} {narrower} {inside}");
    }

    /// The bound of `g . e` under a cut holds at every point of the cut box and is never above
    /// the box's own bound by more than rounding.
    #[test]
    fn the_bound_under_a_cut_holds_on_the_cut_box() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let mut tighter = 0;
        for _ in 0..2_000 {
            let g: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let a: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let reach: f64 = a.iter().map(|v| v.abs()).sum();
            let lo = rng.random_range(-reach..reach);
            let cut = Cut { a, lo, hi: rng.random_range(lo..=reach) };
            let bound = cut.most(&g);
            let whole: f64 = g.iter().map(|v| v.abs()).sum();
            assert!(bound <= whole * (1.0 + 1e-9) + 1e-12, "{bound} above the box's {whole}");
            tighter += usize::from(bound < whole - 1e-9);
            for _ in 0..200 {
                let e: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
                let ae: f64 = (0..4).map(|i| a[i] * e[i]).sum();
                if cut.lo <= ae && ae <= cut.hi {
                    let ge: f64 = (0..4).map(|i| g[i] * e[i]).sum();
                    assert!(ge <= bound + 1e-12, "{ge} at {e:?} above {bound}");
                }
            }
        }
        assert!(tighter > 100, "the cut tightens the bound ({tighter} cases)");
    }

    /// `above` is at least its argument, and the next float for nonnegative ones, zeros and
    /// subnormals included.
    #[test]
    fn above_is_an_upper_bound_and_the_next_float_of_nonnegatives() {
        let values = [0.0, -0.0, f64::from_bits(1), f64::MIN_POSITIVE, 1.0, 3.5e300, -2.0, -1e-310];
        for x in values {
            assert!(above(x) > x, "{x}");
            if x >= 0.0 {
                assert_eq!(above(x).to_bits(), x.abs().next_up().to_bits(), "{x}");
            }
        }
        assert!(above(f64::INFINITY).is_nan() && above(f64::NAN).is_nan());
    }

    /// The bound of a sum of five nonnegative values is at least their exact sum (computed in
    /// integers), over sums whose rounding is as bad as random magnitudes make it.
    #[test]
    fn the_bound_of_five_nonnegative_terms_is_at_least_their_exact_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for _ in 0..100_000 {
            let terms: [f64; 5] = std::array::from_fn(|_| {
                let mantissa = rng.random_range(1u64..1 << 53) as f64;
                mantissa * 2f64.powi(rng.random_range(-113..=-53))
            });
            // Each term is an integer multiple of 2^-113, so `term * 2^113` is exact.
            let exact: u128 = terms.iter().map(|t| (t * 2f64.powi(113)) as u128).sum();
            let bound = sum5_up(terms.iter().sum());
            assert!((bound * 2f64.powi(113)).floor() as u128 >= exact, "{terms:?}");
        }
    }
}
