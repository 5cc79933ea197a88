//! The learner's whole state as bytes, so that a learner killed mid-run resumes where it was:
//! weights, optimiser moments and pending REINFORCE batch, D, the random stream, every
//! sequence watermark and answer record, and the report so far. The node writes it atomically
//! (`files::write_atomically`) before each publication; inputs that arrived after it are
//! delivered again by their writers' history and the restored watermarks drop the rest.

use std::collections::{BTreeMap, BTreeSet};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Learner, Phase, PipelineConfig, PipelineReport, ShareReport};
use crate::dataset::{Dataset, ExpertLabel};
use crate::delivery::{MessageKey, SequenceTracker};
use crate::eval::EvalReport;
use crate::policy::{Policy, PolicyError};
use crate::pong::{PongConfig, PongState};
use crate::reinforce;

/// The checkpoint's format name and version.
const FORMAT: &str = "fmrl-learner-checkpoint";
const VERSION: u32 = 1;

/// Why a checkpoint was refused.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Not a checkpoint, or a damaged one.
    #[error("not a usable learner checkpoint: {0}")]
    Format(String),
    /// Written for another game or other learner parameters.
    #[error("the checkpoint was written with other {0} than this learner's: remove it to start over, or restore the parameters")]
    Mismatch(&'static str),
    /// A policy inside it does not load.
    #[error("a policy in the checkpoint: {0}")]
    Policy(#[from] PolicyError),
}

#[derive(Serialize, Deserialize)]
struct State {
    format: String,
    version: u32,
    pong: PongConfig,
    config: PipelineConfig,
    phase: Phase,
    policy: Vec<u8>,
    reinforce: reinforce::Learner,
    dataset: Vec<ExpertLabel>,
    rng: ChaCha8Rng,
    trajectories: SequenceTracker,
    failures: SequenceTracker,
    diagnoses: SequenceTracker,
    removals_seen: SequenceTracker,
    reports: SequenceTracker,
    iteration: usize,
    serves_at_version: u64,
    missed_serves_at_version: u64,
    misses_at_version: BTreeSet<MessageKey>,
    diagnosed: BTreeSet<MessageKey>,
    best: Option<(Vec<u8>, EvalReport)>,
    dagger_policy: Option<Vec<u8>>,
    round: u32,
    // Maps with structured keys as pairs: JSON object keys are strings.
    shares: Vec<(u32, ShareReport)>,
    answered: Vec<(MessageKey, Vec<ExpertLabel>)>,
    removals: Vec<(MessageKey, PongState)>,
    first_dagger_version: Option<u64>,
    everything_answered: BTreeSet<MessageKey>,
    #[serde(default)]
    failures_published: u64,
    #[serde(default)]
    held_labels: Vec<Vec<ExpertLabel>>,
    #[serde(default)]
    undiagnosed: BTreeSet<MessageKey>,
    #[serde(default)]
    finishing: bool,
    #[serde(default)]
    excluded: BTreeSet<[u32; crate::pong::OBS_DIM]>,
    #[serde(default)]
    certificate_probes: Vec<[f32; 4]>,
    #[serde(default)]
    refits_left: usize,
    report: PipelineReport,
}

impl Learner {
    /// The learner's state as bytes (JSON), for [`Learner::restore`].
    pub fn checkpoint(&self) -> Vec<u8> {
        let state = State {
            format: FORMAT.into(),
            version: VERSION,
            pong: self.pong.clone(),
            config: self.config.clone(),
            phase: self.phase,
            policy: self.policy.to_bytes(),
            reinforce: self.reinforce.clone(),
            dataset: self.dataset.labels().to_vec(),
            rng: self.rng.clone(),
            trajectories: self.trajectories.clone(),
            failures: self.failures.clone(),
            diagnoses: self.diagnoses.clone(),
            removals_seen: self.removals_seen.clone(),
            reports: self.reports.clone(),
            iteration: self.iteration,
            serves_at_version: self.serves_at_version,
            missed_serves_at_version: self.missed_serves_at_version,
            misses_at_version: self.misses_at_version.clone(),
            diagnosed: self.diagnosed.clone(),
            best: self.best.as_ref().map(|(p, e)| (p.to_bytes(), e.clone())),
            dagger_policy: self.dagger_policy.as_ref().map(Policy::to_bytes),
            round: self.round,
            shares: self.shares.iter().map(|(k, v)| (*k, v.clone())).collect(),
            answered: self.answered.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            removals: self.removals.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            first_dagger_version: self.first_dagger_version,
            everything_answered: self.everything_answered.clone(),
            failures_published: self.failures_published,
            held_labels: self.held_labels.clone(),
            undiagnosed: self.undiagnosed.clone(),
            finishing: self.finishing,
            excluded: self.excluded.clone(),
            certificate_probes: self.certificate_probes.clone(),
            refits_left: self.refits_left,
            report: self.report.clone(),
        };
        serde_json::to_vec(&state).unwrap_or_default()
    }

    /// The learner a [`Learner::checkpoint`] holds, if it was written for `pong` and `config`.
    pub fn restore(
        bytes: &[u8],
        pong: &PongConfig,
        config: &PipelineConfig,
    ) -> Result<Learner, CheckpointError> {
        let s: State =
            serde_json::from_slice(bytes).map_err(|e| CheckpointError::Format(e.to_string()))?;
        if s.format != FORMAT || s.version != VERSION {
            return Err(CheckpointError::Format(format!(
                "format {} version {} (this build reads {FORMAT} version {VERSION})",
                s.format, s.version
            )));
        }
        if s.pong != *pong {
            return Err(CheckpointError::Mismatch("game settings"));
        }
        if s.config != *config {
            return Err(CheckpointError::Mismatch("learner parameters"));
        }
        let best = match s.best {
            Some((p, e)) => Some((Policy::from_bytes(&p)?, e)),
            None => None,
        };
        let training = s
            .config
            .training_game(&s.pong)
            .map_err(|e| CheckpointError::Format(format!("catch_margin: {e}")))?;
        Ok(Learner {
            pong: s.pong,
            training,
            config: s.config,
            phase: s.phase,
            policy: Policy::from_bytes(&s.policy)?,
            reinforce: s.reinforce,
            dataset: Dataset::from_labels(s.dataset),
            rng: s.rng,
            trajectories: s.trajectories,
            failures: s.failures,
            diagnoses: s.diagnoses,
            removals_seen: s.removals_seen,
            reports: s.reports,
            iteration: s.iteration,
            serves_at_version: s.serves_at_version,
            missed_serves_at_version: s.missed_serves_at_version,
            misses_at_version: s.misses_at_version,
            diagnosed: s.diagnosed,
            best,
            dagger_policy: s.dagger_policy.as_deref().map(Policy::from_bytes).transpose()?,
            round: s.round,
            shares: s.shares.into_iter().collect::<BTreeMap<_, _>>(),
            answered: s.answered.into_iter().collect(),
            removals: s.removals.into_iter().collect(),
            excluded: s.excluded,
            first_dagger_version: s.first_dagger_version,
            everything_answered: s.everything_answered,
            held_labels: s.held_labels,
            undiagnosed: s.undiagnosed,
            finishing: s.finishing,
            certification: None,
            best_certified: None,
            certificate_probes: s.certificate_probes,
            refits_left: s.refits_left,
            producer: "/learner".into(),
            failures_published: s.failures_published,
            requests: SequenceTracker::new(),
            results: SequenceTracker::new(),
            report: s.report,
        })
    }
}
