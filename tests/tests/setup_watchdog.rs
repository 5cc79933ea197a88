//! A node whose DDS setup does not finish within its limit exits with a status of its own, so
//! that the launcher starts it again rather than the pipeline waiting on it forever (RustDDS
//! 0.15.1 can deadlock while a node creates its endpoints). A zero limit cannot be met; a bad
//! one is refused at start with the variable named.

use std::process::Command;

use fmrl_e2e::{binary, private_domain};
use fmrl_node::node::EXIT_SETUP_STALLED;

fn verifier(limit: &str) -> std::process::Output {
    Command::new(binary("verifier"))
        .env("FMRL_SETUP_LIMIT_S", limit)
        .env("ROS_DOMAIN_ID", private_domain(1).to_string())
        .args(["--ros-args", "-r", "__ns:=/setup_watchdog"])
        .output()
        .expect("the verifier runs")
}

#[test]
fn a_node_whose_setup_stalls_exits_to_be_started_again() {
    let out = verifier("0");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(EXIT_SETUP_STALLED), "{stderr}");
    assert!(stderr.contains("DDS setup stalled"), "{stderr}");
    let out = verifier("soon");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("FMRL_SETUP_LIMIT_S 'soon'"), "{stderr}");
}
