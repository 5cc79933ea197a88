//! Algorithm 3: verification-guided repair.
//!
//! Each round verifies every pair of D. A genuine counterexample (the policy misses from the
//! perturbed state) is diagnosed with Algorithm 2 from that state, and its labels join D; a
//! benign one (the action differs but the serve is returned) removes its pair from D, the
//! paper's rule for spurious counterexamples; float artifacts change nothing. The policy is then
//! retrained on D (fine-tuned, as in DAgger). The loop ends when a round finds no genuine
//! counterexample (the paper's VerifySucc) or after `rounds` rounds; the returned policy is
//! verified once more so the final counts describe it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    verify_dataset, CounterexampleClass, QueryResult, Verdict, VerifyConfig, VerifyError,
    VerifySummary,
};
use crate::dagger::{fit, FitConfig};
use crate::dataset::{Dataset, LabelSource};
use crate::diagnosis::{Diagnoser, DiagnosisConfig, DiagnosisError};
use crate::policy::{ForwardScratch, Policy};
use crate::pong::{PongConfig, PongState};
use crate::seeds::{Purpose, SeedStream};
use crate::trajectory::{rollout, Trajectory};

/// Settings of a repair run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RepairConfig {
    /// Rounds at most.
    pub rounds: usize,
    /// Largest |D|.
    pub max_labels: usize,
    /// Verification settings.
    pub verify: VerifyConfig,
    /// Diagnosis settings.
    pub diagnosis: DiagnosisConfig,
    /// Retraining settings.
    pub fit: FitConfig,
    /// Seed of minibatch shuffling.
    pub seed: u64,
}

impl Default for RepairConfig {
    fn default() -> Self {
        RepairConfig {
            rounds: 5,
            max_labels: 10_000,
            verify: VerifyConfig::default(),
            diagnosis: DiagnosisConfig::default(),
            fit: FitConfig::default(),
            seed: 0,
        }
    }
}

/// Why repair failed.
#[derive(Debug, thiserror::Error)]
pub enum RepairError {
    /// Verification failed.
    #[error(transparent)]
    Verify(#[from] VerifyError),
    /// Diagnosis failed.
    #[error(transparent)]
    Diagnosis(#[from] DiagnosisError),
}

/// Figures of one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundReport {
    /// 1-based round number.
    pub round: usize,
    /// Verification counts of the policy entering the round.
    pub summary: VerifySummary,
    /// Genuine counterexamples that diagnosis could not correct.
    pub unavoidable: usize,
    /// Labels added from counterexample diagnoses.
    pub labels_added: usize,
    /// Labels removed for benign counterexamples.
    pub labels_removed: usize,
    /// |D| after the round.
    pub labels_total: usize,
    /// Wall time of the round, seconds.
    pub seconds: f64,
}

/// The result of a repair run.
#[derive(Clone, Debug)]
pub struct RepairOutcome {
    /// The repaired policy.
    pub policy: Policy,
    /// D at the end.
    pub dataset: Dataset,
    /// Per-round figures.
    pub rounds: Vec<RoundReport>,
    /// Verification of the initial policy on the initial D.
    pub before: Vec<QueryResult>,
    /// Verification of the returned policy on the final D.
    pub after: Vec<QueryResult>,
    /// Whether the last verification found no genuine counterexample.
    pub verified: bool,
}

/// The failure a genuine counterexample stands for: the policy played from the perturbed
/// `state` until it misses, as a trajectory Algorithm 2 can diagnose (`id` names the query).
pub fn counterexample_failure(
    pong: &PongConfig,
    policy: &Policy,
    state: &PongState,
    id: u64,
    scratch: &mut ForwardScratch,
) -> Trajectory {
    let (actions, _) = rollout(pong, policy, *state, scratch);
    Trajectory {
        id,
        serve_seed: None,
        policy_version: policy.version,
        initial_state: *state,
        actions,
    }
}

/// Runs Algorithm 3 from `policy` and `dataset`.
pub fn repair(
    pong: &PongConfig,
    mut policy: Policy,
    mut dataset: Dataset,
    config: &RepairConfig,
    on_round: &mut dyn FnMut(&RoundReport),
) -> Result<RepairOutcome, RepairError> {
    config.verify.validate()?;
    let mut rng =
        ChaCha8Rng::seed_from_u64(SeedStream::new(config.seed, Purpose::Noise).serve_seed(2));
    let mut diagnoser = Diagnoser::new(pong.clone(), config.diagnosis.clone())?;
    let mut scratch = ForwardScratch::default();
    let mut before = None;
    let mut rounds = Vec::new();
    let mut results = verify_dataset(pong, &policy, &dataset, &config.verify, &|_| {})?;
    for round in 1..=config.rounds {
        let started = std::time::Instant::now();
        before.get_or_insert_with(|| results.clone());
        let summary = VerifySummary::of(&results);
        if summary.genuine == 0 {
            break;
        }
        let (mut added, mut removed, mut unavoidable) = (0, 0, 0);
        let mut fixes = Vec::new();
        for r in &results {
            let Verdict::Counterexample { state, class, .. } = &r.verdict else { continue };
            match class {
                CounterexampleClass::Benign => removed += dataset.remove_state(&r.state),
                CounterexampleClass::FloatArtifact => {}
                CounterexampleClass::Genuine => {
                    let failure =
                        counterexample_failure(pong, &policy, state, r.index as u64, &mut scratch);
                    let d = diagnoser.diagnose(&policy, &failure, LabelSource::Counterexample)?;
                    if d.unavoidable() {
                        unavoidable += 1;
                    }
                    fixes.push(d.labels);
                }
            }
        }
        for labels in &fixes {
            added += dataset.aggregate(labels, config.max_labels).added;
        }
        let version = policy.version;
        policy = fit(policy, &dataset, &config.fit, &mut rng);
        policy.version = version + 1;
        results = verify_dataset(pong, &policy, &dataset, &config.verify, &|_| {})?;
        let report = RoundReport {
            round,
            summary,
            unavoidable,
            labels_added: added,
            labels_removed: removed,
            labels_total: dataset.len(),
            seconds: started.elapsed().as_secs_f64(),
        };
        on_round(&report);
        rounds.push(report);
    }
    let verified = VerifySummary::of(&results).genuine == 0;
    let before = before.unwrap_or_else(|| results.clone());
    policy.info.insert("repaired_by".into(), "algorithm-3".into());
    Ok(RepairOutcome { policy, dataset, rounds, before, after: results, verified })
}
