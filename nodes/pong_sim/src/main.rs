//! pong_sim: steps a batch of Pong games, one StateBatch out and one ActionBatch back per tick,
//! and publishes every finished serve (trajectories: gathered for `trajectory_batch_ms`, then
//! sent as TrajectoryBatch samples that fit a datagram) and every miss (failures).
//!
//! Parameters: `envs` (games per batch), `seed` and `stream` (where serve seeds come from:
//! `evaluation` or `training`), `serves` (stop after this many; 0 runs until shut down),
//! `action_timeout_ms` (0: wait for ever), `spin_wait_us` (busy-wait for answers first),
//! `reinforce_envs` (games stepped during REINFORCE), `wait_for_learner` (play nothing before
//! the learner's first status, as in a pipeline),
//! `view_hz` and `view_games` (the live view).
//! Topics (relative to the namespace): `states` (out), `actions` (in), `trajectories` and
//! `failures` (out), `pipeline_status` (in), `view` (out, visualization_msgs/MarkerArray).
//! The games, their serves and the answers' checks are `fmrl_core::pipeline::table`.
//! Following the learner's status (`fmrl_core::pipeline::Gate`), it plays each policy version
//! up to the serve (and, in DAgger, failure) quotas the status gives, reports misses as
//! failures only in DAgger and only for the version the status names, and waits during
//! verification. Without a status it plays and reports every miss, unless `wait_for_learner`.
//! On finishing it prints one JSON summary on stdout.

use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::histogram::Histogram;
use fmrl_core::pipeline::table::{self, Answer, Refused, Request, Table};
use fmrl_core::pipeline::{Gate, Phase};
use fmrl_core::pong::{Action, Outcome, PongConfig};
use fmrl_core::seeds::{Purpose, SeedStream};
use fmrl_node::learning::{self, Ids};
use fmrl_node::node::{self, start, Check, Param, Started};
use fmrl_node::receive;
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::view::game_markers;
use fmrl_node::{convert, game};
use pong_msgs::view::{MarkerArray, Time};
use pong_msgs::{ActionBatch, FailureEvent, PipelineStatus, StateBatch, TrajectoryBatch};
use ros2_client::{Publisher, Subscription};

fn params() -> Vec<Param> {
    vec![
        game::catch_margin_param(),
        Param {
            name: "envs",
            default: ParamValue::Integer(64),
            description: "games stepped per batch",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "seed",
            default: ParamValue::Integer(1),
            description: "seed of the serve stream",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "stream",
            default: ParamValue::String("evaluation".into()),
            description: "serve stream: evaluation or training",
            check: Check::OneOf(&["evaluation", "training"]),
            live: false,
        },
        Param {
            name: "serves",
            default: ParamValue::Integer(0),
            description: "serves to play, 0 for no limit",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "action_timeout_ms",
            default: ParamValue::Integer(10_000),
            description: "longest wait for an action batch (0: no limit)",
            check: Check::NonNegative,
            live: true,
        },
        Param {
            name: "spin_wait_us",
            default: ParamValue::Integer(0),
            description: "busy-wait up to this many microseconds for each action batch before sleeping: a shorter round trip where a core is free, at that core's cost (0: off)",
            check: Check::NonNegative,
            live: true,
        },
        Param {
            name: "reinforce_envs",
            default: ParamValue::Integer(64),
            description: "games stepped during the REINFORCE phase (at most envs)",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "wait_for_learner",
            default: ParamValue::Bool(false),
            description: "play nothing before the learner's first pipeline status (a pipeline's simulator; false: play and report every miss meanwhile, as on its own)",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "trajectory_batch_ms",
            default: ParamValue::Integer(10),
            description: "finished serves gather this many ms (0: a step), then go out as TrajectoryBatch samples of one datagram",
            check: Check::NonNegative,
            live: true,
        },
        Param {
            name: "view_hz",
            default: ParamValue::Double(10.0),
            description: "frames per second of the MarkerArray view (0: off)",
            check: Check::NonNegativeReal,
            live: true,
        },
        Param {
            name: "view_frame_id",
            default: ParamValue::String("map".into()),
            description: "frame id of the view's markers",
            check: Check::Any,
            live: true,
        },
        Param {
            name: "view_games",
            default: ParamValue::Integer(4),
            description: "games shown in the view",
            check: Check::NonNegative,
            live: true,
        },
    ]
}

