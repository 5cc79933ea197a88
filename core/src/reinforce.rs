//! REINFORCE, as the paper's section 6 runs it: play serves with the stochastic policy, push up
//! the log-probability of every action of a returned serve and push down every action of a
//! missed one, then repeat.
//!
//! * Reward: +1 at the tick a serve is returned, -1 at the tick it is missed, 0 otherwise (and
//!   for truncated serves).
//! * Discounting: the return of tick `t` of a `T`-tick serve with final reward `r` is
//!   `r * gamma^(T-1-t)`, so late actions, which decide the outcome most directly, weigh most.
//! * Normalisation: the returns of each update's batch are standardised (mean 0, standard
//!   deviation 1). Subtracting the mean is a baseline: in a batch that mostly misses, the
//!   actions of the few returns get large positive weights.
//! * Update: one Adam step on `(1/N) sum_t -A_t log pi(a_t | s_t) - beta H(pi(. | s_t))` after every
//!   `episodes_per_update` finished serves, collected from `envs` games stepped as a batch. The
//!   entropy bonus `beta` (0.01) is the usual guard against the policy collapsing onto one
//!   action: without it, long runs here collapsed to always choosing the same action.
//!
//! Serves come from the [`Purpose::Training`] stream of the seed, actions are sampled from the
//! softmax with a ChaCha8 generator from the [`Purpose::Noise`] stream: a run is a pure
//! function of its configuration.

use ndarray::ArrayView2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::policy::{Adam, ForwardScratch, Policy, PolicyError, DEFAULT_HIDDEN};
use crate::pong::{Action, Outcome, PongBatch, PongConfig, PongError, NUM_ACTIONS, OBS_DIM};
use crate::seeds::{Purpose, SeedStream};
use crate::trajectory::{Trajectory, TrajectoryError};

/// Settings of a REINFORCE run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReinforceConfig {
    /// Environment ticks to train for (the sample budget).
    pub env_steps: u64,
    /// Games stepped together.
    pub envs: usize,
    /// Seed of the serve stream, the exploration noise and the initial weights.
    pub seed: u64,
    /// Hidden layer widths of a fresh policy.
    pub hidden: Vec<usize>,
    /// Adam step size.
    pub learning_rate: f32,
    /// Per-tick discount.
    pub gamma: f32,
    /// Finished serves per gradient step.
    pub episodes_per_update: usize,
    /// Weight of the entropy bonus in the loss.
    pub entropy_bonus: f32,
}

impl Default for ReinforceConfig {
    fn default() -> Self {
        ReinforceConfig {
            env_steps: 2_000_000,
            envs: 64,
            seed: 0,
            hidden: DEFAULT_HIDDEN.to_vec(),
            learning_rate: 3e-3,
            gamma: 0.98,
            episodes_per_update: 128,
            entropy_bonus: 0.01,
        }
    }
}

