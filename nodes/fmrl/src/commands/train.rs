//! `fmrl train reinforce`: the policy-gradient baseline.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::dagger::{self, DaggerConfig, DaggerOutcome, RetrainFrom};
use fmrl_core::eval::{held_out, EvalReport};
use fmrl_core::policy::DEFAULT_HIDDEN;
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::{self, ReinforceConfig};
use serde::Serialize;

use super::{load_policy, positive_u64, positive_usize, print_json, save_dataset, save_policy};
use crate::logging::Output;

/// Training methods.
#[derive(Subcommand)]
pub enum TrainCommand {
    /// Policy gradient (REINFORCE) from game outcomes, as in the paper's section 6.
    Reinforce(ReinforceArgs),
    /// DAgger (Algorithm 1) with the diagnosis expert (Algorithm 2), from an initial policy.
    Dagger(DaggerArgs),
}

impl TrainCommand {
    /// Whether the command prints JSON.
    pub fn json(&self) -> bool {
        match self {
            TrainCommand::Reinforce(args) => args.json,
            TrainCommand::Dagger(args) => args.json,
        }
    }
}

/// Arguments of `fmrl train reinforce`.
#[derive(Args)]
pub struct ReinforceArgs {
    /// Environment steps to train for (the sample budget).
    #[arg(long, default_value_t = 20_000_000, value_name = "N", value_parser = positive_u64, allow_negative_numbers = true)]
    pub steps: u64,
    /// Games stepped together.
    #[arg(long, default_value_t = 64, value_name = "N", value_parser = positive_usize, allow_negative_numbers = true)]
    pub envs: usize,
    /// Seed of serves, exploration and initial weights.
    #[arg(long, default_value_t = 0, value_name = "S")]
    pub seed: u64,
    /// Where to write the trained policy.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Continue from this policy instead of fresh weights (e.g. a checkpoint).
    #[arg(long, value_name = "FILE")]
    pub init: Option<PathBuf>,
    /// Hidden layer widths of a fresh policy, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_HIDDEN.to_vec(), value_parser = positive_usize)]
    pub hidden: Vec<usize>,
    /// Adam step size.
    #[arg(long, default_value_t = ReinforceConfig::default().learning_rate)]
    pub lr: f32,
    /// Per-tick discount of the final reward.
    #[arg(long, default_value_t = ReinforceConfig::default().gamma)]
    pub gamma: f32,
    /// Finished serves per gradient step.
    #[arg(long, default_value_t = ReinforceConfig::default().episodes_per_update, value_parser = positive_usize)]
    pub episodes_per_update: usize,
    /// Weight of the entropy bonus that keeps the policy from collapsing onto one action.
    #[arg(long, default_value_t = ReinforceConfig::default().entropy_bonus)]
    pub entropy_bonus: f32,
    /// Write a checkpoint (`<out>.ckpt`, replaced atomically) every N environment steps.
    #[arg(long, default_value_t = 1_000_000, value_name = "N", value_parser = positive_u64)]
    pub checkpoint_every: u64,
    /// Held-out serves to evaluate the final policy on (0: skip).
    #[arg(long, default_value_t = 10_000, value_name = "N")]
    pub eval_serves: u64,
    /// Print one JSON object with the run's figures.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct ReinforceReport {
    out: PathBuf,
    env_steps: u64,
    episodes: u64,
    updates: u64,
    wall_seconds: f64,
    env_steps_per_second: f64,
    last_batch_miss_rate: f64,
    policy_version: u64,
    config: ReinforceConfig,
    held_out: Option<EvalReport>,
}

/// Runs a training subcommand.
pub fn run(command: TrainCommand, output: &Output) -> anyhow::Result<()> {
    match command {
        TrainCommand::Reinforce(args) => run_reinforce(args, output),
        TrainCommand::Dagger(args) => run_dagger(args, output),
    }
}

fn checkpoint_path(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".ckpt");
    out.with_file_name(name)
}

