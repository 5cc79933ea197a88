//! The pipeline's topics, each defined once: name (relative to the pipeline or pair
//! namespace), ROS type and QoS, used by publishers and subscribers alike
//! (`Started::topic`), and in one table for the recorder, the player and `fmrl launch`. Also CDR encoding as on
//! the wire (little-endian, with the 4-byte encapsulation header), used to record and replay.

use pong_msgs::qos;
use ros2_client::QosProfile;
use serde::{de::DeserializeOwned, Serialize};

/// Where a topic lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// Shared by the pipeline (`/fmrl/<name>`).
    Pipeline,
    /// One per simulator/actor pair (`/fmrl/pair_<i>/<name>`).
    Pair,
}

/// One topic of the pipeline.
#[derive(Clone, Debug)]
pub struct PipelineTopic {
    /// Name relative to its namespace.
    pub name: &'static str,
    /// Package of the type.
    pub package: &'static str,
    /// Type name in the package.
    pub type_name: &'static str,
    /// Where it lives.
    pub scope: Scope,
    /// Its QoS profile.
    pub qos: QosProfile,
    /// Recorded by default (the control loop is not: it is large, and trajectories hold
    /// everything needed to re-simulate).
    pub recorded_by_default: bool,
}

impl PipelineTopic {
    /// The ROS type, e.g. `pong_msgs/msg/Trajectory`.
    pub fn ros_type(&self) -> String {
        format!("{}/msg/{}", self.package, self.type_name)
    }
}

const fn t(
    name: &'static str,
    type_name: &'static str,
    scope: Scope,
    qos: QosProfile,
    recorded_by_default: bool,
) -> PipelineTopic {
    PipelineTopic { name, package: pong_msgs::PACKAGE, type_name, scope, qos, recorded_by_default }
}

/// Every finished serve, from the simulators.
pub const TRAJECTORIES: PipelineTopic =
    t("trajectories", "TrajectoryBatch", Scope::Pipeline, qos::LOSSLESS, true);
/// Every miss in DAgger, from the simulators, and the missed serves of failing boxes of a
/// certificate, from the learner: to diagnose.
pub const FAILURES: PipelineTopic =
    t("failures", "FailureEvent", Scope::Pipeline, qos::LOSSLESS, true);
/// Diagnoses: the labels of a failure or a genuine counterexample.
pub const EXPERT_LABELS: PipelineTopic =
    t("expert_labels", "ExpertLabels", Scope::Pipeline, qos::LOSSLESS, true);
/// Removals of pairs of D for benign counterexamples.
pub const DATASET_EDITS: PipelineTopic =
    t("dataset_edits", "DatasetEdit", Scope::Pipeline, qos::LOSSLESS, true);
/// Counterexamples the verifiers found.
pub const COUNTEREXAMPLES: PipelineTopic =
    t("counterexamples", "Counterexample", Scope::Pipeline, qos::LOSSLESS, true);
/// Each verifier's share of a round.
pub const VERIFICATION_REPORTS: PipelineTopic =
    t("verification_reports", "VerificationReport", Scope::Pipeline, qos::LOSSLESS, true);
/// The current policy, from the learner.
pub const POLICY_WEIGHTS: PipelineTopic =
    t("policy_weights", "PolicyWeights", Scope::Pipeline, qos::LATEST, true);
/// The learner's phase, policy version and quotas.
pub const PIPELINE_STATUS: PipelineTopic =
    t("pipeline_status", "PipelineStatus", Scope::Pipeline, qos::LATEST, true);
/// D, for verification.
pub const DATASET: PipelineTopic = t("dataset", "Dataset", Scope::Pipeline, qos::LATEST, true);
/// Verifiers asking for boxes of the serve space to certify.
pub const CERTIFICATION_REQUESTS: PipelineTopic =
    t("certification_requests", "CertificationRequest", Scope::Pipeline, qos::LOSSLESS, true);