/// Why a REINFORCE run could not start.
#[derive(Debug, thiserror::Error)]
pub enum ReinforceError {
    /// A setting is out of range.
    #[error("invalid REINFORCE setting: {0}")]
    Config(String),
    /// The game configuration is invalid.
    #[error(transparent)]
    Pong(#[from] PongError),
    /// The initial policy could not be built.
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// Statistics of one gradient step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Gradient steps so far, this one included.
    pub update: u64,
    /// Environment ticks so far.
    pub env_steps: u64,
    /// Serves finished so far.
    pub episodes: u64,
    /// Miss rate of the serves in this update's batch (stochastic policy).
    pub batch_miss_rate: f64,
    /// Surrogate loss of this update.
    pub loss: f64,
    /// Mean undiscounted return of the serves in this update's batch (+1 returned, -1 missed,
    /// 0 cut off).
    #[serde(default)]
    pub mean_return: f64,
}

impl ReinforceConfig {
    fn validate(&self) -> Result<(), ReinforceError> {
        let bad = |m: &str| Err(ReinforceError::Config(m.into()));
        if self.envs == 0 {
            return bad("envs must be at least 1");
        }
        if self.episodes_per_update == 0 {
            return bad("episodes_per_update must be at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate must be finite and > 0");
        }
        if !(self.entropy_bonus.is_finite() && self.entropy_bonus >= 0.0) {
            return bad("entropy_bonus must be finite and >= 0");
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("gamma must be in (0, 1]");
        }
        Ok(())
    }
}

/// The learning half of REINFORCE: finished serves go in, and every `episodes_per_update`
/// serves one gradient step comes out. [`train`] feeds it from an in-process batch of games;
/// the learner node feeds it trajectories that simulators publish.
#[derive(Clone, Serialize, Deserialize)]
pub struct Learner {
    config: ReinforceConfig,
    optimiser: Adam,
    buffer: UpdateBuffer,
    stats: UpdateStats,
}

impl Learner {
    /// A learner for `policy` (the optimiser's moments are shaped after its network).
    pub fn new(policy: &Policy, config: &ReinforceConfig) -> Result<Learner, ReinforceError> {
        config.validate()?;
        Ok(Learner {
            config: config.clone(),
            optimiser: Adam::new(&policy.net, config.learning_rate),
            buffer: UpdateBuffer::default(),
            stats: UpdateStats::default(),
        })
    }

    /// Adds one finished serve: its observations (row-major, `OBS_DIM` per tick), the action
    /// index of every tick and its outcome.
    pub fn push_episode(&mut self, observations: &[f32], actions: &[usize], outcome: Outcome) {
        let reward = match outcome {
            Outcome::Returned => 1.0,
            Outcome::Missed => -1.0,
            Outcome::Truncated => 0.0,
        };
        self.buffer.push_episode(observations, actions, reward, self.config.gamma, outcome);
        self.stats.env_steps += actions.len() as u64;
        self.stats.episodes += 1;
    }

    /// Adds a recorded serve, replaying it to recover its observations.
    pub fn push_trajectory(
        &mut self,
        pong: &PongConfig,
        trajectory: &Trajectory,
    ) -> Result<Outcome, TrajectoryError> {
        let replay = trajectory.replay(pong)?;
        let mut observations = Vec::with_capacity(trajectory.actions.len() * OBS_DIM);
        for state in &replay.states[..trajectory.actions.len()] {
            observations.extend_from_slice(&state.observation());
        }
        let actions: Vec<usize> = trajectory.actions.iter().map(|a| a.index()).collect();
        self.push_episode(&observations, &actions, replay.outcome);
        Ok(replay.outcome)
    }

    /// Takes a gradient step on `policy` (and bumps its version) if enough serves are waiting.
    pub fn maybe_update(&mut self, policy: &mut Policy) -> Option<&UpdateStats> {
        if self.buffer.episodes < self.config.episodes_per_update {
            return None;
        }
        self.stats.update += 1;
        self.stats.batch_miss_rate = self.buffer.misses as f64 / self.buffer.episodes as f64;
        self.stats.mean_return = self.buffer.reward_sum / self.buffer.episodes as f64;
        self.stats.loss = self.buffer.apply(policy, &mut self.optimiser, self.config.entropy_bonus);
        policy.version += 1;
        Some(&self.stats)
    }

