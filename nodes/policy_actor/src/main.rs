//! policy_actor: answers every StateBatch with the greedy actions of the current policy.
//!
//! The policy comes from the `policy_file` parameter at start and from `policy_weights`
//! (RELIABLE + TRANSIENT_LOCAL, so a late joiner gets the current one); a weights message with
//! the wrong shape or a NaN is refused with a log line and the previous policy stays. Topics
//! (relative to the namespace): `states` (in), `actions` (out), `policy_weights` (in),
//! `pipeline_status` (in). `exploration` chooses how actions are picked: `greedy`, `sample`
//! (from the policy's softmax, as REINFORCE needs) or `auto` (sample while the learner's
//! phase is REINFORCE, greedy otherwise).

use anyhow::Context as _;
use fmrl_core::pipeline::Phase;
use fmrl_core::policy::{BatchScratch, ForwardScratch, Policy};
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::sample_action;
use fmrl_core::seeds::{Purpose, SeedStream};
use fmrl_node::convert;
use fmrl_node::learning;
use fmrl_node::node::{start, Check, Param};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use futures::StreamExt;
use pong_msgs::{ActionBatch, MessageId, PipelineStatus, PolicyWeights, StateBatch};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "policy_file",
            default: ParamValue::String(String::new()),
            description: "policy to act with until weights arrive on policy_weights",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "exploration",
            default: ParamValue::String("auto".into()),
            description: "greedy, sample, or auto (sample during the REINFORCE phase)",
            check: Check::OneOf(&["greedy", "sample", "auto"]),
            live: true,
        },
        Param {
            name: "seed",
            default: ParamValue::Integer(0),
            description: "seed of the sampling noise",
            check: Check::NonNegative,
            live: false,
        },
    ]
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Exploration {
    Greedy,
    Sample,
    Auto,
}

fn main() -> std::process::ExitCode {
    fmrl_node::node::main_with("policy_actor", run())
}

/// What the actor keeps between state batches.
struct Actor {
    config: PongConfig,
    exploration: Exploration,
    policy: Option<Policy>,
    phase: Option<Phase>,
    rng: ChaCha8Rng,
    producer: String,
    sequence: u64,
    scratch: ForwardScratch,
    batch_scratch: BatchScratch,
    observations: Vec<[f32; fmrl_core::pong::OBS_DIM]>,
    logits: Vec<f32>,
    chosen: Vec<fmrl_core::pong::Action>,
}

impl Actor {
    /// The reply to `batch`, or `None` (with a log line) for a batch it cannot answer.
    fn answer(&mut self, batch: StateBatch) -> Option<ActionBatch> {
        let Some(policy) = self.policy.as_ref() else {
            tracing::warn!(
                batch_step = batch.batch_step,
                "no policy yet: the state batch waits for weights"
            );
            return None;
        };
        if batch.env_ids.len() != batch.states.len() {
            tracing::warn!(
                batch_step = batch.batch_step,
                "refusing a state batch whose env_ids and states differ in length"
            );
            return None;
        }
        self.observations.clear();
        for s in &batch.states {
            match convert::valid_state(s, &self.config) {
                Ok(state) => self.observations.push(state.observation()),
                Err(e) => {
                    tracing::warn!(batch_step = batch.batch_step, "refusing a state batch: {e}");
                    return None;
                }
            }
        }
        let sample = match self.exploration {
            Exploration::Greedy => false,
            Exploration::Sample => true,
            Exploration::Auto => self.phase == Some(Phase::Reinforce),
        };
        if sample {
            self.chosen.clear();
            for o in &self.observations {
                self.chosen.push(sample_action(policy, o, &mut self.scratch, &mut self.rng));
            }
        } else {
            // One batched forward pass: the same actions as one pass per game.
            policy.act_rows(
                &self.observations,
                &mut self.batch_scratch,
                &mut self.logits,
                &mut self.chosen,
            );
        }
        let reply = ActionBatch {
            id: MessageId { producer: self.producer.clone(), sequence: self.sequence },
            batch_step: batch.batch_step,
            policy_version: policy.version,
            env_ids: batch.env_ids,
            actions: self.chosen.iter().map(|&a| convert::action_code(a)).collect(),
        };
        self.sequence += 1;
        Some(reply)
    }

