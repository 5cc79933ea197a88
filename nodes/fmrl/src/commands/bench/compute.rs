//! Single-core compute: simulator ticks, policy forward passes, and the machine's floating-point
//! peak (an FMA loop compiled for the widest vector unit, like the batched forward kernel).

use std::time::Instant;

use fmrl_core::policy::{BatchScratch, ForwardScratch, Policy};
use fmrl_core::pong::{Action, Pong, PongBatch, PongConfig, NUM_ACTIONS, OBS_DIM};
use multiversion::multiversion;
use multiversion::target::match_target;
use serde::Serialize;

/// Games per batch in the batched measurements.
pub const BATCH: usize = 256;

/// Compute figures, per second of one core.
#[derive(Serialize)]
pub struct Compute {
    /// Widest FMA the CPU offers, as used by the peak loop and the forward kernel.
    pub isa: &'static str,
    /// Floating-point peak of one core, GFLOP/s (FMA counted as two).
    pub peak_gflops: f64,
    /// One game stepped alone, ticks/s.
    pub sim_single_ticks_per_s: f64,
    /// A batch of 256 games, game ticks/s.
    pub sim_batch_ticks_per_s: f64,
    /// Single-input forward passes/s.
    pub forward_single_per_s: f64,
    /// Forward passes/s in batches of 256.
    pub forward_batch_per_s: f64,
    /// FLOPs of one forward pass (two per parameter).
    pub forward_flops: u64,
    /// The batched forward pass, GFLOP/s.
    pub forward_batch_gflops: f64,
    /// The batched forward pass as a fraction of the peak.
    pub forward_batch_of_peak: f64,
    /// Each dense layer alone at batch 256, in order: where the pass's time goes.
    pub layers: Vec<LayerRate>,
}

/// One dense layer of the policy's shape timed alone through the forward kernel.
#[derive(Serialize)]
pub struct LayerRate {
    /// Inputs.
    pub inputs: usize,
    /// Outputs.
    pub outputs: usize,
    /// Microseconds per batch of 256 rows.
    pub us_per_batch: f64,
    /// Its share of the pass's FLOPs.
    pub share_of_flops: f64,
    /// GFLOP/s as a fraction of the peak.
    pub of_peak: f64,
}

/// Median rate (work per second) of `f` over several timed windows, after one warm-up call.
pub fn median_rate(work_per_call: u64, quick: bool, mut f: impl FnMut()) -> f64 {
    let (window, repeats) = if quick { (0.03, 3) } else { (0.25, 7) };
    f();
    let mut rates: Vec<f64> = (0..repeats)
        .map(|_| {
            let started = Instant::now();
            let mut work = 0u64;
            while started.elapsed().as_secs_f64() < window {
                f();
                work += work_per_call;
            }
            work as f64 / started.elapsed().as_secs_f64()
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// Independent accumulators: enough FMA chains in flight to hide the FMA latency on every unit.
const LANES: usize = 256;

#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn fma_loop(iterations: u64, a: f32, b: f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    for (i, v) in acc.iter_mut().enumerate() {
        *v = i as f32 * 1e-3;
    }
    for _ in 0..iterations {
        for v in acc.iter_mut() {
            *v = v.mul_add(a, b);
        }
    }
    acc.iter().sum()
}

#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn isa() -> &'static str {
    match_target! {
        "x86_64+avx512f" => "AVX-512 FMA",
        "x86_64+avx2+fma" => "AVX2 FMA",
        _ => "scalar (no FMA unit detected: the peak loop calls a library fma)",
    }
}

/// Peak GFLOP/s of one core.
pub fn peak_gflops(quick: bool) -> f64 {
    const ITERATIONS: u64 = 20_000;
    let rate = median_rate(ITERATIONS * LANES as u64 * 2, quick, || {
        std::hint::black_box(fma_loop(ITERATIONS, std::hint::black_box(0.999_999), 1e-7));
    });
    rate / 1e9
}

