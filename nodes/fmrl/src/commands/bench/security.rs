//! DDS Security's cost: pong_sim and policy_actor as `fmrl launch` lays out a pair, plain and
//! secured (each in its enclave of a keystore made for the run), side by side at each batch
//! size: steps/s, the round trip, and the time from starting the processes to the first
//! answered batch (discovery, and under security the handshakes).

use std::path::Path;

use anyhow::Context as _;
use fmrl_core::histogram::Quantiles;
use fmrl_node::security::{documents::Domains, keystore::Keystore};
use serde::Serialize;

use super::nodes;

/// One batch size, plain and secured.
#[derive(Serialize)]
pub struct SecuredRun {
    /// Games per state batch.
    pub envs: usize,
    /// Steps/s, plain.
    pub plain_steps_per_s: f64,
    /// Steps/s, secured.
    pub secured_steps_per_s: f64,
    /// Secured over plain.
    pub ratio: f64,
    /// Round trip, plain, microseconds.
    pub plain_round_trip_us: Quantiles,
    /// Round trip, secured, microseconds.
    pub secured_round_trip_us: Quantiles,
    /// From starting both processes to pong_sim's first answered batch, plain, seconds.
    pub plain_setup_s: f64,
    /// The same, secured.
    pub secured_setup_s: f64,
}

/// The figures.
#[derive(Serialize)]
pub struct Security {
    /// Per batch size.
    pub runs: Vec<SecuredRun>,
}

const PAIR: &str = "/bench/pair_0";

/// A pair node's arguments in `PAIR`, its shared topics one level up and its enclave named,
/// as `fmrl launch` starts it.
fn pair_args(binary: &str, mut args: Vec<String>) -> Vec<String> {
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

fn one_run(
    spawner: &nodes::Spawner,
    policy_file: &Path,
    envs: usize,
    serves: u64,
    logs: &Path,
    tag: &str,
) -> anyhow::Result<(serde_json::Value, f64)> {
    let log = |name: &str| logs.join(format!("{name}-{envs}-{tag}.log"));
    let started = std::time::Instant::now();
    let actor = spawner.spawn(
        "policy_actor",
        &pair_args("policy_actor", nodes::actor_args(policy_file)),
        &log("policy_actor"),
        false,
    )?;
    let actor = nodes::node(actor, nix::sys::signal::Signal::SIGTERM);
    let sim = spawner.spawn(
        "pong_sim",
        &pair_args("pong_sim", nodes::sim_args(envs, serves)),
        &log("pong_sim"),
        true,
    )?;
    let output = sim.wait_with_output().context("pong_sim did not finish")?;
    // pong_sim sleeps half a second after its summary so the last messages leave.
    let wall = started.elapsed().as_secs_f64() - 0.5;
    drop(actor);
    if !output.status.success() {
        anyhow::bail!("pong_sim ({tag}) failed ({}); see {}", output.status, logs.display());
    }
    let summary = nodes::sim_summary(&output)?;
    let play = summary["play_seconds"].as_f64().context("pong_sim summary without play_seconds")?;
    Ok((summary, (wall - play).max(0.0)))
}

fn quantiles(summary: &serde_json::Value) -> Quantiles {
    let q = &summary["round_trip_us"];
    Quantiles {
        samples: q["samples"].as_u64().unwrap_or(0),
        p50: q["p50"].as_u64().unwrap_or(0),
        p99: q["p99"].as_u64().unwrap_or(0),
        max: q["max"].as_u64().unwrap_or(0),
    }
}

/// Runs the pair plain and secured at each of `batch_sizes`.
pub fn run(
    bin: &Path,
    policy_file: &Path,
    batch_sizes: &[usize],
    quick: bool,
    domain: u16,
    work: &Path,
) -> anyhow::Result<Security> {
    let keystore = work.join("keystore");
    if keystore.exists() {
        std::fs::remove_dir_all(&keystore)
            .with_context(|| format!("cannot remove {}", keystore.display()))?;
    }
    let ks = Keystore::at(&keystore);
    ks.create(Domains::One(domain)).context("cannot create the bench's keystore")?;
    for binary in ["pong_sim", "policy_actor"] {
        ks.create_enclave(&format!("{PAIR}/{binary}"), None, Domains::One(domain))
            .context("cannot create the bench's enclaves")?;
    }
    let keystore = std::path::absolute(&keystore)?;
    let plain =
        nodes::Spawner { bin, domain, discovery: nodes::Discovery::Inherited, keystore: None };
    let secured = nodes::Spawner { keystore: Some(&keystore), ..plain };
    let mut runs = Vec::new();
    for &envs in batch_sizes {
        let serves = match envs {
            1 => 300,
            e => 40 * e as u64,
        } / if quick { 4 } else { 1 };
        tracing::info!(envs, serves, "security: the pair plain, then secured");
        let (p, p_setup) = one_run(&plain, policy_file, envs, serves.max(1), work, "plain")?;
        let (s, s_setup) = one_run(&secured, policy_file, envs, serves.max(1), work, "secured")?;
        let rate = |x: &serde_json::Value| x["ticks_per_second"].as_f64().unwrap_or(0.0);
        runs.push(SecuredRun {
            envs,
            plain_steps_per_s: rate(&p),
            secured_steps_per_s: rate(&s),
            ratio: rate(&s) / rate(&p).max(1e-9),
            plain_round_trip_us: quantiles(&p),
            secured_round_trip_us: quantiles(&s),
            plain_setup_s: p_setup,
            secured_setup_s: s_setup,
        });
    }
    Ok(Security { runs })
}
