//! The verifier on a trained policy and its D: the full verifier (bounds, attack, tightened Z3)
//! on every pair, and Z3 with and without bound tightening on an evenly spaced sample.

use fmrl_core::dataset::Dataset;
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::{verify_dataset, VerifyConfig, VerifySummary};
use serde::Serialize;

use crate::commands::verification::{timing_sample, Sampled};
use crate::commands::verify::{timing, Timing};

/// The verifier figures.
#[derive(Serialize)]
pub struct Verifier {
    /// Pairs in D.
    pub queries: usize,
    /// Box radius.
    pub eta: f32,
    /// Worker threads of the full verifier.
    pub threads: usize,
    /// The full verifier's verdicts on all of D.
    pub full: VerifySummary,
    /// Its time per query.
    pub full_timing: Timing,
    /// Wall seconds for all of D.
    pub full_wall_seconds: f64,
    /// Bounds + Z3 and plain Z3 on the sample.
    pub sample: Vec<Sampled>,
    /// Z3's limit per sampled query, milliseconds.
    pub sample_timeout_ms: u32,
}

/// Verifies `dataset` in full and a sample of `sample` pairs with the plain configurations.
pub fn run(
    policy: &Policy,
    dataset: &Dataset,
    sample: usize,
    sample_timeout_ms: u32,
) -> anyhow::Result<Verifier> {
    let pong = PongConfig::default();
    let config = VerifyConfig::default();
    tracing::info!(queries = dataset.len(), threads = config.threads, "verifier: all of D");
    let started = std::time::Instant::now();
    let results = verify_dataset(&pong, policy, dataset, &config, &|_| {})?;
    let full_wall_seconds = started.elapsed().as_secs_f64();
    let sample = timing_sample(&pong, policy, dataset, &config, sample, sample_timeout_ms)?;
    Ok(Verifier {
        queries: dataset.len(),
        eta: config.eta,
        threads: config.threads,
        full: VerifySummary::of(&results),
        full_timing: timing(&results),
        full_wall_seconds,
        sample,
        sample_timeout_ms,
    })
}
