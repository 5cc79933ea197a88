//! The two XML documents of DDS Security that a keystore signs: the governance (one per
//! keystore: what the domain protects) and each enclave's permissions (what its participant
//! may publish and subscribe). Pure: the grants come from the topic table
//! ([`crate::topics::ENDPOINTS`], [`crate::topics::SERVICES`]), so a node may touch exactly
//! the topics it declares.

use crate::topics::{self, Scope};

/// The DDS topic names of ROS's own bookkeeping that every node writes: its log records, its
/// parameter changes and the graph information `ros2 node list` reads.
const BOOKKEEPING_WRITES: [&str; 3] = ["rt/rosout", "rt/parameter_events", "ros_discovery_info"];
/// ... and reads: the graph information, and `/clock` for `use_sim_time`.
const BOOKKEEPING_READS: [&str; 2] = ["ros_discovery_info", "rt/clock"];

/// What a participant may do on the domain, beyond ROS's bookkeeping.
#[derive(Clone, Copy, Debug)]
pub enum Role {
    /// A pipeline node: exactly its endpoints and its services.
    Pipeline(&'static topics::Endpoints),
    /// The recorder and `fmrl watch`: read everything, write nothing of the pipeline's.
    Observer,
    /// The player: writes any topic of a bag (and `/clock`), reads nothing of the pipeline's.
    Player,
}

/// The kinds an enclave's last name may name (with an optional `_<index>`, as the launcher
/// names the second diagnoser `diagnoser_1`).
pub const OBSERVERS: [&str; 2] = ["recorder", "fmrl_watch"];
/// The player's kind.
pub const PLAYER: &str = "player";

/// The role of a node of kind `kind` (a node binary's name, or `fmrl_watch`).
pub fn role(kind: &str) -> Option<Role> {
    if OBSERVERS.contains(&kind) {
        return Some(Role::Observer);
    }
    if kind == PLAYER {
        return Some(Role::Player);
    }
    topics::endpoints(kind).map(Role::Pipeline)
}

/// Every kind [`role`] knows, for error messages.
pub fn kinds() -> Vec<&'static str> {
    let mut out: Vec<&str> = topics::ENDPOINTS.iter().map(|e| e.node).collect();
    out.extend(OBSERVERS);
    out.push(PLAYER);
    out
}

/// The kind an enclave names by its last part: `/fmrl/diagnoser_1` is a diagnoser.
pub fn kind_of(enclave: &str) -> Option<&'static str> {
    let last = enclave.rsplit('/').next()?;
    let stem = match last.rsplit_once('_') {
        Some((stem, index)) if !index.is_empty() && index.bytes().all(|b| b.is_ascii_digit()) => {
            stem
        }
        _ => last,
    };
    kinds().into_iter().find(|k| *k == last || *k == stem)
}

/// Which DDS domains a document covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Domains {
    /// One domain (`ROS_DOMAIN_ID`, as `ros2 security` writes it).
    One(u16),
    /// Every ROS domain, 0 to 232.
    Any,
}

impl Domains {
    fn xml(self, indent: &str) -> String {
        match self {
            Domains::One(id) => format!("{indent}<domains><id>{id}</id></domains>\n"),
            Domains::Any => format!(
                "{indent}<domains><id_range><min>0</min><max>232</max></id_range></domains>\n"
            ),
        }
    }
}

/// The governance: no unauthenticated participant joins; discovery and liveliness are
/// encrypted; every message is signed; every topic's submessages (header and payload
/// together) are encrypted and authenticated with AES-GCM (`metadata_protection_kind`), and
/// reading and writing are access-controlled.
///
/// `data_protection_kind` (a second, payload-only encryption inside the encrypted submessage)
/// is NONE: RustDDS 0.15 encrypts each fragment of a large sample separately, and its own
/// receivers then refuse the grown fragments ("serializedData length exceeds
/// fragmentsInSubmessage x fragmentSize"), so every fragmented sample would be lost. The
/// submessage encryption already covers the payload.
pub fn governance_xml(domains: Domains) -> String {
    let mut out = String::from(XML_HEAD);
    out += "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd\">\n";
    out += "  <domain_access_rules>\n    <domain_rule>\n";
    out += &domains.xml("      ");
    for (tag, value) in [
        ("allow_unauthenticated_participants", "false"),
        ("enable_join_access_control", "true"),
        ("discovery_protection_kind", "ENCRYPT"),
        ("liveliness_protection_kind", "ENCRYPT"),
        ("rtps_protection_kind", "SIGN"),
    ] {
        out += &format!("      <{tag}>{value}</{tag}>\n");
    }
    out += "      <topic_access_rules>\n        <topic_rule>\n";
    out += "          <topic_expression>*</topic_expression>\n";
    for (tag, value) in [
        ("enable_discovery_protection", "true"),
        ("enable_liveliness_protection", "true"),
        ("enable_read_access_control", "true"),
        ("enable_write_access_control", "true"),
        ("metadata_protection_kind", "ENCRYPT"),
        ("data_protection_kind", "NONE"),
    ] {
        out += &format!("          <{tag}>{value}</{tag}>\n");
    }
    out += "        </topic_rule>\n      </topic_access_rules>\n";
    out += "    </domain_rule>\n  </domain_access_rules>\n</dds>\n";
    out
}

