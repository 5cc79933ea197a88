//! `fmrl export onnx | vnnlib` and `fmrl forward`: the policy and its verification queries in
//! formats other tools read.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::export::{onnx, vnnlib};
use fmrl_core::pong::{PongConfig, OBS_DIM};
use fmrl_core::verify::{query_box, verify_dataset};

use super::verify::VerifyOptions;
use super::{load_policy, print_json};
use crate::logging::Output;

/// Export formats.
#[derive(Subcommand)]
pub enum ExportCommand {
    /// The policy as an ONNX model (Sub, Mul, Gemm, Relu).
    Onnx(OnnxArgs),
    /// Every query of `fmrl verify` as a VNN-LIB property, with the ONNX model, an
    /// instances.csv and (with --results) fmrl's verdicts in the VNN-COMP result format.
    Vnnlib(VnnlibArgs),
}

impl ExportCommand {
    /// Whether it prints JSON.
    pub fn json(&self) -> bool {
        match self {
            ExportCommand::Onnx(a) => a.json,
            ExportCommand::Vnnlib(a) => a.options.json,
        }
    }
}

/// Arguments of `fmrl export onnx`.
#[derive(Args)]
pub struct OnnxArgs {
    /// The policy file.
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// The ONNX file to write.
    #[arg(long, value_name = "FILE.onnx")]
    pub out: PathBuf,
    /// The batch dimension: `any` rows per run, or `1` with no broadcasting (the form VNN-COMP
    /// tools such as Marabou read).
    #[arg(long, value_parser = ["any", "1"], default_value = "any")]
    pub batch: String,
    /// Print one JSON object (what was written).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fmrl export vnnlib`.
#[derive(Args)]
pub struct VnnlibArgs {
    #[command(flatten)]
    pub options: VerifyOptions,
    /// Directory to write into.
    #[arg(long, value_name = "DIR")]
    pub out_dir: PathBuf,
    /// Also run fmrl's verifier and write its verdict for each instance (`<name>.result`).
    #[arg(long)]
    pub results: bool,
}

/// Runs an export.
pub fn run(command: ExportCommand, output: &Output) -> anyhow::Result<()> {
    match command {
        ExportCommand::Onnx(args) => {
            let policy = load_policy(&args.policy)?;
            let rows = if args.batch == "1" { onnx::Batch::One } else { onnx::Batch::Any };
            std::fs::write(&args.out, onnx::to_onnx(&policy, rows))
                .with_context(|| format!("cannot write '{}'", args.out.display()))?;
            if args.json {
                return print_json(&serde_json::json!({
                    "out": args.out, "batch": args.batch, "policy_version": policy.version,
                }));
            }
            println!("wrote {}", args.out.display());
            Ok(())
        }
        ExportCommand::Vnnlib(args) => export_vnnlib(args, output),
    }
}

fn export_vnnlib(args: VnnlibArgs, output: &Output) -> anyhow::Result<()> {
    let pong = PongConfig::default();
    let config = args.options.config()?;
    let (policy, dataset) = args.options.load(&pong)?;
    let dir = &args.out_dir;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create '{}'", dir.display()))?;
    let write = |name: &str, text: &[u8]| {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("cannot write '{}'", path.display()))
    };
    // VNN-COMP's form (batch 1, no broadcasting) for the instances; the batched model for
    // tools that run many states at once.
    write("policy.onnx", &onnx::to_onnx(&policy, onnx::Batch::One))?;
    write("policy_batch.onnx", &onnx::to_onnx(&policy, onnx::Batch::Any))?;
    let timeout = f64::from(config.timeout_ms) / 1000.0;
    let mut instances = String::new();
    for (i, label) in dataset.labels().iter().enumerate() {
        let (lo, hi) = query_box(&pong, &label.state, config.eta, &config.dims);
        let name = format!("query_{i:05}.vnnlib");
        write(
            &name,
            vnnlib::property(i, &lo, &hi, label.action, policy.net.output_dim()).as_bytes(),
        )?;
        instances.push_str(&format!("policy.onnx,{name},{timeout}\n"));
    }
    write("instances.csv", instances.as_bytes())?;
    if args.results {
        let bar = output.bar(dataset.len() as u64, "queries verified");
        let results = verify_dataset(&pong, &policy, &dataset, &config, &|_| bar.inc(1))?;
        bar.finish_and_clear();
        for r in &results {
            let text = vnnlib::result(r, |x| policy.net.forward(x));
            write(&format!("query_{:05}.result", r.index), text.as_bytes())?;
        }
    }
    if args.options.json {
        return print_json(&serde_json::json!({
            "out_dir": dir, "properties": dataset.len(), "results": args.results,
            "models": ["policy.onnx", "policy_batch.onnx"], "instances": "instances.csv",
        }));
    }
    println!(
        "wrote {} VNN-LIB properties, policy.onnx (batch 1), policy_batch.onnx and instances.csv to {}",
        dataset.len(),
        dir.display()
    );
    Ok(())
}

/// Arguments of `fmrl forward`.
#[derive(Args)]
pub struct ForwardArgs {
    /// The policy file.
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// JSON file with an array of observations (arrays of 5 numbers).
    #[arg(long, value_name = "FILE")]
    pub inputs: PathBuf,
}

/// Runs `fmrl forward`: the policy's logits for each observation, as one JSON array.
pub fn run_forward(args: ForwardArgs) -> anyhow::Result<()> {
    let policy = load_policy(&args.policy)?;
    let text = std::fs::read_to_string(&args.inputs)
        .with_context(|| format!("cannot read '{}'", args.inputs.display()))?;
    let inputs: Vec<Vec<f32>> = serde_json::from_str(&text).with_context(|| {
        format!("'{}' is not a JSON array of number arrays", args.inputs.display())
    })?;
    let mut outputs = Vec::with_capacity(inputs.len());
    for (i, x) in inputs.iter().enumerate() {
        anyhow::ensure!(
            x.len() == OBS_DIM,
            "input {i} has {} numbers, the policy takes {OBS_DIM}",
            x.len()
        );
        anyhow::ensure!(x.iter().all(|v| v.is_finite()), "input {i} is not finite");
        outputs.push(policy.net.forward(x));
    }
    print_json(&outputs)
}
