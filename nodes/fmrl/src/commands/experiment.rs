//! `fmrl experiment sample-efficiency`: REINFORCE against DAgger with the diagnosis expert,
//! and the PPO and DQN baselines when docs/baselines.json holds them; writes the table
//! (markdown and JSON) and the learning-curve plot.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::experiment::{
    self, CurvePoint, Progress, SampleEfficiencyConfig, SampleEfficiencyResult,
};
use fmrl_core::pong::PongConfig;
use plotters::style::RGBColor;

use super::baselines::Baselines;
use super::{positive_u64, positive_usize, print_json};
use crate::logging::Output;
use crate::machine;
use crate::plot::{LogLogChart, Series};

/// Experiments.
#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// REINFORCE at growing budgets against DAgger from a poor REINFORCE policy.
    SampleEfficiency(SampleEfficiencyArgs),
    /// Verification of the DAgger policy on D, timing with and without tightening, random
    /// testing for comparison, and Algorithm 3 (writes docs/VERIFICATION.md and figures).
    Verification(super::verification::VerificationArgs),
    /// The closed-loop certificate of the DAgger policy and of the oracle, re-checked, against
    /// random testing (writes docs/CERTIFICATION.md and the map).
    Certification(super::certification::CertificationArgs),
    /// PPO and DQN from stable-baselines3 on the same held-out serves, and their certificates
    /// (writes docs/baselines.json, which sample-efficiency puts into docs/RESULTS.md).
    Baselines(super::baselines::BaselinesArgs),
}

impl ExperimentCommand {
    /// Whether the command prints JSON.
    pub fn json(&self) -> bool {
        match self {
            ExperimentCommand::SampleEfficiency(a) => a.json,
            ExperimentCommand::Verification(a) => a.json,
            ExperimentCommand::Certification(a) => a.json,
            ExperimentCommand::Baselines(a) => a.json,
        }
    }
}

/// Arguments of `fmrl experiment sample-efficiency`.
#[derive(Args)]
pub struct SampleEfficiencyArgs {
    /// Training seed of both methods.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// REINFORCE budgets in environment steps, ascending (e.g. 1e5,1e6,1e7,1e8).
    #[arg(long, value_delimiter = ',', value_parser = parse_count)]
    pub budgets: Option<Vec<u64>>,
    /// REINFORCE budget whose policy DAgger starts from (one of the budgets).
    #[arg(long, value_parser = parse_count)]
    pub dagger_init_steps: Option<u64>,
    /// Largest number of DAgger expert labels.
    #[arg(long, value_parser = positive_usize)]
    pub max_labels: Option<usize>,
    /// Held-out serves per evaluation.
    #[arg(long, default_value_t = 10_000, value_parser = positive_u64)]
    pub held_out_serves: u64,
    /// Directory for RESULTS.md, sample-efficiency.json and learning-curve.{svg,png}.
    #[arg(long, default_value = "docs")]
    pub out_dir: PathBuf,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Parses counts such as `100000`, `1e5` or `3e6`.
pub fn parse_count(text: &str) -> Result<u64, String> {
    let value: f64 = text.trim().parse().map_err(|_| format!("'{text}' is not a number"))?;
    if !(value.is_finite() && value >= 1.0 && value.fract() == 0.0 && value <= 1e15) {
        return Err(format!("'{text}' is not a whole number between 1 and 1e15"));
    }
    Ok(value as u64)
}

/// Runs an experiment.
pub fn run(command: ExperimentCommand, output: &Output) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::SampleEfficiency(args) => run_sample_efficiency(args, output),
        ExperimentCommand::Verification(args) => super::verification::run(args, output),
        ExperimentCommand::Certification(args) => super::certification::run(args, output),
        ExperimentCommand::Baselines(args) => super::baselines::run(args),
    }
}

