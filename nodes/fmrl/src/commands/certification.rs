//! `fmrl experiment certification`: the closed-loop certificate of the trained DAgger policy
//! over all of the serve space within a time budget, the same on a small region run to the
//! end by both proof methods, the oracle's certificate, every certificate re-checked by the
//! independent checker, serves drawn inside the certified boxes played out, and random testing
//! on uniform serves for comparison; writes docs/CERTIFICATION.md and the map.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use fmrl_core::certify::cert::{policy_id, Certificate, SubjectId};
use fmrl_core::certify::check::{check, Checked};
use fmrl_core::certify::prove::Subject;
use fmrl_core::certify::search::{certify_region, SearchOptions};
use fmrl_core::certify::{ServeBox, ServeSpace};
use fmrl_core::pong::{Outcome, PongConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::bench::certify_region as bench_region;
use super::{load_policy, positive_u64, print_json};
use crate::logging::Output;
use crate::machine;
use fmrl_core::certify::cert::Summary;

/// Arguments of `fmrl experiment certification`.
#[derive(Args)]
pub struct CertificationArgs {
    /// The policy to certify.
    #[arg(long, default_value = "docs/verification/dagger.fmrlpol")]
    pub policy: PathBuf,
    /// Budget of each run over all of the serve space, seconds.
    #[arg(long, default_value_t = 300, value_parser = positive_u64)]
    pub time_limit: u64,
    /// Uniform serves of random testing, and serves drawn inside the certified boxes.
    #[arg(long, default_value_t = 1_000_000, value_parser = positive_u64)]
    pub random_serves: u64,
    /// Seed of the random serves.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory for CERTIFICATION.md and certification-map.{png,svg}.
    #[arg(long, default_value = "docs")]
    pub out_dir: PathBuf,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One certification run and its check.
#[derive(Serialize)]
struct Run {
    #[serde(flatten)]
    summary: Summary,
    region: [[f32; 4]; 2],
    check_seconds: f64,
}

impl std::ops::Deref for Run {
    type Target = Summary;
    fn deref(&self) -> &Summary {
        &self.summary
    }
}

#[derive(Serialize)]
struct Report {
    policy: PathBuf,
    policy_sha256: String,
    machine: String,
    measured_at: String,
    threads: usize,
    whole: Run,
    region: Run,
    region_interval: Run,
    oracle: Run,
    /// Serves drawn uniformly (by volume) inside the whole run's certified boxes, played with
    /// the batched forward pass, and those of them missed (a soundness failure if any).
    inside_certified: u64,
    inside_certified_missed: Vec<[f32; 4]>,
    /// Serves missed by random testing that lie in a certified box (a soundness failure if any).
    random_missed_in_certified: u64,
    random_serves: u64,
    random_misses: u64,
    random_missed: Vec<[f32; 4]>,
}

/// Certifies `subject` over `region`, checks the certificate, and summarises both.
fn run_one(
    config: &PongConfig,
    subject: &Subject,
    checked: &Checked<'_>,
    id: SubjectId,
    region: &ServeBox,
    options: &SearchOptions,
    output: &Output,
) -> anyhow::Result<(Run, Certificate)> {
    let bar = output.bar(1_000_000, "ppm decided");
    let result = certify_region(config, subject, region, options, &|p| {
        bar.set_position((p.decided * 1e6) as u64)
    });
    bar.finish_and_clear();
    let cert = Certificate::new(id.clone(), config, region, options, &result);
    tracing::info!(boxes = cert.boxes.len(), "checking the certificate");
    let started = std::time::Instant::now();
    check(&cert, checked)
        .map_err(|flaw| anyhow::anyhow!("the checker refused the prover's certificate: {flaw}"))?;
    let check_seconds = started.elapsed().as_secs_f64();
    let run = Run { summary: Summary::of(&cert), region: [region.lo, region.hi], check_seconds };
    Ok((run, cert))
}

/// Plays `n` serves drawn uniformly by volume inside `boxes` (certified ones) with the
/// policy's batched forward pass (vector lanes) and returns how many were played and the missed
/// ones; none if there are no boxes.
fn inside_certified(
    config: &PongConfig,
    policy: &fmrl_core::policy::Policy,
    boxes: &[ServeBox],
    n: u64,
    seed: u64,
) -> (u64, Vec<[f32; 4]>) {
    if boxes.is_empty() {
        return (0, Vec::new());
    }
    let mut cumulative = Vec::with_capacity(boxes.len());
    let mut total = 0.0;
    for b in boxes {
        total += b.volume();
        cumulative.push(total);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut missed = Vec::new();
    let (mut scratch, mut logits, mut actions) =
        (fmrl_core::policy::BatchScratch::default(), Vec::new(), Vec::new());
    let mut left = n;
    while left > 0 {
        let chunk = left.min(4096) as usize;
        left -= chunk as u64;
        let serves: Vec<[f32; 4]> = (0..chunk)
            .map(|_| {
                let pick = rng.random::<f64>() * total;
                let b = &boxes[cumulative.partition_point(|&c| c < pick).min(boxes.len() - 1)];
                std::array::from_fn(|d| {
                    (b.lo[d] + (b.hi[d] - b.lo[d]) * rng.random::<f32>()).clamp(b.lo[d], b.hi[d])
                })
            })
            .collect();
        let mut states: Vec<_> =
            serves.iter().map(|s| fmrl_core::certify::serve_state(config, s)).collect();
        let mut outcome: Vec<Option<Outcome>> = vec![None; chunk];
        while outcome.iter().any(Option::is_none) {
            let observations: Vec<_> = states.iter().map(|s| s.observation()).collect();
            policy.act_rows(&observations, &mut scratch, &mut logits, &mut actions);
            for (i, state) in states.iter_mut().enumerate() {
                if outcome[i].is_none() {
                    outcome[i] = fmrl_core::pong::advance(config, state, actions[i]).outcome;
                }
            }
        }
        missed.extend(
            serves
                .iter()
                .zip(&outcome)
                .filter(|(_, o)| **o != Some(Outcome::Returned))
                .map(|(s, _)| *s),
        );
    }
    (n, missed)
}

/// Plays `n` serves drawn uniformly from the serve space's box with the certifier's own
/// replay and returns the missed ones.
fn random_testing(config: &PongConfig, subject: &Subject, n: u64, seed: u64) -> Vec<[f32; 4]> {
    let space = ServeSpace::of(config).bounds;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            std::array::from_fn(|d| {
                (space.lo[d] + (space.hi[d] - space.lo[d]) * rng.random::<f32>())
                    .clamp(space.lo[d], space.hi[d])
            })
        })
        .filter(|serve| subject.replay(config, serve) == Outcome::Missed)
        .collect()
}

/// Runs the experiment.
pub fn run(args: CertificationArgs, output: &Output) -> anyhow::Result<()> {
    let config = PongConfig::default();
    let policy = load_policy(&args.policy)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let whole_options = SearchOptions {
        threads,
        time_limit_seconds: Some(args.time_limit as f64),
        ..SearchOptions::default()
    };
    let space = ServeSpace::of(&config).bounds;
    let subject = Subject::policy(policy.clone());
    let checked = Checked::Policy(&policy);
    tracing::info!(seconds = args.time_limit, "the policy over all of the serve space");
    let (whole, whole_cert) =
        run_one(&config, &subject, &checked, policy_id(&policy), &space, &whole_options, output)?;
    tracing::info!("the policy over the bench region, to the end");
    let region_options = SearchOptions { threads, ..SearchOptions::default() };
    let (region, _) = run_one(
        &config,
        &subject,
        &checked,
        policy_id(&policy),
        &bench_region(),
        &region_options,
        output,
    )?;
    // The interval method may need hours where the relational one needs seconds: it gets ten
    // times the relational method's time (at least 10 s, at most the experiment's budget).
    let interval_budget = (10.0 * region.seconds).clamp(10.0, args.time_limit.max(10) as f64);
    tracing::info!(
        seconds = interval_budget,
        "the policy over the bench region by the interval method"
    );
    let (region_interval, _) = run_one(
        &config,
        &subject,
        &checked,
        policy_id(&policy),
        &bench_region(),
        &SearchOptions {
            relational: false,
            time_limit_seconds: Some(interval_budget),
            ..region_options.clone()
        },
        output,
    )?;
    tracing::info!(seconds = args.time_limit, "the oracle over all of the serve space");
    let (oracle, _) = run_one(
        &config,
        &Subject::Oracle,
        &Checked::Oracle,
        SubjectId::Oracle,
        &space,
        &whole_options,
        output,
    )?;
    tracing::info!(serves = args.random_serves, "random testing on uniform serves");
    let random_missed = random_testing(&config, &subject, args.random_serves, args.seed);
    let certified_boxes: Vec<ServeBox> = whole_cert
        .boxes
        .iter()
        .filter(|b| b.status == fmrl_core::certify::search::Status::Certified)
        .map(|b| fmrl_core::certify::cert::narrow(&b.lo, &b.hi))
        .collect();
    let random_missed_in_certified =
        random_missed.iter().filter(|s| certified_boxes.iter().any(|b| b.contains(s))).count()
            as u64;
    tracing::info!(serves = args.random_serves, "serves inside the certified boxes");
    let (inside, inside_missed) =
        inside_certified(&config, &policy, &certified_boxes, args.random_serves, args.seed + 1);

    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create '{}'", args.out_dir.display()))?;
    crate::certmap::write(&whole_cert, &args.out_dir.join("certification-map"))?;
    let report = Report {
        policy: args.policy.clone(),
        policy_sha256: fmrl_core::certify::cert::policy_hash(&policy),
        machine: machine::describe(),
        measured_at: machine::now_utc(),
        threads,
        whole,
        region,
        region_interval,
        oracle,
        inside_certified: inside,
        inside_certified_missed: inside_missed.into_iter().take(20).collect(),
        random_missed_in_certified,
        random_serves: args.random_serves,
        random_misses: random_missed.len() as u64,
        random_missed: random_missed.into_iter().take(20).collect(),
    };
    let command: Vec<String> = std::env::args().skip(1).collect();
    let md = markdown(&report, &format!("fmrl {}", command.join(" ")));
    let path = args.out_dir.join("CERTIFICATION.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write '{}'", path.display()))?;
    if args.json {
        return print_json(&report);
    }
    println!("wrote {}", path.display());
    Ok(())
}

