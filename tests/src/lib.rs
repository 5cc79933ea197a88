//! Helpers for the end-to-end tests in `tests/tests/`: locating the node binaries that
//! `cargo build --workspace --bins` put beside the test executable, and a private DDS domain;
//! and the checks the fuzz targets run.

use std::path::PathBuf;

pub mod fuzz_checks;

/// Path of a workspace binary (`target/<profile>/<name>`), which must have been built first
/// (`scripts/test.sh` builds all binaries before the tests).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe.parent().and_then(|deps| deps.parent()).expect("target/<profile>");
    let path = dir.join(name);
    assert!(path.exists(), "{} is missing: run `cargo build --workspace --bins` (scripts/test.sh does) before the end-to-end tests", path.display());
    path
}

/// A DDS domain id no other test run of this machine is likely to use at the same time.
pub fn private_domain(offset: u16) -> u16 {
    100 + (std::process::id() as u16 % 60) * 2 + offset % 2
}

/// The last `lines` lines of every node log under `out/logs`, for a failed pipeline's message:
/// the run directory is a temporary one and goes with the test.
pub fn log_tails(out: &std::path::Path, lines: usize) -> String {
    let Ok(entries) = std::fs::read_dir(out.join("logs")) else {
        return format!("(no logs in {})", out.display());
    };
    let mut paths: Vec<_> = entries.filter_map(|e| Some(e.ok()?.path())).collect();
    paths.sort();
    let mut text = String::new();
    for path in paths.iter().filter(|p| p.extension().is_some_and(|e| e == "log")) {
        let body = std::fs::read_to_string(path).unwrap_or_default();
        let all: Vec<&str> = body.lines().collect();
        text.push_str(&format!("== {}\n", path.display()));
        for line in &all[all.len().saturating_sub(lines)..] {
            text.push_str(line);
            text.push('\n');
        }
    }
    text
}

/// A REINFORCE policy (`env_steps` steps from `seed`) saved as `dir/p.fmrlpol`, and its
/// in-process evaluation on the first `serves` held-out serves: what a simulator/actor pair
/// over DDS must reproduce exactly. The policy misses some serves, or the comparison would
/// mean little.
pub fn reference_policy(
    dir: &std::path::Path,
    env_steps: u64,
    seed: u64,
    serves: u64,
) -> (PathBuf, fmrl_core::eval::EvalReport) {
    use fmrl_core::reinforce::{self, ReinforceConfig};
    use fmrl_core::seeds::{Purpose, SeedStream, HELD_OUT_SEED};
    let pong = fmrl_core::pong::PongConfig::default();
    let config = ReinforceConfig { env_steps, seed, ..ReinforceConfig::default() };
    let (policy, _) = reinforce::train(&pong, &config, None, &mut |_, _| {}).unwrap();
    let path = dir.join("p.fmrlpol");
    policy.save(&path).unwrap();
    let expected = fmrl_core::eval::evaluate(
        &pong,
        &mut fmrl_core::controllers::PolicyController::new(&policy),
        SeedStream::new(HELD_OUT_SEED, Purpose::Evaluation),
        serves,
    )
    .unwrap();
    assert!(
        expected.misses > 0,
        "the policy must miss some serves for the comparison to mean something"
    );
    (path, expected)
}

/// Asserts that pong_sim's JSON `summary` played `serves` serves exactly as the in-process
/// evaluation `expected` did: the same misses in the same ticks.
pub fn assert_plays_as_in_process(
    summary: &serde_json::Value,
    expected: &fmrl_core::eval::EvalReport,
    serves: u64,
) {
    assert_eq!(summary["serves"], serves, "{summary}");
    assert_eq!(summary["misses"], expected.misses, "{summary}");
    assert_eq!(summary["ticks"], expected.steps, "{summary}");
}

/// `fmrl launch` arguments for a small pipeline run (a short REINFORCE, three DAgger iterations,
/// no repair round, one certification of a few seconds): the restart and two-hosts tests. One
/// certification keeps them short; the healthy run's test covers certification sending DAgger
/// on.
pub const SMALL_PIPELINE: [&str; 20] = [
    "--set",
    "learner:reinforce_steps=200000",
    "--set",
    "learner:max_iterations=3",
    "--set",
    "learner:serves_per_iteration=3000",
    "--set",
    "learner:validation_serves=1000",
    "--set",
    "learner:repair_rounds=0",
    "--set",
    "learner:answer_timeout_s=15.0",
    "--set",
    "learner:certify_budget_s=6",
    "--set",
    "learner:certify_task_s=2",
    "--set",
    "learner:certify_rounds=1",
    "--held-out-serves",
    "1000",
];
