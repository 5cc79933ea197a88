//! DDS: the simulator-to-actor round trip and environment steps/s through two node processes
//! at several batch sizes, beside the same work in one process, and Cyclone DDS's `ddsperf`
//! ping/pong on the same machine as the reference for raw DDS latency.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::histogram::Quantiles;
use fmrl_core::policy::{BatchScratch, Policy};
use fmrl_core::pong::{PongBatch, PongConfig};
use fmrl_core::seeds::{Purpose, SeedStream};
use serde::Serialize;

use super::compute::median_rate;
use super::nodes;
use crate::commands::launch::cpu::process_cpu_seconds;

/// One batch size through DDS and in one process.
#[derive(Serialize)]
pub struct BatchRun {
    /// Games per state batch.
    pub envs: usize,
    /// Game ticks played through DDS.
    pub ticks: u64,
    /// Environment steps/s through pong_sim and policy_actor over DDS.
    pub dds_steps_per_s: f64,
    /// The same work (the actor's batched greedy forward pass, then the batch step) in one
    /// process.
    pub in_process_steps_per_s: f64,
    /// DDS over in-process.
    pub ratio: f64,
    /// Send of a state batch to acceptance of its answer, microseconds (pong_sim's count).
    pub round_trip_us: Quantiles,
    /// CPU seconds per thousand steps, simulator and actor processes together.
    pub cpu_ms_per_1000_steps: f64,
}

/// Cyclone DDS ping/pong at one payload size.
#[derive(Serialize)]
pub struct DdsPerf {
    /// Payload bytes (the size of a state batch of `envs` games).
    pub bytes: usize,
    /// The batch size whose message size this matches.
    pub envs: usize,
    /// Median of the per-second round-trip medians, microseconds.
    pub p50_us: f64,
    /// Median of the per-second 99th percentiles, microseconds.
    pub p99_us: f64,
    /// Round trips measured.
    pub round_trips: u64,
}

/// pong_sim's `spin_wait_us` in the spinning runs: above the round trip at every size measured,
/// so the answer is taken while spinning.
pub const SPIN_WAIT_US: u64 = 300;

/// The DDS figures.
#[derive(Serialize)]
pub struct Dds {
    /// Per batch size, with the nodes' defaults.
    pub runs: Vec<BatchRun>,
    /// pong_sim's `spin_wait_us` in `spinning`.
    pub spin_wait_us: u64,
    /// Per batch size again, pong_sim busy-waiting for each answer (`spin_wait_us`).
    pub spinning: Vec<BatchRun>,
    /// ddsperf at the sizes of the smallest and largest batch, or why it could not run.
    pub ddsperf: Result<Vec<DdsPerf>, String>,
}

/// The in-process reference: the loop pong_sim and policy_actor run between them (observations,
/// one batched greedy forward pass, one batch step, resets), without DDS.
fn in_process_rate(policy: &Policy, envs: usize, quick: bool) -> anyhow::Result<f64> {
    let config = PongConfig::default();
    let stream = SeedStream::new(1, Purpose::Evaluation);
    let mut next = 0u64;
    let seeds: Vec<u64> = (0..envs as u64).map(|i| stream.serve_seed(i)).collect();
    next += envs as u64;
    let mut batch = PongBatch::new(config, &seeds)?;
    let mut scratch = BatchScratch::default();
    let (mut observations, mut logits, mut actions) = (Vec::new(), Vec::new(), Vec::new());
    let all: Vec<usize> = (0..envs).collect();
    const STEPS: u64 = 64;
    Ok(median_rate(STEPS * envs as u64, quick, || {
        for _ in 0..STEPS {
            observations.clear();
            observations.extend(batch.states().iter().map(|s| s.observation()));
            policy.act_rows(&observations, &mut scratch, &mut logits, &mut actions);
            batch.step_selected(&all, &actions);
            for i in 0..envs {
                if batch.is_done(i) {
                    batch.reset_env(i, stream.serve_seed(next));
                    next += 1;
                }
            }
        }
    }))
}

