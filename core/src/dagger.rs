//! Algorithm 1: DAgger with the diagnosis expert.
//!
//! Each iteration: play the current policy (greedy) on fresh training serves until
//! `failures_per_iteration` misses are collected or `max_serves_per_iteration` are played;
//! diagnose every miss (Algorithm 2, in parallel over `threads`); aggregate the labels into D;
//! retrain on all of D with cross-entropy; measure the new policy on a fixed validation set and
//! keep the best (ties go to the later policy, which has learnt from more failures). Stop when
//! an iteration's fresh serves contain no miss at all (so the policy misses less than about one
//! in `max_serves_per_iteration`), when D is full, or after `max_iterations`. Zero validation
//! misses alone is not a stopping point: it happens by luck well before the policy is that good.
//!
//! Retraining continues from the current policy rather than from scratch: D holds labels only
//! for states near failures, and the policy's behaviour everywhere else (most serves it already
//! returns) is knowledge D does not contain; restarting from random weights would throw it
//! away. Training from scratch is available ([`RetrainFrom::Scratch`]) for comparison.
//!
//! Sample accounting: `labels` is |D|; `rollout_steps` are the ticks of the serves played to
//! find failures; `diagnosis_steps` every tick the search simulated; `validation_steps` the
//! ticks spent choosing the best policy. Their sum is the method's total simulator use.

use ndarray::Array2;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::controllers::PolicyController;
use crate::dataset::{Dataset, LabelSource};
use crate::diagnosis::{Diagnoser, Diagnosis, DiagnosisConfig, DiagnosisCost, DiagnosisError};
use crate::eval::{evaluate, EvalReport};
use crate::policy::{Adam, Policy, PolicyError, DEFAULT_HIDDEN};
use crate::pong::{Outcome, PongConfig, PongError, OBS_DIM};
use crate::seeds::{Purpose, SeedStream};
use crate::trajectory::{record_serve, Trajectory};

/// Where retraining starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum RetrainFrom {
    /// Fine-tune the current policy on D (default).
    Current,
    /// Fresh random weights every iteration.
    Scratch,
}

/// Supervised training on D.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// Passes over D per retraining.
    pub epochs: usize,
    /// Labels per gradient step.
    pub batch_size: usize,
    /// Adam step size.
    pub learning_rate: f32,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig { epochs: 40, batch_size: 64, learning_rate: 1e-3 }
    }
}

/// Settings of a DAgger run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DaggerConfig {
    /// Seed of the training serves and of minibatch shuffling.
    pub seed: u64,
    /// Largest |D| (expert labels); a diagnosis that would overflow it is not added.
    pub max_labels: usize,
    /// Iterations at most.
    pub max_iterations: usize,
    /// Misses to collect per iteration.
    pub failures_per_iteration: usize,
    /// Serves to play per iteration at most while collecting misses.
    pub max_serves_per_iteration: u64,
    /// Serves of the fixed validation set that picks the best policy.
    pub validation_serves: u64,
    /// Diagnosis settings.
    pub diagnosis: DiagnosisConfig,
    /// Supervised training settings.
    pub fit: FitConfig,
    /// Where retraining starts.
    pub retrain_from: RetrainFrom,
    /// Threads for diagnosis.
    pub threads: usize,
}

