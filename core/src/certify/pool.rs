//! Certification of one policy version shared among workers, without I/O: the region (all of
//! `S`) is cut into tasks, boxes handed out one at a time. A worker claims a task, partitions its
//! box ([`super::search::certify_region`] within a budget) and returns the leaves; the open
//! leaves come back as new tasks, deeper, until they reach the depth limit. A claim not
//! answered within the lease, or held by a worker that restarted, is handed out again. The first
//! result for a task decides it and later ones are dropped, so every box is decided exactly once
//! and the decided leaves tile the region. This is the state machine a distributed run of
//! `fmrl certify` needs; it is tested in-process.

use std::collections::{BTreeMap, BTreeSet, BinaryHeap};
use std::time::{Duration, Instant};

use super::ball::band_boxes;
use super::check::tiling;
use super::prove::split_dimension_for;
use super::search::{Leaf, Status};
use super::ServeBox;
use crate::pong::PongConfig;

/// A box to decide.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Task {
    /// Unique within the pool.
    pub id: u64,
    /// The policy version it is about.
    pub version: u64,
    /// The serves.
    pub serves: ServeBox,
    /// Cuts from the region.
    pub depth: u32,
}

/// A worker's answer to a task.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskResult {
    /// The task answered.
    pub id: u64,
    /// The version it was certified for.
    pub version: u64,
    /// Its box's partition (leaf depths count from the task's box).
    pub leaves: Vec<Leaf>,
}

/// What became of a result.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// About another policy version than the pool's.
    #[error("the result is for policy version {got}, the pool certifies version {expected}")]
    OtherVersion {
        /// The pool's version.
        expected: u64,
        /// The result's.
        got: u64,
    },
    /// No task of that id was handed out.
    #[error("no task {0} was handed out")]
    Unknown(u64),
    /// The task was decided by an earlier result (one answered after its lease ran out).
    #[error("task {0} was decided already")]
    AlreadyDecided(u64),
    /// The leaves do not tile the task's box, or a failing leaf has no missed serve inside it.
    #[error("the result for task {id} is not a partition of its box: {reason}")]
    NotAPartition {
        /// The task.
        id: u64,
        /// What is wrong.
        reason: String,
    },
}

/// A task waiting to be handed out; the largest box first, as in the local search.
#[derive(Clone, Copy, Debug)]
struct Waiting(Task);

impl PartialEq for Waiting {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for Waiting {}
impl PartialOrd for Waiting {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Waiting {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        let volume = |w: &Waiting| w.0.serves.volume();
        volume(self).total_cmp(&volume(other)).then(other.0.id.cmp(&self.0.id))
    }
}

#[derive(Clone, Debug)]
struct Claim {
    task: Task,
    worker: String,
    until: Instant,
}

/// The tasks of one policy version and the leaves decided so far.
#[derive(Clone, Debug)]
pub struct Pool {
    version: u64,
    lease: Duration,
    max_depth: u32,
    next_id: u64,
    waiting: BinaryHeap<Waiting>,
    claimed: BTreeMap<u64, Claim>,
    decided: BTreeSet<u64>,
    leaves: Vec<Leaf>,
    volume: f64,
}

impl Pool {
    /// The tasks for `version` in the game `game`: `region` cut into `tasks` boxes at least,
    /// each handed out for `lease`; open leaves `max_depth` cuts from the region stay open. The
    /// tasks are boxes the search itself would reach: the region's landing bands (not counted
    /// as cuts), then the largest box halved along the dimension a policy's search cuts
    /// ([`super::prove::split_dimension_for`]), so that sharing the work adds no box to it.
    pub fn new(
        game: &PongConfig,
        version: u64,
        region: ServeBox,
        tasks: usize,
        lease: Duration,
        max_depth: u32,
    ) -> Pool {
        let mut boxes: Vec<(ServeBox, u32, usize)> =
            band_boxes(game, &region).into_iter().map(|(tick, b)| (b, 0, tick)).collect();
        if boxes.is_empty() {
            boxes.push((region, 0, 0));
        }
        while boxes.len() < tasks {
            let largest = (0..boxes.len())
                .max_by(|&a, &b| boxes[a].0.volume().total_cmp(&boxes[b].0.volume()))
                .expect("at least one box");
            let (b, depth, tick) = boxes[largest];
            let d = split_dimension_for(true, &b, tick);
            let Some((l, h)) = b.split(d) else { break };
            boxes[largest] = (l, depth + 1, tick);
            boxes.push((h, depth + 1, tick));
        }
        let mut pool = Pool {
            version,
            lease,
            max_depth,
            next_id: 0,
            waiting: BinaryHeap::new(),
            claimed: BTreeMap::new(),
            decided: BTreeSet::new(),
            leaves: Vec::new(),
            volume: region.volume(),
        };
        for (serves, depth, _) in boxes {
            pool.add(serves, depth);
        }
        pool
    }

