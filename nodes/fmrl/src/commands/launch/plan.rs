//! Which processes make up the pipeline and with which `--ros-args`: pure, so the layout of
//! names, namespaces, remaps and work shares is tested without starting anything.

use fmrl_node::topics;
use std::path::{Path, PathBuf};

/// Every node binary: the pipeline's, then the recorder and the player.
pub const NODE_BINARIES: [&str; 7] =
    ["pong_sim", "policy_actor", "learner", "diagnoser", "verifier", "recorder", "player"];

/// The node binaries the pipeline's work is shared among (the recorder is started on its own).
pub const PIPELINE_NODES: &[&str] = NODE_BINARIES.split_at(5).0;

/// Topics every simulator/actor pair shares with the rest of the pipeline (a pair's own
/// `states`, `actions` and `view` stay in its namespace).
const SHARED_PAIR_TOPICS: [&str; 4] = [
    topics::TRAJECTORIES.name,
    topics::FAILURES.name,
    topics::PIPELINE_STATUS.name,
    topics::POLICY_WEIGHTS.name,
];

/// How many of each node.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Namespace of the pipeline, e.g. `/fmrl`.
    pub namespace: String,
    /// Simulator/actor pairs.
    pub pairs: usize,
    /// Diagnosers sharing the failures.
    pub diagnosers: usize,
    /// Verifiers sharing the queries.
    pub verifiers: usize,
    /// Where the recorder writes the bag (None: no recorder).
    pub bag: Option<PathBuf>,
}

/// One process to run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProcessSpec {
    /// Fully qualified node name, e.g. `/fmrl/diagnoser_1`.
    pub node: String,
    /// The binary, e.g. `diagnoser`.
    pub binary: &'static str,
    /// Its command line.
    pub args: Vec<String>,
}

impl ProcessSpec {
    /// A file-name-safe form of the node name, for log files.
    pub fn log_name(&self) -> String {
        self.node.trim_start_matches('/').replace('/', ".")
    }
}

/// Why a layout or an override was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PlanError {
    /// The namespace is not an absolute ROS name.
    #[error("namespace '{0}' must be absolute and made of letters, digits and '_' (e.g. /fmrl)")]
    Namespace(String),
    /// A count of zero.
    #[error("at least one {0} is needed")]
    Zero(&'static str),
    /// An `--only` kind that is not a node kind of the pipeline.
    #[error("--only '{0}' is not a node kind (learner, pong_sim, policy_actor, diagnoser, verifier, recorder)")]
    Only(String),
    /// An `--only` that leaves nothing to run on this host.
    #[error("--only {0:?} leaves no node to run (is the recorder off with --no-record?)")]
    NothingSelected(Vec<String>),
    /// A `--set` that is not `NODE:NAME=VALUE`.
    #[error("'{0}' is not NODE:NAME=VALUE with NODE one of learner, pong_sim, policy_actor, diagnoser, verifier, recorder")]
    Override(String),
}

/// A parameter override for every node of one binary (`learner:reinforce_steps=1000000`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Override {
    /// The binary.
    pub binary: String,
    /// `name:=value` as `-p` takes it.
    pub assignment: String,
}

/// Parses `NODE:NAME=VALUE`.
pub fn parse_override(text: &str) -> Result<Override, PlanError> {
    let bad = || PlanError::Override(text.into());
    let (binary, rest) = text.split_once(':').ok_or_else(bad)?;
    let (name, value) = rest.split_once('=').ok_or_else(bad)?;
    if !PIPELINE_NODES.contains(&binary) || name.is_empty() || value.is_empty() {
        return Err(bad());
    }
    Ok(Override { binary: binary.into(), assignment: format!("{name}:={value}") })
}

