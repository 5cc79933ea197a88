//! `fmrl plot`: charts from the JSON that experiments write.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::experiment::SampleEfficiencyResult;

/// Charts.
#[derive(Subcommand)]
pub enum PlotCommand {
    /// The learning curve of `fmrl experiment sample-efficiency`, from its JSON.
    Learning(LearningArgs),
}

/// Arguments of `fmrl plot learning`.
#[derive(Args)]
pub struct LearningArgs {
    /// The experiment's JSON (sample-efficiency.json).
    #[arg(long, default_value = "docs/sample-efficiency.json")]
    pub input: PathBuf,
    /// Output path without extension; `.svg` and `.png` are written.
    #[arg(long, default_value = "docs/learning-curve")]
    pub out: PathBuf,
}

/// Runs a plot command.
pub fn run(command: PlotCommand) -> anyhow::Result<()> {
    match command {
        PlotCommand::Learning(args) => {
            let text = std::fs::read_to_string(&args.input)
                .with_context(|| format!("cannot read '{}'", args.input.display()))?;
            let result: SampleEfficiencyResult =
                serde_json::from_str(&text).with_context(|| {
                    format!("'{}' is not a sample-efficiency result", args.input.display())
                })?;
            let (svg, png) = (args.out.with_extension("svg"), args.out.with_extension("png"));
            super::experiment::learning_curve(&result, &svg, &png)?;
            println!("wrote {} and {}", svg.display(), png.display());
            Ok(())
        }
    }
}
