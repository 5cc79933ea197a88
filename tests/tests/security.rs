//! DDS Security at a node's start, as a user meets it: a keystore made by `fmrl security`, and
//! node processes started with ROS's variables. A node refuses to start on an identity from
//! another CA, on a governance altered after signing, on a missing enclave under Enforce, and
//! without a keystore; each refusal names the file or variable. Permissive runs unsecured and
//! says so. A participant holding only the recorder's permissions cannot publish
//! expert_labels: access control refuses the writer. A secured simulator/actor pair plays the
//! held-out serves exactly as an in-process evaluation does, with ROS's default discovery range
//! and with localhost only.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use fmrl_e2e::{binary, private_domain};

fn fmrl_security(args: &[&str], keystore: &Path) -> serde_json::Value {
    let mut c = Command::new(binary("fmrl"));
    c.arg("security").arg(args[0]).arg(keystore).args(&args[1..]).args(["--any-domain", "--json"]);
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "fmrl security {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn keystore(dir: &Path, enclaves: &[&str]) -> PathBuf {
    let ks = dir.join("keystore");
    fmrl_security(&["create-keystore"], &ks);
    for e in enclaves {
        fmrl_security(&["create-enclave", e], &ks);
    }
    ks
}

/// A node process secured by `env` (unset variables are removed), with its output.
fn node(binary_name: &str, ros_args: &[&str], env: &[(&str, &str)], domain: u16) -> Command {
    let mut c = Command::new(binary(binary_name));
    c.arg("--ros-args").args(ros_args).env("ROS_DOMAIN_ID", domain.to_string());
    for var in [
        "ROS_SECURITY_ENABLE",
        "ROS_SECURITY_STRATEGY",
        "ROS_SECURITY_KEYSTORE",
        "ROS_SECURITY_ENCLAVE_OVERRIDE",
        "ROS_AUTOMATIC_DISCOVERY_RANGE",
        "ROS_LOCALHOST_ONLY",
    ] {
        c.env_remove(var);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// Runs a node that must refuse to start, and returns its stderr.
fn refused(command: Command) -> String {
    let out = start(command).wait(Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "the node started:\n{stderr}");
    stderr
}

/// A started node whose output pipes are drained from the start: a node whose log outgrows a
/// pipe would otherwise block on writing it.
struct Running {
    child: std::process::Child,
    stdout: std::thread::JoinHandle<Vec<u8>>,
    stderr: std::thread::JoinHandle<Vec<u8>>,
}

fn drain(pipe: Option<impl std::io::Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        if let Some(mut pipe) = pipe {
            let _ = pipe.read_to_end(&mut bytes);
        }
        bytes
    })
}

fn start(mut command: Command) -> Running {
    let mut child = command.spawn().unwrap();
    let stdout = drain(child.stdout.take());
    let stderr = drain(child.stderr.take());
    Running { child, stdout, stderr }
}

impl Running {
    /// Its output once it exits, killed after `limit`.
    fn wait(mut self, limit: Duration) -> Output {
        let deadline = Instant::now() + limit;
        while self.child.try_wait().unwrap().is_none() {
            if Instant::now() > deadline {
                let _ = self.child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let status = self.child.wait().unwrap();
        Output { status, stdout: self.stdout.join().unwrap(), stderr: self.stderr.join().unwrap() }
    }
}

const SIM: &str = "/fmrl/pair_0/pong_sim";

fn sim_args() -> Vec<&'static str> {
    vec!["-r", "__ns:=/fmrl/pair_0", "-e", SIM]
}

#[test]
fn a_node_refuses_bad_security_files_and_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let ks = keystore(dir.path(), &[SIM]);
    let ks_text = ks.to_str().unwrap().to_string();
    let enforce = [
        ("ROS_SECURITY_ENABLE", "true"),
        ("ROS_SECURITY_STRATEGY", "Enforce"),
        ("ROS_SECURITY_KEYSTORE", ks_text.as_str()),
    ];
    let domain = private_domain(0);
    let enclave_dir = ks.join("enclaves/fmrl/pair_0/pong_sim");