    /// Totals so far.
    pub fn stats(&self) -> &UpdateStats {
        &self.stats
    }
}

/// Trains a policy with REINFORCE, from `init` or from fresh weights. `on_update` sees every
/// gradient step with the current policy (for progress, logs and checkpoints). Returns the
/// final policy and the run's totals.
pub fn train(
    pong: &PongConfig,
    config: &ReinforceConfig,
    init: Option<Policy>,
    on_update: &mut dyn FnMut(&UpdateStats, &Policy),
) -> Result<(Policy, UpdateStats), ReinforceError> {
    config.validate()?;
    let mut policy = match init {
        Some(policy) => policy,
        None => Policy::new_random(pong, &config.hidden, config.seed)?,
    };
    let serves = SeedStream::new(config.seed, Purpose::Training);
    let mut rng =
        ChaCha8Rng::seed_from_u64(SeedStream::new(config.seed, Purpose::Noise).serve_seed(0));
    let mut next_serve = config.envs as u64;
    let seeds: Vec<u64> = (0..next_serve).map(|i| serves.serve_seed(i)).collect();
    let mut batch = PongBatch::new(pong.clone(), &seeds)?;
    let mut learner = Learner::new(&policy, config)?;

    let mut episode_obs: Vec<Vec<f32>> = vec![Vec::new(); config.envs];
    let mut episode_actions: Vec<Vec<usize>> = vec![Vec::new(); config.envs];
    let mut scratch = ForwardScratch::default();
    let mut actions = vec![Action::Stay; config.envs];
    let mut env_steps = 0u64;

    while env_steps < config.env_steps {
        for (i, state) in batch.states().iter().enumerate() {
            let obs = state.observation();
            let action = sample_action(&policy, &obs, &mut scratch, &mut rng);
            actions[i] = action;
            episode_obs[i].extend_from_slice(&obs);
            episode_actions[i].push(action.index());
        }
        let outcomes: Vec<Option<Outcome>> =
            batch.step(&actions).iter().map(|r| r.outcome).collect();
        env_steps += config.envs as u64;
        for (i, outcome) in outcomes.into_iter().enumerate() {
            let Some(outcome) = outcome else { continue };
            learner.push_episode(&episode_obs[i], &episode_actions[i], outcome);
            episode_obs[i].clear();
            episode_actions[i].clear();
            batch.reset_env(i, serves.serve_seed(next_serve));
            next_serve += 1;
        }
        if let Some(stats) = learner.maybe_update(&mut policy) {
            // Ticks of unfinished serves count too: the budget is simulator use.
            let stats = UpdateStats { env_steps, ..stats.clone() };
            on_update(&stats, &policy);
        }
    }
    let stats = UpdateStats { env_steps, ..learner.stats().clone() };
    policy.info.insert("trained_by".into(), "reinforce".into());
    policy.info.insert("env_steps".into(), stats.env_steps.into());
    policy.info.insert("episodes".into(), stats.episodes.into());
    policy.info.insert("seed".into(), config.seed.into());
    Ok((policy, stats))
}

/// Samples an action from the policy's softmax at `observation` (exploration for REINFORCE).
pub fn sample_action(
    policy: &Policy,
    observation: &[f32; OBS_DIM],
    scratch: &mut ForwardScratch,
    rng: &mut impl Rng,
) -> Action {
    let mut logits = [0.0f32; NUM_ACTIONS];
    policy.net.forward_into(observation, scratch, &mut logits);
    Action::ALL[sample_softmax(&logits, rng)]
}

fn sample_softmax(logits: &[f32; NUM_ACTIONS], rng: &mut impl Rng) -> usize {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let weights = logits.map(|v| (v - max).exp());
    let mut u = rng.random::<f32>() * weights.iter().sum::<f32>();
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    NUM_ACTIONS - 1
}

/// Finished serves waiting for the next gradient step.
#[derive(Clone, Default, Serialize, Deserialize)]
struct UpdateBuffer {
    observations: Vec<f32>,
    actions: Vec<usize>,
    returns: Vec<f32>,
    episodes: usize,
    misses: usize,
    /// Sum of the serves' undiscounted returns.
    #[serde(default)]
    reward_sum: f64,
}

impl UpdateBuffer {
    fn push_episode(
        &mut self,
        obs: &[f32],
        actions: &[usize],
        reward: f32,
        gamma: f32,
        outcome: Outcome,
    ) {
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(actions);
        let mut discounted = reward;
        let start = self.returns.len();
        self.returns.resize(start + actions.len(), 0.0);
        for g in self.returns[start..].iter_mut().rev() {
            *g = discounted;
            discounted *= gamma;
        }
        self.episodes += 1;
        self.misses += usize::from(outcome == Outcome::Missed);
        self.reward_sum += f64::from(reward);
    }