/// Runs pong_sim and policy_actor for `serves` serves of `envs` games and returns pong_sim's
/// summary and the two processes' CPU seconds.
fn through_dds(
    bin: &Path,
    policy_file: &Path,
    (envs, spin_wait_us): (usize, u64),
    serves: u64,
    domain: u16,
    logs: &Path,
) -> anyhow::Result<(serde_json::Value, f64)> {
    let log = |name: &str| logs.join(format!("{name}-{envs}-spin{spin_wait_us}.log"));
    let mut sim_args = nodes::sim_args(envs, serves);
    sim_args.extend(["-p".to_string(), format!("spin_wait_us:={spin_wait_us}")]);
    let spawner =
        nodes::Spawner { bin, domain, discovery: nodes::Discovery::Inherited, keystore: None };
    let actor = spawner.spawn(
        "policy_actor",
        &nodes::actor_args(policy_file),
        &log("policy_actor"),
        false,
    )?;
    let actor = nodes::node(actor, nix::sys::signal::Signal::SIGTERM);
    let sim = spawner.spawn("pong_sim", &sim_args, &log("pong_sim"), true)?;
    let sim_pid = sim.id();
    let watcher = std::thread::spawn(move || {
        // The simulator's CPU, read just before it exits (it sleeps 0.5 s after printing).
        let mut last = 0.0;
        while let Some(s) = process_cpu_seconds(sim_pid) {
            last = s;
            std::thread::sleep(Duration::from_millis(20));
        }
        last
    });
    let output = sim.wait_with_output().context("pong_sim did not finish")?;
    let actor_cpu = process_cpu_seconds(actor.id()).unwrap_or(0.0);
    drop(actor);
    let sim_cpu = watcher.join().unwrap_or(0.0);
    if !output.status.success() {
        anyhow::bail!("pong_sim failed ({}); see {}", output.status, logs.display());
    }
    Ok((nodes::sim_summary(&output)?, sim_cpu + actor_cpu))
}

/// Serialized size of a state batch of `envs` games, as on the wire.
fn state_batch_bytes(envs: usize) -> usize {
    let m = pong_msgs::StateBatch {
        id: pong_msgs::MessageId { producer: "/bench/pong_sim".into(), sequence: 0 },
        batch_step: 0,
        policy_version: 0,
        env_ids: vec![0; envs],
        states: vec![pong_msgs::GameState::default(); envs],
    };
    fmrl_node::topics::to_cdr(&m).len()
}

/// `ddsperf -i DOMAIN -D SECONDS ARGS...`, its stdout piped.
fn ddsperf_process(
    domain: u16,
    seconds: u64,
    args: &[String],
) -> Result<std::process::Child, String> {
    Command::new("ddsperf")
        .args(["-i", &domain.to_string(), "-D", &seconds.to_string()])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| {
            format!("cannot run ddsperf ({e}): install it with scripts/setup-bench.sh (Debian cyclonedds-tools)")
        })
}

/// Cyclone DDS receiving a stream: `ddsperf sub` while `ddsperf pub` sends at a fixed rate.
#[derive(Serialize)]
pub struct DdsPerfSub {
    /// Samples/s sent.
    pub rate: u64,
    /// Payload bytes.
    pub bytes: usize,
    /// The subscriber's CPU (all its threads), median over its per-second reports, as a
    /// fraction of one core.
    pub cpu_of_one_core: f64,
    /// Samples received.
    pub received: u64,
    /// Samples the subscriber counted as lost.
    pub lost: u64,
}

/// `ddsperf sub` against `ddsperf pub RATEHz size BYTES` for `seconds`: Cyclone's own cost of
/// receiving a stream like the recorder's.
pub fn ddsperf_subscriber(
    rate: u64,
    bytes: usize,
    seconds: u64,
    domain: u16,
) -> Result<DdsPerfSub, String> {
    let sub = ddsperf_process(domain, seconds + 2, &["sub".into()])?;
    std::thread::sleep(Duration::from_millis(300));
    let publisher = ddsperf_process(
        domain,
        seconds,
        &["pub".into(), format!("{rate}Hz"), "size".into(), bytes.to_string()],
    )?;
    let _ = publisher.wait_with_output();
    let text = sub.wait_with_output().map_err(|e| format!("ddsperf sub: {e}"))?.stdout;
    parse_ddsperf_sub(&String::from_utf8_lossy(&text), rate, bytes)
}

