//! Starting a node the way ROS 2 users expect: `--ros-args` for name, namespace, parameters,
//! remaps and log level; `ROS_DOMAIN_ID` for the domain; declared parameters with defaults and
//! types, reachable through the parameter services; logs through `tracing` (with the `log`
//! output of ros2-client and RustDDS bridged) and on /rosout.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use pong_msgs::view::{Clock, StdMessage};

use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue, QosProfile,
};

use crate::parameters::{ParamStore, ParameterServices, USE_SIM_TIME};
use crate::ros_args::{self, ParamValue, RosArgs, RosArgsError};
use crate::topics::PipelineTopic;

/// Why a node could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// Bad `--ros-args`.
    #[error(transparent)]
    RosArgs(#[from] RosArgsError),
    /// `ROS_DOMAIN_ID` is not a domain id.
    #[error("ROS_DOMAIN_ID '{0}' is not a number from 0 to 232")]
    DomainId(String),
    /// A parameter override has the wrong type or an invalid value.
    #[error("parameter '{name}': {reason}")]
    Parameter {
        /// The parameter.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A name is not a valid ROS name.
    #[error("invalid ROS name '{name}' (ROS names are letters, digits and underscores, not starting with a digit, joined by '/')")]
    Name {
        /// The name.
        name: String,
        /// What ros2-client found wrong with it.
        #[source]
        source: ros2_client::names::NameError,
    },
    /// DDS could not be set up: another process may hold the resources, or the network is
    /// down.
    #[error("cannot {what}")]
    Dds {
        /// What could not be done.
        what: &'static str,
        /// RustDDS's or ros2-client's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The node read a parameter it does not declare (a bug in the node, caught at start).
    #[error("parameter '{0}' is read but not declared")]
    Undeclared(String),
    /// The node opened a pipeline topic its endpoints do not list (a bug in the node, caught
    /// at start).
    #[error("node {node} does not declare that it may {direction} '{topic}' (fmrl_node::topics::ENDPOINTS)")]
    UndeclaredTopic {
        /// The node's default name.
        node: String,
        /// `publish` or `subscribe`.
        direction: &'static str,
        /// The topic.
        topic: &'static str,
    },
    /// The node offered a service that is not its own (a bug in the node, caught at start).
    #[error("node {node} does not offer the service '~/{service}' (fmrl_node::topics::SERVICES)")]
    UndeclaredService {
        /// The node's default name.
        node: String,
        /// The service.
        service: &'static str,
    },
    /// DDS Security is on but its files are missing or wrong.
    #[error("DDS Security: {0}")]
    Security(#[from] crate::security::SecurityError),
    /// `FMRL_INCARNATION` is not a count.
    #[error("FMRL_INCARNATION '{0}' is not a count (the launcher sets it to a node's restarts)")]
    Incarnation(String),
    /// `FMRL_SETUP_LIMIT_S` is not a duration.
    #[error("{0}")]
    SetupLimit(String),
}

/// A declared parameter: name, default, description and the values it accepts.
#[derive(Clone, Debug)]
pub struct Param {
    /// Parameter name.
    pub name: &'static str,
    /// Default value (its type is the parameter's type).
    pub default: ParamValue,
    /// What it does.
    pub description: &'static str,
    /// Values accepted beyond the type.
    pub check: Check,
    /// Whether the node reads it again after each change (it takes effect while the node
    /// runs); a parameter read once at start refuses changes ([`crate::parameters`]).
    pub live: bool,
}

/// The JSON description of `params` as the command line `ros` sets them
/// ([`DESCRIBE_PARAMETERS`]).
pub fn describe(node: &str, params: &[Param], ros: &RosArgs) -> serde_json::Value {
    let described: Vec<serde_json::Value> = params
        .iter()
        .map(|p| {
            let value = ros.params.get(p.name);
            serde_json::json!({
                "name": p.name,
                "type": p.default.type_name(),
                "default": p.default.to_string(),
                "value": value.unwrap_or(&p.default).to_string(),
                "description": p.description,
                "accepts": p.check.to_string(),
                "live": p.live,
            })
        })
        .collect();
    let undeclared: Vec<&str> = ros
        .params
        .keys()
        .map(String::as_str)
        .filter(|n| !params.iter().any(|p| p.name == *n))
        .collect();
    let set: Vec<&String> = ros.params.keys().collect();
    serde_json::json!({
        "node": node,
        "parameters": described,
        "set": set,
        "undeclared": undeclared,
    })
}

/// The values a parameter accepts (its type is always checked).
#[derive(Clone, Copy, Debug)]
pub enum Check {
    /// Any value of the type.
    Any,
    /// An integer >= 0.
    NonNegative,
    /// An integer >= 1.
    Positive,
    /// A finite double > 0.
    PositiveReal,
    /// A finite double >= 0.
    NonNegativeReal,
    /// One of these strings.
    OneOf(&'static [&'static str]),
}

impl std::fmt::Display for Check {
    /// The accepted values, as the parameter table shows them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Check::Any => write!(f, "any"),
            Check::NonNegative | Check::NonNegativeReal => write!(f, ">= 0"),
            Check::Positive => write!(f, ">= 1"),
            Check::PositiveReal => write!(f, "> 0"),
            Check::OneOf(options) => write!(f, "{}", options.join(", ")),
        }
    }
}