/// Boxes of the serve space handed to verifiers, from the learner.
pub const CERTIFICATION_TASKS: PipelineTopic =
    t("certification_tasks", "CertificationTask", Scope::Pipeline, qos::LOSSLESS, true);
/// The verifiers' partitions of their boxes.
pub const CERTIFICATION_RESULTS: PipelineTopic =
    t("certification_results", "CertificationResult", Scope::Pipeline, qos::LOSSLESS, true);
/// A pair's game states, each tick.
pub const STATES: PipelineTopic = t("states", "StateBatch", Scope::Pair, qos::CONTROL_LOOP, false);
/// A pair's actions, each tick.
pub const ACTIONS: PipelineTopic =
    t("actions", "ActionBatch", Scope::Pair, qos::CONTROL_LOOP, false);
/// A pair's live view (visualization_msgs, for RViz).
pub const VIEW: PipelineTopic = PipelineTopic {
    name: "view",
    package: "visualization_msgs",
    type_name: "MarkerArray",
    scope: Scope::Pair,
    qos: qos::VIEW,
    recorded_by_default: true,
};

/// Every topic of the pipeline.
pub const PIPELINE_TOPICS: [PipelineTopic; 15] = [
    TRAJECTORIES,
    FAILURES,
    EXPERT_LABELS,
    DATASET_EDITS,
    COUNTEREXAMPLES,
    VERIFICATION_REPORTS,
    POLICY_WEIGHTS,
    PIPELINE_STATUS,
    DATASET,
    CERTIFICATION_REQUESTS,
    CERTIFICATION_TASKS,
    CERTIFICATION_RESULTS,
    STATES,
    ACTIONS,
    VIEW,
];

/// The pipeline topics one node publishes and subscribes to: its whole DDS surface.
/// [`crate::node::Started::publisher`] and [`crate::node::Started::subscription`] refuse any
/// other, so this table is the truth about who talks to whom (ARCHITECTURE.md's topic table
/// is generated from it). The recorder and the player, which take their topics from their
/// parameters or a bag, are not in it.
#[derive(Clone, Debug)]
pub struct Endpoints {
    /// The node's default name (its binary).
    pub node: &'static str,
    /// Topics it writes.
    pub publishes: &'static [PipelineTopic],
    /// Topics it reads.
    pub subscribes: &'static [PipelineTopic],
}

/// Every pipeline node's endpoints.
pub const ENDPOINTS: [Endpoints; 5] = [
    Endpoints {
        node: "pong_sim",
        publishes: &[STATES, TRAJECTORIES, FAILURES, VIEW],
        subscribes: &[ACTIONS, PIPELINE_STATUS],
    },
    Endpoints {
        node: "policy_actor",
        publishes: &[ACTIONS],
        subscribes: &[STATES, POLICY_WEIGHTS, PIPELINE_STATUS],
    },
    Endpoints {
        node: "learner",
        publishes: &[POLICY_WEIGHTS, PIPELINE_STATUS, DATASET, CERTIFICATION_TASKS, FAILURES],
        subscribes: &[
            TRAJECTORIES,
            FAILURES,
            EXPERT_LABELS,
            DATASET_EDITS,
            VERIFICATION_REPORTS,
            CERTIFICATION_REQUESTS,
            CERTIFICATION_RESULTS,
        ],
    },
    Endpoints {
        node: "diagnoser",
        publishes: &[EXPERT_LABELS, DATASET_EDITS],
        subscribes: &[FAILURES, COUNTEREXAMPLES, POLICY_WEIGHTS],
    },
    Endpoints {
        node: "verifier",
        publishes: &[
            COUNTEREXAMPLES,
            VERIFICATION_REPORTS,
            CERTIFICATION_REQUESTS,
            CERTIFICATION_RESULTS,
        ],
        subscribes: &[DATASET, POLICY_WEIGHTS, PIPELINE_STATUS, CERTIFICATION_TASKS],
    },
];

/// The endpoints of the node whose default name is `node`.
pub fn endpoints(node: &str) -> Option<&'static Endpoints> {
    ENDPOINTS.iter().find(|e| e.node == node)
}

