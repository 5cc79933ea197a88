//! `fmrl plot`: charts from the JSON that experiments write.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::experiment::SampleEfficiencyResult;
use fmrl_core::verify::{CounterexampleClass, QueryResult, Verdict};
use plotters::style::RGBColor;

use super::verify::RepairResults;
use crate::plot::{field_pairs, BallPair};

const GENUINE: RGBColor = RGBColor(210, 40, 40);
const BENIGN: RGBColor = RGBColor(230, 150, 20);
const ARTIFACT: RGBColor = RGBColor(120, 120, 120);

fn pairs(results: &[QueryResult]) -> Vec<BallPair> {
    results
        .iter()
        .filter_map(|r| match &r.verdict {
            Verdict::Counterexample { state, class, .. } => Some(BallPair {
                expert: (f64::from(r.state.ball_x), f64::from(r.state.ball_y)),
                perturbed: (f64::from(state.ball_x), f64::from(state.ball_y)),
                color: match class {
                    CounterexampleClass::Genuine => GENUINE,
                    CounterexampleClass::Benign => BENIGN,
                    CounterexampleClass::FloatArtifact => ARTIFACT,
                },
            }),
            _ => None,
        })
        .collect()
}

/// Writes `<out>-before` and `<out>-after` as SVG and PNG; returns the paths.
pub fn robustness_figures(
    results: &RepairResults,
    out: &std::path::Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let legend = [
        ("genuine: the perturbed ball is missed", GENUINE),
        ("benign: returned anyway", BENIGN),
        ("float artifact", ARTIFACT),
    ];
    let mut written = Vec::new();
    for (suffix, set, caption) in [
        ("before", &results.before, "Figure 1: counterexamples of the DAgger policy"),
        ("after", &results.after, "Figure 2: after Algorithm 3"),
    ] {
        let stem = format!("{}-{suffix}", out.display());
        let (svg, png) =
            (PathBuf::from(format!("{stem}.svg")), PathBuf::from(format!("{stem}.png")));
        let genuine = set
            .iter()
            .filter(|r| {
                matches!(
                    r.verdict,
                    Verdict::Counterexample { class: CounterexampleClass::Genuine, .. }
                )
            })
            .count();
        let title = format!(
            "{caption} (eta {}, {} pairs, {genuine} genuine)",
            results.eta,
            pairs(set).len()
        );
        field_pairs(&title, &pairs(set), &legend, &svg, &png)?;
        written.push(svg);
        written.push(png);
    }
    Ok(written)
}

/// Charts.
#[derive(Subcommand)]
pub enum PlotCommand {
    /// The learning curve of `fmrl experiment sample-efficiency`, from its JSON.
    Learning(LearningArgs),
    /// The paper's figures 1 and 2: ball positions whose actions differ, before and after
    /// repair, from `fmrl repair --results-out`.
    Robustness(RobustnessArgs),
}

/// Arguments of `fmrl plot robustness`.
#[derive(Args)]
pub struct RobustnessArgs {
    /// The verdicts written by `fmrl repair --results-out`.
    #[arg(long, value_name = "FILE")]
    pub results: PathBuf,
    /// Output path prefix; `-before` and `-after`, `.svg` and `.png` are appended.
    #[arg(long, default_value = "docs/robustness")]
    pub out: PathBuf,
    /// Print one JSON object (the files written).
    #[arg(long)]
    pub json: bool,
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
    /// Print one JSON object (the files written).
    #[arg(long)]
    pub json: bool,
}

impl PlotCommand {
    /// Whether it prints JSON.
    pub fn json(&self) -> bool {
        match self {
            PlotCommand::Learning(a) => a.json,
            PlotCommand::Robustness(a) => a.json,
        }
    }
}

/// What a plot command wrote, as text or one JSON object.
fn report(written: &[PathBuf], json: bool) -> anyhow::Result<()> {
    if json {
        return super::print_json(&serde_json::json!({ "written": written }));
    }
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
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
            report(&[svg, png], args.json)
        }
        PlotCommand::Robustness(args) => {
            let text = std::fs::read_to_string(&args.results)
                .with_context(|| format!("cannot read '{}'", args.results.display()))?;
            let results: RepairResults = serde_json::from_str(&text).with_context(|| {
                format!(
                    "'{}' is not a file written by fmrl repair --results-out",
                    args.results.display()
                )
            })?;
            report(&robustness_figures(&results, &args.out)?, args.json)
        }
    }
}
