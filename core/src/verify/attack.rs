//! A cheap search for counterexamples before any proof: uniform random points of the box, then
//! projected sign-gradient ascent (PGD) on the best competing logit's margin. Everything runs on
//! the deployed `f32` network, so what it finds is a counterexample of the policy as it acts.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::policy::{argmax, Mlp};

/// Effort of the attack.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AttackConfig {
    /// Uniform random points tried first.
    pub random_samples: usize,
    /// Gradient ascents, from the centre and random points.
    pub pgd_starts: usize,
    /// Steps per ascent.
    pub pgd_steps: usize,
}

impl Default for AttackConfig {
    fn default() -> Self {
        AttackConfig { random_samples: 64, pgd_starts: 4, pgd_steps: 20 }
    }
}

/// Looks for `x` in `[lo, hi]` whose greedy action is not `action`; `seed` makes it repeatable.
pub fn attack(
    net: &Mlp,
    lo: &[f32],
    hi: &[f32],
    action: usize,
    config: &AttackConfig,
    seed: u64,
) -> Option<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let changes = |x: &[f32]| argmax(&net.forward(x)) != action;
    let sample = |rng: &mut ChaCha8Rng| -> Vec<f32> {
        lo.iter().zip(hi).map(|(&l, &h)| if l < h { rng.random_range(l..=h) } else { l }).collect()
    };
    let centre: Vec<f32> = lo.iter().zip(hi).map(|(l, h)| l + (h - l) / 2.0).collect();
    if changes(&centre) {
        return Some(centre);
    }
    for _ in 0..config.random_samples {
        let x = sample(&mut rng);
        if changes(&x) {
            return Some(x);
        }
    }
    let outputs = net.output_dim();
    for start in 0..config.pgd_starts {
        let mut x = if start == 0 { centre.clone() } else { sample(&mut rng) };
        for step in 0..config.pgd_steps {
            let logits = net.forward(&x);
            // The competitor closest to winning.
            let rival = (0..outputs)
                .filter(|&a| a != action)
                .max_by(|&a, &b| logits[a].total_cmp(&logits[b]))?;
            let mut c = vec![0.0; outputs];
            c[rival] = 1.0;
            c[action] = -1.0;
            let (_, grad) = net.input_gradient(&x, &c);
            let shrink = 1.0 - step as f32 / config.pgd_steps as f32;
            for d in 0..x.len() {
                let size = (hi[d] - lo[d]) / 4.0 * shrink;
                x[d] = (x[d] + size * grad[d].signum()).clamp(lo[d], hi[d]);
            }
            if changes(&x) {
                return Some(x);
            }
        }
    }
    None
}