/// Every node's endpoints one by one: node, `out` or `in`, topic.
pub fn endpoint_rows() -> impl Iterator<Item = (&'static str, &'static str, &'static PipelineTopic)>
{
    ENDPOINTS.iter().flat_map(|e| {
        let outs = e.publishes.iter().map(move |t| (e.node, "out", t));
        outs.chain(e.subscribes.iter().map(move |t| (e.node, "in", t)))
    })
}

/// A table of every node's endpoints in Markdown: node, topic, direction, type, QoS profile.
pub fn endpoint_table() -> String {
    let mut out = String::from(
        "| node | topic or service | direction | type | QoS |\n|---|---|---|---|---|\n",
    );
    for (node, direction, t) in endpoint_rows() {
        let qos = pong_msgs::qos::profile_name(&t.qos).unwrap_or("custom");
        out += &format!("| {node} | `{}` | {direction} | `{}` | {qos} |\n", t.name, t.ros_type());
    }
    for s in &SERVICES {
        out +=
            &format!("| {} | `~/{}` | serves | `{}` | SERVICES |\n", s.node, s.name, s.ros_type());
    }
    out
}

/// A `std_srvs/srv/Trigger` service a node offers under its private namespace (`~/name`),
/// for a user to call with the standard type (rclpy, `ros2 service call`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PipelineService {
    /// The node's default name (its binary).
    pub node: &'static str,
    /// The service's name under the node (`~/name`).
    pub name: &'static str,
    /// What a call does.
    pub description: &'static str,
}

impl PipelineService {
    /// The service type as ROS 2 tools write it.
    pub fn ros_type(&self) -> String {
        let (package, name) = pong_msgs::std_srvs::TRIGGER;
        format!("{package}/srv/{name}")
    }
}

/// The learner writes its report and checkpoint now.
pub const WRITE_REPORT: PipelineService = PipelineService {
    node: "learner",
    name: "write_report",
    description: "write the checkpoint and report.json of the run so far into output_dir now",
};

/// The learner exports its current policy.
pub const EXPORT_POLICY: PipelineService = PipelineService {
    node: "learner",
    name: "export_policy",
    description:
        "write the current policy as output_dir/exports/policy_v<version>.fmrlpol and .onnx",
};

/// Every service of the pipeline's nodes (besides the parameter services every node has).
pub const SERVICES: [PipelineService; 2] = [WRITE_REPORT, EXPORT_POLICY];

#[doc(hidden)]
pub use ::pong_msgs as msgs_for_dispatch;

/// Runs `$body` with the type alias `$T` set to the Rust type of the pipeline message named
/// `$type_name` (`"Trajectory"`, `"MarkerArray"`, ...), or `$fallback` with `$other` bound to
/// an unknown name: the one list of the types the recorder and player handle.
#[macro_export]
macro_rules! with_pipeline_type {
    ($type_name:expr, $T:ident => $body:expr, $other:ident => $fallback:expr) => {{
        use $crate::topics::msgs_for_dispatch as m;
        match $type_name {
            "TrajectoryBatch" => {
                type $T = m::TrajectoryBatch;
                $body
            }
            // Bags recorded before trajectories were batched per step still play.
            "Trajectory" => {
                type $T = m::Trajectory;
                $body
            }
            "FailureEvent" => {
                type $T = m::FailureEvent;
                $body
            }
            "ExpertLabels" => {
                type $T = m::ExpertLabels;
                $body
            }
            "DatasetEdit" => {
                type $T = m::DatasetEdit;
                $body
            }
            "Counterexample" => {
                type $T = m::Counterexample;
                $body
            }
            "VerificationReport" => {
                type $T = m::VerificationReport;
                $body
            }
            "CertificationRequest" => {
                type $T = m::CertificationRequest;
                $body
            }
            "CertificationTask" => {
                type $T = m::CertificationTask;
                $body
            }
            "CertificationResult" => {
                type $T = m::CertificationResult;
                $body
            }
            "PolicyWeights" => {
                type $T = m::PolicyWeights;
                $body
            }
            "PipelineStatus" => {
                type $T = m::PipelineStatus;
                $body
            }
            "Dataset" => {
                type $T = m::Dataset;
                $body
            }
            "StateBatch" => {
                type $T = m::StateBatch;
                $body
            }
            "ActionBatch" => {
                type $T = m::ActionBatch;
                $body
            }
            "MarkerArray" => {
                type $T = m::view::MarkerArray;
                $body
            }
            $other => $fallback,
        }
    }};
}