impl Default for DaggerConfig {
    fn default() -> Self {
        DaggerConfig {
            seed: 0,
            max_labels: 5_000,
            max_iterations: 40,
            failures_per_iteration: 40,
            max_serves_per_iteration: 100_000,
            validation_serves: 10_000,
            diagnosis: DiagnosisConfig::default(),
            fit: FitConfig::default(),
            retrain_from: RetrainFrom::Current,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// Why a DAgger run stopped or failed.
#[derive(Debug, thiserror::Error)]
pub enum DaggerError {
    /// A setting is out of range.
    #[error("invalid DAgger setting: {0}")]
    Config(String),
    /// Diagnosis failed.
    #[error(transparent)]
    Diagnosis(#[from] DiagnosisError),
    /// The game configuration is invalid.
    #[error(transparent)]
    Pong(#[from] PongError),
    /// A policy could not be built.
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// Why the run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StopReason {
    /// The current policy missed none of the serves played in an iteration.
    NoFailuresFound,
    /// D reached `max_labels`.
    DatasetFull,
    /// `max_iterations` ran.
    IterationLimit,
    /// The missed serves of a certification's failing boxes were diagnosed and fitted (the
    /// pipeline's one DAgger iteration after a certification).
    CertificateFailures,
}

/// Figures of one iteration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IterationReport {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Serves played to find failures.
    pub serves: u64,
    /// Misses among them.
    pub failures: usize,
    /// Failures the search could not correct.
    pub unavoidable: usize,
    /// Labels added to D.
    pub labels_added: usize,
    /// |D| after aggregation.
    pub labels_total: usize,
    /// Ticks of the serves played.
    pub rollout_steps: u64,
    /// Cost of this iteration's diagnoses.
    pub diagnosis: DiagnosisCost,
    /// Validation misses of the retrained policy.
    pub validation_misses: u64,
    /// Whether it is the best so far.
    pub best: bool,
    /// Every simulator tick of the run so far (rollouts, diagnosis, validation).
    pub simulator_steps_so_far: u64,
}

/// The rollout that ended a run by finding no failure: it trains nothing, so no
/// [`IterationReport`] holds it, but its ticks count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CleanRollout {
    /// Serves played.
    pub serves: u64,
    /// Their ticks.
    pub rollout_steps: u64,
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct DaggerOutcome {
    /// The best policy on validation.
    pub policy: Policy,
    /// The iteration whose retrained policy `policy` is (0: the initial policy). It can be
    /// earlier than the last: a later retraining may validate worse.
    pub returned_iteration: usize,
    /// D at the end.
    pub dataset: Dataset,
    /// Per-iteration figures.
    pub iterations: Vec<IterationReport>,
    /// Validation result of the initial policy.
    pub initial_validation: EvalReport,
    /// Validation result of the best policy.
    pub best_validation: EvalReport,
    /// Why the run ended.
    pub stop: StopReason,
    /// The rollout that found no failure, when that ended the run.
    pub clean_rollout: Option<CleanRollout>,
    /// Sample accounting over the whole run: the iterations' figures plus the clean rollout.
    pub totals: Totals,
}

/// Everything the run simulated and labelled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    /// |D| at the end.
    pub labels: usize,
    /// Serves played to find failures.
    pub serves: u64,
    /// Failures diagnosed.
    pub failures: u64,
    /// Failures found unavoidable.
    pub unavoidable: u64,
    /// Ticks of the serves played.
    pub rollout_steps: u64,
    /// Ticks simulated by diagnosis.
    pub diagnosis_steps: u64,
    /// Ticks spent on validation.
    pub validation_steps: u64,
    /// Z3 checks made by diagnosis.
    pub smt_checks: u64,
}

impl Totals {
    /// All simulator ticks.
    pub fn all_steps(&self) -> u64 {
        self.rollout_steps + self.diagnosis_steps + self.validation_steps
    }
}

impl DaggerConfig {
    fn validate(&self) -> Result<(), DaggerError> {
        let bad = |m: &str| Err(DaggerError::Config(m.into()));
        if self.max_labels == 0
            || self.failures_per_iteration == 0
            || self.max_serves_per_iteration == 0
        {
            return bad("max_labels, failures_per_iteration and max_serves_per_iteration must be at least 1");
        }
        if self.validation_serves == 0 {
            return bad("validation_serves must be at least 1");
        }
        if self.fit.epochs == 0 || self.fit.batch_size == 0 {
            return bad("epochs and batch_size must be at least 1");
        }
        if !(self.fit.learning_rate.is_finite() && self.fit.learning_rate > 0.0) {
            return bad("learning_rate must be finite and > 0");
        }
        Ok(())
    }
}

/// `policy` on `config`'s validation serves (the set that picks the best policy).
pub fn validate(
    pong: &PongConfig,
    config: &DaggerConfig,
    policy: &Policy,
) -> Result<EvalReport, PongError> {
    let stream = SeedStream::new(config.seed, Purpose::Validation);
    evaluate(pong, &mut PolicyController::new(policy), stream, config.validation_serves)
}

/// Runs Algorithm 1 from `init`. `on_iteration` sees every iteration's figures and the
/// retrained policy.
pub fn train(
    pong: &PongConfig,
    config: &DaggerConfig,
    init: Policy,
    on_iteration: &mut dyn FnMut(&IterationReport, &Policy),
) -> Result<DaggerOutcome, DaggerError> {
    config.validate()?;
    let serves = SeedStream::new(config.seed, Purpose::Training);
    let mut rng =
        ChaCha8Rng::seed_from_u64(SeedStream::new(config.seed, Purpose::Noise).serve_seed(1));
    let mut totals = Totals::default();
    let initial_validation = validate(pong, config, &init)?;
    totals.validation_steps += initial_validation.steps;
    let mut best = (init.clone(), initial_validation.clone(), 0);
    let mut policy = init;
    let mut dataset = Dataset::new();
    let mut iterations = Vec::new();
    let mut next_serve = 0u64;
    let mut stop = StopReason::IterationLimit;
    let mut clean_rollout = None;
    for iteration in 1..=config.max_iterations {
        // 1. Roll out the current policy on fresh serves, keeping the misses.
        let (mut failures, mut played, mut rollout_steps) = (Vec::new(), 0u64, 0u64);
        while failures.len() < config.failures_per_iteration
            && played < config.max_serves_per_iteration
        {
            let seed = serves.serve_seed(next_serve);
            let (trajectory, outcome) = record_serve(pong, &policy, seed, next_serve);
            next_serve += 1;
            played += 1;
            rollout_steps += trajectory.actions.len() as u64;
            if outcome == Outcome::Missed {
                failures.push(trajectory);
            }
        }
        totals.serves += played;
        totals.rollout_steps += rollout_steps;
        if failures.is_empty() {
            stop = StopReason::NoFailuresFound;
            clean_rollout = Some(CleanRollout { serves: played, rollout_steps });
            break;
        }
        // 2. Diagnose every failure; 3. aggregate.
        let diagnoses = diagnose_all(pong, &config.diagnosis, &policy, &failures, config.threads)?;
        let mut cost = DiagnosisCost::default();
        let (mut added, mut unavoidable, mut full) = (0, 0, false);
        for d in &diagnoses {
            cost.add(&d.cost);
            if d.unavoidable() {
                unavoidable += 1;
                continue;
            }
            let result = dataset.aggregate(&d.labels, config.max_labels);
            added += result.added;
            full |= result.refused_for_capacity;
        }
        totals.failures += failures.len() as u64;
        totals.unavoidable += unavoidable as u64;
        totals.diagnosis_steps += cost.sim_steps;
        totals.smt_checks += cost.smt_checks;
        // 4. Retrain on all of D; 5. validate and keep the best.
        if added > 0 {
            let start = match config.retrain_from {
                RetrainFrom::Current => policy.clone(),
                RetrainFrom::Scratch => Policy::new_random(
                    pong,
                    &hidden_of(&policy),
                    SeedStream::new(config.seed, Purpose::Noise).serve_seed(100 + iteration as u64),
                )?,
            };
            let version = policy.version;
            policy = fit(start, &dataset, &config.fit, &mut rng);
            policy.version = version + 1;
        }
        let report = validate(pong, config, &policy)?;
        totals.validation_steps += report.steps;
        let is_best = added > 0 && report.misses <= best.1.misses;
        if is_best {
            best = (policy.clone(), report.clone(), iteration);
        }
        let summary = IterationReport {
            iteration,
            serves: played,
            failures: failures.len(),
            unavoidable,
            labels_added: added,
            labels_total: dataset.len(),
            rollout_steps,
            diagnosis: cost,
            validation_misses: report.misses,
            best: is_best,
            simulator_steps_so_far: totals.all_steps(),
        };
        on_iteration(&summary, &policy);
        iterations.push(summary);
        if full {
            stop = StopReason::DatasetFull;
            break;
        }
    }
    totals.labels = dataset.len();
    let (mut policy, best_validation, returned_iteration) = best;
    policy.info.insert("trained_by".into(), "dagger".into());
    policy.info.insert("expert_labels".into(), dataset.len().into());
    Ok(DaggerOutcome {
        policy,
        returned_iteration,
        dataset,
        iterations,
        initial_validation,
        best_validation,
        stop,
        clean_rollout,
        totals,
    })
}

fn hidden_of(policy: &Policy) -> Vec<usize> {
    match policy.net.hidden_sizes() {
        sizes if sizes.is_empty() => DEFAULT_HIDDEN.to_vec(),
        sizes => sizes,
    }
}

/// Diagnoses `failures` on up to `threads` threads (one Z3 solver each); results keep the
/// input order, so the run does not depend on scheduling.
pub fn diagnose_all(
    pong: &PongConfig,
    settings: &DiagnosisConfig,
    policy: &Policy,
    failures: &[Trajectory],
    threads: usize,
) -> Result<Vec<Diagnosis>, DiagnosisError> {
    let threads = threads.clamp(1, failures.len().max(1));
    let chunk = failures.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let workers: Vec<_> = failures
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || -> Result<Vec<Diagnosis>, DiagnosisError> {
                    let mut diagnoser = Diagnoser::new(pong.clone(), settings.clone())?;
                    part.iter()
                        .map(|f| diagnoser.diagnose(policy, f, LabelSource::Rollout))
                        .collect()
                })
            })
            .collect();
        let mut all = Vec::with_capacity(failures.len());
        for worker in workers {
            match worker.join() {
                Ok(result) => all.extend(result?),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        Ok(all)
    })
}

