//! verifier: pointwise robustness of the policy on D (section 4 of the paper, with the bounds,
//! attack and tightened Z3 encoding of `fmrl_core::verify`) as a node. For every `dataset`
//! message (one per verification round) it verifies its share — with `workers` verifiers,
//! worker `worker_index` takes the queries `i` with `i mod workers == worker_index` — against
//! the policy version the round names, publishes every counterexample (`counterexamples`) and
//! then a report of its share (`verification_reports`).
//!
//! While the learner certifies (its status says `certify`), the verifier asks for work on
//! `certification_requests` every `request_period_ms` while it has none, partitions each box
//! it is sent on `certification_tasks` (`fmrl_core::certify::search::certify_region`, within
//! the task's time limit) and publishes the partition with its evidence on
//! `certification_results`, which also asks for the next box.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::certify::prove::Subject;
use fmrl_core::certify::search::{certify_region_from, Outlook, SearchOptions};
use fmrl_core::pipeline::book::{Lookup, PolicyBook};
use fmrl_core::pipeline::certification::Assignment;
use fmrl_core::pipeline::Phase;
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use fmrl_core::verify::{verify_share, Share, VerifyConfig};
use fmrl_node::certification as cert;
use fmrl_node::learning::{self, Ids, ShareFigures};
use fmrl_node::node;
use fmrl_node::node::{start, Check, Param, Started};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics;
use futures::{FutureExt, StreamExt};
use pong_msgs::{
    CertificationRequest, CertificationResult, CertificationTask, Counterexample, Dataset,
    PipelineStatus, PolicyWeights, VerificationReport,
};
use ros2_client::Publisher;

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "worker_index",
            default: ParamValue::Integer(0),
            description: "this verifier's index among `workers`, from 0",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "workers",
            default: ParamValue::Integer(1),
            description: "verifiers sharing each round",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "eta",
            default: ParamValue::Double(f64::from(VerifyConfig::default().eta)),
            description: "radius of the perturbation box (field units)",
            check: Check::PositiveReal,
            live: false,
        },
        Param {
            name: "timeout_ms",
            default: ParamValue::Integer(i64::from(VerifyConfig::default().timeout_ms)),
            description: "Z3 time limit per query",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "threads",
            default: ParamValue::Integer(1),
            description: "worker threads for this verifier's share and its certification boxes",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "request_period_ms",
            default: ParamValue::Integer(1000),
            description: "while certifying without a box, how often to ask the learner for one",
            check: Check::Positive,
            live: false,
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

/// The verifier's part in certification: the task it works on and what it answered.
struct Certifier {
    pong: PongConfig,
    producer: String,
    threads: usize,
    request_ids: Ids,
    result_ids: Ids,
    /// The learner's phase and policy version, from its status.
    learner: Option<(Phase, u64)>,
    /// A task whose policy has not arrived yet.
    waiting: Option<Assignment>,
    /// Tasks answered (a task sent again after its answer crossed the request is skipped).
    answered: BTreeSet<(u64, u64)>,
    /// The policy version last certified and what its proof attempts so far found, carried
    /// from task to task (it only orders work).
    outlook: (u64, Outlook),
    /// The version this verifier last asked a box of.
    asked: Option<u64>,
}

impl Certifier {
    /// Takes a task if it is for this verifier and not answered yet.
    fn take(&mut self, m: &CertificationTask) {
        if m.worker != self.producer || self.answered.contains(&(m.policy_version, m.task_id)) {
            return;
        }
        match cert::assignment(m, &self.pong) {
            Ok(a) => self.waiting = Some(a),
            Err(e) => tracing::warn!(task = m.task_id, "refusing a certification task: {e}"),
        }
    }

    /// The request to publish now: while the learner certifies a version this verifier holds,
    /// and no task is waiting.
    fn request(&mut self, book: &PolicyBook) -> Option<CertificationRequest> {
        let (phase, version) = self.learner?;
        if phase != Phase::Certify || self.waiting.is_some() {
            return None;
        }
        let Lookup::Exact(_) = book.lookup(version) else { return None };
        self.asked = Some(version);
        Some(CertificationRequest { id: self.request_ids.take(), policy_version: version })
    }

    /// The first request for a version, as soon as the learner certifies it and its weights
    /// are here (later ones wait for the request period).
    fn first_request(&mut self, book: &PolicyBook) -> Option<CertificationRequest> {
        let (_, version) = self.learner?;
        if self.asked == Some(version) {
            return None;
        }
        self.request(book)
    }

    /// Partitions the waiting task's box if its policy is here; the result to publish.
    async fn certify(&mut self, book: &PolicyBook) -> anyhow::Result<Option<CertificationResult>> {
        let Some(a) = self.waiting.take() else { return Ok(None) };
        let Lookup::Exact(policy) = book.lookup(a.task.version) else {
            self.waiting = Some(a);
            return Ok(None);
        };
        tracing::info!(version = a.task.version, task = a.task.id, "certifying a box");
        let subject = Subject::policy(policy.clone());
        let options = SearchOptions {
            threads: self.threads,
            time_limit_seconds: Some(a.time_limit_seconds),
            ..SearchOptions::default()
        };
        let (pong, task) = (self.pong.clone(), a.task);
        let mut outlook = match self.outlook {
            (version, outlook) if version == task.version => outlook,
            _ => Outlook::default(),
        };
        let run = tokio::task::spawn_blocking(move || {
            let run =
                certify_region_from(&pong, &subject, &task.serves, &options, &mut outlook, &|_| {});
            (run, outlook)
        })
        .await
        .context("certification worker")?;
        let (run, outlook) = run;
        self.outlook = (task.version, outlook);
        self.answered.insert((task.version, task.id));
        tracing::info!(
            version = task.version,
            task = task.id,
            boxes = run.leaves.len(),
            seconds = run.stats.seconds,
            "box certified"
        );
        Ok(Some(cert::result_msg(self.result_ids.take(), &task, &run.leaves, &run.stats)))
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
    let mut certifier = Certifier {
        pong: PongConfig::default(),
        producer: started.producer(),
        threads: verifier.config.threads,
        request_ids: Ids::new(&started.producer()),
        result_ids: Ids::new(&started.producer()),
        learner: None,
        waiting: None,
        answered: BTreeSet::new(),
        outlook: (0, Outlook::default()),
        asked: None,
    };
    let request_period = Duration::from_millis(started.count("request_period_ms")?);
    let datasets = started.subscription::<Dataset>(&topics::DATASET)?;
    let weights = started.subscription::<PolicyWeights>(&topics::POLICY_WEIGHTS)?;
    let statuses = started.subscription::<PipelineStatus>(&topics::PIPELINE_STATUS)?;
    let tasks = started.subscription::<CertificationTask>(&topics::CERTIFICATION_TASKS)?;
    let cx_out = started.publisher::<Counterexample>(&topics::COUNTEREXAMPLES)?;
    let reports_out = started.publisher::<VerificationReport>(&topics::VERIFICATION_REPORTS)?;
    let requests_out =
        started.publisher::<CertificationRequest>(&topics::CERTIFICATION_REQUESTS)?;
    let results_out = started.publisher::<CertificationResult>(&topics::CERTIFICATION_RESULTS)?;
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
    let status_stream = statuses.async_stream().fuse();
    let task_stream = tasks.async_stream().fuse();
    futures::pin_mut!(dataset_stream, weight_stream, status_stream, task_stream);
    let mut ticker = tokio::time::interval(request_period);
    // After a long box, one request, not one per period missed.
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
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
            s = status_stream.next() => match s {
                Some(Ok((m, _))) => match learning::directive(&m) {
                    Ok(d) => certifier.learner = Some((d.phase, d.policy_version)),
                    Err(e) => tracing::warn!("refusing a pipeline status: {e}"),
                },
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable pipeline status"),
                None => break,
            },
            t = task_stream.next() => match t {
                Some(Ok((m, _))) => certifier.take(&m),
                Some(Err(e)) => tracing::warn!(error = %e, "unreadable certification task"),
                None => break,
            },
            _ = ticker.tick().fuse() => {
                if let Some(r) = certifier.request(&book) {
                    if let Err(e) = requests_out.async_publish(r).await {
                        tracing::warn!(error = %e, "cannot publish a certification request");
                    }
                }
            },
        }
        if let Some(r) = certifier.first_request(&book) {
            if let Err(e) = requests_out.async_publish(r).await {
                tracing::warn!(error = %e, "cannot publish a certification request");
            }
        }
        if let Some(result) = certifier.certify(&book).await? {
            if let Err(e) = results_out.async_publish(result).await {
                tracing::warn!(error = %e, "cannot publish a certification result");
            }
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
