//! Hot paths of training, evaluation and certification under criterion: simulator ticks,
//! policy forward passes, and the certifier's symbolic bound pass. Run with `cargo bench -p fmrl-core --bench hot_paths`. BENCHMARKS.md comes from
//! `fmrl bench` (scripts/bench.sh), which measures these beside their references.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use fmrl_core::policy::{BatchScratch, ForwardScratch, Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::{Action, Pong, PongBatch, PongConfig, NUM_ACTIONS, OBS_DIM};
use ndarray::Array2;

const TICKS: u64 = 10_000;
const BATCH: usize = 256;

fn simulator(c: &mut Criterion) {
    let config = PongConfig::default();
    let mut group = c.benchmark_group("simulator");
    group.throughput(Throughput::Elements(TICKS));
    group.bench_function("single_env_ticks", |b| {
        let mut pong = Pong::new(config.clone()).unwrap();
        let mut seed = 0;
        b.iter(|| {
            for t in 0..TICKS {
                if pong.step(Action::ALL[(t % 3) as usize]).done() {
                    seed += 1;
                    pong.reset(seed);
                }
            }
            black_box(pong.state());
        })
    });
    let batch_ticks = TICKS / BATCH as u64;
    group.throughput(Throughput::Elements(batch_ticks * BATCH as u64));
    group.bench_function("batch_256_env_ticks", |b| {
        let seeds: Vec<u64> = (0..BATCH as u64).collect();
        let mut batch = PongBatch::new(config.clone(), &seeds).unwrap();
        let actions: Vec<Action> = (0..BATCH).map(|i| Action::ALL[i % 3]).collect();
        let mut next = BATCH as u64;
        b.iter(|| {
            for _ in 0..batch_ticks {
                batch.step(&actions);
                for i in 0..BATCH {
                    if batch.is_done(i) {
                        batch.reset_env(i, next);
                        next += 1;
                    }
                }
            }
            black_box(batch.states());
        })
    });
    group.finish();
}

fn forward(c: &mut Criterion) {
    let config = PongConfig::default();
    let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 1).unwrap();
    let mut group = c.benchmark_group("forward_5_32_32_3");
    group.throughput(Throughput::Elements(1));
    group.bench_function("single", |b| {
        let mut scratch = ForwardScratch::default();
        let mut out = [0.0; NUM_ACTIONS];
        let x = [0.3, 0.7, 0.01, -0.015, 0.5];
        b.iter(|| {
            policy.net.forward_into(black_box(&x), &mut scratch, &mut out);
            black_box(out);
        })
    });
    group.throughput(Throughput::Elements(BATCH as u64));
    group.bench_function("batch_256", |b| {
        let x =
            Array2::from_shape_fn((BATCH, OBS_DIM), |(i, j)| ((i * 7 + j * 3) % 11) as f32 / 11.0);
        b.iter_batched_ref(
            || x.clone(),
            |x| black_box(policy.net.forward_batch(x.view())),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("batch_256_rows", |b| {
        let x: Vec<f32> = (0..BATCH * OBS_DIM).map(|i| (i % 11) as f32 / 11.0).collect();
        let mut scratch = BatchScratch::default();
        let mut out = vec![0.0; BATCH * NUM_ACTIONS];
        b.iter(|| {
            policy.net.forward_rows(black_box(&x), &mut scratch, &mut out);
            black_box(&out);
        })
    });
    group.finish();
}

/// One symbolic bound pass of the certifier over affine inputs, as a relational proof attempt
/// makes them (five inputs over four variables), with and without the hull constraint.
fn symbolic_pass(c: &mut Criterion) {
    use fmrl_core::certify::symbolic::{Constraint, Form, SymScratch, SymbolicNet};
    let config = PongConfig::default();
    let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 1).unwrap();
    let net = SymbolicNet::new(&policy.net);
    let centre = [0.4, 0.6, 0.012, -0.015, 0.45];
    let inputs: [Form; OBS_DIM] = std::array::from_fn(|d| Form {
        c: centre[d],
        g: std::array::from_fn(|v| if d == 2 || d == 3 { 1e-5 } else { 1e-3 } * (v + d) as f64),
        r: 1e-7,
    });
    let spread = inputs[4].spread();
    let hull = Constraint { a: inputs[4].g, lo: -spread / 4.0, hi: spread / 4.0 };
    let mut group = c.benchmark_group("symbolic_pass_5_32_32_3");
    group.throughput(Throughput::Elements(1));
    for (name, constraint) in [("whole_box", None), ("within_hull", Some(&hull))] {
        group.bench_function(name, |b| {
            let mut scratch = SymScratch::default();
            b.iter(|| black_box(net.actions_within(black_box(&inputs), constraint, &mut scratch)))
        });
    }
    group.finish();
}

mod harness {
    #![allow(missing_docs)]
    use super::*;
    criterion_group!(benches, simulator, forward, symbolic_pass);
}
criterion_main!(harness::benches);
