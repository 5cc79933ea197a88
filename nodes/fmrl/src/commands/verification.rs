//! `fmrl experiment verification`: the paper's verification experiment end to end. Trains the
//! DAgger policy (REINFORCE warm-up, then DAgger), verifies every pair of its D, times Z3 with
//! and without bound tightening on a sample, compares with random testing, runs Algorithm 3,
//! and writes docs/VERIFICATION.md, the figures and the artefacts (policies, D, verdicts).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use fmrl_core::controllers::PolicyController;
use fmrl_core::dagger::{self, DaggerConfig};
use fmrl_core::dataset::Dataset;
use fmrl_core::eval::{evaluate, held_out};
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::{self, ReinforceConfig};
use fmrl_core::seeds::{Purpose, SeedStream};
use fmrl_core::verify::repair::{repair, RepairConfig, RepairRule, RoundReport};
use fmrl_core::verify::{verify_dataset, QueryResult, VerifyConfig, VerifySummary};
use serde::Serialize;

use super::plot::robustness_figures;
use super::verify::{timing, RepairResults, Timing};
use super::{positive_u64, positive_usize, print_json, save_dataset, save_policy};
use crate::logging::Output;
use crate::machine;

/// Arguments of `fmrl experiment verification`.
#[derive(Args)]
pub struct VerificationArgs {
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// REINFORCE warm-up steps before DAgger.
    #[arg(long, default_value_t = 3_000_000, value_parser = positive_u64)]
    pub warm_up_steps: u64,
    /// Box radius.
    #[arg(long, default_value_t = VerifyConfig::default().eta)]
    pub eta: f32,
    /// Queries in the timing sample (with and without bound tightening).
    #[arg(long, default_value_t = 40, value_parser = positive_usize)]
    pub timing_sample: usize,
    /// Z3 time limit per query in the timing sample, milliseconds.
    #[arg(long, default_value_t = 5_000)]
    pub sample_timeout_ms: u32,
    /// Serves of random testing to compare verification with.
    #[arg(long, default_value_t = 100_000, value_parser = positive_u64)]
    pub random_test_serves: u64,
    /// Repair rounds at most.
    #[arg(long, default_value_t = RepairConfig::default().rounds, value_parser = positive_usize)]
    pub rounds: usize,
    /// Output directory (VERIFICATION.md, figures, verification/ artefacts).
    #[arg(long, default_value = "docs")]
    pub out_dir: PathBuf,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One configuration's verdicts and times on the timing sample.
#[derive(Serialize)]
pub struct Sampled {
    /// Which configuration.
    pub config: &'static str,
    /// Verdict counts.
    pub summary: VerifySummary,
    /// Time per query.
    pub timing: Timing,
}

/// Verifies `n` evenly spaced pairs of `dataset` with Z3 with and without bound tightening (no
/// attack), each query limited to `timeout_ms`.
pub fn timing_sample(
    pong: &PongConfig,
    policy: &fmrl_core::policy::Policy,
    dataset: &Dataset,
    config: &VerifyConfig,
    n: usize,
    timeout_ms: u32,
) -> anyhow::Result<Vec<Sampled>> {
    let step = (dataset.len() / n.max(1)).max(1);
    let mut sample = Dataset::new();
    let picked: Vec<_> = dataset.labels().iter().step_by(step).take(n).cloned().collect();
    for label in &picked {
        sample.aggregate(std::slice::from_ref(label), usize::MAX);
    }
    let mut sampled = Vec::new();
    for (name, use_bounds) in [
        ("bounds + Z3 (tightened encoding)", true),
        ("plain Z3 (the paper's encoding as written)", false),
    ] {
        tracing::info!(config = name, queries = sample.len(), "timing sample");
        let c = VerifyConfig { use_bounds, use_attack: false, timeout_ms, ..config.clone() };
        let results = verify_dataset(pong, policy, &sample, &c, &|_| {})?;
        sampled.push(Sampled {
            config: name,
            summary: VerifySummary::of(&results),
            timing: timing(&results),
        });
    }
    Ok(sampled)
}

#[derive(Serialize)]
struct VerificationReport {
    seed: u64,
    eta: f32,
    labels: usize,
    full: VerifySummary,
    full_timing: Timing,
    full_wall_seconds: f64,
    sample: Vec<Sampled>,
    random_test_serves: u64,
    random_test_misses: u64,
    held_out_misses_before: u64,
    /// Algorithm 3 as the paper writes it, and fmrl's fix with its anchor variants; the
    /// default rule's run is the first anchored one.
    repairs: Vec<RepairRun>,
    /// Why DAgger stopped, and the serves of the rollout that found no failure if that did.
    dagger_stop: String,
    dagger_clean_serves: Option<u64>,
    /// Hidden ReLUs of the policy.
    relus: usize,
}

/// One run of Algorithm 3 from the DAgger policy and D.
#[derive(Serialize)]
struct RepairRun {
    /// What differs.
    name: String,
    config: RepairConfig,
    rounds: Vec<RoundReport>,
    /// Verdicts on the queries the run ended with.
    after: VerifySummary,
    /// |D| at the end.
    labels_after: usize,
    /// The returned policy verified on the original D.
    after_on_original: VerifySummary,
    held_out_misses: u64,
    seconds: f64,
}

/// Serves of distillation in the variant that tries it.
const DISTILL_SERVES: u64 = 200;

/// The variants of Algorithm 3 the experiment compares: the paper's rule, the default fix, and
/// the fix with distillation and with DAgger's fit instead of the anchor's.
fn repair_variants(base: &RepairConfig) -> Vec<(String, RepairConfig)> {
    let anchored = RepairConfig { rule: RepairRule::Anchored, ..base.clone() };
    let mut distilled = anchored.clone();
    distilled.anchor.distill_serves = DISTILL_SERVES;
    let mut dagger_fit = anchored.clone();
    dagger_fit.anchor.fit = base.fit.clone();
    vec![
        ("as the paper writes it".into(), RepairConfig { rule: RepairRule::Paper, ..base.clone() }),
        ("fixed (the default)".into(), anchored),
        (format!("fixed, with distillation on {DISTILL_SERVES} serves"), distilled),
        ("fixed, with DAgger's fit".into(), dagger_fit),
    ]
}

/// Runs the experiment.
pub fn run(args: VerificationArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let dir = args.out_dir.join("verification");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create '{}'", dir.display()))?;
    tracing::info!(steps = args.warm_up_steps, "REINFORCE warm-up");
    let warm_up = ReinforceConfig {
        env_steps: args.warm_up_steps,
        seed: args.seed,
        ..ReinforceConfig::default()
    };
    let (poor, _) = reinforce::train(&pong, &warm_up, None, &mut |_, _| {})?;
    tracing::info!("DAgger");
    let dagger_config = DaggerConfig { seed: args.seed, ..DaggerConfig::default() };
    let trained = dagger::train(&pong, &dagger_config, poor, &mut |_, _| {})?;
    let (dagger_stop, dagger_clean_serves) =
        (format!("{:?}", trained.stop), trained.clean_rollout.map(|c| c.serves));
    let (policy, dataset) = (trained.policy, trained.dataset);
    let relus = policy.net.hidden_units();
    save_policy(&policy, &dir.join("dagger.fmrlpol"))?;
    save_dataset(&dataset, &dir.join("dataset.jsonl"))?;

    let config = VerifyConfig { eta: args.eta, ..VerifyConfig::default() };
    tracing::info!(queries = dataset.len(), "verifying every pair of D");
    let bar = output.bar(dataset.len() as u64, "queries");
    let started = std::time::Instant::now();
    let full = verify_dataset(&pong, &policy, &dataset, &config, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    let full_wall_seconds = started.elapsed().as_secs_f64();

    let sampled = timing_sample(
        &pong,
        &policy,
        &dataset,
        &config,
        args.timing_sample,
        args.sample_timeout_ms,
    )?;

    // Random testing of the same policy on fresh serves.
    let random_stream = SeedStream::new(args.seed ^ 0x5eed, Purpose::Evaluation);
    let random = evaluate(
        &pong,
        &mut PolicyController::new(&policy),
        random_stream,
        args.random_test_serves,
    )?;
    let before_eval = held_out(&pong, &policy, 10_000)?;

    let base = RepairConfig {
        rounds: args.rounds,
        verify: config.clone(),
        seed: args.seed,
        ..RepairConfig::default()
    };
    let mut repairs = Vec::new();
    for (name, repair_config) in repair_variants(&base) {
        tracing::info!(variant = %name, "Algorithm 3");
        let started = std::time::Instant::now();
        let outcome = repair(&pong, policy.clone(), dataset.clone(), &repair_config, &mut |r| {
            tracing::info!(
                round = r.round,
                genuine = r.summary.genuine,
                benign = r.summary.benign,
                rejected = r.rejected,
                "repair round"
            );
        })?;
        let seconds = started.elapsed().as_secs_f64();
        let on_original = verify_dataset(&pong, &outcome.policy, &dataset, &config, &|_| {})?;
        if repair_config == base {
            save_policy(&outcome.policy, &dir.join("repaired.fmrlpol"))?;
            let results =
                RepairResults { eta: args.eta, before: full.clone(), after: on_original.clone() };
            std::fs::write(dir.join("verdicts.json"), serde_json::to_string(&results)?)?;
            robustness_figures(&results, &args.out_dir.join("robustness"))?;
        }
        repairs.push(RepairRun {
            name,
            config: repair_config,
            rounds: outcome.rounds,
            after: VerifySummary::of(&outcome.after),
            labels_after: outcome.dataset.len(),
            after_on_original: VerifySummary::of(&on_original),
            held_out_misses: held_out(&pong, &outcome.policy, 10_000)?.misses,
            seconds,
        });
    }

    let report = VerificationReport {
        seed: args.seed,
        eta: args.eta,
        labels: dataset.len(),
        full: VerifySummary::of(&full),
        full_timing: timing(&full),
        full_wall_seconds,
        sample: sampled,
        random_test_serves: random.serves,
        random_test_misses: random.misses,
        held_out_misses_before: before_eval.misses,
        repairs,
        dagger_stop,
        dagger_clean_serves,
        relus,
    };
    let command = format!(
        "fmrl experiment verification --seed {} --warm-up-steps {} --eta {} --timing-sample {} --sample-timeout-ms {} --random-test-serves {} --rounds {} --out-dir {}",
        args.seed, args.warm_up_steps, args.eta, args.timing_sample, args.sample_timeout_ms, args.random_test_serves, args.rounds, args.out_dir.display()
    );
    std::fs::write(args.out_dir.join("VERIFICATION.md"), markdown(&report, &full, &command))?;
    std::fs::write(dir.join("report.json"), serde_json::to_string_pretty(&report)?)?;
    if args.json {
        return print_json(&report);
    }
    println!(
        "wrote {}/VERIFICATION.md, robustness-{{before,after}}.{{svg,png}} and verification/",
        args.out_dir.display()
    );
    Ok(())
}

fn row(name: &str, s: &VerifySummary) -> String {
    format!(
        "| {name} | {} | {} | {} | {} | {} | {} | {} |\n",
        s.queries,
        s.robust_by_bounds,
        s.robust_by_smt,
        s.genuine,
        s.benign,
        s.float_artifacts,
        s.unknown
    )
}

fn markdown(r: &VerificationReport, full: &[QueryResult], command: &str) -> String {
    let mut md = String::new();
    let _ =
        writeln!(md, "# Verification: pointwise robustness of the DAgger policy and Algorithm 3\n");
    let _ = writeln!(md, "Generated by `{command}` on {} ({}); do not edit by hand. Artefacts (policies, D, every verdict) are in `verification/`.\n", machine::now_utc(), machine::describe());
    let _ = writeln!(md, "Each pair (s*, a*) of D is a query: is there a state whose ball position is within eta = {} of s* (L-infinity, clipped to the field) where the policy does not choose a*? Verdicts: robust (proved by CROWN bounds or by Z3), counterexample (found by the f32 attack or in a Z3 model; genuine if the policy then misses the serve, benign if it still returns it, float artifact if only the exact-real network changes its action), unknown (Z3 timed out).\n", r.eta);
    let _ = writeln!(md, "## Every pair of D ({} queries)\n", r.labels);
    let _ = writeln!(md, "| policy | queries | robust (bounds) | robust (Z3) | genuine | benign | float artifacts | unknown |\n|---|---:|---:|---:|---:|---:|---:|---:|");
    md.push_str(&row("DAgger policy", &r.full));
    for run in &r.repairs {
        md.push_str(&row(&format!("after Algorithm 3, {}", run.name), &run.after_on_original));
    }
    let t = &r.full_timing;
    let _ = writeln!(md, "\nFull verifier (bounds, then attack, then tightened Z3): {:.1} s wall for all queries; per query median {:.3} ms, p95 {:.3} ms, max {:.1} ms.\n", r.full_wall_seconds, 1e3 * t.median_seconds, 1e3 * t.p95_seconds, 1e3 * t.max_seconds);
    let _ = writeln!(
        md,
        "## Z3 with and without bound tightening ({} evenly spaced pairs, no attack)\n",
        r.sample.first().map_or(0, |s| s.summary.queries)
    );
    let _ = writeln!(md, "| encoding | robust | counterexamples | unknown | median | p95 |\n|---|---:|---:|---:|---:|---:|");
    for s in &r.sample {
        let c = &s.summary;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.3} ms | {:.3} ms |",
            s.config,
            c.robust_by_bounds + c.robust_by_smt,
            c.genuine + c.benign + c.float_artifacts,
            c.unknown,
            1e3 * s.timing.median_seconds,
            1e3 * s.timing.p95_seconds
        );
    }
    let _ = writeln!(md, "\nIn the full verifier, {} of the {} queries never reached Z3: the CROWN bounds proved them outright. In the tightened encoding the bounds also fix the ReLUs whose sign cannot change; the plain encoding leaves all {} ReLUs as disjunctions.\n", r.full.robust_by_bounds, r.full.queries, r.relus);
    let _ = writeln!(md, "## Verification against random testing\n");
    let stopped = match r.dagger_clean_serves {
        Some(n) => format!("DAgger itself stopped after {n} fresh serves without one"),
        None => format!(
            "DAgger itself stopped with `{}`, not on a serve quota without a miss",
            r.dagger_stop
        ),
    };
    let _ = writeln!(md, "Random testing played the DAgger policy on {} fresh serves and saw {} {} ({stopped}). Verification of D's neighbourhoods found {} genuine counterexamples: perturbed states, {} field units from states the expert labelled, from which the policy misses.\n", r.random_test_serves, r.random_test_misses, if r.random_test_misses == 1 { "miss" } else { "misses" }, r.full.genuine, r.eta);
    let _ = writeln!(md, "A robust verdict is a proof about the network in exact real arithmetic (Z3's reals, bounds without rounding), not about the `f32` forward pass that runs: near a decision boundary the program may choose otherwise. Every counterexample, by contrast, is re-evaluated in `f32` and re-simulated before it is called genuine. The closed-loop certificate (CERTIFICATION.md) is sound for the `f32` program.\n");
    let genuine: Vec<&QueryResult> = full
        .iter()
        .filter(|q| {
            matches!(
                q.verdict,
                fmrl_core::verify::Verdict::Counterexample {
                    class: fmrl_core::verify::CounterexampleClass::Genuine,
                    ..
                }
            )
        })
        .collect();
    if !genuine.is_empty() {
        let _ = writeln!(md, "| pair | expert ball (x, y) | counterexample ball (x, y) | paddle x | action there |\n|---:|---|---|---:|---|");
        for q in genuine.iter().take(20) {
            if let fmrl_core::verify::Verdict::Counterexample { state, action, .. } = &q.verdict {
                let _ = writeln!(
                    md,
                    "| {} | ({:.4}, {:.4}) | ({:.4}, {:.4}) | {:.3} | {:?} instead of {:?} |",
                    q.index,
                    q.state.ball_x,
                    q.state.ball_y,
                    state.ball_x,
                    state.ball_y,
                    state.paddle_x,
                    action,
                    q.action
                );
            }
        }
        md.push('\n');
    }
    algorithm_3(&mut md, r);
    let _ =
        writeln!(md, "![Figure 1](robustness-before.svg)\n\n![Figure 2](robustness-after.svg)\n");
    let _ = writeln!(md, "Each pair of circles is an expert ball position (ring) and its counterexample (dot), as in the paper's figures 1 and 2.");
    md
}

