//! pong_sim: steps a batch of Pong games, one StateBatch out and one ActionBatch back per tick,
//! and publishes every finished serve (trajectories: gathered for `trajectory_batch_ms`, then
//! sent as TrajectoryBatch samples that fit a datagram) and every miss (failures).
//!
//! Parameters: `envs` (games per batch), `seed` and `stream` (where serve seeds come from:
//! `evaluation` or `training`), `serves` (stop after this many; 0 runs until shut down),
//! `action_timeout_ms` (0: wait for ever), `spin_wait_us` (busy-wait for answers first),
//! `reinforce_envs` (games stepped during REINFORCE),
//! `view_hz` and `view_games` (the live view).
//! Topics (relative to the namespace): `states` (out), `actions` (in), `trajectories` and
//! `failures` (out), `pipeline_status` (in), `view` (out, visualization_msgs/MarkerArray).
//! Following the learner's status (`fmrl_core::pipeline::Gate`), it plays each policy version
//! up to the serve (and, in DAgger, failure) quotas the status gives, reports misses as
//! failures only in DAgger and only for the version the status names, and waits during
//! verification. Without a status it plays and reports every miss. On finishing it prints one JSON summary on stdout.

use std::time::Duration;

use anyhow::Context as _;
use fmrl_core::histogram::Histogram;
use fmrl_core::pipeline::{Gate, Phase};
use fmrl_core::pong::{Action, Outcome, PongBatch, PongConfig, PongState};
use fmrl_core::seeds::{Purpose, SeedStream};
use fmrl_core::trajectory::Trajectory;
use fmrl_node::convert;
use fmrl_node::learning;
use fmrl_node::node::{start, Check, Param};
use fmrl_node::receive;
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::view::game_markers;
use pong_msgs::view::{MarkerArray, Time};
use pong_msgs::{
    ActionBatch, FailureEvent, MessageId, PipelineStatus, StateBatch, TrajectoryBatch,
};
use ros2_client::Publisher;

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "envs",
            default: ParamValue::Integer(64),
            description: "games stepped per batch",
            check: Check::Positive,
        },
        Param {
            name: "seed",
            default: ParamValue::Integer(1),
            description: "seed of the serve stream",
            check: Check::NonNegative,
        },
        Param {
            name: "stream",
            default: ParamValue::String("evaluation".into()),
            description: "serve stream: evaluation or training",
            check: Check::OneOf(&["evaluation", "training"]),
        },
        Param {
            name: "serves",
            default: ParamValue::Integer(0),
            description: "serves to play, 0 for no limit",
            check: Check::NonNegative,
        },
        Param {
            name: "action_timeout_ms",
            default: ParamValue::Integer(10_000),
            description: "longest wait for an action batch (0: no limit)",
            check: Check::NonNegative,
        },
        Param {
            name: "spin_wait_us",
            default: ParamValue::Integer(0),
            description: "busy-wait up to this many microseconds for each action batch before sleeping: a shorter round trip where a core is free, at that core's cost (0: off)",
            check: Check::NonNegative,
        },
        Param {
            name: "reinforce_envs",
            default: ParamValue::Integer(64),
            description: "games stepped during the REINFORCE phase (at most envs)",
            check: Check::Positive,
        },
        Param {
            name: "trajectory_batch_ms",
            default: ParamValue::Integer(10),
            description: "finished serves gather this many ms (0: a step), then go out as TrajectoryBatch samples of one datagram",
            check: Check::NonNegative,
        },
        Param {
            name: "view_hz",
            default: ParamValue::Double(10.0),
            description: "frames per second of the MarkerArray view (0: off)",
            check: Check::NonNegativeReal,
        },
        Param {
            name: "view_games",
            default: ParamValue::Integer(4),
            description: "games shown in the view",
            check: Check::NonNegative,
        },
    ]
}

fn apply_status(gate: &mut Gate, m: &PipelineStatus) {
    match learning::directive(m) {
        Ok(d) => gate.apply(d),
        Err(e) => tracing::warn!(producer = %m.id.producer, "refusing a pipeline status: {e}"),
    }
}