fn main() -> std::process::ExitCode {
    fmrl_node::node::main_with("pong_sim", run())
}

/// The parameters: read at start, and again after a change (only the live ones can change).
struct Settings {
    envs: usize,
    serves: u64,
    stream: SeedStream,
    /// Longest wait for an answer to one step.
    timeout: Duration,
    spin_wait: Duration,
    reinforce_envs: usize,
    wait_for_learner: bool,
    trajectory_period: Duration,
    view_period: Option<Duration>,
    view_games: usize,
    view_frame_id: String,
}

impl Settings {
    /// Ranges are checked where the parameters are declared ([`params`]).
    fn read(started: &Started) -> anyhow::Result<Settings> {
        let purpose = match started.string("stream")?.as_str() {
            "training" => Purpose::Training,
            _ => Purpose::Evaluation,
        };
        Ok(Settings {
            envs: started.count("envs")? as usize,
            serves: started.count("serves")?,
            stream: SeedStream::new(started.count("seed")?, purpose),
            timeout: match started.count("action_timeout_ms")? {
                0 => Duration::MAX,
                ms => Duration::from_millis(ms),
            },
            spin_wait: Duration::from_micros(started.count("spin_wait_us")?),
            reinforce_envs: started.count("reinforce_envs")? as usize,
            wait_for_learner: started.boolean("wait_for_learner")?,
            trajectory_period: Duration::from_millis(started.count("trajectory_batch_ms")?),
            view_period: match started.double("view_hz")? {
                // Rates too low for a duration are shown once a very long while: never.
                hz if hz > 0.0 => Duration::try_from_secs_f64(1.0 / hz).ok(),
                _ => None,
            },
            view_games: started.count("view_games")? as usize,
            view_frame_id: started.string("view_frame_id")?,
        })
    }
}

/// How long to wait for an answer before sending a state batch again.
const RESEND: Duration = Duration::from_millis(500);

/// Finished serves not yet published. Failures go out at the next chance; trajectories
/// gather for `period` (each sample costs the DDS a wake-up on every reader, whatever its
/// size) and go out as TrajectoryBatch samples that each fit a datagram
/// (`topics::max_batched_sample_bytes`), and at once when play pauses or ends.
struct Outbox {
    period: Duration,
    /// Largest TrajectoryBatch sample, bytes.
    max_sample: usize,
    trajectories: Vec<pong_msgs::Trajectory>,
    failures: Vec<FailureEvent>,
    last_batch: Instant,
    /// Ids of the TrajectoryBatch samples.
    batches: Ids,
}

impl Outbox {
    async fn publish(
        &mut self,
        batch_step: u64,
        all: bool,
        trajectories: &Publisher<TrajectoryBatch>,
        failures: &Publisher<FailureEvent>,
    ) -> anyhow::Result<()> {
        if !self.trajectories.is_empty() && (all || self.last_batch.elapsed() >= self.period) {
            self.last_batch = Instant::now();
            let header =
                TrajectoryBatch { id: self.batches.peek(), batch_step, trajectories: Vec::new() };
            let all = std::mem::take(&mut self.trajectories);
            for part in topics::split_to_fit(all, self.max_sample, &header) {
                let batch =
                    TrajectoryBatch { id: self.batches.take(), batch_step, trajectories: part };
                trajectories.async_publish(batch).await.context("cannot publish trajectories")?;
            }
        }
        for event in self.failures.drain(..) {
            failures.async_publish(event).await.context("cannot publish a failure")?;
        }
        Ok(())
    }
}

/// The node's endpoints and the state of its exchange with the actors.
struct Sim {
    settings: Settings,
    config: PongConfig,
    status: Subscription<PipelineStatus>,
    view: Publisher<MarkerArray>,
    states: Publisher<StateBatch>,
    actions: Subscription<ActionBatch>,
    trajectories: Publisher<TrajectoryBatch>,
    failures: Publisher<FailureEvent>,
    gate: Gate,
    pending: Outbox,
    /// Ids of the StateBatch, Trajectory and FailureEvent messages.
    ids: [Ids; 3],
    last_view: Option<Instant>,
    /// Send to accepted answer (resends included): the round trip `fmrl bench` reports.
    round_trips: Histogram,
}

