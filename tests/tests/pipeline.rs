//! The whole pipeline as separate processes over DDS, started by `fmrl launch` on a private
//! domain with the repository's parameters file: a simulator/actor pair, the learner, two
//! diagnosers and two verifiers. DAgger stops on a serve quota played without a miss, or at
//! its iteration or label limit with its best validated version, and both that policy and the
//! final one must miss at most 3 of the 10,000 held-out serves (the stopping rule is
//! statistical: the certificate, not this test, is the proof). The run ends
//! with a verification report, every failure and every verification query handled exactly once
//! (none twice, none lost), and a certificate of the final policy over the serve space that the
//! independent checker accepts. Smaller runs kill one node of each kind with SIGKILL in DAgger,
//! and a verifier in the middle of a certification box: the launcher must restart it and the
//! pipeline still finish, the certificate losing no box and doubling none.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fmrl_e2e::{binary, private_domain};

/// The pipelines of these tests each need both cores: one at a time.
static ONE_PIPELINE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn params_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/fmrl_params.yaml")
}

fn launch(out: &Path, domain: u16, extra: &[&str]) -> Command {
    let mut c = Command::new(binary("fmrl"));
    c.arg("launch")
        .arg("--params-file")
        .arg(params_file())
        .arg("--out")
        .arg(out)
        .args(["--domain-id", &domain.to_string(), "--json", "--time-limit-s", "1200"])
        .args(extra);
    c
}

/// DAgger's stop reason is one it earned. After one certification (none sent DAgger on) it is
/// a clean serve quota or one of DAgger's limits, reached: the nodes' timing decides which
/// version plays which serves, so a run may use all its iterations. After more, the last
/// DAgger iteration was the one a certification's failing serves started.
fn assert_dagger_stop_is_earned(report: &serde_json::Value, certifications: usize) {
    let stop = report["dagger_stop"].as_str().expect("dagger_stop");
    let iterations = report["iterations"].as_array().expect("iterations");
    let dagger = &report["config"]["dagger"];
    if certifications > 1 {
        assert_eq!(stop, "CertificateFailures", "{iterations:?}");
        return;
    }
    match stop {
        "NoFailuresFound" => {}
        "IterationLimit" => assert_eq!(
            iterations.len() as u64,
            dagger["max_iterations"].as_u64().unwrap(),
            "{iterations:?}"
        ),
        "DatasetFull" => assert!(
            report["dagger_totals"]["labels"].as_u64() >= dagger["max_labels"].as_u64(),
            "{}",
            report["dagger_totals"]
        ),
        other => panic!("DAgger stopped for {other} before any certification: {iterations:?}"),
    }
}

