//! learner: runs the pipeline's phases — REINFORCE warm-up, DAgger (Algorithm 1), verification
//! and repair (Algorithm 3) — with the state machine of `fmrl_core::pipeline`, fed by the
//! simulators' `trajectories` and `failures`, the diagnosers' `expert_labels` and `dataset_edits` and the
//! verifiers' `verification_reports`. It publishes versioned `policy_weights` and, per
//! verification round, the `dataset` D (both RELIABLE + TRANSIENT_LOCAL, so late joiners
//! catch up), and its phase on `pipeline_status`. Then it certifies the final policy over the
//! serve space: verifiers ask on `certification_requests`, it hands out boxes on
//! `certification_tasks` and takes their partitions from `certification_results`. When done
//! it writes the final and the DAgger policies, D, the certificate with the independent
//! checker's verdict and a JSON report into `output_dir`, prints a JSON summary and exits.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::certify::check::{check, Checked};
use fmrl_core::certify::{ServeBox, ServeSpace};
use fmrl_core::dagger::DaggerConfig;
use fmrl_core::export::onnx::Batch;
use fmrl_core::pipeline::certification::CertificationConfig;
use fmrl_core::pipeline::metrics::{MetricsCursor, METRICS_FILE};
use fmrl_core::pipeline::pace::Pace;
use fmrl_core::pipeline::{Command, Learner, Phase, PipelineConfig, PipelineError, PipelineReport};
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::{Outcome, PongConfig};
use fmrl_core::reinforce::ReinforceConfig;
use fmrl_core::verify::repair::RepairConfig;
use fmrl_core::verify::VerifyConfig;
use fmrl_node::learning::{self, Ids};
use fmrl_node::node::{start, unix_seconds, Check, Param, Started};
use fmrl_node::receive::{self, input};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::{convert, game, node};
use futures::{FutureExt, Stream, StreamExt};
use pong_msgs::std_srvs::TriggerRequest;
use pong_msgs::{
    CertificationRequest, CertificationResult, CertificationTask, Dataset, DatasetEdit,
    ExpertLabels, FailureEvent, PipelineStatus, PolicyWeights, TrajectoryBatch, VerificationReport,
};
use ros2_client::{Publisher, ReadError, Subscription};

/// A count parameter (>= 0; the learner refuses zeros where it needs at least 1).
fn int(name: &'static str, default: i64, description: &'static str) -> Param {
    Param {
        name,
        default: ParamValue::Integer(default),
        description,
        check: Check::NonNegative,
        live: false,
    }
}

