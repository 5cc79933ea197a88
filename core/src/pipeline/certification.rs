//! The learner's side of certification as a pipeline stage: one [`Pool`] per policy version,
//! handed out to verifiers that ask for work. A verifier asks while it holds no task and again
//! after each result; one that holds a task is sent that task again, so a lost answer costs a
//! request period, not a lease. A verifier that restarted (its producer name gains `#n`, see
//! the node layer) gets its old claims taken back. When the budget runs out, waiting tasks are
//! open, and results for claims already out are still taken until their lease ends. The
//! decided leaves tile the serve space, so they are a certificate.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::{Command, Learner, Phase, PipelineError, Topic};
use crate::certify::cert::{policy_id, tally, Certificate, Counts, Fractions, SubjectId};
use crate::certify::pool::{Pool, Refusal, Task, TaskResult};
use crate::certify::search::{
    failing_probes, sort_leaves, still_missed, Leaf, SearchOptions, SearchResult, SearchStats,
};
use crate::certify::serve_failure;
use crate::certify::{ServeBox, ServeSpace};
use crate::delivery::{Arrival, MessageKey};
use crate::policy::ForwardScratch;
use crate::pong::PongConfig;
use crate::trajectory::Trajectory;

/// Settings of the certification stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CertificationConfig {
    /// Wall-clock budget per policy version, seconds; 0 skips the stage.
    pub budget_seconds: f64,
    /// Tasks the serve space is cut into at first (more keep more verifiers busy).
    pub tasks: usize,
    /// A verifier's budget per task, seconds; what it has not decided comes back open and is
    /// cut into deeper tasks.
    pub task_seconds: f64,
    /// Time beyond a task's budget before its claim is handed out again.
    pub lease_margin_seconds: f64,
    /// Open fraction of the serve space a covering certificate may leave.
    pub open_bound: f64,
    /// Certifications at most: after one that finds failing boxes, their missed serves are
    /// diagnosed and DAgger goes on, until a certificate covers the serve space or this many
    /// were made.
    #[serde(default = "default_rounds")]
    pub rounds: usize,
    /// DAgger refits after a certification with failing boxes, at most (at least one): after
    /// each, the failing boxes' serves the refit still misses are diagnosed and fitted again;
    /// once it misses none of them, or after this many, the refit is certified.
    #[serde(default = "default_refits")]
    pub refits: usize,
    /// The box of the serve space to certify (`None`: all of it); fractions are of its volume.
    #[serde(default)]
    pub region: Option<ServeBox>,
}

fn default_rounds() -> usize {
    CertificationConfig::default().rounds
}

fn default_refits() -> usize {
    CertificationConfig::default().refits
}

/// Serves of a certificate's failing boxes replayed after each refit, at most
/// ([`failing_probes`]): a poor policy fails in thousands of boxes, and the replay is the
/// learner's own work.
pub const REFIT_PROBES: usize = 16_384;

impl Default for CertificationConfig {
    fn default() -> Self {
        CertificationConfig {
            budget_seconds: 300.0,
            tasks: 64,
            task_seconds: 20.0,
            lease_margin_seconds: 10.0,
            open_bound: 1e-6,
            rounds: 3,
            refits: 5,
            region: None,
        }
    }
}

impl CertificationConfig {
    /// The box certified in the game `pong`.
    pub fn region_in(&self, pong: &PongConfig) -> ServeBox {
        self.region.unwrap_or(ServeSpace::of(pong).bounds)
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |v: f64| v.is_finite() && v >= 0.0;
        if !finite(self.budget_seconds) || !finite(self.lease_margin_seconds) {
            return Err("certification budget and lease margin must be finite and >= 0".into());
        }
        if !(self.task_seconds.is_finite() && self.task_seconds > 0.0) {
            return Err("certification task_seconds must be finite and > 0".into());
        }
        if self.tasks == 0 || self.rounds == 0 || self.refits == 0 {
            return Err("certification tasks, rounds and refits must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.open_bound) {
            return Err("certification open_bound must lie in [0, 1]".into());
        }
        Ok(())
    }
}

/// A task for one verifier.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    /// The task.
    pub task: Task,
    /// The verifier's producer name.
    pub worker: String,
    /// Its budget, seconds.
    pub time_limit_seconds: f64,
}

