//! recorder: records pipeline topics to a rosbag2 bag (MCAP, ros2 profile; see
//! `fmrl_core::bag`). `topics` names them in full (empty: every topic recorded by default for
//! `pipeline_namespace` and `pairs`); each is subscribed with the QoS its publishers offer and
//! written as the CDR bytes of the wire format. The bag is flushed every `flush_interval_ms`
//! (what a crash can lose), split every `split_mb` or `split_s`, and finished — fully indexed, with
//! `metadata.yaml` — on SIGINT or SIGTERM. Every file names the game the episodes are played in
//! (`catch_margin`, as the simulators have it) in an MCAP metadata record. Prints the per-topic
//! counts as JSON at the end.

use std::time::{Duration, SystemTime};

use anyhow::Context as _;
use fmrl_core::bag::{game_record, BagWriter, TopicSpec, WriterOptions, GAME_RECORD};
use fmrl_node::game;
use fmrl_node::node::{self, start, Check, Param, Started};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics::{self, PipelineTopic};
use futures::StreamExt;
use pong_msgs::definitions::ros2msg_schema;
use ros2_client::Subscription;
use serde::{de::DeserializeOwned, Serialize};
use tokio::sync::mpsc;

fn params() -> Vec<Param> {
    vec![
        Param {
            description: "the simulators' catch_margin: the game the bag names as its episodes' (fmrl bag resimulate judges them in it)",
            ..game::catch_margin_param()
        },
        Param {
            name: "output",
            default: ParamValue::String(String::new()),
            description: "bag directory to create (empty: bags/recording-<UTC time>); a node restarted by the launcher for the n-th time writes <output>.<n>",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "topics",
            default: ParamValue::StringArray(Vec::new()),
            description: "full names of the topics to record (empty: the pipeline's defaults)",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "pipeline_namespace",
            default: ParamValue::String("/fmrl".into()),
            description: "namespace of the pipeline whose default topics are recorded",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "pairs",
            default: ParamValue::Integer(1),
            description: "simulator/actor pairs whose view is recorded by default",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "flush_interval_ms",
            default: ParamValue::Integer(1000),
            description: "longest time between flushes: what a crash can lose",
            check: Check::Positive,
            live: false,
        },
        Param {
            name: "split_s",
            default: ParamValue::Integer(0),
            description: "start a new file after this many seconds of recording (0: never)",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "poll_interval_ms",
            default: ParamValue::Integer(5),
            description: "take arrived messages every this many ms (0: wake for each message)",
            check: Check::NonNegative,
            live: false,
        },
        Param {
            name: "split_mb",
            default: ParamValue::Integer(256),
            description: "start a new file after this many MB of messages (0: never)",
            check: Check::NonNegative,
            live: false,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_handling_signals("recorder", run())
}

/// One received message, encoded.
struct Sample {
    topic: usize,
    /// When DDS received it (the bag's log time), nanoseconds since the epoch.
    received: Option<u64>,
    publish_time: Option<u64>,
    data: Vec<u8>,
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

fn nanos(t: Option<ros2_client::ROSTime>) -> Option<u64> {
    t.and_then(|t| u64::try_from(t.to_nanos()).ok())
}

/// Forwards every message of `subscription` into `out`. With a `poll` period it wakes once per
/// period and takes all that arrived (a wake-up per message cost several times the writing at
/// the pipeline's rate); log times are DDS's receive times either way, so nothing is quantised.
async fn forward<M>(
    subscription: Subscription<M>,
    topic: usize,
    out: mpsc::UnboundedSender<Sample>,
    poll: Option<Duration>,
) where
    M: DeserializeOwned + Serialize + 'static,
{
    let sample = |(message, info): (M, ros2_client::MessageInfo)| Sample {
        topic,
        received: nanos(info.received_timestamp()),
        publish_time: nanos(info.source_timestamp()),
        data: topics::to_cdr(&message),
    };
    let Some(period) = poll else {
        let stream = subscription.async_stream();
        futures::pin_mut!(stream);
        while let Some(received) = stream.next().await {
            match received {
                Ok(m) => {
                    if out.send(sample(m)).is_err() {
                        break;
                    }
                }
                Err(e) => tracing::warn!(topic, error = %e, "unreadable message"),
            }
        }
        return;
    };
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    while !out.is_closed() {
        tick.tick().await;
        loop {
            match subscription.take() {
                Ok(Some(m)) => {
                    if out.send(sample(m)).is_err() {
                        return;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(topic, error = %e, "unreadable message");
                    break;
                }
            }
        }
    }
}

/// Subscribes to `full_name` (of the kind `topic`) with a task forwarding into `out`.
fn subscribe(
    started: &mut Started,
    index: usize,
    full_name: &str,
    topic: &PipelineTopic,
    out: mpsc::UnboundedSender<Sample>,
    poll: Option<Duration>,
) -> anyhow::Result<()> {
    let dds_topic = started.topic_of(topic.package, full_name, topic.type_name, &topic.qos)?;
    let node = &mut started.node;
    fmrl_node::with_pipeline_type!(topic.type_name, T => {
        let s = node.create_subscription::<T>(&dds_topic, None)?;
        tokio::spawn(forward(s, index, out, poll));
    }, other => anyhow::bail!("no recorder for type {other}"));
    Ok(())
}

/// The parameters, read once at start.
struct Settings {
    /// Full names of the topics to record.
    names: Vec<String>,
    /// The bag's directory.
    output: String,
    options: WriterOptions,
    /// Polling period of the subscriptions (`None`: woken by each sample).
    poll: Option<Duration>,
    flush_period: Duration,
}

impl Settings {
    /// Ranges are checked where the parameters are declared ([`params`]).
    fn read(started: &Started) -> anyhow::Result<Settings> {
        let mut names: Vec<String> = match started.store.get("topics") {
            Some(ParamValue::StringArray(t)) => t,
            _ => Vec::new(),
        };
        if names.is_empty() {
            let namespace = started.string("pipeline_namespace")?;
            names = topics::default_recorded(&namespace, started.count("pairs")? as usize);
        }
        let output = match (started.string("output")?, started.incarnation) {
            (o, _) if o.is_empty() => format!("bags/recording-{}", now_ns() / 1_000_000_000),
            (o, 0) => o,
            // Restarted by the launcher: the first bag keeps what was flushed before the kill,
            // and this incarnation records beside it.
            (o, n) => format!("{o}.{n}"),
        };
        let flush_ms = started.count("flush_interval_ms")?;
        let split_mb = started.count("split_mb")?;
        let options = WriterOptions {
            flush_interval: Duration::from_millis(flush_ms),
            split_bytes: split_mb
                .checked_mul(1 << 20)
                .context("parameter split_mb is too large")?,
            split_duration: match started.count("split_s")? {
                0 => None,
                s => Some(Duration::from_secs(s)),
            },
            ..WriterOptions::default()
        };
        let poll = match started.count("poll_interval_ms")? {
            0 => None,
            ms => Some(Duration::from_millis(ms)),
        };
        let flush_period = Duration::from_millis(flush_ms.max(1));
        Ok(Settings { names, output, options, poll, flush_period })
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("recorder", &params())?;
    let Settings { names, output, options, poll, flush_period } = Settings::read(&started)?;
    let game = game::training_game(&started)?;
    let mut bag = BagWriter::create(std::path::Path::new(&output), options)
        .with_context(|| format!("cannot create the bag {output}"))?;
    bag.add_metadata(GAME_RECORD, game_record(&game)).context("cannot name the game in the bag")?;
    let (tx, mut rx) = mpsc::unbounded_channel();
    for name in &names {
        let topic = topics::by_full_name(name).with_context(|| {
            format!("'{name}' is not a pipeline topic: its type is unknown to the recorder")
        })?;
        let schema = ros2msg_schema(&topic.ros_type())
            .with_context(|| format!("no definition of {}", topic.ros_type()))?;
        let index = bag.add_topic(TopicSpec {
            name: name.clone(),
            type_name: topic.ros_type(),
            schema,
            qos: topics::recorded_qos(&topic.qos),
        });
        subscribe(&mut started, index, name, topic, tx.clone(), poll)?;
    }
    drop(tx);
    started.spawn_spinner()?;
    tracing::info!(bag = %output, topics = names.len(), "recording");
    let mut flush = tokio::time::interval(flush_period);
    let shutdown = node::shutdown_signal();
    futures::pin_mut!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            _ = flush.tick() => bag.flush(now_ns()).context("cannot flush the bag")?,
            sample = rx.recv() => {
                let Some(s) = sample else { break };
                let received = s.received.unwrap_or_else(now_ns);
                bag.write(s.topic, received, s.publish_time.unwrap_or(received), &s.data).context("cannot write to the bag")?;
            }
        }
    }
    let counts: serde_json::Map<String, serde_json::Value> =
        bag.counts().map(|(t, n)| (t.name.clone(), n.into())).collect();
    let dir = bag.finish().context("cannot finish the bag")?;
    tracing::info!(bag = %dir.display(), "bag finished and indexed");
    println!("{}", serde_json::json!({ "bag": dir, "messages": counts }));
    Ok(())
}
