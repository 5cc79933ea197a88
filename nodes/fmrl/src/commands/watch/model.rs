//! What `fmrl watch` shows, computed from what it receives and when: no network and no
//! terminal, so it is tested on its own. [`Dashboard::snapshot`] is the one view of it that
//! the screen draws and `--json` prints.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

use fmrl_core::certify::search::Status;
use fmrl_core::certify::{ServeBox, ServeSpace};
use fmrl_core::pong::PongConfig;
use serde::Serialize;

/// Messages counted in a rate are those of the last `RATE_WINDOW`.
pub const RATE_WINDOW: Duration = Duration::from_secs(5);
/// `/rosout` warnings and errors kept, newest last.
pub const WARNINGS_KEPT: usize = 8;
/// Decided boxes kept for the map (the fractions count every box).
pub const MAP_BOXES: usize = 20_000;

/// rcl_interfaces/msg/Log's WARN level.
pub const LOG_WARN: u8 = 30;

/// A message count and the arrival times of the last [`RATE_WINDOW`].
#[derive(Clone, Debug, Default)]
struct Counter {
    total: u64,
    recent: VecDeque<Instant>,
    last: Option<Instant>,
}

impl Counter {
    fn add(&mut self, at: Instant, count: u64) {
        self.total += count;
        self.last = Some(at);
        for _ in 0..count.min(100_000) {
            self.recent.push_back(at);
        }
        self.prune(at);
    }

    fn prune(&mut self, now: Instant) {
        while self.recent.front().is_some_and(|&t| now.saturating_duration_since(t) > RATE_WINDOW) {
            self.recent.pop_front();
        }
    }

    fn rate(&mut self, now: Instant) -> f64 {
        self.prune(now);
        self.recent.len() as f64 / RATE_WINDOW.as_secs_f64()
    }
}

/// The learner's last `pipeline_status`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LearnerStatus {
    /// reinforce, dagger, verify, certify or done.
    pub phase: String,
    /// The current policy version.
    pub policy_version: u64,
    /// DAgger iteration or verification round.
    pub iteration: u32,
    /// |D|.
    pub labels: u64,
    /// REINFORCE's environment ticks.
    pub env_steps: u64,
    /// Validation miss rate of the current policy (NaN before the first validation).
    pub validation_miss_rate: f64,
    /// What the learner waits for.
    pub detail: String,
}

/// One `/rosout` record at WARN or above.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Warning {
    /// WARN, ERROR or FATAL.
    pub level: &'static str,
    /// The logger (the node's dotted name).
    pub logger: String,
    /// The message.
    pub message: String,
}

/// A ROS node seen in the graph.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeRow {
    /// Its fully qualified name.
    pub name: String,
    /// Whether its DDS participant is still discovered.
    pub alive: bool,
    /// Pipeline messages it published that the watch received.
    pub messages: u64,
    /// Of them per second, over the last [`RATE_WINDOW`].
    pub rate_hz: f64,
}

/// A topic's traffic.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicRow {
    /// Its full name.
    pub name: String,
    /// Messages received.
    pub messages: u64,
    /// Of them per second, over the last [`RATE_WINDOW`].
    pub rate_hz: f64,
}

/// The certification of one policy version, as its results arrive.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CertificationView {
    /// The version certified.
    pub policy_version: u64,
    /// Task results taken (the first per task).
    pub results: u64,
    /// Certified, failing and open boxes in them.
    pub certified_boxes: u64,
    /// Boxes holding a missed serve.
    pub failing_boxes: u64,
    /// Boxes left open (each becomes deeper tasks).
    pub open_boxes: u64,
    /// Fraction of the serve space certified so far.
    pub certified_fraction: f64,
    /// Fraction of the serve space in failing boxes so far.
    pub failing_fraction: f64,
}

/// Everything the screen shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Snapshot {
    /// Seconds since the watch started.
    pub watching_s: f64,
    /// The learner's last status, if one came.
    pub status: Option<LearnerStatus>,
    /// Serves whose trajectory the watch received, and the missed among them.
    pub serves: u64,
    /// Missed serves among them.
    pub misses: u64,
    /// The nodes of the graph, by name.
    pub nodes: Vec<NodeRow>,
    /// The pipeline's topics with traffic, by name.
    pub topics: Vec<TopicRow>,
    /// The latest certification, if one began.
    pub certification: Option<CertificationView>,
    /// The last warnings and errors on `/rosout`, newest last.
    pub warnings: Vec<Warning>,
}

/// The certification in progress.
#[derive(Clone, Debug)]
struct Certification {
    view: CertificationView,
    tasks: BTreeSet<u64>,
    boxes: Vec<(ServeBox, Status)>,
}

