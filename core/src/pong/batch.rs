//! A batch of independent games stepped together: the simulator's unit of work for training,
//! evaluation and the DDS pipeline (one message per batch step).

use super::{advance, serve, Action, PongConfig, PongError, PongState, StepResult, OBS_DIM};

/// `N` independent games. Each game evolves exactly as a [`super::Pong`] would; finished games
/// stay finished until [`PongBatch::reset_env`] starts a new serve in them.
#[derive(Clone, Debug)]
pub struct PongBatch {
    config: PongConfig,
    states: Vec<PongState>,
    done: Vec<bool>,
    results: Vec<StepResult>,
}

impl PongBatch {
    /// `n` games, each reset to the serve of its seed in `seeds` (so `n = seeds.len()`).
    pub fn new(config: PongConfig, seeds: &[u64]) -> Result<PongBatch, PongError> {
        config.validate()?;
        let states = seeds.iter().map(|&seed| serve(&config, seed)).collect();
        let idle = StepResult { reward: 0.0, terminated: false, truncated: false, outcome: None };
        Ok(PongBatch {
            config,
            states,
            done: vec![false; seeds.len()],
            results: vec![idle; seeds.len()],
        })
    }

    /// Number of games.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the batch holds no game.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The games' configuration.
    pub fn config(&self) -> &PongConfig {
        &self.config
    }

    /// Current states, one per game.
    pub fn states(&self) -> &[PongState] {
        &self.states
    }

    /// Whether game `i` has finished its serve.
    pub fn is_done(&self, i: usize) -> bool {
        self.done[i]
    }

    /// Starts the serve of `seed` in game `i`.
    pub fn reset_env(&mut self, i: usize, seed: u64) {
        self.states[i] = serve(&self.config, seed);
        self.done[i] = false;
    }

    /// Puts game `i` into a given valid state.
    pub fn reset_env_to(&mut self, i: usize, state: PongState) -> Result<(), PongError> {
        state.validate(&self.config)?;
        self.states[i] = state;
        self.done[i] = false;
        Ok(())
    }

    /// Writes the observations of all games, row-major (`len() * OBS_DIM` values).
    pub fn observations_into(&self, out: &mut [f32]) {
        assert_eq!(out.len(), self.len() * OBS_DIM, "observation buffer has the wrong length");
        for (row, state) in out.chunks_exact_mut(OBS_DIM).zip(&self.states) {
            row.copy_from_slice(&state.observation());
        }
    }

    /// Advances every unfinished game by one tick with its action; finished games are left
    /// as they are and report an idle result (not done, reward 0) until reset.
    pub fn step(&mut self, actions: &[Action]) -> &[StepResult] {
        let all: Vec<usize> = (0..self.len()).collect();
        self.step_selected(&all, actions)
    }

    /// Like [`PongBatch::step`] for the games in `selected` only; the others keep their state
    /// (a simulator playing part of its batch) and report an idle result.
    pub fn step_selected(&mut self, selected: &[usize], actions: &[Action]) -> &[StepResult] {
        assert_eq!(actions.len(), self.len(), "one action per game");
        let mut chosen = vec![false; self.len()];
        for &i in selected {
            if let Some(c) = chosen.get_mut(i) {
                *c = true;
            }
        }
        let idle = StepResult { reward: 0.0, terminated: false, truncated: false, outcome: None };
        let games = self.states.iter_mut().zip(&mut self.done).zip(&mut self.results);
        for ((((state, done), result), &action), selected) in games.zip(actions).zip(chosen) {
            *result = if *done || !selected {
                idle
            } else {
                let step = advance(&self.config, state, action);
                *done = step.done();
                step
            };
        }
        &self.results
    }
}
