//! `fmrl certify`: the closed-loop certificate over the whole serve space, and `fmrl certify
//! check`, its independent re-check.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use fmrl_core::certify::cert::{policy_id, Certificate, SubjectId, Summary};
use fmrl_core::certify::check::{check, CheckReport, Checked};
use fmrl_core::certify::prove::Subject;
use fmrl_core::certify::search::{certify_region, Progress, SearchOptions};
use fmrl_core::certify::ServeSpace;
use fmrl_core::pong::PongConfig;
use serde::Serialize;

use super::{load_policy, positive_usize, print_json, seconds};
use crate::logging::Output;

/// Controllers that can be certified besides a policy file.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum CertifiedController {
    /// The analytic controller that moves toward the predicted landing point.
    Oracle,
}

/// What to certify: a policy file or the oracle.
#[derive(Args, Clone)]
pub struct SubjectArgs {
    /// Policy file (greedy actions through fmrl's forward pass).
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "controller",
        required_unless_present = "controller"
    )]
    pub policy: Option<PathBuf>,
    /// A reference controller instead of a policy.
    #[arg(long, value_enum, value_name = "NAME")]
    pub controller: Option<CertifiedController>,
}

/// Arguments of `fmrl certify`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct CertifyArgs {
    /// Re-check a certificate instead.
    #[command(subcommand)]
    pub command: Option<CertifyCommand>,
    #[command(flatten)]
    pub subject: Option<SubjectArgs>,
    /// Where to write the certificate (JSON Lines).
    #[arg(long, value_name = "CERT", default_value = "certificate.jsonl")]
    pub out: PathBuf,
    /// Print one JSON summary object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: every core).
    #[arg(long, value_name = "N", value_parser = positive_usize, allow_negative_numbers = true)]
    pub threads: Option<usize>,
    /// Wall-clock budget in seconds; boxes not decided by then stay open.
    #[arg(long, value_name = "S", value_parser = seconds, allow_negative_numbers = true)]
    pub time_limit: Option<f64>,
    /// Map of the serve space (PNG, or SVG by its extension); both are written when the name
    /// has neither.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Certify only this box of the serve space: eight numbers, the lowest then the highest
    /// x0, vx, vy, p0 (default: all of it).
    #[arg(
        long,
        value_name = "X0,VX,VY,P0,X0,VX,VY,P0",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub region: Option<Vec<f32>>,
    /// Cuts after which a box neither certified nor failing is left open.
    #[arg(long, value_name = "N", default_value_t = SearchOptions::default().max_depth)]
    pub max_depth: u32,
    /// Cuts after which a box holding a missed serve is labelled failing (before them it is cut further, to narrow the failing region down; past the time limit it is failing at once).
    #[arg(long, value_name = "N", default_value_t = SearchOptions::default().failing_depth)]
    pub failing_depth: u32,
    /// How the paddle is tracked over a box: relative to the ball's landing point with
    /// symbolic network bounds, or as absolute positions with interval bounds.
    #[arg(long, value_enum, default_value_t = ProofMethod::Relational)]
    pub method: ProofMethod,
    /// Exit non-zero (1) after writing the certificate when it has boxes of these labels
    /// (comma-separated), so that a script or CI can gate on a covering certificate.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "LABEL")]
    pub fail_on: Vec<CertifyFinding>,
}

/// What `fmrl certify --fail-on` fails on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CertifyFinding {
    /// A failing box: a serve that the controller misses.
    Failing,
    /// An open box: serves about which the run proves nothing.
    Open,
}

/// The error `--fail-on` asks for, if the certificate has boxes of any of `findings`.
fn failed_on(findings: &[CertifyFinding], summary: &Summary) -> anyhow::Result<()> {
    let found: Vec<String> = findings
        .iter()
        .filter_map(|f| match f {
            CertifyFinding::Failing => (summary.failing > 0).then(|| {
                format!(
                    "{} failing boxes ({:.3e} of the volume)",
                    summary.failing, summary.failing_fraction
                )
            }),
            CertifyFinding::Open => (summary.open > 0).then(|| {
                format!("{} open boxes ({:.3e} of the volume)", summary.open, summary.open_fraction)
            }),
        })
        .collect();
    anyhow::ensure!(found.is_empty(), "the certificate has {} (--fail-on)", found.join(" and "));
    Ok(())
}

/// The proof methods of `fmrl certify`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ProofMethod {
    /// Paddle spans relative to the landing map, symbolic (affine) network bounds.
    Relational,
    /// Paddle spans as positions, interval network bounds.
    Interval,
}

/// `fmrl certify check`.
#[derive(Subcommand)]
pub enum CertifyCommand {
    /// Re-check a certificate with the independent checker; exits non-zero on any flaw.
    Check(CheckArgs),
}

