//! Conversions for the learning messages — expert labels, D, counterexamples, dataset edits,
//! verification reports and the pipeline status — between pong_msgs and the fmrl-core types
//! the learner, diagnoser and verifier work with. Everything read is checked; nothing panics.

use fmrl_core::dataset::{ExpertLabel, LabelSource};
use fmrl_core::delivery::MessageKey;
use fmrl_core::diagnosis::Diagnosis;
use fmrl_core::pipeline::{DiagnosisAnswer, Directive, Learner, Phase, Removal, ShareReport};
use fmrl_core::pong::{Action, PongConfig, PongState};
use fmrl_core::verify::{CounterexampleClass, Finder, QueryResult, Verdict, VerifySummary};
use pong_msgs as msg;

use crate::convert::{
    action, action_code, game_state, label, label_msg, valid_state, ConversionError,
};

/// The core identity of a message id.
pub fn key(id: &msg::MessageId) -> MessageKey {
    MessageKey::new(id.producer.clone(), id.sequence)
}

/// A message id.
pub fn message_id(producer: &str, sequence: u64) -> msg::MessageId {
    msg::MessageId { producer: producer.into(), sequence }
}

/// The ids one producer gives its messages on one topic, numbered from 0.
#[derive(Clone, Debug)]
pub struct Ids {
    producer: String,
    next: u64,
}

impl Ids {
    /// Ids of `producer`, from sequence 0.
    pub fn new(producer: &str) -> Ids {
        Ids { producer: producer.to_string(), next: 0 }
    }

    /// The next id, taken.
    pub fn take(&mut self) -> msg::MessageId {
        self.next += 1;
        message_id(&self.producer, self.next - 1)
    }

    /// The next id, not taken (for a message that may not be sent).
    pub fn peek(&self) -> msg::MessageId {
        message_id(&self.producer, self.next)
    }
}

fn source_code(s: LabelSource) -> u8 {
    match s {
        LabelSource::Rollout => msg::Provenance::ROLLOUT,
        LabelSource::Counterexample => msg::Provenance::COUNTEREXAMPLE,
    }
}

/// What a diagnoser diagnosed: the failing message and the policy that failed.
pub struct Diagnosed<'a> {
    /// Id of the Trajectory or Counterexample message.
    pub failure: &'a msg::MessageId,
    /// Trajectory id or query index.
    pub failure_id: u64,
    /// The policy that failed.
    pub policy_version: u64,
    /// Rollout failure or counterexample.
    pub source: LabelSource,
}

/// The message of a diagnosis.
pub fn diagnosis_msg(id: msg::MessageId, of: &Diagnosed<'_>, d: &Diagnosis) -> msg::ExpertLabels {
    msg::ExpertLabels {
        id,
        failure: of.failure.clone(),
        failure_id: of.failure_id,
        policy_version: of.policy_version,
        source: source_code(of.source),
        unavoidable: d.unavoidable(),
        labels: d.labels.iter().map(label_msg).collect(),
        sim_steps: d.cost.sim_steps,
        rollouts: d.cost.rollouts,
        smt_checks: d.cost.smt_checks,
        wall_seconds: d.cost.wall_seconds,
    }
}

/// The learner's view of a diagnosis message, every label checked.
pub fn diagnosis_answer(
    m: &msg::ExpertLabels,
    config: &PongConfig,
) -> Result<DiagnosisAnswer, ConversionError> {
    let source = match m.source {
        msg::Provenance::ROLLOUT => LabelSource::Rollout,
        msg::Provenance::COUNTEREXAMPLE => LabelSource::Counterexample,
        other => return Err(ConversionError::Source(other)),
    };
    let labels = m.labels.iter().map(|l| label(l, config)).collect::<Result<Vec<_>, _>>()?;
    if m.unavoidable != labels.is_empty() {
        return Err(ConversionError::Inconsistent(format!(
            "unavoidable is {} but the message holds {} labels",
            m.unavoidable,
            labels.len()
        )));
    }
    Ok(DiagnosisAnswer {
        failure: key(&m.failure),
        policy_version: m.policy_version,
        source,
        labels,
        sim_steps: m.sim_steps,
        smt_checks: m.smt_checks,
    })
}

/// The message of D for a verification round.
pub fn dataset_msg(
    id: msg::MessageId,
    policy_version: u64,
    round: u32,
    labels: &[ExpertLabel],
) -> msg::Dataset {
    msg::Dataset { id, policy_version, round, labels: labels.iter().map(label_msg).collect() }
}

/// The labels of a Dataset message, every one checked.
pub fn dataset_labels(
    m: &msg::Dataset,
    config: &PongConfig,
) -> Result<Vec<ExpertLabel>, ConversionError> {
    m.labels.iter().map(|l| label(l, config)).collect()
}