fn main() -> std::process::ExitCode {
    fmrl_node::node::main_with("pong_sim", run())
}

/// How long to wait for an answer before sending a state batch again.
const RESEND: Duration = Duration::from_millis(500);

/// Finished serves not yet published. Failures go out at the next chance; trajectories
/// gather for `period` (each sample costs the DDS a wake-up on every reader, whatever its
/// size) and go out as TrajectoryBatch samples that each fit a datagram
/// (`topics::max_batched_sample_bytes`), and at once when play pauses or ends.
struct Finished {
    producer: String,
    period: Duration,
    /// Largest TrajectoryBatch sample, bytes.
    max_sample: usize,
    trajectories: Vec<pong_msgs::Trajectory>,
    failures: Vec<FailureEvent>,
    last_batch: std::time::Instant,
    batches: u64,
}

impl Finished {
    async fn publish(
        &mut self,
        batch_step: u64,
        all: bool,
        trajectories: &Publisher<TrajectoryBatch>,
        failures: &Publisher<FailureEvent>,
    ) -> anyhow::Result<()> {
        if !self.trajectories.is_empty() && (all || self.last_batch.elapsed() >= self.period) {
            self.last_batch = std::time::Instant::now();
            let header = TrajectoryBatch {
                id: MessageId { producer: self.producer.clone(), sequence: self.batches },
                batch_step,
                trajectories: Vec::new(),
            };
            let all = std::mem::take(&mut self.trajectories);
            for part in topics::split_to_fit(all, self.max_sample, &header) {
                let batch = TrajectoryBatch {
                    id: MessageId { producer: self.producer.clone(), sequence: self.batches },
                    batch_step,
                    trajectories: part,
                };
                self.batches += 1;
                trajectories.async_publish(batch).await.context("cannot publish trajectories")?;
            }
        }
        for event in self.failures.drain(..) {
            failures.async_publish(event).await.context("cannot publish a failure")?;
        }
        Ok(())
    }
}

struct Game {
    serve: u64,
    seed: u64,
    initial: PongState,
    actions: Vec<Action>,
    active: bool,
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("pong_sim", &params())?;
    let envs = usize::try_from(started.int("envs")?)
        .ok()
        .filter(|&n| n > 0)
        .context("parameter envs must be at least 1")?;
    let serves_limit =
        u64::try_from(started.int("serves")?).context("parameter serves must be >= 0")?;
    let purpose = match started.string("stream")?.as_str() {
        "evaluation" => Purpose::Evaluation,
        "training" => Purpose::Training,
        other => anyhow::bail!("parameter stream must be evaluation or training, not '{other}'"),
    };
    let stream = SeedStream::new(started.int("seed")? as u64, purpose);
    let timeout = match started.count("action_timeout_ms")? {
        0 => Duration::MAX,
        ms => Duration::from_millis(ms),
    };
    let spin_wait = Duration::from_micros(started.count("spin_wait_us")?);
    let view_period = match started.double("view_hz")? {
        hz if hz > 0.0 && hz.is_finite() => Some(Duration::from_secs_f64(1.0 / hz)),
        _ => None,
    };
    let view_games = started.count("view_games")? as usize;
    let reinforce_envs = (started.count("reinforce_envs")? as usize).max(1);
    let producer = started.producer();

    let states_topic = started.topic(&topics::STATES)?;
    let actions_topic = started.topic(&topics::ACTIONS)?;
    let traj_topic = started.topic(&topics::TRAJECTORIES)?;
    let fail_topic = started.topic(&topics::FAILURES)?;
    let status_topic = started.topic(&topics::PIPELINE_STATUS)?;
    let view_topic = started.topic(&topics::VIEW)?;
    let node = &mut started.node;
    let status = node.create_subscription::<PipelineStatus>(&status_topic, None)?;
    let view = node.create_publisher::<MarkerArray>(&view_topic, None)?;
    let states = node.create_publisher::<StateBatch>(&states_topic, None)?;
    let actions = node.create_subscription::<ActionBatch>(&actions_topic, None)?;
    let trajectories = node.create_publisher::<TrajectoryBatch>(&traj_topic, None)?;
    let failures = node.create_publisher::<FailureEvent>(&fail_topic, None)?;
    started.spawn_spinner()?;