/// Arguments of `fmrl certify check`.
#[derive(Args)]
pub struct CheckArgs {
    /// The certificate.
    #[arg(value_name = "CERT")]
    pub cert: PathBuf,
    #[command(flatten)]
    pub subject: SubjectArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

impl CertifyArgs {
    /// Whether the command prints JSON.
    pub fn json(&self) -> bool {
        match &self.command {
            Some(CertifyCommand::Check(c)) => c.json,
            None => self.json,
        }
    }
}

/// The summary `--json` prints: the certificate's and where it went.
#[derive(Serialize)]
struct Written {
    #[serde(flatten)]
    summary: Summary,
    out: PathBuf,
}

fn subject_of(
    args: &SubjectArgs,
) -> anyhow::Result<(Subject, SubjectId, Option<fmrl_core::policy::Policy>)> {
    match (&args.policy, args.controller) {
        (Some(path), _) => {
            let policy = load_policy(path)?;
            let id = policy_id(&policy);
            Ok((Subject::policy(policy.clone()), id, Some(policy)))
        }
        (None, Some(CertifiedController::Oracle)) => Ok((Subject::Oracle, SubjectId::Oracle, None)),
        (None, None) => anyhow::bail!("give --policy FILE or --controller oracle"),
    }
}

/// Runs `fmrl certify` or `fmrl certify check`.
pub fn run(args: CertifyArgs, output: &Output) -> anyhow::Result<()> {
    if let Some(CertifyCommand::Check(check_args)) = args.command {
        return run_check(check_args);
    }
    let subject_args =
        args.subject.as_ref().context("give --policy FILE or --controller oracle")?;
    let (subject, id, _) = subject_of(subject_args)?;
    let config = PongConfig::default();
    let defaults = SearchOptions::default();
    let options = SearchOptions {
        threads: args.threads.unwrap_or(defaults.threads),
        time_limit_seconds: args.time_limit,
        max_depth: args.max_depth,
        failing_depth: args.failing_depth.min(args.max_depth),
        relational: args.method == ProofMethod::Relational,
        ..defaults
    };
    // Fail on an unwritable path before the work, not after.
    let file = File::create(&args.out)
        .with_context(|| format!("cannot write the certificate '{}'", args.out.display()))?;
    let bar = output.bar(1_000_000, "ppm of S decided");
    let report = |p: Progress| {
        bar.set_position((p.decided * 1e6) as u64);
        bar.set_message(format!("{} boxes tried", p.boxes_tried));
    };
    let space = ServeSpace::of(&config).bounds;
    let region = match &args.region {
        None => space,
        Some(v) => {
            ServeSpace::of(&config).region(v).map_err(|e| anyhow::anyhow!("--region: {e}"))?
        }
    };
    let result = certify_region(&config, &subject, &region, &options, &report);
    bar.finish_and_clear();
    let cert = Certificate::new(id, &config, &region, &options, &result);
    let mut out = BufWriter::new(file);
    cert.write(&mut out).with_context(|| format!("cannot write '{}'", args.out.display()))?;
    if let Some(plot) = &args.plot {
        crate::certmap::write(&cert, plot)?;
    }
    let summary = Summary::of(&cert);
    if args.json {
        let verdict = failed_on(&args.fail_on, &summary);
        print_json(&Written { summary, out: args.out.clone() })?;
        return verdict;
    }
    println!("subject      {}", describe(&summary.subject));
    println!("certificate  {}", args.out.display());
    println!(
        "boxes        {} ({} certified, {} failing, {} open)",
        summary.boxes, summary.certified, summary.failing, summary.open
    );
    let part = if args.region.is_some() { "the region" } else { "the serve space" };
    println!("certified    {:.9} of {part} by volume", summary.certified_fraction);
    println!("failing      {:.3e}", summary.failing_fraction);
    println!("open         {:.3e}", summary.open_fraction);
    println!(
        "time         {:.1} s ({:.0} boxes/s, {:.0} bound passes/s){}",
        summary.seconds,
        summary.boxes_per_second,
        summary.bound_passes_per_second,
        if summary.timed_out { ", stopped by --time-limit" } else { "" }
    );
    for s in summary.failing_serves.iter().take(5) {
        println!("missed serve x0 {} vx {} vy {} p0 {}", s[0], s[1], s[2], s[3]);
    }
    failed_on(&args.fail_on, &summary)
}

fn describe(id: &SubjectId) -> String {
    match id {
        SubjectId::Policy { sha256, layers } => format!("policy {layers:?}, sha256 {sha256}"),
        SubjectId::Oracle => "oracle".into(),
    }
}

/// Reads a certificate file with its path in any error.
pub fn read_cert(path: &Path) -> anyhow::Result<Certificate> {
    let file = File::open(path)
        .with_context(|| format!("cannot open certificate '{}'", path.display()))?;
    Certificate::read(BufReader::new(file))
        .with_context(|| format!("'{}' is not a valid certificate", path.display()))
}

fn run_check(args: CheckArgs) -> anyhow::Result<()> {
    let cert = read_cert(&args.cert)?;
    let policy = args.subject.policy.as_deref().map(load_policy).transpose()?;
    let subject = match (&policy, args.subject.controller) {
        (Some(p), _) => Checked::Policy(p),
        (None, Some(CertifiedController::Oracle)) => Checked::Oracle,
        (None, None) => anyhow::bail!("give --policy FILE or --controller oracle"),
    };
    let report: CheckReport = check(&cert, &subject).map_err(|flaw| {
        anyhow::anyhow!("certificate '{}' rejected: {flaw}", args.cert.display())
    })?;
    if args.json {
        return print_json(&report);
    }
    let part = if report.whole_serve_space { "the serve space" } else { "its region" };
    println!(
        "certificate {} checks: {} boxes ({} certified and re-proved, {} failing serves replayed as misses, {} open), {:.9} of {part} certified",
        args.cert.display(),
        report.boxes,
        report.certified,
        report.failing,
        report.open,
        report.certified_fraction,
    );
    Ok(())
}
