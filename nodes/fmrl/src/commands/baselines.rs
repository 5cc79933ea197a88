//! `fmrl experiment baselines`: PPO and DQN from stable-baselines3 on fmrl's game, run by
//! `python -m fmrl.baselines` with the interpreter `scripts/setup-baselines.sh` prepares, and
//! their results as docs/RESULTS.md shows them beside REINFORCE and DAgger.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context as _;
use clap::Args;
use serde::{Deserialize, Serialize};

use super::experiment::parse_count;
use super::{positive_u64, positive_usize, print_json};

/// Arguments of `fmrl experiment baselines`.
#[derive(Args)]
pub struct BaselinesArgs {
    /// Python interpreter with stable-baselines3 and the fmrl package
    /// (`scripts/setup-baselines.sh` makes it).
    #[arg(long, default_value = ".venv-baselines/bin/python")]
    pub python: PathBuf,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Environment steps of each sweep run.
    #[arg(long, default_value = "200000", value_parser = parse_count)]
    pub sweep_budget: u64,
    /// Environment steps of PPO's full run.
    #[arg(long, default_value = "3000000", value_parser = parse_count)]
    pub ppo_budget: u64,
    /// Environment steps of DQN's full run.
    #[arg(long, default_value = "1000000", value_parser = parse_count)]
    pub dqn_budget: u64,
    /// Held-out serves per evaluation.
    #[arg(long, default_value_t = 10_000, value_parser = positive_u64)]
    pub held_out_serves: u64,
    /// Certifier budget per best policy, seconds.
    #[arg(long, default_value_t = 120)]
    pub certify_seconds: u64,
    /// Training runs at once, one thread each.
    #[arg(long, default_value_t = 2, value_parser = positive_usize)]
    pub workers: usize,
    /// Directory for baselines.json, the best policies and their certificates.
    #[arg(long, default_value = "docs")]
    pub out_dir: PathBuf,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One held-out evaluation of a baseline's greedy policy.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselinePoint {
    /// Environment steps trained on so far (every simulator step of the algorithm).
    pub env_steps: u64,
    /// Held-out misses.
    pub misses: u64,
    /// Held-out miss rate.
    pub miss_rate: f64,
    /// Wall seconds since training started.
    pub seconds: f64,
    /// Fraction of sampled states on which fmrl's copy of the network acts as PyTorch's does.
    pub torch_agreement: f64,
}

/// A run of the sweep.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepRun {
    /// PPO or DQN.
    pub algorithm: String,
    /// The setting's name.
    pub setting: String,
    /// Environment steps.
    pub budget: u64,
    /// The checkpoint with the fewest misses.
    pub best: BaselinePoint,
    /// Wall seconds.
    pub seconds: f64,
}

/// The certificate of a baseline's best policy.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineCertificate {
    /// The certificate file.
    pub file: String,
    /// Boxes in all.
    pub boxes: u64,
    /// Certified fraction of S.
    pub certified_fraction: f64,
    /// Failing boxes.
    pub failing: u64,
    /// Failing fraction of S.
    pub failing_fraction: f64,
    /// Open fraction of S.
    pub open_fraction: f64,
    /// Prover seconds.
    pub seconds: f64,
}

/// A full run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineRun {
    /// PPO or DQN.
    pub algorithm: String,
    /// The setting the sweep chose.
    pub setting: String,
    /// Environment steps.
    pub budget: u64,
    /// Every checkpoint.
    pub curve: Vec<BaselinePoint>,
    /// The checkpoint with the fewest misses (the latest of equals).
    pub best: BaselinePoint,
    /// Wall seconds of training.
    pub seconds: f64,
    /// The best policy's file.
    pub policy: String,
    /// Its certificate.
    pub certificate: BaselineCertificate,
}

/// What `python -m fmrl.baselines` writes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Baselines {
    /// The command that ran.
    pub command: String,
    /// When and where, as `fmrl experiment baselines` records it.
    #[serde(default)]
    pub generated: Option<String>,
    /// Library versions.
    pub versions: BTreeMap<String, String>,
    /// Training seed.
    pub seed: u64,
    /// Held-out serves per evaluation.
    pub held_out_serves: u64,
    /// The sweep.
    pub sweep: Vec<SweepRun>,
    /// The full runs.
    pub runs: Vec<BaselineRun>,
    /// Wall seconds of the whole experiment.
    pub seconds: f64,
}