/// The topic whose last name component is `name`'s (`/fmrl/pair_0/view` -> `view`).
pub fn by_full_name(full: &str) -> Option<&'static PipelineTopic> {
    let last = full.rsplit('/').next()?;
    PIPELINE_TOPICS.iter().find(|t| t.name == last)
}

/// The full names of the topics recorded by default for a pipeline in `namespace` with
/// `pairs` simulator/actor pairs.
pub fn default_recorded(namespace: &str, pairs: usize) -> Vec<String> {
    let mut out = Vec::new();
    for t in PIPELINE_TOPICS.iter().filter(|t| t.recorded_by_default) {
        match t.scope {
            Scope::Pipeline => out.push(format!("{namespace}/{}", t.name)),
            Scope::Pair => {
                (0..pairs).for_each(|i| out.push(format!("{namespace}/pair_{i}/{}", t.name)))
            }
        }
    }
    out
}

/// The bag's QoS record of a profile.
pub fn recorded_qos(profile: &QosProfile) -> fmrl_core::bag::RecordedQos {
    use rustdds::policy::{Durability, History, Reliability};
    let p = rustdds::QosPolicies::from(profile);
    fmrl_core::bag::RecordedQos {
        depth: match p.history() {
            Some(History::KeepAll) => None,
            Some(History::KeepLast { depth }) => Some(depth.max(0) as usize),
            None => Some(1),
        },
        reliable: matches!(p.reliability(), Some(Reliability::Reliable { .. })),
        transient_local: matches!(p.durability(), Some(Durability::TransientLocal)),
    }
}

/// Why CDR bytes could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Too short for the header, or not little-endian plain CDR.
    #[error("not little-endian CDR (encapsulation header {0:02x?})")]
    Header(Vec<u8>),
    /// The body does not decode as the type.
    #[error("CDR body does not decode: {0}")]
    Body(String),
}

/// A message as CDR bytes on the wire (encapsulation header `00 01 00 00`, little-endian).
pub fn to_cdr<M: Serialize>(message: &M) -> Vec<u8> {
    let mut bytes = vec![0, 1, 0, 0];
    match cdr_encoding::to_vec::<M, byteorder::LittleEndian>(message) {
        Ok(body) => bytes.extend(body),
        Err(e) => tracing::error!("cannot encode a message as CDR: {e}"),
    }
    bytes
}

/// Decodes CDR bytes with their encapsulation header.
pub fn from_cdr<M: DeserializeOwned>(bytes: &[u8]) -> Result<M, CdrError> {
    if bytes.len() < 4 || bytes[0] != 0 || bytes[1] != 1 {
        return Err(CdrError::Header(bytes.iter().take(4).copied().collect()));
    }
    cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(&bytes[4..])
        .map(|(m, _)| m)
        .map_err(|e| CdrError::Body(e.to_string()))
}

/// The largest sample fmrl publishes when it batches on a loss-sensitive topic. RustDDS splits
/// a sample bigger than its path's datagram budget (1,372 payload bytes on a 1500-byte MTU:
/// 1500 - 48 - 32 - 48) into 256-byte DATA_FRAGs, and a reliable reader then waits for every
/// fragment of every sample in order. A CI run whose trajectories went out as whole batches of
/// about a hundred fragments each stalled past its time limit. That fragments caused it is not
/// proven; samples that fit a datagram take the question away.
pub const MAX_BATCHED_SAMPLE_BYTES: usize = 1_300;

