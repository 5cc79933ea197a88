//! The learner of the distributed pipeline as a state machine: messages from simulators,
//! diagnosers and verifiers go in, commands (publish the policy, publish D for a verification
//! round, finished) come out. It runs the same algorithms as the offline commands — the
//! REINFORCE learner, DAgger's aggregation, fit and validation (Algorithm 1), and Algorithm 3's
//! rounds — but its data arrive over the network, in any order, possibly twice.
//!
//! Phases:
//! 1. **REINFORCE** until the simulators' trajectories add up to the warm-up budget of ticks.
//!    Actors sample from the policy; each simulator plays one update's worth of serves per
//!    policy version, so the learner's data come from the policy it updates.
//! 2. **DAgger.** Each iteration fixes a policy version. Simulators play it greedily, each at
//!    most `max_serves_per_iteration` serves and `failures_per_iteration` misses per version.
//!    The iteration closes once `failures_per_iteration` failure events of that version have
//!    come (or its serve quota was played) and every one of them has been diagnosed. Labels of any
//!    diagnosis join D when they arrive. The policy is then fitted on D and validated in
//!    process, and the best one on validation is kept. DAgger ends when a version plays its
//!    full serve quota without a single miss, or at the iteration or label limit.
//! 3. **Verification.** Round r publishes the queries (D, less the pairs excluded so far) and
//!    the policy. Each verifier answers its share and reports it. Diagnosers answer every
//!    genuine counterexample with labels and every benign one with a removal. Once every share
//!    and every answer is in, the round stops if nothing genuine was found or the round limit
//!    is reached; otherwise the repair of [`crate::verify::repair`]'s anchored rule follows:
//!    benign pairs leave the queries but stay in D, the labels join D, the policy is refitted
//!    near itself (the anchor's fit, with its own actions on its rollouts as extra pairs), and
//!    the refit replaces it only if it misses no more validation serves; a refused refit ends
//!    verification with the policy of the round. As there, the last round verifies the policy
//!    that is returned.
//! 4. **Certification** ([`certification`]) of the policy verification hands on.
//!
//! A late answer (one about an older version) still contributes its labels but does not
//! count toward the current iteration; a duplicate (same producer and sequence) is dropped.

use std::collections::{BTreeMap, BTreeSet};

pub mod book;
pub mod certification;
mod checkpoint;
mod gate;
pub mod intake;
pub mod metrics;
pub mod pace;
pub mod sequential;
pub mod table;
use certification::{Assignment, CertificationConfig, CertificationSummary, Stage};
pub use checkpoint::CheckpointError;
pub use gate::{Directive, Gate};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dagger::{fit, DaggerConfig, StopReason, Totals};
use crate::dataset::{observation_bits, Dataset, ExpertLabel, LabelSource};
use crate::delivery::{Arrival, MessageKey, SequenceTracker};
use crate::eval::EvalReport;
use crate::policy::Policy;
use crate::pong::{Outcome, PongConfig, PongError, PongState, OBS_DIM};
use crate::reinforce::{self, ReinforceConfig, ReinforceError, UpdateStats};
use crate::seeds::{Purpose, SeedStream};
use crate::trajectory::{Trajectory, TrajectoryError};
use crate::verify::repair::{distillation_pairs, RepairConfig};
use crate::verify::VerifySummary;

/// The learner's phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Policy-gradient warm-up.
    Reinforce,
    /// DAgger iterations (Algorithm 1).
    Dagger,
    /// Verification and repair rounds (Algorithm 3).
    Verify,
    /// Certification of the final policy over the whole serve space.
    Certify,
    /// Finished.
    Done,
}

impl Phase {
    /// The phase named `name` on the status topic.
    pub fn from_name(name: &str) -> Option<Phase> {
        [Phase::Reinforce, Phase::Dagger, Phase::Verify, Phase::Certify, Phase::Done]
            .into_iter()
            .find(|p| p.as_str() == name)
    }

    /// The name used on the status topic (`PipelineStatus.phase`).
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Reinforce => "reinforce",
            Phase::Dagger => "dagger",
            Phase::Verify => "verify",
            Phase::Certify => "certify",
            Phase::Done => "done",
        }
    }
}

/// Settings of a pipeline run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PipelineConfig {
    /// REINFORCE warm-up (`env_steps` is the budget; 0 skips it, for a given initial policy).
    pub reinforce: ReinforceConfig,
    /// DAgger settings (the seed, limits, validation set and fit; diagnosis runs elsewhere).
    pub dagger: DaggerConfig,
    /// Verification rounds (`rounds` repairs at most) and the fit after each.
    pub repair: RepairConfig,
    /// Certification of the final policy (a budget of 0 skips it).
    #[serde(default)]
    pub certification: CertificationConfig,
    /// Only certify the initial policy: no training, one certification, then done.
    #[serde(default)]
    pub certify_only: bool,
    /// Train in a stricter game: a return needs the ball within the paddle's half width less
    /// this margin (REINFORCE, DAgger's outcome checks and validation, and repair); the
    /// certificate is about the game itself.
    #[serde(default)]
    pub catch_margin: f32,
}

impl PipelineConfig {
    /// The game training plays: `pong` with [`PipelineConfig::catch_margin`].
    pub fn training_game(&self, pong: &PongConfig) -> Result<PongConfig, PongError> {
        pong.with_catch_margin(self.catch_margin)
    }
}

