//! `fmrl diagnose`: Algorithm 2 on one failed serve, from a seed or a trajectory file.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use fmrl_core::dataset::{Dataset, LabelSource};
use fmrl_core::diagnosis::{Diagnoser, DiagnosisConfig};
use fmrl_core::pong::{Outcome, PongConfig};
use fmrl_core::trajectory::{record_serve, Trajectory};

use super::{load_policy, print_json};

/// Arguments of `fmrl diagnose`.
#[derive(Args)]
pub struct DiagnoseArgs {
    /// The policy whose failure is diagnosed (its rollouts complete each candidate fix).
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// Seed of a serve the policy misses (`fmrl eval` lists such seeds).
    #[arg(
        long,
        value_name = "S",
        conflicts_with = "trajectory",
        required_unless_present = "trajectory"
    )]
    pub seed: Option<u64>,
    /// A trajectory file (see core/src/trajectory.rs) that ends in a miss.
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// Start a correction at most this many ticks before the failure (default: anywhere).
    #[arg(long, value_name = "N")]
    pub max_depth: Option<usize>,
    /// Write the labels as a dataset file.
    #[arg(long, value_name = "FILE")]
    pub labels_out: Option<PathBuf>,
    /// Write the failed trajectory (useful with --seed).
    #[arg(long, value_name = "FILE")]
    pub trajectory_out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `fmrl diagnose`.
pub fn run(args: DiagnoseArgs) -> anyhow::Result<()> {
    let config = PongConfig::default();
    let policy = load_policy(&args.policy)?;
    let failure = match (&args.trajectory, args.seed) {
        (Some(path), _) => Trajectory::load(path)
            .with_context(|| format!("cannot read trajectory '{}'", path.display()))?,
        (None, Some(seed)) => {
            let (trajectory, outcome) = record_serve(&config, &policy, seed, seed);
            if outcome != Outcome::Missed {
                bail!("the policy does not miss the serve of seed {seed} ({outcome:?}); nothing to diagnose");
            }
            trajectory
        }
        (None, None) => bail!("give --seed S or --trajectory FILE"),
    };
    if let Some(path) = &args.trajectory_out {
        failure
            .save(path)
            .with_context(|| format!("cannot write trajectory '{}'", path.display()))?;
    }
    let settings = DiagnosisConfig { max_depth: args.max_depth, ..DiagnosisConfig::default() };
    let mut diagnoser = Diagnoser::new(config, settings)?;
    let diagnosis = diagnoser
        .diagnose(&policy, &failure, LabelSource::Rollout)
        .context("cannot diagnose the trajectory")?;
    if let Some(path) = &args.labels_out {
        let mut dataset = Dataset::new();
        dataset.aggregate(&diagnosis.labels, usize::MAX);
        dataset.save(path).with_context(|| format!("cannot write labels '{}'", path.display()))?;
    }
    if args.json {
        return print_json(&diagnosis);
    }
    let c = &diagnosis.cost;
    println!("failure {} ({} ticks)", diagnosis.failure_id, diagnosis.failure_length);
    match &diagnosis.correction {
        Some(fix) => println!(
            "corrected: hold {:?} over ticks {}..={} ({} ticks before the miss) -> {} expert labels",
            fix.action,
            fix.start_step,
            fix.end_step,
            fix.depth,
            diagnosis.labels.len()
        ),
        None => println!("unavoidable: no alternative within the search depth avoids the miss"),
    }
    println!(
        "cost: {} simulator ticks, {} rollouts, {} Z3 checks ({} refused), {:.3} s",
        c.sim_steps, c.rollouts, c.smt_checks, c.smt_refusals, c.wall_seconds
    );
    Ok(())
}