/// The subscriber's per-second lines: `... size 150 total 35093 lost 0 ...` and
/// `... rss:7.2MB vcsw:1163 ivcsw:273 tev:0%+1% recvUC:1%+1%` (CPU per thread, user+system).
pub fn parse_ddsperf_sub(text: &str, rate: u64, bytes: usize) -> Result<DdsPerfSub, String> {
    let mut cpu = Vec::new();
    let (mut received, mut lost) = (0, 0);
    for line in text.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        if let Some(i) = words.iter().position(|w| *w == "total") {
            received = words.get(i + 1).and_then(|w| w.parse().ok()).unwrap_or(received);
            lost = words.get(i + 3).and_then(|w| w.parse().ok()).unwrap_or(lost);
        }
        if !line.contains("rss:") || received == 0 {
            continue; // before data flows: idle seconds would lower the median
        }
        let percent: f64 = words
            .iter()
            .filter_map(|w| w.split_once(':'))
            .filter(|(name, _)| !matches!(*name, "rss" | "vcsw" | "ivcsw"))
            .filter_map(|(_, v)| {
                let (u, s) = v.split_once('+')?;
                Some(
                    u.trim_end_matches('%').parse::<f64>().ok()?
                        + s.trim_end_matches('%').parse::<f64>().ok()?,
                )
            })
            .sum();
        cpu.push(percent / 100.0);
    }
    if received == 0 || cpu.is_empty() {
        return Err("ddsperf sub received nothing (did pub and sub match?)".into());
    }
    cpu.sort_by(f64::total_cmp);
    Ok(DdsPerfSub { rate, bytes, cpu_of_one_core: cpu[cpu.len() / 2], received, lost })
}

/// `ddsperf ping` against `ddsperf pong` for `seconds` at `bytes` payload.
fn ddsperf(bytes: usize, envs: usize, seconds: u64, domain: u16) -> Result<DdsPerf, String> {
    let pong = ddsperf_process(domain, seconds + 2, &["pong".into()])?;
    let _pong = nodes::node(pong, nix::sys::signal::Signal::SIGTERM);
    std::thread::sleep(Duration::from_millis(300));
    let ping =
        ddsperf_process(domain, seconds + 2, &["ping".into(), "size".into(), bytes.to_string()])?;
    let text = ping.wait_with_output().map_err(|e| format!("ddsperf ping: {e}"))?.stdout;
    parse_ddsperf(&String::from_utf8_lossy(&text), bytes, envs)
}