    fn add(&mut self, serves: ServeBox, depth: u32) {
        let task = Task { id: self.next_id, version: self.version, serves, depth };
        self.next_id += 1;
        self.waiting.push(Waiting(task));
    }

    /// The policy version the pool certifies.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The next task for `worker` at `now`: the largest waiting one, after handing out again
    /// every claim whose lease ran out.
    pub fn claim(&mut self, worker: &str, now: Instant) -> Option<Task> {
        self.reclaim_expired(now);
        let Waiting(task) = self.waiting.pop()?;
        let claim = Claim { task, worker: worker.to_string(), until: now + self.lease };
        self.claimed.insert(task.id, claim);
        Some(task)
    }

    /// Claims whose lease ran out by `now` wait again; how many.
    pub fn reclaim_expired(&mut self, now: Instant) -> usize {
        let expired: Vec<u64> =
            self.claimed.iter().filter(|(_, c)| c.until <= now).map(|(&id, _)| id).collect();
        for id in &expired {
            let claim = self.claimed.remove(id).expect("listed");
            self.waiting.push(Waiting(claim.task));
        }
        expired.len()
    }

    /// Every task `worker` holds waits again (it restarted and lost its work); how many.
    pub fn release(&mut self, worker: &str) -> usize {
        let held: Vec<u64> =
            self.claimed.iter().filter(|(_, c)| c.worker == worker).map(|(&id, _)| id).collect();
        for id in &held {
            let claim = self.claimed.remove(id).expect("listed");
            self.waiting.push(Waiting(claim.task));
        }
        held.len()
    }

    /// Takes a worker's result. Its open leaves less than the depth limit deep become new
    /// tasks; how many.
    pub fn complete(&mut self, result: TaskResult) -> Result<usize, Refusal> {
        if result.version != self.version {
            return Err(Refusal::OtherVersion { expected: self.version, got: result.version });
        }
        let id = result.id;
        if self.decided.contains(&id) {
            return Err(Refusal::AlreadyDecided(id));
        }
        // Claimed, or waiting again after its lease ran out: the first result decides it.
        let task = match self.claimed.get(&id) {
            Some(c) => c.task,
            None => self
                .waiting
                .iter()
                .find(|w| w.0.id == id)
                .map(|w| w.0)
                .ok_or(Refusal::Unknown(id))?,
        };
        let boxes: Vec<ServeBox> = result.leaves.iter().map(|l| l.serves).collect();
        let partition = |reason: String| Refusal::NotAPartition { id, reason };
        tiling(&task.serves, &boxes).map_err(|flaw| partition(flaw.to_string()))?;
        for leaf in &result.leaves {
            let inside = leaf.missed.is_some_and(|s| leaf.serves.contains(&s));
            if (leaf.status == Status::Failing) != inside {
                return Err(partition(format!("box {:?} and its missed serve", leaf.serves)));
            }
        }
        self.claimed.remove(&id);
        self.waiting.retain(|w| w.0.id != id);
        self.decided.insert(id);
        let mut added = 0;
        for leaf in result.leaves {
            let depth = task.depth + leaf.depth;
            if leaf.status == Status::Open && depth < self.max_depth {
                self.add(leaf.serves, depth);
                added += 1;
            } else {
                self.leaves.push(Leaf { depth, ..leaf });
            }
        }
        Ok(added)
    }

    /// Whether every task is decided.
    pub fn finished(&self) -> bool {
        self.waiting.is_empty() && self.claimed.is_empty()
    }

    /// Tasks waiting and claimed.
    pub fn outstanding(&self) -> (usize, usize) {
        (self.waiting.len(), self.claimed.len())
    }

    /// The task `worker` holds, if any (a worker asks for one task at a time).
    pub fn claimed_by(&self, worker: &str) -> Option<Task> {
        self.claimed.values().find(|c| c.worker == worker).map(|c| c.task)
    }

    /// Every waiting task becomes an open leaf: the budget ran out. Claimed tasks are still
    /// answered (or expire, wait, and are abandoned by the next call). How many.
    pub fn abandon_waiting(&mut self) -> usize {
        let waiting = std::mem::take(&mut self.waiting);
        let n = waiting.len();
        for Waiting(task) in waiting {
            self.decided.insert(task.id);
            self.leaves.push(Leaf {
                serves: task.serves,
                status: Status::Open,
                missed: None,
                proof: None,
                depth: task.depth,
            });
        }
        n
    }

    /// The leaves decided so far (open ones only at the depth limit or abandoned).
    pub fn leaves(&self) -> &[Leaf] {
        &self.leaves
    }