impl Baselines {
    /// Reads `path`, refusing a file that is not a baselines result.
    pub fn load(path: &Path) -> anyhow::Result<Baselines> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read '{}'", path.display()))?;
        Baselines::parse(&text, path)
    }

    /// Parses the text of the file `path`, refusing one that is not a baselines result.
    fn parse(text: &str, path: &Path) -> anyhow::Result<Baselines> {
        let b: Baselines = serde_json::from_str(text)
            .with_context(|| format!("'{}' is not a result of fmrl.baselines", path.display()))?;
        anyhow::ensure!(
            b.runs.iter().all(|r| !r.curve.is_empty()),
            "'{}' has a run without a checkpoint",
            path.display()
        );
        Ok(b)
    }
}

fn command_line(args: &BaselinesArgs, out: &Path) -> Vec<String> {
    let mut v = vec!["-m".to_string(), "fmrl.baselines".to_string()];
    v.extend(["--out".into(), out.display().to_string()]);
    v.extend(["--seed".into(), args.seed.to_string()]);
    v.extend(["--sweep-budget".into(), args.sweep_budget.to_string()]);
    v.extend(["--ppo-budget".into(), args.ppo_budget.to_string()]);
    v.extend(["--dqn-budget".into(), args.dqn_budget.to_string()]);
    v.extend(["--held-out-serves".into(), args.held_out_serves.to_string()]);
    v.extend(["--certify-seconds".into(), args.certify_seconds.to_string()]);
    v.extend(["--workers".into(), args.workers.to_string()]);
    v
}

/// Runs `fmrl experiment baselines`.
pub fn run(args: BaselinesArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.certify_seconds > 0, "--certify-seconds must be at least 1");
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create output directory '{}'", args.out_dir.display()))?;
    let out = args.out_dir.join("baselines.json");
    let status =
        Command::new(&args.python).args(command_line(&args, &out)).status().with_context(|| {
            format!(
                "cannot run {} (make it with scripts/setup-baselines.sh, or pass --python)",
                args.python.display()
            )
        })?;
    anyhow::ensure!(status.success(), "python -m fmrl.baselines failed ({status})");
    // The record of when and where is added to the file as Python wrote it, every field kept.
    let text = std::fs::read_to_string(&out)
        .with_context(|| format!("cannot read '{}'", out.display()))?;
    let result = Baselines::parse(&text, &out)?;
    let mut file: serde_json::Value = serde_json::from_str(&text)?;
    let generated = format!("{} ({})", crate::machine::now_utc(), crate::machine::describe());
    if let Some(fields) = file.as_object_mut() {
        fields.insert("generated".into(), generated.into());
    }
    std::fs::write(&out, serde_json::to_string_pretty(&file)?)
        .with_context(|| format!("cannot write '{}'", out.display()))?;
    if args.json {
        return print_json(&file);
    }
    print!("{}", table_rows(&result));
    println!(
        "wrote {}; `fmrl experiment sample-efficiency` puts it into RESULTS.md",
        out.display()
    );
    Ok(())
}

fn sci(x: u64) -> String {
    super::experiment::sci(x)
}

/// The rows of RESULTS.md's table for the baselines' best policies.
pub fn table_rows(b: &Baselines) -> String {
    let mut t = String::new();
    for r in &b.runs {
        let _ = writeln!(
            t,
            "| {} (stable-baselines3, {} settings), its best checkpoint of {} steps | 0 | {} | {} | {} | {:.2}% |",
            r.algorithm,
            r.setting,
            sci(r.budget),
            sci(r.best.env_steps),
            sci(r.best.env_steps),
            r.best.misses,
            100.0 * r.best.miss_rate
        );
    }
    t
}