const XML_HEAD: &str = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";

/// One enclave's grant: the DDS topic names (ROS-mangled, `rt/...`, `rq/...Request`,
/// `rr/...Reply`; glob patterns) it may write and read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Grant {
    /// The enclave, e.g. `/fmrl/learner`; its certificate's subject is `CN=<enclave>`.
    pub enclave: String,
    /// Topics it may write.
    pub publish: Vec<String>,
    /// Topics it may read.
    pub subscribe: Vec<String>,
}

/// Why an enclave name or kind was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum GrantError {
    /// Not an absolute ROS name.
    #[error("enclave '{0}' must be an absolute ROS name such as /fmrl/learner (letters, digits and '_', joined by '/')")]
    Enclave(String),
    /// No known node kind.
    #[error("enclave '{enclave}' names no fmrl node kind (its last part, without a _<index>, must be one of {kinds}); give the kind explicitly")]
    Kind {
        /// The enclave.
        enclave: String,
        /// The kinds known.
        kinds: String,
    },
}

/// Whether `name` is an absolute ROS name (`/` alone is not an enclave a node can hold).
pub fn valid_enclave(name: &str) -> bool {
    name.len() > 1
        && name.starts_with('/')
        && name[1..].split('/').all(|part| {
            !part.is_empty()
                && !part.starts_with(|c: char| c.is_ascii_digit())
                && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        })
}

/// The grant of enclave `enclave` (the node's fully qualified name, as the launcher gives
/// it) for a node of kind `kind` (by default the kind its last part names). The node's
/// namespace is the enclave's parent; a namespace `.../pair_<i>` is a simulator/actor pair's,
/// whose shared topics live one level up.
pub fn grant(enclave: &str, kind: Option<&str>) -> Result<Grant, GrantError> {
    if !valid_enclave(enclave) {
        return Err(GrantError::Enclave(enclave.into()));
    }
    let kind = kind
        .or_else(|| kind_of(enclave))
        .ok_or_else(|| GrantError::Kind { enclave: enclave.into(), kinds: kinds().join(", ") })?;
    let role = role(kind)
        .ok_or_else(|| GrantError::Kind { enclave: enclave.into(), kinds: kinds().join(", ") })?;
    let node_ns = match enclave.rsplit_once('/') {
        Some(("", _)) | None => "",
        Some((ns, _)) => ns,
    };
    let (pipeline_ns, pair_ns) = match node_ns.rsplit_once('/') {
        Some((parent, last)) if is_pair(last) => (parent.to_string(), node_ns.to_string()),
        _ => (node_ns.to_string(), format!("{node_ns}/pair_*")),
    };
    let dds_name = |t: &topics::PipelineTopic| match t.scope {
        Scope::Pipeline => format!("rt{pipeline_ns}/{}", t.name),
        Scope::Pair => format!("rt{pair_ns}/{}", t.name),
    };
    let mut publish: Vec<String> = BOOKKEEPING_WRITES.iter().map(|s| s.to_string()).collect();
    let mut subscribe: Vec<String> = BOOKKEEPING_READS.iter().map(|s| s.to_string()).collect();
    let mut services: Vec<&str> = crate::parameters::PARAMETER_SERVICES.to_vec();
    match role {
        Role::Pipeline(endpoints) => {
            publish.extend(endpoints.publishes.iter().map(dds_name));
            subscribe.extend(endpoints.subscribes.iter().map(dds_name));
            services.extend(topics::SERVICES.iter().filter(|s| s.node == kind).map(|s| s.name));
        }
        Role::Observer => subscribe.push("*".into()),
        Role::Player => publish.push("*".into()),
    }
    for service in services {
        subscribe.push(format!("rq{enclave}/{service}Request"));
        publish.push(format!("rr{enclave}/{service}Reply"));
    }
    dedup(&mut publish);
    dedup(&mut subscribe);
    Ok(Grant { enclave: enclave.into(), publish, subscribe })
}

fn is_pair(part: &str) -> bool {
    part.strip_prefix("pair_")
        .is_some_and(|i| !i.is_empty() && i.bytes().all(|b| b.is_ascii_digit()))
}

fn dedup(v: &mut Vec<String>) {
    let mut seen = std::collections::BTreeSet::new();
    v.retain(|s| seen.insert(s.clone()));
}