    /// Fractions of the region certified and failing so far.
    pub fn fractions(&self) -> (f64, f64) {
        let of = |s: Status| {
            let leaves = self.leaves.iter().filter(|l| l.status == s);
            leaves.map(|l| l.serves.volume()).fold(0.0, |a, v| a + v) / self.volume
        };
        (of(Status::Certified), of(Status::Failing))
    }
}

/// A worker's answer that cuts the task's box in two along x0, with these labels (a failing
/// half names its centre as the missed serve), for tests of the pool and its users.
#[cfg(test)]
pub(crate) fn halves(task: &Task, first: Status, second: Status) -> TaskResult {
    let (a, b) = task.serves.split(0).expect("wide enough");
    let leaf = |serves: ServeBox, status: Status| Leaf {
        serves,
        status,
        missed: (status == Status::Failing).then(|| serves.centre()),
        proof: None,
        depth: 1,
    };
    TaskResult { id: task.id, version: task.version, leaves: vec![leaf(a, first), leaf(b, second)] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::prove::Subject;
    use crate::certify::search::{certify_region, SearchOptions};
    use crate::certify::ServeSpace;
    use crate::pong::PongConfig;

    const LEASE: Duration = Duration::from_secs(30);

    fn region() -> ServeBox {
        ServeSpace::of(&PongConfig::default()).bounds
    }

    /// The serves of `S` of its first landing band (tasks are cut within bands).
    fn one_band() -> ServeBox {
        band_boxes(&PongConfig::default(), &region())[0].1
    }

    #[test]
    fn tasks_lie_in_landing_bands_and_keep_the_paddle_start_whole() {
        let game = PongConfig::default();
        let mut pool = Pool::new(&game, 0, region(), 64, LEASE, 8);
        let bands = crate::certify::ball::landing_bands(&game, region().lo[2], region().hi[2]);
        let mut count = 0;
        while let Some(t) = pool.claim("w", Instant::now()) {
            let [lo, hi] = [t.serves.lo[2], t.serves.hi[2]];
            assert!(bands.iter().any(|(_, b)| b[0] <= lo && hi <= b[1]), "{t:?} spans two bands");
            assert_eq!([t.serves.lo[3], t.serves.hi[3]], [region().lo[3], region().hi[3]]);
            count += 1;
        }
        assert!(count >= 64 && bands.len() > 1 && count >= bands.len());
    }

    #[test]
    fn tasks_tile_the_region_and_are_handed_out_largest_first() {
        let mut pool = Pool::new(&PongConfig::default(), 3, region(), 10, LEASE, 8);
        let now = Instant::now();
        let mut tasks = Vec::new();
        while let Some(t) = pool.claim("w", now) {
            tasks.push(t);
        }
        assert!(tasks.len() >= 10);
        let boxes: Vec<ServeBox> = tasks.iter().map(|t| t.serves).collect();
        tiling(&region(), &boxes).expect("the tasks tile the region");
        assert!(tasks.windows(2).all(|w| w[0].serves.volume() >= w[1].serves.volume()));
        assert!(tasks.iter().all(|t| t.version == 3));
    }

    #[test]
    fn every_box_is_decided_once_however_claims_expire_and_workers_restart() {
        let mut pool = Pool::new(&PongConfig::default(), 0, region(), 4, LEASE, 5);
        let t0 = Instant::now();
        let a = pool.claim("a", t0).unwrap();
        let b = pool.claim("b", t0 + LEASE / 2).unwrap();
        // a's lease runs out: its task goes to c. Both then answer; the first answer wins.
        let later = t0 + LEASE + Duration::from_secs(1);
        let again = pool.claim("c", later).unwrap();
        assert_eq!(again.id, a.id, "the expired task is the largest waiting");
        assert_eq!(pool.complete(halves(&a, Status::Certified, Status::Open)), Ok(1));
        assert_eq!(
            pool.complete(halves(&again, Status::Certified, Status::Certified)),
            Err(Refusal::AlreadyDecided(a.id))
        );
        // b restarts: its task waits again and is decided by whoever takes it.
        assert_eq!(pool.release("b"), 1);
        assert_eq!(pool.release("b"), 0);
        let mut now = later;
        while let Some(t) = pool.claim("d", now) {
            now += Duration::from_millis(1);
            let result = if t.depth < 4 {
                halves(&t, Status::Failing, Status::Open)
            } else {
                halves(&t, Status::Certified, Status::Open)
            };
            pool.complete(result).expect("a fresh result");
        }
        assert!(pool.finished());
        assert!(pool.decided.contains(&b.id));
        let boxes: Vec<ServeBox> = pool.leaves().iter().map(|l| l.serves).collect();
        tiling(&region(), &boxes).expect("the decided leaves tile the region exactly once");
        // Open leaves are kept only at the depth limit.
        assert!(pool.leaves().iter().all(|l| l.status != Status::Open || l.depth >= 5));
        let (certified, failing) = pool.fractions();
        assert!(certified > 0.0 && failing > 0.0 && certified + failing < 1.0);
    }

    /// When the budget runs out, what waits is open; the claimed task is still taken, and the
    /// leaves tile the region.
    #[test]
    fn abandoned_tasks_are_open_and_claims_still_count() {
        let mut pool = Pool::new(&PongConfig::default(), 2, region(), 4, LEASE, 8);
        let now = Instant::now();
        let held = pool.claim("w", now).unwrap();
        assert_eq!(pool.claimed_by("w"), Some(held));
        assert_eq!(pool.claimed_by("v"), None);
        let waiting = pool.outstanding().0;
        assert_eq!(pool.abandon_waiting(), waiting);
        assert_eq!(pool.claim("v", now), None, "nothing waits any more");
        assert!(!pool.finished());
        assert_eq!(pool.complete(halves(&held, Status::Certified, Status::Open)), Ok(1));
        assert_eq!(pool.abandon_waiting(), 1, "the new deeper task is abandoned too");
        assert!(pool.finished());
        let boxes: Vec<ServeBox> = pool.leaves().iter().map(|l| l.serves).collect();
        tiling(&region(), &boxes).expect("the leaves tile the region");
        let (certified, failing) = pool.fractions();
        assert!(certified > 0.0 && certified < 1.0 && failing == 0.0);
    }

    /// Workers that run the real prover on their tasks, one losing its first claim, decide
    /// the region as a single run does.
    #[test]
    fn workers_running_the_prover_decide_the_region_together() {
        let config = PongConfig::default();
        let region = ServeBox { lo: [0.3, 0.0, -0.02, 0.05], hi: [0.4, 0.002, -0.0196, 0.95] };
        let options = SearchOptions { threads: 1, ..SearchOptions::default() };
        let mut pool = Pool::new(&PongConfig::default(), 1, region, 6, LEASE, options.max_depth);
        let now = Instant::now();
        let lost = pool.claim("killed", now).expect("a task");
        assert_eq!(pool.release("killed"), 1);
        let mut answered = Vec::new();
        while let Some(task) = pool.claim(if answered.len() % 2 == 0 { "a" } else { "b" }, now) {
            let run = certify_region(&config, &Subject::Oracle, &task.serves, &options, &|_| {});
            let result = TaskResult { id: task.id, version: 1, leaves: run.leaves };
            pool.complete(result).expect("a partition");
            answered.push(task.id);
        }
        assert!(answered.contains(&lost.id), "the lost task was handed out again");
        assert!(pool.finished());
        let boxes: Vec<ServeBox> = pool.leaves().iter().map(|l| l.serves).collect();
        tiling(&region, &boxes).expect("the leaves tile the region");
        assert!(
            pool.leaves().iter().all(|l| l.status == Status::Certified),
            "the oracle never misses"
        );
        let (certified, failing) = pool.fractions();
        assert!((certified - 1.0).abs() < 1e-12 && failing == 0.0, "{certified} {failing}");
    }

    #[test]
    fn results_for_another_version_an_unknown_task_or_not_a_partition_are_refused() {
        let mut pool = Pool::new(&PongConfig::default(), 5, one_band(), 2, LEASE, 4);
        let task = pool.claim("w", Instant::now()).unwrap();
        let mut other = halves(&task, Status::Certified, Status::Certified);
        other.version = 4;
        assert_eq!(pool.complete(other), Err(Refusal::OtherVersion { expected: 5, got: 4 }));
        let mut unknown = halves(&task, Status::Certified, Status::Certified);
        unknown.id = 99;
        assert_eq!(pool.complete(unknown), Err(Refusal::Unknown(99)));
        let mut gap = halves(&task, Status::Certified, Status::Certified);
        gap.leaves.pop();
        assert!(matches!(pool.complete(gap), Err(Refusal::NotAPartition { .. })));
        let mut overlap = halves(&task, Status::Certified, Status::Certified);
        overlap.leaves[1].serves = task.serves;
        assert!(matches!(pool.complete(overlap), Err(Refusal::NotAPartition { .. })));
        let mut no_serve = halves(&task, Status::Failing, Status::Certified);
        no_serve.leaves[0].missed = None;
        assert!(matches!(pool.complete(no_serve), Err(Refusal::NotAPartition { .. })));
        let mut outside = halves(&task, Status::Failing, Status::Certified);
        outside.leaves[0].missed = Some(outside.leaves[1].serves.centre());
        assert!(matches!(pool.complete(outside), Err(Refusal::NotAPartition { .. })));
        assert_eq!(pool.outstanding(), (1, 1), "no refused result decides anything");
        assert_eq!(pool.complete(halves(&task, Status::Certified, Status::Certified)), Ok(0));
    }
}