/// The per-second lines of `ddsperf ping`: `... 50% 29.4us 90% 36.6us 99% 79.4us ... cnt 20180`.
pub fn parse_ddsperf(text: &str, bytes: usize, envs: usize) -> Result<DdsPerf, String> {
    let field = |words: &[&str], key: &str| -> Option<f64> {
        let i = words.iter().position(|w| *w == key)?;
        words.get(i + 1)?.trim_end_matches("us").parse().ok()
    };
    let mut p50 = Vec::new();
    let mut p99 = Vec::new();
    let mut count = 0u64;
    for line in text.lines().filter(|l| l.contains(" 50% ")) {
        let words: Vec<&str> = line.split_whitespace().collect();
        if let (Some(a), Some(b), Some(n)) =
            (field(&words, "50%"), field(&words, "99%"), field(&words, "cnt"))
        {
            p50.push(a);
            p99.push(b);
            count += n as u64;
        }
    }
    if p50.is_empty() {
        return Err("ddsperf printed no round-trip statistics (did ping and pong match?)".into());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok(DdsPerf {
        bytes,
        envs,
        p50_us: median(&mut p50),
        p99_us: median(&mut p99),
        round_trips: count,
    })
}

/// Runs the DDS measurements at each of `batch_sizes`.
pub fn run(
    bin: &Path,
    policy: &Policy,
    policy_file: &Path,
    batch_sizes: &[usize],
    quick: bool,
    domain: u16,
    logs: &Path,
) -> anyhow::Result<Dds> {
    let (mut runs, mut spinning) = (Vec::new(), Vec::new());
    for &envs in batch_sizes {
        // About two seconds of play at each size (less with --quick).
        let serves = match envs {
            1 => 300,
            e => 40 * e as u64,
        } / if quick { 4 } else { 1 };
        let in_process = in_process_rate(policy, envs, quick)?;
        for spin_wait_us in [0, SPIN_WAIT_US] {
            tracing::info!(envs, serves, spin_wait_us, "DDS: pong_sim and policy_actor");
            let started = Instant::now();
            let setting = (envs, spin_wait_us);
            let (summary, cpu) =
                through_dds(bin, policy_file, setting, serves.max(1), domain, logs)?;
            tracing::debug!(seconds = started.elapsed().as_secs_f64(), "DDS run done");
            let ticks = summary["ticks"].as_u64().context("pong_sim summary without ticks")?;
            let dds_rate = summary["ticks_per_second"].as_f64().context("no ticks_per_second")?;
            let round_trip_us: Quantiles = Quantiles {
                samples: summary["round_trip_us"]["samples"].as_u64().unwrap_or(0),
                p50: summary["round_trip_us"]["p50"].as_u64().unwrap_or(0),
                p99: summary["round_trip_us"]["p99"].as_u64().unwrap_or(0),
                max: summary["round_trip_us"]["max"].as_u64().unwrap_or(0),
            };
            let run = BatchRun {
                envs,
                ticks,
                dds_steps_per_s: dds_rate,
                in_process_steps_per_s: in_process,
                ratio: dds_rate / in_process,
                round_trip_us,
                cpu_ms_per_1000_steps: 1e6 * cpu / ticks.max(1) as f64,
            };
            if spin_wait_us == 0 {
                runs.push(run)
            } else {
                spinning.push(run)
            }
        }
    }
    let seconds = if quick { 2 } else { 5 };
    let sizes = [batch_sizes.first(), batch_sizes.last()];
    let mut perf = Vec::new();
    let mut failed = None;
    for envs in sizes.into_iter().flatten().copied().collect::<std::collections::BTreeSet<_>>() {
        tracing::info!(envs, "ddsperf ping/pong");
        match ddsperf(state_batch_bytes(envs), envs, seconds, domain) {
            Ok(p) => perf.push(p),
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
    }
    Ok(Dds { runs, spin_wait_us: SPIN_WAIT_US, spinning, ddsperf: failed.map_or(Ok(perf), Err) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ddsperf_lines_are_parsed() {
        let text = "[1] participant vm:1: new\n\
            [1] 2.000  vm:2 size 12 mean 24.6us min 4.3us 50% 29.4us 90% 36.6us 99% 79.4us max 1862.0us cnt 20180\n\
            [1] 2.000  rss:7.6MB vcsw:15929\n\
            [1] 3.000  vm:2 size 12 mean 34.2us min 4.3us 50% 34.2us 90% 40.1us 99% 108.8us max 2126.4us cnt 14570\n\
            [1] 4.000  vm:2 size 12 mean 35.7us min 4.3us 50% 33.7us 90% 40.4us 99% 114.0us max 2877.1us cnt 13943\n";
        let p = parse_ddsperf(text, 12, 1).unwrap();
        assert_eq!((p.p50_us, p.p99_us, p.round_trips), (33.7, 108.8, 48693));
        assert!(parse_ddsperf("nothing matched", 12, 1).is_err());
    }

    #[test]
    fn ddsperf_subscriber_lines_are_parsed() {
        let text = "[1] 1.000  rss:7.0MB vcsw:10 ivcsw:2 recvUC:0%+0%\n\
            [1] 2.000  size 150 total 10000 lost 0 delta 10000 lost 0 rate 10.00 kS/s\n\
            [1] 2.000  rss:7.2MB vcsw:1163 ivcsw:273 tev:0%+1% recvUC:1%+1%\n\
            [1] 3.000  size 150 total 20001 lost 2 delta 10001 lost 0 rate 10.00 kS/s\n\
            [1] 3.000  rss:7.2MB vcsw:1189 ivcsw:294 recvUC:2%+2%\n\
            [1] 4.000  rss:7.2MB vcsw:1184 ivcsw:309 tev:0%+1% recvUC:1%+0%\n";
        let s = parse_ddsperf_sub(text, 10_000, 150).unwrap();
        assert_eq!((s.received, s.lost), (20001, 2));
        // Seconds with data: 3%, 4%, 2%; the idle first second does not count.
        assert!((s.cpu_of_one_core - 0.03).abs() < 1e-12, "{}", s.cpu_of_one_core);
        assert!(parse_ddsperf_sub("no data", 1, 1).is_err());
    }
}
