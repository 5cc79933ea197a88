//! `fmrl diagnose`, `fmrl train dagger` and `fmrl experiment sample-efficiency` as users run
//! them: a missed serve is diagnosed into labels, trajectory files that are not failures of this
//! simulator are refused with the reason, and the experiment writes its table, JSON and plots.

use std::path::{Path, PathBuf};

mod common;
use common::{error_line, fmrl, json};

/// A poor policy (a short REINFORCE run) in `dir`.
fn poor_policy(dir: &Path) -> PathBuf {
    let path = dir.join("poor.fmrlpol");
    json(&fmrl(&[
        "train",
        "reinforce",
        "--steps",
        "300000",
        "--out",
        path.to_str().unwrap(),
        "--eval-serves",
        "0",
        "--json",
    ]));
    path
}

#[test]
fn a_missed_serve_is_diagnosed_from_its_seed_and_from_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let policy = poor_policy(dir.path());
    let p = policy.to_str().unwrap();
    let eval = json(&fmrl(&["eval", "--policy", p, "--serves", "200", "--json"]));
    let seed = eval["first_missed_seeds"][0].as_u64().expect("the poor policy misses").to_string();
    let traj = dir.path().join("failure.json");
    let labels = dir.path().join("labels.jsonl");
    let from_seed = json(&fmrl(&[
        "diagnose",
        "--policy",
        p,
        "--seed",
        &seed,
        "--json",
        "--trajectory-out",
        traj.to_str().unwrap(),
        "--labels-out",
        labels.to_str().unwrap(),
    ]));
    let from_file =
        json(&fmrl(&["diagnose", "--policy", p, "--trajectory", traj.to_str().unwrap(), "--json"]));
    assert_eq!(from_seed["labels"], from_file["labels"]);
    assert_eq!(from_seed["correction"], from_file["correction"]);
    let n = from_seed["labels"].as_array().unwrap().len();
    let text = std::fs::read_to_string(&labels).unwrap();
    assert_eq!(text.lines().count(), n + 1, "header plus one line per label");
    assert!(from_seed["cost"]["smt_checks"].as_u64().unwrap() > 0);
}

#[test]
fn trajectories_that_are_not_failures_of_this_simulator_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let policy = poor_policy(dir.path());
    let p = policy.to_str().unwrap();
    let eval = json(&fmrl(&["eval", "--policy", p, "--serves", "200", "--json"]));
    let seed = eval["first_missed_seeds"][0].as_u64().unwrap().to_string();
    let traj = dir.path().join("failure.json");
    json(&fmrl(&[
        "diagnose",
        "--policy",
        p,
        "--seed",
        &seed,
        "--json",
        "--trajectory-out",
        traj.to_str().unwrap(),
    ]));
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&traj).unwrap()).unwrap();
    let write = |name: &str, value: &serde_json::Value| {
        let path = dir.path().join(name);
        std::fs::write(&path, serde_json::to_string(value).unwrap()).unwrap();
        path
    };
    let diagnose = |path: &Path| {
        error_line(&fmrl(&["diagnose", "--policy", p, "--trajectory", path.to_str().unwrap()]))
    };

    let mut longer = original.clone();
    longer["actions"] = format!("{}S", original["actions"].as_str().unwrap()).into();
    assert!(diagnose(&write("longer.json", &longer)).contains("does not match the simulator"));
    let mut shorter = original.clone();
    let actions = original["actions"].as_str().unwrap();
    shorter["actions"] = actions[..actions.len() - 1].into();
    assert!(diagnose(&write("shorter.json", &shorter)).contains("does not match the simulator"));
    // Start the same ball with the paddle right under its landing point: the serve is returned.
    let mut returned = original.clone();
    returned["actions"] = "S".repeat(actions.len()).into();
    let landing = replay_landing_x(&original);
    returned["initial_state"]["paddle_x"] = landing.clamp(0.05, 0.95).into();
    assert!(diagnose(&write("returned.json", &returned)).contains("does not end in a failure"));
    let mut bad_letter = original.clone();
    bad_letter["actions"] = "LSX".into();
    assert!(diagnose(&write("letter.json", &bad_letter)).contains("expected L, S or R"));
    let garbage = dir.path().join("garbage.json");
    std::fs::write(&garbage, "{ not json").unwrap();
    assert!(diagnose(&garbage).contains("not a valid trajectory file"));
    assert!(error_line(&fmrl(&["diagnose", "--policy", p, "--trajectory", "/no/such/file"]))
        .contains("No such file"));
}