/// The processes of the node kinds in `only` (all of them when `only` is empty): the share of
/// the pipeline one host runs when its nodes are spread over several machines.
pub fn select(specs: Vec<ProcessSpec>, only: &[String]) -> Result<Vec<ProcessSpec>, PlanError> {
    if only.is_empty() {
        return Ok(specs);
    }
    if let Some(bad) =
        only.iter().find(|k| !PIPELINE_NODES.contains(&k.as_str()) && k.as_str() != "recorder")
    {
        return Err(PlanError::Only(bad.clone()));
    }
    let chosen: Vec<ProcessSpec> =
        specs.into_iter().filter(|s| only.iter().any(|k| k == s.binary)).collect();
    if chosen.is_empty() {
        return Err(PlanError::NothingSelected(only.to_vec()));
    }
    Ok(chosen)
}

fn valid_namespace(ns: &str) -> bool {
    ns.starts_with('/')
        && ns.len() > 1
        && !ns.ends_with('/')
        && ns[1..].split('/').all(|part| {
            !part.is_empty()
                && !part.starts_with(|c: char| c.is_ascii_digit())
                && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        })
}

/// The processes of `layout`, each reading `params_file` and then `overrides`; `output_dir` is
/// where the learner writes its results. The recorder, if any, comes first (so it is up before
/// the data flows), then the learner.
pub fn plan(
    layout: &Layout,
    params_file: &Path,
    output_dir: &Path,
    overrides: &[Override],
) -> Result<Vec<ProcessSpec>, PlanError> {
    if !valid_namespace(&layout.namespace) {
        return Err(PlanError::Namespace(layout.namespace.clone()));
    }
    for (n, what) in [
        (layout.pairs, "simulator/actor pair"),
        (layout.diagnosers, "diagnoser"),
        (layout.verifiers, "verifier"),
    ] {
        if n == 0 {
            return Err(PlanError::Zero(what));
        }
    }
    let ns = layout.namespace.as_str();
    let spec = |binary: &'static str, namespace: &str, name: &str, extra: Vec<String>| {
        let mut args = vec![
            "--ros-args".to_string(),
            "-r".into(),
            format!("__ns:={namespace}"),
            "-r".into(),
            format!("__node:={name}"),
            // Its DDS Security enclave, used when ROS_SECURITY_ENABLE=true.
            "-e".into(),
            format!("{namespace}/{name}"),
            "--params-file".into(),
            params_file.display().to_string(),
        ];
        args.extend(extra);
        for o in overrides.iter().filter(|o| o.binary == binary) {
            args.push("-p".into());
            args.push(o.assignment.clone());
        }
        ProcessSpec { node: format!("{namespace}/{name}"), binary, args }
    };
    let p = |assignment: String| vec!["-p".to_string(), assignment];
    let mut out = Vec::new();
    if let Some(bag) = &layout.bag {
        let mut args = p(format!("output:={}", bag.display()));
        args.extend(p(format!("pipeline_namespace:={ns}")));
        args.extend(p(format!("pairs:={}", layout.pairs)));
        out.push(spec("recorder", ns, "recorder", args));
    }
    out.push(spec(
        "learner",
        ns,
        "learner",
        p(format!("output_dir:={}", PathBuf::from(output_dir).display())),
    ));
    for i in 0..layout.pairs {
        let pair_ns = format!("{ns}/pair_{i}");
        let mut shared = Vec::new();
        for topic in SHARED_PAIR_TOPICS {
            shared.push("-r".to_string());
            shared.push(format!("{topic}:={ns}/{topic}"));
        }
        // Each pair plays its own serves and draws its own exploration noise.
        let mut sim = shared.clone();
        sim.extend(p(format!("seed:={}", 1000 + i)));
        out.push(spec("pong_sim", &pair_ns, "pong_sim", sim));
        let mut actor = shared;
        actor.extend(p(format!("seed:={i}")));
        out.push(spec("policy_actor", &pair_ns, "policy_actor", actor));
    }
    for (binary, count) in [("diagnoser", layout.diagnosers), ("verifier", layout.verifiers)] {
        for k in 0..count {
            let mut share = p(format!("worker_index:={k}"));
            share.extend(p(format!("workers:={count}")));
            out.push(spec(binary, ns, &format!("{binary}_{k}"), share));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout { namespace: "/fmrl".into(), pairs: 2, diagnosers: 2, verifiers: 3, bag: None }
    }

    #[test]
    fn every_node_gets_a_unique_name_and_its_share() {
        let o = vec![parse_override("verifier:eta=0.02").unwrap()];
        let specs = plan(&layout(), Path::new("p.yaml"), Path::new("out"), &o).unwrap();
        assert_eq!(specs.len(), 1 + 2 * 2 + 2 + 3);
        assert_eq!(specs[0].binary, "learner");
        let recorded = Layout { bag: Some("out/bag".into()), ..layout() };
        let with_bag = plan(&recorded, Path::new("p.yaml"), Path::new("out"), &o).unwrap();
        assert_eq!(with_bag[0].binary, "recorder");
        assert!(with_bag[0]
            .args
            .join(" ")
            .contains("-p output:=out/bag -p pipeline_namespace:=/fmrl -p pairs:=2"));
        let mut names: Vec<&str> = specs.iter().map(|s| s.node.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), specs.len(), "node names are unique");
        let v2 = specs.iter().find(|s| s.node == "/fmrl/verifier_2").unwrap();
        let joined = v2.args.join(" ");
        assert!(joined.contains("-p worker_index:=2 -p workers:=3"), "{joined}");
        assert!(joined.ends_with("-p eta:=0.02"), "overrides come last: {joined}");
        let sim1 = specs.iter().find(|s| s.node == "/fmrl/pair_1/pong_sim").unwrap();
        let joined = sim1.args.join(" ");
        assert!(joined.contains("-r failures:=/fmrl/failures"), "{joined}");
        assert!(!joined.contains("states:="), "a pair's control loop stays private: {joined}");
        assert!(!joined.contains("eta"), "verifier overrides only reach verifiers");
        assert_eq!(sim1.log_name(), "fmrl.pair_1.pong_sim");
    }

    #[test]
    fn a_host_runs_only_the_kinds_it_is_given() {
        let recorded = Layout { bag: Some("out/bag".into()), ..layout() };
        let all = plan(&recorded, Path::new("p.yaml"), Path::new("out"), &[]).unwrap();
        let kinds = |v: &[ProcessSpec]| v.iter().map(|s| s.binary).collect::<Vec<_>>();
        let sims = select(all.clone(), &["pong_sim".into(), "recorder".into()]).unwrap();
        assert_eq!(kinds(&sims), ["recorder", "pong_sim", "pong_sim"]);
        assert_eq!(select(all.clone(), &[]).unwrap(), all, "no --only: every node");
        assert_eq!(select(all.clone(), &["robot".into()]), Err(PlanError::Only("robot".into())));
        let unrecorded = plan(&layout(), Path::new("p.yaml"), Path::new("out"), &[]).unwrap();
        assert!(matches!(
            select(unrecorded, &["recorder".into()]),
            Err(PlanError::NothingSelected(_))
        ));
    }

    #[test]
    fn bad_layouts_and_overrides_are_refused() {
        let bad_ns = Layout { namespace: "fmrl".into(), ..layout() };
        assert!(matches!(
            plan(&bad_ns, Path::new("p"), Path::new("o"), &[]),
            Err(PlanError::Namespace(_))
        ));
        let none = Layout { diagnosers: 0, ..layout() };
        assert_eq!(
            plan(&none, Path::new("p"), Path::new("o"), &[]),
            Err(PlanError::Zero("diagnoser"))
        );
        for text in ["learner", "learner:x", "nobody:x=1", "learner:=1", "learner:x="] {
            assert!(parse_override(text).is_err(), "{text}");
        }
        assert_eq!(parse_override("learner:a=b=c").unwrap().assignment, "a:=b=c");
    }
}