/// What a finished (or running) certification amounts to.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CertificationSummary {
    /// The certified policy version.
    pub policy_version: u64,
    /// Boxes per status.
    pub counts: Counts,
    /// Fractions of the certified region (the serve space unless the config names a box) per
    /// status; they add up to 1 when finished.
    pub fractions: Fractions,
    /// Whether the certificate covers the serve space: nothing failing, at most the open bound.
    pub covers: bool,
    /// Results taken, and refused (late, doubled or invalid).
    pub results: u64,
    /// Results refused.
    pub refused: u64,
    /// Claims handed out again after a lease ran out or a verifier restarted.
    pub reclaimed: u64,
    /// Tasks left open when the budget ran out.
    pub abandoned: u64,
    /// Sum of the verifiers' counters (seconds: the stage's wall time).
    pub stats: SearchStats,
}

impl CertificationSummary {
    /// Whether this certificate is better than `other`: it covers the serve space where the
    /// other does not, or less of it fails, or (failing as much) more of it is certified.
    pub fn better_than(&self, other: &CertificationSummary) -> bool {
        let (a, b) = (&self.fractions, &other.fractions);
        if self.covers != other.covers {
            return self.covers;
        }
        if a.failing != b.failing {
            return a.failing < b.failing;
        }
        a.certified > b.certified
    }
}

/// The certification of one policy version.
#[derive(Clone, Debug)]
pub struct Stage {
    pool: Pool,
    config: CertificationConfig,
    started: Instant,
    deadline: Instant,
    /// Per verifier (its name without the incarnation), the producer name it last used.
    workers: BTreeMap<String, String>,
    summary: CertificationSummary,
}

/// A producer name split into the node's name and its incarnation (`/fmrl/verifier_1#2`).
fn incarnation_of(producer: &str) -> (&str, u32) {
    match producer.rsplit_once('#') {
        Some((name, n)) => n.parse().map_or((producer, 0), |n| (name, n)),
        None => (producer, 0),
    }
}

impl Stage {
    /// Certification of `version` over the serve space of `pong`, starting at `now`.
    pub fn new(
        pong: &PongConfig,
        version: u64,
        config: &CertificationConfig,
        now: Instant,
    ) -> Stage {
        let lease = Duration::from_secs_f64(config.task_seconds + config.lease_margin_seconds);
        let max_depth = SearchOptions::default().max_depth;
        let pool = Pool::new(pong, version, config.region_in(pong), config.tasks, lease, max_depth);
        Stage {
            pool,
            config: config.clone(),
            started: now,
            deadline: now + Duration::from_secs_f64(config.budget_seconds),
            workers: BTreeMap::new(),
            summary: CertificationSummary { policy_version: version, ..Default::default() },
        }
    }

    /// The certified version.
    pub fn version(&self) -> u64 {
        self.pool.version()
    }

    /// Notes `producer` and takes back the claims of an earlier incarnation of it.
    fn note_worker(&mut self, producer: &str) {
        let (name, incarnation) = incarnation_of(producer);
        let known = self.workers.get(name).cloned();
        if let Some(previous) = known.filter(|p| p != producer) {
            if incarnation_of(&previous).1 > incarnation {
                return; // an old incarnation's message, delivered late
            }
            self.summary.reclaimed += self.pool.release(&previous) as u64;
        }
        self.workers.insert(name.to_string(), producer.to_string());
    }

    /// A request from the verifier `producer` that holds weights up to `held`: the task to send
    /// it, if any (the one it holds, or a new one while the budget lasts).
    pub fn on_request(&mut self, producer: &str, held: u64, now: Instant) -> Option<Assignment> {
        self.note_worker(producer);
        if held < self.version() {
            return None;
        }
        self.on_tick(now);
        let task = match self.pool.claimed_by(producer) {
            Some(task) => task,
            None if now < self.deadline => self.pool.claim(producer, now)?,
            None => return None,
        };
        let left = self.deadline.saturating_duration_since(now).as_secs_f64();
        let time_limit_seconds = self.config.task_seconds.min(left.max(1.0));
        Some(Assignment { task, worker: producer.to_string(), time_limit_seconds })
    }

