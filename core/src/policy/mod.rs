//! The policy: a small ReLU network over the Pong observation whose largest logit is the
//! action, its optimiser and its file format.
//!
//! The default size, 5-32-32-3 (64 ReLUs, 1,315 parameters), is chosen for verification: Z3
//! decides queries with about ten unstable ReLUs in a second and none with a hundred, so the
//! network is kept small enough that bound tightening can fix most ReLUs (see DESIGN.md).

mod adam;
mod file;
pub mod kernel;
pub mod lanes;
mod mlp;

pub use adam::Adam;
pub use file::{FORMAT_VERSION, MAGIC};
pub use mlp::{argmax, BatchScratch, Dense, ForwardScratch, Gradients, Mlp, MAX_LAYER_WIDTH};

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::pong::{Action, PongConfig, NUM_ACTIONS, OBS_DIM};

/// Hidden layer widths of a new policy unless told otherwise.
pub const DEFAULT_HIDDEN: [usize; 2] = [32, 32];

/// Why a network or a policy file was refused.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Layer shapes that do not fit together, or do not fit Pong.
    #[error("bad network shape: {0}")]
    Shape(String),
    /// A NaN or infinite parameter.
    #[error("non-finite parameter in {0}")]
    NonFinite(String),
    /// The file is not a policy file or is damaged.
    #[error("not a valid fmrl policy file: {0}")]
    Format(String),
    /// The file is a policy file of a format version this build does not know.
    #[error("policy file format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion {
        /// Version found in the file.
        found: u32,
        /// Version this build reads and writes.
        supported: u32,
    },
    /// Reading or writing failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// A Pong policy: the network plus a version number (increased by every update that is
/// published) and free-form provenance (who trained it, on how many steps or labels).
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    /// The network; its outputs are logits for [`Action::ALL`].
    pub net: Mlp,
    /// Monotone version number of these weights.
    pub version: u64,
    /// Provenance, stored in the file header as JSON.
    pub info: BTreeMap<String, serde_json::Value>,
}

impl Policy {
    /// A randomly initialised Pong policy with the given hidden widths.
    pub fn new_random(
        config: &PongConfig,
        hidden: &[usize],
        seed: u64,
    ) -> Result<Policy, PolicyError> {
        let mut sizes = vec![OBS_DIM];
        sizes.extend_from_slice(hidden);
        sizes.push(NUM_ACTIONS);
        let (offset, scale) = config.observation_normalizer();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let net = Mlp::new_random(&sizes, &offset, &scale, &mut rng)?;
        Ok(Policy { net, version: 0, info: BTreeMap::new() })
    }

    /// Wraps a network, checking that it maps Pong observations to Pong actions.
    pub fn from_net(net: Mlp) -> Result<Policy, PolicyError> {
        if net.input_dim() != OBS_DIM || net.output_dim() != NUM_ACTIONS {
            return Err(PolicyError::Shape(format!(
                "a Pong policy maps {OBS_DIM} inputs to {NUM_ACTIONS} actions, this network is {:?}",
                net.layer_sizes()
            )));
        }
        Ok(Policy { net, version: 0, info: BTreeMap::new() })
    }

    /// The greedy action: argmax of the logits, ties to the lowest index.
    pub fn act(&self, observation: &[f32; OBS_DIM], scratch: &mut ForwardScratch) -> Action {
        let mut logits = [0.0; NUM_ACTIONS];
        self.net.forward_into(observation, scratch, &mut logits);
        Action::from_index(argmax(&logits)).unwrap_or(Action::Stay)
    }

    /// Greedy actions for many observations at once (the batched kernel), written to
    /// `actions`; identical to calling [`Policy::act`] on each.
    pub fn act_rows(
        &self,
        observations: &[[f32; OBS_DIM]],
        scratch: &mut BatchScratch,
        logits: &mut Vec<f32>,
        actions: &mut Vec<Action>,
    ) {
        let flat = observations.as_flattened();
        logits.resize(observations.len() * NUM_ACTIONS, 0.0);
        self.net.forward_rows(flat, scratch, logits);
        actions.clear();
        actions.extend(
            logits
                .chunks_exact(NUM_ACTIONS)
                .map(|l| Action::from_index(argmax(l)).unwrap_or(Action::Stay)),
        );
    }
}

#[cfg(test)]
mod tests;