/// Bytes a sample's DATA needs in a datagram beyond its payload: IPv4, UDP and RTPS headers
/// (48), the piggybacked HEARTBEAT (32) and the DATA submessage with its inline QoS (48).
const DATAGRAM_OVERHEAD: usize = 128;

/// The largest batched sample when discovery is limited to this host
/// (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`).
pub const MAX_LOCALHOST_SAMPLE_BYTES: usize = 60_000;

/// The batched-sample limit of this process. With discovery limited to this host, nodes
/// advertise loopback only (`node::start`) and RustDDS gives every peer loopback's datagram
/// budget, so a sample up to loopback's MTU (less the overhead, at most
/// [`MAX_LOCALHOST_SAMPLE_BYTES`]) travels whole: a 10 ms batch of 256 games' serves is one
/// sample instead of about twenty. Otherwise [`MAX_BATCHED_SAMPLE_BYTES`].
pub fn max_batched_sample_bytes() -> usize {
    if !crate::node::localhost_only() {
        return MAX_BATCHED_SAMPLE_BYTES;
    }
    let loopback_mtu = std::fs::read_to_string("/sys/class/net/lo/mtu")
        .ok()
        .and_then(|text| text.trim().parse::<usize>().ok());
    localhost_sample_bytes(loopback_mtu)
}

/// [`max_batched_sample_bytes`] on this host for a loopback MTU (unknown: the Ethernet budget).
fn localhost_sample_bytes(loopback_mtu: Option<usize>) -> usize {
    const ETHERNET_MTU: usize = 1500;
    match loopback_mtu {
        Some(mtu) if mtu > ETHERNET_MTU => {
            (mtu - DATAGRAM_OVERHEAD).min(MAX_LOCALHOST_SAMPLE_BYTES)
        }
        _ => MAX_BATCHED_SAMPLE_BYTES,
    }
}