    /// A verifier's result; the open leaves it made into new tasks, or why it was refused.
    pub fn on_result(
        &mut self,
        producer: &str,
        result: TaskResult,
        stats: &SearchStats,
        now: Instant,
    ) -> Result<usize, Refusal> {
        self.note_worker(producer);
        let taken = self.pool.complete(result);
        match &taken {
            Ok(_) => {
                self.summary.results += 1;
                self.summary.stats.boxes_tried += stats.boxes_tried;
                self.summary.stats.bound_passes += stats.bound_passes;
                self.summary.stats.replays += stats.replays;
            }
            Err(_) => self.summary.refused += 1,
        }
        self.on_tick(now);
        taken
    }

    /// Hands out again the claims whose lease ran out; past the budget, abandons what waits.
    pub fn on_tick(&mut self, now: Instant) {
        self.summary.reclaimed += self.pool.reclaim_expired(now) as u64;
        if now >= self.deadline {
            self.summary.abandoned += self.pool.abandon_waiting() as u64;
            self.summary.stats.timed_out |= self.summary.abandoned > 0;
        }
    }

    /// Tasks waiting and claimed.
    pub fn outstanding(&self) -> (usize, usize) {
        self.pool.outstanding()
    }

    /// Whether every box is decided.
    pub fn finished(&self) -> bool {
        self.pool.finished()
    }

    /// The leaves decided so far.
    pub fn leaves(&self) -> &[Leaf] {
        self.pool.leaves()
    }

    /// The figures so far, at `now`.
    pub fn summary(&self, pong: &PongConfig, now: Instant) -> CertificationSummary {
        let region = self.config.region_in(pong);
        let (counts, fractions) =
            tally(&region, self.leaves().iter().map(|l| (&l.serves, l.status)));
        // Finished, the leaves tile the region: nothing failing leaves certified and open. Only
        // a certificate of the whole serve space covers it.
        let whole = region == ServeSpace::of(pong).bounds;
        let covers = whole
            && self.finished()
            && counts.failing == 0
            && fractions.open <= self.config.open_bound;
        let mut summary = self.summary.clone();
        summary.counts = counts;
        summary.fractions = fractions;
        summary.covers = covers;
        summary.stats.seconds = now.saturating_duration_since(self.started).as_secs_f64();
        summary
    }

    /// The missed serves of the failing boxes so far, the largest box's first.
    pub fn missed_serves(&self) -> Vec<[f32; 4]> {
        crate::certify::search::missed_serves(self.leaves())
    }

    /// The certificate of the stage's leaves for `subject` (the policy of the stage's version).
    pub fn certificate(&self, pong: &PongConfig, subject: SubjectId, now: Instant) -> Certificate {
        let mut leaves = self.leaves().to_vec();
        sort_leaves(&mut leaves);
        let stats = self.summary(pong, now).stats;
        let region = self.config.region_in(pong);
        let options = SearchOptions { threads: 1, ..SearchOptions::default() };
        let result = SearchResult { leaves, stats };
        Certificate::new(subject, pong, &region, &options, &result)
    }
}

/// The learner in its certification phase. The stage begins at the first request or clock
/// tick of the phase, so its budget counts from then.
impl Learner {
    /// Verification is over: certify the final policy, or finish if certification is off.
    pub(super) fn end_verification(&mut self) -> Vec<Command> {
        for labels in std::mem::take(&mut self.held_labels) {
            self.join_late(&labels);
        }
        if self.config.certification.budget_seconds > 0.0 {
            self.phase = Phase::Certify;
            vec![Command::PublishStatus]
        } else {
            self.finish()
        }
    }

    /// Names the learner's own messages (the failure events of failing serves): the node's
    /// producer name.
    pub fn set_producer(&mut self, producer: &str) {
        self.producer = producer.to_string();
    }

    /// The stage of the current version, begun at `now` if it is new.
    fn stage(&mut self, now: Instant) -> &mut Stage {
        let version = self.policy.version;
        if self.certification.as_ref().is_none_or(|s| s.version() != version) {
            let stage = Stage::new(&self.pong, version, &self.config.certification, now);
            self.report.certifications.push(stage.summary(&self.pong, now));
            self.certification = Some(stage);
        }
        self.certification.as_mut().expect("just made")
    }