    /// Standardises the returns, takes one Adam step and empties the buffer.
    fn apply(&mut self, policy: &mut Policy, optimiser: &mut Adam, entropy_bonus: f32) -> f64 {
        let n = self.returns.len().max(1) as f64;
        let mean = self.returns.iter().map(|&g| f64::from(g)).sum::<f64>() / n;
        let var = self.returns.iter().map(|&g| (f64::from(g) - mean).powi(2)).sum::<f64>() / n;
        let std = var.sqrt();
        let mut loss = 0.0;
        // All-returned or all-missed batches carry no preference between actions.
        if std > 1e-6 {
            let advantages: Vec<f32> =
                self.returns.iter().map(|&g| ((f64::from(g) - mean) / std) as f32).collect();
            let rows = self.actions.len();
            if let Ok(x) = ArrayView2::from_shape((rows, OBS_DIM), &self.observations) {
                let (l, grads) =
                    policy.net.policy_loss(x, &self.actions, &advantages, entropy_bonus);
                optimiser.step(&mut policy.net, &grads);
                loss = l;
            }
        }
        *self = UpdateBuffer::default();
        loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::{PolicyController, RandomController};
    use crate::eval::evaluate;

    #[test]
    fn returns_are_discounted_from_the_final_reward() {
        let mut buffer = UpdateBuffer::default();
        let obs = vec![0.0; 3 * OBS_DIM];
        buffer.push_episode(&obs, &[0, 1, 2], -1.0, 0.5, Outcome::Missed);
        assert_eq!(buffer.returns, vec![-0.25, -0.5, -1.0]);
        assert_eq!((buffer.episodes, buffer.misses), (1, 1));
    }

    #[test]
    fn same_seed_same_policy() {
        let pong = PongConfig::default();
        let config = ReinforceConfig { env_steps: 100_000, ..ReinforceConfig::default() };
        let (a, _) = train(&pong, &config, None, &mut |_, _| {}).unwrap();
        let (b, _) = train(&pong, &config, None, &mut |_, _| {}).unwrap();
        assert_eq!(a, b);
        let other = ReinforceConfig { seed: 1, ..config };
        assert_ne!(train(&pong, &other, None, &mut |_, _| {}).unwrap().0, a);
    }

    /// A short run (a few seconds) must learn something real: its greedy policy misses far
    /// fewer held-out serves than random play on the same serves.
    #[test]
    fn short_run_beats_random_play_clearly() {
        let pong = PongConfig::default();
        let config =
            ReinforceConfig { env_steps: 4_000_000, seed: 11, ..ReinforceConfig::default() };
        let (policy, stats) = train(&pong, &config, None, &mut |_, _| {}).unwrap();
        assert!(stats.env_steps >= config.env_steps);
        let held_out = SeedStream::new(crate::seeds::HELD_OUT_SEED, Purpose::Evaluation);
        let trained =
            evaluate(&pong, &mut PolicyController::new(&policy), held_out, 5_000).unwrap();
        let random = evaluate(&pong, &mut RandomController::new(11), held_out, 5_000).unwrap();
        println!("REINFORCE miss rate {:.3}, random {:.3}", trained.miss_rate, random.miss_rate);
        assert!(
            trained.miss_rate < random.miss_rate - 0.3,
            "{:.3} vs random {:.3}",
            trained.miss_rate,
            random.miss_rate
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let pong = PongConfig::default();
        for config in [
            ReinforceConfig { envs: 0, ..ReinforceConfig::default() },
            ReinforceConfig { learning_rate: f32::NAN, ..ReinforceConfig::default() },
            ReinforceConfig { gamma: 0.0, ..ReinforceConfig::default() },
        ] {
            assert!(matches!(
                train(&pong, &config, None, &mut |_, _| {}),
                Err(ReinforceError::Config(_))
            ));
        }
    }
}