#[test]
fn the_pipeline_reaches_a_policy_that_passes_held_out_serves_and_shares_work_exactly_once() {
    let _one = ONE_PIPELINE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let started = Instant::now();
    // Two certifications: the first one's failing boxes send DAgger on once.
    let settings = [
        "--diagnosers",
        "2",
        "--verifiers",
        "2",
        "--set",
        "learner:certify_budget_s=15",
        "--set",
        "learner:certify_rounds=2",
    ];
    let run = launch(dir.path(), private_domain(1), &settings).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "fmrl launch failed:\n{stderr}\nthe nodes' logs end:\n{}",
        fmrl_e2e::log_tails(dir.path(), 25)
    );
    println!("pipeline took {:?}", started.elapsed());
    assert!(!stderr.contains("restarting"), "no node may die in a healthy run:\n{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    println!("{summary}");
    assert_eq!(summary["held_out"]["serves"], 10_000);
    // DAgger hands on a version that played a whole serve quota without a miss and validated
    // no worse than the best, or at a limit the best on validation: with the parameters file's
    // quotas that bounds its miss rate near 3e-5 (95%) when the best validated clean. At that
    // rate 0 or 1 of 10,000 held-out misses is usual; more than 3 would mean the stopping rule
    // let a worse policy through (under 0.4% at that bound).
    for (which, key) in [("DAgger's", "dagger_held_out"), ("the final", "held_out")] {
        let misses = summary[key]["misses"].as_u64().expect("held-out misses");
        assert_eq!(summary[key]["serves"], 10_000);
        assert!(misses <= 3, "{which} policy misses {misses} of 10,000 held-out serves");
    }
    let learner = &summary["learner"];
    assert_eq!(learner["phase"], "done");
    // Wall and CPU per phase, from the launcher's sampling: each phase the learner went through,
    // the simulator and actor busy in the playing phases. A certification with failing boxes
    // sends DAgger on: one more DAgger iteration, verification and certification each time.
    let phases = summary["phases"].as_array().expect("phases in the launch summary");
    let names: Vec<&str> = phases.iter().map(|p| p["phase"].as_str().unwrap()).collect();
    assert_eq!(names[..4], ["reinforce", "dagger", "verify", "certify"], "{phases:?}");
    for again in names[4..].chunks(3) {
        assert_eq!(again, ["dagger", "verify", "certify"], "{phases:?}");
    }
    for p in &phases[..2] {
        assert!(p["wall_seconds"].as_f64().unwrap() > 0.0, "{p}");
        assert!(p["cpu_by_node"]["pong_sim"].as_f64().unwrap() > 0.0, "{p}");
        assert!(p["cpu_by_node"]["learner"].as_f64().unwrap() > 0.0, "{p}");
    }

    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("learner/report.json")).unwrap(),
    )
    .unwrap();
    let certifications = report["certifications"].as_array().unwrap().len();
    assert_eq!(certifications, 1 + names[4..].len() / 3, "{phases:?}");
    assert_dagger_stop_is_earned(&report, certifications);
    assert!(report["dagger_handed_on"].is_string(), "{report}");
    // Every failure the simulator reported was diagnosed once, none twice.
    assert!(report["failures_seen"].as_u64().unwrap() > 0);
    assert_eq!(report["failures_seen"], report["dagger_totals"]["failures"]);
    assert_eq!(report["answered_twice"], 0);
    assert_eq!(report["duplicates"], 0);
    for (topic, missing) in report["missing_sequences"].as_object().unwrap() {
        assert_eq!(missing, 0, "messages lost on {topic}");
    }
    for it in report["iterations"].as_array().unwrap() {
        assert_eq!(it["undiagnosed"], 0, "{it}");
    }
    // Both diagnosers and both verifiers did part of the work.
    let by = report["answers_by_producer"].as_object().unwrap();
    for node in ["/fmrl/diagnoser_0", "/fmrl/diagnoser_1", "/fmrl/verifier_0", "/fmrl/verifier_1"] {
        assert!(
            by.get(node).and_then(|n| n.as_u64()).unwrap_or(0) > 0,
            "{node} did nothing: {by:?}"
        );
    }
    // A verification report: every query of every round answered by exactly one verifier
    // (the learner refuses shares that overlap or miss queries) and every counterexample
    // answered.
    let rounds = report["rounds"].as_array().unwrap();
    assert!(!rounds.is_empty());
    for r in rounds {
        assert_eq!(r["workers"], 2);
        assert_eq!(r["summary"]["queries"], r["queries"], "{r}");
        assert_eq!(r["unanswered"], 0, "{r}");
        assert!(r["queries"].as_u64().unwrap() > 0);
    }
    // DAgger's policy returns most serves: some of S is certified within the budget.
    assert!(check_the_certificate(&summary, dir.path()) > 0.0, "{summary}");
    let map = summary["certificate_map"].as_array().expect("the certificate's map");
    assert_eq!(map.len(), 2, "{map:?}");
    for file in map {
        assert!(Path::new(file.as_str().unwrap()).is_file(), "{file} missing");
    }
    for file in ["final.fmrlpol", "dagger.fmrlpol", "dataset.jsonl", "certificate.jsonl"] {
        assert!(dir.path().join("learner").join(file).is_file(), "{file} missing");
    }
    check_the_metrics(&summary, &report, dir.path());
    let margin = report["config"]["catch_margin"].as_f64().expect("the learner's catch margin");
    check_the_recorded_bag(&dir.path().join("bag"), margin);
}