fn run_sample_efficiency(args: SampleEfficiencyArgs, output: &Output) -> anyhow::Result<()> {
    let defaults = SampleEfficiencyConfig::default();
    let mut config = SampleEfficiencyConfig {
        seed: args.seed,
        reinforce_budgets: args.budgets.clone().unwrap_or(defaults.reinforce_budgets.clone()),
        dagger_init_steps: args.dagger_init_steps.unwrap_or(defaults.dagger_init_steps),
        held_out_serves: args.held_out_serves,
        ..defaults
    };
    if let Some(max) = args.max_labels {
        config.dagger.max_labels = max;
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create output directory '{}'", args.out_dir.display()))?;
    // A malformed baselines file is refused before the hours of training, not after.
    let baselines = baselines_beside(&args.out_dir.join("sample-efficiency.json"))?;
    let largest = *config.reinforce_budgets.last().unwrap_or(&1);
    let bar = output.bar(largest, "REINFORCE steps");
    let result =
        experiment::sample_efficiency(&PongConfig::default(), &config, &mut |p| match p {
            Progress::Reinforce(point) => {
                bar.set_position(point.simulator_steps.min(largest));
                tracing::info!(
                    env_steps = point.simulator_steps,
                    held_out_miss_rate = point.miss_rate,
                    "REINFORCE budget"
                );
            }
            Progress::Dagger(point) => {
                bar.set_message(format!("DAgger |D| {} misses {}", point.labels, point.misses));
                tracing::info!(
                    labels = point.labels,
                    simulator_steps = point.simulator_steps,
                    held_out_miss_rate = point.miss_rate,
                    "DAgger iteration"
                );
            }
        })?;
    bar.finish_and_clear();
    let command = reproduce_command(&args);
    write_outputs(&result, baselines.as_ref(), &args.out_dir, &command)?;
    if args.json {
        return print_json(&result);
    }
    print!("{}", table(&result, baselines.as_ref()));
    println!(
        "wrote {}/RESULTS.md, sample-efficiency.json, learning-curve.svg and .png",
        args.out_dir.display()
    );
    Ok(())
}

fn reproduce_command(args: &SampleEfficiencyArgs) -> String {
    let mut cmd = format!("fmrl experiment sample-efficiency --seed {}", args.seed);
    if let Some(b) = &args.budgets {
        let list: Vec<String> = b.iter().map(u64::to_string).collect();
        let _ = write!(cmd, " --budgets {}", list.join(","));
    }
    if let Some(s) = args.dagger_init_steps {
        let _ = write!(cmd, " --dagger-init-steps {s}");
    }
    if let Some(m) = args.max_labels {
        let _ = write!(cmd, " --max-labels {m}");
    }
    if args.held_out_serves != 10_000 {
        let _ = write!(cmd, " --held-out-serves {}", args.held_out_serves);
    }
    let _ = write!(cmd, " --out-dir {}", args.out_dir.display());
    cmd
}

/// The PPO and DQN results (`baselines.json`, from `fmrl experiment baselines`) in the
/// directory of `file`, if there are any.
pub fn baselines_beside(file: &Path) -> anyhow::Result<Option<Baselines>> {
    let path = file.with_file_name("baselines.json");
    if path.exists() {
        Baselines::load(&path).map(Some)
    } else {
        Ok(None)
    }
}

/// Writes RESULTS.md, the JSON and the plot into `dir`, with the baselines when given.
pub fn write_outputs(
    result: &SampleEfficiencyResult,
    baselines: Option<&Baselines>,
    dir: &Path,
    command: &str,
) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(result).context("cannot encode the result")?;
    let json_path = dir.join("sample-efficiency.json");
    std::fs::write(&json_path, json)
        .with_context(|| format!("cannot write '{}'", json_path.display()))?;
    learning_curve(
        result,
        baselines,
        &dir.join("learning-curve.svg"),
        &dir.join("learning-curve.png"),
    )?;
    let md_path = dir.join("RESULTS.md");
    std::fs::write(&md_path, results_markdown(result, baselines, command))
        .with_context(|| format!("cannot write '{}'", md_path.display()))?;
    Ok(())
}

/// Draws held-out miss rate against samples for every method.
pub fn learning_curve(
    result: &SampleEfficiencyResult,
    baselines: Option<&Baselines>,
    svg: &Path,
    png: &Path,
) -> anyhow::Result<()> {
    let pct = |p: &CurvePoint| 100.0 * p.miss_rate;
    let mut series = vec![
        Series {
            name: "REINFORCE (x = environment steps)".into(),
            points: result.reinforce.iter().map(|p| (p.simulator_steps as f64, pct(p))).collect(),
            color: RGBColor(200, 60, 40),
        },
        Series {
            name: "DAgger + diagnosis (x = expert labels)".into(),
            points: dagger_points(result).map(|p| (p.labels as f64, pct(p))).collect(),
            color: RGBColor(40, 90, 200),
        },
        Series {
            name: "DAgger + diagnosis (x = all simulator steps, warm-up included)".into(),
            points: dagger_points(result).map(|p| (p.simulator_steps as f64, pct(p))).collect(),
            color: RGBColor(40, 160, 90),
        },
    ];
    let colours = [RGBColor(150, 60, 170), RGBColor(230, 140, 20)];
    for (run, color) in baselines.iter().flat_map(|b| &b.runs).zip(colours.into_iter().cycle()) {
        series.push(Series {
            name: format!("{} (stable-baselines3; x = environment steps)", run.algorithm),
            points: run.curve.iter().map(|p| (p.env_steps as f64, 100.0 * p.miss_rate)).collect(),
            color,
        });
    }
    let serves = result.config.held_out_serves;
    let title = format!("Held-out miss rate against samples ({serves} serves)");
    // Zero misses are drawn at half a miss, the bottom line of the log axis.
    let floor = 100.0 * 0.5 / serves as f64;
    let y_label = format!("held-out miss rate, % (0 misses drawn at {floor:.3}%)");
    LogLogChart {
        title: &title,
        x_label: "samples (log scale)",
        y_label: &y_label,
        series: &series,
        y_floor: floor,
    }
    .write(svg, png)
}

