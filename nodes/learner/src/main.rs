//! learner: runs the pipeline's phases — REINFORCE warm-up, DAgger (Algorithm 1), verification
//! and repair (Algorithm 3) — with the state machine of `fmrl_core::pipeline`, fed by the
//! simulators' `trajectories` and `failures`, the diagnosers' `expert_labels` and `dataset_edits` and the
//! verifiers' `verification_reports`. It publishes versioned `policy_weights` and, per
//! verification round, the `dataset` D (both RELIABLE + TRANSIENT_LOCAL, so late joiners
//! catch up), and its phase on `pipeline_status`. When done it writes the final and the DAgger
//! policies, D and a JSON report into `output_dir`, prints a JSON summary and exits.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::dagger::DaggerConfig;
use fmrl_core::pipeline::{Command, Learner, Phase, PipelineConfig};
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::ReinforceConfig;
use fmrl_core::verify::repair::RepairConfig;
use fmrl_core::verify::VerifyConfig;
use fmrl_node::learning;
use fmrl_node::node::{start, unix_seconds, Check, Param, Started};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::{convert, node};
use futures::{FutureExt, StreamExt};
use pong_msgs::{
    Dataset, DatasetEdit, ExpertLabels, FailureEvent, PipelineStatus, PolicyWeights,
    TrajectoryBatch, VerificationReport,
};

/// A count parameter (>= 0; the learner refuses zeros where it needs at least 1).
fn int(name: &'static str, default: i64, description: &'static str) -> Param {
    Param { name, default: ParamValue::Integer(default), description, check: Check::NonNegative }
}

