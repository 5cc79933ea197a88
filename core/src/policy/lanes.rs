//! The batched forward pass with games as vector lanes. A chunk of [`CHUNK`] games is stored
//! feature-major (`x[k * CHUNK + g]` is feature k of game g), so each weight is broadcast once
//! and multiplied into a whole register of games. Unlike the row kernel (`kernel`), whose lanes
//! are a layer's outputs, this fills every lane however narrow the layer: row-wise, the policy's
//! 5-input and 3-output layers leave most lanes of a register idle.
//!
//! The arithmetic is the row kernel's: every output is its bias, then one multiply-add per
//! input in input order. Lanes are independent, so a game's logits are bit-identical whichever
//! path, chunk or position it went through.

use multiversion::multiversion;
use multiversion::target::target_cfg_f;

use super::kernel::{finish, fma};

/// Games per chunk: four 512-bit registers per output (eight 256-bit ones).
pub const CHUNK: usize = 64;

/// One dense layer over a chunk: `input` holds `inputs` feature rows of CHUNK games, `w` is
/// `(outputs, inputs)` row-major, `out` receives `outputs` rows of CHUNK games, through ReLU
/// when `relu`.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
pub fn dense_chunk(input: &[f32], w: &[f32], bias: &[f32], relu: bool, out: &mut [f32]) {
    // Fused where the target has FMA; elsewhere a fused multiply-add is a slow library call.
    if target_cfg_f!(target_feature = "fma") {
        by_blocks::<true>(input, w, bias, relu, out)
    } else {
        by_blocks::<false>(input, w, bias, relu, out)
    }
}

#[inline(always)]
fn by_blocks<const FUSED: bool>(
    input: &[f32],
    w: &[f32],
    bias: &[f32],
    relu: bool,
    out: &mut [f32],
) {
    let outputs = bias.len();
    let inputs = w.len() / outputs.max(1);
    let input = &input[..inputs * CHUNK];
    let mut j = 0;
    // Four outputs at a time (16 accumulator registers on AVX-512), the rest together.
    while j + 4 <= outputs {
        let rows = &w[j * inputs..(j + 4) * inputs];
        let o = &mut out[j * CHUNK..(j + 4) * CHUNK];
        block4::<FUSED>(input, inputs, rows, &bias[j..j + 4], relu, o);
        j += 4;
    }
    let (rows, o) = (&w[j * inputs..outputs * inputs], &mut out[j * CHUNK..outputs * CHUNK]);
    match outputs - j {
        3 => block3::<FUSED>(input, inputs, rows, &bias[j..], relu, o),
        2 => block2::<FUSED>(input, inputs, rows, &bias[j..], relu, o),
        1 => block1::<FUSED>(input, inputs, rows, &bias[j..], relu, o),
        _ => {}
    }
}

/// A block of outputs over one chunk: named accumulators (arrays of arrays end up in memory,
/// named arrays stay in registers), each input row loaded once for the whole block.
macro_rules! block_kernel {
    ($name:ident, $($a:ident $w:ident $i:literal),+) => {
        #[inline(always)]
        fn $name<const FUSED: bool>(
            input: &[f32],
            inputs: usize,
            rows: &[f32],
            bias: &[f32],
            relu: bool,
            out: &mut [f32],
        ) {
            $(let $w = &rows[$i * inputs..($i + 1) * inputs];)+
            $(let mut $a = [bias[$i]; CHUNK];)+
            for (k, x) in input.chunks_exact(CHUNK).enumerate() {
                let x: &[f32; CHUNK] = x.try_into().expect("input row");
                $(let $w = $w[k];)+
                for g in 0..CHUNK {
                    $($a[g] = fma::<FUSED>(x[g], $w, $a[g]);)+
                }
            }
            $(finish(&$a, relu, &mut out[$i * CHUNK..($i + 1) * CHUNK]);)+
        }
    };
}

block_kernel!(block4, a0 w0 0, a1 w1 1, a2 w2 2, a3 w3 3);
block_kernel!(block3, a0 w0 0, a1 w1 1, a2 w2 2);
block_kernel!(block2, a0 w0 0, a1 w1 1);
block_kernel!(block1, a0 w0 0);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::kernel::{dense_rows, Layer};

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len as u32)
            .map(|i| ((i.wrapping_mul(2_654_435_761) ^ seed) % 2001) as f32 / 1000.0 - 1.0)
            .collect()
    }

    #[test]
    fn a_chunk_gives_the_row_kernels_bits_for_every_width() {
        // Blocks of four with every remainder, narrow and wide inputs.
        for (inputs, outputs) in [(5, 32), (32, 32), (32, 3), (7, 6), (3, 1), (64, 10)] {
            let rows = values(CHUNK * inputs, 1);
            let w = values(outputs * inputs, 2);
            let bias = values(outputs, 3);
            let wt: Vec<f32> =
                (0..inputs * outputs).map(|i| w[(i % outputs) * inputs + i / outputs]).collect();
            let mut columns = vec![0.0; inputs * CHUNK];
            for (g, row) in rows.chunks_exact(inputs).enumerate() {
                for (k, &v) in row.iter().enumerate() {
                    columns[k * CHUNK + g] = v;
                }
            }
            for relu in [false, true] {
                let mut by_rows = vec![f32::NAN; CHUNK * outputs];
                dense_rows(&rows, inputs, Layer { wt: &wt, bias: &bias, relu }, &mut by_rows);
                let mut by_lanes = vec![f32::NAN; outputs * CHUNK];
                dense_chunk(&columns, &w, &bias, relu, &mut by_lanes);
                for g in 0..CHUNK {
                    for j in 0..outputs {
                        assert_eq!(
                            by_lanes[j * CHUNK + g].to_bits(),
                            by_rows[g * outputs + j].to_bits(),
                            "{inputs}x{outputs} relu {relu}, game {g} output {j}"
                        );
                    }
                }
            }
        }
    }
}
