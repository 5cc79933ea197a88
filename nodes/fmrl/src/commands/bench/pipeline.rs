//! The whole pipeline: `fmrl launch` with its defaults (recording on), its wall time and the
//! CPU of every node kind in each of the learner's phases; then the same parameters run in one
//! process through the core functions (`fmrl_core::pipeline::sequential`), side by side.

use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::Context as _;
use fmrl_core::pipeline::sequential::{self, SequentialRun};
use fmrl_core::pipeline::PipelineConfig;
use fmrl_core::pong::PongConfig;
use serde::Serialize;

/// The pipeline figures.
#[derive(Serialize)]
pub struct Pipeline {
    /// The launch's arguments after `fmrl launch`.
    pub command: String,
    /// Wall seconds of the launch, discovery and final evaluation included.
    pub wall_seconds: f64,
    /// Misses of the final policy on the held-out serves.
    pub held_out_misses: u64,
    /// Fraction of the serve space the final policy's certificate certifies.
    pub certified_fraction: Option<f64>,
    /// Fraction left open.
    pub open_fraction: Option<f64>,
    /// Failing boxes.
    pub failing: Option<u64>,
    /// The checker's verdict on the certificate.
    pub checker: Option<String>,
    /// Per phase: wall seconds, CPU seconds, CPU per node kind (from the launcher).
    pub phases: serde_json::Value,
    /// DAgger iterations of the launch (certification-driven ones included).
    pub dagger_iterations: usize,
    /// Certifications of the launch.
    pub certifications: usize,
    /// Whether the final certificate covers the serve space (the learner's rule: nothing
    /// failing, at most its open bound open).
    pub covers: bool,
    /// The launch's learner parameters run in this process, certifying on every core.
    pub in_process: SequentialRun,
    /// The launch's wall time over the in-process run's.
    pub wall_ratio: f64,
}

/// Runs `fmrl launch` into `out` on `domain`, with `extra` arguments.
pub fn run(out: &Path, domain: u16, extra: &[String]) -> anyhow::Result<Pipeline> {
    let report = launch(out, domain, extra)?;
    let learner_report = out.join("learner").join("report.json");
    let text = std::fs::read_to_string(&learner_report)
        .with_context(|| format!("cannot read {}", learner_report.display()))?;
    let learner: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", learner_report.display()))?;
    let config: PipelineConfig = serde_json::from_value(learner["config"].clone())
        .with_context(|| format!("{} holds no learner parameters", learner_report.display()))?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    tracing::info!(cores, "the launch's work in one process");
    let in_process = sequential::run(&PongConfig::default(), &config, cores)
        .context("the in-process run of the launch's parameters")?;
    let wall_seconds = report["wall_seconds"].as_f64().unwrap_or(f64::NAN);
    Ok(Pipeline {
        wall_ratio: wall_seconds / in_process.wall_seconds,
        dagger_iterations: learner["iterations"].as_array().map_or(0, Vec::len),
        certifications: learner["certifications"].as_array().map_or(0, Vec::len),
        covers: learner["certifications"]
            .as_array()
            .and_then(|c| c.last())
            .is_some_and(|c| c["covers"] == true),
        in_process,
        command: format!("fmrl launch {}", launch_args(out, domain, extra).join(" ")),
        wall_seconds,
        held_out_misses: report["held_out"]["misses"].as_u64().unwrap_or(u64::MAX),
        certified_fraction: report["certified_fraction"].as_f64(),
        open_fraction: report["open_fraction"].as_f64(),
        failing: report["failing"].as_u64(),
        checker: report["checker"].as_str().map(str::to_string),
        phases: report["phases"].clone(),
    })
}

fn launch_args(out: &Path, domain: u16, extra: &[String]) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "--out".into(),
        out.display().to_string(),
        "--domain-id".into(),
        domain.to_string(),
        "--json".into(),
    ];
    args.extend(extra.iter().cloned());
    args
}

/// Runs `fmrl launch --json` into `out` on `domain` with `extra` arguments and returns its
/// summary.
pub fn launch(out: &Path, domain: u16, extra: &[String]) -> anyhow::Result<serde_json::Value> {
    let exe = std::env::current_exe().context("cannot locate the fmrl executable")?;
    let args = launch_args(out, domain, extra);
    tracing::info!(?args, "fmrl launch");
    let output = Command::new(exe)
        .arg("launch")
        .args(&args)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .context("cannot run fmrl launch")?;
    anyhow::ensure!(
        output.status.success(),
        "fmrl launch failed ({}); logs in {}",
        output.status,
        out.join("logs").display()
    );
    serde_json::from_slice(&output.stdout).context("fmrl launch printed no JSON summary")
}