    /// A verifier's request (keyed by its message id, whose producer names the verifier) with
    /// the newest policy version it holds.
    pub fn on_certification_request(
        &mut self,
        key: &MessageKey,
        held: u64,
        now: Instant,
    ) -> Result<Vec<Command>, PipelineError> {
        if self.requests.accept(key) == Arrival::Duplicate {
            self.report.duplicates += 1;
            return Ok(Vec::new());
        }
        if self.phase != Phase::Certify {
            return Ok(Vec::new());
        }
        let assignment = self.stage(now).on_request(&key.producer, held, now);
        let mut commands: Vec<Command> = assignment.map(Command::SendTask).into_iter().collect();
        commands.extend(self.close_certification_if_done(now));
        Ok(commands)
    }

    /// A verifier's partition of its task (keyed by its message id), with its counters. The
    /// verifier is sent its next task.
    pub fn on_certification_result(
        &mut self,
        key: &MessageKey,
        result: TaskResult,
        stats: &SearchStats,
        now: Instant,
    ) -> Result<Vec<Command>, PipelineError> {
        if !self.fresh_answer(Topic::Results, key, None) {
            return Ok(Vec::new());
        }
        if self.phase != Phase::Certify || result.version != self.policy.version {
            self.report.late_answers += 1;
            return Ok(Vec::new());
        }
        let version = result.version;
        let stage = self.stage(now);
        // A refused result (late, doubled or invalid) is reported; its verifier asks again.
        stage.on_result(&key.producer, result, stats, now)?;
        let next = stage.on_request(&key.producer, version, now);
        let mut commands: Vec<Command> = next.map(Command::SendTask).into_iter().collect();
        commands.extend(self.close_certification_if_done(now));
        Ok(commands)
    }

    /// The clock: claims whose lease ran out are handed out again, and the stage ends when
    /// everything is decided or its budget is spent.
    pub fn on_clock(&mut self, now: Instant) -> Vec<Command> {
        if self.phase != Phase::Certify {
            return Vec::new();
        }
        self.stage(now).on_tick(now);
        self.close_certification_if_done(now)
    }

    fn close_certification_if_done(&mut self, now: Instant) -> Vec<Command> {
        let Some(stage) = &self.certification else { return Vec::new() };
        let summary = stage.summary(&self.pong, now);
        let finished = stage.finished();
        if let Some(last) = self.report.certifications.last_mut() {
            *last = summary.clone();
        }
        if !finished {
            return Vec::new();
        }
        if self.best_certified.as_ref().is_none_or(|(_, _, best)| summary.better_than(best)) {
            self.best_certified = Some((self.policy.clone(), stage.clone(), summary.clone()));
        }
        let made = self.report.certifications.len();
        let last = made >= self.config.certification.rounds || self.config.certify_only;
        if summary.covers || stage.missed_serves().is_empty() || last {
            // The run ends with the best certified policy: a later one that certified worse
            // does not replace it.
            if let Some((policy, stage, _)) = self.best_certified.take() {
                if policy.version != self.policy.version {
                    self.policy = policy;
                    self.certification = Some(stage);
                    // The final validation describes the policy the run ends with.
                    self.report.final_validation = self.validate(&self.policy.clone()).ok();
                }
            }
            self.report.certified_version = Some(self.policy.version);
            return self.finish();
        }
        // Failing boxes: their missed serves are this version's failures, diagnosed like
        // missed rollouts, and DAgger goes on from this version, refitting while the refit
        // still misses serves of these boxes.
        self.certificate_probes = failing_probes(stage.leaves(), REFIT_PROBES);
        self.refits_left = self.config.certification.refits;
        // The certified version misses serves: it is no longer a candidate to hand on, however
        // it validated, or the next certification would be spent on it again.
        self.best = None;
        self.phase = Phase::Dagger;
        vec![Command::PublishFailures(self.certificate_failures())]
    }

