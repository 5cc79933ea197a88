//! The batched forward pass: dense layers over blocks of four rows, compiled for the widest
//! fused multiply-add the CPU offers (AVX-512, AVX2, or plain code, picked at run time by
//! `multiversion`). The hidden layers' outputs of a row block stay in registers across the
//! whole inner product, so the pass is bound by FMA throughput rather than by memory.
//! Results agree with the single-input pass to rounding (fused multiply-adds, another order).

use multiversion::multiversion;
use multiversion::target::target_cfg_f;

/// `a * b + c`, fused where the selected target has FMA (elsewhere a fused multiply-add is a
/// slow library call).
#[inline(always)]
fn madd(fused: bool, a: f32, b: f32, c: f32) -> f32 {
    if fused {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// A layer's weights in both layouts: `w` is `(outputs, inputs)` row-major, `wt` its transpose.
#[derive(Clone, Copy)]
pub struct LayerWeights<'a> {
    /// `(outputs, inputs)`, row-major.
    pub w: &'a [f32],
    /// `(inputs, outputs)`, row-major.
    pub wt: &'a [f32],
    /// Length `outputs`.
    pub bias: &'a [f32],
}

/// `out[r] = bias + W input[r]` for every row; ReLU on the result when `relu`. Widths 32 and
/// 64 get register-blocked code; narrow layers (the logits) one vectorised dot product per
/// output.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
pub fn dense_rows(
    input: &[f32],
    inputs: usize,
    layer: LayerWeights<'_>,
    relu: bool,
    out: &mut [f32],
) {
    let fused = target_cfg_f!(target_feature = "fma");
    let (wt, bias) = (layer.wt, layer.bias);
    match bias.len() {
        32 => blocked::<32>(fused, input, inputs, wt, bias, relu, out),
        64 => blocked::<64>(fused, input, inputs, wt, bias, relu, out),
        n if n < NARROW && inputs <= MAX_PADDED_INPUTS => {
            // Narrow layers (the logits) run as NARROW wide, zero-padded: one vector register
            // per row, the same blocked loop, the padding lanes discarded.
            let mut padded = [0.0f32; MAX_PADDED_INPUTS * NARROW];
            for (k, w) in wt.chunks_exact(n).enumerate() {
                padded[k * NARROW..k * NARROW + n].copy_from_slice(w);
            }
            let mut padded_bias = [0.0f32; NARROW];
            padded_bias[..n].copy_from_slice(bias);
            let padded = &padded[..inputs * NARROW];
            blocked::<NARROW>(fused, input, inputs, padded, &padded_bias, relu, out)
        }
        _ => by_dot(fused, input, inputs, layer.w, bias, relu, out),
    }
}

/// Width narrow layers are padded to (one AVX2 register).
const NARROW: usize = 8;
/// Inputs of a narrow layer padded on the stack.
const MAX_PADDED_INPUTS: usize = 128;

fn rows_of(input: &[f32], inputs: usize) -> usize {
    (input.len() / inputs.max(1)).max(1)
}

/// Lanes of the partial sums of a dot product: one AVX-512 register.
const DOT_LANES: usize = 16;

/// `x · w`, with DOT_LANES partial sums (explicit, so the compiler may vectorise them).
#[inline(always)]
fn dot(fused: bool, x: &[f32], w: &[f32]) -> f32 {
    let mut partial = [0.0f32; DOT_LANES];
    let (xc, wc) = (x.chunks_exact(DOT_LANES), w.chunks_exact(DOT_LANES));
    let (xr, wr) = (xc.remainder(), wc.remainder());
    for (xs, ws) in xc.zip(wc) {
        for l in 0..DOT_LANES {
            partial[l] = madd(fused, xs[l], ws[l], partial[l]);
        }
    }
    let mut sum: f32 = partial.iter().sum();
    for (a, b) in xr.iter().zip(wr) {
        sum = madd(fused, *a, *b, sum);
    }
    sum
}

#[inline(always)]
fn blocked<const N: usize>(
    fused: bool,
    input: &[f32],
    inputs: usize,
    wt: &[f32],
    bias: &[f32],
    relu: bool,
    out: &mut [f32],
) {
    if fused {
        blocked_with::<N, true>(input, inputs, wt, bias, relu, out)
    } else {
        blocked_with::<N, false>(input, inputs, wt, bias, relu, out)
    }
}

#[inline(always)]
fn fma<const FUSED: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FUSED {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Writes the first `out.len()` (at most N) values of `row`, through ReLU when `relu`.
#[inline(always)]
fn finish<const N: usize>(row: &[f32; N], relu: bool, out: &mut [f32]) {
    if let Ok(out) = <&mut [f32; N]>::try_from(&mut *out) {
        // The full width: fixed length, so it vectorises.
        for j in 0..N {
            out[j] = if relu { row[j].max(0.0) } else { row[j] };
        }
        return;
    }
    for (o, &v) in out.iter_mut().zip(row) {
        *o = if relu { v.max(0.0) } else { v };
    }
}

/// One block of rows: named accumulators (arrays of arrays end up in memory, named arrays stay
/// in registers), each weight row loaded once for all rows of the block.
macro_rules! block_kernel {
    ($name:ident, $rows:literal, $($a:ident $x:ident $i:literal),+) => {
        #[inline(always)]
        fn $name<const N: usize, const FUSED: bool>(
            x: &[f32],
            inputs: usize,
            wt: &[f32],
            bias: &[f32; N],
            relu: bool,
            out: &mut [f32],
            width: usize,
        ) {
            $(let $x = &x[$i * inputs..($i + 1) * inputs];)+
            $(let mut $a = *bias;)+
            for (k, w) in wt.chunks_exact(N).enumerate() {
                let w: &[f32; N] = w.try_into().expect("weight row");
                $(let $x = $x[k];)+
                for j in 0..N {
                    $($a[j] = fma::<FUSED>($x, w[j], $a[j]);)+
                }
            }
            $(finish(&$a, relu, &mut out[$i * width..($i + 1) * width]);)+
        }
    };
}

block_kernel!(block8, 8, a0 x0 0, a1 x1 1, a2 x2 2, a3 x3 3, a4 x4 4, a5 x5 5, a6 x6 6, a7 x7 7);
block_kernel!(block4, 4, a0 x0 0, a1 x1 1, a2 x2 2, a3 x3 3);
block_kernel!(block1, 1, a0 x0 0);

#[inline(always)]
fn blocked_with<const N: usize, const FUSED: bool>(
    input: &[f32],
    inputs: usize,
    wt: &[f32],
    bias: &[f32],
    relu: bool,
    out: &mut [f32],
) {
    let bias: &[f32; N] = bias.try_into().expect("bias width");
    let wt = &wt[..inputs * N];
    let width = out.len() / rows_of(input, inputs);
    let rows = out.len() / width.max(1);
    // Rows per block: as many as keep every accumulator in a register (AVX-512 has 32).
    let block = if N <= 32 { 8 } else { 4 };
    let mut r = 0;
    while r + block <= rows {
        let x = &input[r * inputs..(r + block) * inputs];
        let o = &mut out[r * width..(r + block) * width];
        if block == 8 {
            block8::<N, FUSED>(x, inputs, wt, bias, relu, o, width);
        } else {
            block4::<N, FUSED>(x, inputs, wt, bias, relu, o, width);
        }
        r += block;
    }
    for r in r..rows {
        let x = &input[r * inputs..(r + 1) * inputs];
        block1::<N, FUSED>(x, inputs, wt, bias, relu, &mut out[r * width..(r + 1) * width], width);
    }
}

/// Any width: one dot product per output, `w` laid out `(outputs, inputs)`.
#[inline(always)]
fn by_dot(
    fused: bool,
    input: &[f32],
    inputs: usize,
    w: &[f32],
    bias: &[f32],
    relu: bool,
    out: &mut [f32],
) {
    let n = bias.len();
    for (x, o) in input.chunks_exact(inputs).zip(out.chunks_exact_mut(n)) {
        for ((oj, wj), bj) in o.iter_mut().zip(w.chunks_exact(inputs)).zip(bias) {
            let v = dot(fused, x, wj) + bj;
            *oj = if relu { v.max(0.0) } else { v };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain reference: `bias + input · wt`, then ReLU, in f64.
    fn reference(input: &[f32], inputs: usize, wt: &[f32], bias: &[f32], relu: bool) -> Vec<f32> {
        let n = bias.len();
        let mut out = Vec::new();
        for x in input.chunks_exact(inputs) {
            for j in 0..n {
                let mut v = f64::from(bias[j]);
                for k in 0..inputs {
                    v += f64::from(x[k]) * f64::from(wt[k * n + j]);
                }
                out.push(if relu { v.max(0.0) as f32 } else { v as f32 });
            }
        }
        out
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len as u32)
            .map(|i| ((i.wrapping_mul(2_654_435_761) ^ seed) % 2001) as f32 / 1000.0 - 1.0)
            .collect()
    }

    #[test]
    fn every_width_and_path_matches_the_reference() {
        // Rows not a multiple of the block; widths with and without register blocking.
        for (inputs, width) in [(5, 32), (32, 32), (32, 3), (7, 64), (64, 10)] {
            let rows = 4 * 3 + 2;
            let input = values(rows * inputs, 1);
            let wt = values(inputs * width, 2);
            let w: Vec<f32> =
                (0..width * inputs).map(|i| wt[(i % inputs) * width + i / inputs]).collect();
            let bias = values(width, 3);
            let layer = LayerWeights { w: &w, wt: &wt, bias: &bias };
            for relu in [false, true] {
                let expected = reference(&input, inputs, &wt, &bias, relu);
                let mut fast = vec![f32::NAN; rows * width];
                dense_rows(&input, inputs, layer, relu, &mut fast);
                let mut plain = vec![f32::NAN; rows * width];
                by_dot(false, &input, inputs, &w, &bias, relu, &mut plain);
                let mut unfused = vec![f32::NAN; rows * width];
                match width {
                    32 => blocked::<32>(false, &input, inputs, &wt, &bias, relu, &mut unfused),
                    64 => blocked::<64>(false, &input, inputs, &wt, &bias, relu, &mut unfused),
                    _ => unfused.copy_from_slice(&plain),
                }
                for (i, e) in expected.iter().enumerate() {
                    for (name, got) in [("fast", &fast), ("plain", &plain), ("unfused", &unfused)] {
                        assert!(
                            (got[i] - e).abs() <= 1e-4 * (1.0 + e.abs()),
                            "{name} {inputs}x{width} relu {relu} at {i}: {} vs {e}",
                            got[i]
                        );
                    }
                }
            }
        }
    }
}
