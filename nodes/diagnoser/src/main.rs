//! diagnoser: Algorithm 2 as a node. It diagnoses the failed serves (`failures`) and the
//! genuine counterexamples (`counterexamples`) assigned to it — with `workers` diagnosers,
//! worker `worker_index` takes the items the shared rule `fmrl_core::delivery::owner` gives
//! it, so each is diagnosed exactly once — and publishes their labels (`expert_labels`). A
//! benign counterexample becomes a removal of its pair from D (`dataset_edits`). The policy
//! diagnosed is the one that failed, from `policy_weights`; an item naming a version that has
//! not arrived yet waits for it (`fmrl_core::pipeline::intake`, which also drops duplicates).

use fmrl_core::dataset::LabelSource;
use fmrl_core::delivery::MessageKey;
use fmrl_core::diagnosis::{Diagnoser, DiagnosisConfig};
use fmrl_core::pipeline::book::PolicyBook;
use fmrl_core::pipeline::intake::{Admission, Intake, Ready, Versioned};
use fmrl_core::policy::{ForwardScratch, Policy};
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::repair::{counterexample_failure, counterexample_label};
use fmrl_core::verify::CounterexampleClass;
use fmrl_node::learning::{self, Diagnosed, Ids};
use fmrl_node::node::{start, Check, Param, Started};
use fmrl_node::receive::{self, input};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::{convert, game, node};
use futures::StreamExt;
use pong_msgs::{Counterexample, DatasetEdit, ExpertLabels, FailureEvent, PolicyWeights};

fn params() -> Vec<Param> {
    vec![
        game::catch_margin_param(),
        Param {
            name: "worker_index",
            default: ParamValue::Integer(0),
            description: "this diagnoser's index among `workers`, from 0",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "workers",
            default: ParamValue::Integer(1),
            description: "diagnosers sharing the work",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "max_pending",
            default: ParamValue::Integer(10_000),
            description: "items held while waiting for their policy version",
            check: Check::Positive,
            live: false,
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
    labels_ids: Ids,
    edits_ids: Ids,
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
                        let mut d = self.diagnoser.diagnose(
                            policy,
                            &failure,
                            LabelSource::Counterexample,
                        )?;
                        // The counterexample state itself is labelled too (the repair's fix).
                        let own = counterexample_label(&failure, &d, cx.query_index as usize);
                        d.labels.extend(own);
                        let of = Diagnosed {
                            failure: &cx.id,
                            failure_id: cx.query_index,
                            policy_version: cx.policy_version,
                            source: LabelSource::Counterexample,
                        };
                        Ok(Answer::Labels(self.labels(&of, &d)))
                    }
                    CounterexampleClass::Benign => {
                        let id = self.edits_ids.take();
                        self.diagnosed += 1;
                        Ok(Answer::Edit(learning::removal_msg(id, cx)))
                    }
                    CounterexampleClass::FloatArtifact => Ok(Answer::Nothing),
                }
            }
        }
    }

    fn labels(&mut self, of: &Diagnosed<'_>, d: &fmrl_core::diagnosis::Diagnosis) -> ExpertLabels {
        let id = self.labels_ids.take();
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

/// Which share of the work is this diagnoser's.
struct Share {
    index: u32,
    workers: u32,
    max_pending: usize,
}

impl Share {
    fn read(started: &Started) -> anyhow::Result<Share> {
        let (index, workers) = started.work_share()?;
        Ok(Share { index, workers, max_pending: started.count("max_pending")? as usize })
    }
}

/// An input: new weights or an item to diagnose.
enum Input {
    Weights(PolicyWeights),
    /// The input topic (0: failures, 1: counterexamples), the item's key and the item.
    Item(usize, MessageKey, Item),
    Skipped,
    Closed,
}

impl receive::Inputs for Input {
    fn skipped() -> Input {
        Input::Skipped
    }
    fn closed() -> Input {
        Input::Closed
    }
}

/// Offers an item to the intake and logs what became of it.
fn offer(
    intake: &mut Intake<Item>,
    max_pending: usize,
    topic: usize,
    key: &MessageKey,
    item: Item,
) {
    match intake.offer(topic, key, item) {
        Admission::NotMine => {}
        Admission::Duplicate => tracing::debug!(%key, "duplicate delivery dropped"),
        Admission::Taken { gap, dropped_oldest } => {
            if let Some((from, to)) = gap {
                let producer = &key.producer;
                tracing::debug!(%producer, from, to, "sequence gap (may belong to other diagnosers or arrive later)");
            }
            if dropped_oldest {
                tracing::warn!(%key, max_pending, "too many items waiting for their policy: dropped the oldest");
            }
        }
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("diagnoser", &params())?;
    let share = Share::read(&started)?;
    let pong = game::training_game(&started)?;
    let failures = started.subscription::<FailureEvent>(&topics::FAILURES)?;
    let counterexamples = started.subscription::<Counterexample>(&topics::COUNTEREXAMPLES)?;
    let weights = started.subscription::<PolicyWeights>(&topics::POLICY_WEIGHTS)?;
    let labels_out = started.publisher::<ExpertLabels>(&topics::EXPERT_LABELS)?;
    let edits_out = started.publisher::<DatasetEdit>(&topics::DATASET_EDITS)?;
    started.spawn_spinner()?;
    let (index, workers) = (share.index, share.workers);
    tracing::info!(worker = index, workers, "diagnosing my share of failures and counterexamples");
    let mut worker = Worker {
        diagnoser: Diagnoser::new(pong.clone(), DiagnosisConfig::default())?,
        pong,
        scratch: ForwardScratch::default(),
        labels_ids: Ids::new(&started.producer()),
        edits_ids: Ids::new(&started.producer()),
        diagnosed: 0,
    };
    let mut book = PolicyBook::default();
    // Input topic 0: failures; 1: counterexamples.
    let mut intake: Intake<Item> = Intake::new(workers, index, 2, share.max_pending);
    let failure_stream = failures.async_stream().fuse();
    let cx_stream = counterexamples.async_stream().fuse();
    let weight_stream = weights.async_stream().fuse();
    futures::pin_mut!(failure_stream, cx_stream, weight_stream);
    loop {
        let next = futures::select! {
            w = weight_stream.next() => input(w, "policy weights", |(m, _)| Input::Weights(m)),
            f = failure_stream.next() => input(f, "failure event", |(m, _): (FailureEvent, _)| {
                Input::Item(0, learning::key(&m.trajectory.id), Item::Failure(m))
            }),
            c = cx_stream.next() => input(c, "counterexample", |(m, _): (Counterexample, _)| {
                Input::Item(1, learning::key(&m.id), Item::Counterexample(m))
            }),
        };
        match next {
            Input::Weights(m) => learning::take_weights(&mut book, &m),
            Input::Item(topic, key, item) => {
                offer(&mut intake, share.max_pending, topic, &key, item)
            }
            Input::Skipped => continue,
            Input::Closed => break,
        }
        // Work through everything whose policy is here, in arrival order.
        for ready in intake.ready(&book) {
            answer(&mut worker, ready, &labels_out, &edits_out).await;
        }
    }
    tracing::info!(diagnosed = worker.diagnosed, "shutting down");
    Ok(())
}