fn run_reinforce(args: ReinforceArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let config = ReinforceConfig {
        env_steps: args.steps,
        envs: args.envs,
        seed: args.seed,
        hidden: args.hidden.clone(),
        learning_rate: args.lr,
        gamma: args.gamma,
        episodes_per_update: args.episodes_per_update,
        entropy_bonus: args.entropy_bonus,
    };
    let init = args.init.as_deref().map(load_policy).transpose()?;
    ensure_writable_dir(&args.out)?;
    let checkpoint = checkpoint_path(&args.out);
    tracing::info!(steps = args.steps, envs = args.envs, seed = args.seed, out = %args.out.display(), "REINFORCE training");
    let bar = output.bar(args.steps, "steps");
    let started = Instant::now();
    let mut next_checkpoint = args.checkpoint_every;
    let mut checkpoint_error = None;
    let (policy, last) = reinforce::train(&pong, &config, init, &mut |stats, policy| {
        bar.set_position(stats.env_steps.min(args.steps));
        bar.set_message(format!("batch miss rate {:.3}", stats.batch_miss_rate));
        tracing::debug!(
            update = stats.update,
            env_steps = stats.env_steps,
            episodes = stats.episodes,
            batch_miss_rate = stats.batch_miss_rate,
            loss = stats.loss,
            "update"
        );
        if stats.env_steps >= next_checkpoint && checkpoint_error.is_none() {
            next_checkpoint += args.checkpoint_every;
            match policy.save(&checkpoint) {
                Ok(()) => tracing::info!(env_steps = stats.env_steps, episodes = stats.episodes,
                    batch_miss_rate = format!("{:.4}", stats.batch_miss_rate), checkpoint = %checkpoint.display(), "checkpoint"),
                Err(e) => checkpoint_error = Some(e),
            }
        }
    })?;
    bar.finish_and_clear();
    if let Some(e) = checkpoint_error {
        return Err(e)
            .with_context(|| format!("cannot write checkpoint '{}'", checkpoint.display()));
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    save_policy(&policy, &args.out)?;
    let _ = std::fs::remove_file(&checkpoint);
    let held_out =
        (args.eval_serves > 0).then(|| held_out(&pong, &policy, args.eval_serves)).transpose()?;
    let report = ReinforceReport {
        out: args.out.clone(),
        env_steps: last.env_steps,
        episodes: last.episodes,
        updates: last.update,
        wall_seconds,
        env_steps_per_second: last.env_steps as f64 / wall_seconds.max(1e-9),
        last_batch_miss_rate: last.batch_miss_rate,
        policy_version: policy.version,
        config,
        held_out,
    };
    if args.json {
        return print_json(&report);
    }
    println!(
        "trained {} steps ({} serves, {} updates) in {:.1} s ({:.0} steps/s)",
        report.env_steps,
        report.episodes,
        report.updates,
        wall_seconds,
        report.env_steps_per_second
    );
    if let Some(h) = &report.held_out {
        println!(
            "held-out miss rate {:.2}% ({} of {} serves, evaluation seed {})",
            100.0 * h.miss_rate,
            h.misses,
            h.serves,
            h.seed
        );
    }
    println!("policy written to {}", args.out.display());
    Ok(())
}

/// Fails early, before training, if the output's directory does not exist.
fn ensure_writable_dir(out: &Path) -> anyhow::Result<()> {
    let dir = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    anyhow::ensure!(dir.is_dir(), "output directory '{}' does not exist", dir.display());
    Ok(())
}

/// Arguments of `fmrl train dagger`.
#[derive(Args)]
pub struct DaggerArgs {
    /// The policy to repair (e.g. a REINFORCE policy).
    #[arg(long, value_name = "FILE")]
    pub init: PathBuf,
    /// Largest number of expert labels in D.
    #[arg(long, default_value_t = DaggerConfig::default().max_labels, value_name = "N", value_parser = positive_usize, allow_negative_numbers = true)]
    pub max_labels: usize,
    /// Seed of the training and validation serves and of shuffling.
    #[arg(long, default_value_t = 0, value_name = "S")]
    pub seed: u64,
    /// Where to write the best policy.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Where to write D.
    #[arg(long, value_name = "FILE")]
    pub dataset_out: Option<PathBuf>,
    /// Iterations at most.
    #[arg(long, default_value_t = DaggerConfig::default().max_iterations, value_parser = positive_usize)]
    pub max_iterations: usize,
    /// Misses to collect and diagnose per iteration.
    #[arg(long, default_value_t = DaggerConfig::default().failures_per_iteration, value_parser = positive_usize)]
    pub failures_per_iteration: usize,
    /// Validation serves that pick the best policy.
    #[arg(long, default_value_t = DaggerConfig::default().validation_serves, value_parser = positive_u64)]
    pub validation_serves: u64,
    /// Passes over D per retraining.
    #[arg(long, default_value_t = DaggerConfig::default().fit.epochs, value_parser = positive_usize)]
    pub epochs: usize,
    /// Retrain from the current policy or from scratch.
    #[arg(long, value_enum, default_value_t = RetrainArg::Current)]
    pub retrain_from: RetrainArg,
    /// Diagnosis threads (default: all cores).
    #[arg(long, value_parser = positive_usize)]
    pub threads: Option<usize>,
    /// Train in a stricter game: a return needs the ball within the paddle's half width less
    /// this margin, in the rollouts, the diagnosis and the validation (the held-out
    /// evaluation plays the game itself).
    #[arg(long, default_value_t = 0.0, value_name = "M")]
    pub catch_margin: f32,
    /// Held-out serves to evaluate the result on (0: skip).
    #[arg(long, default_value_t = 10_000, value_name = "N")]
    pub eval_serves: u64,
    /// Print one JSON object with the run's figures.
    #[arg(long)]
    pub json: bool,
}

/// `--retrain-from` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum RetrainArg {
    /// Fine-tune the current policy.
    Current,
    /// Fresh weights every iteration.
    Scratch,
}