fn params() -> Vec<Param> {
    let d = DaggerConfig::default();
    let r = RepairConfig::default();
    let c = CertificationConfig::default();
    vec![
        int("seed", 0, "seed of the initial weights, validation serves and minibatches"),
        game::catch_margin_param(),
        Param {
            name: "init_policy",
            default: ParamValue::String(String::new()),
            description: "start from this policy file instead of fresh weights",
            check: Check::Any,
            live: false,
        },
        int("reinforce_steps", 3_000_000, "REINFORCE warm-up budget in environment ticks (0 skips it)"),
        int("max_labels", d.max_labels as i64, "largest |D|"),
        int("max_iterations", d.max_iterations as i64, "DAgger iterations at most"),
        int("failures_per_iteration", d.failures_per_iteration as i64, "misses diagnosed per DAgger iteration"),
        int("serves_per_iteration", d.max_serves_per_iteration as i64, "serves per policy version at most; a version that plays them all without a miss ends DAgger"),
        int("validation_serves", d.validation_serves as i64, "serves of the validation set that picks the best policy"),
        int("repair_rounds", r.rounds as i64, "verification-guided repairs at most (Algorithm 3)"),
        Param {
            name: "eta",
            default: ParamValue::Double(f64::from(VerifyConfig::default().eta)),
            description: "radius the verifiers use (for the report; set the same on every verifier)",
            check: Check::PositiveReal,
            live: false,
        },
        Param {
            name: "certify_only",
            default: ParamValue::Bool(false),
            description: "only certify init_policy over the serve space with the verifiers, then stop (no training)",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "certify_budget_s",
            default: ParamValue::Double(c.budget_seconds),
            description: "wall-clock budget of the final policy's certification over the serve space (0 skips it)",
            check: Check::NonNegativeReal,
            live: false,
        },
        Param {
            name: "certify_tasks",
            default: ParamValue::Integer(c.tasks as i64),
            description: "boxes the serve space is cut into at first for the verifiers",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "certify_rounds",
            default: ParamValue::Integer(c.rounds as i64),
            description: "certifications at most: while some remain, one with failing boxes sends DAgger on with their missed serves",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "certify_refits",
            default: ParamValue::Integer(c.refits as i64),
            description: "DAgger refits after a certification with failing boxes, at most: each diagnoses and fits the boxes' serves the last refit still misses",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "certify_region",
            default: ParamValue::DoubleArray(Vec::new()),
            description: "the box of the serve space to certify, lowest then highest x0, vx, vy, p0 (empty: all of it; only all of it can end training as covered)",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "certify_task_s",
            default: ParamValue::Double(c.task_seconds),
            description: "a verifier's budget per box; what it leaves open comes back as smaller boxes",
            check: Check::PositiveReal,
            live: false,
        },
        Param {
            name: "answer_timeout_s",
            default: ParamValue::Double(120.0),
            description: "longest wait for missing diagnoses or verification shares before going on without them",
            check: Check::PositiveReal,
            live: false,
        },
        Param {
            name: "output_dir",
            default: ParamValue::String("bags/learner".into()),
            description: "where the policies, D and report.json go",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "checkpoint_file",
            default: ParamValue::String(String::new()),
            description: "the learner's state, replaced atomically before every publication and every 2 s (empty: <output_dir>/checkpoint.json); a learner started with one resumes from it, and removes it when done",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "exit_when_done",
            default: ParamValue::Bool(true),
            description: "exit after writing the results (else keep publishing the final policy)",
            check: Check::Any,
            live: false,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_with("learner", run())
}

/// The `certify_region` parameter: `None` for all of the serve space.
fn certify_region(s: &Started) -> anyhow::Result<Option<ServeBox>> {
    let values: Vec<f32> = s.doubles("certify_region")?.iter().map(|&v| v as f32).collect();
    if values.is_empty() {
        return Ok(None);
    }
    let region = ServeSpace::of(&PongConfig::default())
        .region(&values)
        .map_err(|e| anyhow::anyhow!("parameter 'certify_region': {e}"))?;
    Ok(Some(region))
}

fn config_of(s: &Started) -> anyhow::Result<PipelineConfig> {
    let count = |name: &str| -> anyhow::Result<usize> { Ok(s.count(name)? as usize) };
    let seed = s.int("seed")? as u64;
    Ok(PipelineConfig {
        reinforce: ReinforceConfig {
            env_steps: s.count("reinforce_steps")?,
            seed,
            ..ReinforceConfig::default()
        },
        dagger: DaggerConfig {
            seed,
            max_labels: count("max_labels")?,
            max_iterations: count("max_iterations")?,
            failures_per_iteration: count("failures_per_iteration")?,
            max_serves_per_iteration: s.count("serves_per_iteration")?,
            validation_serves: s.count("validation_serves")?,
            ..DaggerConfig::default()
        },
        repair: RepairConfig {
            rounds: count("repair_rounds")?,
            seed,
            verify: VerifyConfig { eta: s.double("eta")? as f32, ..VerifyConfig::default() },
            ..RepairConfig::default()
        },
        certification: CertificationConfig {
            budget_seconds: s.double("certify_budget_s")?,
            tasks: count("certify_tasks")?,
            task_seconds: s.double("certify_task_s")?,
            rounds: count("certify_rounds")?,
            refits: count("certify_refits")?,
            region: certify_region(s)?,
            ..CertificationConfig::default()
        },
        certify_only: s.boolean("certify_only")?,
        catch_margin: s.double(game::CATCH_MARGIN)? as f32,
    })
}

/// The parameters beyond the pipeline's, read once at start.
struct Settings {
    config: PipelineConfig,
    /// Policy file to start from (empty: fresh weights).
    init_policy: String,
    timeout: Duration,
    output_dir: PathBuf,
    checkpoint: PathBuf,
    exit_when_done: bool,
}

impl Settings {
    fn read(s: &Started) -> anyhow::Result<Settings> {
        let output_dir = PathBuf::from(s.string("output_dir")?);
        let config = config_of(s).context("learner parameters")?;
        let init_policy = s.string("init_policy")?;
        if config.certify_only && init_policy.is_empty() {
            anyhow::bail!("certify_only:=true needs the policy to certify: set init_policy");
        }
        Ok(Settings {
            config,
            init_policy,
            timeout: s.seconds("answer_timeout_s")?.max(Duration::from_millis(100)),
            checkpoint: match s.string("checkpoint_file")? {
                f if f.is_empty() => output_dir.join("checkpoint.json"),
                f => PathBuf::from(f),
            },
            output_dir,
            exit_when_done: s.boolean("exit_when_done")?,
        })
    }

    /// The learner resumed from the checkpoint if there is one, else a new one; and the
    /// commands to carry out first.
    fn learner(&self, pong: &PongConfig) -> anyhow::Result<(Learner, Vec<Command>)> {
        let checkpoint = &self.checkpoint;
        match std::fs::read(checkpoint) {
            Ok(bytes) => {
                let learner = Learner::restore(&bytes, pong, &self.config).with_context(|| {
                    format!("cannot resume from the checkpoint {}", checkpoint.display())
                })?;
                tracing::info!(
                    checkpoint = %checkpoint.display(),
                    phase = learner.phase().as_str(),
                    version = learner.policy().version,
                    labels = learner.dataset().len(),
                    "resuming from the checkpoint"
                );
                let commands = learner.resume();
                Ok((learner, commands))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let init = if self.init_policy.is_empty() {
                    Policy::new_random(pong, &DEFAULT_HIDDEN, self.config.reinforce.seed)?
                } else {
                    Policy::load(Path::new(&self.init_policy)).with_context(|| {
                        format!("cannot load init_policy '{}'", self.init_policy)
                    })?
                };
                let mut learner = Learner::new(pong.clone(), self.config.clone(), init)
                    .context("learner parameters")?;
                let commands = learner.start().context("learner start")?;
                Ok((learner, commands))
            }
            Err(e) => Err(e)
                .with_context(|| format!("cannot read the checkpoint {}", checkpoint.display())),
        }
    }
}

/// The run's `metrics.jsonl` in `output_dir` ([`fmrl_core::pipeline::metrics`]), appended a
/// whole line at a time as the learner's report grows.
struct Metrics {
    path: PathBuf,
    file: std::fs::File,
    cursor: MetricsCursor,
}

impl Metrics {
    fn open(dir: &Path, learner: &Learner) -> anyhow::Result<Metrics> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join(METRICS_FILE);
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&path).with_context(
            || format!("cannot open {} to append the run's metrics", path.display()),
        )?;
        Ok(Metrics { path, file, cursor: learner.metrics_cursor() })
    }

    /// Appends what the learner's report gained since the last call.
    fn write_new(&mut self, learner: &Learner) -> anyhow::Result<()> {
        use std::io::Write as _;
        for record in learner.new_metrics(&mut self.cursor, unix_seconds()) {
            let mut line = serde_json::to_vec(&record)?;
            line.push(b'\n');
            self.file
                .write_all(&line)
                .with_context(|| format!("cannot append to {}", self.path.display()))?;
        }
        Ok(())
    }
}

