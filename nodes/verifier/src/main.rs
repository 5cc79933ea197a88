//! verifier: pointwise robustness of the policy on D (section 4 of the paper, with the bounds,
//! attack and tightened Z3 encoding of `fmrl_core::verify`) as a node. For every `dataset`
//! message (one per verification round) it verifies its share — with `workers` verifiers,
//! worker `worker_index` takes the queries `i` with `i mod workers == worker_index` — against
//! the policy version the round names, publishes every counterexample (`counterexamples`) and
//! then a report of its share (`verification_reports`).

use std::time::Instant;

use anyhow::Context as _;
use fmrl_core::pipeline::book::{Lookup, PolicyBook};
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::{verify_share, Share, VerifyConfig};
use fmrl_node::learning::{self, ShareFigures};
use fmrl_node::node::{start, Check, Param};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use fmrl_node::{convert, node};
use futures::StreamExt;
use pong_msgs::{Counterexample, Dataset, PolicyWeights, VerificationReport};

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "worker_index",
            default: ParamValue::Integer(0),
            description: "this verifier's index among `workers`, from 0",
            check: Check::NonNegative,
        },
        Param {
            name: "workers",
            default: ParamValue::Integer(1),
            description: "verifiers sharing each round",
            check: Check::Positive,
        },
        Param {
            name: "eta",
            default: ParamValue::Double(f64::from(VerifyConfig::default().eta)),
            description: "radius of the perturbation box (field units)",
            check: Check::PositiveReal,
        },
        Param {
            name: "timeout_ms",
            default: ParamValue::Integer(i64::from(VerifyConfig::default().timeout_ms)),
            description: "Z3 time limit per query",
            check: Check::Positive,
        },
        Param {
            name: "threads",
            default: ParamValue::Integer(1),
            description: "worker threads for this verifier's share",
            check: Check::Positive,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_with("verifier", run())
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("verifier", &params())?;
    let workers = usize::try_from(started.int("workers")?)
        .ok()
        .filter(|&n| n >= 1)
        .context("parameter workers must be at least 1")?;
    let worker = usize::try_from(started.int("worker_index")?)
        .ok()
        .filter(|&i| i < workers)
        .with_context(|| format!("parameter worker_index must be in 0..{workers}"))?;
    let config = VerifyConfig {
        eta: started.double("eta")? as f32,
        timeout_ms: u32::try_from(started.int("timeout_ms")?)
            .context("parameter timeout_ms must fit in 32 bits")?,
        threads: started.count("threads")?.max(1) as usize,
        ..VerifyConfig::default()
    };
    config.validate().context("verifier parameters")?;
    let share = Share { worker, workers };
    let pong = PongConfig::default();
    let producer = started.producer();
    let dataset_topic = started.topic(&topics::DATASET)?;
    let weights_topic = started.topic(&topics::POLICY_WEIGHTS)?;
    let cx_topic = started.topic(&topics::COUNTEREXAMPLES)?;
    let reports_topic = started.topic(&topics::VERIFICATION_REPORTS)?;
    let node = &mut started.node;
    let datasets = node.create_subscription::<Dataset>(&dataset_topic, None)?;
    let weights = node.create_subscription::<PolicyWeights>(&weights_topic, None)?;
    let cx_out = node.create_publisher::<Counterexample>(&cx_topic, None)?;
    let reports_out = node.create_publisher::<VerificationReport>(&reports_topic, None)?;
    started.spawn_spinner()?;
    tracing::info!(worker, workers, eta = config.eta, "verifying my share of each round");

    let mut book = PolicyBook::default();
    let mut waiting: Option<Dataset> = None;
    let mut done: Option<(u64, u32)> = None;
    let (mut cx_seq, mut report_seq) = (0u64, 0u64);
    let dataset_stream = datasets.async_stream().fuse();
    let weight_stream = weights.async_stream().fuse();
    futures::pin_mut!(dataset_stream, weight_stream);
    loop {
        futures::select! {
            w = weight_stream.next() => match w {
                Some(Ok((m, _))) => match convert::policy(&m) {
                    Ok(p) => { tracing::info!(version = p.version, "policy weights"); book.insert(p); }
                    Err(e) => tracing::warn!(version = m.version, producer = %m.id.producer, "refusing policy weights: {e}"),
                },
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable policy weights"),
                None => break,
            },
            d = dataset_stream.next() => match d {
                Some(Ok((m, _))) => waiting = Some(m),
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable dataset"),
                None => break,
            },
        }
        let Some(round) = waiting.take() else { continue };
        let id = (round.policy_version, round.round);
        if done.is_some_and(|d| d >= id) {
            tracing::debug!(version = id.0, round = id.1, "round already verified");
            continue;
        }
        let policy = match book.lookup(round.policy_version) {
            Lookup::Exact(p) => p.clone(),
            _ => {
                tracing::debug!(version = round.policy_version, "waiting for the round's policy");
                waiting = Some(round);
                continue;
            }
        };
        let labels = match learning::dataset_labels(&round, &pong) {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!(version = id.0, round = id.1, "refusing a dataset: {e}");
                done = Some(id);
                continue;
            }
        };
        let clock = Instant::now();
        let (pong2, config2) = (pong.clone(), config.clone());
        let results = tokio::task::spawn_blocking(move || {
            verify_share(&pong2, &policy, &labels, share, &config2, &|_| {})
        })
        .await
        .context("verification worker")?
        .context("verification")?;
        let wall_seconds = clock.elapsed().as_secs_f64();
        for r in &results {
            let msg_id = learning::message_id(&producer, cx_seq);
            if let Some(cx) = learning::counterexample_msg(msg_id, id.0, id.1, r) {
                cx_seq += 1;
                if let Err(e) = cx_out.async_publish(cx).await {
                    tracing::warn!(error = %e, "cannot publish a counterexample");
                }
            }
        }
        let figures = ShareFigures {
            policy_version: id.0,
            round: id.1,
            worker: worker as u32,
            workers: workers as u32,
            eta: config.eta,
            results: &results,
            wall_seconds,
        };
        let report =
            learning::share_report_msg(learning::message_id(&producer, report_seq), &figures);
        report_seq += 1;
        tracing::info!(
            version = id.0,
            round = id.1,
            queries = report.queries,
            genuine = report.genuine,
            benign = report.benign,
            unknown = report.unknown,
            wall_seconds,
            "share verified"
        );
        if let Err(e) = reports_out.async_publish(report).await {
            tracing::warn!(error = %e, "cannot publish the verification report");
        }
        done = Some(id);
    }
    tracing::info!("shutting down");
    Ok(())
}
