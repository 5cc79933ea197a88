//! fuzz_seeds: writes valid inputs for the cargo-fuzz targets in `fuzz/` (one folder per
//! target under the given directory): a CDR sample of every message type the nodes receive,
//! a policy file, a dataset file and a small MCAP bag. scripts/fuzz.sh runs it first, so the
//! fuzzers start from real inputs rather than from nothing.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use fmrl_core::bag::{BagWriter, RecordedQos, TopicSpec, WriterOptions};
use fmrl_core::dataset::{Dataset, ExpertLabel, LabelSource, Provenance};
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::{serve, Action, Outcome, PongConfig};
use fmrl_core::trajectory::Trajectory;
use fmrl_node::convert::{game_state, label_msg, trajectory_msg, weights};
use fmrl_node::topics::to_cdr;
use pong_msgs as msg;

fn id(sequence: u64) -> msg::MessageId {
    msg::MessageId { producer: "/fmrl/pair_0/pong_sim".into(), sequence }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// The target's selector byte (see fuzz/fuzz_targets/cdr_messages.rs) before the CDR bytes.
fn cdr_seed(dir: &Path, selector: u8, name: &str, cdr: Vec<u8>) -> anyhow::Result<()> {
    write(dir, name, &[vec![selector], cdr].concat())
}

fn main() -> anyhow::Result<()> {
    let out = PathBuf::from(std::env::args().nth(1).context("usage: fuzz_seeds <corpus dir>")?);
    let config = PongConfig::default();
    let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 1)?;
    let state = serve(&config, 7);
    let t = Trajectory {
        id: 3,
        serve_seed: Some(7),
        policy_version: 2,
        initial_state: state,
        actions: vec![Action::Left, Action::Stay, Action::Right],
    };
    let traj = trajectory_msg(&t, Outcome::Missed, id(3));
    let provenance = Provenance {
        failure_id: 3,
        step: 2,
        alternative: Action::Right,
        depth: 1,
        policy_version: 2,
        source: LabelSource::Rollout,
    };
    let label = ExpertLabel { state, action: Action::Right, provenance };
    let labels = msg::ExpertLabels {
        id: id(4),
        failure: id(1),
        policy_version: 2,
        labels: vec![label_msg(&label)],
        ..Default::default()
    };

    let cdr = out.join("cdr_messages");
    let batch = msg::StateBatch {
        id: id(0),
        batch_step: 1,
        policy_version: 2,
        env_ids: vec![0, 1],
        states: vec![game_state(&state), game_state(&serve(&config, 8))],
    };
    cdr_seed(&cdr, 0, "state_batch", to_cdr(&batch))?;
    let actions = msg::ActionBatch {
        id: id(1),
        batch_step: 1,
        policy_version: 2,
        env_ids: vec![0, 1],
        actions: vec![0, 2],
    };
    cdr_seed(&cdr, 1, "action_batch", to_cdr(&actions))?;
    cdr_seed(&cdr, 2, "trajectory", to_cdr(&traj))?;
    let failure = msg::FailureEvent { id: id(2), trajectory: traj.clone() };
    cdr_seed(&cdr, 3, "failure_event", to_cdr(&failure))?;
    cdr_seed(&cdr, 4, "policy_weights", to_cdr(&weights(&policy, id(5))))?;
    cdr_seed(&cdr, 5, "expert_labels", to_cdr(&labels))?;
    let dataset = msg::Dataset { id: id(6), labels: labels.labels.clone(), ..Default::default() };
    cdr_seed(&cdr, 6, "dataset", to_cdr(&dataset))?;
    cdr_seed(&cdr, 7, "dataset_edit", to_cdr(&msg::DatasetEdit::default()))?;
    let cx = msg::Counterexample {
        id: id(7),
        expert_state: game_state(&state),
        state: game_state(&state),
        action: 2,
        ..Default::default()
    };
    cdr_seed(&cdr, 8, "counterexample", to_cdr(&cx))?;
    cdr_seed(&cdr, 9, "verification_report", to_cdr(&msg::VerificationReport::default()))?;
    let status = msg::PipelineStatus { phase: "dagger".into(), ..Default::default() };
    cdr_seed(&cdr, 10, "pipeline_status", to_cdr(&status))?;
    cdr_seed(&cdr, 11, "game_state", to_cdr(&game_state(&state)))?;
    let one_label = label_msg(&label);
    cdr_seed(&cdr, 12, "expert_label", to_cdr(&one_label))?;
    cdr_seed(&cdr, 13, "provenance", to_cdr(&one_label.provenance))?;
    cdr_seed(&cdr, 14, "message_id", to_cdr(&id(9)))?;
    let finished =
        msg::TrajectoryBatch { id: id(10), batch_step: 4, trajectories: vec![traj.clone()] };
    cdr_seed(&cdr, 15, "trajectory_batch", to_cdr(&finished))?;

    write(&out.join("policy_file"), "random.fmrlpol", &policy.to_bytes())?;

    let mut d = Dataset::new();
    d.aggregate(&[label.clone(), ExpertLabel { state: serve(&config, 9), ..label }], 100);
    let tmp = out.join("dataset_file");
    std::fs::create_dir_all(&tmp)?;
    d.save(&tmp.join("two_labels.jsonl"))?;

    let bag_dir = std::env::temp_dir().join(format!("fmrl-fuzz-seed-bag-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&bag_dir);
    let mut bag = BagWriter::create(&bag_dir, WriterOptions::default())?;
    let topic = bag.add_topic(TopicSpec {
        name: "/fmrl/trajectories".into(),
        type_name: "pong_msgs/msg/Trajectory".into(),
        schema: pong_msgs::definitions::ros2msg_schema("pong_msgs/msg/Trajectory")
            .context("no schema for Trajectory")?,
        qos: RecordedQos { depth: Some(10), reliable: true, transient_local: false },
    });
    for i in 0..3 {
        bag.write(topic, 1_000_000_000 * (i + 1), 0, &to_cdr(&traj))?;
    }
    bag.finish()?;
    let file = fmrl_core::bag::reader::bag_files(&bag_dir)?.remove(0);
    let bytes = std::fs::read(&file)?;
    write(&out.join("mcap_file"), "three_trajectories.mcap", &bytes)?;
    let _ = std::fs::remove_dir_all(&bag_dir);
    println!("{}", serde_json::json!({ "corpus": out, "targets": 4 }));
    Ok(())
}