/// The message of a counterexample result (None for robust and unknown verdicts).
pub fn counterexample_msg(
    id: msg::MessageId,
    policy_version: u64,
    round: u32,
    r: &QueryResult,
) -> Option<msg::Counterexample> {
    let Verdict::Counterexample { state, action: acted, found_by, class } = &r.verdict else {
        return None;
    };
    Some(msg::Counterexample {
        id,
        policy_version,
        round,
        query_index: r.index as u64,
        expert_state: game_state(&r.state),
        expert_action: action_code(r.action),
        state: game_state(state),
        action: action_code(*acted),
        found_by: match found_by {
            Finder::Attack => msg::Counterexample::FOUND_BY_ATTACK,
            Finder::Smt => msg::Counterexample::FOUND_BY_SMT,
        },
        counterexample_class: match class {
            CounterexampleClass::Genuine => msg::Counterexample::GENUINE,
            CounterexampleClass::Benign => msg::Counterexample::BENIGN,
            CounterexampleClass::FloatArtifact => msg::Counterexample::FLOAT_ARTIFACT,
        },
    })
}

/// A counterexample as the diagnoser needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct CounterexampleInfo {
    /// The expert state of the pair.
    pub expert_state: PongState,
    /// The perturbed state.
    pub state: PongState,
    /// The policy's action there.
    pub action: Action,
    /// Its class.
    pub class: CounterexampleClass,
}

/// The checked content of a Counterexample message.
pub fn counterexample(
    m: &msg::Counterexample,
    config: &PongConfig,
) -> Result<CounterexampleInfo, ConversionError> {
    let class = match m.counterexample_class {
        msg::Counterexample::GENUINE => CounterexampleClass::Genuine,
        msg::Counterexample::BENIGN => CounterexampleClass::Benign,
        msg::Counterexample::FLOAT_ARTIFACT => CounterexampleClass::FloatArtifact,
        other => {
            return Err(ConversionError::Inconsistent(format!(
                "counterexample class {other} is not GENUINE (0), BENIGN (1) or FLOAT_ARTIFACT (2)"
            )))
        }
    };
    Ok(CounterexampleInfo {
        expert_state: valid_state(&m.expert_state, config)?,
        state: valid_state(&m.state, config)?,
        action: action(m.action)?,
        class,
    })
}

/// The edit that removes a benign counterexample's pair from D.
pub fn removal_msg(id: msg::MessageId, cx: &msg::Counterexample) -> msg::DatasetEdit {
    msg::DatasetEdit {
        id,
        counterexample: cx.id.clone(),
        policy_version: cx.policy_version,
        kind: msg::DatasetEdit::REMOVE_STATE,
        state: cx.expert_state.clone(),
        reason: format!(
            "benign counterexample near query {} of round {}: the action differs but the serve \
             is returned",
            cx.query_index, cx.round
        ),
    }
}

/// The learner's view of a dataset edit.
pub fn removal(m: &msg::DatasetEdit, config: &PongConfig) -> Result<Removal, ConversionError> {
    if m.kind != msg::DatasetEdit::REMOVE_STATE {
        return Err(ConversionError::Inconsistent(format!(
            "dataset edit kind {} is not REMOVE_STATE (0)",
            m.kind
        )));
    }
    Ok(Removal {
        counterexample: key(&m.counterexample),
        policy_version: m.policy_version,
        state: valid_state(&m.state, config)?,
    })
}

/// A verifier's report of its share.
pub struct ShareFigures<'a> {
    /// The verified policy.
    pub policy_version: u64,
    /// The round.
    pub round: u32,
    /// This worker.
    pub worker: u32,
    /// Workers in all.
    pub workers: u32,
    /// Box radius.
    pub eta: f32,
    /// The share's results.
    pub results: &'a [QueryResult],
    /// Wall time of the share.
    pub wall_seconds: f64,
}

