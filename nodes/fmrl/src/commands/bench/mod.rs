//! `fmrl bench`: every hot path measured beside its reference in the same run — simulator and
//! forward pass against the core's FMA peak, the DDS loop against the same work in one process
//! and against Cyclone DDS's ddsperf, the verifier's configurations, the recorder against raw
//! MCAP writes, the whole pipeline by phase, and certification by verifier processes against
//! the in-process certifier — written to BENCHMARKS.md and, with `--json`,
//! printed as one JSON object. Each performance target is checked and reported as met or missed.

mod certify;
mod compute;
mod dds;
mod markdown;
mod nodes;
mod pipeline;
mod python;
mod recorder;
mod security;
mod verifier;
mod verifiers;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::{load_policy, positive_usize, print_json};

/// The parts of the benchmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Section {
    /// Simulator steps/s and forward passes/s against the FMA peak.
    Compute,
    /// Round trips and steps/s through DDS, in-process and ddsperf references.
    Dds,
    /// Plain Z3, bounds + Z3 and the full verifier on a trained policy's D.
    Verifier,
    /// The recorder at the pipeline's full rate against raw MCAP writes.
    Recorder,
    /// `fmrl launch`: wall time and CPU by phase.
    Pipeline,
    /// The certifier: boxes and bound passes per second, threads, widths, all of S.
    Certify,
    /// Certification over DDS with 1, 2 and 4 verifier processes against the in-process rate.
    Verifiers,
    /// The simulator/actor pair under DDS Security against plain.
    Security,
    /// The Python package's vector environment against the Rust batch simulator.
    Python,
}

/// Arguments of `fmrl bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Parts to run, comma-separated (default: all).
    #[arg(long, value_delimiter = ',', default_values = ["compute", "python", "dds", "security", "verifier", "recorder", "pipeline", "certify", "verifiers"])]
    sections: Vec<Section>,
    /// Shorter timing windows and fewer serves: a smoke run, not figures to quote.
    #[arg(long)]
    quick: bool,
    /// Trained policy to benchmark (the forward pass, the actor, the verifier).
    #[arg(long, default_value = "docs/verification/dagger.fmrlpol")]
    policy: PathBuf,
    /// Its D, for the verifier.
    #[arg(long, default_value = "docs/verification/dataset.jsonl")]
    dataset: PathBuf,
    /// Batch sizes through DDS.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 16, 256], value_parser = positive_usize)]
    batch_sizes: Vec<usize>,
    /// Pairs of D in the plain-Z3 timing sample.
    #[arg(long, default_value_t = 20, value_parser = positive_usize)]
    verifier_sample: usize,
    /// Z3's limit per sampled query, milliseconds.
    #[arg(long, default_value_t = 5_000)]
    sample_timeout_ms: u32,
    /// Where to write the report ("-" for nowhere).
    #[arg(long, default_value = "BENCHMARKS.md")]
    out: PathBuf,
    /// Where the processes' logs, bags and the pipeline's outputs go (default: a temporary
    /// directory, removed afterwards).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// DDS domain for the node processes (default: one derived from the process id, so
    /// concurrent runs do not meet).
    #[arg(long)]
    domain_id: Option<u16>,
    /// Extra arguments for the pipeline's `fmrl launch` (e.g. "--no-record").
    #[arg(long = "launch-arg", allow_hyphen_values = true)]
    launch_args: Vec<String>,
    /// Python interpreter with the fmrl package (the python section).
    #[arg(long, default_value = ".venv/bin/python")]
    python: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// One performance target, checked against this run's figures.
#[derive(Serialize)]
pub struct Target {
    /// What is measured.
    pub what: String,
    /// The goal, in words.
    pub goal: &'static str,
    /// This run's figure, in words.
    pub measured: String,
    /// Whether it was met.
    pub met: bool,
}

