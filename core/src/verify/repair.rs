//! Algorithm 3: verification-guided repair, as the paper writes it and as fmrl fixes it.
//!
//! Each round verifies every query (the pairs of D at first). A genuine counterexample (the
//! policy misses from the perturbed state) is diagnosed with Algorithm 2 from that state, and
//! its labels join D; float artifacts change nothing. The loop ends when a round finds no
//! genuine counterexample (the paper's VerifySucc) or after `rounds` rounds; the returned
//! policy is verified once more so the final counts describe it.
//!
//! The two rules differ in the rest ([`RepairRule`]):
//! - **Paper.** A benign counterexample (the action differs but the serve is returned)
//!   removes its pair from D, the paper's rule for spurious counterexamples, and the policy is
//!   fine-tuned on D with DAgger's fit. Every round's policy is kept.
//! - **Anchored** (the default). A benign pair leaves only the query set: it stays a training
//!   label, since the labels nearest the decision boundaries are the ones a refit needs most.
//!   The counterexample state itself is labelled with the first action of its diagnosed
//!   correction. The fit is held near the previous policy ([`Anchor`]): fewer passes at a
//!   smaller step than DAgger's, and optionally the previous policy's greedy actions on the
//!   states of its rollouts as extra training pairs (distillation). A round's policy replaces
//!   the previous one only if it misses no more of the validation serves; otherwise the loop
//!   ends with the previous one.

use std::collections::BTreeSet;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    verify_dataset, CounterexampleClass, QueryResult, Verdict, VerifyConfig, VerifyError,
    VerifySummary,
};
use crate::controllers::PolicyController;
use crate::dagger::{fit, FitConfig};
use crate::dataset::{observation_bits, Dataset, ExpertLabel, LabelSource, Provenance};
use crate::diagnosis::{Diagnoser, Diagnosis, DiagnosisConfig, DiagnosisError};
use crate::eval::evaluate;
use crate::policy::{ForwardScratch, Policy};
use crate::pong::{PongConfig, PongError, PongState};
use crate::seeds::{Purpose, SeedStream};
use crate::trajectory::{record_serve, rollout, Trajectory};

/// Which Algorithm 3 runs (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RepairRule {
    /// As the paper writes it.
    Paper,
    /// Benign pairs kept as labels, counterexample states labelled, an anchored fit, and a
    /// validation check before a round's policy is taken.
    #[default]
    Anchored,
}

/// How the anchored rule holds a refit near the previous policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Anchor {
    /// The refit's settings (fewer passes or a smaller step than DAgger's keep it close).
    pub fit: FitConfig,
    /// Training serves the previous policy plays greedily; every state it visits, labelled
    /// with its own action, joins the refit's training pairs (not D). 0: no distillation.
    pub distill_serves: u64,
    /// Validation serves a round's policy must miss no more of than the previous one.
    pub validation_serves: u64,
}