fn count(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// The message of a verifier's share.
pub fn share_report_msg(id: msg::MessageId, f: &ShareFigures<'_>) -> msg::VerificationReport {
    let s = VerifySummary::of(f.results);
    msg::VerificationReport {
        id,
        policy_version: f.policy_version,
        round: f.round,
        worker: f.worker,
        workers: f.workers,
        eta: f.eta,
        query_indices: f.results.iter().map(|r| count(r.index)).collect(),
        queries: count(s.queries),
        robust_by_bounds: count(s.robust_by_bounds),
        robust_by_smt: count(s.robust_by_smt),
        genuine: count(s.genuine),
        benign: count(s.benign),
        float_artifacts: count(s.float_artifacts),
        unknown: count(s.unknown),
        wall_seconds: f.wall_seconds,
    }
}

/// The learner's view of a share report.
pub fn share_report(m: &msg::VerificationReport) -> Result<ShareReport, ConversionError> {
    let parts = u64::from(m.robust_by_bounds)
        + u64::from(m.robust_by_smt)
        + u64::from(m.genuine)
        + u64::from(m.benign)
        + u64::from(m.float_artifacts)
        + u64::from(m.unknown);
    if parts != u64::from(m.queries) || m.query_indices.len() != m.queries as usize {
        return Err(ConversionError::Inconsistent(format!(
            "report counts {} queries, {} indices and {parts} verdicts",
            m.queries,
            m.query_indices.len()
        )));
    }
    Ok(ShareReport {
        policy_version: m.policy_version,
        round: m.round,
        worker: m.worker,
        workers: m.workers,
        query_indices: m.query_indices.clone(),
        summary: VerifySummary {
            queries: m.queries as usize,
            robust_by_bounds: m.robust_by_bounds as usize,
            robust_by_smt: m.robust_by_smt as usize,
            genuine: m.genuine as usize,
            benign: m.benign as usize,
            float_artifacts: m.float_artifacts as usize,
            unknown: m.unknown as usize,
            query_seconds: m.wall_seconds,
            ..VerifySummary::default()
        },
    })
}

/// What a simulator or actor takes from a status message.
pub fn directive(m: &msg::PipelineStatus) -> Result<Directive, ConversionError> {
    let phase = Phase::from_name(&m.phase).ok_or_else(|| {
        ConversionError::Inconsistent(format!(
            "phase '{}' is not reinforce, dagger, verify, certify or done",
            m.phase
        ))
    })?;
    Ok(Directive {
        phase,
        policy_version: m.policy_version,
        serves_per_version: m.serves_per_version,
        failures_per_version: m.failures_per_version,
    })
}

/// The status message of the learner's state.
pub fn status_msg(id: msg::MessageId, learner: &Learner) -> msg::PipelineStatus {
    let (serves, failures) = learner.quotas();
    msg::PipelineStatus {
        id,
        phase: learner.phase().as_str().into(),
        policy_version: learner.policy().version,
        iteration: learner.iteration(),
        serves_per_version: serves,
        failures_per_version: failures,
        labels: learner.dataset().len() as u64,
        env_steps: learner.env_steps(),
        validation_miss_rate: learner.validation_miss_rate().unwrap_or(f64::NAN),
        detail: learner.waiting_for(),
    }
}

/// Keeps policy weights that convert in `book`; refuses the others with a log line (the
/// policies kept stay as they were).
pub fn take_weights(book: &mut fmrl_core::pipeline::book::PolicyBook, m: &msg::PolicyWeights) {
    match crate::convert::policy(m) {
        Ok(p) => {
            tracing::info!(version = p.version, "policy weights");
            book.insert(p);
        }
        Err(e) => {
            tracing::warn!(version = m.version, producer = %m.id.producer, "refusing policy weights: {e}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fmrl_core::dataset::Provenance;
    use fmrl_core::pong::serve;

    fn label_at(seed: u64) -> ExpertLabel {
        ExpertLabel {
            state: serve(&PongConfig::default(), seed),
            action: Action::Right,
            provenance: Provenance {
                failure_id: seed,
                step: 1,
                alternative: Action::Right,
                depth: 0,
                policy_version: 2,
                source: LabelSource::Rollout,
            },
        }
    }

    #[test]
    fn datasets_and_reports_round_trip_and_inconsistent_ones_are_refused() {
        let config = PongConfig::default();
        let labels = vec![label_at(1), label_at(2)];
        let m = dataset_msg(message_id("/l", 0), 3, 1, &labels);
        assert_eq!(dataset_labels(&m, &config).unwrap(), labels);
        let results: Vec<QueryResult> = labels
            .iter()
            .enumerate()
            .map(|(index, l)| QueryResult {
                index,
                state: l.state,
                action: l.action,
                verdict: Verdict::Robust { method: fmrl_core::verify::ProofMethod::Bounds },
                unstable_relus: 0,
                seconds: 0.0,
            })
            .collect();
        let f = ShareFigures {
            policy_version: 3,
            round: 1,
            worker: 0,
            workers: 1,
            eta: 0.01,
            results: &results,
            wall_seconds: 0.5,
        };
        let report = share_report(&share_report_msg(message_id("/v", 0), &f)).unwrap();
        assert_eq!(report.query_indices, vec![0, 1]);
        assert_eq!(report.summary.robust_by_bounds, 2);
        let mut bad = share_report_msg(message_id("/v", 1), &f);
        bad.genuine = 1;
        assert!(share_report(&bad).unwrap_err().to_string().contains("verdicts"));
    }

    #[test]
    fn diagnoses_and_edits_are_checked() {
        let config = PongConfig::default();
        let m = msg::ExpertLabels { source: 7, ..msg::ExpertLabels::default() };
        assert!(diagnosis_answer(&m, &config).is_err());
        let m = msg::ExpertLabels {
            unavoidable: false,
            labels: vec![],
            ..msg::ExpertLabels::default()
        };
        assert!(diagnosis_answer(&m, &config).unwrap_err().to_string().contains("unavoidable"));
        let edit = msg::DatasetEdit { kind: 9, ..msg::DatasetEdit::default() };
        assert!(removal(&edit, &config).is_err());
        let cx = msg::Counterexample { counterexample_class: 5, ..msg::Counterexample::default() };
        assert!(counterexample(&cx, &config).is_err());
    }
}