/// The state of the watch.
#[derive(Debug)]
pub struct Dashboard {
    started: Instant,
    space: ServeSpace,
    status: Option<LearnerStatus>,
    serves: u64,
    misses: u64,
    topics: BTreeMap<String, Counter>,
    producers: BTreeMap<String, Counter>,
    nodes: BTreeMap<String, bool>,
    certification: Option<Certification>,
    warnings: VecDeque<Warning>,
}

/// The node a producer name (`/ns/node` or `/ns/node#2` after restarts) belongs to.
fn node_of(producer: &str) -> &str {
    producer.split_once('#').map_or(producer, |(node, _)| node)
}

impl Dashboard {
    /// An empty dashboard for the game `config`, started at `now`.
    pub fn new(config: &PongConfig, now: Instant) -> Dashboard {
        Dashboard {
            started: now,
            space: ServeSpace::of(config),
            status: None,
            serves: 0,
            misses: 0,
            topics: BTreeMap::new(),
            producers: BTreeMap::new(),
            nodes: BTreeMap::new(),
            certification: None,
            warnings: VecDeque::new(),
        }
    }

    /// `count` messages arrived on `topic` from `producer` (empty when the type has no id).
    pub fn on_message(&mut self, topic: &str, producer: &str, count: u64, now: Instant) {
        self.topics.entry(topic.to_string()).or_default().add(now, count);
        if !producer.is_empty() {
            self.producers.entry(node_of(producer).to_string()).or_default().add(now, count);
        }
    }

    /// The learner's status.
    pub fn on_status(&mut self, status: LearnerStatus) {
        self.status = Some(status);
    }

    /// Trajectories arrived: `serves` of them, `misses` missed.
    pub fn on_serves(&mut self, serves: u64, misses: u64) {
        self.serves += serves;
        self.misses += misses;
    }

    /// A `/rosout` record; kept if WARN or above.
    pub fn on_log(&mut self, level: u8, logger: &str, message: &str) {
        let level = match level {
            l if l >= 50 => "FATAL",
            l if l >= 40 => "ERROR",
            l if l >= LOG_WARN => "WARN",
            _ => return,
        };
        let message = message.lines().next().unwrap_or("").to_string();
        self.warnings.push_back(Warning { level, logger: logger.to_string(), message });
        while self.warnings.len() > WARNINGS_KEPT {
            self.warnings.pop_front();
        }
    }

    /// The graph now: each node's name and whether its participant is alive. Nodes seen before
    /// and missing now stay listed as not alive.
    pub fn on_graph(&mut self, nodes: impl IntoIterator<Item = (String, bool)>) {
        let now: BTreeMap<String, bool> = nodes.into_iter().collect();
        for alive in self.nodes.values_mut() {
            *alive = false;
        }
        for (name, alive) in now {
            *self.nodes.entry(name).or_default() |= alive;
        }
    }

    /// A certification result for `version`'s task `task`: its boxes. A newer version starts
    /// a new certification; a task answered again, or a result for an older version, changes
    /// nothing.
    pub fn on_certification(&mut self, version: u64, task: u64, boxes: &[(ServeBox, Status)]) {
        let current = self.certification.as_ref().map(|c| c.view.policy_version);
        if current.is_some_and(|v| version < v) {
            return;
        }
        if current != Some(version) {
            self.certification = Some(Certification {
                view: CertificationView {
                    policy_version: version,
                    results: 0,
                    certified_boxes: 0,
                    failing_boxes: 0,
                    open_boxes: 0,
                    certified_fraction: 0.0,
                    failing_fraction: 0.0,
                },
                tasks: BTreeSet::new(),
                boxes: Vec::new(),
            });
        }
        let whole = self.space.volume();
        let Some(c) = self.certification.as_mut() else { return };
        if !c.tasks.insert(task) {
            return;
        }
        c.view.results += 1;
        for (b, status) in boxes {
            match status {
                Status::Certified => {
                    c.view.certified_boxes += 1;
                    c.view.certified_fraction += b.volume() / whole;
                }
                Status::Failing => {
                    c.view.failing_boxes += 1;
                    c.view.failing_fraction += b.volume() / whole;
                }
                Status::Open => c.view.open_boxes += 1,
            }
            if *status != Status::Open && c.boxes.len() < MAP_BOXES {
                c.boxes.push((*b, *status));
            }
        }
    }

    /// The decided boxes of the latest certification (at most [`MAP_BOXES`]), for the map.
    pub fn map_boxes(&self) -> &[(ServeBox, Status)] {
        self.certification.as_ref().map_or(&[], |c| &c.boxes)
    }

    /// The serve space the map draws.
    pub fn space(&self) -> &ServeSpace {
        &self.space
    }

