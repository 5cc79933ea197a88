//! The recorder at the pipeline's full rate: pong_sim and policy_actor play 256 games at a time
//! while a recorder process writes every trajectory; its CPU share, its rate and what it lost,
//! beside writing the same messages straight to MCAP with the `mcap` crate in this process.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::bag::read_bag;
use serde::Serialize;

use super::nodes::{self, Discovery};
use crate::commands::launch::cpu::process_cpu_seconds;

/// The recorder figures.
#[derive(Serialize)]
pub struct Recorder {
    /// Games per batch of the simulator feeding it.
    pub envs: usize,
    /// pong_sim's `trajectory_batch_ms`: one TrajectoryBatch per this many ms.
    pub trajectory_batch_ms: u64,
    /// Serves (trajectories) the simulator published.
    pub published: u64,
    /// Serves in the bag.
    pub recorded: u64,
    /// Messages in the bag: one trajectory batch per simulator step that finished serves.
    pub recorded_messages: u64,
    /// Serves published but not in the bag.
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
    /// The same stream with `trajectory_batch_ms` 0 (a TrajectoryBatch per simulator step):
    /// messages/s recorded.
    pub per_step_messages_per_s: f64,
    /// Its recorder CPU, a fraction of one core.
    pub per_step_cpu_of_one_core: f64,
    /// Its serves published but not in the bag.
    pub per_step_dropped: u64,
    /// The same stream with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, where a sample may
    /// fill a loopback datagram (`topics::max_batched_sample_bytes`): messages/s recorded.
    pub localhost_messages_per_s: f64,
    /// Its MB/s of message bytes.
    pub localhost_mb_per_s: f64,
    /// Its recorder CPU, a fraction of one core.
    pub localhost_cpu_of_one_core: f64,
    /// Its serves published but not in the bag.
    pub localhost_dropped: u64,
    /// The same messages written with the `mcap` crate alone (zstd chunks of the same size and level),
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
        .compression_level(fmrl_core::bag::writer::ZSTD_LEVEL)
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

/// pong_sim's default `trajectory_batch_ms`, at which the recorder is measured.
pub const BATCH_MS: u64 = 10;

/// The recorder's fully qualified name, and its enclave under DDS Security.
pub const ENCLAVE: &str = "/bench/recorder";

/// One recorded stream: what the recorder took in and what it cost.
pub struct Stream {
    published: u64,
    recorded: u64,
    messages: Vec<(String, String, u64, Vec<u8>)>,
    seconds: f64,
    cpu_seconds: f64,
    bag: std::path::PathBuf,
}

impl Stream {
    /// Messages recorded per second of play.
    pub fn messages_per_s(&self) -> f64 {
        self.messages.len() as f64 / self.seconds
    }

    /// Message bytes recorded.
    fn bytes(&self) -> usize {
        self.messages.iter().map(|m| m.3.len()).sum()
    }

    fn mb_per_s(&self) -> f64 {
        self.bytes() as f64 / 1e6 / self.seconds
    }

    /// The recorder's CPU over the play time, a fraction of one core.
    pub fn cpu_of_one_core(&self) -> f64 {
        self.cpu_seconds / self.seconds
    }