/// What the node must do after an event.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Publish [`Learner::policy`] (it has a new version).
    PublishPolicy,
    /// Publish [`Learner::dataset`] for verification round [`Learner::round`].
    PublishDataset,
    /// Send a verifier a box of the serve space to certify.
    SendTask(Assignment),
    /// Only the phase changed: save the state and publish the status.
    PublishStatus,
    /// Publish these missed serves (of failing boxes of the certificate) as failure events
    /// for the diagnosers, each trajectory under its key's id.
    PublishFailures(Vec<(MessageKey, Trajectory)>),
    /// The run is over: save the results and stop.
    Finished,
}

/// Why an input was refused.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A setting is out of range.
    #[error("invalid pipeline setting: {0}")]
    Config(String),
    /// A trajectory does not replay.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// A trajectory claims a different outcome than its replay gives.
    #[error("trajectory {key} claims outcome {claimed:?} but replays to {replayed:?}")]
    OutcomeMismatch {
        /// The trajectory message.
        key: MessageKey,
        /// What the message says.
        claimed: Outcome,
        /// What the replay gives.
        replayed: Outcome,
    },
    /// A verification report that cannot be part of the current round.
    #[error("verification report from worker {worker} of {workers}: {reason}")]
    Report {
        /// Its worker index.
        worker: u32,
        /// Its worker count.
        workers: u32,
        /// What is wrong.
        reason: String,
    },
    /// The game configuration is invalid.
    #[error(transparent)]
    Pong(#[from] PongError),
    /// REINFORCE could not start.
    #[error(transparent)]
    Reinforce(#[from] ReinforceError),
    /// A certification result that cannot be taken.
    #[error("certification result refused: {0}")]
    Certification(#[from] crate::certify::pool::Refusal),
}

/// A diagnoser's answer to one failure or genuine counterexample.
#[derive(Clone, Debug, PartialEq)]
pub struct DiagnosisAnswer {
    /// The diagnosed message (trajectory or counterexample).
    pub failure: MessageKey,
    /// The policy that failed.
    pub policy_version: u64,
    /// Rollout failure or counterexample.
    pub source: LabelSource,
    /// The labels (empty if unavoidable).
    pub labels: Vec<ExpertLabel>,
    /// Simulator ticks the search used.
    pub sim_steps: u64,
    /// Z3 checks the search made.
    pub smt_checks: u64,
}

/// A diagnoser's answer to a benign counterexample: remove its pair from D.
#[derive(Clone, Debug, PartialEq)]
pub struct Removal {
    /// The counterexample message.
    pub counterexample: MessageKey,
    /// The verified policy.
    pub policy_version: u64,
    /// The expert state to remove.
    pub state: PongState,
}

/// One verifier's share of a round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShareReport {
    /// The verified policy.
    pub policy_version: u64,
    /// The round.
    pub round: u32,
    /// The worker, from 0.
    pub worker: u32,
    /// Workers in the round.
    pub workers: u32,
    /// The queries it answered.
    pub query_indices: Vec<u32>,
    /// Its counts.
    pub summary: VerifySummary,
}

/// Figures of one DAgger iteration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// 1-based iteration.
    pub iteration: usize,
    /// The policy version played.
    pub policy_version: u64,
    /// Serves of that version seen.
    pub serves: u64,
    /// Misses among them.
    pub failures: usize,
    /// Misses closed without a diagnosis (timeout).
    pub undiagnosed: usize,
    /// |D| after the iteration.
    pub labels_total: usize,
    /// Validation misses of the fitted policy.
    pub validation_misses: u64,
}

/// Figures of one verification round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    /// 1-based round.
    pub round: u32,
    /// The verified policy version.
    pub policy_version: u64,
    /// |D| verified.
    pub queries: usize,
    /// Counts over all shares.
    pub summary: VerifySummary,
    /// Verifiers that shared the round.
    pub workers: u32,
    /// Counterexample answers that never came (timeout).
    pub unanswered: usize,
    /// Labels the repair after it added (0 for the last round).
    pub labels_added: usize,
    /// Pairs the repair took out of the queries for benign counterexamples (they stay in D).
    #[serde(default)]
    pub queries_excluded: usize,
    /// Validation misses of the policy the repair after this round fitted.
    pub repaired_validation_misses: Option<u64>,
    /// Whether that repair was refused for missing more validation serves than the policy
    /// verified in this round (verification then ends with this round's policy).
    pub repair_rejected: bool,
}

/// The policy DAgger hands to verification.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandedOn {
    /// The version that played a whole serve quota without a miss.
    Clean,
    /// The best on validation (no version played clean, or one validated better than it).
    BestOnValidation,
}

