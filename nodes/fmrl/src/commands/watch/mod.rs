//! `fmrl watch`: a terminal dashboard of a running pipeline. It joins the DDS domain as the
//! ROS node `/fmrl_watch` and only reads: the learner's `pipeline_status`, the trajectories
//! (misses over serves played), the certification results (progress and map), every pipeline
//! topic's traffic by topic and by producing node, the ROS graph (`ros_discovery_info`, with a
//! node alive while its participant is discovered) and the warnings on `/rosout`. Readers of
//! busy topics are best-effort, so a watch never holds up the pipeline; the status and
//! `/rosout` are read reliable and transient-local, so a late watch gets the current value.
//! It works the same against `fmrl launch` and against the player replaying a bag.
//!
//! `--json --duration S` watches for S seconds and prints the last [`model::Snapshot`]
//! instead of drawing the screen.

pub mod model;
mod ui;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use fmrl_core::certify::search::Status;
use fmrl_core::certify::ServeBox;
use fmrl_core::pong::PongConfig;
use fmrl_node::topics::{Scope, PIPELINE_TOPICS};
use futures::StreamExt;
use model::{Dashboard, LearnerStatus};
use pong_msgs::{CertificationResult, MessageId, PipelineStatus, TrajectoryBatch};
use ros2_client::entities_info::ParticipantEntitiesInfo;
use ros2_client::qos::{Durability, History, QosProfile, Reliability};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions};
use tokio::sync::mpsc;

/// Arguments of `fmrl watch`.
#[derive(Args)]
pub struct WatchArgs {
    /// The pipeline's namespace.
    #[arg(long, default_value = "/fmrl")]
    pub namespace: String,
    /// Simulator/actor pairs whose topics are watched.
    #[arg(long, default_value_t = 1)]
    pub pairs: usize,
    /// The DDS domain (0 to 232) [default: ROS_DOMAIN_ID, else 0].
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// The DDS Security enclave to join a secured pipeline with (as `--ros-args --enclave`;
    /// used when ROS_SECURITY_ENABLE=true; `fmrl security create-enclave KEYSTORE /fmrl_watch`
    /// makes a read-only one).
    #[arg(long, default_value = "/fmrl_watch")]
    pub enclave: String,
    /// Stop after this many seconds (0: until `q` or Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    pub duration: f64,
    /// Redraw period in milliseconds.
    #[arg(long, default_value_t = 500)]
    pub refresh_ms: u64,
    /// Print the last snapshot as one JSON object instead of drawing (needs --duration).
    #[arg(long)]
    pub json: bool,
}

/// What the readers report to the dashboard.
enum Event {
    /// `count` messages on `topic` from `producer`.
    Message {
        topic: String,
        producer: String,
        count: u64,
    },
    Status(LearnerStatus),
    Serves {
        serves: u64,
        misses: u64,
    },
    Log {
        level: u8,
        logger: String,
        message: String,
    },
    Certification {
        version: u64,
        task: u64,
        boxes: Vec<(ServeBox, Status)>,
    },
    Graph(ParticipantEntitiesInfo),
}

/// The first field of every pipeline message: enough to count it and its producer (CDR is
/// read field by field, so the rest of the sample is left unread).
#[derive(serde::Deserialize)]
struct Identified {
    id: MessageId,
}

/// Readers of busy topics: best-effort (they match reliable writers and never slow them).
const SAMPLING: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 256 });

/// Readers of the latest value and of `/rosout`: reliable and transient-local, as rcl reads
/// `/rosout`.
const LATEST_AND_LOGS: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::Reliable { when_full: ros2_client::qos::WhenFull::Fail })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1000 });

/// The full names of the watched pipeline topics with their kinds (the view aside: it has no
/// message id).
fn watched(
    namespace: &str,
    pairs: usize,
) -> Vec<(String, &'static fmrl_node::topics::PipelineTopic)> {
    let ns = namespace.trim_end_matches('/');
    let mut out = Vec::new();
    for t in PIPELINE_TOPICS.iter().filter(|t| t.name != fmrl_node::topics::VIEW.name) {
        match t.scope {
            Scope::Pipeline => out.push((format!("{ns}/{}", t.name), t)),
            Scope::Pair => {
                (0..pairs).for_each(|i| out.push((format!("{ns}/pair_{i}/{}", t.name), t)))
            }
        }
    }
    out
}

fn topic(
    node: &mut Node,
    full_name: &str,
    package: &str,
    type_name: &str,
    qos: &QosProfile,
) -> anyhow::Result<rustdds::Topic> {
    let name = Name::parse(full_name).map_err(|e| anyhow::anyhow!("topic {full_name}: {e}"))?;
    node.create_topic(&name, MessageTypeName::new(package, type_name), qos)
        .with_context(|| format!("cannot create the topic {full_name}"))
}

