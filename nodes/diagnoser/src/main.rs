//! diagnoser: Algorithm 2 as a node. It diagnoses the failed serves (`failures`) and the
//! genuine counterexamples (`counterexamples`) assigned to it — with `workers` diagnosers,
//! worker `worker_index` takes the items the shared rule `fmrl_core::delivery::owner` gives
//! it, so each is diagnosed exactly once — and publishes their labels (`expert_labels`). A
//! benign counterexample becomes a removal of its pair from D (`dataset_edits`). The policy
//! diagnosed is the one that failed, from `policy_weights`; an item naming a version that has
//! not arrived yet waits for it (`fmrl_core::pipeline::intake`, which also drops duplicates).

use anyhow::Context as _;
use fmrl_core::dataset::LabelSource;
use fmrl_core::diagnosis::{Diagnoser, DiagnosisConfig};
use fmrl_core::pipeline::book::PolicyBook;
use fmrl_core::pipeline::intake::{Admission, Intake, Ready, Versioned};
use fmrl_core::policy::{ForwardScratch, Policy};
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::repair::counterexample_failure;
use fmrl_core::verify::CounterexampleClass;
use fmrl_node::learning::{self, Diagnosed};
use fmrl_node::node::{start, Check, Param};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::{convert, node};
use futures::StreamExt;
use pong_msgs::{Counterexample, DatasetEdit, ExpertLabels, FailureEvent, PolicyWeights};

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "worker_index",
            default: ParamValue::Integer(0),
            description: "this diagnoser's index among `workers`, from 0",
            check: Check::NonNegative,
        },
        Param {
            name: "workers",
            default: ParamValue::Integer(1),
            description: "diagnosers sharing the work",
            check: Check::Positive,
        },
        Param {
            name: "max_pending",
            default: ParamValue::Integer(10_000),
            description: "items held while waiting for their policy version",
            check: Check::Positive,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_with("diagnoser", run())
}

/// Work waiting for its policy.
enum Item {
    Failure(FailureEvent),
    Counterexample(Counterexample),
}

impl Versioned for Item {
    fn version(&self) -> u64 {
        match self {
            Item::Failure(f) => f.trajectory.policy_version,
            Item::Counterexample(c) => c.policy_version,
        }
    }
}

struct Worker {
    pong: PongConfig,
    diagnoser: Diagnoser,
    scratch: ForwardScratch,
    producer: String,
    labels_seq: u64,
    edits_seq: u64,
    diagnosed: u64,
}

/// What diagnosing an item produced.
enum Answer {
    Labels(ExpertLabels),
    Edit(DatasetEdit),
    Nothing,
}

impl Worker {
    fn handle(&mut self, item: &Item, policy: &Policy) -> anyhow::Result<Answer> {
        match item {
            Item::Failure(event) => {
                let (trajectory, _) = convert::trajectory(&event.trajectory)?;
                let d = self.diagnoser.diagnose(policy, &trajectory, LabelSource::Rollout)?;
                let of = Diagnosed {
                    failure: &event.trajectory.id,
                    failure_id: trajectory.id,
                    policy_version: event.trajectory.policy_version,
                    source: LabelSource::Rollout,
                };
                Ok(Answer::Labels(self.labels(&of, &d)))
            }
            Item::Counterexample(cx) => {
                let info = learning::counterexample(cx, &self.pong)?;
                match info.class {
                    CounterexampleClass::Genuine => {
                        let failure = counterexample_failure(
                            &self.pong,
                            policy,
                            &info.state,
                            cx.query_index,
                            &mut self.scratch,
                        );
                        let d = self.diagnoser.diagnose(
                            policy,
                            &failure,
                            LabelSource::Counterexample,
                        )?;
                        let of = Diagnosed {
                            failure: &cx.id,
                            failure_id: cx.query_index,
                            policy_version: cx.policy_version,
                            source: LabelSource::Counterexample,
                        };
                        Ok(Answer::Labels(self.labels(&of, &d)))
                    }
                    CounterexampleClass::Benign => {
                        let id = learning::message_id(&self.producer, self.edits_seq);
                        self.edits_seq += 1;
                        self.diagnosed += 1;
                        Ok(Answer::Edit(learning::removal_msg(id, cx)))
                    }
                    CounterexampleClass::FloatArtifact => Ok(Answer::Nothing),
                }
            }
        }
    }

    fn labels(&mut self, of: &Diagnosed<'_>, d: &fmrl_core::diagnosis::Diagnosis) -> ExpertLabels {
        let id = learning::message_id(&self.producer, self.labels_seq);
        self.labels_seq += 1;
        self.diagnosed += 1;
        learning::diagnosis_msg(id, of, d)
    }
}

