//! DDS Security's cost: pong_sim and policy_actor as `fmrl launch` lays out a pair, plain and
//! secured (each in its enclave of a keystore made for the run), side by side at each batch
//! size: steps/s, the round trip, and the time from starting the processes to the first
//! answered batch (discovery, and under security the handshakes); and the recorder taking the
//! pair's trajectories, its CPU plain and secured.

use std::path::Path;

use anyhow::Context as _;
use fmrl_core::histogram::Quantiles;
use fmrl_node::security::{documents::Domains, keystore::Keystore};
use serde::Serialize;

use super::nodes::{self, pair_args, PAIR};
use super::recorder;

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

/// The recorder taking the pair's trajectories, plain and secured.
#[derive(Serialize)]
pub struct SecuredRecorder {
    /// Serves played (and recorded) in each run.
    pub serves: u64,
    /// Messages/s recorded, plain.
    pub plain_messages_per_s: f64,
    /// Messages/s recorded, secured.
    pub secured_messages_per_s: f64,
    /// The recorder's CPU over the play time as a fraction of one core, plain.
    pub plain_cpu_of_one_core: f64,
    /// The same, secured.
    pub secured_cpu_of_one_core: f64,
    /// Secured CPU over plain.
    pub cpu_ratio: f64,
    /// Serves published but not in the bag, plain.
    pub plain_dropped: u64,
    /// The same, secured.
    pub secured_dropped: u64,
}

/// The figures.
#[derive(Serialize)]
pub struct Security {
    /// Per batch size.
    pub runs: Vec<SecuredRun>,
    /// The recorder at the pair's full rate.
    pub recorder: SecuredRecorder,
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
    let enclaves = ["pong_sim", "policy_actor"].map(|b| format!("{PAIR}/{b}"));
    for enclave in enclaves.iter().map(String::as_str).chain([recorder::ENCLAVE]) {
        ks.create_enclave(enclave, None, Domains::One(domain))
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
    let serves = if quick { 2_500 } else { 50_000 };
    tracing::info!(serves, "security: the recorder plain, then secured");
    let stream = |spawner: &nodes::Spawner, tag| {
        recorder::record_stream(spawner, policy_file, (serves, recorder::BATCH_MS), work, tag)
    };
    let subnet = nodes::Spawner { discovery: nodes::Discovery::Subnet, ..plain };
    let p = stream(&subnet, "recorder-plain")?;
    let s = stream(&nodes::Spawner { keystore: Some(&keystore), ..subnet }, "recorder-secured")?;
    let recorder = SecuredRecorder {
        serves,
        plain_messages_per_s: p.messages_per_s(),
        secured_messages_per_s: s.messages_per_s(),
        plain_cpu_of_one_core: p.cpu_of_one_core(),
        secured_cpu_of_one_core: s.cpu_of_one_core(),
        cpu_ratio: s.cpu_of_one_core() / p.cpu_of_one_core().max(1e-9),
        plain_dropped: p.dropped(),
        secured_dropped: s.dropped(),
    };
    Ok(Security { runs, recorder })
}
