//! Branch and bound over the serve space: boxes are tried, labelled or cut in two, by a pool
//! of threads sharing one queue of boxes, largest first, so that a run cut short by its time
//! limit has decided the boxes that weigh most.
//!
//! Proof attempts on boxes much larger than any the controller's proofs can cover are nearly
//! always refused, and cost about as much as one that succeeds. The run keeps an [`Outlook`]:
//! per size class (the spread of the box's landing points, in half octaves), how many attempts
//! succeeded and failed. A box of a class that has failed often and almost never succeeded is
//! cut without an attempt. This only orders work: a box is certified by a proof alone.

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::policy::Policy;
use crate::pong::{Action, PongConfig};

use super::ball::band_boxes;
use super::prove::{
    attempt, find_miss, probes, split_dimension, Proof, ProofLimits, ReplayScratch, Subject,
    Workspace,
};
use super::{ServeBox, ServeSpace};

/// How a box of the certificate is labelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every serve of the box is returned.
    Certified,
    /// The box holds a serve that is missed (recorded with it).
    Failing,
    /// Not decided.
    Open,
}

/// One box of the final partition.
#[derive(Clone, Debug, PartialEq)]
pub struct Leaf {
    /// The serves.
    pub serves: ServeBox,
    /// The label.
    pub status: Status,
    /// For a failing box, a serve that is missed.
    pub missed: Option<[f32; 4]>,
    /// For a certified box, the proof.
    pub proof: Option<Proof>,
    /// Number of cuts from `S` (landing bands not counted).
    pub depth: u32,
}

/// Settings of a certification run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchOptions {
    /// Worker threads.
    pub threads: usize,
    /// Wall-clock budget in seconds; boxes not decided by then are open.
    pub time_limit_seconds: Option<f64>,
    /// A box this many cuts deep that is neither certified nor shown to fail is open.
    pub max_depth: u32,
    /// A box at least this many cuts deep holding a missed serve is labelled failing (shallower
    /// ones are cut further, to narrow the failing region down, while the time limit lasts).
    pub failing_depth: u32,
    /// Most paddle spans per proof attempt.
    pub max_spans: usize,
    /// Width down to which a paddle span with several possible actions is halved.
    pub paddle_resolution: f32,
    /// Whether proofs track the paddle relative to the landing point ([`super::relational`])
    /// rather than as positions ([`super::prove::attempt`]). Certificates written before the
    /// relational method existed lack the field and were made without it.
    #[serde(default)]
    pub relational: bool,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            time_limit_seconds: None,
            max_depth: 44,
            failing_depth: 24,
            max_spans: ProofLimits::for_game(&PongConfig::default()).max_spans,
            paddle_resolution: ProofLimits::for_game(&PongConfig::default()).paddle_resolution,
            relational: true,
        }
    }
}

/// Counters of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SearchStats {
    /// Boxes tried (every proof attempt).
    pub boxes_tried: u64,
    /// Network (or oracle) bound evaluations.
    pub bound_passes: u64,
    /// Serves replayed concretely while looking for misses.
    pub replays: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Whether the time limit ended the run.
    pub timed_out: bool,
}

/// What the progress callback is told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Fraction of `S`'s volume labelled so far.
    pub decided: f64,
    /// Boxes tried so far.
    pub boxes_tried: u64,
}

/// A run's partition and counters.
#[derive(Clone, Debug)]
pub struct SearchResult {
    /// The boxes, sorted by their lower corner.
    pub leaves: Vec<Leaf>,
    /// Counters.
    pub stats: SearchStats,
}

/// Size classes of [`Outlook`].
const CLASSES: usize = 64;

/// Per size class, the proof attempts that succeeded and failed so far in a run.
#[derive(Clone, Copy, Debug)]
pub struct Outlook {
    record: [(u32, u32); CLASSES],
}

impl Default for Outlook {
    fn default() -> Self {
        Outlook { record: [(0, 0); CLASSES] }
    }
}

