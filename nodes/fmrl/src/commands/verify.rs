//! `fmrl verify` and `fmrl repair`: pointwise robustness of a policy on D (the paper's
//! section 4) and Algorithm 3.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{ensure, Context};
use clap::Args;
use fmrl_core::dataset::Dataset;
use fmrl_core::eval::held_out;
use fmrl_core::policy::Policy;
use fmrl_core::pong::{PongConfig, OBS_DIM, OBS_NAMES};
use fmrl_core::verify::repair::{repair, RepairConfig, RepairRule, RoundReport};
use fmrl_core::verify::{verify_dataset, QueryResult, VerifyConfig, VerifySummary};
use serde::Serialize;

use super::{load_policy, positive_usize, print_json, save_dataset, save_policy};
use crate::logging::Output;

/// Verification options shared by `verify` and `repair`.
#[derive(Args, Clone)]
pub struct VerifyOptions {
    /// The policy to verify.
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// The expert dataset D whose pairs are the queries.
    #[arg(long, value_name = "FILE")]
    pub dataset: PathBuf,
    /// Radius of the L-infinity box (field units).
    #[arg(long, default_value_t = VerifyConfig::default().eta, allow_negative_numbers = true)]
    pub eta: f32,
    /// Perturbed dimensions, by name (ball_x, ball_y, ball_vx, ball_vy, paddle_x).
    #[arg(long, value_delimiter = ',', default_values_t = vec!["ball_x".to_string(), "ball_y".to_string()])]
    pub dims: Vec<String>,
    /// Z3 time limit per query, milliseconds.
    #[arg(long, default_value_t = VerifyConfig::default().timeout_ms)]
    pub timeout_ms: u32,
    /// Skip bound tightening (Z3 gets the plain encoding).
    #[arg(long)]
    pub no_bounds: bool,
    /// Skip the attack before Z3.
    #[arg(long)]
    pub no_attack: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = positive_usize)]
    pub threads: Option<usize>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl VerifyOptions {
    /// The verifier settings these options describe.
    pub fn config(&self) -> anyhow::Result<VerifyConfig> {
        let dims = self
            .dims
            .iter()
            .map(|name| {
                OBS_NAMES.iter().position(|n| n == name).with_context(|| {
                    format!("unknown dimension '{name}' (choose from {})", OBS_NAMES.join(", "))
                })
            })
            .collect::<anyhow::Result<Vec<usize>>>()?;
        let defaults = VerifyConfig::default();
        let config = VerifyConfig {
            eta: self.eta,
            dims,
            timeout_ms: self.timeout_ms,
            use_bounds: !self.no_bounds,
            use_attack: !self.no_attack,
            threads: self.threads.unwrap_or(defaults.threads),
            ..defaults
        };
        config.validate()?;
        Ok(config)
    }

    /// Loads the policy and D and checks they fit together.
    pub fn load(&self, pong: &PongConfig) -> anyhow::Result<(Policy, Dataset)> {
        let policy = load_policy(&self.policy)?;
        ensure!(
            policy.net.input_dim() == OBS_DIM,
            "the policy takes {} inputs but D's states have {OBS_DIM}",
            policy.net.input_dim()
        );
        let dataset = Dataset::load(&self.dataset, pong)
            .with_context(|| format!("cannot load dataset '{}'", self.dataset.display()))?;
        ensure!(
            !dataset.is_empty(),
            "dataset '{}' holds no labels: nothing to verify",
            self.dataset.display()
        );
        Ok((policy, dataset))
    }
}

/// Arguments of `fmrl verify`.
#[derive(Args)]
pub struct VerifyArgs {
    #[command(flatten)]
    pub options: VerifyOptions,
    /// Write every query's verdict (JSON Lines).
    #[arg(long, value_name = "FILE")]
    pub results_out: Option<PathBuf>,
    /// Exit non-zero (1) after the report when the run finds any of these (comma-separated),
    /// so that a script or CI can gate on it.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "FINDING")]
    pub fail_on: Vec<VerifyFinding>,
}

/// What `fmrl verify --fail-on` fails on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum VerifyFinding {
    /// A genuine counterexample: a state near a pair of D where the policy acts otherwise and
    /// the game's outcome differs.
    Genuine,
    /// Any counterexample: genuine, benign or a float artifact.
    Counterexample,
    /// A query Z3 did not decide within its time limit.
    Unknown,
}