/// Everything a run measured, for the learner's report file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PipelineReport {
    /// The learner's settings (in [`Learner::report`]; a checkpoint holds them apart).
    #[serde(default, skip_deserializing)]
    pub config: Option<PipelineConfig>,
    /// The phase reached.
    pub phase: Phase,
    /// REINFORCE totals.
    pub reinforce: UpdateStats,
    /// Validation of the policy that entered DAgger.
    pub initial_validation: Option<EvalReport>,
    /// DAgger iterations.
    pub iterations: Vec<IterationRecord>,
    /// DAgger's simulator and label accounting.
    pub dagger_totals: Totals,
    /// Validation of the policy DAgger handed to verification.
    pub dagger_validation: Option<EvalReport>,
    /// Why DAgger ended (absent until it has).
    #[serde(default)]
    pub dagger_stop: Option<StopReason>,
    /// Which policy DAgger handed to verification (absent until it has).
    #[serde(default)]
    pub dagger_handed_on: Option<HandedOn>,
    /// Verification rounds.
    pub rounds: Vec<RoundRecord>,
    /// Validation of the final policy.
    pub final_validation: Option<EvalReport>,
    /// Whether the last round found no genuine counterexample.
    pub verified: bool,
    /// Each certification of a policy DAgger and verification handed on, in order; the last
    /// is the final policy's.
    #[serde(default)]
    pub certifications: Vec<CertificationSummary>,
    /// The version the run ended with after certification: the best certified one.
    #[serde(default)]
    pub certified_version: Option<u64>,
    /// Duplicated messages dropped.
    pub duplicates: u64,
    /// Answers that came after their iteration or round closed: a diagnosis of a missed
    /// serve still gives D its labels (held through a verification round, whose queries D
    /// fixes), any other such answer changes nothing.
    pub late_answers: u64,
    /// Labels of late diagnoses that joined D.
    #[serde(default)]
    pub late_labels: usize,
    /// Failure events about DAgger's policies (each one a failure to diagnose).
    pub failures_seen: u64,
    /// Answers about a failure or counterexample that had been answered already (work done
    /// twice: must stay 0 when diagnosers share work correctly).
    pub answered_twice: u64,
    /// Answers (diagnoses, removals, share reports) per producer.
    pub answers_by_producer: BTreeMap<String, u64>,
    /// Per input topic, sequence numbers skipped over and not (yet) arrived: messages lost,
    /// unless still in flight.
    pub missing_sequences: BTreeMap<String, u64>,
}

/// The answer topics, each with its own sequence numbers.
#[derive(Clone, Copy)]
enum Topic {
    Diagnoses,
    Removals,
    Reports,
    Results,
}

/// The learner's state.
pub struct Learner {
    /// The game certified.
    pong: PongConfig,
    /// The game trained in ([`PipelineConfig::training_game`]).
    training: PongConfig,
    config: PipelineConfig,
    phase: Phase,
    policy: Policy,
    reinforce: reinforce::Learner,
    dataset: Dataset,
    rng: ChaCha8Rng,
    // Sequences are per producer and topic: one tracker per topic.
    trajectories: SequenceTracker,
    failures: SequenceTracker,
    diagnoses: SequenceTracker,
    removals_seen: SequenceTracker,
    reports: SequenceTracker,
    // DAgger
    iteration: usize,
    serves_at_version: u64,
    /// Misses among those serves (from the trajectories).
    missed_serves_at_version: u64,
    /// The failure events of the current version (trajectory ids), each awaiting a diagnosis.
    misses_at_version: BTreeSet<MessageKey>,
    diagnosed: BTreeSet<MessageKey>,
    best: Option<(Policy, EvalReport)>,
    dagger_policy: Option<Policy>,
    // Verification
    round: u32,
    shares: BTreeMap<u32, ShareReport>,
    answered: BTreeMap<MessageKey, Vec<ExpertLabel>>,
    removals: BTreeMap<MessageKey, PongState>,
    /// Observations of the pairs of D that are no longer queries (benign counterexamples).
    excluded: BTreeSet<[u32; OBS_DIM]>,
    first_dagger_version: Option<u64>,
    everything_answered: BTreeSet<MessageKey>,
    /// Labels of missed serves diagnosed during verification (one batch per diagnosis), for D
    /// once verification is over.
    held_labels: Vec<Vec<ExpertLabel>>,
    /// The simulators' failure events of DAgger's versions not yet diagnosed (trajectory ids):
    /// the run finishes only once they are, or after the answer timeout.
    undiagnosed: BTreeSet<MessageKey>,
    /// Done, but waiting for those diagnoses before it says `Finished`.
    finishing: bool,
    // Certification (not checkpointed: a restarted learner certifies again)
    certification: Option<Stage>,
    /// The best certification so far, with its policy (the run ends with it).
    best_certified: Option<(Policy, Stage, CertificationSummary)>,
    /// Serves of the last certificate's failing boxes, replayed after each refit
    /// ([`certification::REFIT_PROBES`] at most).
    certificate_probes: Vec<[f32; 4]>,
    /// Refits left before the refit policy is certified again.
    refits_left: usize,
    /// The producer name of the learner's own messages (failure events of failing serves).
    producer: String,
    /// Failure events of failing serves published so far.
    failures_published: u64,
    requests: SequenceTracker,
    results: SequenceTracker,
    report: PipelineReport,
}

