//! Evaluation: play a controller on a stream of serves and count misses.

use serde::Serialize;

use crate::controllers::{Controller, PolicyController};
use crate::policy::Policy;
use crate::pong::{Action, Outcome, PongBatch, PongConfig, PongError};
use crate::seeds::{Purpose, SeedStream, HELD_OUT_SEED};

/// Games stepped together during evaluation.
pub const EVAL_BATCH: usize = 256;
/// How many missed serve seeds a report lists.
pub const LISTED_MISSES: usize = 20;

/// What an evaluation found.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct EvalReport {
    /// Controller name.
    pub controller: String,
    /// The seed stream's user seed.
    pub seed: u64,
    /// Serves played.
    pub serves: u64,
    /// Serves the paddle missed.
    pub misses: u64,
    /// Serves the paddle returned.
    pub returned: u64,
    /// Serves cut off at `max_steps`.
    pub truncated: u64,
    /// `misses / serves`.
    pub miss_rate: f64,
    /// Simulator ticks played.
    pub steps: u64,
    /// Seeds of the first missed serves (in stream order), for `fmrl diagnose --seed`.
    pub first_missed_seeds: Vec<u64>,
}

/// Plays serves `0..serves` of `stream` with `controller`.
pub fn evaluate(
    config: &PongConfig,
    controller: &mut dyn Controller,
    stream: SeedStream,
    serves: u64,
) -> Result<EvalReport, PongError> {
    let width = (serves as usize).min(EVAL_BATCH);
    let mut next: u64 = 0;
    let mut serve_of = Vec::with_capacity(width);
    let mut seeds = Vec::with_capacity(width);
    for _ in 0..width {
        serve_of.push(next);
        seeds.push(stream.serve_seed(next));
        next += 1;
    }
    let mut batch = PongBatch::new(config.clone(), &seeds)?;
    let mut active = vec![true; width];
    let mut actions = vec![Action::Stay; width];
    let mut report = EvalReport {
        controller: controller.name(),
        seed: stream.seed,
        serves,
        misses: 0,
        returned: 0,
        truncated: 0,
        miss_rate: 0.0,
        steps: 0,
        first_missed_seeds: Vec::new(),
    };
    let mut missed = Vec::new();
    while active.iter().any(|&a| a) {
        controller.act_batch(batch.states(), &mut actions);
        let outcomes: Vec<Option<Outcome>> =
            batch.step(&actions).iter().map(|r| r.outcome).collect();
        for (i, outcome) in outcomes.into_iter().enumerate() {
            if !active[i] {
                continue;
            }
            report.steps += 1;
            let Some(outcome) = outcome else { continue };
            match outcome {
                Outcome::Returned => report.returned += 1,
                Outcome::Missed => {
                    report.misses += 1;
                    missed.push(serve_of[i]);
                }
                Outcome::Truncated => report.truncated += 1,
            }
            if next < serves {
                serve_of[i] = next;
                batch.reset_env(i, stream.serve_seed(next));
                next += 1;
            } else {
                active[i] = false;
            }
        }
    }
    missed.sort_unstable();
    missed.truncate(LISTED_MISSES);
    report.first_missed_seeds = missed.into_iter().map(|i| stream.serve_seed(i)).collect();
    report.miss_rate = if serves == 0 { 0.0 } else { report.misses as f64 / serves as f64 };
    Ok(report)
}

/// Plays `policy` greedily on the first `serves` of the held-out evaluation set, the serves
/// every reported miss rate uses.
pub fn held_out(
    config: &PongConfig,
    policy: &Policy,
    serves: u64,
) -> Result<EvalReport, PongError> {
    let stream = SeedStream::new(HELD_OUT_SEED, Purpose::Evaluation);
    evaluate(config, &mut PolicyController::new(policy), stream, serves)
}