impl VerifyFinding {
    /// How many of the summary's queries this finding counts.
    fn count(self, s: &VerifySummary) -> usize {
        match self {
            VerifyFinding::Genuine => s.genuine,
            VerifyFinding::Counterexample => s.genuine + s.benign + s.float_artifacts,
            VerifyFinding::Unknown => s.unknown,
        }
    }

    fn what(self) -> &'static str {
        match self {
            VerifyFinding::Genuine => "genuine counterexamples",
            VerifyFinding::Counterexample => "counterexamples",
            VerifyFinding::Unknown => "undecided queries",
        }
    }
}

/// The error `--fail-on` asks for, if the summary has any of `findings`.
fn failed_on(findings: &[VerifyFinding], s: &VerifySummary) -> anyhow::Result<()> {
    let found: Vec<String> = findings
        .iter()
        .filter(|f| f.count(s) > 0)
        .map(|f| format!("{} {}", f.count(s), f.what()))
        .collect();
    ensure!(found.is_empty(), "verification found {} (--fail-on)", found.join(" and "));
    Ok(())
}

/// Arguments of `fmrl repair`.
#[derive(Args)]
pub struct RepairArgs {
    #[command(flatten)]
    pub options: VerifyOptions,
    /// Where to write the repaired policy.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Where to write the final D.
    #[arg(long, value_name = "FILE")]
    pub dataset_out: Option<PathBuf>,
    /// Rounds at most.
    #[arg(long, default_value_t = RepairConfig::default().rounds, value_parser = positive_usize)]
    pub rounds: usize,
    /// Write the verdicts before and after repair (JSON), for `fmrl plot robustness`.
    #[arg(long, value_name = "FILE")]
    pub results_out: Option<PathBuf>,
    /// `paper`: Algorithm 3 as written (benign pairs leave D, DAgger's fit, every round kept);
    /// `anchored`: fmrl's fix (benign pairs stay labels, counterexample states labelled, an
    /// anchored refit taken only if it misses no more validation serves).
    #[arg(long, value_enum, default_value_t = Rule::Anchored)]
    pub rule: Rule,
}

/// The rule of `fmrl repair --rule`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Rule {
    /// As the paper writes it.
    Paper,
    /// fmrl's fix.
    Anchored,
}

impl From<Rule> for RepairRule {
    fn from(r: Rule) -> RepairRule {
        match r {
            Rule::Paper => RepairRule::Paper,
            Rule::Anchored => RepairRule::Anchored,
        }
    }
}

/// Summary statistics of query times.
#[derive(Serialize)]
pub struct Timing {
    /// Median seconds per query.
    pub median_seconds: f64,
    /// 95th percentile.
    pub p95_seconds: f64,
    /// Slowest query.
    pub max_seconds: f64,
}