/// Whether the certificate decides all of S with nothing failing, as the pipeline's rule asks.
fn certified(c: &BaselineCertificate) -> bool {
    c.failing == 0 && c.open_fraction <= 1e-6
}

/// RESULTS.md's section on the baselines: the sweep, and what the numbers say.
pub fn section(
    b: &Baselines,
    reinforce: &[fmrl_core::experiment::CurvePoint],
    dagger_labels: u64,
    dagger_steps: u64,
    dagger_misses: u64,
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "## PPO and DQN\n");
    let versions: Vec<String> = b.versions.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let _ = writeln!(
        md,
        "From `fmrl experiment baselines` (`{}`{}; {}), seed {}, in {:.0} minutes. Both train on `fmrl.PongEnv` with fmrl's observation normalisation, ReLU networks of fmrl's width; each checkpoint is evaluated on the same {} held-out serves by fmrl's forward pass. Their training samples are their environment steps, which are also all their simulator steps (the held-out evaluations are not counted, as for REINFORCE).\n",
        b.command,
        b.generated.as_deref().map(|g| format!(", {g}")).unwrap_or_default(),
        versions.join(", "),
        b.seed,
        b.seconds / 60.0,
        b.held_out_serves
    );
    let _ = writeln!(md, "| algorithm | setting | budget | fewest held-out misses | at steps | seconds |\n|---|---|---:|---:|---:|---:|");
    for s in &b.sweep {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.0} |",
            s.algorithm,
            s.setting,
            sci(s.budget),
            s.best.misses,
            sci(s.best.env_steps),
            s.seconds
        );
    }
    let _ = writeln!(md, "\nThe sweep above picks each algorithm's setting (fewest misses, then fewest steps); the full runs:\n");
    for r in &b.runs {
        let agree = r.curve.iter().map(|p| p.torch_agreement).fold(f64::INFINITY, f64::min);
        let reached = r.curve.iter().find(|p| p.misses <= dagger_misses);
        // REINFORCE at its budget nearest (by ratio) the baseline's best checkpoint.
        let distance = |p: &&fmrl_core::experiment::CurvePoint| {
            (p.simulator_steps.max(1) as f64 / r.best.env_steps.max(1) as f64).ln().abs()
        };
        let beside = reinforce.iter().min_by(|a, b| distance(a).total_cmp(&distance(b))).map_or(
            String::new(),
            |p| {
                format!(
                    " (REINFORCE at its nearest budget, {} steps: {:.2}%)",
                    sci(p.simulator_steps),
                    100.0 * p.miss_rate
                )
            },
        );
        let _ = writeln!(
            md,
            "- {} ({} settings, {} steps in {:.0} s): fewest held-out misses {} ({:.2}%) at {} steps{beside}; {}. Against DAgger's {} labels that is {:.3e} times the training samples, against DAgger's {} simulator steps {:.2} times the steps. fmrl's copy of the network acts as PyTorch's on at least {:.4} of sampled states at every checkpoint.",
            r.algorithm,
            r.setting,
            sci(r.budget),
            r.seconds,
            r.best.misses,
            100.0 * r.best.miss_rate,
            sci(r.best.env_steps),
            match reached {
                Some(p) => format!("it first matched DAgger's {dagger_misses} misses at {} steps", sci(p.env_steps)),
                None => format!("it never matched DAgger's {dagger_misses} misses within {} steps", sci(r.budget)),
            },
            dagger_labels,
            r.best.env_steps as f64 / dagger_labels.max(1) as f64,
            sci(dagger_steps),
            r.best.env_steps as f64 / dagger_steps.max(1) as f64,
            agree
        );
        let c = &r.certificate;
        let _ = writeln!(
            md,
            "  Its best policy (`{}`), certified for {:.0} s and re-checked by the independent checker (the certificate is not kept; `fmrl certify --policy {}` makes one again): {:.6} of S certified, {} failing boxes ({:.3e} of S), {:.3e} open; {}.",
            r.policy,
            c.seconds,
            r.policy,
            c.certified_fraction,
            c.failing,
            c.failing_fraction,
            c.open_fraction,
            if certified(c) { "a certified policy" } else { "not a certified policy" }
        );
    }
    md
}
