//! A worker's intake (a diagnoser's failures and counterexamples): of the items arriving on its
//! input topics, it takes those it owns ([`crate::delivery::owner`]), each once, and holds them
//! in arrival order until the policy version they name is at hand. At most `capacity` wait; the
//! oldest goes first when more arrive.

use std::collections::VecDeque;

use super::book::{Lookup, PolicyBook};
use crate::delivery::{owner, Arrival, MessageKey, SequenceTracker};
use crate::policy::Policy;

/// An item that names the policy version it is about.
pub trait Versioned {
    /// That version.
    fn version(&self) -> u64;
}

/// What became of an offered item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admission {
    /// Another worker's share.
    NotMine,
    /// Delivered before: dropped.
    Duplicate,
    /// Taken. `gap`: sequences `[from, to)` of its producer skipped over (another worker's, or
    /// still on their way); `dropped_oldest`: the intake was full and lost its oldest item.
    Taken {
        /// Newly opened gap.
        gap: Option<(u64, u64)>,
        /// Whether the oldest waiting item was dropped to make room.
        dropped_oldest: bool,
    },
}

/// An item ready to be worked on, with the policy to use.
pub struct Ready<'a, T> {
    /// The item.
    pub item: T,
    /// Its policy, or the latest one when its own is no longer kept.
    pub policy: &'a Policy,
    /// Whether `policy` stands in for an older version no longer kept.
    pub stand_in: bool,
}

/// The items a worker owns and has not handled yet.
pub struct Intake<T> {
    workers: u32,
    index: u32,
    capacity: usize,
    /// One tracker per input topic: sequences are per producer and topic.
    seen: Vec<SequenceTracker>,
    pending: VecDeque<T>,
}

impl<T: Versioned> Intake<T> {
    /// Worker `index` of `workers`, reading `topics` input topics, holding at most `capacity`
    /// items (at least 1).
    pub fn new(workers: u32, index: u32, topics: usize, capacity: usize) -> Intake<T> {
        Intake {
            workers: workers.max(1),
            index,
            capacity: capacity.max(1),
            seen: (0..topics).map(|_| SequenceTracker::new()).collect(),
            pending: VecDeque::new(),
        }
    }

    /// Offers `item`, which arrived on input topic `topic` with message key `key`.
    pub fn offer(&mut self, topic: usize, key: &MessageKey, item: T) -> Admission {
        if owner(key, self.workers) != self.index {
            return Admission::NotMine;
        }
        let Some(seen) = self.seen.get_mut(topic) else { return Admission::NotMine };
        let gap = match seen.accept(key) {
            Arrival::Duplicate => return Admission::Duplicate,
            Arrival::Fresh { missing } => missing,
        };
        let dropped_oldest = self.pending.len() >= self.capacity;
        if dropped_oldest {
            self.pending.pop_front();
        }
        self.pending.push_back(item);
        Admission::Taken { gap, dropped_oldest }
    }

    /// Every waiting item whose policy `book` holds (or stands in for), in arrival order; the
    /// others keep waiting.
    pub fn ready<'a>(&mut self, book: &'a PolicyBook) -> Vec<Ready<'a, T>> {
        let mut out = Vec::new();
        let mut waiting = VecDeque::with_capacity(self.pending.len());
        for item in self.pending.drain(..) {
            match book.lookup(item.version()) {
                Lookup::Exact(policy) => out.push(Ready { item, policy, stand_in: false }),
                Lookup::Latest(policy) => out.push(Ready { item, policy, stand_in: true }),
                Lookup::NotYet => waiting.push_back(item),
            }
        }
        self.pending = waiting;
        out
    }

    /// Items waiting for their policy.
    pub fn waiting(&self) -> usize {
        self.pending.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pong::PongConfig;

    #[derive(Debug, PartialEq)]
    struct Item(u64, &'static str);

    impl Versioned for Item {
        fn version(&self) -> u64 {
            self.0
        }
    }

    fn key(producer: &str, sequence: u64) -> MessageKey {
        MessageKey { producer: producer.into(), sequence }
    }

    #[test]
    fn items_are_taken_once_by_their_owner_and_wait_for_their_policy() {
        let policy = |v: u64| {
            let mut p = Policy::new_random(&PongConfig::default(), &[4], 1).unwrap();
            p.version = v;
            p
        };
        // Two workers: each key belongs to exactly one of them.
        let mut a: Intake<Item> = Intake::new(2, 0, 2, 3);
        let mut b: Intake<Item> = Intake::new(2, 1, 2, 3);
        let mut mine = Vec::new();
        for s in 0..20 {
            let k = key("/fmrl/pair_0/pong_sim", s);
            let (x, y) = (a.offer(0, &k, Item(5, "f")), b.offer(0, &k, Item(5, "f")));
            assert!((x == Admission::NotMine) != (y == Admission::NotMine), "{s}: {x:?} {y:?}");
            if x != Admission::NotMine {
                mine.push(k);
            }
        }
        assert!(!mine.is_empty() && mine.len() < 20);
        // A duplicate is dropped; the same key on the other topic is another item.
        assert_eq!(a.offer(0, &mine[0], Item(5, "f")), Admission::Duplicate);
        assert!(matches!(a.offer(1, &mine[0], Item(7, "c")), Admission::Taken { .. }));
        // Full at 3: the oldest went each time more arrived.
        assert_eq!(a.waiting(), 3);
        let mut book = PolicyBook::new(2);
        assert!(a.ready(&book).is_empty(), "no policy yet: all wait");
        book.insert(policy(5));
        let ready = a.ready(&book);
        assert_eq!(ready.len(), 2, "the two of version 5");
        assert!(ready.iter().all(|r| r.item.0 == 5 && r.policy.version == 5 && !r.stand_in));
        assert_eq!(a.waiting(), 1, "version 7 still waits");
        // Version 7 arrives, then 8 and 9 push 5 and 7 out of the book.
        for v in [7, 8, 9] {
            book.insert(policy(v));
        }
        let k = mine.last().unwrap();
        assert!(matches!(a.offer(1, k, Item(6, "c")), Admission::Taken { .. }));
        let ready = a.ready(&book);
        assert_eq!(ready.len(), 2);
        assert!(ready.iter().all(|r| r.stand_in && r.policy.version == 9), "the latest stands in");
        assert_eq!(ready[0].item, Item(7, "c"), "in arrival order");
    }
}