/// `trajectories` split, in order, into parts that each make a TrajectoryBatch like `header`
/// (its id and step; its own trajectories are ignored) of at most `max` encoded bytes. A part
/// holds at least one trajectory.
pub fn split_to_fit(
    trajectories: Vec<pong_msgs::Trajectory>,
    max: usize,
    header: &pong_msgs::TrajectoryBatch,
) -> Vec<Vec<pong_msgs::Trajectory>> {
    let empty = to_cdr(&pong_msgs::TrajectoryBatch { trajectories: Vec::new(), ..header.clone() });
    let mut out = Vec::new();
    let mut part = Vec::new();
    let mut bytes = empty.len();
    for t in trajectories {
        // Each element may need up to 7 bytes of alignment padding in the sequence.
        let size = to_cdr(&t).len() - 4 + 7;
        if !part.is_empty() && bytes + size > max {
            out.push(std::mem::take(&mut part));
            bytes = empty.len();
        }
        bytes += size;
        part.push(t);
    }
    if !part.is_empty() {
        out.push(part);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pipeline_topic_has_a_writer_and_a_pair_topic_stays_between_the_pair() {
        for topic in &PIPELINE_TOPICS {
            let writers: Vec<&str> = ENDPOINTS
                .iter()
                .filter(|e| e.publishes.iter().any(|t| t.name == topic.name))
                .map(|e| e.node)
                .collect();
            assert!(!writers.is_empty(), "nobody writes {}", topic.name);
            if matches!(topic.scope, Scope::Pair) {
                let users = ENDPOINTS.iter().filter(|e| {
                    e.publishes.iter().chain(e.subscribes).any(|t| t.name == topic.name)
                });
                assert!(
                    users.map(|e| e.node).all(|n| n == "pong_sim" || n == "policy_actor"),
                    "{} is a pair's own topic",
                    topic.name
                );
            }
        }
        assert!(endpoints("recorder").is_none());
        // The learner alone hands out policies, D and certification boxes.
        for topic in [POLICY_WEIGHTS, DATASET, CERTIFICATION_TASKS] {
            let writers =
                ENDPOINTS.iter().filter(|e| e.publishes.iter().any(|t| t.name == topic.name));
            assert_eq!(writers.map(|e| e.node).collect::<Vec<_>>(), ["learner"], "{}", topic.name);
        }
    }

    #[test]
    fn the_localhost_budget_follows_the_loopback_mtu() {
        assert_eq!(localhost_sample_bytes(Some(65_536)), MAX_LOCALHOST_SAMPLE_BYTES);
        assert_eq!(localhost_sample_bytes(Some(16_384)), 16_384 - DATAGRAM_OVERHEAD);
        // A loopback no larger than Ethernet, or none known: the Ethernet budget.
        assert_eq!(localhost_sample_bytes(Some(1_500)), MAX_BATCHED_SAMPLE_BYTES);
        assert_eq!(localhost_sample_bytes(None), MAX_BATCHED_SAMPLE_BYTES);
    }

    #[test]
    fn batches_are_split_to_fit_a_datagram_and_keep_their_order() {
        let serve = |i: u64| pong_msgs::Trajectory {
            id: pong_msgs::MessageId { producer: "/fmrl/pair_0/pong_sim".into(), sequence: i },
            trajectory_id: i,
            actions: vec![1; 40 + (i as usize * 7) % 50],
            ..Default::default()
        };
        let all: Vec<_> = (0..100).map(serve).collect();
        let header = pong_msgs::TrajectoryBatch {
            id: pong_msgs::MessageId {
                producer: "/fmrl/pair_0/pong_sim".into(),
                sequence: 1 << 40,
            },
            batch_step: 3,
            trajectories: Vec::new(),
        };
        let parts = split_to_fit(all.clone(), MAX_BATCHED_SAMPLE_BYTES, &header);
        assert!(parts.len() > 1);
        for p in &parts {
            let batch = pong_msgs::TrajectoryBatch { trajectories: p.clone(), ..header.clone() };
            let bytes = to_cdr(&batch).len();
            assert!(bytes <= MAX_BATCHED_SAMPLE_BYTES, "{bytes} bytes");
            assert!(!p.is_empty());
        }
        assert_eq!(parts.concat(), all);
        // One serve bigger than the budget still goes out, alone.
        let big = pong_msgs::Trajectory { actions: vec![0; 2000], ..serve(0) };
        assert_eq!(split_to_fit(vec![big], 100, &header).len(), 1);
    }

    #[test]
    fn topics_resolve_and_messages_round_trip_through_cdr() {
        assert_eq!(by_full_name("/fmrl/pair_3/view").unwrap().type_name, "MarkerArray");
        assert!(by_full_name("/fmrl/unknown").is_none());
        let names = default_recorded("/fmrl", 2);
        assert!(names.contains(&"/fmrl/pair_1/view".to_string()));
        assert!(!names.iter().any(|n| n.ends_with("/states")));
        let m = pong_msgs::MessageId { producer: "/fmrl/x".into(), sequence: 7 };
        let bytes = to_cdr(&m);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(from_cdr::<pong_msgs::MessageId>(&bytes).unwrap(), m);
        assert!(from_cdr::<pong_msgs::MessageId>(&[1, 2]).is_err());
        assert!(from_cdr::<pong_msgs::MessageId>(&bytes[..7]).is_err());
        let lossless = recorded_qos(&pong_msgs::qos::LOSSLESS);
        assert!(lossless.reliable && lossless.transient_local);
        assert_eq!(lossless.depth, Some(pong_msgs::qos::LOSSLESS_DEPTH));
        assert!(recorded_qos(&pong_msgs::qos::LATEST).transient_local);
        // Every pipeline type has a Rust type the recorder and player dispatch to.
        for t in &PIPELINE_TOPICS {
            let known = crate::with_pipeline_type!(t.type_name, T => std::mem::size_of::<T>() > 0, _other => false);
            assert!(known, "{} has no dispatch", t.type_name);
        }
    }
}