#[derive(Serialize)]
struct DaggerReport<'a> {
    out: &'a Path,
    catch_margin: f32,
    dataset_out: Option<&'a Path>,
    stop: dagger::StopReason,
    totals: dagger::Totals,
    all_simulator_steps: u64,
    wall_seconds: f64,
    initial_validation_misses: u64,
    best_validation_misses: u64,
    validation_serves: u64,
    iterations: &'a [dagger::IterationReport],
    held_out: Option<EvalReport>,
}

fn run_dagger(args: DaggerArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let training = pong.with_catch_margin(args.catch_margin).context("--catch-margin")?;
    let init = load_policy(&args.init)?;
    ensure_writable_dir(&args.out)?;
    if let Some(path) = &args.dataset_out {
        ensure_writable_dir(path)?;
    }
    let defaults = DaggerConfig::default();
    let config = DaggerConfig {
        seed: args.seed,
        max_labels: args.max_labels,
        max_iterations: args.max_iterations,
        failures_per_iteration: args.failures_per_iteration,
        validation_serves: args.validation_serves,
        fit: dagger::FitConfig { epochs: args.epochs, ..defaults.fit.clone() },
        retrain_from: match args.retrain_from {
            RetrainArg::Current => RetrainFrom::Current,
            RetrainArg::Scratch => RetrainFrom::Scratch,
        },
        threads: args.threads.unwrap_or(defaults.threads),
        ..defaults
    };
    tracing::info!(init = %args.init.display(), max_labels = config.max_labels, seed = config.seed, "DAgger training");
    let bar = output.bar(config.max_iterations as u64, "iterations");
    let started = Instant::now();
    let outcome: DaggerOutcome = dagger::train(&training, &config, init, &mut |it, _| {
        bar.inc(1);
        bar.set_message(format!(
            "|D| {} validation misses {}",
            it.labels_total, it.validation_misses
        ));
        tracing::info!(
            iteration = it.iteration,
            serves = it.serves,
            failures = it.failures,
            unavoidable = it.unavoidable,
            labels_added = it.labels_added,
            labels = it.labels_total,
            diagnosis_steps = it.diagnosis.sim_steps,
            smt_checks = it.diagnosis.smt_checks,
            validation_misses = it.validation_misses,
            best = it.best,
            "iteration"
        );
    })?;
    bar.finish_and_clear();
    let wall_seconds = started.elapsed().as_secs_f64();
    save_policy(&outcome.policy, &args.out)?;
    if let Some(path) = &args.dataset_out {
        save_dataset(&outcome.dataset, path)?;
    }
    let held_out = (args.eval_serves > 0)
        .then(|| held_out(&pong, &outcome.policy, args.eval_serves))
        .transpose()?;
    let report = DaggerReport {
        out: &args.out,
        catch_margin: args.catch_margin,
        dataset_out: args.dataset_out.as_deref(),
        stop: outcome.stop,
        totals: outcome.totals,
        all_simulator_steps: outcome.totals.all_steps(),
        wall_seconds,
        initial_validation_misses: outcome.initial_validation.misses,
        best_validation_misses: outcome.best_validation.misses,
        validation_serves: config.validation_serves,
        iterations: &outcome.iterations,
        held_out,
    };
    if args.json {
        return print_json(&report);
    }
    let t = &report.totals;
    println!(
        "DAgger stopped after {} iterations ({:?}) in {:.1} s",
        report.iterations.len(),
        report.stop,
        wall_seconds
    );
    println!(
        "expert labels {} from {} diagnosed failures ({} unavoidable)",
        t.labels, t.failures, t.unavoidable
    );
    println!(
        "simulator ticks: {} rollouts + {} diagnosis + {} validation = {}",
        t.rollout_steps, t.diagnosis_steps, t.validation_steps, report.all_simulator_steps
    );
    println!(
        "validation misses {} -> {} of {}",
        report.initial_validation_misses, report.best_validation_misses, report.validation_serves
    );
    if let Some(h) = &report.held_out {
        println!("held-out misses {} of {} ({:.2}%)", h.misses, h.serves, 100.0 * h.miss_rate);
    }
    println!("policy written to {}", args.out.display());
    Ok(())
}