impl Outlook {
    /// Attempts of a class before its record counts.
    const EVIDENCE: u32 = 16;
    /// A class is skipped at least while fewer than one attempt in this many succeeds.
    const ODDS: f64 = 20.0;

    /// The size class of a box: half octaves of the spread of its landing points, the width
    /// of `x0` plus the landing tick times the width of `vx`.
    pub fn class(config: &PongConfig, serves: &ServeBox) -> usize {
        let ticks = super::ball::landing_tick(config, serves.lo[2]).unwrap_or(0) as f64;
        let width = |d: usize| f64::from(serves.hi[d]) - f64::from(serves.lo[d]);
        let spread = width(0) + ticks * width(1);
        if spread > 0.0 {
            (2.0 * spread.log2() + 48.0).clamp(0.0, (CLASSES - 1) as f64) as usize
        } else {
            0
        }
    }

    /// Whether an attempt on a box of `class` is worth its cost. Attempts cost about the same
    /// whatever the size: one that succeeds with odds `p` saves the two halves' work, at least
    /// `1 / q` attempts each for the next smaller class's odds `q`, so it pays while `p >= q / 2`.
    pub fn worth_trying(&self, class: usize) -> bool {
        let odds = |(ok, failed): (u32, u32)| {
            (ok + failed >= Self::EVIDENCE).then(|| f64::from(ok) / f64::from(ok + failed))
        };
        let Some(p) = odds(self.record[class]) else { return true };
        let q = class.checked_sub(1).and_then(|c| odds(self.record[c])).unwrap_or(0.0);
        p >= (q / 2.0).max(1.0 / Self::ODDS)
    }

    /// Counts an attempt's outcome.
    pub fn count(&mut self, class: usize, proved: bool) {
        let entry = &mut self.record[class];
        if proved {
            entry.0 += 1;
        } else {
            entry.1 += 1;
        }
    }
}

struct Shared {
    queue: std::collections::BinaryHeap<Job>,
    outlook: Outlook,
    busy: usize,
    leaves: Vec<Leaf>,
    decided: f64,
    stats: SearchStats,
}