/// The learner's outputs: its publishers and its checkpoint file.
struct Outputs {
    checkpoint: PathBuf,
    weights: Publisher<PolicyWeights>,
    status: Publisher<PipelineStatus>,
    dataset: Publisher<Dataset>,
    tasks: Publisher<CertificationTask>,
    failures: Publisher<FailureEvent>,
    /// Ids of the weights, D, status and task messages.
    ids: [Ids; 4],
}

impl Outputs {
    fn save_checkpoint(&self, learner: &Learner, pace: &mut Pace) -> anyhow::Result<()> {
        fmrl_core::files::write_atomically(&self.checkpoint, &learner.checkpoint()).with_context(
            || format!("cannot write the checkpoint {}", self.checkpoint.display()),
        )?;
        pace.saved();
        Ok(())
    }

    /// Carries out `commands`, then publishes the status; whether the learner is finished.
    async fn publish(
        &mut self,
        learner: &Learner,
        commands: &[Command],
        pace: &mut Pace,
    ) -> anyhow::Result<bool> {
        let mut finished = false;
        // Before publishing: whatever the others see of this state, a restart resumes from it.
        if !commands.is_empty() && !commands.contains(&Command::Finished) {
            self.save_checkpoint(learner, pace)?;
        }
        for c in commands {
            match c {
                Command::PublishPolicy => {
                    let policy = learner.policy();
                    let phase = learner.phase().as_str();
                    tracing::info!(version = policy.version, phase, "publishing policy weights");
                    let m = convert::weights(policy, self.ids[0].take());
                    self.weights.async_publish(m).await.context("cannot publish weights")?;
                }
                Command::PublishDataset => {
                    let id = self.ids[1].take();
                    let (version, round) = (learner.policy().version, learner.round());
                    let m = learning::dataset_msg(id, version, round, &learner.queries());
                    let queries = m.labels.len();
                    tracing::info!(round, queries, version, "verification round");
                    self.dataset.async_publish(m).await.context("cannot publish D")?;
                }
                Command::SendTask(a) => {
                    let m = fmrl_node::certification::task_msg(self.ids[3].take(), a);
                    tracing::debug!(worker = %a.worker, task = a.task.id, "certification task");
                    self.tasks.async_publish(m).await.context("cannot publish a task")?;
                }
                Command::PublishFailures(failures) => {
                    let report = learner.report();
                    let last = report.certifications.last();
                    tracing::info!(
                        count = failures.len(),
                        failing_boxes = last.map_or(0, |c| c.counts.failing),
                        failing_fraction = last.map_or(0.0, |c| c.fractions.failing),
                        open_fraction = last.map_or(0.0, |c| c.fractions.open),
                        "failing serves of the certificate go to diagnosis"
                    );
                    for (key, t) in failures {
                        let id = learning::message_id(&key.producer, key.sequence);
                        let trajectory = convert::trajectory_msg(t, Outcome::Missed, id.clone());
                        let m = FailureEvent { id, trajectory };
                        self.failures.async_publish(m).await.context("cannot publish a failure")?;
                    }
                }
                Command::PublishStatus => {}
                Command::Finished => finished = true,
            }
        }
        let status = learning::status_msg(self.ids[2].take(), learner);
        self.status.async_publish(status).await.context("cannot publish the status")?;
        Ok(finished)
    }
}

