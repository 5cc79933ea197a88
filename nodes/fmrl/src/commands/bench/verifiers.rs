//! Certification as the pipeline runs it: a certify-only launch (the learner hands out boxes,
//! verifier processes of one thread each prove them, over DDS) with 1, 2 and 4 verifiers, side
//! by side with the in-process certifier on one thread and on every thread. Every run decides
//! the certifier section's region ([`super::certify::REGION`]), so the work is the same and the
//! speed-up is the ratio of the volume decided per second.

use std::path::Path;

use anyhow::Context as _;
use fmrl_core::certify::prove::Subject;
use fmrl_core::certify::search::{certify_region, SearchOptions};
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use serde::Serialize;

/// Verifier processes per launch (the quick smoke run: two only).
pub const VERIFIERS: [usize; 3] = [1, 2, 4];

/// One run, over DDS or in one process.
#[derive(Serialize)]
pub struct Run {
    /// `n verifier processes` or `in process, n threads`.
    pub setup: String,
    /// Verifier processes (0 in process).
    pub verifiers: usize,
    /// Worker threads in all.
    pub threads: usize,
    /// Wall seconds of the certification (the stage's, for a launch).
    pub seconds: f64,
    /// Boxes tried.
    pub boxes_tried: u64,
    /// Bound passes per second.
    pub bound_passes_per_s: f64,
    /// Fraction of the region decided (certified or failing).
    pub decided_fraction: f64,
    /// Volume decided per second over that of the in-process run on one thread.
    pub speedup: f64,
    /// Fraction of the region certified.
    pub certified_fraction: f64,
    /// The checker's verdict on a launch's certificate (none in process).
    pub checker: Option<String>,
}

/// The figures of the section.
#[derive(Serialize)]
pub struct Verifiers {
    /// The region, `[lo, hi]`.
    pub region: [[f32; 4]; 2],
    /// Budget of every run, seconds.
    pub budget_seconds: f64,
    /// Cores of the machine: the most a speed-up can be.
    pub cores: usize,
    /// The runs, in-process first.
    pub runs: Vec<Run>,
}

/// Runs the section: `policy_file` holds `policy`; launches go under `work` on `domain`.
pub fn run(
    policy: &Policy,
    policy_file: &Path,
    quick: bool,
    domain: u16,
    work: &Path,
) -> anyhow::Result<Verifiers> {
    let budget_seconds = if quick { 4.0 } else { 120.0 };
    let region = super::certify::REGION;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let config = PongConfig::default();
    let subject = Subject::policy(policy.clone());
    let mut runs = Vec::new();
    for threads in [1, cores] {
        tracing::info!(threads, budget_seconds, "certifier in process on the bench region");
        let options = SearchOptions {
            threads,
            time_limit_seconds: Some(budget_seconds),
            ..SearchOptions::default()
        };
        let r = certify_region(&config, &subject, &region, &options, &|_| {});
        let s = super::certify::summarise(String::new(), &options, &region, &r);
        runs.push(Run {
            setup: format!("in process, {threads} thread{}", if threads == 1 { "" } else { "s" }),
            verifiers: 0,
            threads,
            seconds: s.seconds,
            boxes_tried: r.stats.boxes_tried,
            bound_passes_per_s: s.bound_passes_per_s,
            decided_fraction: s.decided_fraction,
            speedup: 0.0,
            certified_fraction: s.certified_fraction,
            checker: None,
        });
    }
    let counts: &[usize] = if quick { &[2] } else { &VERIFIERS };
    for &n in counts {
        let out = work.join(format!("certify-{n}"));
        let settings = [
            "--only".to_string(),
            "learner,verifier".into(),
            "--verifiers".into(),
            n.to_string(),
            "--no-record".into(),
            "--held-out-serves".into(),
            "1000".into(),
            "--set".into(),
            "learner:certify_only=true".into(),
            "--set".into(),
            format!("learner:init_policy={}", policy_file.display()),
            "--set".into(),
            format!("learner:certify_budget_s={budget_seconds}"),
            "--set".into(),
            format!(
                "learner:certify_region=[{}]",
                region
                    .lo
                    .iter()
                    .chain(&region.hi)
                    .map(|v| format!("{v:?}"))
                    .collect::<Vec<_>>()
                    .join(",")
            ),
        ];
        tracing::info!(verifiers = n, budget_seconds, "certify-only launch");
        let summary = super::pipeline::launch(&out, domain, &settings)?;
        let report_path = out.join("learner").join("report.json");
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&report_path)
                .with_context(|| format!("cannot read {}", report_path.display()))?,
        )
        .with_context(|| format!("{} is not JSON", report_path.display()))?;
        let stats = &report["certifications"][0]["stats"];
        let (passes, seconds) = (stats["bound_passes"].as_f64(), stats["seconds"].as_f64());
        let (Some(passes), Some(seconds)) = (passes, seconds) else {
            anyhow::bail!("{} has no certification counters", report_path.display());
        };
        runs.push(Run {
            setup: format!("{n} verifier process{}", if n == 1 { "" } else { "es" }),
            verifiers: n,
            threads: n,
            seconds,
            boxes_tried: stats["boxes_tried"].as_u64().unwrap_or(0),
            bound_passes_per_s: passes / seconds.max(1e-9),
            decided_fraction: 1.0 - summary["open_fraction"].as_f64().unwrap_or(1.0),
            speedup: 0.0,
            certified_fraction: summary["certified_fraction"].as_f64().unwrap_or(f64::NAN),
            checker: summary["checker"].as_str().map(str::to_string),
        });
    }
    let rate = |r: &Run| r.decided_fraction / r.seconds.max(1e-9);
    let one = rate(&runs[0]).max(1e-12);
    for r in &mut runs {
        r.speedup = rate(r) / one;
    }
    Ok(Verifiers { region: [region.lo, region.hi], budget_seconds, cores, runs })
}