impl Learner {
    /// A learner starting from `init`: in REINFORCE if the warm-up budget is positive, else in
    /// DAgger. Call [`Learner::start`] for the first commands.
    pub fn new(
        pong: PongConfig,
        config: PipelineConfig,
        init: Policy,
    ) -> Result<Learner, PipelineError> {
        let d = &config.dagger;
        if d.failures_per_iteration == 0 || d.max_serves_per_iteration == 0 || d.max_labels == 0 {
            return Err(PipelineError::Config(
                "failures_per_iteration, serves_per_iteration and max_labels must be at least 1"
                    .into(),
            ));
        }
        if d.validation_serves == 0 {
            return Err(PipelineError::Config("validation_serves must be at least 1".into()));
        }
        config.repair.verify.validate().map_err(|e| PipelineError::Config(e.to_string()))?;
        let training = config
            .training_game(&pong)
            .map_err(|e| PipelineError::Config(format!("catch_margin: {e}")))?;
        config.certification.validate().map_err(PipelineError::Config)?;
        if let Some(region) = config.certification.region {
            let space = crate::certify::ServeSpace::of(&pong);
            space
                .region(&[region.lo, region.hi].concat())
                .map_err(|e| PipelineError::Config(format!("certification region: {e}")))?;
        }
        if config.certify_only && config.certification.budget_seconds <= 0.0 {
            return Err(PipelineError::Config(
                "certify_only needs a positive certification budget".into(),
            ));
        }
        let reinforce = reinforce::Learner::new(&init, &config.reinforce)?;
        let rng = ChaCha8Rng::seed_from_u64(
            SeedStream::new(config.dagger.seed, Purpose::Noise).serve_seed(1),
        );
        let phase = match (config.certify_only, config.reinforce.env_steps) {
            (true, _) => Phase::Certify,
            (false, 0) => Phase::Dagger,
            (false, _) => Phase::Reinforce,
        };
        Ok(Learner {
            pong,
            training,
            config,
            phase,
            policy: init,
            reinforce,
            dataset: Dataset::new(),
            rng,
            trajectories: SequenceTracker::new(),
            failures: SequenceTracker::new(),
            diagnoses: SequenceTracker::new(),
            removals_seen: SequenceTracker::new(),
            reports: SequenceTracker::new(),
            iteration: 1,
            serves_at_version: 0,
            missed_serves_at_version: 0,
            misses_at_version: BTreeSet::new(),
            diagnosed: BTreeSet::new(),
            best: None,
            dagger_policy: None,
            round: 0,
            shares: BTreeMap::new(),
            answered: BTreeMap::new(),
            removals: BTreeMap::new(),
            excluded: BTreeSet::new(),
            report: PipelineReport {
                config: None,
                phase,
                reinforce: UpdateStats::default(),
                initial_validation: None,
                iterations: Vec::new(),
                dagger_totals: Totals::default(),
                dagger_validation: None,
                dagger_stop: None,
                dagger_handed_on: None,
                rounds: Vec::new(),
                final_validation: None,
                verified: false,
                certifications: Vec::new(),
                certified_version: None,
                duplicates: 0,
                late_answers: 0,
                late_labels: 0,
                failures_seen: 0,
                answered_twice: 0,
                answers_by_producer: BTreeMap::new(),
                missing_sequences: BTreeMap::new(),
            },
            first_dagger_version: None,
            everything_answered: BTreeSet::new(),
            held_labels: Vec::new(),
            undiagnosed: BTreeSet::new(),
            finishing: false,
            certification: None,
            best_certified: None,
            certificate_probes: Vec::new(),
            refits_left: 0,
            producer: "/learner".into(),
            failures_published: 0,
            requests: SequenceTracker::new(),
            results: SequenceTracker::new(),
        })
    }

    /// The commands to run before any message: publish the initial policy (validated first if
    /// DAgger starts right away).
    pub fn start(&mut self) -> Result<Vec<Command>, PipelineError> {
        if self.phase == Phase::Dagger {
            self.enter_dagger()?;
        }
        Ok(vec![Command::PublishPolicy])
    }