/// What became of one input.
enum Input {
    /// Handed to the learner, which gave these commands or refused it.
    Handled(Result<Vec<Command>, PipelineError>),
    /// Unreadable or refused at the boundary (logged).
    Skipped,
    /// The clock ticked.
    Tick,
    /// A subscription ended.
    Closed,
    /// A user called one of the learner's Trigger services.
    Called(Call, ros2_client::RmwRequestId),
}

/// The learner's Trigger services ([`topics::SERVICES`]).
#[derive(Clone, Copy, Debug)]
enum Call {
    WriteReport,
    ExportPolicy,
}

impl receive::Inputs for Input {
    fn skipped() -> Input {
        Input::Skipped
    }
    fn closed() -> Input {
        Input::Closed
    }
}

/// The learner's answer to a message that passed the node's checks, or the refusal logged.
fn checked<T, E: std::fmt::Display>(
    id: &pong_msgs::MessageId,
    what: &str,
    value: Result<T, E>,
    handle: impl FnOnce(T) -> Result<Vec<Command>, PipelineError>,
) -> Input {
    match value {
        Ok(v) => Input::Handled(handle(v)),
        Err(e) => {
            tracing::warn!(producer = %id.producer, sequence = id.sequence, "refusing {what}: {e}");
            Input::Skipped
        }
    }
}