impl Sim {
    fn take_status(&mut self, m: &PipelineStatus) {
        match learning::directive(m) {
            Ok(d) => self.gate.apply(d),
            Err(e) => tracing::warn!(producer = %m.id.producer, "refusing a pipeline status: {e}"),
        }
    }

    /// Takes every status that arrived, and waits while the learner says to.
    async fn follow_learner(&mut self, batch_step: u64) -> anyhow::Result<()> {
        loop {
            while let Ok(Some((m, _))) = self.status.take() {
                self.take_status(&m);
            }
            if self.gate.may_play() {
                return Ok(());
            }
            self.publish_finished(batch_step, true).await?;
            tracing::debug!(directive = ?self.gate.directive(), "paused by the learner's status");
            match self.status.async_take().await {
                Ok((m, _)) => self.take_status(&m),
                Err(e) => tracing::warn!(error = %e, "unreadable pipeline status"),
            }
        }
    }

    async fn publish_finished(&mut self, batch_step: u64, all: bool) -> anyhow::Result<()> {
        self.pending.publish(batch_step, all, &self.trajectories, &self.failures).await
    }

    /// Publishes the view if its period has passed, stamped `now` (the node's clock).
    async fn show(&mut self, table: &Table, now: Time) {
        let Some(period) = self.settings.view_period else { return };
        if self.last_view.is_some_and(|t| t.elapsed() < period) {
            return;
        }
        self.last_view = Some(Instant::now());
        let shown = &table.states()[..self.settings.view_games.min(table.width())];
        let markers = game_markers(shown, &self.config, &self.settings.view_frame_id, now);
        if let Err(e) = self.view.async_publish(markers).await {
            tracing::debug!(error = %e, "cannot publish the view");
        }
    }

    /// Games a step asks: REINFORCE learns from one update's worth of serves per policy
    /// version, and more games in flight than that collapsed it (launch_scripts/fmrl_params.yaml).
    fn stepped(&self, table: &Table) -> usize {
        let in_reinforce = self.gate.directive().is_some_and(|d| d.phase == Phase::Reinforce);
        if in_reinforce {
            self.settings.reinforce_envs.min(table.width())
        } else {
            table.width()
        }
    }

    /// Sends the request, again every RESEND until answered (a subscriber that matched after
    /// the first send, as another tool's reader can satisfy the wait for a subscription first, still
    /// gets it), and returns the answer's actions and policy version.
    async fn exchange(
        &mut self,
        table: &Table,
        request: &Request,
    ) -> anyhow::Result<(Vec<Action>, u64)> {
        let message = StateBatch {
            id: self.ids[0].peek(),
            batch_step: request.batch_step,
            policy_version: 0,
            env_ids: request.env_ids.clone(),
            states: request.states.iter().map(convert::game_state).collect(),
        };
        let asked = Instant::now();
        loop {
            let send = StateBatch { id: self.ids[0].take(), ..message.clone() };
            self.states.async_publish(send).await.context("cannot publish states")?;
            self.publish_finished(request.batch_step, false).await?;
            let resend_at = tokio::time::Instant::now() + RESEND;
            while let Some(reply) =
                receive::take_within(&self.actions, self.settings.spin_wait, resend_at).await
            {
                // A sample that does not decode (another implementation's bytes, a damaged
                // packet) is dropped; the step is still waiting.
                let reply = match reply {
                    Ok((reply, _)) => reply,
                    Err(e) => {
                        tracing::warn!(error = %e, "dropping an action batch that does not decode");
                        continue;
                    }
                };
                let answer = Answer {
                    batch_step: reply.batch_step,
                    env_ids: &reply.env_ids,
                    actions: &reply.actions,
                };
                match table.accept(request, answer) {
                    Ok(actions) => {
                        self.round_trips.record(asked.elapsed().as_micros() as u64);
                        return Ok((actions, reply.policy_version));
                    }
                    Err(e @ Refused::Late { .. }) => tracing::debug!("{e}"),
                    Err(e @ (Refused::OtherStep { .. } | Refused::OtherGames { .. })) => {
                        tracing::warn!("refusing an action batch that {e}")
                    }
                    Err(e) => tracing::warn!("refusing an action batch: {e}"),
                }
            }
            if asked.elapsed() >= self.settings.timeout {
                let timeout = self.settings.timeout;
                anyhow::bail!("no action batch for step {} within {timeout:?}", request.batch_step)
            }
        }
    }