    /// Serves published but not in the bag.
    pub fn dropped(&self) -> u64 {
        self.published.saturating_sub(self.recorded)
    }
}

/// pong_sim (publishing a TrajectoryBatch every `batch_ms`) and policy_actor, laid out as a
/// pair (`nodes::pair_args`), play `serves` serves 256 at a time, started by `spawner` (its
/// discovery, and its keystore if any), while a recorder records the trajectories into
/// `work/<tag>-bag`.
pub fn record_stream(
    spawner: &nodes::Spawner,
    policy_file: &Path,
    (serves, batch_ms): (u64, u64),
    work: &Path,
    tag: &str,
) -> anyhow::Result<Stream> {
    let spawn = |binary: &str, args: &[String], log: &Path, capture: bool| {
        spawner.spawn(binary, args, log, capture)
    };
    let bag = work.join(format!("{tag}-bag"));
    let log = |name: &str| work.join(format!("{tag}-{name}.log"));
    let recorder_args = vec![
        "-r".to_string(),
        "__ns:=/bench".into(),
        "-p".into(),
        format!("output:={}", bag.display()),
        "-p".into(),
        "topics:=[/bench/trajectories]".into(),
        "-e".into(),
        ENCLAVE.into(),
    ];
    let recorder = spawn("recorder", &recorder_args, &log("recorder"), false)?;
    // SIGINT: the recorder then finishes and indexes its bag.
    let recorder = nodes::node(recorder, nix::sys::signal::Signal::SIGINT);
    let actor_args = nodes::pair_args("policy_actor", nodes::actor_args(policy_file));
    let actor = spawn("policy_actor", &actor_args, &log("actor"), false)?;
    let actor = nodes::node(actor, nix::sys::signal::Signal::SIGTERM);
    // Discovery takes a second or two: let the recorder match before the stream starts.
    std::thread::sleep(Duration::from_secs(3));
    let cpu_before = process_cpu_seconds(recorder.id()).context("the recorder died")?;
    let mut sim_args = nodes::sim_args(super::compute::BATCH, serves);
    sim_args.extend(["-p".to_string(), format!("trajectory_batch_ms:={batch_ms}")]);
    let sim = spawn("pong_sim", &nodes::pair_args("pong_sim", sim_args), &log("sim"), true)?;
    let output = sim.wait_with_output()?;
    let cpu_after = process_cpu_seconds(recorder.id()).context("the recorder died")?;
    drop(actor);
    let status = recorder.stop()?;
    anyhow::ensure!(output.status.success(), "pong_sim failed; see {}", work.display());
    anyhow::ensure!(status.success(), "the recorder failed ({status}); see {}", work.display());
    let summary = nodes::sim_summary(&output)?;
    let read = read_bag(&bag)?;
    let messages: Vec<(String, String, u64, Vec<u8>)> =
        read.messages.into_iter().map(|m| (m.topic, m.type_name, m.log_time, m.data)).collect();
    let recorded = messages
        .iter()
        .filter_map(|m| fmrl_node::topics::from_cdr::<pong_msgs::TrajectoryBatch>(&m.3).ok())
        .map(|b| b.trajectories.len() as u64)
        .sum();
    Ok(Stream {
        published: summary["serves"].as_u64().context("no serves")?,
        recorded,
        messages,
        seconds: summary["play_seconds"].as_f64().context("no play_seconds")?,
        cpu_seconds: cpu_after - cpu_before,
        bag,
    })
}

/// Runs the recorder measurement with the node binaries in `bin`.
pub fn run(
    bin: &Path,
    policy_file: &Path,
    quick: bool,
    domain: u16,
    work: &Path,
) -> anyhow::Result<Recorder> {
    // About six seconds of play: the recorder's CPU is read from its start to its end, so a
    // short run counts discovery and the last flush as much as the stream.
    let serves = if quick { 2_500 } else { 100_000 };
    let batch_ms = BATCH_MS;
    let record = |batch_ms, discovery, tag| {
        let spawner = nodes::Spawner { bin, domain, discovery, keystore: None };
        record_stream(&spawner, policy_file, (serves, batch_ms), work, tag)
    };
    let stream = record(batch_ms, Discovery::Subnet, "batched")?;
    let per_step = record(0, Discovery::Subnet, "per-step")?;
    let localhost = record(batch_ms, Discovery::Localhost, "localhost")?;
    let recorded_messages = stream.messages.len() as u64;
    let bytes = stream.bytes();
    let raw_seconds = raw_mcap(&work.join("raw.mcap"), &stream.messages)?;
    let rate = stream.messages_per_s().round() as u64;
    let mean_bytes = bytes / stream.messages.len().max(1);
    tracing::info!(rate, bytes = mean_bytes, "ddsperf sub at the recorder's rate");
    let ddsperf_subscriber =
        super::dds::ddsperf_subscriber(rate.max(1), mean_bytes, if quick { 2 } else { 5 }, domain);
    Ok(Recorder {
        envs: super::compute::BATCH,
        trajectory_batch_ms: batch_ms,
        published: stream.published,
        recorded: stream.recorded,
        recorded_messages,
        dropped: stream.dropped(),
        seconds: stream.seconds,
        messages_per_s: stream.messages_per_s(),
        mb_per_s: stream.mb_per_s(),
        cpu_of_one_core: stream.cpu_of_one_core(),
        bag_bytes: dir_bytes(&stream.bag),
        per_step_messages_per_s: per_step.messages_per_s(),
        per_step_cpu_of_one_core: per_step.cpu_of_one_core(),
        per_step_dropped: per_step.dropped(),
        localhost_messages_per_s: localhost.messages_per_s(),
        localhost_mb_per_s: localhost.mb_per_s(),
        localhost_cpu_of_one_core: localhost.cpu_of_one_core(),
        localhost_dropped: localhost.dropped(),
        raw_mcap_messages_per_s: recorded_messages as f64 / raw_seconds,
        raw_mcap_mb_per_s: bytes as f64 / 1e6 / raw_seconds,
        raw_mcap_cpu_of_one_core: raw_seconds / stream.seconds,
        ddsperf_subscriber,
    })
}