fn log_progress(learner: &Learner, (phase, iteration): (Phase, u32)) {
    tracing::info!(
        phase = phase.as_str(),
        iteration,
        labels = learner.dataset().len(),
        validation_miss_rate = learner.validation_miss_rate().unwrap_or(f64::NAN),
        "progress"
    );
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("learner", &params())?;
    let pong = PongConfig::default();
    let settings = Settings::read(&started)?;
    let (mut learner, first_commands) = settings.learner(&pong)?;
    let mut metrics = Metrics::open(&settings.output_dir, &learner)?;
    learner.set_producer(&started.producer());
    if let Some(dir) = settings.checkpoint.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let trajectories = started.subscription::<TrajectoryBatch>(&topics::TRAJECTORIES)?;
    let failures = started.subscription::<FailureEvent>(&topics::FAILURES)?;
    let labels = started.subscription::<ExpertLabels>(&topics::EXPERT_LABELS)?;
    let edits = started.subscription::<DatasetEdit>(&topics::DATASET_EDITS)?;
    let reports = started.subscription::<VerificationReport>(&topics::VERIFICATION_REPORTS)?;
    let requests = started.subscription::<CertificationRequest>(&topics::CERTIFICATION_REQUESTS)?;
    let results = started.subscription::<CertificationResult>(&topics::CERTIFICATION_RESULTS)?;
    let write_report = started.trigger_server(&topics::WRITE_REPORT)?;
    let export_policy = started.trigger_server(&topics::EXPORT_POLICY)?;
    let producer = started.producer();
    let mut out = Outputs {
        checkpoint: settings.checkpoint.clone(),
        weights: started.publisher(&topics::POLICY_WEIGHTS)?,
        status: started.publisher(&topics::PIPELINE_STATUS)?,
        dataset: started.publisher(&topics::DATASET)?,
        tasks: started.publisher(&topics::CERTIFICATION_TASKS)?,
        failures: started.publisher(&topics::FAILURES)?,
        ids: std::array::from_fn(|_| Ids::new(&producer)),
    };
    started.spawn_spinner()?;
    let (phase, iteration) = (learner.phase(), learner.iteration());
    let mut pace = Pace::new(settings.timeout, Instant::now(), unix_seconds(), phase, iteration);
    out.publish(&learner, &first_commands, &mut pace).await?;
    tracing::info!(phase = learner.phase().as_str(), "learner running");
    let traj_stream = serves_of(&trajectories).fuse();
    let failure_stream = failures.async_stream().fuse();
    let labels_stream = labels.async_stream().fuse();
    let edits_stream = edits.async_stream().fuse();
    let reports_stream = reports.async_stream().fuse();
    let requests_stream = requests.async_stream().fuse();
    let results_stream = results.async_stream().fuse();
    let report_calls = write_report.receive_request_stream();
    let export_calls = export_policy.receive_request_stream();
    futures::pin_mut!(
        report_calls,
        export_calls,
        traj_stream,
        failure_stream,
        labels_stream,
        edits_stream,
        reports_stream,
        requests_stream,
        results_stream
    );
    let mut ticker = tokio::time::interval(Duration::from_secs(2));
    let l = &mut learner;
    loop {
        let next = futures::select! {
            m = traj_stream.next() => input(m, "trajectory", |m| on_trajectory(l, &m)),
            m = failure_stream.next() => input(m, "failure event", |(m, _)| on_failure(l, &m)),
            m = labels_stream.next() => input(m, "expert labels", |(m, _)| {
                checked(&m.id, "expert labels", learning::diagnosis_answer(&m, &pong), |a| {
                    l.on_diagnosis(&learning::key(&m.id), a)
                })
            }),
            m = edits_stream.next() => input(m, "dataset edit", |(m, _)| {
                checked(&m.id, "a dataset edit", learning::removal(&m, &pong), |r| {
                    l.on_removal(&learning::key(&m.id), r)
                })
            }),
            m = reports_stream.next() => input(m, "verification report", |(m, _)| {
                checked(&m.id, "a verification report", learning::share_report(&m), |r| {
                    l.on_share_report(&learning::key(&m.id), r)
                })
            }),
            m = requests_stream.next() => input(m, "certification request", |(m, _)| {
                let key = learning::key(&m.id);
                Input::Handled(l.on_certification_request(&key, m.policy_version, Instant::now()))
            }),
            m = results_stream.next() => input(m, "certification result", |(m, _)| {
                let result = fmrl_node::certification::task_result(&m);
                checked(&m.id, "a certification result", result, |(r, stats)| {
                    l.on_certification_result(&learning::key(&m.id), r, &stats, Instant::now())
                })
            }),
            call = report_calls.next() => called(call, Call::WriteReport),
            call = export_calls.next() => called(call, Call::ExportPolicy),
            _ = ticker.tick().fuse() => Input::Tick,
        };
        let result = match next {
            Input::Handled(result) => result,
            Input::Skipped => continue,
            Input::Closed => break,
            Input::Called(call, id) => {
                let server = match call {
                    Call::WriteReport => &write_report,
                    Call::ExportPolicy => &export_policy,
                };
                let outcome = on_call(l, call, &settings, &out, &mut pace);
                match &outcome {
                    Ok(done) => tracing::info!(?call, "{done}"),
                    Err(why) => tracing::warn!(?call, "refused: {why}"),
                }
                let response = fmrl_node::services::trigger_response(outcome);
                if let Err(e) = server.async_send_response(id, response).await {
                    tracing::warn!(?call, error = ?e, "cannot answer a service call");
                }
                continue;
            }
            Input::Tick => match on_tick(l, &mut pace, &mut out).await? {
                Some(result) => result,
                None => continue,
            },
        };
        let commands = match result {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!("refusing a message: {e}");
                continue;
            }
        };
        metrics.write_new(l)?;
        let (phase, iteration) = (l.phase(), l.iteration());
        let now = Instant::now();
        if let Some(p) = pace.on_input(now, unix_seconds(), phase, iteration, commands.len()) {
            log_progress(l, p);
        }
        if !commands.is_empty() && out.publish(l, &commands, &mut pace).await? {
            break;
        }
    }
    if learner.phase() == Phase::Done {
        finish(&learner, &settings, &pace).await?;
    }
    Ok(())
}

