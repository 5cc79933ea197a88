//! A node's parameters as ROS 2 tools see them. fmrl answers the six rcl_interfaces parameter
//! services itself, from one store per node, because ros2-client 0.12 describes every parameter
//! with a placeholder: here `describe_parameters` gives each declared parameter's description,
//! read-only flag, accepted values and integer or floating-point range.
//!
//! A parameter is either *live* (the node reads it again after each change: it takes effect
//! while the node runs) or read once at start. Setting a start-only parameter to another value
//! is refused with `successful=false` and a reason, never accepted and ignored; so is an
//! undeclared name, a wrong type, a value out of range, or undeclaring one. Every accepted
//! change is published on `/parameter_events` (rcl_interfaces/msg/ParameterEvent) with the
//! node's fully qualified name, as rclcpp does.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use futures::StreamExt;
use ros2_client::builtin_interfaces::Time;
use ros2_client::parameters::{raw, Parameter, ParameterValue};
use ros2_client::rcl_interfaces as srv;
use ros2_client::{Name, Node, Publisher, ServiceMapping, ServiceTypeName};

use crate::node::{accept, from_ros, to_ros, Check, Param};
use crate::ros_args::ParamValue;

/// The built-in parameter every ROS 2 node has.
pub const USE_SIM_TIME: &str = "use_sim_time";

/// `use_sim_time`, as every node declares it.
pub fn use_sim_time() -> Param {
    Param {
        name: USE_SIM_TIME,
        default: ParamValue::Bool(false),
        description: "stamp messages with the time on /clock (set at start)",
        check: Check::Any,
        live: false,
    }
}

/// A node's parameter values and what each accepts.
#[derive(Debug)]
pub struct ParamStore {
    declared: Vec<Param>,
    values: Mutex<BTreeMap<String, ParamValue>>,
    /// Bumped by every accepted change.
    version: AtomicU64,
}

impl ParamStore {
    /// The store of `params` holding `values` (already checked), and `use_sim_time`.
    pub fn new(params: &[Param], values: BTreeMap<String, ParamValue>) -> ParamStore {
        let mut declared = params.to_vec();
        let mut values = values;
        if !declared.iter().any(|d| d.name == USE_SIM_TIME) {
            let p = use_sim_time();
            values.entry(USE_SIM_TIME.into()).or_insert(p.default.clone());
            declared.push(p);
        }
        ParamStore { declared, values: Mutex::new(values), version: AtomicU64::new(0) }
    }

    /// The current value of `name`.
    pub fn get(&self, name: &str) -> Option<ParamValue> {
        self.lock().get(name).cloned()
    }

    /// Sets `name` before the node runs (a node's own command-line flags), unchecked.
    pub fn preset(&self, name: &str, value: ParamValue) {
        self.lock().insert(name.to_string(), value);
    }

