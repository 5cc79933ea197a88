//! Seed streams: where every serve's 64-bit seed comes from.
//!
//! A stream is named by a user seed and a [`Purpose`]; serve `i` of the stream has the seed
//! `mix(mix(seed ^ purpose_tag) + i)`, with `mix` the SplitMix64 finaliser. Different purposes
//! give unrelated streams for the same user seed, so the held-out evaluation serves are never
//! training serves (a collision between two 64-bit seeds has probability about
//! `n^2 / 2^65`, i.e. none in practice).

use serde::{Deserialize, Serialize};

/// User seed of the held-out evaluation set that every reported miss rate uses by default.
pub const HELD_OUT_SEED: u64 = 1;

/// What a stream of serves is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Purpose {
    /// Rollouts that training learns from.
    Training,
    /// The fixed set on which the best policy is chosen during training.
    Validation,
    /// Held-out evaluation: `fmrl eval` and every reported miss rate.
    Evaluation,
    /// Exploration noise and other randomness inside an algorithm.
    Noise,
}

impl Purpose {
    fn tag(self) -> u64 {
        match self {
            Purpose::Training => 0x7472_6169_6e69_6e67,
            Purpose::Validation => 0x7661_6c69_6461_7465,
            Purpose::Evaluation => 0x6576_616c_7561_7465,
            Purpose::Noise => 0x6e6f_6973_6500_0000,
        }
    }
}

/// SplitMix64's output function: a bijection on `u64` with good avalanche.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A stream of serve seeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedStream {
    /// The user-facing seed.
    pub seed: u64,
    /// What the stream is for.
    pub purpose: Purpose,
    base: u64,
}

impl SeedStream {
    /// The stream for `seed` and `purpose`.
    pub fn new(seed: u64, purpose: Purpose) -> SeedStream {
        SeedStream { seed, purpose, base: mix(seed ^ purpose.tag()) }
    }

    /// Seed of serve number `index`.
    pub fn serve_seed(&self, index: u64) -> u64 {
        mix(self.base.wrapping_add(index))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn purposes_give_disjoint_streams() {
        let mut seen = HashSet::new();
        for purpose in [Purpose::Training, Purpose::Validation, Purpose::Evaluation] {
            let stream = SeedStream::new(7, purpose);
            for i in 0..10_000 {
                assert!(seen.insert(stream.serve_seed(i)), "seed collision in {purpose:?} at {i}");
            }
        }
    }

    #[test]
    fn streams_are_reproducible() {
        let a = SeedStream::new(42, Purpose::Training);
        let b = SeedStream::new(42, Purpose::Training);
        assert_eq!(a.serve_seed(123), b.serve_seed(123));
        assert_ne!(a.serve_seed(123), SeedStream::new(43, Purpose::Training).serve_seed(123));
    }
}