/// Reads `subscription` until it ends, sending what `events` makes of each sample.
fn forward<M: serde::de::DeserializeOwned + 'static>(
    subscription: ros2_client::Subscription<M>,
    tx: mpsc::UnboundedSender<Event>,
    events: impl Fn(M) -> Vec<Event> + 'static,
) {
    tokio::task::spawn_local(async move {
        let stream = subscription.async_stream();
        futures::pin_mut!(stream);
        while let Some(next) = stream.next().await {
            // An unreadable sample is some other program's: the watch only counts what it reads.
            let Ok((m, _)) = next else { continue };
            for e in events(m) {
                if tx.send(e).is_err() {
                    return;
                }
            }
        }
    });
}

/// Creates the readers; each sends its events on `tx`.
fn subscribe(
    node: &mut Node,
    args: &WatchArgs,
    tx: &mpsc::UnboundedSender<Event>,
) -> anyhow::Result<()> {
    use fmrl_node::topics::{CERTIFICATION_RESULTS, PIPELINE_STATUS, TRAJECTORIES};
    for (name, t) in watched(&args.namespace, args.pairs) {
        let (tx, counted) = (tx.clone(), name.clone());
        let message = move |producer: &str, count: u64| Event::Message {
            topic: counted.clone(),
            producer: producer.to_string(),
            count,
        };
        if t.name == PIPELINE_STATUS.name {
            let dds = topic(node, &name, t.package, t.type_name, &LATEST_AND_LOGS)?;
            let s = node.create_subscription::<PipelineStatus>(&dds, None)?;
            forward(s, tx, move |m| {
                vec![
                    message(&m.id.producer, 1),
                    Event::Status(LearnerStatus {
                        phase: m.phase,
                        policy_version: m.policy_version,
                        iteration: m.iteration,
                        labels: m.labels,
                        env_steps: m.env_steps,
                        validation_miss_rate: m.validation_miss_rate,
                        detail: m.detail,
                    }),
                ]
            });
        } else if t.name == TRAJECTORIES.name {
            let dds = topic(node, &name, t.package, t.type_name, &SAMPLING)?;
            let s = node.create_subscription::<TrajectoryBatch>(&dds, None)?;
            forward(s, tx, move |m| {
                let serves = m.trajectories.len() as u64;
                let misses = m
                    .trajectories
                    .iter()
                    .filter(|t| t.outcome == pong_msgs::Trajectory::MISSED)
                    .count();
                vec![
                    message(&m.id.producer, serves),
                    Event::Serves { serves, misses: misses as u64 },
                ]
            });
        } else if t.name == CERTIFICATION_RESULTS.name {
            let dds = topic(node, &name, t.package, t.type_name, &SAMPLING)?;
            let s = node.create_subscription::<CertificationResult>(&dds, None)?;
            forward(s, tx, move |m| {
                let mut events = vec![message(&m.id.producer, 1)];
                if let Ok((result, _)) = fmrl_node::certification::task_result(&m) {
                    let boxes = result.leaves.iter().map(|l| (l.serves, l.status)).collect();
                    events.push(Event::Certification {
                        version: result.version,
                        task: result.id,
                        boxes,
                    });
                }
                events
            });
        } else {
            let dds = topic(node, &name, t.package, t.type_name, &SAMPLING)?;
            let s = node.create_subscription::<Identified>(&dds, None)?;
            forward(s, tx, move |m| vec![message(&m.id.producer, 1)]);
        }
    }
    let rosout = topic(node, "/rosout", "rcl_interfaces", "Log", &LATEST_AND_LOGS)?;
    let s = node.create_subscription::<ros2_client::log::Log>(&rosout, None)?;
    forward(s, tx.clone(), |m| vec![Event::Log { level: m.level, logger: m.name, message: m.msg }]);
    Ok(())
}

/// Reads `ros_discovery_info` (which participant holds which ROS nodes) with a reader of its
/// own: ros2-client's graph events pass through a small channel that drops some.
fn subscribe_graph(context: &Context, tx: &mpsc::UnboundedSender<Event>) -> anyhow::Result<()> {
    use ros2_client::builtin_topics::ros_discovery;
    let participant = context.domain_participant();
    let qos = rustdds::QosPolicyBuilder::new()
        .durability(rustdds::policy::Durability::TransientLocal)
        .reliable(rustdds::Duration::ZERO)
        .history(rustdds::policy::History::KeepLast { depth: 100 })
        .build();
    let topic = participant
        .create_topic(
            ros_discovery::TOPIC_NAME.to_string(),
            ros_discovery::TYPE_NAME.to_string(),
            &qos,
            rustdds::TopicKind::NoKey,
        )
        .context("cannot create the ros_discovery_info topic")?;
    let subscriber = participant.create_subscriber(&qos).context("cannot create a subscriber")?;
    let reader = subscriber
        .create_simple_datareader_no_key::<ParticipantEntitiesInfo, rustdds::CDRDeserializerAdapter<ParticipantEntitiesInfo>>(&topic, None)
        .context("cannot read ros_discovery_info")?;
    let tx = tx.clone();
    tokio::task::spawn_local(async move {
        let stream = reader.as_async_stream();
        futures::pin_mut!(stream);
        while let Some(next) = stream.next().await {
            if let Ok(info) = next {
                if tx.send(Event::Graph(info.into_value())).is_err() {
                    return;
                }
            }
        }
    });
    Ok(())
}