impl Default for Anchor {
    fn default() -> Self {
        Anchor {
            fit: FitConfig { epochs: 10, learning_rate: 3e-4, ..FitConfig::default() },
            // Distillation measured worse on robustness (docs/VERIFICATION.md): off.
            distill_serves: 0,
            validation_serves: 10_000,
        }
    }
}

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
    /// Retraining settings (the paper's rule).
    pub fit: FitConfig,
    /// Seed of minibatch shuffling, distillation serves and validation.
    pub seed: u64,
    /// The paper's rule or the anchored one.
    #[serde(default)]
    pub rule: RepairRule,
    /// The anchored rule's refit and check.
    #[serde(default)]
    pub anchor: Anchor,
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
            rule: RepairRule::default(),
            anchor: Anchor::default(),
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
    /// Validation could not run.
    #[error(transparent)]
    Pong(#[from] PongError),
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
    /// Labels removed for benign counterexamples (the paper's rule).
    pub labels_removed: usize,
    /// Pairs taken out of the query set for benign counterexamples (the anchored rule).
    #[serde(default)]
    pub queries_excluded: usize,
    /// |D| after the round.
    pub labels_total: usize,
    /// Validation misses of the policy entering the round and of the one it fitted (the
    /// anchored rule).
    #[serde(default)]
    pub validation_misses: Option<(u64, u64)>,
    /// Whether the fitted policy was refused for missing more validation serves.
    #[serde(default)]
    pub rejected: bool,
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
    /// The queries at the end: D, less the pairs the anchored rule excluded.
    pub queries: Dataset,
    /// Per-round figures.
    pub rounds: Vec<RoundReport>,
    /// Verification of the initial policy on the initial D.
    pub before: Vec<QueryResult>,
    /// Verification of the returned policy on the final queries.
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

/// The label Algorithm 3's fix gives the counterexample state itself: the first action of the
/// diagnosed correction's run from it (the forced action if the correction starts there, the
/// policy's own action otherwise). `None` when the failure is unavoidable.
pub fn counterexample_label(
    failure: &Trajectory,
    diagnosis: &Diagnosis,
    query: usize,
) -> Option<ExpertLabel> {
    let c = diagnosis.correction.as_ref()?;
    let action = if c.start_step == 0 { c.action } else { *failure.actions.first()? };
    Some(ExpertLabel {
        state: failure.initial_state,
        action,
        provenance: Provenance {
            failure_id: query as u64,
            step: 0,
            alternative: c.action,
            depth: c.depth,
            policy_version: failure.policy_version,
            source: LabelSource::Counterexample,
        },
    })
}

/// Index of the first distillation serve in the noise stream.
const DISTILL_SERVES_FROM: u64 = 1 << 32;

/// The anchored refit's extra pairs: every state `policy` visits on `serves` training serves,
/// labelled with its own greedy action (they hold the refit near it away from D).
pub fn distillation_pairs(pong: &PongConfig, policy: &Policy, serves: u64, seed: u64) -> Dataset {
    // Serves of the algorithm's own noise stream, far past the indices it draws elsewhere: no
    // serve of training, validation or held-out evaluation.
    let stream = SeedStream::new(seed, Purpose::Noise);
    let mut pairs = Vec::new();
    for i in 0..serves {
        let (t, _) = record_serve(pong, policy, stream.serve_seed(DISTILL_SERVES_FROM + i), i);
        let Ok(replay) = t.replay(pong) else { continue };
        for (k, (state, &action)) in replay.states.iter().zip(&t.actions).enumerate() {
            let provenance = Provenance {
                failure_id: i,
                step: k as u32,
                alternative: action,
                depth: 0,
                policy_version: policy.version,
                source: LabelSource::Rollout,
            };
            pairs.push(ExpertLabel { state: *state, action, provenance });
        }
    }
    Dataset::from_labels(pairs)
}

fn validation_misses(
    pong: &PongConfig,
    policy: &Policy,
    config: &RepairConfig,
) -> Result<u64, PongError> {
    let stream = SeedStream::new(config.seed, Purpose::Validation);
    let serves = config.anchor.validation_serves;
    Ok(evaluate(pong, &mut PolicyController::new(policy), stream, serves)?.misses)
}

/// Runs Algorithm 3 from `policy` and `dataset` under `config.rule`.
pub fn repair(
    pong: &PongConfig,
    mut policy: Policy,
    mut dataset: Dataset,
    config: &RepairConfig,
    on_round: &mut dyn FnMut(&RoundReport),
) -> Result<RepairOutcome, RepairError> {
    config.verify.validate()?;
    let anchored = config.rule == RepairRule::Anchored;
    let mut rng =
        ChaCha8Rng::seed_from_u64(SeedStream::new(config.seed, Purpose::Noise).serve_seed(2));
    let mut diagnoser = Diagnoser::new(pong.clone(), config.diagnosis.clone())?;
    let mut scratch = ForwardScratch::default();
    // Observations of the pairs taken out of the queries (the anchored rule's benign pairs).
    let mut excluded = BTreeSet::new();
    let queries_of = |d: &Dataset, excluded: &BTreeSet<_>| {
        Dataset::from_labels(d.without(excluded).cloned().collect())
    };
    let mut queries = queries_of(&dataset, &excluded);
    let mut before = None;
    let mut rounds = Vec::new();
    let mut misses = if anchored { Some(validation_misses(pong, &policy, config)?) } else { None };
    let mut results = verify_dataset(pong, &policy, &queries, &config.verify, &|_| {})?;
    for round in 1..=config.rounds {
        let started = std::time::Instant::now();
        before.get_or_insert_with(|| results.clone());
        let summary = VerifySummary::of(&results);
        if summary.genuine == 0 {
            break;
        }
        let (mut added, mut removed, mut excluded_now, mut unavoidable) = (0, 0, 0, 0);
        let mut fixes = Vec::new();
        for r in &results {
            let Verdict::Counterexample { state, class, .. } = &r.verdict else { continue };
            match class {
                CounterexampleClass::Benign if anchored => {
                    excluded_now += usize::from(excluded.insert(observation_bits(&r.state)));
                }
                CounterexampleClass::Benign => removed += dataset.remove_state(&r.state),
                CounterexampleClass::FloatArtifact => {}
                CounterexampleClass::Genuine => {
                    let failure =
                        counterexample_failure(pong, &policy, state, r.index as u64, &mut scratch);
                    let d = diagnoser.diagnose(&policy, &failure, LabelSource::Counterexample)?;
                    if d.unavoidable() {
                        unavoidable += 1;
                    }
                    let mut labels = d.labels.clone();
                    if anchored {
                        labels.extend(counterexample_label(&failure, &d, r.index));
                    }
                    fixes.push(labels);
                }
            }
        }
        for labels in &fixes {
            added += dataset.aggregate(labels, config.max_labels).added;
        }
        queries = queries_of(&dataset, &excluded);
        let version = policy.version;
        let mut fitted = if anchored {
            let mut training = dataset.clone();
            let pairs =
                distillation_pairs(pong, &policy, config.anchor.distill_serves, config.seed);
            training.aggregate(pairs.labels(), usize::MAX);
            fit(policy.clone(), &training, &config.anchor.fit, &mut rng)
        } else {
            fit(policy.clone(), &dataset, &config.fit, &mut rng)
        };
        fitted.version = version + 1;
        let mut report = RoundReport {
            round,
            summary,
            unavoidable,
            labels_added: added,
            labels_removed: removed,
            queries_excluded: excluded_now,
            labels_total: dataset.len(),
            validation_misses: None,
            rejected: false,
            seconds: 0.0,
        };
        if let Some(old) = misses {
            let new = validation_misses(pong, &fitted, config)?;
            report.validation_misses = Some((old, new));
            report.rejected = new > old;
        }
        if !report.rejected {
            policy = fitted;
            misses = misses.and(report.validation_misses.map(|m| m.1));
            results = verify_dataset(pong, &policy, &queries, &config.verify, &|_| {})?;
        }
        report.seconds = started.elapsed().as_secs_f64();
        on_round(&report);
        let rejected = report.rejected;
        rounds.push(report);
        if rejected {
            break;
        }
    }
    let verified = VerifySummary::of(&results).genuine == 0;
    let before = before.unwrap_or_else(|| results.clone());
    if rounds.iter().any(|r| !r.rejected) {
        policy.info.insert("repaired_by".into(), "algorithm-3".into());
    }
    Ok(RepairOutcome { policy, dataset, queries, rounds, before, after: results, verified })
}