fn table(md: &mut String, runs: &[(&str, &Run)]) {
    let _ = writeln!(md, "| run | boxes | certified | failing | open | certified fraction | failing fraction | open fraction | prover | checker |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (name, r) in runs {
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {:.6e} | {:.3e} | {:.6e} | {:.0} s{} | {:.0} s |",
            r.boxes,
            r.certified,
            r.failing,
            r.open,
            r.certified_fraction,
            r.failing_fraction,
            r.open_fraction,
            r.seconds,
            if r.timed_out { " (budget spent)" } else { "" },
            r.check_seconds
        );
    }
}

fn markdown(r: &Report, command: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Certification: does the policy return every serve?\n");
    let _ = writeln!(md, "Written by `{command}` on {} ({}, {} threads); do not edit by hand. The policy is `{}` (SHA-256 `{}`). The argument for soundness is in `core/src/certify/mod.rs`; every certificate below was re-checked by the independent checker (`fmrl certify check`), whose time is in the last column.\n", r.measured_at, r.machine, r.threads, r.policy.display(), r.policy_sha256);
    table(
        &mut md,
        &[
            ("policy, all of S", &r.whole),
            ("policy, bench region", &r.region),
            ("policy, bench region, interval method", &r.region_interval),
            ("oracle, all of S", &r.oracle),
        ],
    );
    let w = &r.whole;
    let _ = writeln!(md);
    let verdict = if w.open == 0 && w.failing == 0 {
        "The policy returns every serve of S: the certificate covers all of it.".to_string()
    } else if w.open == 0 {
        format!("The policy misses serves in {} boxes of S, covering {:.3e} of its volume; the rest is certified.", w.failing, w.failing_fraction)
    } else {
        format!(
            "Within the budget the prover decided {:.3e} of S ({:.3e} certified, {:.3e} failing); {:.6} of S is still open, and about the serves there this run proves nothing.",
            w.certified_fraction + w.failing_fraction,
            w.certified_fraction,
            w.failing_fraction,
            w.open_fraction
        )
    };
    let _ = writeln!(md, "{verdict}\n");
    let g = &r.region;
    let _ = writeln!(md, "The bench region (x0, vx, vy, p0 from {:?} to {:?}, {:.3e} of S) was run to the end: {} of {} boxes certified ({:.6} of its volume), {} failing, {} open, in {:.1} s.\n", g.region[0], g.region[1], region_share(g), g.certified, g.boxes, g.certified_fraction, g.failing, g.open, g.seconds);
    let gi = &r.region_interval;
    let passes = format!("{} bound passes against {}", gi.bound_passes, g.bound_passes);
    if gi.timed_out {
        let _ = writeln!(md, "The same region by the interval method (absolute paddle positions, interval network bounds), stopped after {:.1} s ({:.0} times the relational method's time): {} boxes, {:.6} of the volume certified, {:.6} open ({passes}).\n", gi.seconds, gi.seconds / g.seconds.max(1e-9), gi.boxes, gi.certified_fraction, gi.open_fraction);
    } else {
        let _ = writeln!(md, "The same region by the interval method (absolute paddle positions, interval network bounds): {} boxes, {:.6} certified, in {:.1} s, {:.0} times the relational method's time and {:.0} times its bound passes ({passes}).\n", gi.boxes, gi.certified_fraction, gi.seconds, gi.seconds / g.seconds.max(1e-9), gi.bound_passes as f64 / (g.bound_passes as f64).max(1.0));
    }
    if r.inside_certified > 0 {
        let _ = writeln!(md, "{} serves drawn uniformly by volume inside the certified boxes of the run over S were played with the policy's batched forward pass: {} missed{}.\n", r.inside_certified, r.inside_certified_missed.len(), if r.inside_certified_missed.is_empty() { ", as the certificate says" } else { ": the certificate is WRONG about them" });
    }
    let o = &r.oracle;
    let oracle = if o.open == 0 && o.failing == 0 {
        "The oracle is certified on all of S: a perfect f32 controller exists in this game."
            .to_string()
    } else {
        format!("The oracle's run decided {:.3e} of S within the budget ({} failing boxes); it is not yet certified on all of S.", o.certified_fraction + o.failing_fraction, o.failing)
    };
    let _ = writeln!(md, "{oracle}\n");
    let _ = writeln!(md, "## Failing serves\n");
    if w.failing_serves.is_empty() {
        let _ = writeln!(md, "The run over S found no failing box.\n");
    } else {
        let _ = writeln!(md, "| x0 | vx | vy | p0 |\n|---:|---:|---:|---:|");
        for s in w.failing_serves.iter().take(20) {
            let _ = writeln!(md, "| {} | {} | {} | {} |", s[0], s[1], s[2], s[3]);
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "## Against random testing\n");
    let rate = r.random_misses as f64 / r.random_serves as f64;
    let _ = writeln!(md, "Random testing played {} serves drawn uniformly from S and saw {} misses ({:.2e} per serve); {} of them lie in a certified box.", r.random_serves, r.random_misses, rate, r.random_missed_in_certified);
    if w.failing_fraction > 0.0 {
        let _ = writeln!(md, " The failing boxes found so far cover {:.3e} of S: uniform testing needs about {:.0} serves on average to land one serve in them.", w.failing_fraction, 1.0 / w.failing_fraction);
    }
    let _ = writeln!(md, "\nThe pointwise check (docs/VERIFICATION.md) perturbs states of D; the certificate instead covers every serve of each certified box, in the f32 arithmetic of the program that runs.\n");
    if !r.random_missed.is_empty() {
        let _ =
            writeln!(md, "| missed by random testing: x0 | vx | vy | p0 |\n|---:|---:|---:|---:|");
        for s in &r.random_missed {
            let _ = writeln!(md, "| {} | {} | {} | {} |", s[0], s[1], s[2], s[3]);
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "![map of the serve space](certification-map.png)\n");
    let _ = writeln!(md, "The map (`certification-map.svg`, `.png`) shows the run over S: per vy quarter, each x0-vx cell in the colour of the worst box over it (red failing, grey open, green certified), every failing serve circled.");
    md
}

fn region_share(run: &Run) -> f64 {
    let b = ServeBox { lo: run.region[0], hi: run.region[1] };
    b.volume() / ServeSpace::of(&PongConfig::default()).volume()
}
