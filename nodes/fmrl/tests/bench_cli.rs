//! `fmrl bench` in its quick form: every section runs against the real peers (node processes
//! over DDS on a private domain, ddsperf, Z3, the recorder, MCAP), reports figures that make
//! sense and the targets it checked, and writes BENCHMARKS-style Markdown. It does not judge
//! speed (the machines are shared); it checks that the measurements are taken and are whole:
//! nothing the recorder was sent is missing, every round trip was counted.

mod common;

use std::path::PathBuf;

use common::{error_line, fmrl, json};

fn fmrl_in(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_fmrl"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("fmrl runs")
}

fn artefact(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/verification").join(name);
    p.display().to_string()
}

#[test]
fn the_quick_bench_measures_every_section_but_the_pipeline() {
    let tmp = tempfile::tempdir().unwrap();
    let md = tmp.path().join("BENCHMARKS.md");
    let (policy, dataset) = (artefact("dagger.fmrlpol"), artefact("dataset.jsonl"));
    // From the repository, where the certify-only launch finds its parameters file.
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = fmrl_in(
        &repo,
        &[
            "bench",
            "--quick",
            "--sections",
            "compute,dds,security,verifier,recorder,certify,verifiers",
            "--batch-sizes",
            "1,16",
            "--verifier-sample",
            "3",
            "--sample-timeout-ms",
            "1000",
            "--policy",
            &policy,
            "--dataset",
            &dataset,
            "--domain-id",
            "217",
            "--out",
            md.to_str().unwrap(),
            "--json",
        ],
    );
    let r = json(&out);

    let c = &r["compute"];
    for key in
        ["peak_gflops", "sim_single_ticks_per_s", "forward_single_per_s", "forward_batch_per_s"]
    {
        assert!(c[key].as_f64().unwrap() > 0.0, "{key}: {c}");
    }
    let parameters = fmrl_core::policy::Policy::load(std::path::Path::new(&policy))
        .unwrap()
        .net
        .parameter_count();
    assert_eq!(c["forward_flops"].as_u64().unwrap(), 2 * parameters as u64);

    // The pair plain and secured at each batch size, every round trip counted both ways.
    let secured = r["security"]["runs"].as_array().unwrap();
    assert_eq!(secured.len(), 2, "{}", r["security"]);
    for run in secured {
        for key in ["plain_steps_per_s", "secured_steps_per_s", "ratio", "secured_setup_s"] {
            assert!(run[key].as_f64().unwrap() > 0.0, "{key}: {run}");
        }
        for key in ["plain_round_trip_us", "secured_round_trip_us"] {
            assert!(run[key]["samples"].as_u64().unwrap() > 0, "{key}: {run}");
        }
    }
    // The recorder plain and secured: nothing lost either way, its CPU measured both ways.
    let sec_rec = &r["security"]["recorder"];
    assert_eq!(sec_rec["plain_dropped"], 0, "{sec_rec}");
    assert_eq!(sec_rec["secured_dropped"], 0, "the secured recorder lost trajectories: {sec_rec}");
    for key in ["plain_cpu_of_one_core", "secured_cpu_of_one_core", "secured_messages_per_s"] {
        assert!(sec_rec[key].as_f64().unwrap() > 0.0, "{key}: {sec_rec}");
    }
    let runs = r["dds"]["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    // The same sizes again with pong_sim busy-waiting for its answers.
    let spinning = r["dds"]["spinning"].as_array().unwrap();
    assert_eq!(
        spinning.iter().map(|x| &x["envs"]).collect::<Vec<_>>(),
        runs.iter().map(|x| &x["envs"]).collect::<Vec<_>>()
    );
    assert!(r["dds"]["spin_wait_us"].as_u64().unwrap() > 0);
    for run in runs.iter().chain(spinning) {
        let ticks = run["ticks"].as_u64().unwrap();
        assert!(ticks > 0, "{run}");
        // One round trip per batch step: each games-per-batch step is counted once.
        let samples = run["round_trip_us"]["samples"].as_u64().unwrap();
        let envs = run["envs"].as_u64().unwrap();
        assert!(samples >= ticks / envs && samples <= ticks, "{run}");
        assert!(run["round_trip_us"]["p50"].as_u64().unwrap() > 0, "{run}");
        assert!(run["in_process_steps_per_s"].as_f64().unwrap() > 0.0);
    }
    let perf = r["dds"]["ddsperf"]["Ok"].as_array().unwrap_or_else(|| {
        panic!("ddsperf did not run (scripts/setup-bench.sh installs it): {}", r["dds"]["ddsperf"])
    });
    assert!(perf.iter().all(|p| p["round_trips"].as_u64().unwrap() > 0), "{perf:?}");

    let v = &r["verifier"];
    let d = fmrl_core::dataset::Dataset::load(
        std::path::Path::new(&dataset),
        &fmrl_core::pong::PongConfig::default(),
    )
    .unwrap();
    assert_eq!(v["full"]["queries"].as_u64().unwrap(), d.len() as u64);
    assert_eq!(v["sample"].as_array().unwrap().len(), 2);
    assert_eq!(v["sample"][0]["summary"]["queries"], 3);

    let rec = &r["recorder"];
    assert!(rec["published"].as_u64().unwrap() > 0);
    assert_eq!(rec["dropped"], 0, "the recorder lost trajectories: {rec}");
    assert_eq!(rec["recorded"], rec["published"]);
    assert_eq!(rec["localhost_dropped"], 0, "the recorder on localhost lost trajectories: {rec}");
    assert!(rec["raw_mcap_messages_per_s"].as_f64().unwrap() > 0.0);

    let cert = &r["certify"];
    let runs = cert["runs"].as_array().unwrap();
    assert_eq!(
        runs.len(),
        7,
        "two thread counts, the other method, three widths, the oracle: {cert}"
    );
    let methods: Vec<&str> = runs.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert!(methods.contains(&"relational") && methods.contains(&"interval"), "{methods:?}");
    for run in runs.iter().chain(std::iter::once(&cert["whole"])) {
        let parts: f64 =
            ["decided_fraction", "open_fraction"].iter().map(|k| run[k].as_f64().unwrap()).sum();
        assert!((parts - 1.0).abs() < 1e-9, "decided and open make the whole: {run}");
        assert!(run["bound_passes_per_s"].as_f64().unwrap() > 0.0, "{run}");
    }
    // When all of S first had at most 1e-6 undecided: within the budget, and what it leaves
    // open at the end is no more; a run that finished within the budget got there.
    let whole = &cert["whole"];
    match cert["whole_open_target_seconds"].as_f64() {
        Some(at) => {
            assert!(at < cert["whole_limit_seconds"].as_f64().unwrap(), "{cert}");
            assert!(whole["open_fraction"].as_f64().unwrap() <= 1e-6, "{cert}");
        }
        None => assert!(whole["timed_out"].as_bool().unwrap(), "{cert}"),
    }

    // In process on one thread and on every thread, then one certify-only launch of two
    // verifier processes; speed-ups are over the first.
    let runs = r["verifiers"]["runs"].as_array().unwrap();
    let setups: Vec<u64> = runs.iter().map(|r| r["verifiers"].as_u64().unwrap()).collect();
    assert_eq!(setups, [0, 0, 2], "{runs:?}");
    assert_eq!(runs[0]["speedup"].as_f64().unwrap(), 1.0);
    for run in runs {
        assert!(run["bound_passes_per_s"].as_f64().unwrap() > 0.0, "{run}");
        assert!(run["boxes_tried"].as_u64().unwrap() > 0, "{run}");
    }
    assert_eq!(runs[2]["checker"], "accepted", "{}", runs[2]);

    let targets = r["targets"].as_array().unwrap();
    let names: Vec<&str> = targets.iter().map(|t| t["what"].as_str().unwrap()).collect();
    for expected in ["forward pass", "round trip", "verification", "recorder", "certification"] {
        assert!(names.iter().any(|n| n.contains(expected)), "no {expected} target in {names:?}");
    }
    assert!(targets.iter().all(|t| t["met"].is_boolean()));

    let text = std::fs::read_to_string(&md).unwrap();
    for heading in [
        "## Targets",
        "## Compute",
        "## DDS",
        "## DDS Security: the pair secured against plain",
        "## Verifier",
        "## Recorder",
        "## Certifier",
        "## Certification by verifier processes",
    ] {
        assert!(text.contains(heading), "{heading} missing from the report");
    }
    assert!(text.contains("Quick run"), "a quick run says so");
}

/// The pipeline section on a small launch: the launch's learner parameters (read back from
/// its report) run again in one process, phase after phase, and the two wall times are set side
/// by side as a ratio and a target.
#[test]
fn the_pipeline_section_sets_a_launch_beside_its_work_in_one_process() {
    let tmp = tempfile::tempdir().unwrap();
    let md = tmp.path().join("BENCHMARKS.md");
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut args = vec!["bench", "--sections", "pipeline", "--domain-id", "218", "--json"];
    args.extend(["--out", md.to_str().unwrap()]);
    for setting in [
        "learner:reinforce_steps=100000",
        "learner:max_iterations=2",
        "learner:serves_per_iteration=2000",
        "learner:validation_serves=500",
        "learner:repair_rounds=0",
        "learner:certify_budget_s=3",
        "learner:certify_task_s=1.5",
    ] {
        args.extend(["--launch-arg", "--set", "--launch-arg", setting]);
    }
    args.extend(["--launch-arg", "--no-record", "--launch-arg", "--held-out-serves"]);
    args.extend(["--launch-arg", "500"]);
    let r = json(&fmrl_in(&repo, &args));
    let p = &r["pipeline"];
    let alone = &p["in_process"];
    let phases = alone["phases"].as_array().unwrap();
    let names: Vec<&str> = phases.iter().map(|ph| ph["phase"].as_str().unwrap()).collect();
    // A certification with failing boxes sends DAgger on, as in the launch.
    let certifications = alone["certifications"].as_u64().unwrap() as usize;
    let mut expected = vec!["reinforce"];
    for _ in 0..certifications {
        expected.extend(["dagger", "verify", "certify"]);
    }
    expected.push("check");
    assert_eq!(names, expected, "{alone}");
    let sum: f64 = phases.iter().map(|ph| ph["seconds"].as_f64().unwrap()).sum();
    assert!((alone["wall_seconds"].as_f64().unwrap() - sum).abs() < 1e-9, "{alone}");
    // The same parameters: the launch's REINFORCE budget, run to the end.
    assert!(alone["reinforce_steps"].as_u64().unwrap() >= 100_000, "{alone}");
    assert_eq!(alone["checker"], "accepted", "{alone}");
    let ratio = p["wall_seconds"].as_f64().unwrap() / alone["wall_seconds"].as_f64().unwrap();
    assert!((p["wall_ratio"].as_f64().unwrap() - ratio).abs() < 1e-9, "{p}");
    assert!(p["certifications"].as_u64().unwrap() >= 1, "{p}");
    // A barely trained policy's certificate covers nothing: the target is missed.
    assert_eq!(p["covers"], false, "{p}");
    let targets = r["targets"].as_array().unwrap();
    let names: Vec<&str> = targets.iter().map(|t| t["what"].as_str().unwrap()).collect();
    for expected in ["in one process", "from a built tree"] {
        assert!(names.iter().any(|n| n.contains(expected)), "no {expected} target in {names:?}");
    }
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(text.contains("### The same work in one process"), "{text}");
}

#[test]
fn bad_bench_arguments_are_refused() {
    let out = fmrl(&["bench", "--sections", "nonsense"]);
    assert_eq!(out.status.code(), Some(2));
    let out = fmrl(&["bench", "--sections", "compute", "--domain-id", "500", "--out", "-"]);
    assert!(error_line(&out).contains("--domain-id 500"));
    let out = fmrl(&["bench", "--policy", "/nonexistent.fmrlpol", "--out", "-"]);
    assert!(error_line(&out).contains("/nonexistent.fmrlpol"));
}
