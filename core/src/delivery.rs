//! Exactly-once handling of messages that travel over a network which may duplicate, reorder
//! or lose them: identities `(producer, sequence)`, a tracker that tells fresh messages from
//! duplicates and reports gaps, and the rule that shares work among N instances so every item
//! has exactly one owner without any coordination.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::seeds::mix;

/// The identity of a message: its producer's fully qualified name and its sequence number there.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct MessageKey {
    /// Fully qualified node name of the publisher.
    pub producer: String,
    /// 0, 1, 2, ... per producer and topic.
    pub sequence: u64,
}

impl MessageKey {
    /// A key.
    pub fn new(producer: impl Into<String>, sequence: u64) -> MessageKey {
        MessageKey { producer: producer.into(), sequence }
    }
}

impl std::fmt::Display for MessageKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}#{}", self.producer, self.sequence)
    }
}

/// Which of `workers` instances (0-based) owns the item identified by `key`. Every instance
/// computes the same answer, so each item is handled by exactly one of them. The producer's
/// name is hashed (FNV-1a) and mixed with the sequence, so consecutive items spread evenly.
pub fn owner(key: &MessageKey, workers: u32) -> u32 {
    if workers <= 1 {
        return 0;
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in key.producer.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    (mix(h ^ mix(key.sequence)) % u64::from(workers)) as u32
}

/// What the tracker made of a message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Arrival {
    /// Not seen before. `missing` lists sequence ranges `[from, to)` of this producer skipped
    /// over by this arrival (they may still come, out of order).
    Fresh {
        /// Newly opened gaps.
        missing: Option<(u64, u64)>,
    },
    /// Seen before: drop it.
    Duplicate,
}

#[derive(Clone, Default, Serialize, Deserialize)]
struct ProducerState {
    /// Every sequence below this has arrived.
    contiguous: u64,
    /// Arrived sequences at or above `contiguous`.
    ahead: BTreeSet<u64>,
}

/// De-duplicates messages by `(producer, sequence)` and detects gaps, per producer. Memory is
/// proportional to the out-of-order window, not to the number of messages.
#[derive(Clone, Default, Serialize, Deserialize)]
pub struct SequenceTracker {
    producers: BTreeMap<String, ProducerState>,
}

impl SequenceTracker {
    /// An empty tracker.
    pub fn new() -> SequenceTracker {
        SequenceTracker::default()
    }

    /// Records `key` and says whether it is fresh.
    pub fn accept(&mut self, key: &MessageKey) -> Arrival {
        let p = self.producers.entry(key.producer.clone()).or_default();
        let s = key.sequence;
        if s < p.contiguous || p.ahead.contains(&s) {
            return Arrival::Duplicate;
        }
        let highest_before = p.ahead.iter().next_back().map_or(p.contiguous, |&h| h + 1);
        let missing = (s > highest_before).then_some((highest_before, s));
        p.ahead.insert(s);
        while p.ahead.remove(&p.contiguous) {
            p.contiguous += 1;
        }
        Arrival::Fresh { missing }
    }

    /// Sequences of `producer` still missing below the highest one seen.
    pub fn missing(&self, producer: &str) -> u64 {
        self.producers.get(producer).map_or(0, |p| {
            p.ahead.iter().next_back().map_or(0, |&h| h + 1 - p.contiguous - p.ahead.len() as u64)
        })
    }

    /// Producers seen so far.
    pub fn producers(&self) -> impl Iterator<Item = &str> {
        self.producers.keys().map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_are_recognised_and_gaps_reported() {
        let mut t = SequenceTracker::new();
        let k = |s| MessageKey::new("/sim", s);
        assert_eq!(t.accept(&k(0)), Arrival::Fresh { missing: None });
        assert_eq!(t.accept(&k(0)), Arrival::Duplicate);
        assert_eq!(t.accept(&k(3)), Arrival::Fresh { missing: Some((1, 3)) });
        assert_eq!(t.missing("/sim"), 2);
        assert_eq!(t.accept(&k(1)), Arrival::Fresh { missing: None });
        assert_eq!(t.accept(&k(3)), Arrival::Duplicate);
        assert_eq!(t.accept(&k(2)), Arrival::Fresh { missing: None });
        assert_eq!(t.missing("/sim"), 0);
        assert_eq!(t.accept(&k(2)), Arrival::Duplicate);
        // Producers are independent.
        assert_eq!(t.accept(&MessageKey::new("/other", 0)), Arrival::Fresh { missing: None });
        assert_eq!(t.producers().count(), 2);
    }

    #[test]
    fn memory_stays_bounded_for_in_order_streams() {
        let mut t = SequenceTracker::new();
        for s in 0..10_000 {
            assert!(matches!(
                t.accept(&MessageKey::new("/p", s)),
                Arrival::Fresh { missing: None }
            ));
        }
        assert!(t.producers["/p"].ahead.is_empty());
        assert_eq!(t.producers["/p"].contiguous, 10_000);
    }

    #[test]
    fn every_item_has_exactly_one_owner_and_work_spreads() {
        for workers in 1..5u32 {
            let mut counts = vec![0u32; workers as usize];
            for producer in ["/a/pong_sim", "/b/pong_sim"] {
                for s in 0..4000 {
                    let o = owner(&MessageKey::new(producer, s), workers);
                    assert!(o < workers);
                    counts[o as usize] += 1;
                }
            }
            let fair = 8000 / workers;
            assert!(counts.iter().all(|&c| c > fair * 9 / 10), "{counts:?}");
        }
        assert_eq!(owner(&MessageKey::new("/x", 5), 0), 0);
    }
}
