//! The nodes' parameters and topics have one home, their declarations: ARCHITECTURE.md's
//! parameter table is exactly what `fmrl interfaces --parameters` reads from the node binaries,
//! its topic table exactly what `fmrl interfaces --topics` prints of the declared endpoints, and
//! every name the pipeline's parameters file sets is one the node it addresses declares.

use std::path::Path;
use std::process::Command;

mod common;
use common::{fmrl, json};

fn repo(path: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path)
}

/// The text of ARCHITECTURE.md between `<!-- {name}: begin -->` and `<!-- {name}: end -->`.
fn generated_section(name: &str) -> String {
    let doc = std::fs::read_to_string(repo("ARCHITECTURE.md")).unwrap();
    let (start, end) = (format!("<!-- {name}: begin -->\n"), format!("<!-- {name}: end -->"));
    let from = doc.find(&start).expect("the table's opening marker") + start.len();
    let to = doc[from..].find(&end).expect("the table's closing marker") + from;
    doc[from..to].trim().to_string()
}

#[test]
fn the_architecture_document_holds_the_declared_parameter_table() {
    let out = fmrl(&["interfaces", "--parameters"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.lines().count() > 40, "{table}");
    assert_eq!(
        generated_section("parameters"),
        table.trim(),
        "ARCHITECTURE.md's parameter table is stale: paste `fmrl interfaces --parameters`"
    );
    let nodes = json(&fmrl(&["interfaces", "--parameters", "--json"]));
    let nodes = nodes.as_array().unwrap();
    assert_eq!(nodes.len(), 7, "every node binary");
    assert!(nodes.iter().all(|n| n["undeclared"].as_array().unwrap().is_empty()));
}

#[test]
fn the_architecture_document_holds_the_declared_topic_table() {
    let out = fmrl(&["interfaces", "--topics"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        generated_section("topics"),
        table.trim(),
        "ARCHITECTURE.md's topic table is stale: paste `fmrl interfaces --topics`"
    );
    let rows = json(&fmrl(&["interfaces", "--topics", "--json"]));
    let rows = rows.as_array().unwrap();
    // Every topic some node publishes is read by some node, the view (for RViz) aside.
    for row in rows.iter().filter(|r| r["direction"] == "out" && r["topic"] != "view") {
        assert!(
            rows.iter().any(|r| r["direction"] == "in" && r["topic"] == row["topic"]),
            "nobody reads {row}"
        );
    }
    assert!(rows.iter().all(|r| r["qos"].is_string()), "every topic has a named profile");
}

/// A node binary's `--describe-parameters` with the pipeline's parameters file, named as
/// `fmrl launch` names it.
fn described(binary: &str, namespace: &str, name: &str) -> serde_json::Value {
    let bin = Path::new(env!("CARGO_BIN_EXE_fmrl")).parent().unwrap().join(binary);
    let file = repo("launch_scripts/fmrl_params.yaml");
    let out = Command::new(bin)
        .arg("--describe-parameters")
        .args(["--ros-args", "--params-file", file.to_str().unwrap()])
        .args(["-r", &format!("__ns:={namespace}"), "-r", &format!("__node:={name}")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{binary}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_parameters_file_sets_only_declared_parameters() {
    // Each node as `fmrl launch` names it.
    let nodes = [
        ("pong_sim", "/fmrl/pair_0", "pong_sim"),
        ("policy_actor", "/fmrl/pair_0", "policy_actor"),
        ("learner", "/fmrl", "learner"),
        ("diagnoser", "/fmrl", "diagnoser_1"),
        ("verifier", "/fmrl", "verifier_0"),
        ("recorder", "/fmrl", "recorder"),
    ];
    let mut set_somewhere = 0;
    for (binary, namespace, name) in nodes {
        let d = described(binary, namespace, name);
        assert_eq!(d["undeclared"], serde_json::json!([]), "{binary} as {namespace}/{name}");
        set_somewhere += d["set"].as_array().unwrap().len();
    }
    // The file does set values (the test would pass vacuously on a file that matches no node).
    assert!(set_somewhere > 5, "{set_somewhere} parameters set by the file");
}

/// The simulators, the diagnosers and the learner train in one game, and the recorder names it
/// in the bag: the parameters file gives them one catch margin (a YAML alias), and a margin
/// that leaves no catch stops each of them at start with an error that names it.
#[test]
fn the_training_nodes_share_one_catch_margin_and_refuse_one_that_leaves_no_catch() {
    let bin = Path::new(env!("CARGO_BIN_EXE_fmrl")).parent().unwrap().to_path_buf();
    let nodes = [
        ("pong_sim", "/fmrl/pair_0", "pong_sim"),
        ("learner", "/fmrl", "learner"),
        ("diagnoser", "/fmrl", "diagnoser_0"),
        ("recorder", "/fmrl", "recorder"),
    ];
    let mut margins = Vec::new();
    for (binary, namespace, name) in nodes {
        let d = described(binary, namespace, name);
        let margin =
            d["parameters"].as_array().unwrap().iter().find(|p| p["name"] == "catch_margin");
        margins.push(margin.expect("catch_margin declared")["value"].as_str().unwrap().to_string());
    }
    assert!(margins.iter().all(|m| *m == margins[0]), "{margins:?}");
    assert!(margins[0].parse::<f64>().unwrap() > 0.0, "{margins:?}");
    // (`output_dir` only keeps a learner that got past the margin from writing here.)
    for (binary, _, _) in nodes {
        let out = Command::new(bin.join(binary))
            .args(["--ros-args", "-p", "catch_margin:=0.045", "-p", "output_dir:=/nonexistent/x"])
            .env("ROS_DOMAIN_ID", "231")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{binary} took a margin that leaves no catch");
        assert!(
            stderr.contains("catch_margin") && stderr.contains("at most"),
            "{binary}: {stderr}"
        );
    }
}
