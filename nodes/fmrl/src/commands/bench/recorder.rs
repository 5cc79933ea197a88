//! The recorder at the pipeline's full rate: pong_sim and policy_actor play 256 games at a time
//! while a recorder process writes every trajectory; its CPU share, its rate and what it lost,
//! beside writing the same messages straight to MCAP with the `mcap` crate in this process.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::bag::read_bag;
use serde::Serialize;

use crate::commands::launch::cpu::process_cpu_seconds;

/// The recorder figures.
#[derive(Serialize)]
pub struct Recorder {
    /// Games per batch of the simulator feeding it.
    pub envs: usize,
    /// Trajectories the simulator published.
    pub published: u64,
    /// Trajectories in the bag.
    pub recorded: u64,
    /// Published but not in the bag.
    pub dropped: u64,
    /// Seconds the simulator played.
    pub seconds: f64,
    /// Messages/s recorded.
    pub messages_per_s: f64,
    /// Serialized MB/s recorded (message bytes, before compression).
    pub mb_per_s: f64,
    /// Recorder CPU from the simulator's start to its exit over the simulator's play time, as a
    /// fraction of one core (an overestimate: discovery and the last half second count too).
    pub cpu_of_one_core: f64,
    /// Bytes of the bag's files (zstd).
    pub bag_bytes: u64,
    /// The same messages written with the `mcap` crate alone (zstd chunks of the same size),
    /// messages/s.
    pub raw_mcap_messages_per_s: f64,
    /// The raw writes, MB/s of message bytes.
    pub raw_mcap_mb_per_s: f64,
    /// CPU seconds the raw writes take per second of the recorder's traffic: the share of a
    /// core that writing alone needs at this rate.
    pub raw_mcap_cpu_of_one_core: f64,
    /// Cyclone DDS receiving a stream at the same rate and message size (`ddsperf sub`), or
    /// why it could not run: the cost of the DDS part alone in another implementation.
    pub ddsperf_subscriber: Result<super::dds::DdsPerfSub, String>,
}

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum())
        .unwrap_or(0)
}

/// Writes `messages` (topic, type, log time, CDR) to an MCAP file the way the recorder does,
/// with nothing but the `mcap` crate; returns the seconds it took.
fn raw_mcap(path: &Path, messages: &[(String, String, u64, Vec<u8>)]) -> anyhow::Result<f64> {
    let started = Instant::now();
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(768 * 1024))
        .create(BufWriter::new(file))?;
    let mut channels: BTreeMap<&str, u16> = BTreeMap::new();
    for (sequence, (topic, type_name, time, data)) in messages.iter().enumerate() {
        let channel = match channels.get(topic.as_str()) {
            Some(&c) => c,
            None => {
                let schema = pong_msgs::definitions::ros2msg_schema(type_name).unwrap_or_default();
                let schema = writer.add_schema(type_name, "ros2msg", schema.as_bytes())?;
                let c = writer.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
                channels.insert(topic, c);
                c
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: sequence as u32,
            log_time: *time,
            publish_time: *time,
        };
        writer.write_to_known_channel(&header, data)?;
    }
    writer.finish()?;
    Ok(started.elapsed().as_secs_f64())
}

/// Runs the recorder measurement with the node binaries in `bin`.
pub fn run(
    bin: &Path,
    policy_file: &Path,
    quick: bool,
    domain: u16,
    work: &Path,
) -> anyhow::Result<Recorder> {
    let envs = super::compute::BATCH;
    let serves = if quick { 2_500 } else { 20_000 };
    let bag = work.join("recorder-bag");
    let env = ("ROS_DOMAIN_ID", domain.to_string());
    let log = |name: &str| std::fs::File::create(work.join(format!("{name}.log")));
    let mut recorder = Command::new(bin.join("recorder"))
        .args(["--ros-args", "-p"])
        .arg(format!("output:={}", bag.display()))
        .args(["-p", "topics:=[/bench/trajectories]"])
        .env(env.0, &env.1)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log("recorder")?)
        .spawn()
        .context("cannot start the recorder")?;
    let mut actor = Command::new(bin.join("policy_actor"))
        .args(["--ros-args", "-r", "__ns:=/bench", "-p"])
        .arg(format!("policy_file:={}", policy_file.display()))
        .args(["-p", "exploration:=greedy"])
        .env(env.0, &env.1)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log("recorder-actor")?)
        .spawn()
        .context("cannot start policy_actor")?;
    // Discovery takes about 1.7 s here; the recorder must have matched before the first serve
    // ends, or it misses trajectories (they are volatile), which the bench would count as drops.
    std::thread::sleep(Duration::from_secs(3));
    let cpu_before = process_cpu_seconds(recorder.id()).context("the recorder died")?;
    let sim = Command::new(bin.join("pong_sim"))
        .args(["--ros-args", "-r", "__ns:=/bench", "-p"])
        .arg(format!("envs:={envs}"))
        .arg("-p")
        .arg(format!("serves:={serves}"))
        .args(["-p", "view_hz:=0.0"])
        .env(env.0, &env.1)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(log("recorder-sim")?)
        .spawn()
        .context("cannot start pong_sim")?;
    let output = sim.wait_with_output()?;
    let cpu_after = process_cpu_seconds(recorder.id()).context("the recorder died")?;
    let stop = |c: &std::process::Child, s| {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(c.id() as i32), s);
    };
    stop(&actor, nix::sys::signal::Signal::SIGTERM);
    let _ = actor.wait();
    stop(&recorder, nix::sys::signal::Signal::SIGINT);
    let status = recorder.wait()?;
    anyhow::ensure!(output.status.success(), "pong_sim failed; see {}", work.display());
    anyhow::ensure!(status.success(), "the recorder failed ({status}); see {}", work.display());
    let text = String::from_utf8_lossy(&output.stdout);
    let summary: serde_json::Value = serde_json::from_str(
        text.lines().rev().find(|l| l.starts_with('{')).context("pong_sim printed no summary")?,
    )?;
    let published = summary["serves"].as_u64().context("no serves")?;
    let seconds = summary["play_seconds"].as_f64().context("no play_seconds")?;

    let read = read_bag(&bag)?;
    let messages: Vec<(String, String, u64, Vec<u8>)> =
        read.messages.into_iter().map(|m| (m.topic, m.type_name, m.log_time, m.data)).collect();
    let recorded = messages.len() as u64;
    let bytes: usize = messages.iter().map(|m| m.3.len()).sum();
    let raw_seconds = raw_mcap(&work.join("raw.mcap"), &messages)?;
    let rate = (recorded as f64 / seconds).round() as u64;
    let mean_bytes = bytes / messages.len().max(1);
    tracing::info!(rate, bytes = mean_bytes, "ddsperf sub at the recorder's rate");
    let ddsperf_subscriber =
        super::dds::ddsperf_subscriber(rate.max(1), mean_bytes, if quick { 2 } else { 5 }, domain);
    Ok(Recorder {
        envs,
        published,
        recorded,
        dropped: published.saturating_sub(recorded),
        seconds,
        messages_per_s: recorded as f64 / seconds,
        mb_per_s: bytes as f64 / 1e6 / seconds,
        cpu_of_one_core: (cpu_after - cpu_before) / seconds,
        bag_bytes: dir_bytes(&bag),
        raw_mcap_messages_per_s: recorded as f64 / raw_seconds,
        raw_mcap_mb_per_s: bytes as f64 / 1e6 / raw_seconds,
        raw_mcap_cpu_of_one_core: raw_seconds / seconds,
        ddsperf_subscriber,
    })
}
