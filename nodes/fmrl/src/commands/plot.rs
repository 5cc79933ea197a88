//! `fmrl plot`: charts from the JSON that experiments write.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use fmrl_core::experiment::SampleEfficiencyResult;
use fmrl_core::pipeline::metrics::Metric;
use fmrl_core::verify::{CounterexampleClass, QueryResult, Verdict};
use plotters::style::RGBColor;

use super::verify::RepairResults;
use crate::plot::{field_pairs, BallPair, LogLogChart, Series};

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

/// The name of a run's learning curve beside its metrics, without extension.
pub const RUN_CURVE: &str = "learning-curve";

/// Draws the learning curve of the run whose metrics are in `metrics` as `<out>.svg` and
/// `<out>.png`: the miss rate of the serves played against the serves played, for REINFORCE's
/// batches (stochastic policy) and then DAgger's iterations (each version played greedily),
/// with the certifications in the title. Returns the paths written: none if the run had no
/// REINFORCE update and no DAgger iteration (a certification-only run).
pub fn run_curve(metrics: &Path, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let file = std::fs::File::open(metrics)
        .with_context(|| format!("cannot open the metrics '{}'", metrics.display()))?;
    let records = fmrl_core::pipeline::metrics::read(std::io::BufReader::new(file))
        .with_context(|| format!("cannot read '{}'", metrics.display()))?;
    let mut reinforce = Vec::new();
    let mut dagger = Vec::new();
    let mut certifications = Vec::new();
    let mut reinforce_serves = 0u64;
    let mut dagger_serves = 0u64;
    for r in &records {
        match &r.metric {
            Metric::ReinforceUpdate(u) => {
                reinforce_serves = u.episodes;
                reinforce.push((u.episodes as f64, 100.0 * u.batch_miss_rate));
            }
            Metric::DaggerIteration(i) if i.serves > 0 => {
                dagger_serves += i.serves;
                let rate = 100.0 * i.failures as f64 / i.serves as f64;
                dagger.push(((reinforce_serves + dagger_serves) as f64, rate));
            }
            Metric::Certification(c) => certifications.push(c.fractions.certified),
            _ => {}
        }
    }
    if reinforce.is_empty() && dagger.is_empty() {
        return Ok(Vec::new());
    }
    let series = [
        Series {
            name: format!("REINFORCE: misses of each update's batch ({} updates)", reinforce.len()),
            points: reinforce,
            color: RGBColor(200, 60, 40),
        },
        Series {
            name: format!(
                "DAgger: misses of each iteration's serves ({} iterations)",
                dagger.len()
            ),
            points: dagger,
            color: RGBColor(40, 90, 200),
        },
    ];
    let certified = match certifications.last() {
        Some(f) => format!(
            "; {} certification(s), the last certified {:.6}% of the serve space",
            certifications.len(),
            100.0 * f
        ),
        None => String::new(),
    };
    let title = format!("Miss rate of the serves played during the run{certified}");
    // A batch without a miss is drawn at the bottom line of the log axis.
    let floor = 0.01;
    let y_label = format!("miss rate, % (0 drawn at {floor}%)");
    let (svg, png) = (out.with_extension("svg"), out.with_extension("png"));
    LogLogChart {
        title: &title,
        x_label: "serves played (log scale)",
        y_label: &y_label,
        series: &series,
        y_floor: floor,
    }
    .write(&svg, &png)?;
    Ok(vec![svg, png])
}

/// Charts.
#[derive(Subcommand)]
pub enum PlotCommand {
    /// The learning curve of `fmrl experiment sample-efficiency`, from its JSON.
    Learning(LearningArgs),
    /// The paper's figures 1 and 2: ball positions whose actions differ, before and after
    /// repair, from `fmrl repair --results-out`.
    Robustness(RobustnessArgs),
    /// One run's learning curve, from the `metrics.jsonl` its learner wrote (`fmrl launch`
    /// draws it at the end of a run, beside report.json).
    Run(RunArgs),
}

/// Arguments of `fmrl plot run`.
#[derive(Args)]
pub struct RunArgs {
    /// The run's metrics (`<run>/learner/metrics.jsonl`).
    #[arg(long, value_name = "FILE")]
    pub metrics: PathBuf,
    /// Output path without extension; `.svg` and `.png` are written [default: learning-curve
    /// beside the metrics].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object (the files written).
    #[arg(long)]
    pub json: bool,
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
            PlotCommand::Run(a) => a.json,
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
            let baselines = super::experiment::baselines_beside(&args.input)?;
            super::experiment::learning_curve(&result, baselines.as_ref(), &svg, &png)?;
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
        PlotCommand::Run(args) => {
            let out = args.out.clone().unwrap_or_else(|| {
                args.metrics.parent().unwrap_or(std::path::Path::new(".")).join(RUN_CURVE)
            });
            let written = run_curve(&args.metrics, &out)?;
            anyhow::ensure!(
                !written.is_empty(),
                "'{}' holds no REINFORCE update and no DAgger iteration: nothing to draw",
                args.metrics.display()
            );
            report(&written, args.json)
        }
    }
}