impl Check {
    /// Why `value` is not accepted, if it is not.
    pub fn refuse(&self, value: &ParamValue) -> Option<String> {
        match (self, value) {
            (Check::Any, _) => None,
            (Check::NonNegative, ParamValue::Integer(i)) if *i >= 0 => None,
            (Check::NonNegative, v) => Some(format!("must be an integer >= 0, got {v:?}")),
            (Check::Positive, ParamValue::Integer(i)) if *i >= 1 => None,
            (Check::Positive, v) => Some(format!("must be an integer >= 1, got {v:?}")),
            (Check::PositiveReal, ParamValue::Double(d)) if d.is_finite() && *d > 0.0 => None,
            (Check::PositiveReal, v) => Some(format!("must be a finite number > 0, got {v:?}")),
            (Check::NonNegativeReal, ParamValue::Double(d)) if d.is_finite() && *d >= 0.0 => None,
            (Check::NonNegativeReal, v) => Some(format!("must be a finite number >= 0, got {v:?}")),
            (Check::OneOf(options), ParamValue::String(s)) if options.contains(&s.as_str()) => None,
            (Check::OneOf(options), v) => Some(format!("must be one of {options:?}, got {v:?}")),
        }
    }
}

/// Whether `value` may become the value of `param`: the coerced value, or why not.
pub fn accept(param: &Param, value: ParamValue) -> Result<ParamValue, String> {
    let coerced = coerce(&param.default, value.clone()).ok_or_else(|| {
        format!("wrong type: expected a value like {:?}, got {value:?}", param.default)
    })?;
    match param.check.refuse(&coerced) {
        Some(reason) => Err(reason),
        None => Ok(coerced),
    }
}

pub(crate) fn from_ros(v: &ParameterValue) -> Option<ParamValue> {
    Some(match v {
        ParameterValue::Boolean(b) => ParamValue::Bool(*b),
        ParameterValue::Integer(i) => ParamValue::Integer(*i),
        ParameterValue::Double(d) => ParamValue::Double(*d),
        ParameterValue::String(s) => ParamValue::String(s.clone()),
        ParameterValue::BooleanArray(a) => ParamValue::BoolArray(a.clone()),
        ParameterValue::IntegerArray(a) => ParamValue::IntegerArray(a.clone()),
        ParameterValue::DoubleArray(a) => ParamValue::DoubleArray(a.clone()),
        ParameterValue::StringArray(a) => ParamValue::StringArray(a.clone()),
        _ => return None,
    })
}

/// A node's clock as the stamps of its `/rosout` records and parameter events read it.
pub type NodeClock = Arc<dyn Fn() -> ros2_client::builtin_interfaces::Time + Send + Sync>;

/// The time on `/clock`, read by a task of the node (0 until the first sample).
struct SimClock {
    reader: Arc<ros2_client::Subscription<Clock>>,
    latest: Arc<std::sync::Mutex<pong_msgs::view::Time>>,
}

impl SimClock {
    /// The clock as stamps read it.
    fn stamps(&self) -> NodeClock {
        let latest = self.latest.clone();
        Arc::new(move || {
            let t = *latest.lock().unwrap_or_else(|e| e.into_inner());
            ros2_client::builtin_interfaces::Time::new(t.sec, t.nanosec)
        })
    }
}