    /// The first commands of a learner restored from a checkpoint: publish the policy again
    /// (and D, in a verification round), since the publications of the killed learner went with
    /// it. Verifiers skip a round they verified already.
    pub fn resume(&self) -> Vec<Command> {
        match self.phase {
            Phase::Verify => vec![Command::PublishPolicy, Command::PublishDataset],
            _ => vec![Command::PublishPolicy],
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The policy the pipeline currently plays (and, when done, its result).
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The policy DAgger handed to verification, once there.
    pub fn dagger_policy(&self) -> Option<&Policy> {
        self.dagger_policy.as_ref()
    }

    /// D.
    pub fn dataset(&self) -> &Dataset {
        &self.dataset
    }

    /// The queries of the current verification round: the pairs of D not excluded for a
    /// benign counterexample.
    pub fn queries(&self) -> Vec<ExpertLabel> {
        self.dataset.without(&self.excluded).cloned().collect()
    }

    fn query_count(&self) -> usize {
        self.dataset.without(&self.excluded).count()
    }

    /// The DAgger iteration or verification round under way.
    pub fn iteration(&self) -> u32 {
        match self.phase {
            Phase::Verify | Phase::Certify | Phase::Done => self.round,
            _ => self.iteration as u32,
        }
    }

    /// The current verification round (0 before verification).
    pub fn round(&self) -> u32 {
        self.round
    }

    /// Serves and misses a simulator may play and report per policy version (0: no limit).
    /// In REINFORCE, one update's worth of serves per version keeps the data on-policy: without
    /// it, simulators outrun the learner and play policies many updates old, and REINFORCE
    /// learns far less per step than in process.
    pub fn quotas(&self) -> (u64, u32) {
        match self.phase {
            Phase::Reinforce => (self.config.reinforce.episodes_per_update as u64, 0),
            Phase::Dagger => (
                self.config.dagger.max_serves_per_iteration,
                self.config.dagger.failures_per_iteration as u32,
            ),
            _ => (0, 0),
        }
    }

    /// Environment ticks that reached the learner (REINFORCE and DAgger rollouts) plus those
    /// diagnosis and validation used.
    pub fn env_steps(&self) -> u64 {
        self.report.reinforce.env_steps + self.report.dagger_totals.all_steps()
    }

    /// The latest validation miss rate.
    pub fn validation_miss_rate(&self) -> Option<f64> {
        self.report
            .final_validation
            .as_ref()
            .or(self.best.as_ref().map(|b| &b.1))
            .or(self.report.initial_validation.as_ref())
            .map(|r| r.miss_rate)
    }

    /// Misses of the current version still waiting for a diagnosis, and verification shares
    /// and counterexample answers still missing (for status lines and timeouts).
    pub fn waiting_for(&self) -> String {
        match self.phase {
            Phase::Dagger => {
                let pending =
                    self.misses_at_version.iter().filter(|k| !self.diagnosed.contains(k)).count();
                format!(
                    "version {}: {} serves, {} misses, {pending} awaiting diagnosis",
                    self.policy.version,
                    self.serves_at_version,
                    self.misses_at_version.len()
                )
            }
            Phase::Verify => {
                let needed: usize =
                    self.shares.values().map(|s| s.summary.genuine + s.summary.benign).sum();
                format!(
                    "round {}: {} shares reported, {}/{needed} counterexample answers",
                    self.round,
                    self.shares.len(),
                    self.answered.len() + self.removals.len()
                )
            }
            Phase::Certify => self.certification_waiting_for(),
            Phase::Done if self.finishing => {
                format!("done: {} failures awaiting diagnosis", self.undiagnosed.len())
            }
            _ => String::new(),
        }
    }

    /// A cursor past the metrics of the run so far ([`metrics`]): a learner resumed from a
    /// checkpoint writes only what it adds.
    pub fn metrics_cursor(&self) -> metrics::MetricsCursor {
        metrics::MetricsCursor::past(&self.report)
    }

    /// The metric records the run gained since `cursor` last moved, stamped `unix_s` (call it
    /// after every input: see [`metrics::MetricsCursor::advance`]).
    pub fn new_metrics(
        &self,
        cursor: &mut metrics::MetricsCursor,
        unix_s: f64,
    ) -> Vec<metrics::MetricRecord> {
        cursor.advance(&self.report, unix_s)
    }

    /// The run's figures so far.
    pub fn report(&self) -> PipelineReport {
        let mut r = self.report.clone();
        r.config = Some(self.config.clone());
        r.phase = self.phase;
        for (topic, tracker) in [
            ("trajectories", &self.trajectories),
            ("failures", &self.failures),
            ("expert_labels", &self.diagnoses),
            ("dataset_edits", &self.removals_seen),
            ("verification_reports", &self.reports),
            ("certification_requests", &self.requests),
            ("certification_results", &self.results),
        ] {
            let missing: u64 = tracker.producers().map(|p| tracker.missing(p)).sum();
            r.missing_sequences.insert(topic.into(), missing);
        }
        r.dagger_totals.labels = self.dataset.len();
        r
    }

    /// A finished serve from a simulator (`claimed`: the outcome its message states).
    pub fn on_trajectory(
        &mut self,
        key: &MessageKey,
        trajectory: &Trajectory,
        claimed: Outcome,
    ) -> Result<Vec<Command>, PipelineError> {
        if self.trajectories.accept(key) == Arrival::Duplicate {
            self.report.duplicates += 1;
            return Ok(Vec::new());
        }
        let replayed = trajectory.replay(&self.training)?.outcome;
        if replayed != claimed {
            return Err(PipelineError::OutcomeMismatch { key: key.clone(), claimed, replayed });
        }
        match self.phase {
            Phase::Reinforce => {
                self.reinforce.push_trajectory(&self.training, trajectory)?;
                let mut commands = Vec::new();
                if self.reinforce.maybe_update(&mut self.policy).is_some() {
                    commands.push(Command::PublishPolicy);
                }
                self.report.reinforce = self.reinforce.stats().clone();
                if self.reinforce.stats().env_steps >= self.config.reinforce.env_steps {
                    self.policy.info.insert("trained_by".into(), "reinforce".into());
                    self.policy
                        .info
                        .insert("env_steps".into(), self.reinforce.stats().env_steps.into());
                    self.enter_dagger()?;
                    commands = vec![Command::PublishPolicy];
                }
                Ok(commands)
            }
            Phase::Dagger => {
                if trajectory.policy_version != self.policy.version {
                    return Ok(Vec::new());
                }
                self.serves_at_version += 1;
                self.report.dagger_totals.serves += 1;
                self.report.dagger_totals.rollout_steps += trajectory.actions.len() as u64;
                if replayed == Outcome::Missed {
                    self.missed_serves_at_version += 1;
                }
                self.close_iteration_if_ready(false)
            }
            Phase::Verify | Phase::Certify | Phase::Done => Ok(Vec::new()),
        }
    }

    /// Records an answer message; false for a duplicate delivery.
    fn fresh_answer(&mut self, topic: Topic, key: &MessageKey, about: Option<&MessageKey>) -> bool {
        let tracker = match topic {
            Topic::Diagnoses => &mut self.diagnoses,
            Topic::Removals => &mut self.removals_seen,
            Topic::Reports => &mut self.reports,
            Topic::Results => &mut self.results,
        };
        if tracker.accept(key) == Arrival::Duplicate {
            self.report.duplicates += 1;
            return false;
        }
        *self.report.answers_by_producer.entry(key.producer.clone()).or_default() += 1;
        if let Some(about) = about {
            if !self.everything_answered.insert(about.clone()) {
                self.report.answered_twice += 1;
            }
        }
        true
    }

    /// A failure event (keyed by its own message id `key`) about the missed serve `trajectory`
    /// played with `policy_version`. The iteration waits for the diagnosis of every failure of
    /// its version that simulators reported.
    pub fn on_failure(
        &mut self,
        key: &MessageKey,
        trajectory: &MessageKey,
        policy_version: u64,
    ) -> Result<Vec<Command>, PipelineError> {
        if key.producer == self.producer {
            return Ok(Vec::new()); // its own failure events, awaited since they were made
        }
        if self.failures.accept(key) == Arrival::Duplicate {
            self.report.duplicates += 1;
            return Ok(Vec::new());
        }
        if self.first_dagger_version.is_some_and(|v| policy_version >= v) {
            self.report.failures_seen += 1;
            if !self.diagnosed.contains(trajectory) {
                self.undiagnosed.insert(trajectory.clone());
            }
        }
        if self.phase != Phase::Dagger || policy_version != self.policy.version {
            return Ok(Vec::new());
        }
        self.misses_at_version.insert(trajectory.clone());
        self.close_iteration_if_ready(false)
    }

    /// A diagnosis (keyed by its own message id `key`).
    pub fn on_diagnosis(
        &mut self,
        key: &MessageKey,
        answer: DiagnosisAnswer,
    ) -> Result<Vec<Command>, PipelineError> {
        if !self.fresh_answer(Topic::Diagnoses, key, Some(&answer.failure)) {
            return Ok(Vec::new());
        }
        let totals = &mut self.report.dagger_totals;
        totals.diagnosis_steps += answer.sim_steps;
        totals.smt_checks += answer.smt_checks;
        match answer.source {
            LabelSource::Rollout => {
                totals.failures += 1;
                totals.unavoidable += u64::from(answer.labels.is_empty());
                match self.phase {
                    Phase::Dagger => {
                        self.dataset.aggregate(&answer.labels, self.config.dagger.max_labels);
                    }
                    // D is the round's query set: its labels wait for the round's end.
                    Phase::Verify => {
                        self.report.late_answers += 1;
                        self.held_labels.push(answer.labels);
                    }
                    Phase::Reinforce | Phase::Certify | Phase::Done => {
                        self.report.late_answers += 1;
                        self.join_late(&answer.labels);
                    }
                }
                self.undiagnosed.remove(&answer.failure);
                self.diagnosed.insert(answer.failure);
                match self.phase {
                    Phase::Dagger => self.close_iteration_if_ready(false),
                    Phase::Done if self.finishing => Ok(self.finish()),
                    _ => Ok(Vec::new()),
                }
            }
            LabelSource::Counterexample => {
                if self.phase != Phase::Verify || answer.policy_version != self.policy.version {
                    self.report.late_answers += 1;
                    return Ok(Vec::new());
                }
                self.answered.insert(answer.failure, answer.labels);
                self.close_round_if_ready(false)
            }
        }
    }

    /// A removal for a benign counterexample (keyed by its own message id `key`).
    pub fn on_removal(
        &mut self,
        key: &MessageKey,
        removal: Removal,
    ) -> Result<Vec<Command>, PipelineError> {
        if !self.fresh_answer(Topic::Removals, key, Some(&removal.counterexample)) {
            return Ok(Vec::new());
        }
        if self.phase != Phase::Verify || removal.policy_version != self.policy.version {
            self.report.late_answers += 1;
            return Ok(Vec::new());
        }
        self.removals.insert(removal.counterexample, removal.state);
        self.close_round_if_ready(false)
    }

    /// A verifier's share of a round (keyed by its own message id `key`).
    pub fn on_share_report(
        &mut self,
        key: &MessageKey,
        share: ShareReport,
    ) -> Result<Vec<Command>, PipelineError> {
        if !self.fresh_answer(Topic::Reports, key, None) {
            return Ok(Vec::new());
        }
        if self.phase != Phase::Verify
            || share.policy_version != self.policy.version
            || share.round != self.round
        {
            self.report.late_answers += 1;
            return Ok(Vec::new());
        }
        let refuse = |reason: String| {
            Err(PipelineError::Report { worker: share.worker, workers: share.workers, reason })
        };
        if share.workers == 0 || share.worker >= share.workers {
            return refuse("the worker index must be below the worker count".into());
        }
        if let Some(other) = self.shares.values().find(|s| s.workers != share.workers) {
            return refuse(format!(
                "worker {} of the same round counts {} workers: give every verifier the same \
                 `workers` parameter",
                other.worker, other.workers
            ));
        }
        let n = self.query_count() as u32;
        if let Some(bad) =
            share.query_indices.iter().find(|&&i| i >= n || i % share.workers != share.worker)
        {
            return refuse(format!("query {bad} is not in this share of {n} queries"));
        }
        let expected = (0..n).filter(|i| i % share.workers == share.worker).count();
        let distinct: BTreeSet<u32> = share.query_indices.iter().copied().collect();
        if distinct.len() != share.query_indices.len() || distinct.len() != expected {
            return refuse(format!(
                "{} queries ({} distinct) where the share holds {expected}",
                share.query_indices.len(),
                distinct.len()
            ));
        }
        self.shares.insert(share.worker, share);
        self.close_round_if_ready(false)
    }

    /// Closes the waiting iteration or round without the answers that have not come (called by
    /// the node after its timeout). Returns nothing if nothing was waiting.
    pub fn give_up_waiting(&mut self) -> Result<Vec<Command>, PipelineError> {
        match self.phase {
            Phase::Dagger => self.close_iteration_if_ready(true),
            Phase::Verify => self.close_round_if_ready(true),
            Phase::Done if self.finishing => {
                self.undiagnosed.clear();
                Ok(self.finish())
            }
            _ => Ok(Vec::new()),
        }
    }

    /// Adds the labels of a late diagnosis to D, counted as late.
    pub(super) fn join_late(&mut self, labels: &[ExpertLabel]) {
        self.report.late_labels +=
            self.dataset.aggregate(labels, self.config.dagger.max_labels).added;
    }

    /// Whether answers are due: the node gives up on them after its timeout
    /// ([`Learner::give_up_waiting`]).
    pub fn awaiting_answers(&self) -> bool {
        matches!(self.phase, Phase::Dagger | Phase::Verify) || self.finishing
    }

    /// The run is done: `Finished` once every failure event seen from the simulators is
    /// diagnosed (so that D holds every label published for them), else nothing yet.
    pub(super) fn finish(&mut self) -> Vec<Command> {
        self.phase = Phase::Done;
        self.finishing = !self.undiagnosed.is_empty();
        if self.finishing {
            Vec::new()
        } else {
            vec![Command::Finished]
        }
    }

    pub(super) fn validate(&mut self, policy: &Policy) -> Result<EvalReport, PipelineError> {
        let report = crate::dagger::validate(&self.training, &self.config.dagger, policy)?;
        self.report.dagger_totals.validation_steps += report.steps;
        Ok(report)
    }

    fn enter_dagger(&mut self) -> Result<(), PipelineError> {
        let validation = self.validate(&self.policy.clone())?;
        self.best = Some((self.policy.clone(), validation.clone()));
        self.report.initial_validation = Some(validation);
        self.phase = Phase::Dagger;
        self.policy.version += 1;
        self.first_dagger_version = Some(self.policy.version);
        Ok(())
    }

    fn close_iteration_if_ready(&mut self, forced: bool) -> Result<Vec<Command>, PipelineError> {
        let quota_met = self.misses_at_version.len() >= self.config.dagger.failures_per_iteration
            || self.serves_at_version >= self.config.dagger.max_serves_per_iteration;
        if !quota_met {
            return Ok(Vec::new());
        }
        if self.misses_at_version.is_empty() {
            if self.missed_serves_at_version == 0 {
                // A whole serve quota without a miss: Algorithm 1's stopping point.
                return self.enter_verification(StopReason::NoFailuresFound);
            }
            // The misses' failure events are still on their way.
            if !forced {
                return Ok(Vec::new());
            }
        }
        let undiagnosed =
            self.misses_at_version.iter().filter(|k| !self.diagnosed.contains(k)).count();
        if undiagnosed > 0 && !forced {
            return Ok(Vec::new());
        }
        let version = self.policy.version;
        let fitted =
            fit(self.policy.clone(), &self.dataset, &self.config.dagger.fit, &mut self.rng);
        let validation = self.validate(&fitted)?;
        let is_best = self.best.as_ref().is_none_or(|b| validation.misses <= b.1.misses);
        self.report.iterations.push(IterationRecord {
            iteration: self.iteration,
            policy_version: version,
            serves: self.serves_at_version,
            failures: self.misses_at_version.len(),
            undiagnosed,
            labels_total: self.dataset.len(),
            validation_misses: validation.misses,
        });
        self.policy = fitted;
        self.policy.version = version + 1;
        if is_best {
            self.best = Some((self.policy.clone(), validation));
        }
        self.iteration += 1;
        self.serves_at_version = 0;
        self.missed_serves_at_version = 0;
        self.misses_at_version.clear();
        if !self.report.certifications.is_empty() {
            // DAgger went on from a certification: while refits remain, the serves of its
            // failing boxes that the refit still misses are diagnosed and fitted in turn; once
            // it misses none of them, or no refit remains, it is certified again.
            self.refits_left = self.refits_left.saturating_sub(1);
            if self.refits_left > 0 {
                let failures = self.certificate_failures();
                if !failures.is_empty() {
                    return Ok(vec![Command::PublishPolicy, Command::PublishFailures(failures)]);
                }
            }
            return self.enter_verification(StopReason::CertificateFailures);
        }
        let full = self.dataset.len() >= self.config.dagger.max_labels;
        if full {
            return self.enter_verification(StopReason::DatasetFull);
        }
        if self.iteration > self.config.dagger.max_iterations {
            return self.enter_verification(StopReason::IterationLimit);
        }
        Ok(vec![Command::PublishPolicy])
    }

    /// After `NoFailuresFound` the current version just played its serve quota without a
    /// miss; it goes on unless the best policy on validation did better there. Otherwise the
    /// best goes on.
    fn enter_verification(&mut self, stop: StopReason) -> Result<Vec<Command>, PipelineError> {
        let clean = stop == StopReason::NoFailuresFound;
        let version = self.policy.version;
        let current = self.validate(&self.policy.clone())?;
        // The version that played its quota clean goes on unless the best policy on
        // validation misses fewer validation serves (a clean quota is evidence too, but of a
        // different set of serves: the validation set decides between them).
        let keep_current = clean && self.best.as_ref().is_none_or(|b| current.misses <= b.1.misses);
        let validation = match (&self.best, keep_current) {
            (Some((best, report)), false) => {
                self.policy = best.clone();
                report.clone()
            }
            _ => current,
        };
        self.report.dagger_validation = Some(validation);
        self.report.dagger_stop = Some(stop);
        self.report.dagger_handed_on =
            Some(if keep_current { HandedOn::Clean } else { HandedOn::BestOnValidation });
        self.policy.version = version + 1;
        self.policy.info.insert("trained_by".into(), "dagger".into());
        self.policy.info.insert("expert_labels".into(), self.dataset.len().into());
        self.dagger_policy = Some(self.policy.clone());
        self.phase = Phase::Verify;
        self.round = 1;
        self.shares.clear();
        self.excluded.clear();
        Ok(vec![Command::PublishPolicy, Command::PublishDataset])
    }

    fn close_round_if_ready(&mut self, forced: bool) -> Result<Vec<Command>, PipelineError> {
        let Some(workers) = self.shares.values().next().map(|s| s.workers) else {
            return Ok(Vec::new());
        };
        if self.shares.len() < workers as usize {
            return Ok(Vec::new());
        }
        let mut summary = VerifySummary::default();
        for s in self.shares.values() {
            let t = &s.summary;
            summary.queries += t.queries;
            summary.robust_by_bounds += t.robust_by_bounds;
            summary.robust_by_smt += t.robust_by_smt;
            summary.genuine += t.genuine;
            summary.benign += t.benign;
            summary.float_artifacts += t.float_artifacts;
            summary.found_by_attack += t.found_by_attack;
            summary.found_by_smt += t.found_by_smt;
            summary.unknown += t.unknown;
            summary.query_seconds += t.query_seconds;
        }
        let needed = summary.genuine + summary.benign;
        let have = self.answered.len() + self.removals.len();
        if have < needed && !forced {
            return Ok(Vec::new());
        }
        let mut record = RoundRecord {
            round: self.round,
            policy_version: self.policy.version,
            queries: self.query_count(),
            summary: summary.clone(),
            workers,
            unanswered: needed.saturating_sub(have),
            labels_added: 0,
            queries_excluded: 0,
            repaired_validation_misses: None,
            repair_rejected: false,
        };
        let last = summary.genuine == 0 || self.round as usize > self.config.repair.rounds;
        if last {
            self.report.rounds.push(record);
            self.report.verified = summary.genuine == 0;
            let validation = self.validate(&self.policy.clone())?;
            self.report.final_validation = Some(validation);
            if self.round > 1 {
                self.policy.info.insert("repaired_by".into(), "algorithm-3".into());
            }
            return Ok(self.end_verification());
        }
        let queries = self.query_count();
        for state in std::mem::take(&mut self.removals).values() {
            self.excluded.insert(observation_bits(state));
        }
        record.queries_excluded = queries - self.query_count();
        for labels in std::mem::take(&mut self.answered).values() {
            record.labels_added +=
                self.dataset.aggregate(labels, self.config.repair.max_labels).added;
        }
        let version = self.policy.version;
        let anchor = &self.config.repair.anchor;
        let mut training = self.dataset.clone();
        let pairs = distillation_pairs(
            &self.training,
            &self.policy,
            anchor.distill_serves,
            self.config.repair.seed,
        );
        training.aggregate(pairs.labels(), usize::MAX);
        let repaired = fit(self.policy.clone(), &training, &anchor.fit, &mut self.rng);
        let validation = self.validate(&repaired)?;
        record.repaired_validation_misses = Some(validation.misses);
        // The policy verified in this round: the one DAgger handed on, or the last refit taken
        // since (rounds of this verification are about versions from DAgger's on).
        let handed_on = self.dagger_policy.as_ref().map_or(0, |p| p.version);
        let baseline = self
            .report
            .rounds
            .iter()
            .rev()
            .take_while(|r| r.policy_version >= handed_on)
            .find_map(|r| r.repaired_validation_misses)
            .or(self.report.dagger_validation.as_ref().map(|v| v.misses))
            .unwrap_or(u64::MAX);
        if validation.misses > baseline {
            // Robustness bought with misses is no repair: keep the policy verified this round.
            record.repair_rejected = true;
            self.report.rounds.push(record);
            self.report.verified = false;
            let validation = self.validate(&self.policy.clone())?;
            self.report.final_validation = Some(validation);
            return Ok(self.end_verification());
        }
        self.report.rounds.push(record);
        self.policy = repaired;
        self.policy.version = version + 1;
        self.round += 1;
        self.shares.clear();
        Ok(vec![Command::PublishPolicy, Command::PublishDataset])
    }
}

#[cfg(test)]
mod tests;