    // No keystore variable.
    let err = refused(node("pong_sim", &sim_args(), &enforce[..2], domain));
    assert!(err.contains("ROS_SECURITY_KEYSTORE is not set"), "{err}");
    // An enclave with no folder, under Enforce.
    let err = refused(node("pong_sim", &["-e", "/fmrl/nobody"], &enforce, domain));
    assert!(err.contains("enclave /fmrl/nobody: no folder"), "{err}");
    // The override wins over --enclave, as in rcl.
    let mut overridden = enforce.to_vec();
    overridden.push(("ROS_SECURITY_ENCLAVE_OVERRIDE", "/fmrl/elsewhere"));
    let err = refused(node("pong_sim", &sim_args(), &overridden, domain));
    assert!(err.contains("enclave /fmrl/elsewhere: no folder"), "{err}");

    // An identity issued by another keystore's CA.
    let other = keystore(&dir.path().join("other"), &[SIM]);
    let saved: Vec<(PathBuf, Vec<u8>)> = ["cert.pem", "key.pem"]
        .iter()
        .map(|f| (enclave_dir.join(f), std::fs::read(enclave_dir.join(f)).unwrap()))
        .collect();
    for f in ["cert.pem", "key.pem"] {
        std::fs::copy(other.join("enclaves/fmrl/pair_0/pong_sim").join(f), enclave_dir.join(f))
            .unwrap();
    }
    let err = refused(node("pong_sim", &sim_args(), &enforce, domain));
    assert!(err.contains("cert.pem") && err.contains("another CA"), "{err}");
    for (path, bytes) in &saved {
        std::fs::write(path, bytes).unwrap();
    }

    // A governance altered after it was signed: it would let unauthenticated peers in.
    let governance = ks.join("enclaves/governance.p7s");
    let signed = std::fs::read_to_string(&governance).unwrap();
    let altered = signed.replacen(
        "<allow_unauthenticated_participants>false",
        "<allow_unauthenticated_participants>true",
        1,
    );
    assert_ne!(signed, altered);
    std::fs::write(&governance, altered).unwrap();
    let err = refused(node("pong_sim", &sim_args(), &enforce, domain));
    assert!(err.contains("governance.p7s") && err.contains("altered after signing"), "{err}");
    std::fs::write(&governance, signed).unwrap();

    // Permissive with no enclave folder: runs unsecured, and says so.
    let permissive = [("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_KEYSTORE", ks_text.as_str())];
    let out = start(node("pong_sim", &["-e", "/fmrl/nobody"], &permissive, domain))
        .wait(Duration::from_secs(4));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("running UNSECURED") && err.contains("node started"), "{err}");
}

#[test]
fn the_recorders_permissions_do_not_let_a_participant_publish_expert_labels() {
    let dir = tempfile::tempdir().unwrap();
    let ks = keystore(dir.path(), &["/fmrl/recorder", "/fmrl/diagnoser_0"]);
    let ks_text = ks.to_str().unwrap().to_string();
    let env = [
        ("ROS_SECURITY_ENABLE", "true"),
        ("ROS_SECURITY_STRATEGY", "Enforce"),
        ("ROS_SECURITY_KEYSTORE", ks_text.as_str()),
    ];
    let domain = private_domain(1);
    // A diagnoser posing as the recorder, with its identity and permissions: it may read every
    // topic, so its subscriptions are made, and then its expert_labels writer is refused.
    let args = ["-r", "__ns:=/fmrl", "-r", "__node:=recorder", "-e", "/fmrl/recorder"];
    let err = refused(node("diagnoser", &args, &env, domain));
    assert!(
        err.contains("not allowed by security") && err.contains("rt/fmrl/expert_labels"),
        "{err}"
    );
    // With its own enclave the same node starts (and runs until stopped).
    let args = ["-r", "__ns:=/fmrl", "-r", "__node:=diagnoser_0", "-e", "/fmrl/diagnoser_0"];
    let out = start(node("diagnoser", &args, &env, domain)).wait(Duration::from_secs(4));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("DDS Security on") && err.contains("node started"), "{err}");
    assert!(!err.contains("not allowed by security"), "{err}");
}

