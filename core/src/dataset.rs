//! The expert dataset D: (state, action) labels with their provenance, its aggregation rule and
//! its file format.
//!
//! File format: JSON Lines. The first line is a header
//! `{"format": "fmrl-dataset", "version": 1, "obs_dim": 5, "labels": N}`; each of the next `N`
//! lines is one [`ExpertLabel`] (`{"state": {...}, "action": "Left", "provenance": {...}}`).
//! Loading checks the header, the count and that every state is a valid game state, and names
//! the offending line otherwise.
//!
//! Growth: [`Dataset::aggregate`] drops exact duplicates (same state bits and action) and never
//! grows D past its capacity; a diagnosis's labels go in whole or not at all, so every label in
//! D belongs to a complete correction.

use std::collections::{BTreeSet, HashSet};
use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::pong::{Action, PongConfig, PongState, OBS_DIM};

/// Format name in dataset files.
pub const DATASET_FORMAT: &str = "fmrl-dataset";
/// Dataset file version this build reads and writes.
pub const DATASET_VERSION: u32 = 1;

/// Where a label came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LabelSource {
    /// Diagnosis of a failed serve (Algorithm 1's rollouts).
    Rollout,
    /// Diagnosis of a verification counterexample (Algorithm 3).
    Counterexample,
}

/// Provenance of one expert label.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Identifier of the diagnosed failure.
    pub failure_id: u64,
    /// Tick of the failed trajectory at which this label's state occurs.
    pub step: u32,
    /// The alternative action the search forced.
    pub alternative: Action,
    /// How many ticks before the failure the corrected segment starts.
    pub depth: u32,
    /// Version of the policy that was diagnosed.
    pub policy_version: u64,
    /// What kind of failure was diagnosed.
    pub source: LabelSource,
}

/// One expert label: in `state`, the program should choose `action`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertLabel {
    /// The labelled state.
    pub state: PongState,
    /// The expert action.
    pub action: Action,
    /// Where it came from.
    pub provenance: Provenance,
}

/// Why a dataset file was refused.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file is not a dataset file or is damaged.
    #[error("not a valid fmrl dataset: {0}")]
    Format(String),
    /// Reading or writing failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    version: u32,
    obs_dim: usize,
    labels: usize,
}

/// The aggregated dataset.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    labels: Vec<ExpertLabel>,
    seen: HashSet<([u32; OBS_DIM], Action)>,
}

/// What one aggregation did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Aggregated {
    /// Labels added.
    pub added: usize,
    /// Labels already in D.
    pub duplicates: usize,
    /// Whether the batch was refused because it would exceed the capacity.
    pub refused_for_capacity: bool,
}

fn key(label: &ExpertLabel) -> ([u32; OBS_DIM], Action) {
    (observation_bits(&label.state), label.action)
}

/// A state's observation, bit for bit: how pairs of D are matched to a state.
pub fn observation_bits(state: &PongState) -> [u32; OBS_DIM] {
    state.observation().map(f32::to_bits)
}

impl Dataset {
    /// An empty dataset.
    pub fn new() -> Dataset {
        Dataset::default()
    }

    /// The labels, in the order they were added.
    pub fn labels(&self) -> &[ExpertLabel] {
        &self.labels
    }

    /// Number of labels.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether D is empty.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Adds one diagnosis's labels (minus duplicates) if the result fits in `capacity`.
    pub fn aggregate(&mut self, batch: &[ExpertLabel], capacity: usize) -> Aggregated {
        let mut keys = HashSet::new();
        let fresh: Vec<&ExpertLabel> =
            batch.iter().filter(|l| !self.seen.contains(&key(l)) && keys.insert(key(l))).collect();
        let duplicates = batch.len() - fresh.len();
        if self.labels.len() + fresh.len() > capacity {
            return Aggregated { added: 0, duplicates, refused_for_capacity: true };
        }
        for label in &fresh {
            self.seen.insert(key(label));
            self.labels.push((*label).clone());
        }
        Aggregated { added: fresh.len(), duplicates, refused_for_capacity: false }
    }

    /// Removes every label whose state equals `state` bit for bit (Algorithm 3's rule for a
    /// pair whose counterexample is spurious); returns how many went.
    pub fn remove_state(&mut self, state: &PongState) -> usize {
        let bits = observation_bits(state);
        let before = self.labels.len();
        self.labels.retain(|l| observation_bits(&l.state) != bits);
        self.seen = self.labels.iter().map(key).collect();
        before - self.labels.len()
    }