/// Supervised cross-entropy training of `policy` on D with shuffled minibatches.
pub fn fit(
    mut policy: Policy,
    dataset: &Dataset,
    config: &FitConfig,
    rng: &mut ChaCha8Rng,
) -> Policy {
    let labels = dataset.labels();
    if labels.is_empty() {
        return policy;
    }
    let mut optimiser = Adam::new(&policy.net, config.learning_rate);
    let mut order: Vec<usize> = (0..labels.len()).collect();
    let mut x = Array2::<f32>::zeros((config.batch_size, OBS_DIM));
    for _ in 0..config.epochs {
        order.shuffle(rng);
        for batch in order.chunks(config.batch_size) {
            let rows = batch.len();
            if x.nrows() != rows {
                x = Array2::zeros((rows, OBS_DIM));
            }
            let mut actions = Vec::with_capacity(rows);
            for (r, &i) in batch.iter().enumerate() {
                for (d, v) in labels[i].state.observation().into_iter().enumerate() {
                    x[(r, d)] = v;
                }
                actions.push(labels[i].action.index());
            }
            let weights = vec![1.0; rows];
            let (_, grads) = policy.net.weighted_cross_entropy(x.view(), &actions, &weights);
            optimiser.step(&mut policy.net, &grads);
        }
    }
    policy
}