/// DAgger's curve: each iteration, then the returned policy charged with the whole run.
fn dagger_points(r: &SampleEfficiencyResult) -> impl Iterator<Item = &CurvePoint> {
    r.dagger.iter().chain(std::iter::once(&r.dagger_returned))
}

/// A count in short scientific notation (`3.00e6`), exact below 10,000.
pub fn sci(x: u64) -> String {
    if x < 10_000 {
        return x.to_string();
    }
    let e = (x as f64).log10().floor() as i32;
    let m = x as f64 / 10f64.powi(e);
    format!("{m:.2}e{e}")
}

fn table(r: &SampleEfficiencyResult, baselines: Option<&Baselines>) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "| method | expert labels | training samples | all simulator steps | held-out misses | miss rate |");
    let _ = writeln!(t, "|---|---:|---:|---:|---:|---:|");
    for p in &r.reinforce {
        let _ = writeln!(
            t,
            "| REINFORCE | 0 | {} | {} | {} | {:.2}% |",
            sci(p.training_samples),
            sci(p.simulator_steps),
            p.misses,
            100.0 * p.miss_rate
        );
    }
    let init = &r.dagger_init;
    let last = &r.dagger_returned;
    let _ = writeln!(
        t,
        "| DAgger + diagnosis, from REINFORCE at {} steps ({:.2}% misses); {} | {} | {} | {} | {} | {:.2}% |",
        sci(init.simulator_steps), 100.0 * init.miss_rate, returned(r), last.labels, sci(last.training_samples), sci(last.simulator_steps), last.misses, 100.0 * last.miss_rate
    );
    if let Some(b) = baselines {
        t.push_str(&super::baselines::table_rows(b));
    }
    t
}

/// Which policy DAgger's figures describe.
fn returned(r: &SampleEfficiencyResult) -> String {
    let n = r.dagger.len();
    match r.dagger_returned_iteration {
        0 => "the returned policy is the starting one (no retraining validated better)".into(),
        i if i == n => format!("the returned policy is iteration {i}'s, the last"),
        i => format!("the returned policy is iteration {i}'s of {n}, the best on validation"),
    }
}

/// How REINFORCE's held-out miss rate moved over its last two budgets, in words.
fn reinforce_trend(curve: &[CurvePoint]) -> String {
    match curve {
        [.., a, b] => {
            let (x, y) = (100.0 * a.miss_rate, 100.0 * b.miss_rate);
            let how = if b.misses == 0 {
                "down to none"
            } else if b.miss_rate <= 0.5 * a.miss_rate {
                "still falling fast"
            } else if b.miss_rate < 0.9 * a.miss_rate {
                "still falling"
            } else if b.miss_rate <= 1.1 * a.miss_rate {
                "about level"
            } else {
                "rising"
            };
            format!("from {x:.2}% at {} steps to {y:.2}%, {how}", sci(a.simulator_steps))
        }
        _ => "a single budget was measured".into(),
    }
}

