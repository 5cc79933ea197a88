//! player: republishes a recorded bag onto its topics with the recorded timing, scaled by
//! `rate`, from `start_offset` seconds in, optionally in a `loop`, for the `topics` chosen
//! (empty: all), and publishes the recorded time on `/clock` (rosgraph_msgs/Clock) for nodes
//! with `use_sim_time`. The `ros2 bag play` flags work too, before `--ros-args`:
//! `player BAG --rate 2 --loop --topics /fmrl/trajectories /fmrl/failures --start-offset 3`.
//! Each topic is published with the QoS its recording says was offered
//! (the pipeline's named profiles). Messages that do not decode as their type are skipped
//! with a log line. Prints a JSON summary when done.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use fmrl_core::bag::{read_bag, RecordedMessage};
use fmrl_node::node::{self, start, Check, Param, Started};
use fmrl_node::ros_args::ParamValue;
use fmrl_node::topics::{self, from_cdr, PipelineTopic};
use pong_msgs::view::{Clock, StdMessage, Time};
use ros2_client::Publisher;
use serde::{de::DeserializeOwned, Serialize};

fn params() -> Vec<Param> {
    vec![
        Param {
            name: "bag",
            default: ParamValue::String(String::new()),
            description: "bag directory or .mcap file to play",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "rate",
            default: ParamValue::Double(1.0),
            description: "playback speed (2.0: twice as fast)",
            check: Check::PositiveReal,
            live: false,
        },
        Param {
            name: "loop",
            default: ParamValue::Bool(false),
            description: "play again from the start when done",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "topics",
            default: ParamValue::StringArray(Vec::new()),
            description: "topics to play (empty: all)",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "start_offset",
            default: ParamValue::Double(0.0),
            description: "seconds into the bag to start at",
            check: Check::NonNegativeReal,
            live: false,
        },
        Param {
            name: "clock",
            default: ParamValue::Bool(true),
            description: "publish the recorded time on /clock",
            check: Check::Any,
            live: false,
        },
        Param {
            name: "wait_for_subscribers_s",
            default: ParamValue::Double(0.0),
            description: "before playing, wait up to this long for a subscriber on every topic",
            check: Check::NonNegativeReal,
            live: false,
        },
    ]
}

fn main() -> std::process::ExitCode {
    node::main_with("player", run())
}

/// A typed publisher that takes CDR bytes.
trait RawPublisher {
    /// Decodes and publishes; false if the bytes do not decode.
    fn publish_cdr(&self, bytes: &[u8]) -> Result<(), String>;
    /// Whether a subscriber has matched.
    fn matched(&self, node: &ros2_client::Node) -> bool;
}

struct Typed<M: Serialize> {
    publisher: Publisher<M>,
}

impl<M: Serialize + DeserializeOwned + std::fmt::Debug> RawPublisher for Typed<M> {
    fn publish_cdr(&self, bytes: &[u8]) -> Result<(), String> {
        let message: M = from_cdr(bytes).map_err(|e| e.to_string())?;
        self.publisher.publish(message).map_err(|e| e.to_string())
    }

    fn matched(&self, node: &ros2_client::Node) -> bool {
        self.publisher.get_subscription_count(node) > 0
    }
}

fn publisher_for(
    started: &mut Started,
    full_name: &str,
    topic: &PipelineTopic,
) -> anyhow::Result<Box<dyn RawPublisher>> {
    let dds_topic = started.topic_of(topic.package, full_name, topic.type_name, &topic.qos)?;
    let node = &mut started.node;
    let publisher: Box<dyn RawPublisher> = fmrl_node::with_pipeline_type!(topic.type_name, T => {
        Box::new(Typed::<T> { publisher: node.create_publisher(&dds_topic, None)? })
    }, other => anyhow::bail!("no player for type {other}"));
    Ok(publisher)
}

/// Applies `ros2 bag play`-style flags (`BAG`, `--rate R`, `--loop`, `--topics T...`,
/// `--start-offset S`, `--no-clock`) over the parameters.
fn apply_flags(started: &mut Started) -> anyhow::Result<()> {
    let args = std::mem::take(&mut started.own_args);
    let mut i = 0;
    let number = |flag: &str, v: Option<&String>| -> anyhow::Result<f64> {
        let v = v.with_context(|| format!("{flag} needs a value"))?;
        let x: f64 = v.parse().with_context(|| format!("{flag} takes a number, not '{v}'"))?;
        anyhow::ensure!(x.is_finite() && x >= 0.0, "{flag} must be a finite number >= 0, not {v}");
        Ok(x)
    };
    while i < args.len() {
        let a = args[i].as_str();
        match a {
            "--rate" | "-r" => {
                let r = number(a, args.get(i + 1))?;
                anyhow::ensure!(r > 0.0, "--rate must be > 0");
                started.store.preset("rate", ParamValue::Double(r));
                i += 2;
            }
            "--start-offset" => {
                let s = number(a, args.get(i + 1))?;
                started.store.preset("start_offset", ParamValue::Double(s));
                i += 2;
            }
            "--loop" | "-l" => {
                started.store.preset("loop", ParamValue::Bool(true));
                i += 1;
            }
            "--no-clock" => {
                started.store.preset("clock", ParamValue::Bool(false));
                i += 1;
            }
            "--topics" => {
                let topics: Vec<String> =
                    args[i + 1..].iter().take_while(|t| !t.starts_with("--")).cloned().collect();
                anyhow::ensure!(!topics.is_empty(), "--topics needs at least one topic");
                i += 1 + topics.len();
                started.store.preset("topics", ParamValue::StringArray(topics));
            }
            flag if flag.starts_with('-') => anyhow::bail!(
                "unknown option '{flag}' (use --rate, --loop, --topics, --start-offset, --no-clock)"
            ),
            bag => {
                started.store.preset("bag", ParamValue::String(bag.into()));
                i += 1;
            }
        }
    }
    Ok(())
}