    /// Takes the learner's phase from a status message.
    fn take_status(&mut self, m: &PipelineStatus) {
        match learning::directive(m) {
            Ok(d) => self.phase = Some(d.phase),
            Err(e) => tracing::warn!(producer = %m.id.producer, "refusing a pipeline status: {e}"),
        }
    }

    /// Takes new policy weights, or keeps the current policy if they do not convert.
    fn take_weights(&mut self, m: &PolicyWeights) {
        match convert::policy(m) {
            Ok(p) => {
                tracing::info!(version = p.version, "new policy weights");
                self.policy = Some(p);
            }
            Err(e) => {
                tracing::warn!(version = m.version, producer = %m.id.producer, "refusing policy weights: {e}")
            }
        }
    }
}

/// The policy of the `policy_file` parameter, if one is given.
/// The `exploration` parameter's current value (checked where it is declared).
fn read_exploration(started: &fmrl_node::node::Started) -> anyhow::Result<Exploration> {
    Ok(match started.string("exploration")?.as_str() {
        "greedy" => Exploration::Greedy,
        "sample" => Exploration::Sample,
        "auto" => Exploration::Auto,
        other => {
            anyhow::bail!("parameter exploration must be greedy, sample or auto, not '{other}'")
        }
    })
}

fn initial_policy(file: &str) -> anyhow::Result<Option<Policy>> {
    if file.is_empty() {
        return Ok(None);
    }
    let policy = Policy::load(std::path::Path::new(file))
        .with_context(|| format!("cannot load policy '{file}'"))?;
    Ok(Some(policy))
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("policy_actor", &params())?;
    let exploration = read_exploration(&started)?;
    let noise = SeedStream::new(started.int("seed")? as u64, Purpose::Noise).serve_seed(3);
    let mut actor = Actor {
        config: PongConfig::default(),
        exploration,
        policy: initial_policy(&started.string("policy_file")?)?,
        phase: None,
        rng: ChaCha8Rng::seed_from_u64(noise),
        producer: started.producer(),
        sequence: 0,
        scratch: ForwardScratch::default(),
        batch_scratch: BatchScratch::default(),
        observations: Vec::new(),
        logits: Vec::new(),
        chosen: Vec::new(),
    };
    let status = started.subscription::<PipelineStatus>(&topics::PIPELINE_STATUS)?;
    let states = started.subscription::<StateBatch>(&topics::STATES)?;
    let actions = started.publisher::<ActionBatch>(&topics::ACTIONS)?;
    let weights = started.subscription::<PolicyWeights>(&topics::POLICY_WEIGHTS)?;
    started.spawn_spinner()?;
    let state_stream = states.async_stream().fuse();
    let weight_stream = weights.async_stream().fuse();
    let status_stream = status.async_stream().fuse();
    futures::pin_mut!(state_stream, weight_stream, status_stream);
    let mut seen = started.version();
    loop {
        futures::select! {
            m = status_stream.next() => match m {
                Some(Ok((m, _))) => actor.take_status(&m),
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable pipeline status"),
                None => break,
            },
            w = weight_stream.next() => match w {
                Some(Ok((m, _))) => actor.take_weights(&m),
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable policy weights"),
                None => break,
            },
            s = state_stream.next() => match s {
                Some(Ok((batch, _))) => {
                    if started.changed_since(&mut seen) {
                        actor.exploration = read_exploration(&started)?;
                    }
                    let Some(reply) = actor.answer(batch) else { continue };
                    if let Err(e) = actions.async_publish(reply).await {
                        tracing::warn!(error = %e, "cannot publish actions");
                    }
                }
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable state batch"),
                None => break,
            },
        }
    }
    tracing::info!("shutting down");
    Ok(())
}
