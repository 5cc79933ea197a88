//! The forward pass's dense layers row by row: one input, and the rows a batch has beyond whole
//! chunks of `lanes`. Compiled for the widest fused multiply-add the CPU offers
//! (AVX-512, AVX2, or plain code, picked at run time by `multiversion`). Rows go in blocks of
//! eight (four for wide layers) whose accumulators stay in registers for the whole inner
//! product, each weight row loaded once for the block. Every output is its bias, then one
//! multiply-add per input in input order, whatever the block or width: one input and a batch
//! give bit-identical results.

use multiversion::multiversion;
use multiversion::target::target_cfg_f;

/// Outputs narrower than this are zero-padded to it (one AVX2 register per row).
const NARROW: usize = 8;
/// Inputs of a narrow layer padded on the stack.
const MAX_PADDED_INPUTS: usize = 128;

/// One dense layer: `wt` is W transposed, `(inputs, outputs)` row-major; ReLU after it when
/// `relu`.
#[derive(Clone, Copy)]
pub struct Layer<'a> {
    /// Weights, `(inputs, outputs)` row-major.
    pub wt: &'a [f32],
    /// Bias, one per output.
    pub bias: &'a [f32],
    /// Whether a ReLU follows.
    pub relu: bool,
}

/// `out[r] = bias + W input[r]` for every row of `inputs` values. Widths 32 and 64, and narrow
/// ones padded to NARROW, get register-blocked code; other widths a plain loop with the same
/// arithmetic.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
pub fn dense_rows(input: &[f32], inputs: usize, layer: Layer<'_>, out: &mut [f32]) {
    // Fused where the target has FMA; elsewhere a fused multiply-add is a slow library call.
    if target_cfg_f!(target_feature = "fma") {
        by_width::<true>(input, inputs, layer, out)
    } else {
        by_width::<false>(input, inputs, layer, out)
    }
}

#[inline(always)]
fn by_width<const FUSED: bool>(input: &[f32], inputs: usize, layer: Layer<'_>, out: &mut [f32]) {
    let Layer { wt, bias, relu } = layer;
    match bias.len() {
        32 => blocked::<32, FUSED>(input, inputs, layer, out),
        64 => blocked::<64, FUSED>(input, inputs, layer, out),
        n if n < NARROW && inputs <= MAX_PADDED_INPUTS => {
            // The logits: run NARROW wide, zero-padded, the padding lanes discarded.
            let mut padded = [0.0f32; MAX_PADDED_INPUTS * NARROW];
            for (k, w) in wt.chunks_exact(n).enumerate() {
                padded[k * NARROW..k * NARROW + n].copy_from_slice(w);
            }
            let mut padded_bias = [0.0f32; NARROW];
            padded_bias[..n].copy_from_slice(bias);
            let padded = Layer { wt: &padded[..inputs * NARROW], bias: &padded_bias, relu };
            blocked::<NARROW, FUSED>(input, inputs, padded, out)
        }
        _ => plain::<FUSED>(input, inputs, layer, out),
    }
}

/// `a * b + c`, rounded once when FUSED (both kernels use it: their bits must agree).
#[inline(always)]
pub(super) fn fma<const FUSED: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FUSED {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Writes the first `out.len()` (at most N) values of `row`, through ReLU when `relu`.
#[inline(always)]
pub(super) fn finish<const N: usize>(row: &[f32; N], relu: bool, out: &mut [f32]) {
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
    ($name:ident, $($a:ident $x:ident $i:literal),+) => {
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

block_kernel!(block8, a0 x0 0, a1 x1 1, a2 x2 2, a3 x3 3, a4 x4 4, a5 x5 5, a6 x6 6, a7 x7 7);
block_kernel!(block4, a0 x0 0, a1 x1 1, a2 x2 2, a3 x3 3);
block_kernel!(block1, a0 x0 0);

/// Width-N layer (`out` rows may be narrower than N: the padded logits) in blocks of rows.
#[inline(always)]
fn blocked<const N: usize, const FUSED: bool>(
    input: &[f32],
    inputs: usize,
    layer: Layer<'_>,
    out: &mut [f32],
) {
    let Layer { wt, bias, relu } = layer;
    let bias: &[f32; N] = bias.try_into().expect("bias width");
    let wt = &wt[..inputs * N];
    let rows = input.len() / inputs.max(1);
    let width = out.len() / rows.max(1);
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

/// Any width, a row at a time: the same arithmetic without register blocking.
#[inline(always)]
fn plain<const FUSED: bool>(input: &[f32], inputs: usize, layer: Layer<'_>, out: &mut [f32]) {
    let Layer { wt, bias, relu } = layer;
    let n = bias.len();
    for (x, o) in input.chunks_exact(inputs).zip(out.chunks_exact_mut(n)) {
        o.copy_from_slice(bias);
        for (&xk, w) in x.iter().zip(wt.chunks_exact(n)) {
            for (oj, &wj) in o.iter_mut().zip(w) {
                *oj = fma::<FUSED>(xk, wj, *oj);
            }
        }
        if relu {
            o.iter_mut().for_each(|v| *v = v.max(0.0));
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
    fn every_width_and_path_matches_the_reference_and_each_other() {
        // Rows not a multiple of the block; blocked, padded and plain widths.
        for (inputs, width) in [(5, 32), (32, 32), (32, 3), (7, 64), (64, 10)] {
            let rows = 8 * 2 + 3;
            let input = values(rows * inputs, 1);
            let wt = values(inputs * width, 2);
            let bias = values(width, 3);
            for relu in [false, true] {
                let expected = reference(&input, inputs, &wt, &bias, relu);
                let layer = Layer { wt: &wt, bias: &bias, relu };
                let mut fast = vec![f32::NAN; rows * width];
                dense_rows(&input, inputs, layer, &mut fast);
                let mut unfused = vec![f32::NAN; rows * width];
                by_width::<false>(&input, inputs, layer, &mut unfused);
                let mut fused_plain = vec![f32::NAN; rows * width];
                plain::<true>(&input, inputs, layer, &mut fused_plain);
                for (i, e) in expected.iter().enumerate() {
                    for (name, got) in [("fast", &fast), ("unfused", &unfused)] {
                        assert!(
                            (got[i] - e).abs() <= 1e-4 * (1.0 + e.abs()),
                            "{name} {inputs}x{width} relu {relu} at {i}: {} vs {e}",
                            got[i]
                        );
                    }
                }
                // Blocked or not, the same arithmetic: identical bits (this machine has FMA).
                if target_has_fma() {
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&fast), bits(&fused_plain), "{inputs}x{width} relu {relu}");
                }
            }
        }
    }

    #[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
    fn target_has_fma() -> bool {
        target_cfg_f!(target_feature = "fma")
    }
}