    let config = PongConfig::default();
    let width = if serves_limit > 0 { envs.min(serves_limit as usize) } else { envs };
    let mut next_serve = 0u64;
    let mut games: Vec<Game> = Vec::with_capacity(width);
    let mut seeds = Vec::with_capacity(width);
    for _ in 0..width {
        let seed = stream.serve_seed(next_serve);
        seeds.push(seed);
        games.push(Game {
            serve: next_serve,
            seed,
            initial: fmrl_core::pong::serve(&config, seed),
            actions: Vec::new(),
            active: true,
        });
        next_serve += 1;
    }
    let mut batch = PongBatch::new(config.clone(), &seeds)?;
    tracing::info!(envs = width, "waiting for a policy_actor");
    states.wait_for_subscription(&started.node).await;
    let (mut sequence, mut traj_seq, mut fail_seq) = (0u64, 0u64, 0u64);
    let (mut played, mut misses, mut ticks) = (0u64, 0u64, 0u64);
    let mut batch_step = 0u64;
    let mut gate = Gate::new();
    let mut last_view: Option<std::time::Instant> = None;
    // Send to accepted answer (resends included): the round trip `fmrl bench` reports.
    let mut round_trips = Histogram::default();
    // Finished serves wait here and go out while the actor computes the next step's actions:
    // publishing them is off the round trip's critical path.
    let mut pending = Finished {
        producer: producer.clone(),
        period: Duration::from_millis(started.count("trajectory_batch_ms")?),
        max_sample: topics::max_batched_sample_bytes(),
        trajectories: Vec::new(),
        failures: Vec::new(),
        last_batch: std::time::Instant::now(),
        batches: 0,
    };
    tracing::info!(max_sample_bytes = pending.max_sample, "trajectory samples");
    let play_started = std::time::Instant::now();
    while games.iter().any(|g| g.active) {
        // Follow the learner: take every status that arrived, and wait while told to.
        loop {
            while let Ok(Some((m, _))) = status.take() {
                apply_status(&mut gate, &m);
            }
            if gate.may_play() {
                break;
            }
            pending.publish(batch_step, true, &trajectories, &failures).await?;
            tracing::debug!(directive = ?gate.directive(), "paused by the learner's status");
            match status.async_take().await {
                Ok((m, _)) => apply_status(&mut gate, &m),
                Err(e) => tracing::warn!(error = %e, "unreadable pipeline status"),
            }
        }
        if let Some(period) = view_period {
            if last_view.is_none_or(|t| t.elapsed() >= period) {
                last_view = Some(std::time::Instant::now());
                let shown = &batch.states()[..view_games.min(width)];
                let markers = game_markers(shown, &config, "map", Time::now());
                if let Err(e) = view.async_publish(markers).await {
                    tracing::debug!(error = %e, "cannot publish the view");
                }
            }
        }
        // REINFORCE learns from one update's worth of serves per policy version; more games in
        // flight than that collapsed it (launch_scripts/fmrl_params.yaml has the figures).
        let in_reinforce = gate.directive().is_some_and(|d| d.phase == Phase::Reinforce);
        let stepped = if in_reinforce { reinforce_envs.min(width) } else { width };
        let env_ids: Vec<u32> =
            (0..stepped).filter(|&i| games[i].active).map(|i| i as u32).collect();
        let message = StateBatch {
            id: MessageId { producer: producer.clone(), sequence: 0 },
            batch_step,
            policy_version: 0,
            env_ids: env_ids.clone(),
            states: env_ids
                .iter()
                .map(|&i| convert::game_state(&batch.states()[i as usize]))
                .collect(),
        };
        // Sent again every RESEND until answered: a subscriber that matched after the first
        // send (another tool's reader can satisfy wait_for_subscription first) still gets it.
        let asked = std::time::Instant::now();
        let reply = 'answered: loop {
            let mut send = message.clone();
            send.id.sequence = sequence;
            sequence += 1;
            states.async_publish(send).await.context("cannot publish states")?;
            pending.publish(batch_step, false, &trajectories, &failures).await?;
            let resend_at = tokio::time::Instant::now() + RESEND;
            loop {
                match receive::take_within(&actions, spin_wait, resend_at).await {
                    None if asked.elapsed() >= timeout => {
                        anyhow::bail!("no action batch for step {batch_step} within {timeout:?}")
                    }
                    None => continue 'answered,
                    // A sample that does not decode as an ActionBatch (another implementation's
                    // bytes, a damaged packet) is dropped; the step is still waiting.
                    Some(Err(e)) => {
                        tracing::warn!(error = %e, "dropping an action batch that does not decode")
                    }
                    Some(Ok((reply, _))) => {
                        if reply.batch_step == batch_step
                            && reply.env_ids == env_ids
                            && reply.actions.len() == env_ids.len()
                        {
                            break 'answered reply;
                        }
                        if reply.batch_step < batch_step {
                            tracing::debug!(
                                got = reply.batch_step,
                                "late duplicate answer to an earlier step"
                            );
                        } else {
                            tracing::warn!(
                                expected = batch_step,
                                got = reply.batch_step,
                                games = reply.env_ids.len(),
                                "refusing an action batch that does not answer the current step"
                            );
                        }
                    }
                }
            }
        };
        round_trips.record(asked.elapsed().as_micros() as u64);
        let mut chosen = vec![Action::Stay; width];
        let mut refused = None;
        for (&i, &code) in env_ids.iter().zip(&reply.actions) {
            match convert::action(code) {
                Ok(a) => chosen[i as usize] = a,
                Err(e) => refused = Some(e),
            }
        }
        if let Some(e) = refused {
            tracing::warn!("refusing action batch {batch_step}: {e}; the step is requested again");
            continue;
        }
        let selected: Vec<usize> = env_ids.iter().map(|&i| i as usize).collect();
        let results = batch.step_selected(&selected, &chosen).to_vec();
        batch_step += 1;
        for &i in &env_ids {
            let i = i as usize;
            ticks += 1;
            games[i].actions.push(chosen[i]);
            let Some(outcome) = results[i].outcome else { continue };
            played += 1;
            let game = &mut games[i];
            let trajectory = Trajectory {
                id: game.serve,
                serve_seed: Some(game.seed),
                policy_version: reply.policy_version,
                initial_state: game.initial,
                // The game is replaced or retired below: its actions are not needed again.
                actions: std::mem::take(&mut game.actions),
            };
            let msg = convert::trajectory_msg(
                &trajectory,
                outcome,
                MessageId { producer: producer.clone(), sequence: traj_seq },
            );
            traj_seq += 1;
            gate.record(reply.policy_version, outcome == Outcome::Missed);
            if outcome == Outcome::Missed && gate.reports_failure(reply.policy_version) {
                pending.failures.push(FailureEvent {
                    id: MessageId { producer: producer.clone(), sequence: fail_seq },
                    trajectory: msg.clone(),
                });
                fail_seq += 1;
            }
            pending.trajectories.push(msg);
            misses += u64::from(outcome == Outcome::Missed);
            if serves_limit == 0 || next_serve < serves_limit {
                let seed = stream.serve_seed(next_serve);
                batch.reset_env(i, seed);
                games[i] = Game {
                    serve: next_serve,
                    seed,
                    initial: batch.states()[i],
                    actions: Vec::new(),
                    active: true,
                };
                next_serve += 1;
            } else {
                games[i].active = false;
            }
        }
    }
    pending.publish(batch_step, true, &trajectories, &failures).await?;
    let play_seconds = play_started.elapsed().as_secs_f64();
    tracing::info!(serves = played, misses, ticks, play_seconds, "all serves played");
    let summary = serde_json::json!({
        "serves": played, "misses": misses, "ticks": ticks, "batch_steps": batch_step,
        "envs": width, "play_seconds": play_seconds,
        "ticks_per_second": ticks as f64 / play_seconds.max(1e-9),
        "round_trip_us": round_trips.quantiles(),
    });
    println!("{summary}");
    // Give reliable writers a moment to deliver the last samples before the participant goes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(())
}
