//! The subcommands.

pub mod bag;
pub mod baselines;
pub mod bench;
pub mod certification;
pub mod certify;
pub mod diagnose;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod interfaces;
pub mod launch;
pub mod plot;
pub mod security;
pub mod train;
pub mod verification;
pub mod verify;
pub mod watch;

use std::path::Path;

use anyhow::Context;
use fmrl_core::dataset::Dataset;
use fmrl_core::policy::Policy;

use crate::logging::Output;
use crate::Command;

/// Whether the command will print JSON (progress bars are then hidden).
pub fn wants_json(command: &Command) -> bool {
    match command {
        Command::Eval(args) => args.json,
        Command::Train(train) => train.json(),
        Command::Diagnose(args) => args.json,
        Command::Experiment(e) => e.json(),
        Command::Plot(p) => p.json(),
        Command::Export(e) => e.json(),
        Command::Forward(_) => true,
        Command::Interfaces(args) => args.json,
        Command::Verify(args) => args.options.json,
        Command::Repair(args) => args.options.json,
        Command::Launch(args) => args.json,
        Command::Bag(b) => b.json(),
        Command::Bench(args) => args.json,
        Command::Certify(args) => args.json(),
        Command::Watch(args) => args.json,
        Command::Security(c) => c.json(),
    }
}

/// Runs one subcommand.
pub fn run(command: Command, output: &Output) -> anyhow::Result<()> {
    match command {
        Command::Eval(args) => eval::run(args),
        Command::Train(train) => train::run(train, output),
        Command::Diagnose(args) => diagnose::run(args),
        Command::Experiment(e) => experiment::run(e, output),
        Command::Plot(p) => plot::run(p),
        Command::Export(e) => export::run(e, output),
        Command::Forward(args) => export::run_forward(args),
        Command::Interfaces(args) => interfaces::run(args),
        Command::Verify(args) => verify::run_verify(args, output),
        Command::Repair(args) => verify::run_repair(args, output),
        Command::Launch(args) => launch::run(args, output),
        Command::Bag(b) => bag::run(b, output),
        Command::Bench(args) => bench::run(args),
        Command::Certify(args) => certify::run(args, output),
        Command::Watch(args) => watch::run(args, output),
        Command::Security(c) => security::run(c),
    }
}

/// The DDS domain of a command that joins one: `--domain-id` if given, else `ROS_DOMAIN_ID`,
/// else 0, as ROS 2 reads it.
pub fn ros_domain(flag: Option<u16>) -> anyhow::Result<u16> {
    match flag {
        Some(d) if d <= 232 => Ok(d),
        Some(d) => anyhow::bail!("--domain-id {d} is not a ROS domain (0 to 232)"),
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|&d| d <= 232)
                .with_context(|| format!("ROS_DOMAIN_ID '{v}' is not a number from 0 to 232")),
            _ => Ok(0),
        },
    }
}

/// Loads a policy file with the path in any error.
pub fn load_policy(path: &Path) -> anyhow::Result<Policy> {
    Policy::load(path).with_context(|| format!("cannot load policy '{}'", path.display()))
}

/// Writes a policy file with the path in any error.
pub fn save_policy(policy: &Policy, path: &Path) -> anyhow::Result<()> {
    policy.save(path).with_context(|| format!("cannot write policy '{}'", path.display()))
}

/// Writes a dataset file with the path in any error.
pub fn save_dataset(dataset: &Dataset, path: &Path) -> anyhow::Result<()> {
    dataset.save(path).with_context(|| format!("cannot write dataset '{}'", path.display()))
}

/// Prints `value` as one JSON object on stdout.
pub fn print_json(value: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(value).context("cannot encode the report as JSON")?);
    Ok(())
}

/// A `u64` argument that must be at least 1.
pub fn positive_u64(text: &str) -> Result<u64, String> {
    let value: i128 = text.trim().parse().map_err(|_| format!("'{text}' is not a whole number"))?;
    if value < 1 {
        return Err(format!("must be at least 1, got {value}"));
    }
    u64::try_from(value).map_err(|_| format!("{value} is too large"))
}

/// A number of seconds above 0 (at most 10^9, so that it is a duration and an instant).
pub fn seconds(text: &str) -> Result<f64, String> {
    let v: f64 = text.trim().parse().map_err(|_| format!("'{text}' is not a number of seconds"))?;
    if !(v.is_finite() && v > 0.0 && v <= 1e9) {
        return Err(format!("must be a number of seconds above 0, got {text}"));
    }
    Ok(v)
}

/// A `usize` argument that must be at least 1.
pub fn positive_usize(text: &str) -> Result<usize, String> {
    positive_u64(text).and_then(|v| usize::try_from(v).map_err(|_| format!("{v} is too large")))
}