    /// The serves of the last certificate's failing boxes that the current version misses, as
    /// many as a DAgger iteration collects, as its failures to diagnose. The version has played
    /// its serves: the iteration closes once these are diagnosed.
    pub(super) fn certificate_failures(&mut self) -> Vec<(MessageKey, Trajectory)> {
        let limit = self.config.dagger.failures_per_iteration;
        let missed = still_missed(&self.pong, &self.policy, &self.certificate_probes, limit);
        let mut scratch = ForwardScratch::default();
        let mut failures = Vec::new();
        for serve in &missed {
            let key = MessageKey::new(self.producer.clone(), self.failures_published);
            let id = self.failures_published;
            let Some(t) = serve_failure(&self.pong, &self.policy, serve, id, &mut scratch) else {
                continue; // the batched replay and this one disagree: nothing to diagnose
            };
            self.failures_published += 1;
            self.misses_at_version.insert(key.clone());
            failures.push((key, t));
        }
        self.report.failures_seen += failures.len() as u64;
        self.serves_at_version = self.config.dagger.max_serves_per_iteration;
        self.missed_serves_at_version = 0;
        failures
    }

    /// The certificate of the last policy certified, once certification has begun.
    pub fn certificate(&self, now: Instant) -> Option<Certificate> {
        let stage = self.certification.as_ref().filter(|s| s.version() == self.policy.version)?;
        Some(stage.certificate(&self.pong, policy_id(&self.policy), now))
    }

