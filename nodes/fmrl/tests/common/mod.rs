//! Helpers shared by the CLI tests: run the `fmrl` binary, read its JSON, check its errors.

#![allow(dead_code)] // each test file uses its own subset

use std::process::{Command, Output};

/// Runs `fmrl` with `args`.
pub fn fmrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fmrl")).args(args).output().expect("fmrl runs")
}

/// The one JSON object a successful `--json` run prints.
pub fn json(output: &Output) -> serde_json::Value {
    assert!(output.status.success(), "fmrl failed: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).expect("stdout is one JSON object")
}

/// A usage or input error: non-zero exit, exactly one line on stderr saying what is wrong.
pub fn assert_one_line_error(output: &Output, mentions: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "expected failure, stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "want one error line, got: {stderr}");
    assert!(lines[0].starts_with("fmrl: error: "), "{stderr}");
    assert!(lines[0].contains(mentions), "error should mention '{mentions}': {stderr}");
}

/// A failure after logging started: non-zero exit, no panic, exactly one `fmrl: error:` line
/// (log lines may precede it); returns that line.
pub fn error_line(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    assert!(!output.status.success(), "expected failure");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("fmrl: error: ")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    errors[0].to_string()
}