/// Every layer of `sizes` (ReLU after all but the last) alone over 256 rows, through the
/// batched forward pass's kernel (chunks of games as vector lanes).
fn layer_rates(sizes: &[usize], peak: f64, quick: bool) -> Vec<LayerRate> {
    use fmrl_core::policy::lanes::{dense_chunk, CHUNK};
    let values =
        |n: usize| -> Vec<f32> { (0..n).map(|i| ((i * 7919) % 13) as f32 * 0.01 - 0.05).collect() };
    let pass_flops: usize = sizes.windows(2).map(|w| 2 * (w[0] * w[1] + w[1])).sum();
    sizes
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            let (inputs, outputs) = (w[0], w[1]);
            let (x, w, bias) = (values(BATCH * inputs), values(inputs * outputs), values(outputs));
            let mut out = vec![0.0; BATCH * outputs];
            let relu = i + 2 < sizes.len();
            let flops = 2 * (inputs * outputs + outputs);
            let rate = median_rate((BATCH * flops) as u64, quick, || {
                for (x, out) in
                    x.chunks_exact(CHUNK * inputs).zip(out.chunks_exact_mut(CHUNK * outputs))
                {
                    dense_chunk(x, &w, &bias, relu, out);
                }
                std::hint::black_box(&out);
            });
            LayerRate {
                inputs,
                outputs,
                us_per_batch: 1e6 * (BATCH * flops) as f64 / rate,
                share_of_flops: flops as f64 / pass_flops as f64,
                of_peak: rate / 1e9 / peak,
            }
        })
        .collect()
}

/// Runs every compute measurement with `policy`.
pub fn run(policy: &Policy, quick: bool) -> anyhow::Result<Compute> {
    let config = PongConfig::default();
    let peak = peak_gflops(quick);

    const TICKS: u64 = 10_000;
    let mut pong = Pong::new(config.clone())?;
    let mut seed = 0;
    let sim_single = median_rate(TICKS, quick, || {
        for t in 0..TICKS {
            if pong.step(Action::ALL[(t % 3) as usize]).done() {
                seed += 1;
                pong.reset(seed);
            }
        }
        std::hint::black_box(pong.state());
    });
    let seeds: Vec<u64> = (0..BATCH as u64).collect();
    let mut batch = PongBatch::new(config.clone(), &seeds)?;
    let actions: Vec<Action> = (0..BATCH).map(|i| Action::ALL[i % 3]).collect();
    let mut next = BATCH as u64;
    let sim_batch = median_rate(40 * BATCH as u64, quick, || {
        for _ in 0..40 {
            batch.step(&actions);
            for i in 0..BATCH {
                if batch.is_done(i) {
                    batch.reset_env(i, next);
                    next += 1;
                }
            }
        }
        std::hint::black_box(batch.states());
    });

    // Observations of games in play (the batch above), as the actor sees them.
    let observations: Vec<[f32; OBS_DIM]> =
        batch.states().iter().map(|s| s.observation()).collect();
    let mut scratch = ForwardScratch::default();
    let mut out = [0.0; NUM_ACTIONS];
    let mut i = 0;
    let forward_single = median_rate(1000, quick, || {
        for _ in 0..1000 {
            policy.net.forward_into(&observations[i % BATCH], &mut scratch, &mut out);
            std::hint::black_box(&out);
            i += 1;
        }
    });
    let flat: Vec<f32> = observations.iter().flatten().copied().collect();
    let mut batch_scratch = BatchScratch::default();
    let mut logits = vec![0.0; BATCH * NUM_ACTIONS];
    let forward_batch = median_rate(BATCH as u64, quick, || {
        policy.net.forward_rows(&flat, &mut batch_scratch, &mut logits);
        std::hint::black_box(&logits);
    });
    let forward_flops = 2 * policy.net.parameter_count() as u64;
    let layers = layer_rates(&policy.net.layer_sizes(), peak, quick);
    let forward_batch_gflops = forward_batch * forward_flops as f64 / 1e9;
    Ok(Compute {
        isa: isa(),
        peak_gflops: peak,
        sim_single_ticks_per_s: sim_single,
        sim_batch_ticks_per_s: sim_batch,
        forward_single_per_s: forward_single,
        forward_batch_per_s: forward_batch,
        forward_flops,
        forward_batch_gflops,
        forward_batch_of_peak: forward_batch_gflops / peak,
        layers,
    })
}
