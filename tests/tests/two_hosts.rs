//! The pipeline on two hosts: two network namespaces, each with its own loopback and one end of a
//! veth pair with its own address, stand in for two machines on one link. Host A runs the
//! simulator/actor pair and the recorder (`fmrl launch --only pong_sim,policy_actor,recorder`),
//! host B the learner, the diagnosers and the verifiers (`--only learner,diagnoser,verifier`).
//! Everything between them crosses the veth link over DDS. The run (the small settings of the
//! restart tests) must end as on one host: done, with every failure diagnosed once. Host A's bag
//! must hold the learner's weights from host B. Both hosts run secured (`--keystore`, one
//! keystore made beforehand and shared, as it would be copied to each machine): every node in
//! its own enclave, authenticated and encrypted across the link. Needs root and iproute2
//! (`ip netns`); without them it fails and says so.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use fmrl_e2e::{binary, private_domain};

/// Two network namespaces joined by a veth pair, removed on drop.
struct Hosts {
    a: String,
    b: String,
    veth_a: String,
}

fn ip(args: &[&str]) -> Output {
    Command::new("ip").args(args).output().expect("the `ip` command of iproute2 must be installed")
}

fn must(args: &[&str]) {
    let out = ip(args);
    assert!(
        out.status.success(),
        "`ip {}` failed: {} (this test needs root and iproute2 to make network namespaces)",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

impl Hosts {
    fn new() -> Hosts {
        let id = std::process::id() % 10_000;
        let hosts = Hosts {
            a: format!("fmrl-a-{id}"),
            b: format!("fmrl-b-{id}"),
            veth_a: format!("fmrla{id}"),
        };
        let veth_b = format!("fmrlb{id}");
        // A /24 of its own per run: 10.<id / 250 + 100>.<id % 250>.{1,2}.
        let net = format!("10.{}.{}", 100 + id / 250, id % 250);
        must(&["netns", "add", &hosts.a]);
        must(&["netns", "add", &hosts.b]);
        must(&["link", "add", &hosts.veth_a, "type", "veth", "peer", "name", &veth_b]);
        for (ns, dev, host) in [(&hosts.a, &hosts.veth_a, 1), (&hosts.b, &veth_b, 2)] {
            must(&["link", "set", dev, "netns", ns]);
            must(&["-n", ns, "addr", "add", &format!("{net}.{host}/24"), "dev", dev]);
            must(&["-n", ns, "link", "set", dev, "up"]);
            must(&["-n", ns, "link", "set", "lo", "up"]);
            // DDS discovery is multicast: route it over the link.
            must(&["-n", ns, "route", "add", "224.0.0.0/4", "dev", dev]);
        }
        hosts
    }

    /// Bytes host A's end of the link received and sent.
    fn link_bytes(&self) -> (u64, u64) {
        let read = |what: &str| -> u64 {
            let out = Command::new("ip")
                .args(["netns", "exec", &self.a, "cat"])
                .arg(format!("/sys/class/net/{}/statistics/{what}", self.veth_a))
                .output()
                .unwrap();
            String::from_utf8_lossy(&out.stdout).trim().parse().unwrap_or(0)
        };
        (read("rx_bytes"), read("tx_bytes"))
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end in it, and with it the pair.
        let _ = ip(&["netns", "delete", &self.a]);
        let _ = ip(&["netns", "delete", &self.b]);
    }
}

fn launch(ns: &str, out: &Path, keystore: &Path, domain: u16, only: &str) -> Command {
    let params = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/fmrl_params.yaml");
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns])
        .arg(binary("fmrl"))
        .arg("launch")
        .arg("--params-file")
        .arg(params)
        .arg("--out")
        .arg(out)
        .args(["--domain-id", &domain.to_string(), "--json", "--time-limit-s", "600"])
        .args(["--only", only])
        .arg("--keystore")
        .arg(keystore)
        .args(fmrl_e2e::SMALL_PIPELINE)
        // Discovery must leave the host, whatever the caller's environment says.
        .env_remove("ROS_LOCALHOST_ONLY")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

#[test]
fn the_pipeline_runs_across_two_hosts_joined_by_a_link() {
    let hosts = Hosts::new();
    let dir = tempfile::tempdir().unwrap();
    let domain = private_domain(0);
    let keystore = dir.path().join("keystore");
    let made = Command::new(binary("fmrl"))
        .args(["security", "create-keystore"])
        .arg(&keystore)
        .args(["--domain-id", &domain.to_string()])
        .output()
        .unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let started = Instant::now();
    let mut host_a = launch(
        &hosts.a,
        &dir.path().join("a"),
        &keystore,
        domain,
        "pong_sim,policy_actor,recorder",
    )
    .spawn()
    .unwrap();
    let host_b =
        launch(&hosts.b, &dir.path().join("b"), &keystore, domain, "learner,diagnoser,verifier")
            .output()
            .unwrap();
    let wall = started.elapsed();
    // Host A has no learner: a signal is its normal end.
    let _ = Command::new("kill").args(["-INT", &host_a.id().to_string()]).status();
    let deadline = Instant::now() + Duration::from_secs(30);
    while host_a.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    let a = host_a.wait_with_output().unwrap();
    let (rx, tx) = hosts.link_bytes();
    let b_err = String::from_utf8_lossy(&host_b.stderr);
    let a_err = String::from_utf8_lossy(&a.stderr);
    assert!(host_b.status.success(), "host B's launch failed:\n{b_err}\nhost A:\n{a_err}");
    assert!(a.status.success(), "host A's launch did not end cleanly on SIGINT:\n{a_err}");
    assert!(!b_err.contains("restarting") && !a_err.contains("restarting"), "a node died");

    let summary: serde_json::Value = serde_json::from_slice(&host_b.stdout).unwrap();
    let a_summary: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    println!(
        "two hosts: pipeline done in {:.0} s; host A's link end received {rx} and sent {tx} bytes; \
         held-out misses {}; host A ran {}",
        wall.as_secs_f64(),
        summary["held_out"]["misses"],
        a_summary["nodes"]
    );
    assert_eq!(summary["learner"]["phase"], "done");
    // Every node of both hosts ran in its own enclave.
    for (host, nodes) in [("a", 3), ("b", 5)] {
        let logs = std::fs::read_dir(dir.path().join(host).join("logs")).unwrap();
        let secured = logs
            .filter_map(|e| std::fs::read_to_string(e.ok()?.path()).ok())
            .filter(|log| log.contains("DDS Security on"))
            .count();
        assert_eq!(secured, nodes, "host {host}: nodes that logged their enclave");
    }
    assert_eq!(summary["held_out"]["serves"], 1000);
    assert_eq!(a_summary["nodes"].as_array().unwrap().len(), 3, "{a_summary}");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("b/learner/report.json")).unwrap(),
    )
    .unwrap();
    assert!(report["failures_seen"].as_u64().unwrap() > 0);
    assert_eq!(report["failures_seen"], report["dagger_totals"]["failures"]);
    assert_eq!(report["answered_twice"], 0);
    assert_eq!(report["duplicates"], 0);
    // Trajectories went from A to B, weights from B to A: hundreds of kilobytes each way.
    assert!(rx > 200_000 && tx > 200_000, "rx {rx} tx {tx}");

    // Host A's recorder heard host B's learner.
    let bag = dir.path().join("a/bag");
    let info = bag_json("info", &bag);
    let topics = info["topics"].as_array().expect("topics in bag info");
    let count = |name: &str| {
        topics.iter().find(|t| t["topic"] == name).and_then(|t| t["messages"].as_u64()).unwrap_or(0)
    };
    let serves = bag_json("episodes", &bag)["episodes"].as_array().map_or(0, Vec::len);
    println!(
        "host A's bag: {} weights, {serves} serves in {} trajectory batches",
        count("/fmrl/policy_weights"),
        count("/fmrl/trajectories")
    );
    assert!(count("/fmrl/policy_weights") > 1, "{info}");
    assert!(serves > 1000, "{info}");
}

/// `fmrl bag <command> <bag> --json`, parsed.
fn bag_json(command: &str, bag: &std::path::Path) -> serde_json::Value {
    let out = Command::new(binary("fmrl"))
        .args(["bag", command, bag.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}