/// A started node with its resolved settings.
pub struct Started {
    /// The ros2-client node.
    pub node: Node,
    /// Parameter values: defaults, then files and `-p` overrides, then changes while running.
    pub store: Arc<ParamStore>,
    /// The parameter services, until [`Started::spawn_spinner`] runs them.
    services: Option<ParameterServices>,
    /// Under `use_sim_time`, the latest time on `/clock`.
    clock: Option<SimClock>,
    /// The parsed `--ros-args`.
    pub ros_args: RosArgs,
    /// The program's own arguments (those outside `--ros-args`).
    pub own_args: Vec<String>,
    /// The DDS domain.
    pub domain_id: u16,
    /// How many times this node was restarted before (`FMRL_INCARNATION`, 0 when unset).
    pub incarnation: u32,
    /// The node's default name (its binary), which names its endpoints.
    pub default_name: String,
    /// The node's ROS context (its DDS participant), kept for [`Started::spawn_spinner`].
    context: Context,
    /// Set once the node's endpoints and spinner exist ([`SetupWatchdog`]).
    set_up: Arc<AtomicBool>,
}

/// Longest a node may take from creating its DDS participant to running its spinner, unless
/// `FMRL_SETUP_LIMIT_S` (seconds) says otherwise.
pub const SETUP_LIMIT: Duration = Duration::from_secs(60);

/// Exit status of a node whose DDS setup stalled.
pub const EXIT_SETUP_STALLED: i32 = 75;

/// Ends the process if its DDS setup has not finished within [`SETUP_LIMIT`]. RustDDS 0.15.1
/// can deadlock while endpoints are created: its discovery thread holds the discovery database
/// while it waits for room in a full channel that only the participant's event loop drains,
/// and that loop waits for the database (fixed upstream in RustDDS pull request 440, not yet
/// released). A node stuck there has done no work yet, so it exits and the launcher starts
/// it again, rather than hang the pipeline.
struct SetupWatchdog;

impl SetupWatchdog {
    fn arm(node: &str) -> Result<Arc<AtomicBool>, StartError> {
        let limit = match std::env::var("FMRL_SETUP_LIMIT_S") {
            Err(_) => SETUP_LIMIT,
            Ok(v) => {
                v.parse::<f64>().ok().and_then(|s| Duration::try_from_secs_f64(s).ok()).ok_or_else(
                    || {
                        StartError::SetupLimit(format!(
                            "FMRL_SETUP_LIMIT_S '{v}' is not a number of seconds >= 0"
                        ))
                    },
                )?
            }
        };
        let done = Arc::new(AtomicBool::new(false));
        let flag = done.clone();
        let node = node.to_string();
        let spawned = std::thread::Builder::new().name("setup watchdog".into()).spawn(move || {
            let deadline = Instant::now() + limit;
            while Instant::now() < deadline {
                if flag.load(Ordering::Acquire) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            if !flag.load(Ordering::Acquire) {
                tracing::error!(%node, ?limit, "DDS setup stalled (a RustDDS deadlock between discovery and endpoint creation): exiting so that the node is started again");
                std::process::exit(EXIT_SETUP_STALLED);
            }
        });
        if let Err(e) = spawned {
            tracing::warn!(error = %e, "no setup watchdog");
        }
        Ok(done)
    }
}

/// How often [`wait_for_subscription`] looks at the matched readers again.
const MATCH_RECHECK: Duration = Duration::from_millis(200);

/// Waits until `publisher` has a matched subscription (the node's spinner must run).
/// ros2-client's own wait can miss the match for good: it is woken through a channel of 8
/// graph events that drops the rest and looks again only on a subscription event, so when a
/// burst of other endpoints' events fills the channel first (every fmrl node has about twenty
/// endpoints, all matched at start), the one it needs is dropped. The spinner records every
/// match in the node's map whatever the channel drops, and each new wait looks at that map
/// first: so the wait is started again every [`MATCH_RECHECK`].
pub async fn wait_for_subscription<M: serde::Serialize>(
    publisher: &ros2_client::Publisher<M>,
    node: &Node,
) {
    while tokio::time::timeout(MATCH_RECHECK, publisher.wait_for_subscription(node)).await.is_err()
    {
    }
}

/// Seconds since the Unix epoch (0 if the clock is before it), for timestamps in summaries.
pub fn unix_seconds() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The environment variable through which the launcher tells a restarted node how many times it
/// was restarted.
pub const INCARNATION_ENV: &str = "FMRL_INCARNATION";

/// The incarnation from [`INCARNATION_ENV`] (0 when unset).
pub fn incarnation() -> Result<u32, StartError> {
    match std::env::var(INCARNATION_ENV) {
        Err(_) => Ok(0),
        Ok(text) if text.trim().is_empty() => Ok(0),
        Ok(text) => text.trim().parse().map_err(|_| StartError::Incarnation(text)),
    }
}

/// The producer name a node puts in its message ids: its fully qualified name, followed by
/// `#<n>` in its n-th restart. A restarted node numbers its messages from 0 again; as a new
/// producer, they are not taken for duplicates of the earlier ones.
pub fn producer_name(fully_qualified_name: &str, incarnation: u32) -> String {
    match incarnation {
        0 => fully_qualified_name.to_string(),
        n => format!("{fully_qualified_name}#{n}"),
    }
}

/// The domain from `ROS_DOMAIN_ID` (0 when unset, as in ROS 2).
pub fn domain_id() -> Result<u16, StartError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(text) if text.trim().is_empty() => Ok(0),
        Ok(text) => match text.trim().parse::<u16>() {
            Ok(id) if id <= 232 => Ok(id),
            _ => Err(StartError::DomainId(text)),
        },
    }
}