/// The whole report.
#[derive(Serialize)]
pub struct Report {
    /// Machine, versions, commit.
    pub machine: String,
    /// Versions of the dependencies measured.
    pub versions: Vec<(String, String)>,
    /// UTC time of the run.
    pub measured_at: String,
    /// The command that produced it.
    pub command: String,
    /// Whether the short smoke settings were used.
    pub quick: bool,
    /// Compute figures.
    pub compute: Option<compute::Compute>,
    /// DDS figures.
    pub dds: Option<dds::Dds>,
    /// Verifier figures.
    pub verifier: Option<verifier::Verifier>,
    /// Recorder figures.
    pub recorder: Option<recorder::Recorder>,
    /// Pipeline figures.
    pub pipeline: Option<pipeline::Pipeline>,
    /// Certifier figures.
    pub certify: Option<certify::Certify>,
    /// Certification over DDS by verifier processes.
    pub verifiers: Option<verifiers::Verifiers>,
    /// DDS Security against plain.
    pub security: Option<security::Security>,
    /// The Python vector environment against the batch simulator.
    pub python: Option<python::PythonEnv>,
    /// The targets.
    pub targets: Vec<Target>,
}

fn targets(r: &Report) -> Vec<Target> {
    let mut t = Vec::new();
    if let Some(d) = &r.dds {
        if let Some(run) = d.runs.iter().find(|x| x.envs == 256) {
            t.push(Target {
                what: "DDS pipeline at batch 256".into(),
                goal: "at least half of the in-process steps/s",
                measured: format!("{:.1}% of in-process", 100.0 * run.ratio),
                met: run.ratio >= 0.5,
            });
        }
        let reference = d.ddsperf.as_ref().ok().and_then(|p| p.iter().find(|p| p.envs == 1));
        let spinning = format!(
            "simulator-actor round trip p50 (batch 1), pong_sim with `spin_wait_us:={}`",
            d.spin_wait_us
        );
        for (what, runs) in [
            ("simulator-actor round trip p50 (batch 1), the nodes' defaults".to_string(), &d.runs),
            (spinning, &d.spinning),
        ] {
            if let (Some(s), Some(p)) = (runs.iter().find(|x| x.envs == 1), reference) {
                let ratio = s.round_trip_us.p50 as f64 / p.p50_us;
                t.push(Target {
                    what,
                    goal: "within 2x of ddsperf's",
                    measured: format!(
                        "{} us, {ratio:.1}x ddsperf's {:.0} us",
                        s.round_trip_us.p50, p.p50_us
                    ),
                    met: ratio <= 2.0,
                });
            }
        }
    }
    if let Some(c) = &r.compute {
        t.push(Target {
            what: "forward pass at batch 256".into(),
            goal: "at least half of the measured peak",
            measured: format!(
                "{:.1} of {:.1} GFLOP/s ({:.0}%)",
                c.forward_batch_gflops,
                c.peak_gflops,
                100.0 * c.forward_batch_of_peak
            ),
            met: c.forward_batch_of_peak >= 0.5,
        });
    }
    if let Some(p) = &r.python {
        t.push(Target {
            what: format!("`fmrl.make_vector_env({})` stepped from Python", p.envs),
            goal: "at least half of the Rust batch simulator's steps/s",
            measured: format!("{:.1}% of the Rust rate", 100.0 * p.ratio),
            met: p.ratio >= 0.5,
        });
    }
    if let Some(v) = &r.verifier {
        t.push(Target {
            what: "verification of all of D".into(),
            goal: "under 60 s on 2 cores, no query unknown",
            measured: format!(
                "{:.1} s for {} queries, {} unknown",
                v.full_wall_seconds, v.queries, v.full.unknown
            ),
            met: v.full_wall_seconds < 60.0 && v.full.unknown == 0,
        });
    }
    if let Some(rec) = &r.recorder {
        t.push(Target {
            what: "recorder at the pipeline's full rate".into(),
            goal: "under 5% of one core, none dropped",
            measured: format!(
                "{:.1}% of one core at {:.0} messages/s, {} serves dropped (with discovery on localhost only: {:.1}%, {} dropped)",
                100.0 * rec.cpu_of_one_core,
                rec.messages_per_s,
                rec.dropped,
                100.0 * rec.localhost_cpu_of_one_core,
                rec.localhost_dropped
            ),
            met: rec.cpu_of_one_core < 0.05 && rec.dropped == 0,
        });
    }
    if let Some(p) = &r.pipeline {
        t.push(Target {
            what: "the whole pipeline against the same work in one process".into(),
            goal: "at most 1.5x the in-process wall time",
            measured: format!(
                "{:.0} s against {:.0} s, {:.2}x",
                p.wall_seconds, p.in_process.wall_seconds, p.wall_ratio
            ),
            met: p.wall_ratio <= 1.5,
        });
        t.push(Target {
            what: "`fmrl launch` with the parameters file, from a built tree".into(),
            goal: "a certificate covering the serve space (the learner's rule: nothing failing, at most its open bound open) within 10 minutes",
            measured: format!(
                "{:.0} s; {}",
                p.wall_seconds,
                match (p.certified_fraction, p.open_fraction, p.failing) {
                    (Some(c), Some(o), Some(f)) =>
                        format!("{c:.4} of S certified, {f} failing boxes, {o:.2e} open"),
                    _ => "no certificate".into(),
                }
            ),
            met: p.covers && p.wall_seconds <= 600.0,
        });
    }
    if let Some(c) = &r.certify {
        let w = &c.whole;
        t.push(Target {
            what: format!("certification of all of the serve space, {}", c.whole.subject),
            goal: "open fraction at most 1e-6 within 10 minutes on 2 cores",
            measured: format!(
                "{}; {:.3e} of S decided in {:.0} s ({:.3e} certified, {:.3e} failing){}",
                match c.whole_open_target_seconds {
                    Some(at) => format!("at most 1e-6 of S undecided after {at:.0} s"),
                    None => "more than 1e-6 of S undecided throughout".into(),
                },
                w.decided_fraction,
                w.seconds,
                w.certified_fraction,
                w.failing_fraction,
                if w.timed_out { ", stopped by the time limit" } else { "" }
            ),
            met: c.whole_open_target_seconds.is_some(),
        });
    }
    t
}