/// Partitions the serve space of `config` for `subject`.
pub fn certify(
    config: &PongConfig,
    subject: &Subject,
    options: &SearchOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> SearchResult {
    certify_region(config, subject, &ServeSpace::of(config).bounds, options, progress)
}

/// Partitions `region` (a box of serves) for `subject`: [`certify`] on part of `S`.
pub fn certify_region(
    config: &PongConfig,
    subject: &Subject,
    region: &ServeBox,
    options: &SearchOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> SearchResult {
    certify_region_from(config, subject, region, options, &mut Outlook::default(), progress)
}

/// [`certify_region`] starting from `outlook`, what earlier runs on the same subject and game
/// found, and leaving in it what this run adds: a verifier carries it from one task of a
/// certification to the next, so that each task does not try hopeless large boxes afresh.
pub fn certify_region_from(
    config: &PongConfig,
    subject: &Subject,
    region: &ServeBox,
    options: &SearchOptions,
    outlook: &mut Outlook,
    progress: &(dyn Fn(Progress) + Sync),
) -> SearchResult {
    let start = Instant::now();
    let deadline =
        options.time_limit_seconds.map(|t| start + Duration::from_secs_f64(t.clamp(0.0, 1e9)));
    let volume = region.volume();
    let bands = band_boxes(config, region);
    let mut queue = std::collections::BinaryHeap::new();
    let mut leaves = Vec::new();
    for &(_, b) in bands.iter().rev() {
        queue.push(Job::new(b, 0, Vec::new(), None, None));
    }
    if bands.is_empty() {
        leaves.push(Leaf {
            serves: *region,
            status: Status::Open,
            missed: None,
            proof: None,
            depth: 0,
        });
    }
    let shared = Mutex::new(Shared {
        queue,
        outlook: *outlook,
        busy: 0,
        leaves,
        decided: 0.0,
        stats: SearchStats::default(),
    });
    let wake = Condvar::new();
    let limits =
        ProofLimits { max_spans: options.max_spans, paddle_resolution: options.paddle_resolution };
    std::thread::scope(|scope| {
        for _ in 0..options.threads.max(1) {
            scope.spawn(|| {
                let mut work = Workspace::default();
                loop {
                    let (Job { serves, depth, prefix, refused, missed, .. }, outlook) = {
                        let mut s = shared.lock().unwrap_or_else(|e| e.into_inner());
                        loop {
                            if let Some(job) = s.queue.pop() {
                                s.busy += 1;
                                break (job, s.outlook);
                            }
                            if s.busy == 0 {
                                return;
                            }
                            s = wake.wait(s).unwrap_or_else(|e| e.into_inner());
                        }
                    };
                    let out_of_time = deadline.is_some_and(|d| Instant::now() >= d);
                    let mut passes = 0;
                    let mut replays = 0;
                    let mut outcomes = Vec::new();
                    let decision = if out_of_time {
                        Decision::Leaf(unfinished(serves, depth, missed))
                    } else {
                        let job =
                            Tried { serves: &serves, depth, prefix: &prefix, refused, missed };
                        let counters = Counters {
                            passes: &mut passes,
                            replays: &mut replays,
                            outcomes: &mut outcomes,
                        };
                        decide(config, subject, job, options, limits, &outlook, &mut work, counters)
                    };
                    let mut s = shared.lock().unwrap_or_else(|e| e.into_inner());
                    s.busy -= 1;
                    if !out_of_time {
                        s.stats.boxes_tried += 1;
                    }
                    s.stats.timed_out |= out_of_time;
                    s.stats.bound_passes += passes;
                    s.stats.replays += replays;
                    for (class, proved) in outcomes {
                        s.outlook.count(class, proved);
                    }
                    match decision {
                        Decision::Leaf(leaf) => {
                            s.decided += leaf.serves.volume() / volume;
                            s.leaves.push(leaf);
                        }
                        Decision::Split(leaves, jobs) => {
                            for leaf in leaves {
                                s.decided += leaf.serves.volume() / volume;
                                s.leaves.push(leaf);
                            }
                            s.queue.extend(jobs);
                        }
                    }
                    if s.stats.boxes_tried.is_multiple_of(256) {
                        progress(Progress { decided: s.decided, boxes_tried: s.stats.boxes_tried });
                    }
                    wake.notify_all();
                }
            });
        }
    });
    let mut shared = shared.into_inner().unwrap_or_else(|e| e.into_inner());
    *outlook = shared.outlook;
    sort_leaves(&mut shared.leaves);
    shared.stats.seconds = start.elapsed().as_secs_f64();
    progress(Progress { decided: shared.decided, boxes_tried: shared.stats.boxes_tried });
    SearchResult { leaves: shared.leaves, stats: shared.stats }
}

/// The leaf of a box the budget left undecided: failing if it holds a known miss, however
/// wide (the failing depth only narrows failing regions down), else open.
fn unfinished(serves: ServeBox, depth: u32, missed: Option<[f32; 4]>) -> Leaf {
    let status = if missed.is_some() { Status::Failing } else { Status::Open };
    Leaf { serves, status, missed, proof: None, depth }
}

/// The missed serves of the failing leaves, the largest box's first (a poor policy fails in
/// thousands of boxes: the widest failing regions are diagnosed first).
pub fn missed_serves(leaves: &[Leaf]) -> Vec<[f32; 4]> {
    failing_largest_first(leaves).iter().filter_map(|l| l.missed).collect()
}

/// The failing leaves, the largest box's first.
fn failing_largest_first(leaves: &[Leaf]) -> Vec<&Leaf> {
    let mut failing: Vec<&Leaf> = leaves.iter().filter(|l| l.status == Status::Failing).collect();
    failing.sort_by(|a, b| b.serves.volume().total_cmp(&a.serves.volume()));
    failing
}

/// Serves of the failing leaves to play again after a refit, at most `limit`: round by round,
/// one serve of each failing box, the largest box's first; first each box's missed serve, then
/// its [`probes`] in turn. The first few serves a refit still misses then spread over the
/// failing boxes instead of crowding into the largest.
pub fn failing_probes(leaves: &[Leaf], limit: usize) -> Vec<[f32; 4]> {
    let failing = failing_largest_first(leaves);
    let mut out: Vec<[f32; 4]> = failing.iter().filter_map(|l| l.missed).take(limit).collect();
    if out.len() == limit {
        return out;
    }
    let per_box: Vec<Vec<[f32; 4]>> = failing.iter().map(|l| probes(&l.serves)).collect();
    let rounds = per_box.iter().map(Vec::len).max().unwrap_or(0);
    let later = (0..rounds).flat_map(|r| per_box.iter().filter_map(move |p| p.get(r).copied()));
    out.extend(later.take(limit - out.len()));
    out
}

/// The first `limit` of `serves` (in their order) that `policy` misses in `config`.
pub fn still_missed(
    config: &PongConfig,
    policy: &Policy,
    serves: &[[f32; 4]],
    limit: usize,
) -> Vec<[f32; 4]> {
    // Played in chunks so that a policy that misses many stops early.
    const CHUNK: usize = 1024;
    let subject = Subject::policy(policy.clone());
    let (mut scratch, mut distances) = (ReplayScratch::default(), Vec::new());
    let mut missed = Vec::new();
    for chunk in serves.chunks(CHUNK) {
        subject.miss_distances(config, chunk, &mut scratch, &mut distances);
        let more = chunk.iter().zip(&distances).filter(|(_, &d)| d > 0.0).map(|(s, _)| *s);
        missed.extend(more.take(limit - missed.len()));
        if missed.len() == limit {
            break;
        }
    }
    missed
}

/// Sorts a partition's leaves by their lower corner (the order of a certificate's boxes).
pub fn sort_leaves(leaves: &mut [Leaf]) {
    leaves.sort_by(|a, b| {
        let key = |l: &Leaf| l.serves.lo.map(super::ordered);
        key(a)
            .cmp(&key(b))
            .then_with(|| b.serves.hi.map(super::ordered).cmp(&a.serves.hi.map(super::ordered)))
    });
}

/// A tried cut: the worse half's badness, the dimension, both halves' results (a refusal's
/// badness and prefix; `None` if not tried), the halves.
type Probe = (f64, usize, [Option<Result<Proof, (f64, Vec<Action>)>>; 2], (ServeBox, ServeBox));

/// Boxes at least this many cuts deep choose their cut by trying every dimension.
const PROBE_DEPTH: u32 = 10;

/// A box waiting to be tried, with the actions proved for a box enclosing it.
struct Job {
    serves: ServeBox,
    depth: u32,
    prefix: Vec<Action>,
    /// The badness of a proof attempt on this very box that already failed (when its parent
    /// was cut); `prefix` is then that attempt's.
    refused: Option<f64>,
    /// A serve of the box already known to be missed (found in the box it was cut from).
    missed: Option<[f32; 4]>,
    volume: f64,
}

impl Job {
    fn new(
        serves: ServeBox,
        depth: u32,
        prefix: Vec<Action>,
        refused: Option<f64>,
        missed: Option<[f32; 4]>,
    ) -> Job {
        Job { volume: serves.volume(), serves, depth, prefix, refused, missed }
    }
}

/// The box [`decide`] works on.
struct Tried<'a> {
    serves: &'a ServeBox,
    depth: u32,
    prefix: &'a [Action],
    refused: Option<f64>,
    missed: Option<[f32; 4]>,
}

/// What [`decide`] counts: bound passes, replays, and each attempt's size class and outcome.
struct Counters<'a> {
    passes: &'a mut u64,
    replays: &'a mut u64,
    outcomes: &'a mut Vec<(usize, bool)>,
}