    /// How many changes were accepted so far.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// Whether a change was accepted since the version in `seen`, which it moves on: a node
    /// that sees one reads its live parameters again.
    pub fn changed_since(&self, seen: &mut u64) -> bool {
        let now = self.version();
        std::mem::replace(seen, now) != now
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BTreeMap<String, ParamValue>> {
        self.values.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn declared(&self, name: &str) -> Option<&Param> {
        self.declared.iter().find(|d| d.name == name)
    }

    /// The value `value` would become for `name`, or why it is refused.
    fn check(&self, name: &str, value: &ParameterValue) -> Result<ParamValue, String> {
        let Some(d) = self.declared(name) else {
            return Err(format!("'{name}' is not a parameter of this node"));
        };
        if matches!(value, ParameterValue::NotSet) {
            return Err(format!("'{name}' cannot be undeclared"));
        }
        let given = from_ros(value).ok_or_else(|| format!("{value:?} is not a parameter value"))?;
        let accepted = accept(d, given)?;
        if !d.live && self.get(name).as_ref() != Some(&accepted) {
            return Err(format!(
                "'{name}' is read-only while the node runs (it is read once at start): restart \
                 the node with -p {name}:={accepted}"
            ));
        }
        Ok(accepted)
    }

    /// Sets each of `changes` on its own: one result per change, the accepted ones applied.
    pub fn set(&self, changes: &[Parameter]) -> (Vec<Result<(), String>>, Vec<raw::Parameter>) {
        let mut applied = Vec::new();
        let results = changes
            .iter()
            .map(|p| {
                let v =
                    self.check(&p.name, &p.value).inspect_err(|reason| refused(&p.name, reason))?;
                applied.push(self.apply(&p.name, v));
                Ok(())
            })
            .collect();
        (results, applied)
    }

    /// Sets all of `changes` or none.
    pub fn set_atomically(
        &self,
        changes: &[Parameter],
    ) -> (Result<(), String>, Vec<raw::Parameter>) {
        let mut checked = Vec::with_capacity(changes.len());
        for p in changes {
            match self.check(&p.name, &p.value) {
                Ok(v) => checked.push((p.name.as_str(), v)),
                Err(reason) => {
                    refused(&p.name, &reason);
                    return (Err(reason), Vec::new());
                }
            }
        }
        (Ok(()), checked.into_iter().map(|(name, v)| self.apply(name, v)).collect())
    }

    fn apply(&self, name: &str, value: ParamValue) -> raw::Parameter {
        let raw_value = raw::ParameterValue::from(to_ros(&value));
        self.lock().insert(name.to_string(), value.clone());
        self.version.fetch_add(1, Ordering::AcqRel);
        tracing::info!(parameter = name, value = %value, "parameter set");
        raw::Parameter { name: name.to_string(), value: raw_value }
    }

    /// The rcl_interfaces descriptor of `name` (type NOT_SET for an unknown name).
    pub fn describe(&self, name: &str) -> raw::ParameterDescriptor {
        let Some(d) = self.declared(name) else {
            return raw::ParameterDescriptor {
                name: name.to_string(),
                r#type: raw::ParameterType::NOT_SET,
                description: String::new(),
                additional_constraints: String::new(),
                read_only: false,
                dynamic_typing: false,
                floating_point_range: Vec::new(),
                integer_range: Vec::new(),
            };
        };
        let (integer_range, floating_point_range) = ranges(d.check);
        let accepts = d.check.to_string();
        let additional_constraints = match d.check {
            Check::Any => String::new(),
            Check::OneOf(_) => format!("one of: {accepts}"),
            _ => accepts,
        };
        raw::ParameterDescriptor {
            name: name.to_string(),
            r#type: raw::ParameterValue::from(to_ros(&d.default)).ptype,
            description: d.description.to_string(),
            additional_constraints,
            read_only: !d.live,
            dynamic_typing: false,
            floating_point_range,
            integer_range,
        }
    }

    /// A ListParameters answer, as rclcpp gives it: with no prefixes, the names with fewer than
    /// `depth` dots (0: any); else the names equal to a prefix or under `prefix.` within `depth`
    /// further levels; and the namespaces (up to the last dot) of the names listed.
    pub fn list(&self, prefixes: &[String], depth: u64) -> srv::ListParametersResult {
        let within = |rest: &str| depth == 0 || (rest.matches('.').count() as u64) < depth;
        let mut result = srv::ListParametersResult { names: Vec::new(), prefixes: Vec::new() };
        for name in self.lock().keys() {
            let listed = if prefixes.is_empty() {
                within(name)
            } else {
                prefixes.iter().any(|prefix| {
                    name == prefix
                        || name
                            .strip_prefix(prefix.as_str())
                            .and_then(|rest| rest.strip_prefix('.'))
                            .is_some_and(|rest| within(&format!(".{rest}")))
                })
            };
            if listed {
                result.names.push(name.clone());
                if let Some((namespace, _)) = name.rsplit_once('.') {
                    if !result.prefixes.iter().any(|p| p == namespace) {
                        result.prefixes.push(namespace.to_string());
                    }
                }
            }
        }
        result
    }
}

fn refused(name: &str, reason: &str) {
    tracing::warn!(parameter = name, "refusing a parameter value: {reason}");
}

/// The rcl_interfaces ranges of a check (step 0: any value in the range).
fn ranges(check: Check) -> (Vec<raw::IntegerRange>, Vec<raw::FloatingPointRange>) {
    let int = |from_value| vec![raw::IntegerRange { from_value, to_value: i64::MAX, step: 0 }];
    // The least positive double stands for "above 0", which a closed range cannot say.
    let real =
        |from_value| vec![raw::FloatingPointRange { from_value, to_value: f64::MAX, step: 0.0 }];
    match check {
        Check::NonNegative => (int(0), Vec::new()),
        Check::Positive => (int(1), Vec::new()),
        Check::NonNegativeReal => (Vec::new(), real(0.0)),
        Check::PositiveReal => (Vec::new(), real(f64::from_bits(1))),
        Check::Any | Check::OneOf(_) => (Vec::new(), Vec::new()),
    }
}

/// The parameter services every node offers under its name, as rclcpp names them (the
/// permissions of a secured node allow exactly these, [`crate::security::documents`]).
pub const PARAMETER_SERVICES: [&str; 6] = [
    "get_parameters",
    "get_parameter_types",
    "set_parameters",
    "set_parameters_atomically",
    "list_parameters",
    "describe_parameters",
];

/// The six parameter servers of a node and its `/parameter_events` writer.
pub struct ParameterServices {
    store: Arc<ParamStore>,
    node: String,
    get: ros2_client::Server<srv::GetParametersRequest, srv::GetParametersResponse>,
    types: ros2_client::Server<srv::GetParameterTypesRequest, srv::GetParameterTypesResponse>,
    set: ros2_client::Server<srv::SetParametersRequest, srv::SetParametersResponse>,
    atomic: ros2_client::Server<srv::SetParametersRequest, srv::SetParametersAtomicallyResponse>,
    list: ros2_client::Server<srv::ListParametersRequest, srv::ListParametersResponse>,
    describe: ros2_client::Server<srv::DescribeParametersRequest, srv::DescribeParametersResponse>,
    events: Publisher<raw::ParameterEvent>,
    /// The node's clock, which stamps the events (the system clock, or `/clock` under
    /// `use_sim_time`).
    clock: crate::node::NodeClock,
}

impl ParameterServices {
    /// Creates the services of `node` (named as rclcpp names them) over `store`, and a writer
    /// on `events`, the context's `/parameter_events` topic.
    pub fn new(
        node: &mut Node,
        store: Arc<ParamStore>,
        events: &rustdds::Topic,
    ) -> Result<ParameterServices, ros2_client::CreateError> {
        let fqn = node.fully_qualified_name();
        let [get, types, set, atomic, list, describe] = PARAMETER_SERVICES;
        Ok(ParameterServices {
            get: server(node, &fqn, get, "GetParameters")?,
            types: server(node, &fqn, types, "GetParameterTypes")?,
            set: server(node, &fqn, set, "SetParameters")?,
            atomic: server(node, &fqn, atomic, "SetParametersAtomically")?,
            list: server(node, &fqn, list, "ListParameters")?,
            describe: server(node, &fqn, describe, "DescribeParameters")?,
            events: node.create_publisher(events, None)?,
            node: fqn,
            store,
            clock: Arc::new(Time::now),
        })
    }

    /// Stamps the parameter events with `clock` instead of the system clock.
    pub fn with_clock(mut self, clock: crate::node::NodeClock) -> ParameterServices {
        self.clock = clock;
        self
    }

    /// Answers requests until the node ends.
    pub async fn serve(self) {
        let ParameterServices {
            store,
            node,
            get,
            types,
            set,
            atomic,
            list,
            describe,
            events,
            clock,
        } = self;
        let mut get_s = Box::pin(get.receive_request_stream());
        let mut types_s = Box::pin(types.receive_request_stream());
        let mut set_s = Box::pin(set.receive_request_stream());
        let mut atomic_s = Box::pin(atomic.receive_request_stream());
        let mut list_s = Box::pin(list.receive_request_stream());
        let mut describe_s = Box::pin(describe.receive_request_stream());
        let publish = |changed: Vec<raw::Parameter>| {
            let events = &events;
            let node = node.clone();
            let stamp = clock();
            async move {
                if changed.is_empty() {
                    return;
                }
                let event = raw::ParameterEvent {
                    stamp,
                    node,
                    new_parameters: Vec::new(),
                    changed_parameters: changed,
                    deleted_parameters: Vec::new(),
                };
                if let Err(e) = events.async_publish(event).await {
                    tracing::warn!(error = %e, "cannot publish a parameter event");
                }
            }
        };
        loop {
            tokio::select! {
                Some(Ok((id, req))) = get_s.next() => {
                    let values = req.names.iter().map(|n| {
                        store.get(n).map_or(ParameterValue::NotSet, |v| to_ros(&v)).into()
                    }).collect();
                    answer(get.async_send_response(id, srv::GetParametersResponse { values }).await);
                }
                Some(Ok((id, req))) = types_s.next() => {
                    let values = req.names.iter().map(|n| {
                        raw::ParameterValue::from(store.get(n).map_or(ParameterValue::NotSet, |v| to_ros(&v))).ptype
                    }).collect();
                    answer(types.async_send_response(id, srv::GetParameterTypesResponse { values }).await);
                }
                Some(Ok((id, req))) = set_s.next() => {
                    let changes: Vec<Parameter> = req.parameter.into_iter().map(Parameter::from).collect();
                    let (results, changed) = store.set(&changes);
                    let results = results.into_iter().map(raw::SetParametersResult::from).collect();
                    answer(set.async_send_response(id, srv::SetParametersResponse { results }).await);
                    publish(changed).await;
                }
                Some(Ok((id, req))) = atomic_s.next() => {
                    let changes: Vec<Parameter> = req.parameter.into_iter().map(Parameter::from).collect();
                    let (result, changed) = store.set_atomically(&changes);
                    let result = raw::SetParametersResult::from(result);
                    answer(atomic.async_send_response(id, srv::SetParametersAtomicallyResponse { result }).await);
                    publish(changed).await;
                }
                Some(Ok((id, req))) = list_s.next() => {
                    let result = store.list(&req.prefixes, req.depth);
                    answer(list.async_send_response(id, srv::ListParametersResponse { result }).await);
                }
                Some(Ok((id, req))) = describe_s.next() => {
                    let values = req.names.iter().map(|n| store.describe(n)).collect();
                    answer(describe.async_send_response(id, srv::DescribeParametersResponse { values }).await);
                }
                else => break,
            }
        }
    }
}

/// The server `<node>/<service>` of the rcl_interfaces service type `kind`, named as rclcpp
/// names it, with the services profile.
fn server<Req, Resp>(
    node: &mut Node,
    fqn: &str,
    service: &str,
    kind: &str,
) -> Result<ros2_client::Server<Req, Resp>, ros2_client::CreateError>
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
{
    let name = Name::new(fqn, service).map_err(|e| ros2_client::CreateError::BadParameter {
        reason: format!("service name {fqn}/{service}: {e}"),
    })?;
    let kind = ServiceTypeName::new("rcl_interfaces", kind);
    let qos = pong_msgs::qos::SERVICES;
    node.create_server(ServiceMapping::Enhanced, &name, &kind, qos.clone(), qos)
}

fn answer<E: std::fmt::Debug>(sent: Result<(), E>) {
    if let Err(e) = sent {
        tracing::warn!(error = ?e, "cannot answer a parameter request");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store() -> ParamStore {
        let params = [
            Param {
                name: "envs",
                default: ParamValue::Integer(64),
                description: "games",
                check: Check::Positive,
                live: false,
            },
            Param {
                name: "view.hz",
                default: ParamValue::Double(10.0),
                description: "rate",
                check: Check::NonNegativeReal,
                live: true,
            },
        ];
        let values = params.iter().map(|p| (p.name.to_string(), p.default.clone())).collect();
        ParamStore::new(&params, values)
    }

    fn set(name: &str, value: ParameterValue) -> Parameter {
        Parameter { name: name.into(), value }
    }

    #[test]
    fn live_values_change_and_start_only_ones_are_refused() {
        let s = store();
        let (results, changed) = s.set(&[
            set("view.hz", ParameterValue::Integer(20)),
            set("envs", ParameterValue::Integer(8)),
            set("envs", ParameterValue::Integer(64)),
            set("nope", ParameterValue::Integer(1)),
            set("view.hz", ParameterValue::Double(-1.0)),
            set("view.hz", ParameterValue::NotSet),
        ]);
        assert_eq!(results[0], Ok(()));
        assert!(results[1].as_ref().unwrap_err().contains("read-only"), "{results:?}");
        assert_eq!(results[2], Ok(()), "the value it has is no change");
        assert!(results[3].as_ref().unwrap_err().contains("not a parameter"));
        assert!(results[4].as_ref().unwrap_err().contains(">= 0"));
        assert!(results[5].as_ref().unwrap_err().contains("undeclared"));
        assert_eq!(changed.len(), 2);
        assert_eq!(s.get("view.hz"), Some(ParamValue::Double(20.0)), "integers become doubles");
        assert_eq!(s.get("envs"), Some(ParamValue::Integer(64)));
        assert_eq!(s.version(), 2);
        let mut seen = 0;
        assert!(s.changed_since(&mut seen) && seen == 2);
        assert!(!s.changed_since(&mut seen), "nothing new since");
    }

    #[test]
    fn an_atomic_set_applies_all_or_nothing() {
        let s = store();
        let (result, changed) = s.set_atomically(&[
            set("view.hz", ParameterValue::Double(5.0)),
            set("envs", ParameterValue::Integer(2)),
        ]);
        assert!(result.is_err() && changed.is_empty());
        assert_eq!(s.get("view.hz"), Some(ParamValue::Double(10.0)));
        let (result, changed) = s.set_atomically(&[set("view.hz", ParameterValue::Double(5.0))]);
        assert!(result.is_ok() && changed.len() == 1);
    }

    #[test]
    fn descriptors_and_lists_follow_rcl_interfaces() {
        let s = store();
        let envs = s.describe("envs");
        assert!(envs.read_only && envs.description == "games");
        assert_eq!(envs.r#type, raw::ParameterType::INTEGER);
        assert_eq!(
            (envs.integer_range[0].from_value, envs.integer_range[0].to_value),
            (1, i64::MAX)
        );
        let hz = s.describe("view.hz");
        assert!(!hz.read_only && hz.floating_point_range[0].from_value == 0.0);
        assert_eq!(s.describe("use_sim_time").r#type, raw::ParameterType::BOOL);
        assert_eq!(s.describe("nope").r#type, raw::ParameterType::NOT_SET);
        let all = s.list(&[], 0);
        assert_eq!(all.names, ["envs", "use_sim_time", "view.hz"]);
        assert_eq!(all.prefixes, ["view"]);
        assert_eq!(s.list(&[], 1).names, ["envs", "use_sim_time"], "depth 1: no dots");
        assert_eq!(s.list(&["view".into()], 0).names, ["view.hz"]);
    }
}