/// Median, p95 and max of the query times.
pub fn timing(results: &[QueryResult]) -> Timing {
    let mut t: Vec<f64> = results.iter().map(|r| r.seconds).collect();
    t.sort_by(f64::total_cmp);
    let at = |q: f64| t.get(((t.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    Timing {
        median_seconds: at(0.5),
        p95_seconds: at(0.95),
        max_seconds: t.last().copied().unwrap_or(0.0),
    }
}

#[derive(Serialize)]
struct VerifyReport {
    summary: VerifySummary,
    timing: Timing,
    wall_seconds: f64,
    eta: f32,
    dims: Vec<String>,
}

/// Runs `fmrl verify`.
pub fn run_verify(args: VerifyArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let config = args.options.config()?;
    let (policy, dataset) = args.options.load(&pong)?;
    tracing::info!(
        queries = dataset.len(),
        eta = config.eta,
        threads = config.threads,
        "verifying"
    );
    let bar = output.bar(dataset.len() as u64, "queries");
    let done = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let results = verify_dataset(&pong, &policy, &dataset, &config, &|_| {
        bar.set_position(done.fetch_add(1, Ordering::Relaxed) as u64 + 1);
    })?;
    bar.finish_and_clear();
    let wall_seconds = started.elapsed().as_secs_f64();
    if let Some(path) = &args.results_out {
        write_json_lines(path, &results)?;
    }
    let report = VerifyReport {
        summary: VerifySummary::of(&results),
        timing: timing(&results),
        wall_seconds,
        eta: config.eta,
        dims: args.options.dims.clone(),
    };
    if args.options.json {
        print_json(&report)?;
        return failed_on(&args.fail_on, &report.summary);
    }
    print_summary(&report.summary);
    let t = &report.timing;
    println!(
        "time per query: median {:.2} ms, p95 {:.2} ms, max {:.2} ms; {:.1} s wall on {} threads",
        1e3 * t.median_seconds,
        1e3 * t.p95_seconds,
        1e3 * t.max_seconds,
        wall_seconds,
        config.threads
    );
    failed_on(&args.fail_on, &report.summary)
}

fn print_summary(s: &VerifySummary) {
    println!(
        "{} queries: {} robust ({} by bounds, {} by Z3), {} counterexamples ({} genuine, {} benign, {} float artifacts; {} by attack, {} by Z3), {} unknown",
        s.queries,
        s.robust_by_bounds + s.robust_by_smt,
        s.robust_by_bounds,
        s.robust_by_smt,
        s.genuine + s.benign + s.float_artifacts,
        s.genuine,
        s.benign,
        s.float_artifacts,
        s.found_by_attack,
        s.found_by_smt,
        s.unknown
    );
}

fn write_json_lines(path: &std::path::Path, results: &[QueryResult]) -> anyhow::Result<()> {
    let mut text = String::new();
    for r in results {
        text.push_str(&serde_json::to_string(r)?);
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("cannot write '{}'", path.display()))
}

/// Verdicts before and after a repair, as `fmrl plot robustness` reads them.
#[derive(Serialize, serde::Deserialize)]
pub struct RepairResults {
    /// Box radius.
    pub eta: f32,
    /// Verdicts of the initial policy on the initial D.
    pub before: Vec<QueryResult>,
    /// Verdicts of the repaired policy on the final D.
    pub after: Vec<QueryResult>,
}

#[derive(Serialize)]
struct RepairReport<'a> {
    out: &'a std::path::Path,
    verified: bool,
    before: VerifySummary,
    after: VerifySummary,
    rounds: &'a [RoundReport],
    labels_before: usize,
    labels_after: usize,
    held_out_misses_before: u64,
    held_out_misses_after: u64,
    held_out_serves: u64,
    wall_seconds: f64,
}

/// Runs `fmrl repair`.
pub fn run_repair(args: RepairArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let verify = args.options.config()?;
    let (policy, dataset) = args.options.load(&pong)?;
    let labels_before = dataset.len();
    let config = RepairConfig {
        rounds: args.rounds,
        verify: verify.clone(),
        rule: args.rule.into(),
        ..RepairConfig::default()
    };
    let before_eval = held_out(&pong, &policy, 10_000)?;
    let bar = output.bar(args.rounds as u64, "rounds");
    let started = std::time::Instant::now();
    let outcome = repair(&pong, policy, dataset, &config, &mut |round| {
        bar.inc(1);
        let s = &round.summary;
        tracing::info!(
            round = round.round,
            queries = s.queries,
            genuine = s.genuine,
            benign = s.benign,
            float_artifacts = s.float_artifacts,
            unknown = s.unknown,
            labels_added = round.labels_added,
            labels_removed = round.labels_removed,
            queries_excluded = round.queries_excluded,
            rejected = round.rejected,
            unavoidable = round.unavoidable,
            seconds = round.seconds,
            "repair round"
        );
    })?;
    bar.finish_and_clear();
    let wall_seconds = started.elapsed().as_secs_f64();
    save_policy(&outcome.policy, &args.out)?;
    if let Some(path) = &args.dataset_out {
        save_dataset(&outcome.dataset, path)?;
    }
    if let Some(path) = &args.results_out {
        let results = RepairResults {
            eta: verify.eta,
            before: outcome.before.clone(),
            after: outcome.after.clone(),
        };
        std::fs::write(path, serde_json::to_string(&results)?)
            .with_context(|| format!("cannot write '{}'", path.display()))?;
    }
    let after_eval = held_out(&pong, &outcome.policy, 10_000)?;
    let report = RepairReport {
        out: &args.out,
        verified: outcome.verified,
        before: VerifySummary::of(&outcome.before),
        after: VerifySummary::of(&outcome.after),
        rounds: &outcome.rounds,
        labels_before,
        labels_after: outcome.dataset.len(),
        held_out_misses_before: before_eval.misses,
        held_out_misses_after: after_eval.misses,
        held_out_serves: 10_000,
        wall_seconds,
    };
    if args.options.json {
        return print_json(&report);
    }
    print!("before: ");
    print_summary(&report.before);
    print!("after {} rounds: ", report.rounds.len());
    print_summary(&report.after);
    println!(
        "D: {} -> {} labels; held-out misses {} -> {} of 10000; {:.1} s",
        labels_before, report.labels_after, before_eval.misses, after_eval.misses, wall_seconds
    );
    println!("repaired policy written to {}", args.out.display());
    Ok(())
}