/// Where the ball of a trajectory file crosses the paddle line, by the game's rules
/// (constant velocity, mirror reflection at x = 0 and x = 1), computed independently here.
fn replay_landing_x(trajectory: &serde_json::Value) -> f64 {
    let s = &trajectory["initial_state"];
    let (mut x, mut y) = (s["ball_x"].as_f64().unwrap(), s["ball_y"].as_f64().unwrap());
    let (mut vx, vy) = (s["ball_vx"].as_f64().unwrap(), s["ball_vy"].as_f64().unwrap());
    while y > 0.0 {
        x += vx;
        if x < 0.0 {
            x = -x;
            vx = -vx;
        } else if x > 1.0 {
            x = 2.0 - x;
            vx = -vx;
        }
        y += vy;
    }
    x
}

/// `fmrl train dagger --init init --out out` with `extra` arguments.
fn dagger(init: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let (init, out) = (init.to_str().unwrap(), out.to_str().unwrap());
    let args = ["train", "dagger", "--init", init, "--out", out];
    fmrl(&[&args[..], extra].concat())
}

#[test]
fn dagger_repairs_a_poor_policy_and_writes_d() {
    let dir = tempfile::tempdir().unwrap();
    let policy = poor_policy(dir.path());
    let out = dir.path().join("dagger.fmrlpol");
    let d = dir.path().join("d.jsonl");
    let report = json(&dagger(
        &policy,
        &out,
        &[
            "--dataset-out",
            d.to_str().unwrap(),
            "--max-iterations",
            "3",
            "--validation-serves",
            "1000",
            "--eval-serves",
            "1000",
            "--json",
        ],
    ));
    let labels = report["totals"]["labels"].as_u64().unwrap();
    assert!(labels > 0 && labels <= 5000);
    assert!(report["held_out"]["misses"].as_u64().unwrap() < 1000);
    assert_eq!(std::fs::read_to_string(&d).unwrap().lines().count() as u64, labels + 1);
    assert!(out.exists());
    let bad = error_line(&dagger(&d, &out, &[]));
    assert!(bad.contains("magic"), "{bad}");
    // In a stricter game, and a margin that leaves no game to play.
    let strict = json(&dagger(
        &policy,
        &out,
        &[
            "--max-iterations",
            "2",
            "--validation-serves",
            "500",
            "--eval-serves",
            "0",
            "--catch-margin",
            "0.03",
            "--json",
        ],
    ));
    assert_eq!(strict["catch_margin"].as_f64(), Some(0.03));
    assert!(strict["totals"]["labels"].as_u64().unwrap() > 0);
    let too_wide = error_line(&dagger(&policy, &out, &["--catch-margin", "0.045"]));
    assert!(too_wide.contains("catch_margin") && too_wide.contains("at most"), "{too_wide}");
}