/// Diagnoses one item and publishes the answer.
async fn answer(
    worker: &mut Worker,
    ready: Ready<'_, Item>,
    labels_out: &ros2_client::Publisher<ExpertLabels>,
    edits_out: &ros2_client::Publisher<DatasetEdit>,
) {
    let Ready { item, policy, stand_in } = ready;
    if stand_in {
        tracing::debug!(
            wanted = item.version(),
            using = policy.version,
            "policy no longer kept: diagnosing with the latest"
        );
    }
    match worker.handle(&item, policy) {
        Ok(Answer::Labels(m)) => {
            tracing::debug!(failure = %learning::key(&m.failure), labels = m.labels.len(), unavoidable = m.unavoidable, "diagnosed");
            if let Err(e) = labels_out.async_publish(m).await {
                tracing::warn!(error = %e, "cannot publish expert labels");
            }
        }
        Ok(Answer::Edit(m)) => {
            if let Err(e) = edits_out.async_publish(m).await {
                tracing::warn!(error = %e, "cannot publish a dataset edit");
            }
        }
        Ok(Answer::Nothing) => {}
        Err(e) => tracing::warn!("refusing an item to diagnose: {e:#}"),
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("diagnoser", &params())?;
    let workers = u32::try_from(started.int("workers")?)
        .ok()
        .filter(|&n| n >= 1)
        .context("parameter workers must be at least 1")?;
    let index = u32::try_from(started.int("worker_index")?)
        .ok()
        .filter(|&i| i < workers)
        .with_context(|| format!("parameter worker_index must be in 0..{workers}"))?;
    let max_pending = started.count("max_pending")? as usize;
    let pong = PongConfig::default();
    let producer = started.producer();
    let failures_topic = started.topic(&topics::FAILURES)?;
    let cx_topic = started.topic(&topics::COUNTEREXAMPLES)?;
    let weights_topic = started.topic(&topics::POLICY_WEIGHTS)?;
    let labels_topic = started.topic(&topics::EXPERT_LABELS)?;
    let edits_topic = started.topic(&topics::DATASET_EDITS)?;
    let node = &mut started.node;
    let failures = node.create_subscription::<FailureEvent>(&failures_topic, None)?;
    let counterexamples = node.create_subscription::<Counterexample>(&cx_topic, None)?;
    let weights = node.create_subscription::<PolicyWeights>(&weights_topic, None)?;
    let labels_out = node.create_publisher::<ExpertLabels>(&labels_topic, None)?;
    let edits_out = node.create_publisher::<DatasetEdit>(&edits_topic, None)?;
    started.spawn_spinner()?;
    tracing::info!(worker = index, workers, "diagnosing my share of failures and counterexamples");

    let mut worker = Worker {
        diagnoser: Diagnoser::new(pong.clone(), DiagnosisConfig::default())?,
        pong,
        scratch: ForwardScratch::default(),
        producer,
        labels_seq: 0,
        edits_seq: 0,
        diagnosed: 0,
    };
    let mut book = PolicyBook::default();
    // Input topic 0: failures; 1: counterexamples.
    let mut intake: Intake<Item> = Intake::new(workers, index, 2, max_pending);
    let failure_stream = failures.async_stream().fuse();
    let cx_stream = counterexamples.async_stream().fuse();
    let weight_stream = weights.async_stream().fuse();
    futures::pin_mut!(failure_stream, cx_stream, weight_stream);
    loop {
        let item = futures::select! {
            w = weight_stream.next() => {
                match w {
                    Some(Ok((m, _))) => learning::take_weights(&mut book, &m),
                    Some(Err(e)) => tracing::warn!(error = %e, "unreadable policy weights"),
                    None => break,
                }
                None
            }
            f = failure_stream.next() => match f {
                Some(Ok((m, _))) => Some((0, learning::key(&m.trajectory.id), Item::Failure(m))),
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable failure event"); None }
                None => break,
            },
            c = cx_stream.next() => match c {
                Some(Ok((m, _))) => Some((1, learning::key(&m.id), Item::Counterexample(m))),
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable counterexample"); None }
                None => break,
            },
        };
        if let Some((topic, key, item)) = item {
            match intake.offer(topic, &key, item) {
                Admission::NotMine => {}
                Admission::Duplicate => tracing::debug!(%key, "duplicate delivery dropped"),
                Admission::Taken { gap, dropped_oldest } => {
                    if let Some((from, to)) = gap {
                        tracing::debug!(producer = %key.producer, from, to, "sequence gap (may belong to other diagnosers or arrive later)");
                    }
                    if dropped_oldest {
                        tracing::warn!(%key, max_pending, "too many items waiting for their policy: dropped the oldest");
                    }
                }
            }
        }
        // Work through everything whose policy is here, in arrival order.
        for ready in intake.ready(&book) {
            answer(&mut worker, ready, &labels_out, &edits_out).await;
        }
    }
    tracing::info!(diagnosed = worker.diagnosed, "shutting down");
    Ok(())
}