fn params() -> Vec<Param> {
    let d = DaggerConfig::default();
    let r = RepairConfig::default();
    vec![
        int("seed", 0, "seed of the initial weights, validation serves and minibatches"),
        Param {
            name: "init_policy",
            default: ParamValue::String(String::new()),
            description: "start from this policy file instead of fresh weights",
            check: Check::Any,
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
        },
        Param {
            name: "answer_timeout_s",
            default: ParamValue::Double(120.0),
            description: "longest wait for missing diagnoses or verification shares before going on without them",
            check: Check::PositiveReal,
        },
        Param {
            name: "output_dir",
            default: ParamValue::String("bags/learner".into()),
            description: "where the policies, D and report.json go",
            check: Check::Any,
        },
        Param {
            name: "checkpoint_file",
            default: ParamValue::String(String::new()),
            description: "the learner's state, replaced atomically before every publication and every 2 s (empty: <output_dir>/checkpoint.json); a learner started with one resumes from it, and removes it when done",
            check: Check::Any,
        },
        Param {
            name: "exit_when_done",
            default: ParamValue::Bool(true),
            description: "exit after writing the results (else keep publishing the final policy)",
            check: Check::Any,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_with("learner", run())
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
    })
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("learner", &params())?;
    let pong = PongConfig::default();
    let config = config_of(&started).context("learner parameters")?;
    let init_file = started.string("init_policy")?;
    let init = if init_file.is_empty() {
        Policy::new_random(&pong, &DEFAULT_HIDDEN, config.reinforce.seed)?
    } else {
        Policy::load(std::path::Path::new(&init_file))
            .with_context(|| format!("cannot load init_policy '{init_file}'"))?
    };
    let timeout = Duration::from_secs_f64(started.double("answer_timeout_s")?.max(0.1));
    let output_dir = PathBuf::from(started.string("output_dir")?);
    let exit_when_done = started.boolean("exit_when_done")?;
    let checkpoint = match started.string("checkpoint_file")? {
        f if f.is_empty() => output_dir.join("checkpoint.json"),
        f => PathBuf::from(f),
    };
    let (mut learner, first_commands) = match std::fs::read(&checkpoint) {
        Ok(bytes) => {
            let learner = Learner::restore(&bytes, &pong, &config).with_context(|| {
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
            (learner, commands)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let mut learner =
                Learner::new(pong.clone(), config, init).context("learner parameters")?;
            let commands = learner.start().context("learner start")?;
            (learner, commands)
        }
        Err(e) => {
            return Err(e)
                .with_context(|| format!("cannot read the checkpoint {}", checkpoint.display()))
        }
    };
    if let Some(dir) = checkpoint.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let save_checkpoint = |learner: &Learner| -> anyhow::Result<()> {
        fmrl_core::files::write_atomically(&checkpoint, &learner.checkpoint())
            .with_context(|| format!("cannot write the checkpoint {}", checkpoint.display()))
    };

    let producer = started.producer();
    let traj_topic = started.topic(&topics::TRAJECTORIES)?;
    let failures_topic = started.topic(&topics::FAILURES)?;
    let labels_topic = started.topic(&topics::EXPERT_LABELS)?;
    let edits_topic = started.topic(&topics::DATASET_EDITS)?;
    let reports_topic = started.topic(&topics::VERIFICATION_REPORTS)?;
    let weights_topic = started.topic(&topics::POLICY_WEIGHTS)?;
    let status_topic = started.topic(&topics::PIPELINE_STATUS)?;
    let dataset_topic = started.topic(&topics::DATASET)?;
    let node = &mut started.node;
    let trajectories = node.create_subscription::<TrajectoryBatch>(&traj_topic, None)?;
    let failures = node.create_subscription::<FailureEvent>(&failures_topic, None)?;
    let labels = node.create_subscription::<ExpertLabels>(&labels_topic, None)?;
    let edits = node.create_subscription::<DatasetEdit>(&edits_topic, None)?;
    let reports = node.create_subscription::<VerificationReport>(&reports_topic, None)?;
    let weights_out = node.create_publisher::<PolicyWeights>(&weights_topic, None)?;
    let status_out = node.create_publisher::<PipelineStatus>(&status_topic, None)?;
    let dataset_out = node.create_publisher::<Dataset>(&dataset_topic, None)?;
    started.spawn_spinner()?;

    let mut sequences = [0u64; 3];
    let mut publish = async |learner: &Learner, commands: &[Command]| -> anyhow::Result<bool> {
        let mut next = |i: usize| {
            sequences[i] += 1;
            learning::message_id(&producer, sequences[i] - 1)
        };
        let mut finished = false;
        // Before publishing: whatever the others see of this state, a restart resumes from it.
        if !commands.is_empty() && !commands.contains(&Command::Finished) {
            save_checkpoint(learner)?;
        }
        for c in commands {
            match c {
                Command::PublishPolicy => {
                    let policy = learner.policy();
                    tracing::info!(
                        version = policy.version,
                        phase = learner.phase().as_str(),
                        "publishing policy weights"
                    );
                    weights_out
                        .async_publish(convert::weights(policy, next(0)))
                        .await
                        .context("cannot publish weights")?;
                }
                Command::PublishDataset => {
                    let m = learning::dataset_msg(
                        next(1),
                        learner.policy().version,
                        learner.round(),
                        learner.dataset().labels(),
                    );
                    tracing::info!(
                        round = m.round,
                        queries = m.labels.len(),
                        version = m.policy_version,
                        "verification round"
                    );
                    dataset_out.async_publish(m).await.context("cannot publish D")?;
                }
                Command::Finished => finished = true,
            }
        }
        let status = learning::status_msg(next(2), learner);
        status_out.async_publish(status).await.context("cannot publish the status")?;
        Ok(finished)
    };

    publish(&learner, &first_commands).await?;
    tracing::info!(phase = learner.phase().as_str(), "learner running");
    // A batch's serves one at a time: each has its own id, de-duplicated on its own.
    let traj_stream = trajectories
        .async_stream()
        .flat_map(|batch| {
            futures::stream::iter(match batch {
                Ok((b, _)) => b.trajectories.into_iter().map(Ok).collect(),
                Err(e) => vec![Err(e)],
            })
        })
        .fuse();
    let failure_stream = failures.async_stream().fuse();
    let labels_stream = labels.async_stream().fuse();
    let edits_stream = edits.async_stream().fuse();
    let reports_stream = reports.async_stream().fuse();
    futures::pin_mut!(traj_stream, failure_stream, labels_stream, edits_stream, reports_stream);
    let mut ticker = tokio::time::interval(Duration::from_secs(2));
    let mut last_progress = Instant::now();
    let mut last_phase = (learner.phase(), learner.iteration());
    // When each phase began (Unix seconds), for the launcher's CPU-by-phase accounting.
    let mut phase_starts = vec![(learner.phase(), unix_seconds())];
    let mut inputs_since_checkpoint = 0u64;
    loop {
        let result = futures::select! {
            m = traj_stream.next() => match m {
                Some(Ok(m)) => match convert::trajectory(&m) {
                    Ok((t, outcome)) => {
                        tracing::trace!(current = learner.policy().version, played = t.policy_version, ticks = t.actions.len(), ?outcome, "trajectory");
                        learner.on_trajectory(&learning::key(&m.id), &t, outcome)
                    }
                    Err(e) => { tracing::warn!(producer = %m.id.producer, sequence = m.id.sequence, "refusing a trajectory: {e}"); continue }
                },
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable trajectory"); continue }
                None => break,
            },
            m = failure_stream.next() => match m {
                Some(Ok((m, _))) => learner.on_failure(&learning::key(&m.id), &learning::key(&m.trajectory.id), m.trajectory.policy_version),
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable failure event"); continue }
                None => break,
            },
            m = labels_stream.next() => match m {
                Some(Ok((m, _))) => match learning::diagnosis_answer(&m, &pong) {
                    Ok(a) => learner.on_diagnosis(&learning::key(&m.id), a),
                    Err(e) => { tracing::warn!(producer = %m.id.producer, sequence = m.id.sequence, "refusing expert labels: {e}"); continue }
                },
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable expert labels"); continue }
                None => break,
            },
            m = edits_stream.next() => match m {
                Some(Ok((m, _))) => match learning::removal(&m, &pong) {
                    Ok(r) => learner.on_removal(&learning::key(&m.id), r),
                    Err(e) => { tracing::warn!(producer = %m.id.producer, sequence = m.id.sequence, "refusing a dataset edit: {e}"); continue }
                },
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable dataset edit"); continue }
                None => break,
            },
            m = reports_stream.next() => match m {
                Some(Ok((m, _))) => match learning::share_report(&m) {
                    Ok(r) => learner.on_share_report(&learning::key(&m.id), r),
                    Err(e) => { tracing::warn!(producer = %m.id.producer, sequence = m.id.sequence, "refusing a verification report: {e}"); continue }
                },
                Some(Err(e)) => { tracing::warn!(error = %e, "unreadable verification report"); continue }
                None => break,
            },
            _ = ticker.tick().fuse() => {
                // Bounds what a restart must get again from the writers' history.
                if inputs_since_checkpoint > 0 {
                    save_checkpoint(&learner)?;
                    inputs_since_checkpoint = 0;
                }
                let waiting = matches!(learner.phase(), Phase::Dagger | Phase::Verify);
                if waiting && last_progress.elapsed() > timeout {
                    tracing::warn!(waiting_for = %learner.waiting_for(), ?timeout, "answers missing: going on without them");
                    last_progress = Instant::now();
                    learner.give_up_waiting()
                } else {
                    publish(&learner, &[]).await?;
                    continue;
                }
            }
        };
        inputs_since_checkpoint += 1;
        let commands = match result {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!("refusing a message: {e}");
                continue;
            }
        };
        let phase = (learner.phase(), learner.iteration());
        if phase != last_phase {
            last_progress = Instant::now();
            tracing::info!(
                phase = phase.0.as_str(),
                iteration = phase.1,
                labels = learner.dataset().len(),
                validation_miss_rate = learner.validation_miss_rate().unwrap_or(f64::NAN),
                "progress"
            );
            if phase.0 != last_phase.0 {
                phase_starts.push((phase.0, unix_seconds()));
            }
            last_phase = phase;
        }
        if commands.is_empty() {
            continue;
        }
        last_progress = Instant::now();
        if publish(&learner, &commands).await? {
            break;
        }
    }
    if learner.phase() != Phase::Done {
        return Ok(());
    }
    let mut summary = save(&learner, &output_dir)?;
    // Done: a learner started again starts a new run.
    let _ = std::fs::remove_file(&checkpoint);
    summary["phase_starts"] = phase_starts
        .iter()
        .map(|(p, t)| serde_json::json!({ "phase": p.as_str(), "unix_s": t }))
        .collect();
    println!("{summary}");
    if !exit_when_done {
        node::shutdown_signal().await;
    }
    // Give reliable writers a moment to deliver the final status before the participant goes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(())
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
    let text = serde_json::to_string_pretty(&report)?;
    let report_path = dir.join("report.json");
    fmrl_core::files::write_atomically(&report_path, text.as_bytes())
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    let last_round = report.rounds.last();
    Ok(serde_json::json!({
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
    }))
}