/// The permissions document of `grant`, valid from `not_before` to `not_after` (the
/// enclave certificate's validity, `YYYY-MM-DDThh:mm:ss` in UTC), denying anything else.
pub fn permissions_xml(
    grant: &Grant,
    domains: Domains,
    not_before: &str,
    not_after: &str,
) -> String {
    let topics = |tag: &str, names: &[String]| {
        let mut s = format!("        <{tag}>\n          <topics>\n");
        for n in names {
            s += &format!("            <topic>{}</topic>\n", escape(n));
        }
        s + &format!("          </topics>\n        </{tag}>\n")
    };
    let e = escape(&grant.enclave);
    let mut out = String::from(XML_HEAD);
    out += "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd\">\n";
    out += &format!("  <permissions>\n    <grant name=\"{e}\">\n");
    out += &format!("      <subject_name>CN={e}</subject_name>\n");
    out += &format!(
        "      <validity>\n        <not_before>{not_before}</not_before>\n        <not_after>{not_after}</not_after>\n      </validity>\n"
    );
    out += "      <allow_rule>\n";
    out += &domains.xml("        ");
    out += &topics("publish", &grant.publish);
    out += &topics("subscribe", &grant.subscribe);
    out += "      </allow_rule>\n      <default>DENY</default>\n    </grant>\n  </permissions>\n</dds>\n";
    out
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pipeline_node_may_touch_exactly_its_declared_topics() {
        let g = grant("/fmrl/diagnoser_1", None).unwrap();
        for t in ["rt/fmrl/expert_labels", "rt/fmrl/dataset_edits", "rt/rosout"] {
            assert!(g.publish.iter().any(|p| p == t), "{t} in {:?}", g.publish);
        }
        assert!(!g.publish.iter().any(|p| p == "rt/fmrl/policy_weights"));
        assert!(g.subscribe.iter().any(|p| p == "rt/fmrl/failures"));
        assert!(!g.subscribe.iter().any(|p| p == "rt/fmrl/trajectories"));
        assert!(g.subscribe.iter().any(|p| p == "rq/fmrl/diagnoser_1/set_parametersRequest"));
        assert!(g.publish.iter().any(|p| p == "rr/fmrl/diagnoser_1/set_parametersReply"));
        assert!(!g.subscribe.contains(&"*".to_string()) && !g.publish.contains(&"*".to_string()));
    }

    #[test]
    fn a_pair_node_gets_its_own_pair_and_the_shared_topics_one_level_up() {
        let sim = grant("/fmrl/pair_3/pong_sim", None).unwrap();
        assert!(sim.publish.iter().any(|p| p == "rt/fmrl/pair_3/states"));
        assert!(sim.publish.iter().any(|p| p == "rt/fmrl/trajectories"));
        assert!(sim.subscribe.iter().any(|p| p == "rt/fmrl/pair_3/actions"));
        assert!(!sim.publish.iter().any(|p| p.contains("pair_*")));
        let learner = grant("/fmrl/learner", None).unwrap();
        assert!(learner.subscribe.iter().any(|p| p == "rt/fmrl/expert_labels"));
        assert!(learner.subscribe.iter().any(|p| p == "rq/fmrl/learner/write_reportRequest"));
        let diag = grant("/fmrl/diagnoser_0", None).unwrap();
        assert!(!diag.subscribe.iter().any(|p| p.contains("write_report")));
    }

    #[test]
    fn observers_read_everything_and_write_only_bookkeeping() {
        for enclave in ["/fmrl/recorder", "/fmrl_watch"] {
            let g = grant(enclave, None).unwrap();
            assert!(g.subscribe.contains(&"*".to_string()), "{enclave}");
            assert!(g
                .publish
                .iter()
                .all(|p| BOOKKEEPING_WRITES.contains(&p.as_str()) || p.starts_with("rr/")));
        }
        assert!(grant("/fmrl/player", None).unwrap().publish.contains(&"*".to_string()));
    }

    #[test]
    fn bad_enclaves_and_unknown_kinds_are_refused_with_the_reason() {
        assert_eq!(grant("fmrl/learner", None), Err(GrantError::Enclave("fmrl/learner".into())));
        assert_eq!(grant("/", None), Err(GrantError::Enclave("/".into())));
        assert!(matches!(grant("/fmrl/robot", None), Err(GrantError::Kind { .. })));
        assert!(grant("/fmrl/robot", Some("verifier")).is_ok(), "an explicit kind is taken");
        assert_eq!(kind_of("/fmrl/verifier_12"), Some("verifier"));
        assert_eq!(kind_of("/fmrl/pair_0/policy_actor"), Some("policy_actor"));
        assert_eq!(kind_of("/fmrl/verifier_x"), None);
    }

    #[test]
    fn documents_name_the_subject_domains_and_every_rule() {
        let g = grant("/fmrl/learner", None).unwrap();
        let xml =
            permissions_xml(&g, Domains::One(7), "2026-01-01T00:00:00", "2036-01-01T00:00:00");
        assert!(xml.contains("<subject_name>CN=/fmrl/learner</subject_name>"));
        assert!(xml.contains("<domains><id>7</id></domains>"));
        assert_eq!(xml.matches("<topic>").count(), g.publish.len() + g.subscribe.len());
        assert!(xml.contains("<default>DENY</default>"));
        let gov = governance_xml(Domains::Any);
        assert!(gov.contains("<min>0</min><max>232</max>"));
        assert!(gov.contains("<allow_unauthenticated_participants>false"));
        assert!(gov.contains("<metadata_protection_kind>ENCRYPT"));
    }
}