/// Whether discovery is limited to this host, as ROS 2 spells it: `ROS_AUTOMATIC_DISCOVERY_RANGE`
/// `LOCALHOST` (Iron and later) or the older `ROS_LOCALHOST_ONLY=1`.
pub fn localhost_only() -> bool {
    let range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default();
    let old = std::env::var("ROS_LOCALHOST_ONLY").unwrap_or_default();
    range.trim().eq_ignore_ascii_case("localhost") || old.trim() == "1"
}

pub(crate) fn to_ros(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Integer(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::String(s) => ParameterValue::String(s.clone()),
        ParamValue::BoolArray(a) => ParameterValue::BooleanArray(a.clone()),
        ParamValue::IntegerArray(a) => ParameterValue::IntegerArray(a.clone()),
        ParamValue::DoubleArray(a) => ParameterValue::DoubleArray(a.clone()),
        ParamValue::StringArray(a) => ParameterValue::StringArray(a.clone()),
    }
}

/// Whether `value` may be stored in a parameter whose default is `default` (integers are
/// accepted for doubles, as rcl does).
fn coerce(default: &ParamValue, value: ParamValue) -> Option<ParamValue> {
    match (default, value) {
        (ParamValue::Double(_), ParamValue::Integer(i)) => Some(ParamValue::Double(i as f64)),
        (d, v) if std::mem::discriminant(d) == std::mem::discriminant(&v) => Some(v),
        _ => None,
    }
}

/// The log filter by the one rule of every fmrl program: an explicit `--log-level` wins over
/// `RUST_LOG` (the command line is the more specific), which wins over `info`. An empty
/// `RUST_LOG` counts as unset.
pub fn log_filter(flag: Option<&str>, rust_log: Option<&str>) -> String {
    flag.or(rust_log.filter(|v| !v.trim().is_empty())).unwrap_or("info").to_string()
}

/// This process's `/rosout` layer, connected to the node once it exists.
static ROSOUT: std::sync::OnceLock<crate::rosout::RosoutLayer> = std::sync::OnceLock::new();

/// Starts logging (to stderr unless `--disable-stdout-logs`, and to `/rosout` once the node
/// exists unless `--disable-rosout-logs`; level by [`log_filter`], libraries' by
/// `--log-level crate:=level`) with the
/// `log` records of ros2-client and RustDDS bridged into `tracing`.
pub fn init_logging(ros: &RosArgs) {
    use tracing_subscriber::layer::SubscriberExt;
    let level = log_filter(ros.log_level.as_deref(), std::env::var("RUST_LOG").ok().as_deref());
    // RustDDS is chatty at info; its warnings still show unless a --log-level says otherwise.
    let mut filter = format!("{level},rustdds=warn,ros2_client=warn");
    for (logger, level) in &ros.logger_levels {
        filter.push_str(&format!(",{logger}={level}"));
    }
    let filter = tracing_subscriber::EnvFilter::try_new(&filter).unwrap_or_else(|e| {
        eprintln!("warning: log filter '{filter}' is invalid ({e}); logging at info");
        "info".into()
    });
    let stderr = (!ros.disable_stdout_logs)
        .then(|| tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(false));
    let rosout = (!ros.disable_rosout_logs).then(|| ROSOUT.get_or_init(Default::default).clone());
    let _ = tracing_log::LogTracer::init();
    let subscriber = tracing_subscriber::registry().with(filter).with(stderr).with(rosout);
    let _ = tracing::subscriber::set_global_default(subscriber);
}

