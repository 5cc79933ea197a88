//! pong_sim and policy_actor as separate processes on a private DDS domain play the held-out
//! serves with a policy; the serves, ticks and misses they report must equal an in-process
//! evaluation of the same policy on the same serves, exactly: the DDS loop changes nothing, and
//! neither does pong_sim busy-waiting for its answers (`spin_wait_us`).
//! Also: an actor started with --ros-args namespace remapping pairs only with its own simulator,
//! and neither process logs an error, at the end either.

use std::process::{Command, Stdio};
use std::time::Instant;

use fmrl_e2e::{binary, private_domain};

#[test]
fn the_dds_loop_plays_exactly_like_in_process_evaluation() {
    let dir = tempfile::tempdir().unwrap();
    let serves = 400;
    let (path, expected) = fmrl_e2e::reference_policy(dir.path(), 300_000, 4, serves);

    let domain = private_domain(0).to_string();
    let mut actor = Command::new(binary("policy_actor"))
        .args(["--ros-args", "-r", "__ns:=/e2e", "-p"])
        .arg(format!("policy_file:={}", path.display()))
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Sleeping until DDS wakes it (the default), then busy-waiting for each answer: the same
    // serves either way.
    let mut logs = Vec::new();
    for spin_wait_us in [0, 200] {
        let started = Instant::now();
        let sim = Command::new(binary("pong_sim"))
            .args([
                "--ros-args",
                "-r",
                "__ns:=/e2e",
                "-p",
                &format!("serves:={serves}"),
                "-p",
                "envs:=32",
                "-p",
                &format!("spin_wait_us:={spin_wait_us}"),
            ])
            .env("ROS_DOMAIN_ID", &domain)
            .output()
            .unwrap();
        let elapsed = started.elapsed();
        assert!(sim.status.success(), "pong_sim failed: {}", String::from_utf8_lossy(&sim.stderr));
        let summary: serde_json::Value =
            serde_json::from_slice(&sim.stdout).expect("pong_sim prints a JSON summary");
        println!(
            "spin_wait_us {spin_wait_us}: {summary} in {elapsed:?}; in process: {} misses, {} ticks",
            expected.misses, expected.steps
        );
        fmrl_e2e::assert_plays_as_in_process(&summary, &expected, serves);
        // Every batch step's round trip was timed.
        assert_eq!(summary["round_trip_us"]["samples"], summary["batch_steps"]);
        let name = format!("pong_sim with spin_wait_us {spin_wait_us}");
        logs.push((name, String::from_utf8_lossy(&sim.stderr).into_owned()));
    }
    let _ = Command::new("kill").arg(actor.id().to_string()).status();
    let actor_exit = actor.wait().unwrap();
    assert!(actor_exit.success(), "policy_actor must exit cleanly on SIGTERM: {actor_exit:?}");
    // A clean run logs no error, at the end either (ros2-client's spinner used to stop the DDS
    // participant before its own endpoints, which then each logged one).
    let mut actor_log = String::new();
    std::io::Read::read_to_string(&mut actor.stderr.take().unwrap(), &mut actor_log).unwrap();
    logs.push(("policy_actor".into(), actor_log));
    for (name, log) in &logs {
        let errors: Vec<&str> = log.lines().filter(|l| l.contains("ERROR")).collect();
        assert!(errors.is_empty(), "{name} logged errors in a clean run:\n{}", errors.join("\n"));
    }
}