/// Both discovery paths of a secured participant: ROS's default range, and localhost only (one
/// after the other, on one domain).
#[test]
fn a_secured_pair_plays_the_held_out_serves_exactly_as_in_process() {
    secured_pair_matches_in_process(None);
    secured_pair_matches_in_process(Some("LOCALHOST"));
}

/// The secured pair, with `range` as ROS_AUTOMATIC_DISCOVERY_RANGE (None: ROS's default),
/// against the in-process evaluation.
fn secured_pair_matches_in_process(range: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    let serves = 300;
    let (path, expected) = fmrl_e2e::reference_policy(dir.path(), 200_000, 5, serves);

    let actor_enclave = "/fmrl/pair_0/policy_actor";
    let ks = keystore(dir.path(), &[SIM, actor_enclave]);
    let ks_text = ks.to_str().unwrap().to_string();
    let mut env = vec![
        ("ROS_SECURITY_ENABLE", "true"),
        ("ROS_SECURITY_STRATEGY", "Enforce"),
        ("ROS_SECURITY_KEYSTORE", ks_text.as_str()),
    ];
    if let Some(range) = range {
        env.push(("ROS_AUTOMATIC_DISCOVERY_RANGE", range));
    }
    let domain = private_domain(0);
    // The pair's shared topics live in the pipeline's namespace, as `fmrl launch` remaps them.
    let shared = [
        "-r",
        "trajectories:=/fmrl/trajectories",
        "-r",
        "failures:=/fmrl/failures",
        "-r",
        "pipeline_status:=/fmrl/pipeline_status",
        "-r",
        "policy_weights:=/fmrl/policy_weights",
    ];
    let policy_param = format!("policy_file:={}", path.display());
    let mut actor_args = vec!["-r", "__ns:=/fmrl/pair_0", "-e", actor_enclave, "-p", &policy_param];
    actor_args.extend(shared);
    let actor = start(node("policy_actor", &actor_args, &env, domain));
    let serves_param = format!("serves:={serves}");
    let mut args = sim_args();
    args.extend(["-p", &serves_param, "-p", "envs:=32"]);
    args.extend(shared);
    let sim = start(node("pong_sim", &args, &env, domain)).wait(Duration::from_secs(120));
    let _ = Command::new("kill").arg(actor.child.id().to_string()).status();
    let actor_out = actor.wait(Duration::from_secs(10));
    let sim_err = String::from_utf8_lossy(&sim.stderr);
    assert!(sim.status.success(), "pong_sim failed:\n{sim_err}");
    let summary: serde_json::Value = serde_json::from_slice(&sim.stdout).unwrap();
    println!(
        "secured ({range:?}): {summary}; in process: {} misses, {} ticks",
        expected.misses, expected.steps
    );
    fmrl_e2e::assert_plays_as_in_process(&summary, &expected, serves);
    for (name, log) in [
        ("pong_sim", sim_err.to_string()),
        ("policy_actor", String::from_utf8_lossy(&actor_out.stderr).to_string()),
    ] {
        assert!(log.contains("DDS Security on"), "{name} ran unsecured:\n{log}");
        // fmrl's own errors only: RustDDS logs transient crypto-handle errors while keys are
        // exchanged, which it then recovers from.
        let errors: Vec<&str> =
            log.lines().filter(|l| l.contains("ERROR") && l.contains(" fmrl")).collect();
        assert!(errors.is_empty(), "{name} logged errors:\n{}", errors.join("\n"));
    }
}