pub(crate) fn dds(
    what: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> StartError {
    StartError::Dds { what, source: Box::new(e) }
}

/// The flag (before `--ros-args`) that makes a node print its declared parameters as JSON
/// and exit, without joining DDS: name, type, default, the value the rest of the command line
/// gives it, description and accepted values; the names `-p` and parameters files set, and
/// those of them it does not declare. `fmrl interfaces --parameters` builds the parameter table from it.
pub const DESCRIBE_PARAMETERS: &str = "--describe-parameters";

/// Parses the command line, starts logging and DDS, and creates the node `default_name`
/// (namespace `/` unless remapped) with `params` declared.
pub fn start(default_name: &str, params: &[Param]) -> Result<Started, StartError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (own_args, ros) = ros_args::split(&args, default_name)?;
    if own_args.iter().any(|a| a == DESCRIBE_PARAMETERS) {
        println!("{}", describe(default_name, params, &ros));
        std::process::exit(0);
    }
    init_logging(&ros);
    let mut values = BTreeMap::new();
    for p in params {
        values.insert(p.name.to_string(), p.default.clone());
    }
    let builtin = crate::parameters::use_sim_time();
    for (name, value) in &ros.params {
        let Some(p) = params.iter().chain([&builtin]).find(|p| p.name == name) else {
            tracing::warn!(parameter = %name, "ignoring a parameter this node does not declare");
            continue;
        };
        let accepted = accept(p, value.clone())
            .map_err(|reason| StartError::Parameter { name: name.clone(), reason })?;
        values.insert(name.clone(), accepted);
    }
    let domain_id = domain_id()?;
    let incarnation = incarnation()?;
    let set_up = SetupWatchdog::arm(default_name)?;
    let enclave = crate::security::enclave_from_env(ros.enclave.as_deref())?;
    let participant = crate::security::participant(domain_id, localhost_only(), enclave.as_ref())
        .map_err(|e| dds("create the DDS participant", e))?;
    if let Some(e) = &enclave {
        tracing::info!(enclave = %e.enclave, dir = %e.dir.display(), "DDS Security on");
    }
    let context = Context::from_domain_participant(participant)
        .map_err(|e| dds("start the ROS context", e))?;
    let namespace = ros.namespace.clone().unwrap_or_else(|| "/".into());
    let name = ros.node_name.clone().unwrap_or_else(|| default_name.to_string());
    let node_name = NodeName::new(&namespace, &name).map_err(|source| StartError::Name {
        name: format!("{}/{name}", namespace.trim_end_matches('/')),
        source,
    })?;
    for p in params {
        if let Some(reason) = p.check.refuse(&values[p.name]) {
            return Err(StartError::Parameter { name: p.name.into(), reason });
        }
    }
    // fmrl answers the parameter services from its own store (crate::parameters).
    let options =
        NodeOptions::new().enable_rosout(!ros.disable_rosout_logs).start_parameter_services(false);
    let mut node = context.new_node(node_name, options).map_err(|e| dds("create the node", e))?;
    if let Some(rosout) = ROSOUT.get() {
        rosout.attach(&node);
    }
    // ros2-client 0.12's own sim time reads /clock as builtin_interfaces/Time, a type no ROS 2
    // clock publishes: the node reads rosgraph_msgs/Clock itself.
    let clock = if values.get(USE_SIM_TIME) == Some(&ParamValue::Bool(true)) {
        let name = ros2_client::Name::new("/", "clock").map_err(|e| StartError::Parameter {
            name: USE_SIM_TIME.into(),
            reason: e.to_string(),
        })?;
        let kind = MessageTypeName::new(Clock::PACKAGE, Clock::NAME);
        let topic = node
            .create_topic(&name, kind, &pong_msgs::qos::CLOCK)
            .map_err(|e| dds("create the /clock topic", e))?;
        let reader = node
            .create_subscription::<Clock>(&topic, None)
            .map_err(|e| dds("subscribe to /clock", e))?;
        let clock = SimClock { reader: Arc::new(reader), latest: Arc::default() };
        if let Some(rosout) = ROSOUT.get() {
            rosout.follow_clock(clock.stamps());
        }
        Some(clock)
    } else {
        None
    };
    let store = Arc::new(ParamStore::new(params, values));
    let services =
        ParameterServices::new(&mut node, store.clone(), &context.get_parameter_events_topic())
            .map_err(|e| dds("create the parameter services", e))?;
    tracing::info!(node = %node.fully_qualified_name(), domain_id, incarnation, "node started");
    Ok(Started {
        node,
        store,
        services: Some(services),
        clock,
        ros_args: ros,
        own_args,
        domain_id,
        incarnation,
        default_name: default_name.to_string(),
        context,
        set_up,
    })
}