    /// Publishes the finished serves: every one as a trajectory, a miss also as a failure
    /// when the learner's status asks for failures of its version.
    fn take_finished(&mut self, finished: Vec<table::Finished>) {
        for f in finished {
            let missed = f.outcome == Outcome::Missed;
            let version = f.trajectory.policy_version;
            let id = self.ids[1].take();
            let msg = convert::trajectory_msg(&f.trajectory, f.outcome, id);
            self.gate.record(version, missed);
            if missed && self.gate.reports_failure(version) {
                let id = self.ids[2].take();
                self.pending.failures.push(FailureEvent { id, trajectory: msg.clone() });
            }
            self.pending.trajectories.push(msg);
        }
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("pong_sim", &params())?;
    let settings = Settings::read(&started)?;
    let gate = if settings.wait_for_learner { Gate::waiting_for_learner() } else { Gate::new() };
    let producer = started.producer();
    let config = game::training_game(&started)?;
    let mut table = Table::new(config.clone(), settings.stream, settings.envs, settings.serves)?;
    let mut sim = Sim {
        status: started.subscription(&topics::PIPELINE_STATUS)?,
        view: started.publisher(&topics::VIEW)?,
        states: started.publisher(&topics::STATES)?,
        actions: started.subscription(&topics::ACTIONS)?,
        trajectories: started.publisher(&topics::TRAJECTORIES)?,
        failures: started.publisher(&topics::FAILURES)?,
        pending: Outbox {
            period: settings.trajectory_period,
            max_sample: topics::max_batched_sample_bytes(),
            trajectories: Vec::new(),
            failures: Vec::new(),
            last_batch: Instant::now(),
            batches: Ids::new(&producer),
        },
        settings,
        config,
        gate,
        ids: std::array::from_fn(|_| Ids::new(&producer)),
        last_view: None,
        round_trips: Histogram::default(),
    };
    started.spawn_spinner()?;
    tracing::info!(envs = table.width(), "waiting for a policy_actor");
    node::wait_for_subscription(&sim.states, &started.node).await;
    tracing::info!(max_sample_bytes = sim.pending.max_sample, "trajectory samples");
    let play_started = Instant::now();
    let mut seen = started.version();
    while table.playing() {
        if started.changed_since(&mut seen) {
            sim.settings = Settings::read(&started)?;
            sim.pending.period = sim.settings.trajectory_period;
        }
        sim.follow_learner(table.batch_step()).await?;
        sim.show(&table, started.now()).await;
        let request = table.request(sim.stepped(&table));
        let (actions, version) = sim.exchange(&table, &request).await?;
        // Published while the actor computes the next step: off the round trip.
        let finished = table.step(&request, &actions, version);
        sim.take_finished(finished);
    }
    sim.publish_finished(table.batch_step(), true).await?;
    let play_seconds = play_started.elapsed().as_secs_f64();
    let (serves, misses, ticks) = (table.played(), table.misses(), table.ticks());
    tracing::info!(serves, misses, ticks, play_seconds, "all serves played");
    let summary = serde_json::json!({
        "serves": serves, "misses": misses, "ticks": ticks, "batch_steps": table.batch_step(),
        "envs": table.width(), "play_seconds": play_seconds,
        "ticks_per_second": ticks as f64 / play_seconds.max(1e-9),
        "round_trip_us": sim.round_trips.quantiles(),
    });
    println!("{summary}");
    // Give reliable writers a moment to deliver the last samples before the participant goes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(())
}