#[test]
fn the_experiment_writes_its_table_json_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("docs");
    // PPO and DQN results as `fmrl experiment baselines` leaves them: RESULTS.md shows them.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("baselines.json"), baselines_fixture().to_string()).unwrap();
    let result = json(&fmrl(&[
        "experiment",
        "sample-efficiency",
        "--budgets",
        "2e5,1e6",
        "--dagger-init-steps",
        "1e6",
        "--max-labels",
        "300",
        "--held-out-serves",
        "500",
        "--out-dir",
        out.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(result["reinforce"].as_array().unwrap().len(), 2);
    assert!(!result["dagger"].as_array().unwrap().is_empty());
    assert!(result["dagger_totals"]["labels"].as_u64().unwrap() <= 300);
    // Every total is the sum of its parts: the returned policy is charged with the warm-up and
    // every tick DAgger simulated, the clean rollout that ended it included.
    let totals = &result["dagger_totals"];
    let part = |k: &str| totals[k].as_u64().unwrap();
    let returned = &result["dagger_returned"];
    assert_eq!(
        returned["simulator_steps"].as_u64().unwrap(),
        result["dagger_init"]["simulator_steps"].as_u64().unwrap()
            + part("rollout_steps")
            + part("diagnosis_steps")
            + part("validation_steps"),
        "{result}"
    );
    assert_eq!(returned["labels"], totals["labels"]);
    let last = result["dagger"].as_array().unwrap().last().unwrap();
    assert!(last["simulator_steps"].as_u64() <= returned["simulator_steps"].as_u64());
    for file in ["RESULTS.md", "sample-efficiency.json", "learning-curve.svg", "learning-curve.png"]
    {
        assert!(out.join(file).metadata().unwrap().len() > 100, "{file}");
    }
    let md = std::fs::read_to_string(out.join("RESULTS.md")).unwrap();
    assert!(md.contains("| DAgger + diagnosis") && md.contains("--budgets 200000,1000000"));
    // Each baseline's best checkpoint is a row of the table, and a certificate with failing
    // boxes is called what it is.
    assert!(md.contains("| PPO (stable-baselines3, rl-zoo CartPole settings), its best checkpoint of 2.00e5 steps | 0 | 1.50e5 | 1.50e5 | 4 | 0.80% |"), "{md}");
    assert!(md.contains("| DQN (stable-baselines3, sb3 defaults settings)"), "{md}");
    assert!(md.contains("## PPO and DQN") && md.contains("not a certified policy"), "{md}");
    // A baselines file that is not one is refused before any training.
    std::fs::write(out.join("baselines.json"), "{\"runs\": 3}").unwrap();
    let refused =
        error_line(&fmrl(&["experiment", "sample-efficiency", "--out-dir", out.to_str().unwrap()]));
    assert!(
        refused.contains("baselines.json") && refused.contains("not a result of fmrl.baselines"),
        "{refused}"
    );
    std::fs::remove_file(out.join("baselines.json")).unwrap();
    let png = std::fs::read(out.join("learning-curve.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // The curve again from the JSON, by `fmrl plot learning`, which reports what it wrote.
    let again = dir.path().join("again");
    let input = out.join("sample-efficiency.json");
    let args = ["plot", "learning", "--input", input.to_str().unwrap(), "--out"];
    let written = json(&fmrl(&[&args[..], &[again.to_str().unwrap(), "--json"]].concat()));
    let files = written["written"].as_array().unwrap();
    assert_eq!(files.len(), 2, "{written}");
    assert!(files.iter().all(|f| Path::new(f.as_str().unwrap()).exists()), "{written}");
    let bad = error_line(&fmrl(&[
        "experiment",
        "sample-efficiency",
        "--budgets",
        "1e6,2e5",
        "--out-dir",
        out.to_str().unwrap(),
    ]));
    assert!(bad.contains("ascending"), "{bad}");
    let no_python = error_line(&fmrl(&[
        "experiment",
        "baselines",
        "--python",
        "/nonexistent/python",
        "--out-dir",
        out.to_str().unwrap(),
    ]));
    assert!(no_python.contains("setup-baselines.sh"), "{no_python}");
}

/// A small `baselines.json` in the format `python -m fmrl.baselines` writes.
fn baselines_fixture() -> serde_json::Value {
    let point = |steps: u64, misses: u64| {
        serde_json::json!({"env_steps": steps, "misses": misses, "miss_rate": misses as f64 / 500.0,
                           "seconds": 1.0, "torch_agreement": 1.0})
    };
    let cert = serde_json::json!({"file": "docs/x.cert.jsonl", "boxes": 10, "certified_fraction": 0.5,
                                  "failing": 3, "failing_fraction": 0.1, "open_fraction": 0.4, "seconds": 5.0});
    serde_json::json!({
        "command": "python -m fmrl.baselines --out docs/baselines.json",
        "versions": {"torch": "2.15.0", "stable-baselines3": "2.9.2"},
        "seed": 0, "held_out_serves": 500, "seconds": 60.0,
        "sweep": [{"algorithm": "PPO", "setting": "rl-zoo CartPole", "budget": 10000, "best": point(10000, 90), "seconds": 3.0}],
        "runs": [
            {"algorithm": "PPO", "setting": "rl-zoo CartPole", "budget": 200000, "seconds": 30.0,
             "curve": [point(10000, 90), point(150000, 4), point(200000, 6)], "best": point(150000, 4),
             "policy": "docs/ppo.fmrlpol", "certificate": cert.clone()},
            {"algorithm": "DQN", "setting": "sb3 defaults", "budget": 100000, "seconds": 40.0,
             "curve": [point(100000, 50)], "best": point(100000, 50),
             "policy": "docs/dqn.fmrlpol", "certificate": cert}
        ]
    })
}

#[test]
fn verification_commands_refuse_bad_input_and_report_verdicts() {
    let dir = tempfile::tempdir().unwrap();
    let policy = poor_policy(dir.path());
    let p = policy.to_str().unwrap();
    let eval = json(&fmrl(&["eval", "--policy", p, "--serves", "300", "--json"]));
    let seed = eval["first_missed_seeds"][0].as_u64().unwrap().to_string();
    let d = dir.path().join("d.jsonl");
    let ds = d.to_str().unwrap();
    json(&fmrl(&["diagnose", "--policy", p, "--seed", &seed, "--json", "--labels-out", ds]));
    let report = json(&fmrl(&["verify", "--policy", p, "--dataset", ds, "--json"]));
    let s = &report["summary"];
    let answered =
        ["robust_by_bounds", "robust_by_smt", "genuine", "benign", "float_artifacts", "unknown"]
            .iter()
            .map(|k| s[*k].as_u64().unwrap())
            .sum::<u64>();
    assert_eq!(answered, s["queries"].as_u64().unwrap());
    assert!(
        report["timing"]["p95_seconds"].as_f64().unwrap()
            >= report["timing"]["median_seconds"].as_f64().unwrap()
    );

    // --fail-on: the report is printed either way; the exit status is 1 exactly when the run
    // found what was named. A wide box makes the poor policy act otherwise somewhere.
    let wide = ["verify", "--policy", p, "--dataset", ds, "--eta", "0.3", "--json"];
    let found = json(&fmrl(&wide))["summary"].clone();
    let counterexamples = ["genuine", "benign", "float_artifacts"]
        .iter()
        .map(|k| found[*k].as_u64().unwrap())
        .sum::<u64>();
    assert!(counterexamples > 0, "a box of radius 0.3 holds a counterexample: {found}");
    for (finding, count) in [
        ("counterexample", counterexamples),
        ("genuine", found["genuine"].as_u64().unwrap()),
        ("unknown", found["unknown"].as_u64().unwrap()),
    ] {
        let out = fmrl(&[&wide[..], &["--fail-on", finding]].concat());
        let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(printed["summary"]["queries"], found["queries"], "{finding}");
        if count > 0 {
            let line = error_line(&out);
            assert_eq!(out.status.code(), Some(1), "{finding}: {line}");
            assert!(line.contains(&format!("{count} ")) && line.contains("--fail-on"), "{line}");
        } else {
            assert!(out.status.success(), "{finding}: nothing found, yet it failed");
        }
    }
    let out = fmrl(&["verify", "--policy", p, "--dataset", ds, "--fail-on", "everything"]);
    assert_eq!(out.status.code(), Some(2), "an unknown finding is a usage error");

    // The exports report what they wrote.
    let model = dir.path().join("p.onnx");
    let written = json(&fmrl(&[
        "export",
        "onnx",
        "--policy",
        p,
        "--out",
        model.to_str().unwrap(),
        "--batch",
        "1",
        "--json",
    ]));
    assert_eq!(written["batch"], "1");
    assert!(model.exists());
    let vnn = dir.path().join("vnn");
    let vnn_dir = vnn.to_str().unwrap();
    let args = ["export", "vnnlib", "--policy", p, "--dataset", ds, "--out-dir", vnn_dir, "--json"];
    let written = json(&fmrl(&args));
    let instances = std::fs::read_to_string(vnn.join("instances.csv")).unwrap();
    assert_eq!(written["properties"].as_u64().unwrap(), instances.lines().count() as u64);
    assert!(vnn.join("policy.onnx").exists() && vnn.join("policy_batch.onnx").exists());

    for eta in ["0", "-0.1", "NaN", "inf"] {
        let e = error_line(&fmrl(&["verify", "--policy", p, "--dataset", ds, "--eta", eta]));
        assert!(e.contains("eta"), "{eta}: {e}");
    }
    let e = error_line(&fmrl(&["verify", "--policy", p, "--dataset", ds, "--dims", "ball_z"]));
    assert!(e.contains("unknown dimension 'ball_z'"), "{e}");
    let text = std::fs::read_to_string(&d).unwrap();
    let wide = dir.path().join("wide.jsonl");
    std::fs::write(&wide, text.replace("\"obs_dim\":5", "\"obs_dim\":6")).unwrap();
    let e = error_line(&fmrl(&["verify", "--policy", p, "--dataset", wide.to_str().unwrap()]));
    assert!(e.contains("6 dimensions"), "{e}");
    let e = error_line(&fmrl(&["repair", "--policy", ds, "--dataset", ds, "--out", "x.fmrlpol"]));
    assert!(e.contains("cannot load policy"), "{e}");
    let e = error_line(&fmrl(&[
        "export",
        "vnnlib",
        "--policy",
        p,
        "--dataset",
        ds,
        "--eta",
        "-1",
        "--out-dir",
        "x",
    ]));
    assert!(e.contains("eta"), "{e}");
}

/// `fmrl plot run` draws a run's learning curve from the metrics its learner wrote, and
/// refuses a file that is not one, or one with nothing to draw, saying so.
#[test]
fn a_runs_learning_curve_is_drawn_from_its_metrics() {
    use fmrl_core::pipeline::metrics::{Metric, MetricRecord};
    use fmrl_core::pipeline::IterationRecord;
    use fmrl_core::reinforce::UpdateStats;
    let dir = tempfile::tempdir().unwrap();
    let update = |n: u64| {
        Metric::ReinforceUpdate(UpdateStats {
            update: n,
            env_steps: 6000 * n,
            episodes: 100 * n,
            batch_miss_rate: 0.5 / n as f64,
            loss: 0.1,
            mean_return: 0.0,
        })
    };
    let iteration = |n: usize| {
        Metric::DaggerIteration(IterationRecord {
            iteration: n,
            policy_version: 10 + n as u64,
            serves: 1000,
            failures: 10 / n,
            undiagnosed: 0,
            labels_total: 50 * n,
            validation_misses: 3,
        })
    };
    let metrics = [update(1), update(2), iteration(1), iteration(2)]
        .into_iter()
        .enumerate()
        .map(|(i, metric)| {
            let index = match &metric {
                Metric::ReinforceUpdate(u) => u.update,
                Metric::DaggerIteration(it) => it.iteration as u64,
                _ => unreachable!(),
            };
            let record = MetricRecord { unix_s: i as f64, index, metric };
            serde_json::to_string(&record).unwrap() + "\n"
        })
        .collect::<String>();
    let file = dir.path().join("metrics.jsonl");
    std::fs::write(&file, &metrics).unwrap();
    let written = json(&fmrl(&["plot", "run", "--metrics", file.to_str().unwrap(), "--json"]));
    let files: Vec<&str> =
        written["written"].as_array().unwrap().iter().filter_map(|f| f.as_str()).collect();
    let beside = |ext: &str| dir.path().join(format!("learning-curve.{ext}"));
    assert_eq!(files, [beside("svg").to_str().unwrap(), beside("png").to_str().unwrap()]);
    let svg = std::fs::read_to_string(beside("svg")).unwrap();
    assert!(svg.contains("2 updates") && svg.contains("2 iterations"), "the legend counts them");
    let garbled = dir.path().join("garbled.jsonl");
    std::fs::write(&garbled, format!("{metrics}not json\n{metrics}")).unwrap();
    let e = error_line(&fmrl(&["plot", "run", "--metrics", garbled.to_str().unwrap()]));
    assert!(e.contains("line 5") && e.contains("metrics.jsonl"), "{e}");
    let empty = dir.path().join("empty.jsonl");
    std::fs::write(&empty, "").unwrap();
    let e = error_line(&fmrl(&["plot", "run", "--metrics", empty.to_str().unwrap()]));
    assert!(e.contains("nothing to draw"), "{e}");
}