/// A Trigger request as an input (an unreadable one is logged and skipped).
fn called(
    request: Option<ros2_client::ReadResult<(ros2_client::RmwRequestId, TriggerRequest)>>,
    call: Call,
) -> Input {
    match request {
        Some(Ok((id, _))) => Input::Called(call, id),
        Some(Err(e)) => {
            tracing::warn!(?call, error = %e, "unreadable service request");
            Input::Skipped
        }
        None => Input::Closed,
    }
}

/// Carries out a Trigger call: what was written, or why not.
fn on_call(
    learner: &Learner,
    call: Call,
    settings: &Settings,
    out: &Outputs,
    pace: &mut Pace,
) -> Result<String, String> {
    let dir = &settings.output_dir;
    let version = learner.policy().version;
    match call {
        Call::WriteReport => {
            out.save_checkpoint(learner, pace).map_err(|e| format!("{e:#}"))?;
            let report = write_report(learner, dir).map_err(|e| format!("{e:#}"))?;
            Ok(format!(
                "wrote {} and {} (phase {}, policy version {version}, {} labels in D)",
                report.display(),
                out.checkpoint.display(),
                learner.phase().as_str(),
                learner.dataset().len()
            ))
        }
        Call::ExportPolicy => {
            let exports = dir.join("exports");
            std::fs::create_dir_all(&exports)
                .map_err(|e| format!("cannot create {}: {e}", exports.display()))?;
            let policy = exports.join(format!("policy_v{version}.fmrlpol"));
            learner
                .policy()
                .save(&policy)
                .map_err(|e| format!("cannot write {}: {e}", policy.display()))?;
            let onnx = exports.join(format!("policy_v{version}.onnx"));
            let bytes = fmrl_core::export::onnx::to_onnx(learner.policy(), Batch::One);
            fmrl_core::files::write_atomically(&onnx, &bytes)
                .map_err(|e| format!("cannot write {}: {e}", onnx.display()))?;
            Ok(format!(
                "wrote {} and {} (policy version {version})",
                policy.display(),
                onnx.display()
            ))
        }
    }
}

