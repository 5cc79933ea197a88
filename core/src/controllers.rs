//! Controllers that play Pong: the reference controllers (`oracle`, `chase`, `random`) and the
//! neural policy, behind one trait so evaluation treats them alike.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::policy::{ForwardScratch, Policy};
use crate::pong::{predict_crossing, Action, PongConfig, PongState};

/// Something that chooses an action for each of a batch of states.
pub trait Controller {
    /// Short name for reports.
    fn name(&self) -> String;
    /// Writes one action per state into `out`.
    fn act_batch(&mut self, states: &[PongState], out: &mut [Action]);
}

/// The action whose clamped paddle position ends nearest `target`, itself clamped into the
/// paddle range (the nearest point the paddle can reach: beyond an end, only standing exactly
/// at that end ties with moving there, so the paddle goes all the way); ties keep the paddle
/// still (then prefer left), so a controller settles instead of jittering.
pub fn move_toward(config: &PongConfig, paddle_x: f32, target: f32) -> Action {
    let (lo, hi) = config.paddle_range();
    let target = target.clamp(lo, hi);
    let distance =
        |a: Action| ((paddle_x + a.direction() * config.paddle_speed).clamp(lo, hi) - target).abs();
    [Action::Stay, Action::Left, Action::Right]
        .into_iter()
        .fold((Action::Stay, f32::INFINITY), |(best, d), a| {
            let da = distance(a);
            if da < d {
                (a, da)
            } else {
                (best, d)
            }
        })
        .0
}

/// Predicts where the ball will cross the paddle line (through wall reflections, with the
/// simulator's own arithmetic) and moves there. Never misses a feasible serve.
#[derive(Clone, Debug)]
pub struct Oracle {
    config: PongConfig,
}

impl Oracle {
    /// An oracle for games with `config`.
    pub fn new(config: PongConfig) -> Oracle {
        Oracle { config }
    }

    /// The oracle's action in one state.
    pub fn act(&self, state: &PongState) -> Action {
        match predict_crossing(&self.config, state) {
            Some((x, _)) => move_toward(&self.config, state.paddle_x, x),
            None => Action::Stay,
        }
    }
}

impl Controller for Oracle {
    fn name(&self) -> String {
        "oracle".into()
    }
    fn act_batch(&mut self, states: &[PongState], out: &mut [Action]) {
        for (state, action) in states.iter().zip(out) {
            *action = self.act(state);
        }
    }
}

/// Moves toward the ball's current `x`: no anticipation.
#[derive(Clone, Debug)]
pub struct Chase {
    config: PongConfig,
}

impl Chase {
    /// A chaser for games with `config`.
    pub fn new(config: PongConfig) -> Chase {
        Chase { config }
    }
}

impl Controller for Chase {
    fn name(&self) -> String {
        "chase".into()
    }
    fn act_batch(&mut self, states: &[PongState], out: &mut [Action]) {
        for (state, action) in states.iter().zip(out) {
            *action = move_toward(&self.config, state.paddle_x, state.ball_x);
        }
    }
}

/// Uniformly random actions from a seeded generator.
#[derive(Clone, Debug)]
pub struct RandomController {
    rng: ChaCha8Rng,
}

impl RandomController {
    /// A random controller whose choices are fixed by `seed`.
    pub fn new(seed: u64) -> RandomController {
        RandomController { rng: ChaCha8Rng::seed_from_u64(seed) }
    }
}

impl Controller for RandomController {
    fn name(&self) -> String {
        "random".into()
    }
    fn act_batch(&mut self, _states: &[PongState], out: &mut [Action]) {
        for action in out {
            *action = Action::ALL[self.rng.random_range(0..Action::ALL.len())];
        }
    }
}

/// The greedy neural policy.
#[derive(Clone, Debug)]
pub struct PolicyController<'a> {
    policy: &'a Policy,
    scratch: ForwardScratch,
}

impl<'a> PolicyController<'a> {
    /// Plays `policy` greedily.
    pub fn new(policy: &'a Policy) -> PolicyController<'a> {
        PolicyController { policy, scratch: ForwardScratch::default() }
    }
}

impl Controller for PolicyController<'_> {
    fn name(&self) -> String {
        format!("policy v{}", self.policy.version)
    }
    fn act_batch(&mut self, states: &[PongState], out: &mut [Action]) {
        for (state, action) in states.iter().zip(out) {
            *action = self.policy.act(&state.observation(), &mut self.scratch);
        }
    }
}