fn results_markdown(
    r: &SampleEfficiencyResult,
    baselines: Option<&Baselines>,
    command: &str,
) -> String {
    let mut md = String::new();
    let held = r.config.held_out_serves;
    let _ = writeln!(
        md,
        "# Results: sample efficiency of DAgger with the diagnosis expert against REINFORCE\n"
    );
    let _ = writeln!(
        md,
        "Generated by `{command}` on {} ({}); do not edit by hand.",
        machine::now_utc(),
        machine::describe()
    );
    let _ = writeln!(md, "Training seed {}; every miss rate is on the same {held} held-out serves (evaluation stream seed {}), which no training or validation step saw. REINFORCE took {:.0} s, DAgger {:.0} s.\n", r.config.seed, r.held_out_seed, r.reinforce_seconds, r.dagger_seconds);
    let _ = writeln!(md, "![learning curve](learning-curve.svg)\n");
    md.push_str(&table(r, baselines));
    md.push('\n');
    let _ = writeln!(md, "Training samples are the state-action pairs a learner trains on: environment steps for REINFORCE, expert labels for DAgger. All simulator steps count every tick either method simulated; for DAgger that is the REINFORCE warm-up that made its starting policy, the rollouts that found failures, every tick of the diagnosis search and the validation serves.\n");
    if let Some(best_r) = r.reinforce.last() {
        let last_d = &r.dagger_returned;
        let _ = writeln!(md, "## What the numbers say\n");
        let d = &r.dagger_totals;
        let _ = writeln!(md, "- DAgger stopped with `{}` after {} iterations: {} labels from {} diagnosed failures ({} unavoidable), {} Z3 checks of the program's actuator rule (with the default box each comes down to comparing the paddle with the ends of its range); {}, and it misses {} held-out serves ({:.2}%).", r.dagger_stop, r.dagger.len(), last_d.labels, d.failures, d.unavoidable, d.smt_checks, returned(r), last_d.misses, 100.0 * last_d.miss_rate);
        let _ = writeln!(
            md,
            "- REINFORCE after {} environment steps misses {:.2}% of the held-out serves; {}.",
            sci(best_r.simulator_steps),
            100.0 * best_r.miss_rate,
            reinforce_trend(&r.reinforce)
        );
        match r.reinforce.iter().find(|p| p.miss_rate <= last_d.miss_rate) {
            Some(p) => {
                let _ = writeln!(md, "- REINFORCE first matched DAgger's held-out miss rate at {} environment steps.", sci(p.simulator_steps));
            }
            None => {
                let _ = writeln!(md, "- REINFORCE never matched DAgger's held-out miss rate within {} environment steps.", sci(best_r.simulator_steps));
            }
        }
        let by_labels = best_r.training_samples as f64 / last_d.labels.max(1) as f64;
        let by_steps = best_r.simulator_steps as f64 / last_d.simulator_steps.max(1) as f64;
        let _ = writeln!(md, "- Samples, counted as the paper does (REINFORCE's state-action pairs against DAgger's expert labels): {:.3e} / {} = {by_labels:.3e}, about 10^{:.1} (the paper: 5·10^8 / 5·10^3 = 10^5).", best_r.training_samples as f64, last_d.labels, by_labels.log10());
        let _ = writeln!(md, "- Counted as all simulator steps (the fair count): {:.3e} / {:.3e} = {by_steps:.2}; {}.", best_r.simulator_steps as f64, last_d.simulator_steps as f64, if by_steps >= 1.0 { "DAgger still used fewer steps than this REINFORCE budget" } else { "by this count DAgger used more simulator steps than REINFORCE" });
        let parts = [
            ("the REINFORCE warm-up", r.dagger_init.simulator_steps),
            ("failure-finding rollouts", d.rollout_steps),
            ("diagnosis", d.diagnosis_steps),
            ("validation", d.validation_steps),
        ];
        let largest = parts.iter().max_by_key(|(_, n)| *n).map_or("", |(name, _)| name);
        let _ = writeln!(md, "- Of DAgger's {} simulator steps, {} were the REINFORCE warm-up, {} failure-finding rollouts, {} diagnosis and {} validation; the largest part is {largest}.", sci(last_d.simulator_steps), sci(parts[0].1), sci(parts[1].1), sci(parts[2].1), sci(parts[3].1));
        let _ = writeln!(md, "\nReading this against the paper: its policy gradient learnt Pong from pixels and stayed poor after 5·10^8 samples. fmrl's learners see the five-number state (ball position and velocity, paddle position), which makes policy gradient far easier: here REINFORCE reaches {:.2}% misses at {} steps, while the diagnosis expert's {} labels bring DAgger to {:.2}%.", 100.0 * best_r.miss_rate, sci(best_r.simulator_steps), last_d.labels, 100.0 * last_d.miss_rate);
    }
    if let Some(b) = baselines {
        let d = &r.dagger_returned;
        md.push('\n');
        md.push_str(&super::baselines::section(
            b,
            &r.reinforce,
            d.labels,
            d.simulator_steps,
            d.misses,
        ));
    }
    let seconds = r.reinforce_seconds + r.dagger_seconds;
    let duration = if seconds < 120.0 {
        format!("{seconds:.0} s")
    } else {
        format!("{:.0} minutes", seconds / 60.0)
    };
    let _ = writeln!(md, "\nReproduce with `{command}` (about {duration} on this machine). The raw figures are in `sample-efficiency.json`.");
    md
}