/// Versions of the measured dependencies, from Cargo.lock and dpkg.
fn versions() -> Vec<(String, String)> {
    let lock = ["Cargo.lock", "../Cargo.lock", "../../Cargo.lock"]
        .iter()
        .find_map(|p| std::fs::read_to_string(p).ok())
        .unwrap_or_default();
    let mut out = vec![("rustc".to_string(), crate::machine::rustc_version())];
    for name in ["rustdds", "ros2-client", "z3", "z3-sys", "mcap", "ndarray", "multiversion"] {
        let needle = format!("name = \"{name}\"\nversion = \"");
        if let Some(i) = lock.find(&needle) {
            let rest = &lock[i + needle.len()..];
            out.push((name.into(), rest[..rest.find('"').unwrap_or(0)].to_string()));
        }
    }
    for package in ["libz3-4", "cyclonedds-tools"] {
        let v = std::process::Command::new("dpkg-query")
            .args(["-W", "-f", "${Version}", package])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).to_string());
        out.push((format!("{package} (Debian)"), v.unwrap_or_else(|| "not installed".into())));
    }
    out
}

/// The region the certifier section times (also run to the end by `fmrl experiment
/// certification`).
pub fn certify_region() -> fmrl_core::certify::ServeBox {
    certify::REGION
}

