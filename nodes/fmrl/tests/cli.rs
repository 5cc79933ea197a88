//! The `fmrl` binary as users run it: real processes, real files. Shows that the reference
//! controllers score as the game's design promises, that training writes a loadable policy,
//! and that bad input gets one clear error line and a non-zero exit, never a panic.

use std::path::Path;

mod common;
use common::{assert_one_line_error, fmrl, json};

#[test]
fn oracle_never_misses_chase_often_random_mostly() {
    let eval = |controller: &str| {
        json(&fmrl(&[
            "eval",
            "--controller",
            controller,
            "--serves",
            "10000",
            "--seed",
            "31",
            "--json",
        ]))
    };
    let oracle = eval("oracle");
    assert_eq!(oracle["serves"], 10_000);
    assert_eq!(oracle["misses"], 0, "{oracle}");
    assert!(oracle["steps"].as_u64().unwrap() > 10_000 * 50);
    let chase = eval("chase")["miss_rate"].as_f64().unwrap();
    let random = eval("random")["miss_rate"].as_f64().unwrap();
    assert!(chase >= 0.20, "chase miss rate {chase}");
    assert!(random > chase + 0.3, "random {random} vs chase {chase}");
}

#[test]
fn trained_policy_is_written_and_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.fmrlpol");
    let out_str = out.to_str().unwrap();
    let report = json(&fmrl(&[
        "train",
        "reinforce",
        "--steps",
        "200000",
        "--seed",
        "3",
        "--out",
        out_str,
        "--eval-serves",
        "500",
        "--json",
    ]));
    assert!(report["env_steps"].as_u64().unwrap() >= 200_000);
    assert!(report["updates"].as_u64().unwrap() > 0);
    assert!(Path::new(out_str).exists());
    assert!(!dir.path().join("p.fmrlpol.ckpt").exists(), "the checkpoint is removed after success");
    let eval = json(&fmrl(&["eval", "--policy", out_str, "--serves", "500", "--json"]));
    assert_eq!(
        eval["misses"], report["held_out"]["misses"],
        "same policy, same serves, same misses"
    );
    let table = fmrl(&["eval", "--policy", out_str, "--serves", "50"]);
    assert!(String::from_utf8_lossy(&table.stdout).contains("misses"));
}

/// `--log-level` wins over `RUST_LOG`, which wins over `info` (the nodes' rule too).
#[test]
fn the_log_level_flag_wins_over_rust_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.fmrlpol");
    let train = |rust_log: Option<&str>, flag: Option<&str>| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_fmrl"));
        cmd.env_remove("RUST_LOG");
        if let Some(v) = rust_log {
            cmd.env("RUST_LOG", v);
        }
        if let Some(v) = flag {
            cmd.args(["--log-level", v]);
        }
        cmd.args(["train", "reinforce", "--steps", "2000", "--eval-serves", "0", "--out"]);
        let output = cmd.arg(&out).output().expect("fmrl runs");
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        String::from_utf8_lossy(&output.stderr).contains("REINFORCE training")
    };
    assert!(train(None, None), "info by default");
    assert!(!train(Some("error"), None), "RUST_LOG without the flag");
    assert!(train(Some("error"), Some("info")), "the flag over RUST_LOG");
    assert!(!train(Some("info"), Some("error")), "the flag over RUST_LOG");
}

#[test]
fn bad_arguments_get_one_clear_line() {
    assert_one_line_error(&fmrl(&["eval", "--controller", "perfect"]), "possible values");
    assert_one_line_error(
        &fmrl(&["eval", "--controller", "oracle", "--serves", "0"]),
        "at least 1",
    );
    assert_one_line_error(
        &fmrl(&["eval", "--controller", "oracle", "--serves", "-5"]),
        "at least 1",
    );
    assert_one_line_error(
        &fmrl(&["eval", "--controller", "oracle", "--serves", "many"]),
        "not a whole number",
    );
    assert_one_line_error(&fmrl(&["eval"]), "--policy");
    assert_one_line_error(
        &fmrl(&["train", "reinforce", "--steps", "0", "--out", "x"]),
        "at least 1",
    );
    assert_one_line_error(&fmrl(&["frobnicate"]), "frobnicate");
    for limit in ["-1", "inf", "1e300", "soon"] {
        assert_one_line_error(&fmrl(&["launch", "--time-limit-s", limit]), "seconds");
    }
    assert_eq!(fmrl(&["eval", "--controller", "oracle", "--serves", "0"]).status.code(), Some(2));
}

#[test]
fn missing_or_corrupt_policy_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.fmrlpol");
    assert_one_line_error(&fmrl(&["eval", "--policy", missing.to_str().unwrap()]), "No such file");

    let garbage = dir.path().join("garbage.fmrlpol");
    std::fs::write(&garbage, b"definitely not weights").unwrap();
    assert_one_line_error(&fmrl(&["eval", "--policy", garbage.to_str().unwrap()]), "magic");

    let good = dir.path().join("good.fmrlpol");
    let good_str = good.to_str().unwrap();
    json(&fmrl(&[
        "train",
        "reinforce",
        "--steps",
        "20000",
        "--out",
        good_str,
        "--eval-serves",
        "0",
        "--json",
    ]));
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("truncated.fmrlpol");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_one_line_error(&fmrl(&["eval", "--policy", truncated.to_str().unwrap()]), "checksum");

    assert_one_line_error(
        &fmrl(&["train", "reinforce", "--steps", "100", "--out", "/no/such/dir/p.fmrlpol"]),
        "does not exist",
    );
    assert_one_line_error(
        &fmrl(&["train", "reinforce", "--init", garbage.to_str().unwrap(), "--out", good_str]),
        "magic",
    );
}