/// Writes `report.json` of the run so far into `dir`; its path.
fn write_report(learner: &Learner, dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let text = serde_json::to_string_pretty(&learner.report())?;
    let path = dir.join("report.json");
    fmrl_core::files::write_atomically(&path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

/// A batch's serves one at a time: each has its own id, de-duplicated on its own.
fn serves_of(
    batches: &Subscription<TrajectoryBatch>,
) -> impl Stream<Item = Result<pong_msgs::Trajectory, ReadError>> + '_ {
    batches.async_stream().flat_map(|batch| {
        futures::stream::iter(match batch {
            Ok((b, _)) => b.trajectories.into_iter().map(Ok).collect(),
            Err(e) => vec![Err(e)],
        })
    })
}

/// On a tick: saves the checkpoint if inputs came, and publishes the status, or, after
/// waiting too long for answers, goes on without them and returns what the learner says.
async fn on_tick(
    learner: &mut Learner,
    pace: &mut Pace,
    out: &mut Outputs,
) -> anyhow::Result<Option<Result<Vec<Command>, PipelineError>>> {
    let clock = learner.on_clock(Instant::now());
    if !clock.is_empty() {
        return Ok(Some(Ok(clock)));
    }
    let tick = pace.on_tick(Instant::now(), learner.awaiting_answers());
    if tick.save {
        out.save_checkpoint(learner, pace)?;
    }
    if !tick.give_up {
        out.publish(learner, &[], pace).await?;
        return Ok(None);
    }
    let waiting_for = learner.waiting_for();
    let timeout = pace.timeout();
    tracing::warn!(%waiting_for, ?timeout, "answers missing: going on without them");
    Ok(Some(learner.give_up_waiting()))
}

/// Writes the results, prints the summary, and waits for shutdown if asked to.
async fn finish(learner: &Learner, settings: &Settings, pace: &Pace) -> anyhow::Result<()> {
    let mut summary = save(learner, &settings.output_dir)?;
    // Done: a learner started again starts a new run.
    let _ = std::fs::remove_file(&settings.checkpoint);
    summary["phase_starts"] = pace
        .phase_starts()
        .iter()
        .map(|(p, t)| serde_json::json!({ "phase": p.as_str(), "unix_s": t }))
        .collect();
    println!("{summary}");
    if !settings.exit_when_done {
        node::shutdown_signal().await;
    }
    // Give reliable writers a moment to deliver the final status before the participant goes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(())
}

fn on_trajectory(learner: &mut Learner, m: &pong_msgs::Trajectory) -> Input {
    checked(&m.id, "a trajectory", convert::trajectory(m), |(t, outcome)| {
        let (current, played, ticks) =
            (learner.policy().version, t.policy_version, t.actions.len());
        tracing::trace!(current, played, ticks, ?outcome, "trajectory");
        learner.on_trajectory(&learning::key(&m.id), &t, outcome)
    })
}

fn on_failure(learner: &mut Learner, m: &FailureEvent) -> Input {
    let trajectory = &m.trajectory;
    let key = learning::key(&trajectory.id);
    Input::Handled(learner.on_failure(&learning::key(&m.id), &key, trajectory.policy_version))
}

/// Writes the results and returns the JSON summary.
fn save(learner: &Learner, dir: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let final_policy = dir.join("final.fmrlpol");
    learner
        .policy()
        .save(&final_policy)
        .with_context(|| format!("cannot write {}", final_policy.display()))?;
    if let Some(p) = learner.dagger_policy() {
        let path = dir.join("dagger.fmrlpol");
        p.save(&path).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let dataset = dir.join("dataset.jsonl");
    learner
        .dataset()
        .save(&dataset)
        .with_context(|| format!("cannot write {}", dataset.display()))?;
    let report = learner.report();
    let report_path = write_report(learner, dir)?;
    let certification = certify_summary(learner, &report, dir)?;
    let last_round = report.rounds.last();
    let mut summary = serde_json::json!({
        "phase": report.phase,
        "final_policy": final_policy,
        "report": report_path,
        "policy_version": learner.policy().version,
        "labels": learner.dataset().len(),
        "reinforce_env_steps": report.reinforce.env_steps,
        "dagger_iterations": report.iterations.len(),
        "dagger_stop": report.dagger_stop,
        "dagger_handed_on": report.dagger_handed_on,
        "verification_rounds": report.rounds.len(),
        "verified": report.verified,
        "genuine_counterexamples": last_round.map(|r| r.summary.genuine),
        "final_validation_miss_rate": report.final_validation.as_ref().map(|v| v.miss_rate),
        "failures_seen": report.failures_seen,
        "failures_diagnosed": report.dagger_totals.failures,
        "answered_twice": report.answered_twice,
        "duplicates": report.duplicates,
    });
    if let (Some(fields), Some(summary)) = (certification, summary.as_object_mut()) {
        summary.extend(fields);
    }
    Ok(summary)
}

/// Writes the certificate of the final policy, has the independent checker read it back, and
/// returns the summary's certification fields (none if certification was skipped).
fn certify_summary(
    learner: &Learner,
    report: &PipelineReport,
    dir: &Path,
) -> anyhow::Result<Option<serde_json::Map<String, serde_json::Value>>> {
    let Some(cert) = learner.certificate(Instant::now()) else { return Ok(None) };
    let path = dir.join("certificate.jsonl");
    let mut text = Vec::new();
    cert.write(&mut text).context("cannot encode the certificate")?;
    fmrl_core::files::write_atomically(&path, &text)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let read = fmrl_core::certify::cert::Certificate::read(text.as_slice())
        .context("the certificate written does not read back")?;
    let verdict = match check(&read, &Checked::Policy(learner.policy())) {
        Ok(r) => {
            tracing::info!(
                boxes = r.boxes,
                certified = r.certified_fraction,
                "certificate checked"
            );
            "accepted".to_string()
        }
        Err(flaw) => {
            tracing::error!(%flaw, "the checker refuses the certificate");
            format!("refused: {flaw}")
        }
    };
    let h = &cert.header;
    let covers = report.certifications.last().is_some_and(|c| c.covers);
    let fields = serde_json::json!({
        "certificate": path,
        "certified_fraction": h.fractions.certified,
        "failing": h.counts.failing,
        "failing_fraction": h.fractions.failing,
        "open_fraction": h.fractions.open,
        "certificate_covers": covers,
        "checker": verdict,
    });
    Ok(fields.as_object().cloned())
}