    pub(super) fn certification_waiting_for(&self) -> String {
        match &self.certification {
            None => format!("version {}: certification not begun", self.policy.version),
            Some(stage) => {
                let (waiting, claimed) = stage.outstanding();
                format!(
                    "version {}: {waiting} boxes waiting, {claimed} with verifiers",
                    stage.version()
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::check::{check, Checked};
    use crate::certify::pool::halves;
    use crate::certify::prove::Subject;
    use crate::certify::search::{certify_region, Status};

    fn config(budget_seconds: f64) -> CertificationConfig {
        CertificationConfig { budget_seconds, tasks: 8, task_seconds: 1.0, ..Default::default() }
    }

    #[test]
    fn a_verifier_is_sent_the_task_it_holds_and_nothing_before_it_has_the_weights() {
        let pong = PongConfig::default();
        let now = Instant::now();
        let mut stage = Stage::new(&pong, 4, &config(60.0), now);
        assert_eq!(stage.on_request("/fmrl/verifier_0", 3, now), None, "no weights of version 4");
        let first = stage.on_request("/fmrl/verifier_0", 4, now).expect("a task");
        let again = stage.on_request("/fmrl/verifier_0", 4, now).expect("the same task");
        assert_eq!(first.task, again.task);
        assert_eq!(first.time_limit_seconds, 1.0);
        let other = stage.on_request("/fmrl/verifier_1", 4, now).expect("a task");
        assert_ne!(other.task.id, first.task.id);
    }

    #[test]
    fn a_restarted_verifier_loses_its_claims_and_a_late_message_of_its_past_changes_nothing() {
        let pong = PongConfig::default();
        let now = Instant::now();
        let mut stage = Stage::new(&pong, 1, &config(60.0), now);
        let lost = stage.on_request("/v", 1, now).expect("a task");
        let taken = stage.on_request("/v#1", 1, now).expect("a task");
        assert_eq!(taken.task, lost.task, "the released task is the largest waiting again");
        assert_eq!(stage.summary(&pong, now).reclaimed, 1);
        // The old incarnation's result still counts (it is a valid partition), but its
        // request does not take the new incarnation's claim away.
        let result = halves(&lost.task, Status::Certified, Status::Certified);
        assert_eq!(stage.on_result("/v", result, &SearchStats::default(), now), Ok(0));
        assert!(stage.on_request("/v", 1, now).is_some());
        assert_eq!(stage.summary(&pong, now).reclaimed, 1);
        let late = halves(&taken.task, Status::Certified, Status::Certified);
        let refused = stage.on_result("/v#1", late, &SearchStats::default(), now);
        assert_eq!(refused, Err(Refusal::AlreadyDecided(lost.task.id)));
        assert_eq!(stage.summary(&pong, now).refused, 1);
    }

    /// A region of one landing band, which the stage cuts into exactly its `tasks` tasks.
    fn one_band(pong: &PongConfig) -> ServeBox {
        crate::certify::ball::band_boxes(pong, &ServeSpace::of(pong).bounds)[0].1
    }

    #[test]
    fn a_certified_region_is_not_a_covered_serve_space() {
        let pong = PongConfig::default();
        let now = Instant::now();
        let config = CertificationConfig { region: Some(one_band(&pong)), ..config(60.0) };
        let mut stage = Stage::new(&pong, 0, &config, now);
        while let Some(a) = stage.on_request("/v", 0, now) {
            let answer = halves(&a.task, Status::Certified, Status::Certified);
            stage.on_result("/v", answer, &SearchStats::default(), now).expect("taken");
        }
        assert!(stage.finished());
        let s = stage.summary(&pong, now);
        assert!((s.fractions.certified - 1.0).abs() < 1e-12 && !s.covers, "{s:?}");
    }

    #[test]
    fn past_the_budget_what_waits_is_open_and_claims_out_are_still_taken() {
        let pong = PongConfig::default();
        let t0 = Instant::now();
        let region = one_band(&pong);
        let config = CertificationConfig { region: Some(region), ..config(5.0) };
        let mut stage = Stage::new(&pong, 0, &config, t0);
        let held = stage.on_request("/a", 0, t0).expect("a task");
        let failing = stage.on_request("/b", 0, t0).expect("a task");
        let failed = halves(&failing.task, Status::Failing, Status::Certified);
        assert_eq!(stage.on_result("/b", failed, &SearchStats::default(), t0), Ok(0));
        let late = t0 + Duration::from_secs(6);
        assert_eq!(stage.on_request("/b", 0, late), None, "nothing new past the budget");
        assert!(!stage.finished(), "the claim of /a is still out");
        let result = halves(&held.task, Status::Certified, Status::Open);
        stage.on_result("/a", result, &SearchStats::default(), late).expect("taken");
        assert!(stage.finished());
        let s = stage.summary(&pong, late);
        assert!(!s.covers);
        assert_eq!(s.counts.failing, 1);
        let cert = stage.certificate(&pong, crate::certify::cert::SubjectId::Oracle, late);
        let wire = |v: [f32; 4]| v.map(f64::from);
        assert_eq!(
            [cert.header.region.lo, cert.header.region.hi],
            [wire(region.lo), wire(region.hi)]
        );
        assert_eq!(stage.missed_serves().len(), 1);
        let f = s.fractions;
        assert!((f.certified + f.failing + f.open - 1.0).abs() < 1e-12, "{f:?}");
        // The six tasks waiting at the deadline and the open half of /a's answer.
        assert!(f.open > 0.5 && s.abandoned == 7, "{s:?}");
    }

    /// Two workers run the real prover for the oracle within a short budget; the leaves tile
    /// the serve space and the certificate they make passes the independent checker.
    #[test]
    fn workers_running_the_prover_make_a_certificate_the_checker_accepts() {
        let pong = PongConfig::default();
        let t0 = Instant::now();
        let mut stage = Stage::new(&pong, 0, &config(3.0), t0);
        let options = SearchOptions { threads: 1, ..SearchOptions::default() };
        let mut turn = 0;
        while !stage.finished() {
            let worker = ["/a", "/b"][turn % 2];
            turn += 1;
            let now = Instant::now();
            let Some(a) = stage.on_request(worker, 0, now) else {
                stage.on_tick(now);
                continue;
            };
            let task_options =
                SearchOptions { time_limit_seconds: Some(a.time_limit_seconds), ..options.clone() };
            let run =
                certify_region(&pong, &Subject::Oracle, &a.task.serves, &task_options, &|_| {});
            let result = TaskResult { id: a.task.id, version: 0, leaves: run.leaves };
            stage.on_result(worker, result, &run.stats, Instant::now()).expect("a partition");
            assert!(turn < 10_000, "the stage ends");
        }
        let s = stage.summary(&pong, Instant::now());
        assert!(s.fractions.certified > 0.0 && s.counts.failing == 0, "{s:?}");
        let cert = stage.certificate(&pong, SubjectId::Oracle, Instant::now());
        let report = check(&cert, &Checked::Oracle).expect("the checker accepts it");
        assert_eq!(report.boxes, s.counts.total());
        assert!(report.whole_serve_space);
    }
}
