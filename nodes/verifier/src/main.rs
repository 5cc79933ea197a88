//! verifier: pointwise robustness of the policy on D (section 4 of the paper, with the bounds,
//! attack and tightened Z3 encoding of `fmrl_core::verify`) as a node. For every `dataset`
//! message (one per verification round) it verifies its share — with `workers` verifiers,
//! worker `worker_index` takes the queries `i` with `i mod workers == worker_index` — against
//! the policy version the round names, publishes every counterexample (`counterexamples`) and
//! then a report of its share (`verification_reports`).

use std::time::Instant;

use anyhow::Context as _;
use fmrl_core::pipeline::book::{Lookup, PolicyBook};
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::{verify_share, Share, VerifyConfig};
use fmrl_node::learning::{self, Ids, ShareFigures};
use fmrl_node::node;
use fmrl_node::node::{start, Check, Param, Started};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use futures::StreamExt;
use pong_msgs::{Counterexample, Dataset, PolicyWeights, VerificationReport};
use ros2_client::Publisher;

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

/// A verifier's settings and its own message sequences.
struct Verifier {
    pong: PongConfig,
    config: VerifyConfig,
    share: Share,
    cx_ids: Ids,
    report_ids: Ids,
}

impl Verifier {
    /// Verifies this worker's share of `round` with `policy`, publishing every counterexample
    /// and then the share's report. A round whose D does not convert is refused with a log line.
    async fn verify(
        &mut self,
        round: &Dataset,
        policy: Policy,
        cx_out: &Publisher<Counterexample>,
        reports_out: &Publisher<VerificationReport>,
    ) -> anyhow::Result<()> {
        let id = (round.policy_version, round.round);
        let labels = match learning::dataset_labels(round, &self.pong) {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!(version = id.0, round = id.1, "refusing a dataset: {e}");
                return Ok(());
            }
        };
        let clock = Instant::now();
        let (pong, config, share) = (self.pong.clone(), self.config.clone(), self.share);
        let results = tokio::task::spawn_blocking(move || {
            verify_share(&pong, &policy, &labels, share, &config, &|_| {})
        })
        .await
        .context("verification worker")?
        .context("verification")?;
        let wall_seconds = clock.elapsed().as_secs_f64();
        for r in &results {
            if let Some(cx) = learning::counterexample_msg(self.cx_ids.peek(), id.0, id.1, r) {
                self.cx_ids.take();
                if let Err(e) = cx_out.async_publish(cx).await {
                    tracing::warn!(error = %e, "cannot publish a counterexample");
                }
            }
        }
        let figures = ShareFigures {
            policy_version: id.0,
            round: id.1,
            worker: self.share.worker as u32,
            workers: self.share.workers as u32,
            eta: self.config.eta,
            results: &results,
            wall_seconds,
        };
        let report = learning::share_report_msg(self.report_ids.take(), &figures);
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
        Ok(())
    }
}

/// This verifier's share and verification settings, from its parameters.
fn settings(started: &Started) -> anyhow::Result<(Share, VerifyConfig)> {
    let (worker, workers) = started.work_share()?;
    let (worker, workers) = (worker as usize, workers as usize);
    let config = VerifyConfig {
        eta: started.double("eta")? as f32,
        timeout_ms: u32::try_from(started.int("timeout_ms")?)
            .context("parameter timeout_ms must fit in 32 bits")?,
        threads: started.count("threads")? as usize,
        ..VerifyConfig::default()
    };
    config.validate().context("verifier parameters")?;
    Ok((Share { worker, workers }, config))
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("verifier", &params())?;
    let (share, config) = settings(&started)?;
    let mut verifier = Verifier {
        pong: PongConfig::default(),
        config,
        share,
        cx_ids: Ids::new(&started.producer()),
        report_ids: Ids::new(&started.producer()),
    };
    let datasets = started.subscription::<Dataset>(&topics::DATASET)?;
    let weights = started.subscription::<PolicyWeights>(&topics::POLICY_WEIGHTS)?;
    let cx_out = started.publisher::<Counterexample>(&topics::COUNTEREXAMPLES)?;
    let reports_out = started.publisher::<VerificationReport>(&topics::VERIFICATION_REPORTS)?;
    started.spawn_spinner()?;
    tracing::info!(
        worker = share.worker,
        workers = share.workers,
        eta = verifier.config.eta,
        "verifying my share of each round"
    );
    let mut book = PolicyBook::default();
    let mut waiting: Option<Dataset> = None;
    let mut done: Option<(u64, u32)> = None;
    let dataset_stream = datasets.async_stream().fuse();
    let weight_stream = weights.async_stream().fuse();
    futures::pin_mut!(dataset_stream, weight_stream);
    loop {
        futures::select! {
            w = weight_stream.next() => match w {
                Some(Ok((m, _))) => learning::take_weights(&mut book, &m),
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
        let Lookup::Exact(policy) = book.lookup(round.policy_version) else {
            tracing::debug!(version = round.policy_version, "waiting for the round's policy");
            waiting = Some(round);
            continue;
        };
        verifier.verify(&round, policy.clone(), &cx_out, &reports_out).await?;
        done = Some(id);
    }
    tracing::info!("shutting down");
    Ok(())
}