/// The Algorithm 3 section: the variants side by side, then the rounds of each.
fn algorithm_3(md: &mut String, r: &VerificationReport) {
    let _ = writeln!(md, "## Algorithm 3, as written and fixed\n");
    let anchor = RepairConfig::default().anchor;
    let fit = RepairConfig::default().fit;
    let distill = match anchor.distill_serves {
        0 => String::new(),
        n => format!(", plus the previous policy's own actions on the states of {n} of its serves"),
    };
    let _ = writeln!(md, "As the paper writes it, a benign counterexample removes its pair from D and the policy is fine-tuned on D with DAgger's fit ({} epochs at step size {}). The fix keeps benign pairs as labels (they leave only the query set), labels the counterexample state itself with the first action of its diagnosed correction, refits near the previous policy ({} epochs at step size {}{distill}), and takes a round's policy only if it misses no more of {} validation serves. The variants change one part of the fix each. Every run starts from the DAgger policy and its D ({} labels); the counts are on that original D, and held-out misses are of 10,000 serves.\n", fit.epochs, fit.learning_rate, anchor.fit.epochs, anchor.fit.learning_rate, anchor.validation_serves, r.labels);
    let _ = writeln!(md, "| Algorithm 3 | rounds | refits refused | genuine on the original D | benign | |D| after | held-out misses | seconds |\n|---|---:|---:|---:|---:|---:|---:|---:|");
    let _ = writeln!(
        md,
        "| none (the DAgger policy) | 0 | 0 | {} | {} | {} | {} | |",
        r.full.genuine, r.full.benign, r.labels, r.held_out_misses_before
    );
    for run in &r.repairs {
        let refused = run.rounds.iter().filter(|x| x.rejected).count();
        let _ = writeln!(
            md,
            "| {} | {} | {refused} | {} | {} | {} | {} | {:.1} |",
            run.name,
            run.rounds.len(),
            run.after_on_original.genuine,
            run.after_on_original.benign,
            run.labels_after,
            run.held_out_misses,
            run.seconds
        );
    }
    for run in &r.repairs {
        let _ = writeln!(md, "\n### Rounds: {}\n", run.name);
        let _ = writeln!(md, "| round | genuine | benign | float artifacts | unknown | labels added | labels removed | queries excluded | unavoidable | validation misses (before, after) | refused | |D| after | seconds |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---:|");
        for round in &run.rounds {
            let s = &round.summary;
            let validation =
                round.validation_misses.map_or("".into(), |(a, b)| format!("{a}, {b}"));
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {validation} | {} | {} | {:.1} |",
                round.round,
                s.genuine,
                s.benign,
                s.float_artifacts,
                s.unknown,
                round.labels_added,
                round.labels_removed,
                round.queries_excluded,
                round.unavoidable,
                if round.rejected { "yes" } else { "no" },
                round.labels_total,
                round.seconds
            );
        }
        if run.rounds.is_empty() {
            let _ = writeln!(md, "| (no round: nothing genuine) | | | | | | | | | | | | |");
        }
    }
    md.push('\n');
}