/// Runs `fmrl bench`.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let domain = match args.domain_id {
        Some(d) if d <= 232 => d,
        Some(d) => anyhow::bail!("--domain-id {d} is not a ROS domain (0 to 232)"),
        None => 100 + (std::process::id() % 100) as u16,
    };
    let policy = load_policy(&args.policy)?;
    let wants = |s: Section| args.sections.contains(&s);
    let temp = tempfile_dir()?;
    let work = args.work_dir.clone().unwrap_or_else(|| temp.clone());
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    let needs_nodes = wants(Section::Dds) || wants(Section::Recorder) || wants(Section::Security);
    let bin = if needs_nodes { Some(super::launch::node_dir()?) } else { None };
    let command: Vec<String> = std::env::args().skip(1).collect();
    let mut report = Report {
        machine: crate::machine::describe(),
        versions: versions(),
        measured_at: crate::machine::now_utc(),
        command: format!("fmrl {}", command.join(" ")),
        quick: args.quick,
        compute: None,
        dds: None,
        verifier: None,
        recorder: None,
        pipeline: None,
        certify: None,
        verifiers: None,
        security: None,
        python: None,
        targets: Vec::new(),
    };
    if wants(Section::Compute) {
        tracing::info!("compute: simulator, forward pass, FMA peak");
        report.compute = Some(compute::run(&policy, args.quick)?);
    }
    if wants(Section::Python) {
        report.python = Some(python::run(&args.python, args.quick)?);
    }
    if let (true, Some(bin)) = (wants(Section::Dds), &bin) {
        let policy_file = std::fs::canonicalize(&args.policy)?;
        report.dds = Some(dds::run(
            bin,
            &policy,
            &policy_file,
            &args.batch_sizes,
            args.quick,
            domain,
            &work,
        )?);
    }
    if let (true, Some(bin)) = (wants(Section::Security), &bin) {
        let policy_file = std::fs::canonicalize(&args.policy)?;
        report.security =
            Some(security::run(bin, &policy_file, &args.batch_sizes, args.quick, domain, &work)?);
    }
    if wants(Section::Verifier) {
        let dataset = fmrl_core::dataset::Dataset::load(
            &args.dataset,
            &fmrl_core::pong::PongConfig::default(),
        )
        .with_context(|| format!("cannot load dataset '{}'", args.dataset.display()))?;
        report.verifier =
            Some(verifier::run(&policy, &dataset, args.verifier_sample, args.sample_timeout_ms)?);
    }
    if let (true, Some(bin)) = (wants(Section::Recorder), &bin) {
        let policy_file = std::fs::canonicalize(&args.policy)?;
        tracing::info!("recorder at the pipeline's full rate");
        report.recorder = Some(recorder::run(bin, &policy_file, args.quick, domain, &work)?);
    }
    if wants(Section::Pipeline) {
        report.pipeline = Some(pipeline::run(&work.join("pipeline"), domain, &args.launch_args)?);
    }
    if wants(Section::Certify) {
        // The target is about the policy a run ends with: the launch's, when it ran.
        let launched = work.join("pipeline").join("learner").join("final.fmrlpol");
        let (whole_file, whole_name) = match report.pipeline {
            Some(_) => (launched, "the launch's final policy".to_string()),
            None => (args.policy.clone(), format!("`{}`", args.policy.display())),
        };
        let whole_policy = load_policy(&whole_file)?;
        report.certify = Some(certify::run(&policy, &whole_policy, &whole_name, args.quick)?);
    }
    if wants(Section::Verifiers) {
        let policy_file = std::fs::canonicalize(&args.policy)?;
        report.verifiers = Some(verifiers::run(&policy, &policy_file, args.quick, domain, &work)?);
    }
    report.targets = targets(&report);
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&temp);
    }
    if args.out.as_os_str() != "-" {
        std::fs::write(&args.out, markdown::render(&report))
            .with_context(|| format!("cannot write {}", args.out.display()))?;
        tracing::info!(out = %args.out.display(), "report written");
    }
    if args.json {
        return print_json(&report);
    }
    for t in &report.targets {
        println!(
            "{} {}: {} (goal: {})",
            if t.met { "met   " } else { "MISSED" },
            t.what,
            t.measured,
            t.goal
        );
    }
    Ok(())
}

/// A fresh directory under the system's temporary directory.
fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("fmrl-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}