/// The nodes of the graph: each participant's latest node list, alive while some writer of
/// the participant is still discovered (RustDDS forgets a participant's endpoints when its
/// lease ends).
fn graph(participants: &BTreeMap<Vec<u8>, Vec<String>>, context: &Context) -> Vec<(String, bool)> {
    let writers = context.domain_participant().discovered_writers();
    let alive: std::collections::BTreeSet<Vec<u8>> = writers
        .iter()
        .map(|w| w.writer_proxy.remote_writer_guid.prefix.as_ref().to_vec())
        .collect();
    participants
        .iter()
        .flat_map(|(prefix, nodes)| nodes.iter().map(|n| (n.clone(), alive.contains(prefix))))
        .collect()
}

fn apply(
    dashboard: &mut Dashboard,
    participants: &mut BTreeMap<Vec<u8>, Vec<String>>,
    event: Event,
    own: &str,
) {
    let now = Instant::now();
    match event {
        Event::Message { topic, producer, count } => {
            dashboard.on_message(&topic, &producer, count, now)
        }
        Event::Status(s) => dashboard.on_status(s),
        Event::Serves { serves, misses } => dashboard.on_serves(serves, misses),
        Event::Log { level, logger, message } => dashboard.on_log(level, &logger, &message),
        Event::Certification { version, task, boxes } => {
            dashboard.on_certification(version, task, &boxes)
        }
        Event::Graph(info) => {
            let guid = rustdds::GUID::from(info.gid());
            let nodes: Vec<String> = info
                .nodes()
                .iter()
                .map(|n| n.fully_qualified_name())
                .filter(|n| n != own)
                .collect();
            participants.insert(guid.prefix.as_ref().to_vec(), nodes);
        }
    }
}

/// Runs `fmrl watch`.
pub fn run(args: WatchArgs, output: &crate::logging::Output) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.json || args.duration > 0.0,
        "--json prints the snapshot after --duration seconds: give --duration"
    );
    anyhow::ensure!(
        args.duration.is_finite() && args.duration >= 0.0,
        "--duration {} is not a number of seconds >= 0",
        args.duration
    );
    anyhow::ensure!(args.refresh_ms > 0, "--refresh-ms must be at least 1");
    anyhow::ensure!(
        args.namespace.starts_with('/'),
        "--namespace '{}' must be absolute (e.g. /fmrl)",
        args.namespace
    );
    let domain = super::ros_domain(args.domain_id)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the runtime")?;
    let enclave = fmrl_node::security::enclave_from_env(Some(&args.enclave))?;
    let participant = fmrl_node::security::participant(
        domain,
        fmrl_node::node::localhost_only(),
        enclave.as_ref(),
    )
    .context("cannot join the DDS domain")?;
    let context =
        Context::from_domain_participant(participant).context("cannot join the DDS domain")?;
    let local = tokio::task::LocalSet::new();
    let result = local.block_on(&runtime, watch(args, context.clone(), domain, output));
    // The readers' tasks go before the participant, which must outlive its endpoints.
    drop(local);
    drop(context);
    result
}

async fn watch(
    args: WatchArgs,
    context: Context,
    domain: u16,
    output: &crate::logging::Output,
) -> anyhow::Result<()> {
    let name = NodeName::new("/", "fmrl_watch").map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut node = context
        .new_node(name, NodeOptions::new().enable_rosout(false))
        .context("cannot create the fmrl_watch node")?;
    let own = node.fully_qualified_name();
    let (tx, mut rx) = mpsc::unbounded_channel();
    subscribe(&mut node, &args, &tx)?;
    subscribe_graph(&context, &tx)?;
    drop(tx);
    let spinner = node.spinner().context("cannot start the ROS spinner")?;
    tokio::task::spawn_local(async move {
        let _ = spinner.spin().await;
    });
    let started = Instant::now();
    let mut dashboard = Dashboard::new(&PongConfig::default(), started);
    let mut participants = BTreeMap::new();
    let until = (args.duration > 0.0).then(|| started + Duration::from_secs_f64(args.duration));
    let mut screen = match args.json {
        true => None,
        false => Some(ui::Screen::open(output, domain, &args.namespace)?),
    };
    let mut tick = tokio::time::interval(Duration::from_millis(args.refresh_ms));
    loop {
        tokio::select! {
            event = rx.recv() => match event {
                Some(e) => apply(&mut dashboard, &mut participants, e, &own),
                None => break,
            },
            _ = tick.tick() => {
                dashboard.on_graph(graph(&participants, &context));
                if let Some(s) = screen.as_mut() {
                    if !s.draw(&mut dashboard)? {
                        break;
                    }
                }
                if until.is_some_and(|u| Instant::now() >= u) {
                    break;
                }
            }
        }
    }
    drop(screen);
    if args.json {
        dashboard.on_graph(graph(&participants, &context));
        super::print_json(&dashboard.snapshot(Instant::now()))?;
    }
    Ok(())
}
