//! The metrics of a run as JSON Lines: one record per REINFORCE update, DAgger iteration,
//! verification round and certification, read off the learner's [`PipelineReport`] as it
//! grows. The learner node appends them to `metrics.jsonl` in its run directory as they
//! happen; `fmrl plot run` draws the run's learning curve from that file.
//!
//! A learner restarted from its checkpoint goes on from the counts the checkpoint holds, so
//! work redone after a crash is written again with the same index: [`read`] keeps the last
//! record of each kind and index.

use std::collections::BTreeMap;
use std::io::BufRead;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::certification::CertificationSummary;
use super::{IterationRecord, PipelineReport, RoundRecord};
use crate::reinforce::UpdateStats;

/// The metrics file's name in a run directory.
pub const METRICS_FILE: &str = "metrics.jsonl";

/// One event of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Metric {
    /// A REINFORCE gradient step: loss, mean return and miss rate of its batch.
    ReinforceUpdate(UpdateStats),
    /// A DAgger iteration: serves, misses, |D| and validation misses.
    DaggerIteration(IterationRecord),
    /// A verification round of Algorithm 3.
    VerificationRound(RoundRecord),
    /// A certification of a policy over the serve space.
    Certification(CertificationSummary),
}

impl Metric {
    /// The record's kind, as its `kind` field names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Metric::ReinforceUpdate(_) => "reinforce_update",
            Metric::DaggerIteration(_) => "dagger_iteration",
            Metric::VerificationRound(_) => "verification_round",
            Metric::Certification(_) => "certification",
        }
    }
}

/// One line of `metrics.jsonl`: when, and what.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricRecord {
    /// Seconds since the Unix epoch when the learner saw it.
    pub unix_s: f64,
    /// Its number within its kind: the REINFORCE update, or 1, 2, ... for the run's DAgger
    /// iterations, verification rounds and certifications in order.
    pub index: u64,
    /// The event.
    #[serde(flatten)]
    pub metric: Metric,
}

/// How much of a report has been written out already.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MetricsCursor {
    updates: u64,
    iterations: usize,
    rounds: usize,
    certifications: usize,
}

impl MetricsCursor {
    /// A cursor past everything `report` holds: a resumed run writes only what is new.
    pub fn past(report: &PipelineReport) -> MetricsCursor {
        MetricsCursor {
            updates: report.reinforce.update,
            iterations: report.iterations.len(),
            rounds: report.rounds.len(),
            certifications: report.certifications.len(),
        }
    }

    /// The records `report` gained since the last call, stamped `unix_s`. The report keeps
    /// only the latest REINFORCE update, so call this after every input the learner takes
    /// (each trajectory makes at most one update).
    pub fn advance(&mut self, report: &PipelineReport, unix_s: f64) -> Vec<MetricRecord> {
        let mut out = Vec::new();
        if report.reinforce.update > self.updates {
            self.updates = report.reinforce.update;
            let metric = Metric::ReinforceUpdate(report.reinforce.clone());
            out.push(MetricRecord { unix_s, index: report.reinforce.update, metric });
        }
        for (n, i) in report.iterations.iter().enumerate().skip(self.iterations) {
            let metric = Metric::DaggerIteration(i.clone());
            out.push(MetricRecord { unix_s, index: n as u64 + 1, metric });
        }
        // A round's own number starts again with each verification phase: the index counts
        // the run's rounds.
        for (n, r) in report.rounds.iter().enumerate().skip(self.rounds) {
            let metric = Metric::VerificationRound(r.clone());
            out.push(MetricRecord { unix_s, index: n as u64 + 1, metric });
        }
        let certifications = &report.certifications;
        for (n, c) in certifications.iter().enumerate().skip(self.certifications) {
            let metric = Metric::Certification(c.clone());
            out.push(MetricRecord { unix_s, index: n as u64 + 1, metric });
        }
        self.iterations = report.iterations.len();
        self.rounds = report.rounds.len();
        self.certifications = certifications.len();
        out
    }
}

/// A `metrics.jsonl` that cannot be read.
#[derive(Debug, Error)]
pub enum MetricsError {
    /// The file could not be read.
    #[error("cannot read the metrics: {0}")]
    Io(#[from] std::io::Error),
    /// A line is not a metric record.
    #[error(
        "line {line} is not a metric record ({source}): is this a metrics.jsonl the learner wrote?"
    )]
    Line {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        source: serde_json::Error,
    },
}

