//! The policies a node has received, by version: diagnosers and verifiers must work with the
//! policy a failure or a query names, which may be older or (still in flight) newer than the
//! latest weights to arrive.

use std::collections::BTreeMap;

use crate::policy::Policy;

/// Versions kept when no capacity is given.
pub const DEFAULT_KEPT: usize = 16;

/// Which policy to use for a given version.
pub enum Lookup<'a> {
    /// The exact version.
    Exact(&'a Policy),
    /// An older version that is no longer kept: the latest stands in for it.
    Latest(&'a Policy),
    /// A version that has not arrived yet (or no weights at all): wait for it.
    NotYet,
}

/// The last few policies by version.
pub struct PolicyBook {
    by_version: BTreeMap<u64, Policy>,
    capacity: usize,
}

impl Default for PolicyBook {
    fn default() -> Self {
        PolicyBook::new(DEFAULT_KEPT)
    }
}

impl PolicyBook {
    /// A book keeping `capacity` versions (at least 1).
    pub fn new(capacity: usize) -> PolicyBook {
        PolicyBook { by_version: BTreeMap::new(), capacity: capacity.max(1) }
    }

    /// Stores a policy; the oldest goes when the book is full. Returns false for a version
    /// already held (a duplicate delivery).
    pub fn insert(&mut self, policy: Policy) -> bool {
        if self.by_version.contains_key(&policy.version) {
            return false;
        }
        self.by_version.insert(policy.version, policy);
        while self.by_version.len() > self.capacity {
            self.by_version.pop_first();
        }
        true
    }

    /// The policy for `version`.
    pub fn lookup(&self, version: u64) -> Lookup<'_> {
        if let Some(p) = self.by_version.get(&version) {
            return Lookup::Exact(p);
        }
        match self.by_version.last_key_value() {
            Some((&latest, p)) if latest > version => Lookup::Latest(p),
            _ => Lookup::NotYet,
        }
    }

    /// The newest policy.
    pub fn latest(&self) -> Option<&Policy> {
        self.by_version.last_key_value().map(|(_, p)| p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pong::PongConfig;

    #[test]
    fn versions_are_found_waited_for_or_stood_in_for() {
        let base = Policy::new_random(&PongConfig::default(), &[4], 1).unwrap();
        let mut book = PolicyBook::new(2);
        assert!(matches!(book.lookup(0), Lookup::NotYet));
        for v in [3, 4, 5] {
            assert!(book.insert(Policy { version: v, ..base.clone() }));
        }
        assert!(!book.insert(Policy { version: 5, ..base.clone() }));
        assert!(matches!(book.lookup(4), Lookup::Exact(p) if p.version == 4));
        assert!(matches!(book.lookup(3), Lookup::Latest(p) if p.version == 5));
        assert!(matches!(book.lookup(6), Lookup::NotYet));
        assert_eq!(book.latest().map(|p| p.version), Some(5));
    }
}