// Ordered by volume (then by position, so the order is total), for the queue.
impl Ord for Job {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.volume.total_cmp(&other.volume).then_with(|| {
            other.serves.lo.map(super::ordered).cmp(&self.serves.lo.map(super::ordered))
        })
    }
}

impl PartialOrd for Job {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for Job {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}

impl Eq for Job {}

enum Decision {
    Leaf(Leaf),
    Split(Vec<Leaf>, Vec<Job>),
}

#[allow(clippy::too_many_arguments)]
fn decide(
    config: &PongConfig,
    subject: &Subject,
    job: Tried<'_>,
    options: &SearchOptions,
    limits: ProofLimits,
    outlook: &Outlook,
    work: &mut Workspace,
    counters: Counters<'_>,
) -> Decision {
    let Tried { serves, depth, prefix, refused, missed: known } = job;
    let Counters { passes, replays, outcomes } = counters;
    let leaf = |status, missed, proof| Leaf { serves: *serves, status, missed, proof, depth };
    // An attempt, unless the box's size class says it would almost surely fail (`None`). A box
    // that will not be cut again (as deep as a leaf may be, or a single serve) is always tried.
    let last = options.failing_depth.min(options.max_depth);
    let mut attempt = |serves: &ServeBox, prefix: &[Action], work: &mut Workspace, depth: u32| {
        let class = Outlook::class(config, serves);
        let final_cut = depth >= last || (0..4).all(|d| serves.split(d).is_none());
        if !final_cut && !outlook.worth_trying(class) {
            return None;
        }
        let result = if options.relational {
            super::relational::attempt(
                config,
                subject,
                serves,
                limits,
                &mut work.relational,
                passes,
            )
        } else {
            attempt(config, subject, serves, prefix, limits, work, passes)
        };
        outcomes.push((class, result.is_ok()));
        Some(result)
    };
    // A box holding a known miss cannot be proved: it is only cut, toward the failing depth.
    let (prefix, badness) = match (refused, known) {
        (Some(badness), _) => (prefix.to_vec(), badness),
        (None, Some(_)) => (prefix.to_vec(), 1.0),
        (None, None) => match attempt(serves, prefix, work, depth) {
            Some(Ok(proof)) => return Decision::Leaf(leaf(Status::Certified, None, Some(proof))),
            Some(Err(failure)) => (failure.prefix, failure.badness),
            None => (prefix.to_vec(), 1.0),
        },
    };
    let missed = known.or_else(|| find_miss(config, subject, serves, replays));
    let stop = if missed.is_some() { options.failing_depth } else { options.max_depth };
    if depth >= stop {
        return match missed {
            Some(serve) => Decision::Leaf(leaf(Status::Failing, Some(serve), None)),
            None => Decision::Leaf(leaf(Status::Open, None, None)),
        };
    }
    // Where to cut: try both halves along every dimension and keep the cut whose worse half is
    // nearest a proof (ties to the widest dimension by the static weights). Halves proved here
    // become leaves at once.
    let landing_tick = super::ball::landing_tick(config, serves.lo[2]).unwrap_or(0);
    let fallback = split_dimension(subject, serves, landing_tick);
    let mut best: Option<Probe> = None;
    // Near the root the static weights decide: a proof attempt on a large box is dear.
    // The relational method's attempts on large boxes cost more than a cut saves: it cuts by
    // the weights alone.
    let candidates: Vec<usize> = if depth < PROBE_DEPTH || options.relational {
        vec![fallback]
    } else {
        std::iter::once(fallback).chain((0..4).filter(|&d| d != fallback)).collect()
    };
    for d in candidates {
        let Some((a, b)) = serves.split(d) else { continue };
        let mut score = |half: &ServeBox| {
            if missed.is_some_and(|serve| half.contains(&serve)) {
                return None;
            }
            attempt(half, &prefix, work, depth + 1).map(|r| r.map_err(|f| (f.badness, f.prefix)))
        };
        let results = [score(&a), score(&b)];
        let worst = results
            .iter()
            .map(|r| match r {
                Some(Ok(_)) => 0.0,
                Some(Err((badness, _))) => *badness,
                None => 1.0,
            })
            .fold(0.0, f64::max);
        if best.as_ref().is_none_or(|(w, ..)| worst < *w) {
            best = Some((worst, d, results, (a, b)));
        }
        if worst == 0.0 || worst < badness * 0.5 {
            break;
        }
    }
    let Some((_, _, results, (a, b))) = best else {
        return match missed {
            Some(serve) => Decision::Leaf(leaf(Status::Failing, Some(serve), None)),
            None => Decision::Leaf(leaf(Status::Open, None, None)),
        };
    };
    let mut leaves = Vec::new();
    let mut jobs = Vec::new();
    for (half, result) in [a, b].into_iter().zip(results) {
        match result {
            Some(Ok(proof)) => leaves.push(Leaf {
                serves: half,
                status: Status::Certified,
                missed: None,
                proof: Some(proof),
                depth: depth + 1,
            }),
            Some(Err((badness, prefix))) => {
                jobs.push(Job::new(half, depth + 1, prefix, Some(badness), None))
            }
            None => {
                let inside = missed.filter(|serve| half.contains(serve));
                jobs.push(Job::new(half, depth + 1, prefix.clone(), None, inside))
            }
        }
    }
    Decision::Split(leaves, jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_left_undecided_is_failing_when_it_holds_a_known_miss() {
        let s = ServeSpace::of(&PongConfig::default()).bounds;
        let open = unfinished(s, 3, None);
        assert_eq!((open.status, open.missed), (Status::Open, None));
        let serve = s.centre();
        let failing = unfinished(s, 3, Some(serve));
        assert_eq!((failing.status, failing.missed), (Status::Failing, Some(serve)));
        assert_eq!((failing.serves, failing.depth), (s, 3));
    }

    #[test]
    fn a_size_class_is_skipped_only_on_evidence_that_it_rarely_pays() {
        let config = PongConfig::default();
        let s = ServeSpace::of(&config).bounds;
        // One landing band, one vx: the spread is the width of x0, and halving it takes the
        // box down one octave, two classes.
        let mut band = s;
        band.lo[2] = -0.0155;
        band.hi[2] = -0.0155;
        band.lo[1] = 0.0;
        band.hi[1] = 0.0;
        let (a, b) = band.split(0).unwrap();
        let (big, small) = (Outlook::class(&config, &band), Outlook::class(&config, &a));
        assert_eq!(big - small, 2, "{big} {small}");
        assert_eq!(Outlook::class(&config, &a), Outlook::class(&config, &b));
        let mut outlook = Outlook::default();
        let class = 40;
        for _ in 0..Outlook::EVIDENCE - 1 {
            outlook.count(class, false);
        }
        assert!(outlook.worth_trying(class), "too little evidence to skip");
        outlook.count(class, false);
        assert!(!outlook.worth_trying(class), "no success in {} attempts", Outlook::EVIDENCE);
        // One success in 16 beats the floor of one in 20 while the smaller class is unknown...
        outlook.count(class, true);
        assert!(outlook.worth_trying(class));
        // ...but not when the smaller class succeeds far more often (half of its odds needed).
        for _ in 0..Outlook::EVIDENCE {
            outlook.count(class - 1, true);
        }
        assert!(!outlook.worth_trying(class));
        assert!(outlook.worth_trying(class - 1));
        assert!(outlook.worth_trying(class + 1), "other classes keep their own record");
    }
}