    /// What the screen shows at `now`.
    pub fn snapshot(&mut self, now: Instant) -> Snapshot {
        let mut names: BTreeSet<String> = self.nodes.keys().cloned().collect();
        names.extend(self.producers.keys().cloned());
        let nodes = names
            .into_iter()
            .map(|name| {
                let counter = self.producers.get_mut(&name);
                let (messages, rate_hz) = match counter {
                    Some(c) => (c.total, c.rate(now)),
                    None => (0, 0.0),
                };
                let alive = self.nodes.get(&name).copied().unwrap_or(false);
                NodeRow { name, alive, messages, rate_hz }
            })
            .collect();
        let topics = self
            .topics
            .iter_mut()
            .map(|(name, c)| TopicRow {
                name: name.clone(),
                messages: c.total,
                rate_hz: c.rate(now),
            })
            .collect();
        Snapshot {
            watching_s: now.saturating_duration_since(self.started).as_secs_f64(),
            status: self.status.clone(),
            serves: self.serves,
            misses: self.misses,
            nodes,
            topics,
            certification: self.certification.as_ref().map(|c| c.view.clone()),
            warnings: self.warnings.iter().cloned().collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(start: Instant, seconds: f64) -> Instant {
        start + Duration::from_secs_f64(seconds)
    }

    #[test]
    fn rates_count_the_last_window_and_nodes_their_own_messages() {
        let t0 = Instant::now();
        let mut d = Dashboard::new(&PongConfig::default(), t0);
        for i in 0..20 {
            d.on_message(
                "/fmrl/trajectories",
                "/fmrl/pair_0/pong_sim",
                1,
                at(t0, 0.1 * f64::from(i)),
            );
        }
        // A restarted node's messages count for the node.
        d.on_message("/fmrl/trajectories", "/fmrl/pair_0/pong_sim#1", 5, at(t0, 2.0));
        d.on_graph([("/fmrl/pair_0/pong_sim".to_string(), true), ("/fmrl/learner".into(), true)]);
        let s = d.snapshot(at(t0, 2.0));
        assert_eq!(s.topics[0].messages, 25);
        assert!((s.topics[0].rate_hz - 25.0 / RATE_WINDOW.as_secs_f64()).abs() < 1e-9);
        let sim = s.nodes.iter().find(|n| n.name == "/fmrl/pair_0/pong_sim").unwrap();
        assert_eq!((sim.messages, sim.alive), (25, true));
        let learner = s.nodes.iter().find(|n| n.name == "/fmrl/learner").unwrap();
        assert_eq!((learner.messages, learner.rate_hz), (0, 0.0));
        // Later, nothing new: the rate falls to 0 and a node gone from the graph stays listed.
        d.on_graph([("/fmrl/learner".to_string(), true)]);
        let later = d.snapshot(at(t0, 30.0));
        assert_eq!(later.topics[0].rate_hz, 0.0);
        let sim = later.nodes.iter().find(|n| n.name == "/fmrl/pair_0/pong_sim").unwrap();
        assert!(!sim.alive, "gone from the graph");
    }

    #[test]
    fn certification_counts_each_task_once_and_restarts_with_a_new_version() {
        let t0 = Instant::now();
        let mut d = Dashboard::new(&PongConfig::default(), t0);
        let whole = d.space().bounds;
        let mut half = whole;
        half.hi[0] = (whole.lo[0] + whole.hi[0]) / 2.0;
        d.on_certification(3, 1, &[(half, Status::Certified)]);
        d.on_certification(3, 1, &[(half, Status::Certified)]);
        let c = d.snapshot(t0).certification.unwrap();
        assert_eq!((c.results, c.certified_boxes), (1, 1), "the same task twice counts once");
        assert!((c.certified_fraction - 0.5).abs() < 1e-3, "{}", c.certified_fraction);
        d.on_certification(2, 7, &[(whole, Status::Failing)]);
        assert_eq!(d.snapshot(t0).certification.unwrap().failing_boxes, 0, "an older version");
        d.on_certification(4, 1, &[(whole, Status::Open)]);
        let c = d.snapshot(t0).certification.unwrap();
        assert_eq!((c.policy_version, c.results, c.open_boxes, c.certified_boxes), (4, 1, 1, 0));
        assert!(d.map_boxes().is_empty(), "open boxes are not drawn");
    }

    #[test]
    fn only_warnings_and_worse_are_kept_and_only_the_last() {
        let mut d = Dashboard::new(&PongConfig::default(), Instant::now());
        d.on_log(20, "fmrl.learner", "progress");
        for i in 0..(WARNINGS_KEPT + 3) {
            d.on_log(30, "fmrl.learner", &format!("answers missing {i}\nsecond line"));
        }
        d.on_log(40, "fmrl.verifier_0", "refused");
        let w = d.snapshot(Instant::now()).warnings;
        assert_eq!(w.len(), WARNINGS_KEPT);
        assert_eq!(w.last().unwrap().level, "ERROR");
        assert!(w.iter().all(|w| !w.message.contains('\n')));
        assert_eq!(w[0].message, "answers missing 4");
    }
}