    /// The labels whose states are not among `excluded` (observations, bit for bit): the
    /// queries of Algorithm 3 once benign pairs leave them.
    pub fn without<'a>(
        &'a self,
        excluded: &'a BTreeSet<[u32; OBS_DIM]>,
    ) -> impl Iterator<Item = &'a ExpertLabel> + 'a {
        self.labels.iter().filter(|l| !excluded.contains(&observation_bits(&l.state)))
    }

    /// Writes the dataset file atomically.
    pub fn save(&self, path: &Path) -> Result<(), DatasetError> {
        let mut out = Vec::new();
        let header = Header {
            format: DATASET_FORMAT.into(),
            version: DATASET_VERSION,
            obs_dim: OBS_DIM,
            labels: self.labels.len(),
        };
        let encode = |e: serde_json::Error| DatasetError::Format(e.to_string());
        serde_json::to_writer(&mut out, &header).map_err(encode)?;
        out.push(b'\n');
        for label in &self.labels {
            serde_json::to_writer(&mut out, label).map_err(encode)?;
            out.push(b'\n');
        }
        out.flush()?;
        crate::files::write_atomically(path, &out)?;
        Ok(())
    }

    /// The dataset of `labels`, in order (as [`Dataset::labels`] returned them: no two with the
    /// same state and action).
    pub fn from_labels(labels: Vec<ExpertLabel>) -> Dataset {
        let mut dataset = Dataset::new();
        for label in labels {
            dataset.seen.insert(key(&label));
            dataset.labels.push(label);
        }
        dataset
    }

    /// Reads and checks a dataset file against the game `config`.
    pub fn load(path: &Path, config: &PongConfig) -> Result<Dataset, DatasetError> {
        Dataset::from_text(&std::fs::read_to_string(path)?, config)
    }

    /// Parses and checks the text of a dataset file (JSON lines: a header, then the labels).
    pub fn from_text(text: &str, config: &PongConfig) -> Result<Dataset, DatasetError> {
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let bad =
            |line: usize, msg: String| DatasetError::Format(format!("line {}: {msg}", line + 1));
        let (n, first) =
            lines.next().ok_or_else(|| DatasetError::Format("the file is empty".into()))?;
        let header: Header =
            serde_json::from_str(first).map_err(|e| bad(n, format!("bad header: {e}")))?;
        if header.format != DATASET_FORMAT {
            return Err(bad(
                n,
                format!("format is '{}', expected '{DATASET_FORMAT}'", header.format),
            ));
        }
        if header.version != DATASET_VERSION {
            return Err(bad(
                n,
                format!(
                    "version {} is not supported (this build reads {DATASET_VERSION})",
                    header.version
                ),
            ));
        }
        if header.obs_dim != OBS_DIM {
            return Err(bad(
                n,
                format!("states have {} dimensions, Pong states have {OBS_DIM}", header.obs_dim),
            ));
        }
        let mut dataset = Dataset::new();
        for (n, line) in lines {
            let label: ExpertLabel =
                serde_json::from_str(line).map_err(|e| bad(n, e.to_string()))?;
            label.state.validate(config).map_err(|e| bad(n, e.to_string()))?;
            dataset.seen.insert(key(&label));
            dataset.labels.push(label);
        }
        if dataset.labels.len() != header.labels {
            return Err(DatasetError::Format(format!(
                "the header announces {} labels but the file holds {} (truncated?)",
                header.labels,
                dataset.labels.len()
            )));
        }
        Ok(dataset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pong::serve;

    fn label(seed: u64, action: Action) -> ExpertLabel {
        let state = serve(&PongConfig::default(), seed);
        let provenance = Provenance {
            failure_id: seed,
            step: 3,
            alternative: action,
            depth: 2,
            policy_version: 1,
            source: LabelSource::Rollout,
        };
        ExpertLabel { state, action, provenance }
    }

    #[test]
    fn aggregation_dedups_and_respects_capacity() {
        let mut d = Dataset::new();
        let r = d.aggregate(
            &[label(1, Action::Left), label(1, Action::Left), label(2, Action::Right)],
            10,
        );
        assert_eq!((r.added, r.duplicates), (2, 1));
        let r = d.aggregate(&[label(2, Action::Right), label(3, Action::Stay)], 10);
        assert_eq!((r.added, r.duplicates), (1, 1));
        let r = d.aggregate(&[label(4, Action::Stay), label(5, Action::Stay)], 4);
        assert!(r.refused_for_capacity);
        assert_eq!(d.len(), 3);
        assert_eq!(d.remove_state(&label(2, Action::Stay).state), 1);
        assert_eq!(
            d.aggregate(&[label(2, Action::Right)], 10).added,
            1,
            "removed labels may come back"
        );
    }

    #[test]
    fn file_round_trip_is_exact() {
        let mut d = Dataset::new();
        let batch: Vec<ExpertLabel> =
            (0..200).map(|s| label(s, Action::ALL[s as usize % 3])).collect();
        d.aggregate(&batch, 1000);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.jsonl");
        d.save(&path).unwrap();
        let back = Dataset::load(&path, &PongConfig::default()).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn damaged_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.jsonl");
        let mut d = Dataset::new();
        d.aggregate(&[label(1, Action::Left), label(2, Action::Left)], 10);
        d.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let config = PongConfig::default();
        let err = |content: &str| {
            std::fs::write(&path, content).unwrap();
            Dataset::load(&path, &config).unwrap_err().to_string()
        };
        let lines: Vec<&str> = text.lines().collect();
        assert!(err(&lines[..2].join("\n")).contains("announces 2 labels but the file holds 1"));
        assert!(err(&text.replace("\"obs_dim\":5", "\"obs_dim\":6")).contains("6 dimensions"));
        assert!(err(&text.replace("fmrl-dataset", "other")).contains("format is 'other'"));
        assert!(err(&text.replace("\"paddle_x\":", "\"paddle_x\":7.0,\"x\":")).contains("line 2"));
        assert!(err("").contains("empty"));
    }
}