/// The records of a metrics file in order, the last of each kind and index kept (work redone
/// after a restart replaces what it redid). A last line cut short by a crash is skipped.
pub fn read(input: impl BufRead) -> Result<Vec<MetricRecord>, MetricsError> {
    let lines: Vec<String> = input.lines().collect::<Result<_, _>>()?;
    let mut by_key: BTreeMap<(&'static str, u64), usize> = BTreeMap::new();
    let mut records: Vec<Option<MetricRecord>> = Vec::new();
    let last = lines.len();
    for (n, text) in lines.iter().enumerate() {
        if text.trim().is_empty() {
            continue;
        }
        let record: MetricRecord = match serde_json::from_str(text) {
            Ok(r) => r,
            // The learner appends whole lines; only the last can be cut short by a crash.
            Err(_) if n + 1 == last && !text.ends_with('}') => continue,
            Err(source) => return Err(MetricsError::Line { line: n + 1, source }),
        };
        let key = (record.metric.kind(), record.index);
        if let Some(earlier) = by_key.insert(key, records.len()) {
            records[earlier] = None;
        }
        records.push(Some(record));
    }
    Ok(records.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> PipelineReport {
        serde_json::from_value(serde_json::json!({
            "phase": "reinforce",
            "reinforce": UpdateStats::default(),
            "initial_validation": null,
            "iterations": [],
            "dagger_totals": crate::pipeline::Totals::default(),
            "dagger_validation": null,
            "rounds": [],
            "final_validation": null,
            "verified": false,
            "duplicates": 0,
            "late_answers": 0,
            "failures_seen": 0,
            "answered_twice": 0,
            "answers_by_producer": {},
            "missing_sequences": {},
        }))
        .unwrap()
    }

    fn iteration(n: usize) -> IterationRecord {
        IterationRecord {
            iteration: n,
            policy_version: 10 + n as u64,
            serves: 100,
            failures: 3,
            undiagnosed: 0,
            labels_total: 40 * n,
            validation_misses: 5,
        }
    }

    #[test]
    fn each_update_and_iteration_is_written_once() {
        let mut r = report();
        let mut cursor = MetricsCursor::past(&r);
        assert!(cursor.advance(&r, 0.0).is_empty());
        r.reinforce.update = 1;
        r.reinforce.loss = 0.5;
        let first = cursor.advance(&r, 1.0);
        assert_eq!(first.len(), 1);
        assert!(matches!(&first[0].metric, Metric::ReinforceUpdate(u) if u.loss == 0.5));
        assert!(cursor.advance(&r, 2.0).is_empty(), "the same update is not written twice");
        r.iterations.push(iteration(1));
        r.iterations.push(iteration(2));
        let next = cursor.advance(&r, 3.0);
        assert_eq!(next.iter().map(|m| m.index).collect::<Vec<_>>(), [1, 2]);
        // A resumed run's cursor starts past what its checkpoint holds.
        assert!(MetricsCursor::past(&r).advance(&r, 4.0).is_empty());
    }

    #[test]
    fn reading_keeps_the_last_of_each_index_and_skips_a_torn_last_line() {
        let line = |unix_s: f64, n: usize| {
            let mut i = iteration(n);
            i.validation_misses = unix_s as u64;
            let record =
                MetricRecord { unix_s, index: n as u64, metric: Metric::DaggerIteration(i) };
            serde_json::to_string(&record).unwrap()
        };
        let text =
            format!("{}\n{}\n{}\n{}\n{{\"unix_s\":", line(1.0, 1), line(2.0, 2), line(3.0, 2), "");
        let records = read(text.as_bytes()).unwrap();
        assert_eq!(records.len(), 2);
        assert!(
            matches!(&records[1].metric, Metric::DaggerIteration(i) if i.validation_misses == 3)
        );
        assert!(text.contains("\"kind\":\"dagger_iteration\""));
        let bad = format!("{}\nnot json\n{}\n", line(1.0, 1), line(2.0, 2));
        let e = read(bad.as_bytes()).unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
    }
}