impl Started {
    /// Runs the node's ros2-client spinner (parameter services, graph, `/clock`) as a task.
    /// ros2-client's `Spinner` drops its context before its parameter services, so when it held
    /// the last one, the DDS event loop stopped first and each of the 13 service endpoints
    /// logged an error at every exit. The task keeps a context of its own, dropped after the
    /// spinner.
    pub fn spawn_spinner(&mut self) -> Result<(), StartError> {
        let spinner = self.node.spinner().map_err(|e| dds("start the ROS spinner", e))?;
        if let Some(mut services) = self.services.take() {
            if let Some(clock) = &self.clock {
                services = services.with_clock(clock.stamps());
            }
            tokio::spawn(services.serve());
        }
        if let Some(clock) = &self.clock {
            let (reader, latest) = (clock.reader.clone(), clock.latest.clone());
            tokio::spawn(async move {
                use futures::StreamExt;
                let stream = reader.async_stream();
                futures::pin_mut!(stream);
                while let Some(next) = stream.next().await {
                    match next {
                        Ok((m, _)) => *latest.lock().unwrap_or_else(|e| e.into_inner()) = m.clock,
                        Err(e) => tracing::warn!(error = %e, "unreadable /clock sample"),
                    }
                }
            });
        }
        self.set_up.store(true, Ordering::Release);
        let context = self.context.clone();
        tokio::spawn(async move {
            let _outlives_the_spinner = context;
            if let Err(e) = spinner.spin().await {
                tracing::warn!(error = %e, "the ROS spinner stopped");
            }
        });
        Ok(())
    }

    /// The node's clock: the time on `/clock` when started with `use_sim_time:=true` (the
    /// player publishes it), else the system clock.
    pub fn now(&self) -> pong_msgs::view::Time {
        match &self.clock {
            Some(c) => *c.latest.lock().unwrap_or_else(|e| e.into_inner()),
            None => pong_msgs::view::Time::now(),
        }
    }

    /// The producer name for this node's message ids (see [`producer_name`]).
    pub fn producer(&self) -> String {
        producer_name(&self.node.fully_qualified_name(), self.incarnation)
    }

    /// One of the pipeline's topics ([`crate::topics`]), relative to the node's namespace,
    /// after `-r` remaps.
    /// Pipeline nodes open theirs with [`Self::publisher`] and [`Self::subscription`], which
    /// hold them to their endpoints; this is for tools outside the pipeline (a test peer).
    pub fn topic(&mut self, topic: &PipelineTopic) -> Result<rustdds::Topic, StartError> {
        self.topic_of(topic.package, topic.name, topic.type_name, &topic.qos)
    }

    /// A publisher on one of the pipeline's topics, with its QoS, if this node declares it
    /// ([`crate::topics::ENDPOINTS`]).
    pub fn publisher<M: serde::Serialize>(
        &mut self,
        topic: &PipelineTopic,
    ) -> Result<ros2_client::Publisher<M>, StartError> {
        self.declared(topic, "publish", |e| e.publishes)?;
        let t = self.topic(topic)?;
        self.node.create_publisher(&t, None).map_err(|e| dds("create a publisher", e))
    }

