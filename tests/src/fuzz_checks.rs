//! The checks of the cargo-fuzz targets in `fuzz/`, here so that the inputs the fuzzers found
//! (`fuzz/regressions/<target>/`) are replayed by `cargo test` (tests/tests/fuzz_regressions.rs)
//! without cargo-fuzz. Each takes arbitrary bytes, runs one decoder of untrusted input the way
//! fmrl uses it, and panics only on a real fault.

use std::path::Path;

use fmrl_core::bag::read_mcap;
use fmrl_core::dataset::Dataset;
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use fmrl_node::topics::{from_cdr, to_cdr};
use fmrl_node::{convert, learning};
use pong_msgs as msg;

/// A fuzz target's check.
pub type Check = fn(&[u8]);

/// The targets, by name (the folder names under `fuzz/regressions/`).
pub const TARGETS: [(&str, Check); 4] = [
    ("cdr_messages", cdr_messages),
    ("policy_file", policy_file),
    ("dataset_file", dataset_file),
    ("mcap_file", mcap_file),
];

fn round_trip<M>(bytes: &[u8]) -> Option<M>
where
    M: serde::Serialize + serde::de::DeserializeOwned,
{
    let m: M = from_cdr(bytes).ok()?;
    let encoded = to_cdr(&m);
    let again: M = from_cdr(&encoded).expect("a decoded message re-encodes");
    // Compared as bytes: a NaN field is not equal to itself.
    assert_eq!(to_cdr(&again), encoded, "decode(encode(m)) != m");
    Some(m)
}

/// CDR bytes as they arrive from the network, decoded as each of the 16 message types (the first
/// byte picks the type) and passed through the conversion the receiving node applies. A
/// message that decodes must encode and decode back to the same bytes.
pub fn cdr_messages(data: &[u8]) {
    let Some((&which, bytes)) = data.split_first() else { return };
    let pong = PongConfig::default();
    match which % 16 {
        0 => {
            if let Some(m) = round_trip::<msg::StateBatch>(bytes) {
                for s in &m.states {
                    let _ = convert::valid_state(s, &pong);
                }
            }
        }
        1 => {
            if let Some(m) = round_trip::<msg::ActionBatch>(bytes) {
                for &a in &m.actions {
                    let _ = convert::action(a);
                }
            }
        }
        2 => {
            if let Some(m) = round_trip::<msg::Trajectory>(bytes) {
                let _ = convert::trajectory(&m);
            }
        }
        3 => {
            if let Some(m) = round_trip::<msg::FailureEvent>(bytes) {
                let _ = convert::trajectory(&m.trajectory);
            }
        }
        4 => {
            if let Some(m) = round_trip::<msg::PolicyWeights>(bytes) {
                if let Ok(p) = convert::policy(&m) {
                    let _ = p.net.forward(&[0.5; 5]);
                }
            }
        }
        5 => {
            if let Some(m) = round_trip::<msg::ExpertLabels>(bytes) {
                let _ = learning::diagnosis_answer(&m, &pong);
            }
        }
        6 => {
            if let Some(m) = round_trip::<msg::Dataset>(bytes) {
                let _ = learning::dataset_labels(&m, &pong);
            }
        }
        7 => {
            if let Some(m) = round_trip::<msg::DatasetEdit>(bytes) {
                let _ = learning::removal(&m, &pong);
            }
        }
        8 => {
            if let Some(m) = round_trip::<msg::Counterexample>(bytes) {
                let _ = learning::counterexample(&m, &pong);
            }
        }
        9 => {
            if let Some(m) = round_trip::<msg::VerificationReport>(bytes) {
                let _ = learning::share_report(&m);
            }
        }
        10 => {
            if let Some(m) = round_trip::<msg::PipelineStatus>(bytes) {
                let _ = learning::directive(&m);
            }
        }
        11 => {
            if let Some(m) = round_trip::<msg::GameState>(bytes) {
                let _ = convert::valid_state(&m, &pong);
            }
        }
        12 => {
            if let Some(m) = round_trip::<msg::ExpertLabel>(bytes) {
                let _ = convert::label(&m, &pong);
            }
        }
        13 => {
            round_trip::<msg::Provenance>(bytes);
        }
        14 => {
            if let Some(m) = round_trip::<msg::MessageId>(bytes) {
                let _ = learning::key(&m);
            }
        }
        _ => {
            if let Some(m) = round_trip::<msg::TrajectoryBatch>(bytes) {
                for t in &m.trajectories {
                    let _ = convert::trajectory(t);
                }
            }
        }
    }
}

/// The bytes of a `.fmrlpol` file, as they are and with their checksum made right (so the
/// fuzzer gets past it to the header and the parameters). One that loads must evaluate and
/// save to bytes that load back to the same policy.
pub fn policy_file(data: &[u8]) {
    policy_bytes(data);
    if data.len() >= 20 {
        let mut fixed = data.to_vec();
        let body = fixed.len() - 4;
        let crc = crc32fast::hash(&fixed[..body]);
        fixed[body..].copy_from_slice(&crc.to_le_bytes());
        policy_bytes(&fixed);
    }
}

fn policy_bytes(data: &[u8]) {
    let Ok(p) = Policy::from_bytes(data) else { return };
    let _ = p.net.forward(&[0.5; 5]);
    let again = Policy::from_bytes(&p.to_bytes()).expect("a loaded policy saves and loads again");
    assert_eq!(again.to_bytes(), p.to_bytes());
}

/// The text of a dataset file (JSON lines). One that loads must save to text that loads back
/// to the same labels.
pub fn dataset_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let config = PongConfig::default();
    let Ok(d) = Dataset::from_text(text, &config) else { return };
    let dir = std::env::temp_dir().join(format!("fmrl-fuzz-dataset-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join("d.jsonl");
    d.save(&path).expect("a loaded dataset saves");
    let again = Dataset::load(&path, &config).expect("a saved dataset loads");
    assert_eq!(again.labels(), d.labels());
}

/// The bytes of an MCAP file, read the way `fmrl bag` and the player read a bag: every message
/// that can be read, then a report of what was wrong.
pub fn mcap_file(data: &[u8]) {
    let mut messages = Vec::new();
    let report = read_mcap(data, Path::new("fuzz.mcap"), &mut messages);
    assert_eq!(report.messages as usize, messages.len());
}
