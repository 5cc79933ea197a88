//! The node processes the bench starts: pong_sim, policy_actor and the recorder on the bench's
//! namespace and private domain, each logging to a file of the work directory.

use std::path::Path;
use std::process::{Child, Command, Stdio};

use anyhow::Context as _;

/// A node process, stopped (`signal`, then waited for) when dropped.
pub struct Node {
    child: Child,
    stop: nix::sys::signal::Signal,
}

impl Node {
    /// The process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Stops the node and returns how it exited.
    pub fn stop(mut self) -> std::io::Result<std::process::ExitStatus> {
        self.signal();
        self.child.wait()
    }

    fn signal(&self) {
        let _ =
            nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.child.id() as i32), self.stop);
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        self.signal();
        let _ = self.child.wait();
    }
}

/// Which peers a node's discovery reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Discovery {
    /// Whatever this process's environment says.
    Inherited,
    /// ROS 2's default range (the discovery-range variables removed).
    Subnet,
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`: loopback only.
    Localhost,
}

/// Where and how the bench starts node processes: binaries from `bin`, on `domain`, with
/// `discovery`.
#[derive(Clone, Copy)]
pub struct Spawner<'a> {
    /// Directory of the node binaries.
    pub bin: &'a Path,
    /// DDS domain.
    pub domain: u16,
    /// Discovery range of the processes.
    pub discovery: Discovery,
    /// A keystore to run them secured in (each in the enclave its `-e` names), or plain.
    pub keystore: Option<&'a Path>,
}

impl Spawner<'_> {
    /// Starts `binary` with `ros_args` after `--ros-args`; stderr goes to `log`, stdout is
    /// piped when `capture` (for pong_sim's summary).
    pub fn spawn(
        &self,
        binary: &str,
        ros_args: &[String],
        log: &Path,
        capture: bool,
    ) -> anyhow::Result<Child> {
        let stderr = std::fs::File::create(log)
            .with_context(|| format!("cannot create {}", log.display()))?;
        let mut command = Command::new(self.bin.join(binary));
        match self.discovery {
            Discovery::Inherited => {}
            Discovery::Subnet => {
                command
                    .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
                    .env_remove("ROS_LOCALHOST_ONLY");
            }
            Discovery::Localhost => {
                command
                    .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
                    .env_remove("ROS_LOCALHOST_ONLY");
            }
        }
        use fmrl_node::security::enclave as sec;
        for var in [sec::ENABLE, sec::STRATEGY, sec::KEYSTORE, sec::ENCLAVE_OVERRIDE] {
            command.env_remove(var);
        }
        if let Some(keystore) = self.keystore {
            command.envs(sec::enforcing(keystore));
        }
        command
            .arg("--ros-args")
            .args(ros_args)
            .env("ROS_DOMAIN_ID", self.domain.to_string())
            .stdin(Stdio::null())
            .stdout(if capture { Stdio::piped() } else { Stdio::null() })
            .stderr(stderr)
            .spawn()
            .with_context(|| format!("cannot start {binary}"))
    }
}

/// A node that `stop`s with `signal` when dropped or stopped.
pub fn node(child: Child, signal: nix::sys::signal::Signal) -> Node {
    Node { child, stop: signal }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// A greedy policy_actor with `policy_file` under /bench.
pub fn actor_args(policy_file: &Path) -> Vec<String> {
    let mut a = strings(&["-r", "__ns:=/bench", "-p"]);
    a.push(format!("policy_file:={}", policy_file.display()));
    a.extend(strings(&["-p", "exploration:=greedy", "--log-level", "warn"]));
    a
}

/// A pong_sim under /bench playing `serves` serves `envs` at a time, without the view.
pub fn sim_args(envs: usize, serves: u64) -> Vec<String> {
    let mut a = strings(&["-r", "__ns:=/bench", "-p"]);
    a.push(format!("envs:={envs}"));
    a.push("-p".into());
    a.push(format!("serves:={serves}"));
    a.extend(strings(&[
        "-p",
        "view_hz:=0.0",
        "-p",
        "action_timeout_ms:=30000",
        "--log-level",
        "warn",
    ]));
    a
}

/// The pair's namespace: pong_sim and policy_actor as `fmrl launch` lays out pair 0 of the
/// bench's pipeline namespace `/bench`.
pub const PAIR: &str = "/bench/pair_0";

/// A pair node's arguments (`actor_args`, `sim_args`) moved into `PAIR`, its shared topics
/// remapped one level up and its enclave named, as `fmrl launch` starts it. The enclave is
/// used only when the spawner has a keystore.
pub fn pair_args(binary: &str, mut args: Vec<String>) -> Vec<String> {
    for a in args.iter_mut() {
        if a == "__ns:=/bench" {
            *a = format!("__ns:={PAIR}");
        }
    }
    for topic in ["trajectories", "failures", "pipeline_status", "policy_weights"] {
        args.extend(["-r".to_string(), format!("{topic}:=/bench/{topic}")]);
    }
    args.extend(["-e".to_string(), format!("{PAIR}/{binary}")]);
    args
}

/// pong_sim's JSON summary: the last JSON line it printed.
pub fn sim_summary(output: &std::process::Output) -> anyhow::Result<serde_json::Value> {
    let text = String::from_utf8_lossy(&output.stdout);
    let line =
        text.lines().rev().find(|l| l.starts_with('{')).context("pong_sim printed no summary")?;
    serde_json::from_str(line).context("pong_sim's summary is not JSON")
}