    /// A subscription to one of the pipeline's topics, with its QoS, if this node declares it
    /// ([`crate::topics::ENDPOINTS`]).
    pub fn subscription<M: 'static>(
        &mut self,
        topic: &PipelineTopic,
    ) -> Result<ros2_client::Subscription<M>, StartError> {
        self.declared(topic, "subscribe", |e| e.subscribes)?;
        let t = self.topic(topic)?;
        self.node.create_subscription(&t, None).map_err(|e| dds("create a subscription", e))
    }

    fn declared(
        &self,
        topic: &PipelineTopic,
        direction: &'static str,
        list: impl Fn(&crate::topics::Endpoints) -> &'static [PipelineTopic],
    ) -> Result<(), StartError> {
        let listed = crate::topics::endpoints(&self.default_name)
            .is_some_and(|e| list(e).iter().any(|t| t.name == topic.name));
        if listed {
            Ok(())
        } else {
            Err(StartError::UndeclaredTopic {
                node: self.default_name.clone(),
                direction,
                topic: topic.name,
            })
        }
    }

    /// A topic of the type `package/type_name` (e.g. `visualization_msgs`, `MarkerArray`) by its
    /// name relative to the node's namespace, after `-r` remaps.
    pub fn topic_of(
        &mut self,
        package: &str,
        name: &str,
        type_name: &str,
        qos: &QosProfile,
    ) -> Result<rustdds::Topic, StartError> {
        // Expanded to a fully qualified name before the rules apply, as rcl does; in the root
        // namespace this also keeps ros2-client 0.12 from joining `/` and a relative name into
        // `rt//view`.
        let node_name =
            self.ros_args.node_name.clone().unwrap_or_else(|| self.default_name.clone());
        let resolved = self.ros_args.remapped(name, self.node.namespace(), &node_name);
        let parsed = Name::parse(&resolved)
            .map_err(|source| StartError::Name { name: resolved.clone(), source })?;
        self.node
            .create_topic(&parsed, MessageTypeName::new(package, type_name), qos)
            .map_err(|e| dds("create a topic", e))
    }
}

/// A started node reads its parameters through its store.
impl std::ops::Deref for Started {
    type Target = ParamStore;
    fn deref(&self) -> &ParamStore {
        &self.store
    }
}

/// Typed reads of the current values (ranges are checked where parameters are declared).
impl ParamStore {
    /// A declared parameter's current value; a name the node does not declare is an error,
    /// never a silent default.
    fn param(&self, name: &str) -> Result<ParamValue, StartError> {
        self.get(name).ok_or_else(|| StartError::Undeclared(name.into()))
    }

    /// A declared value of another type than the accessor's (a node's own mistake).
    fn mistyped(name: &str, wanted: &str, v: &ParamValue) -> StartError {
        StartError::Parameter {
            name: name.into(),
            reason: format!("read as {wanted}, declared as {}", v.type_name()),
        }
    }

    /// An integer parameter.
    pub fn int(&self, name: &str) -> Result<i64, StartError> {
        match self.param(name)? {
            ParamValue::Integer(i) => Ok(i),
            v => Err(Self::mistyped(name, "integer", &v)),
        }
    }

    /// A double parameter.
    pub fn double(&self, name: &str) -> Result<f64, StartError> {
        match self.param(name)? {
            ParamValue::Double(d) => Ok(d),
            v => Err(Self::mistyped(name, "double", &v)),
        }
    }

    /// This worker's index and the number of workers sharing its work, from the parameters
    /// `worker_index` and `workers` (each range checked where it is declared; the index
    /// against the count here).
    pub fn work_share(&self) -> Result<(u32, u32), StartError> {
        let count = |name: &str| {
            let n = self.count(name)?;
            u32::try_from(n).map_err(|_| StartError::Parameter {
                name: name.into(),
                reason: format!("{n} is more than 32 bits"),
            })
        };
        let (index, workers) = (count("worker_index")?, count("workers")?);
        if index >= workers {
            return Err(StartError::Parameter {
                name: "worker_index".into(),
                reason: format!("must be in 0..{workers} (workers), got {index}"),
            });
        }
        Ok((index, workers))
    }

    /// A double parameter in seconds, as a duration: refused if negative, not finite, or
    /// longer than a duration can be.
    pub fn seconds(&self, name: &str) -> Result<std::time::Duration, StartError> {
        let s = self.double(name)?;
        std::time::Duration::try_from_secs_f64(s).map_err(|_| StartError::Parameter {
            name: name.into(),
            reason: format!("{s} is not a duration in seconds"),
        })
    }