/// The parameters, read once at start (after the command-line flags are applied).
struct Settings {
    bag: String,
    /// Topics to play (empty: all).
    topics: Vec<String>,
    rate: f64,
    clock: bool,
    wait_for_subscribers: Duration,
    start_offset: Duration,
    looping: bool,
}

impl Settings {
    /// Ranges are checked where the parameters are declared ([`params`]).
    fn read(started: &Started) -> anyhow::Result<Settings> {
        Ok(Settings {
            bag: started.string("bag")?,
            topics: match started.store.get("topics") {
                Some(ParamValue::StringArray(t)) => t,
                _ => Vec::new(),
            },
            rate: started.double("rate")?,
            clock: started.boolean("clock")?,
            wait_for_subscribers: started.seconds("wait_for_subscribers_s")?,
            start_offset: started.seconds("start_offset")?,
            looping: started.boolean("loop")?,
        })
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("player", &params())?;
    apply_flags(&mut started)?;
    let settings = Settings::read(&started)?;
    let bag_path = &settings.bag;
    anyhow::ensure!(!bag_path.is_empty(), "no bag given: player BAG or --ros-args -p bag:=BAG");
    let bag = read_bag(std::path::Path::new(&bag_path))
        .with_context(|| format!("cannot read {bag_path}"))?;
    for f in bag.files.iter().filter(|f| f.problem.is_some()) {
        tracing::warn!(file = %f.path.display(), messages = f.messages, "{}", f.problem.as_deref().unwrap_or(""));
    }
    let chosen = &settings.topics;
    let messages: Vec<&RecordedMessage> =
        bag.messages.iter().filter(|m| chosen.is_empty() || chosen.contains(&m.topic)).collect();
    anyhow::ensure!(
        !messages.is_empty(),
        "nothing to play: the bag holds no message on the chosen topics"
    );
    let mut publishers: BTreeMap<String, Box<dyn RawPublisher>> = BTreeMap::new();
    for m in &messages {
        if publishers.contains_key(&m.topic) {
            continue;
        }
        let Some(topic) = topics::by_full_name(&m.topic).filter(|t| t.ros_type() == m.type_name)
        else {
            tracing::warn!(topic = %m.topic, type_name = %m.type_name, "not a pipeline topic: not played");
            continue;
        };
        publishers.insert(m.topic.clone(), publisher_for(&mut started, &m.topic, topic)?);
    }
    let clock_topic =
        started.topic_of(Clock::PACKAGE, "/clock", Clock::NAME, &pong_msgs::qos::VIEW)?;
    let clock = started.node.create_publisher::<Clock>(&clock_topic, None)?;
    started.spawn_spinner()?;
    let (rate, publish_clock) = (settings.rate, settings.clock);
    let deadline = Instant::now() + settings.wait_for_subscribers;
    while Instant::now() < deadline && !publishers.values().all(|p| p.matched(&started.node)) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let first = messages.iter().map(|m| m.log_time).min().unwrap_or(0);
    let offset = settings.start_offset.as_nanos() as u64;
    let (mut played, mut skipped, mut rounds) = (0u64, 0u64, 0u64);
    loop {
        rounds += 1;
        let begun = Instant::now();
        for m in messages.iter().filter(|m| m.log_time >= first + offset) {
            let Some(publisher) = publishers.get(&m.topic) else { continue };
            let at = Duration::from_nanos(((m.log_time - first - offset) as f64 / rate) as u64);
            tokio::time::sleep_until((begun + at).into()).await;
            if publish_clock {
                let time = Time::from_since_epoch(Duration::from_nanos(m.log_time));
                let _ = clock.publish(Clock { clock: time });
            }
            match publisher.publish_cdr(&m.data) {
                Ok(()) => played += 1,
                Err(e) => {
                    skipped += 1;
                    tracing::warn!(topic = %m.topic, "message not played: {e}");
                }
            }
        }
        if !settings.looping {
            break;
        }
    }
    tracing::info!(played, skipped, rounds, "bag played");
    println!("{}", serde_json::json!({ "played": played, "skipped": skipped, "rounds": rounds }));
    // Let reliable writers deliver the last messages.
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(())
}