/// The run's `metrics.jsonl` holds each REINFORCE update, DAgger iteration, verification round
/// and certification of the report once (work redone after a restart replaced), and the
/// launcher drew the learning curve from it.
fn check_the_metrics(summary: &serde_json::Value, report: &serde_json::Value, dir: &Path) {
    use fmrl_core::pipeline::metrics::{read, Metric};
    let file = std::fs::File::open(dir.join("learner/metrics.jsonl")).expect("metrics.jsonl");
    let records = read(std::io::BufReader::new(file)).expect("readable metrics");
    let of = |kind: &str| records.iter().filter(|r| r.metric.kind() == kind).count();
    let len = |key: &str| report[key].as_array().unwrap().len();
    assert_eq!(of("dagger_iteration"), len("iterations"));
    assert_eq!(of("verification_round"), len("rounds"));
    assert_eq!(of("certification"), len("certifications"));
    let updates: Vec<u64> = records
        .iter()
        .filter_map(|r| match &r.metric {
            Metric::ReinforceUpdate(u) => Some(u.update),
            _ => None,
        })
        .collect();
    let total = report["reinforce"]["update"].as_u64().unwrap();
    assert_eq!(updates, (1..=total).collect::<Vec<_>>(), "every update once, in order");
    let labels: Vec<u64> = records
        .iter()
        .filter_map(|r| match &r.metric {
            Metric::DaggerIteration(i) => Some(i.labels_total as u64),
            _ => None,
        })
        .collect();
    let reported: Vec<u64> = report["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["labels_total"].as_u64().unwrap())
        .collect();
    assert_eq!(labels, reported, "the iterations' |D| in order");
    let curve = summary["learning_curve"].as_array().expect("the run's learning curve");
    assert_eq!(curve.len(), 2, "{curve:?}");
    for file in curve {
        assert!(Path::new(file.as_str().unwrap()).is_file(), "{file} missing");
    }
}

/// The launch summary's certificate: the checker accepted the file the learner wrote, its
/// fractions add up to the whole serve space, and `fmrl certify check` (a separate process
/// reading the file) agrees. Returns the certified fraction.
fn check_the_certificate(summary: &serde_json::Value, dir: &Path) -> f64 {
    println!(
        "certificate: {} certified, {} failing boxes, {} open; checker {}",
        summary["certified_fraction"],
        summary["failing"],
        summary["open_fraction"],
        summary["checker"]
    );
    assert_eq!(summary["checker"], "accepted", "{summary}");
    let fraction = |k: &str| summary[k].as_f64().unwrap_or_else(|| panic!("{k}: {summary}"));
    let (certified, open) = (fraction("certified_fraction"), fraction("open_fraction"));
    let failing = summary["learner"]["failing_fraction"].as_f64().unwrap();
    assert!((certified + failing + open - 1.0).abs() < 1e-9, "{summary}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("learner/report.json")).unwrap())
            .unwrap();
    let c = report["certifications"].as_array().and_then(|c| c.last()).expect("a certification");
    assert!(c["results"].as_u64().unwrap() > 0, "{c}");
    assert_eq!(c["refused"], 0, "{c}");
    let learner = dir.join("learner");
    let checked = Command::new(binary("fmrl"))
        .args(["certify", "check", "--json", "--policy"])
        .arg(learner.join("final.fmrlpol"))
        .arg(learner.join("certificate.jsonl"))
        .output()
        .unwrap();
    assert!(checked.status.success(), "{}", String::from_utf8_lossy(&checked.stderr));
    let checked: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    println!("fmrl certify check: {checked}");
    let by_checker = checked["certified_fraction"].as_f64().expect("certified_fraction");
    assert!((by_checker - certified).abs() < 1e-12, "{checked}");
    certified
}

/// The run's bag: it names the game the simulator played (the learner's `catch_margin`), every
/// recorded serve re-simulates bit for bit in that game, not all of them in the game itself,
/// and a copy cut short still lists what it holds up to the cut, with the damage named.
fn check_the_recorded_bag(bag: &Path, catch_margin: f64) {
    let fmrl = |args: &[&str]| Command::new(binary("fmrl")).args(args).output().unwrap();
    let bag_arg = bag.to_str().unwrap();
    if catch_margin > 0.0 {
        let in_the_game_itself = fmrl(&["bag", "resimulate", bag_arg, "--catch-margin", "0"]);
        let stderr = String::from_utf8_lossy(&in_the_game_itself.stderr);
        assert!(
            !in_the_game_itself.status.success() && stderr.contains("do not re-simulate"),
            "{stderr}"
        );
    }
    let resim = fmrl(&["bag", "resimulate", bag_arg, "--json"]);
    assert!(resim.status.success(), "{}", String::from_utf8_lossy(&resim.stderr));
    let r: serde_json::Value = serde_json::from_slice(&resim.stdout).unwrap();
    println!("re-simulation: {r}");
    assert_eq!(r["catch_margin"].as_f64().unwrap() as f32, catch_margin as f32, "{r}");
    assert!(r["episodes"].as_u64().unwrap() > 1000, "{r}");
    assert_eq!(r["identical"], r["episodes"]);
    assert_eq!(r["checked_against_seed"], r["episodes"], "every serve has its seed");
    let info = fmrl(&["bag", "info", bag_arg, "--json"]);
    assert!(info.status.success());
    let full: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let file = bag.join("bag_0.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let cut = bag.parent().unwrap().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let damaged = fmrl(&["bag", "info", cut.to_str().unwrap(), "--json"]);
    assert!(damaged.status.success(), "a damaged bag is still listed");
    let d: serde_json::Value = serde_json::from_slice(&damaged.stdout).unwrap();
    let kept = d["messages"].as_u64().unwrap();
    println!("half the file keeps {kept} of {} messages", full["messages"]);
    assert!(kept > 0 && kept < full["messages"].as_u64().unwrap());
    assert!(d["files"][0]["problem"].as_str().unwrap().contains("damaged"), "{d}");
}

/// Kills `victims` (node names of the launch) with SIGKILL once the learner is in DAgger, each
/// as soon as the launcher restarts the one before, and checks that each is restarted once and
/// the pipeline still finishes, with no message taken twice and no label twice in D. A restarted node numbers its messages from 0 again, under a
/// producer name of its own (`<node>#1`): before that, the learner took a restarted simulator's
/// trajectories for duplicates and waited forever.
fn restart_after_kill(victims: &[&str]) {
    let _one = ONE_PIPELINE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut child = launch(dir.path(), private_domain(0), &fmrl_e2e::SMALL_PIPELINE)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let learner_log = dir.path().join("logs/fmrl.learner.log");
    let mut pids = std::collections::BTreeMap::new();
    let mut restarted = Vec::new();
    let mut killed_at = None;
    let mut log = String::new();
    let kill = |pids: &std::collections::BTreeMap<&str, String>, victim: &str| {
        let pid = pids.get(victim).expect("the launcher logs each node's pid");
        assert!(Command::new("kill").args(["-9", pid]).status().unwrap().success());
    };
    for line in BufReader::new(stderr).lines() {
        let line = line.unwrap();
        log.push_str(&line);
        log.push('\n');
        for &victim in victims {
            if line.contains(&format!("started node={victim} ")) && !pids.contains_key(victim) {
                pids.insert(victim, line.split("pid=").nth(1).unwrap_or("").trim().to_string());
            }
        }
        if line.contains("pipeline running") {
            // In DAgger, where failures, labels and D are at stake.
            let deadline = Instant::now() + Duration::from_secs(300);
            while Instant::now() < deadline
                && !std::fs::read_to_string(&learner_log)
                    .unwrap_or_default()
                    .lines()
                    .any(|l| l.contains("progress") && l.contains("dagger"))
            {
                std::thread::sleep(Duration::from_millis(100));
            }
            kill(&pids, victims[0]);
            killed_at = Some(Instant::now());
        }
        // Each victim once the one before it is back.
        let back = victims.iter().position(|v| {
            line.contains("node died: restarting it") && line.contains(&format!("node={v} "))
        });
        if let Some(i) = back {
            restarted.push(victims[i]);
            if let Some(next) = victims.get(i + 1) {
                kill(&pids, next);
            }
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(killed_at.is_some(), "the launcher never reported the pipeline running:\n{log}");
    assert_eq!(restarted, victims, "each killed node is restarted, once:\n{log}");
    assert!(
        out.status.success(),
        "the pipeline must finish after the restart:\n{log}\nthe nodes' logs end:\n{}",
        fmrl_e2e::log_tails(dir.path(), 25)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["learner"]["phase"], "done");
    for victim in victims {
        assert_eq!(summary["restarts"][victim], 1, "{summary}");
    }
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("learner/report.json")).unwrap(),
    )
    .unwrap();
    check_the_metrics(&summary, &report, dir.path());
    let undiagnosed: u64 = report["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["undiagnosed"].as_u64().unwrap())
        .sum();
    println!(
        "killed {victims:?} in DAgger: restarted, pipeline done {:.0} s later; duplicates {}, \
         answered twice {}, undiagnosed failures {undiagnosed}",
        killed_at.unwrap().elapsed().as_secs_f64(),
        report["duplicates"],
        report["answered_twice"]
    );
    if !victims.contains(&"/fmrl/learner") {
        assert_eq!(report["duplicates"], 0, "a message was taken twice");
    } else {
        // The restarted learner got again what its writers still held and dropped what its
        // checkpoint had taken: those are the duplicates.
        let log = std::fs::read_to_string(dir.path().join("logs/fmrl.learner.log")).unwrap();
        assert!(log.contains("resuming from the checkpoint"), "{log}");
        assert!(
            !dir.path().join("learner/checkpoint.json").exists(),
            "a finished run keeps no checkpoint"
        );
    }
    let dataset = std::fs::read_to_string(dir.path().join("learner/dataset.jsonl")).unwrap();
    let labels: Vec<(String, String)> = dataset
        .lines()
        .skip(1)
        .map(|l| {
            let l: fmrl_core::dataset::ExpertLabel = serde_json::from_str(l).unwrap();
            label_key(&l)
        })
        .collect();
    let in_d: std::collections::BTreeSet<(String, String)> = labels.iter().cloned().collect();
    assert_eq!(in_d.len(), labels.len(), "a label is in D twice");
    // D is the set of labels the diagnosers published, none lost (from the recorder's bag,
    // unless the recorder was the one killed).
    if !victims.contains(&"/fmrl/recorder") {
        let published = published_labels(&dir.path().join("bag"));
        println!(
            "D holds {} labels; the diagnosers published {} distinct ones",
            in_d.len(),
            published.len()
        );
        assert!(
            in_d == published,
            "D differs from the published labels: {} in D only, {} published only",
            in_d.difference(&published).count(),
            published.difference(&in_d).count()
        );
    }
}

/// A label's state and action, spelled exactly (Debug prints each f32 so that it reads back to
/// the same bits).
fn label_key(l: &fmrl_core::dataset::ExpertLabel) -> (String, String) {
    (format!("{:?}", l.state), format!("{:?}", l.action))
}

/// The distinct (state, action) labels of every ExpertLabels message in the bag that answers a
/// failed serve. (Without repair rounds, the answers to counterexamples of the one verification
/// round do not join D.)
fn published_labels(bag: &Path) -> std::collections::BTreeSet<(String, String)> {
    let pong = fmrl_core::pong::PongConfig::default();
    let read = fmrl_core::bag::read_bag(bag).unwrap();
    let answers: Vec<pong_msgs::ExpertLabels> = read
        .messages
        .iter()
        .filter(|m| m.topic == "/fmrl/expert_labels")
        .map(|m| fmrl_node::topics::from_cdr(&m.data).unwrap())
        .collect();
    let of_counterexamples: usize = answers
        .iter()
        .filter(|a| a.source != pong_msgs::Provenance::ROLLOUT)
        .map(|a| a.labels.len())
        .sum();
    println!(
        "the bag holds {} answers, {of_counterexamples} labels for counterexamples",
        answers.len()
    );
    answers
        .iter()
        .filter(|a| a.source == pong_msgs::Provenance::ROLLOUT)
        .flat_map(|msg| {
            msg.labels
                .iter()
                .map(|l| label_key(&fmrl_node::convert::label(l, &pong).unwrap()))
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn a_killed_learner_resumes_from_its_checkpoint_and_d_is_exact() {
    restart_after_kill(&["/fmrl/learner"]);
}

/// One run for four kinds of node: each is killed as soon as the one before it is back, so
/// the pipeline loses a simulator, an actor, a diagnoser and a verifier in one DAgger phase.
#[test]
fn a_killed_simulator_actor_diagnoser_and_verifier_are_restarted_and_the_pipeline_finishes() {
    restart_after_kill(&[
        "/fmrl/pair_0/pong_sim",
        "/fmrl/pair_0/policy_actor",
        "/fmrl/diagnoser_1",
        "/fmrl/verifier_0",
    ]);
}

#[test]
fn a_killed_recorder_is_restarted_and_the_pipeline_finishes() {
    restart_after_kill(&["/fmrl/recorder"]);
}

/// A verifier killed with SIGKILL in the middle of a certification box: its claim goes back to
/// the pool (the restarted verifier is a new incarnation), and the certificate at the end still
/// tiles the serve space — no box lost, none decided twice — and passes the checker.
#[test]
fn a_verifier_killed_mid_certification_loses_no_box_and_doubles_none() {
    let _one = ONE_PIPELINE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut settings = fmrl_e2e::SMALL_PIPELINE.to_vec();
    settings.extend(["--set", "learner:certify_budget_s=25"]);
    let mut child = launch(dir.path(), private_domain(2), &settings)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let victim = "/fmrl/verifier_0";
    let victim_log = dir.path().join("logs/fmrl.verifier_0.log");
    let stderr = child.stderr.take().unwrap();
    let (mut pid, mut killed, mut restarted) = (None, false, false);
    let mut log = String::new();
    for line in BufReader::new(stderr).lines() {
        let line = line.unwrap();
        log.push_str(&line);
        log.push('\n');
        if line.contains(&format!("started node={victim} ")) && pid.is_none() {
            pid = line.split("pid=").nth(1).map(|p| p.trim().to_string());
        }
        if line.contains("pipeline running") {
            // Once it has answered a box and holds the next one.
            let deadline = Instant::now() + Duration::from_secs(600);
            loop {
                let text = std::fs::read_to_string(&victim_log).unwrap_or_default();
                let (began, ended) = (
                    text.matches("certifying a box").count(),
                    text.matches("box certified").count(),
                );
                if ended >= 1 && began > ended {
                    break;
                }
                assert!(Instant::now() < deadline, "the verifier never certified a box");
                std::thread::sleep(Duration::from_millis(20));
            }
            let pid = pid.clone().expect("the launcher logs each node's pid");
            assert!(Command::new("kill").args(["-9", &pid]).status().unwrap().success());
            killed = true;
        }
        if line.contains("node died: restarting it") && line.contains(&format!("node={victim} ")) {
            restarted = true;
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(killed && restarted, "the verifier was not killed and restarted:\n{log}");
    assert!(
        out.status.success(),
        "the pipeline must finish after the restart:\n{log}\nthe nodes' logs end:\n{}",
        fmrl_e2e::log_tails(dir.path(), 25)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["restarts"][victim], 1, "{summary}");
    check_the_certificate(&summary, dir.path());
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("learner/report.json")).unwrap(),
    )
    .unwrap();
    // The kill falls in the one certification of the run.
    let all = report["certifications"].as_array().expect("certifications");
    println!("certifications after the kill: {all:?}");
    assert!(
        all.iter().any(|c| c["reclaimed"].as_u64().unwrap() >= 1),
        "the killed verifier's box was handed out again: {all:?}"
    );
    let by = report["answers_by_producer"].as_object().unwrap();
    assert!(by.contains_key("/fmrl/verifier_0#1"), "the restarted verifier took part: {by:?}");
}

/// `certify_only`: the learner and two verifiers alone certify a given policy over the serve
/// space (here a random one, which misses serves), without training. The run ends after one
/// certification, both verifiers took part, and the checker accepts the certificate.
#[test]
fn a_certify_only_run_certifies_a_given_policy_with_the_verifiers() {
    let _one = ONE_PIPELINE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let pong = fmrl_core::pong::PongConfig::default();
    let policy = fmrl_core::policy::Policy::new_random(&pong, &[16, 16], 7).unwrap();
    let path = dir.path().join("given.fmrlpol");
    policy.save(&path).unwrap();
    let init = format!("learner:init_policy={}", path.display());
    let settings = [
        "--only",
        "learner,verifier",
        "--verifiers",
        "2",
        "--set",
        "learner:certify_only=true",
        "--set",
        &init,
        "--set",
        "learner:certify_budget_s=6",
        "--set",
        "learner:certify_task_s=1",
        "--held-out-serves",
        "1000",
    ];
    let run = launch(dir.path(), private_domain(0), &settings).output().unwrap();
    assert!(
        run.status.success(),
        "{}\nthe nodes' logs end:\n{}",
        String::from_utf8_lossy(&run.stderr),
        fmrl_e2e::log_tails(dir.path(), 25)
    );
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let names: Vec<&str> = summary["phases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["phase"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["certify"], "{summary}");
    assert_eq!(summary["learner"]["dagger_iterations"], 0);
    assert_eq!(summary["learner"]["policy_version"], policy.version);
    check_the_certificate(&summary, dir.path());
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("learner/report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(report["certifications"].as_array().unwrap().len(), 1);
    let by = report["answers_by_producer"].as_object().unwrap();
    for node in ["/fmrl/verifier_0", "/fmrl/verifier_1"] {
        assert!(by.contains_key(node), "{node} certified nothing: {by:?}");
    }
}