    /// A `double[]` parameter.
    pub fn doubles(&self, name: &str) -> Result<Vec<f64>, StartError> {
        match self.param(name)? {
            ParamValue::DoubleArray(v) => Ok(v),
            v => Err(Self::mistyped(name, "double[]", &v)),
        }
    }

    /// A boolean parameter.
    pub fn boolean(&self, name: &str) -> Result<bool, StartError> {
        match self.param(name)? {
            ParamValue::Bool(b) => Ok(b),
            v => Err(Self::mistyped(name, "bool", &v)),
        }
    }

    /// A non-negative integer parameter, or an error naming it.
    pub fn count(&self, name: &str) -> Result<u64, StartError> {
        let i = self.int(name)?;
        u64::try_from(i).map_err(|_| StartError::Parameter {
            name: name.into(),
            reason: format!("must be >= 0, got {i}"),
        })
    }

    /// A string parameter.
    pub fn string(&self, name: &str) -> Result<String, StartError> {
        match self.param(name)? {
            ParamValue::String(s) => Ok(s),
            v => Err(Self::mistyped(name, "string", &v)),
        }
    }
}

/// Resolves on SIGINT or SIGTERM, so a node exits cleanly under Ctrl-C, `kill` and launchers.
pub async fn shutdown_signal() {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("cannot watch SIGTERM: {e}");
            let _ = tokio::signal::ctrl_c().await;
            return;
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: shutting down"),
        _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
    }
}

/// A node binary's `main`: runs `run` on a single-threaded tokio runtime until it finishes or
/// SIGINT/SIGTERM arrives (exit 0), and turns an error into one `name: error: ...` line and a
/// non-zero exit.
pub fn main_with(
    name: &str,
    run: impl std::future::Future<Output = anyhow::Result<()>>,
) -> std::process::ExitCode {
    let until_signal = async {
        tokio::select! {
            result = run => result,
            () = shutdown_signal() => Ok(()),
        }
    };
    main_handling_signals(name, until_signal)
}

/// Like [`main_with`] for a node that handles SIGINT and SIGTERM itself (to finish files
/// before it exits): `run` is not interrupted.
pub fn main_handling_signals(
    name: &str,
    run: impl std::future::Future<Output = anyhow::Result<()>>,
) -> std::process::ExitCode {
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{name}: error: cannot start the runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("{name}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_node_produces_under_a_name_of_its_own() {
        assert_eq!(producer_name("/fmrl/pair_0/pong_sim", 0), "/fmrl/pair_0/pong_sim");
        assert_eq!(producer_name("/fmrl/pair_0/pong_sim", 2), "/fmrl/pair_0/pong_sim#2");
    }

    #[test]
    fn the_command_line_log_level_wins_over_rust_log() {
        assert_eq!(log_filter(Some("warn"), Some("debug")), "warn");
        assert_eq!(log_filter(None, Some("debug")), "debug");
        assert_eq!(log_filter(None, Some(" ")), "info");
        assert_eq!(log_filter(None, None), "info");
    }

    fn param(default: ParamValue, check: Check) -> Param {
        Param { name: "p", default, description: "", check, live: true }
    }

    #[test]
    fn values_are_coerced_and_checked() {
        let envs = param(ParamValue::Integer(64), Check::Positive);
        assert_eq!(accept(&envs, ParamValue::Integer(3)), Ok(ParamValue::Integer(3)));
        assert!(accept(&envs, ParamValue::Integer(0)).unwrap_err().contains(">= 1"));
        assert!(accept(&envs, ParamValue::String("x".into())).unwrap_err().contains("wrong type"));
        let eta = param(ParamValue::Double(0.01), Check::PositiveReal);
        assert_eq!(accept(&eta, ParamValue::Integer(1)), Ok(ParamValue::Double(1.0)));
        assert!(accept(&eta, ParamValue::Double(f64::NAN)).is_err());
        let mode = param(ParamValue::String("auto".into()), Check::OneOf(&["auto", "greedy"]));
        assert!(accept(&mode, ParamValue::String("greedy".into())).is_ok());
        assert!(accept(&mode, ParamValue::String("fast".into())).unwrap_err().contains("one of"));
    }
}
