//! `fmrl eval`: miss rate of a policy or a reference controller on held-out serves.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use fmrl_core::controllers::{Chase, Controller, Oracle, PolicyController, RandomController};
use fmrl_core::eval::{evaluate, EvalReport};
use fmrl_core::pong::PongConfig;
use fmrl_core::seeds::{Purpose, SeedStream, HELD_OUT_SEED};

use super::{load_policy, positive_u64, print_json};

/// Reference controllers.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ControllerKind {
    /// Predicts where the ball crosses the paddle line and moves there.
    Oracle,
    /// Moves toward the ball's current x.
    Chase,
    /// Uniformly random actions.
    Random,
}

/// Arguments of `fmrl eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Policy file to evaluate (greedy actions).
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "controller",
        required_unless_present = "controller"
    )]
    pub policy: Option<PathBuf>,
    /// Reference controller to evaluate instead of a policy.
    #[arg(long, value_enum, value_name = "NAME")]
    pub controller: Option<ControllerKind>,
    /// Number of serves to play.
    #[arg(long, default_value_t = 10_000, value_name = "N", value_parser = positive_u64, allow_negative_numbers = true)]
    pub serves: u64,
    /// Seed of the evaluation serve stream (the default is the held-out set).
    #[arg(long, default_value_t = HELD_OUT_SEED, value_name = "S")]
    pub seed: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `fmrl eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let config = PongConfig::default();
    let stream = SeedStream::new(args.seed, Purpose::Evaluation);
    let policy = args.policy.as_deref().map(load_policy).transpose()?;
    let mut controller: Box<dyn Controller + '_> = match (&policy, args.controller) {
        (Some(policy), _) => Box::new(PolicyController::new(policy)),
        (None, Some(ControllerKind::Oracle)) => Box::new(Oracle::new(config.clone())),
        (None, Some(ControllerKind::Chase)) => Box::new(Chase::new(config.clone())),
        (None, Some(ControllerKind::Random)) => Box::new(RandomController::new(args.seed)),
        (None, None) => anyhow::bail!("give --policy FILE or --controller NAME"),
    };
    let report = evaluate(&config, controller.as_mut(), stream, args.serves)?;
    if args.json {
        print_json(&report)
    } else {
        print_table(&report);
        Ok(())
    }
}

fn print_table(r: &EvalReport) {
    println!("controller   {}", r.controller);
    println!("serves       {} (evaluation seed {})", r.serves, r.seed);
    println!("misses       {} ({:.2}%)", r.misses, 100.0 * r.miss_rate);
    println!("returned     {}", r.returned);
    if r.truncated > 0 {
        println!("truncated    {}", r.truncated);
    }
    println!("steps        {}", r.steps);
    if !r.first_missed_seeds.is_empty() {
        let list: Vec<String> = r.first_missed_seeds.iter().take(5).map(u64::to_string).collect();
        println!(
            "seeds of the first missed serves (for fmrl diagnose --seed): {}",
            list.join(", ")
        );
    }
}
