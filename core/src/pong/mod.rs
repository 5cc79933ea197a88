//! Pong: the environment every other part of fmrl trains, diagnoses and verifies against.
//!
//! # Physics
//!
//! * The field is a continuous rectangle `[0, width] x [0, height]` in *field units*
//!   (default 1 x 1). Time is discrete: one [`Pong::step`] is one tick; speeds are field units
//!   per tick. Everything is `f32` and every operation is deterministic, so a trajectory is a
//!   pure function of its initial state and its actions, bit for bit.
//! * The agent's paddle moves horizontally along the bottom line `y = 0`. Its centre `x` stays
//!   in `[paddle_half_width, width - paddle_half_width]`; each tick it moves `paddle_speed` to the
//!   left, stays, or moves `paddle_speed` to the right ([`Action`]), then is clamped.
//! * The computer opponent's paddle is at the top line `y = height`. It serves the ball and then
//!   tracks the ball's `x` at `paddle_speed`; it never affects the outcome of a serve.
//! * The ball is a point moving at constant velocity `(vx, vy)`. Its `x` reflects off the side
//!   walls `x = 0` and `x = width` (mirror position, negate `vx`).
//! * Order within a tick: the paddle moves, the opponent moves, the ball moves (with wall
//!   reflection), the tick counter increases. If the ball is then at or below `y = 0` the serve
//!   is over: *returned* if `|ball_x - paddle_x| <= paddle_half_width` (less `catch_margin`,
//!   zero by default), or if the paddle stands at the end of its range and the ball is between
//!   it and that wall ([`reaches`]); else *missed*.
//!
//! # Serves and episodes
//!
//! An episode is one serve, from the opponent's paddle to the bottom line. [`Pong::reset`] draws
//! the serve from a 64-bit seed (ChaCha8): the opponent's (and so the ball's) `x` uniformly in the
//! paddle range, the ball at `y = height`, `vx` uniformly in `[-ball_speed_x_max,
//! ball_speed_x_max]`, `vy` uniformly in `[-ball_speed_y_max, -ball_speed_y_min]` and the agent's
//! paddle uniformly in its range. The episode *terminates* when the ball reaches the bottom line
//! (reward +1 for a return, -1 for a miss, 0 on every other tick) and is *truncated* after
//! `max_steps` ticks (impossible with the default speeds; kept as a guard).
//! A miss is the safety violation that diagnosis and verification are about.
//!
//! # Difficulty and feasibility
//!
//! With the defaults the ball crosses the field in 50 to 80 ticks and can move sideways at up to
//! 0.03 per tick, faster than the paddle's 0.02: following the ball's current `x` (the `chase`
//! controller) falls behind and misses often, so anticipation matters. The paddle can still
//! cross the whole paddle range (`width - 2 * paddle_half_width`) in the fastest descent, so a
//! controller that predicts where the ball will cross the bottom line (the `oracle`) never
//! misses; [`PongConfig::validate`] checks that margin.

mod batch;

pub use batch::PongBatch;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Length of the observation vector a policy sees: ball x, y, vx, vy and paddle x.
pub const OBS_DIM: usize = 5;
/// Number of discrete actions.
pub const NUM_ACTIONS: usize = 3;
/// Names of the observation components, in order.
pub const OBS_NAMES: [&str; OBS_DIM] = ["ball_x", "ball_y", "ball_vx", "ball_vy", "paddle_x"];

/// The agent's discrete action. The numeric value is the policy network's output index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Action {
    /// Move the paddle `paddle_speed` toward `x = 0`.
    Left = 0,
    /// Keep the paddle where it is.
    Stay = 1,
    /// Move the paddle `paddle_speed` toward `x = width`.
    Right = 2,
}

impl Action {
    /// All actions in index order.
    pub const ALL: [Action; NUM_ACTIONS] = [Action::Left, Action::Stay, Action::Right];

    /// The action for a network output index, if it is one.
    pub fn from_index(index: usize) -> Option<Action> {
        Self::ALL.get(index).copied()
    }

    /// The network output index of this action.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Direction of paddle motion: -1, 0 or +1.
    pub fn direction(self) -> f32 {
        match self {
            Action::Left => -1.0,
            Action::Stay => 0.0,
            Action::Right => 1.0,
        }
    }
}

/// Errors from the simulator: a configuration or a state that cannot be simulated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PongError {
    /// A configuration parameter is out of range.
    #[error("invalid Pong configuration: {0}")]
    InvalidConfig(String),
    /// A state given to [`Pong::reset_to`] is not a state of this game.
    #[error("invalid Pong state: {0}")]
    InvalidState(String),
}

/// Game parameters. The defaults are the game every result in fmrl's docs refers to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PongConfig {
    /// Field width (field units).
    pub width: f32,
    /// Field height (field units).
    pub height: f32,
    /// Half the width of the agent's paddle.
    pub paddle_half_width: f32,
    /// Paddle displacement per tick for `Left` and `Right`.
    pub paddle_speed: f32,
    /// Slowest vertical ball speed of a serve (per tick, positive).
    pub ball_speed_y_min: f32,
    /// Fastest vertical ball speed of a serve (per tick, positive).
    pub ball_speed_y_max: f32,
    /// Largest horizontal ball speed of a serve (per tick).
    pub ball_speed_x_max: f32,
    /// Ticks after which an episode is truncated.
    pub max_steps: u32,
    /// Taken off the half width for a return: the ball must land within `paddle_half_width -
    /// catch_margin` of the paddle's centre (or between it and the wall at an end of its
    /// range). Zero in the game every result refers to; DAgger may train in a stricter game
    /// (`fmrl train dagger --catch-margin`), which leaves the policy the room that a proof
    /// over boxes of serves needs ([`crate::certify`]).
    #[serde(default)]
    pub catch_margin: f32,
}

impl Default for PongConfig {
    fn default() -> Self {
        PongConfig {
            width: 1.0,
            height: 1.0,
            paddle_half_width: 0.05,
            paddle_speed: 0.02,
            ball_speed_y_min: 0.0125,
            ball_speed_y_max: 0.02,
            ball_speed_x_max: 0.03,
            max_steps: 400,
            catch_margin: 0.0,
        }
    }
}

impl PongConfig {
    /// Checks that every parameter is finite and positive, that serves end before truncation
    /// and that a perfect controller exists (the paddle can cross its range in the fastest
    /// descent).
    pub fn validate(&self) -> Result<(), PongError> {
        let fields = [
            ("width", self.width),
            ("height", self.height),
            ("paddle_half_width", self.paddle_half_width),
            ("paddle_speed", self.paddle_speed),
            ("ball_speed_y_min", self.ball_speed_y_min),
            ("ball_speed_y_max", self.ball_speed_y_max),
            ("ball_speed_x_max", self.ball_speed_x_max),
        ];
        for (name, value) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(PongError::InvalidConfig(format!(
                    "{name} must be finite and > 0, got {value}"
                )));
            }
        }
        let bad = |msg: String| Err(PongError::InvalidConfig(msg));
        if !(self.catch_margin.is_finite() && self.catch_margin >= 0.0) {
            return bad(format!("catch_margin must be finite and >= 0, got {}", self.catch_margin));
        }
        // A paddle on its lattice of steps always has a position within half a step of the
        // ball; a narrower catch would leave some serves out of every controller's reach.
        if self.catch_half_width() < self.paddle_speed / 2.0 {
            return bad(format!(
                "catch_margin {} leaves a catch of {} each side, less than half a paddle step \
                 ({}): give a margin of at most {}",
                self.catch_margin,
                self.catch_half_width(),
                self.paddle_speed / 2.0,
                self.paddle_half_width - self.paddle_speed / 2.0
            ));
        }
        if 2.0 * self.paddle_half_width >= self.width {
            return bad("the paddle must be narrower than the field".into());
        }
        if self.ball_speed_y_min > self.ball_speed_y_max {
            return bad("ball_speed_y_min must not exceed ball_speed_y_max".into());
        }
        if self.ball_speed_x_max >= self.width {
            return bad("ball_speed_x_max must be below the field width".into());
        }
        let slowest_descent = (self.height / self.ball_speed_y_min).ceil();
        if slowest_descent >= self.max_steps as f32 {
            return bad(format!(
                "max_steps {} is too small: the slowest serve needs {slowest_descent} ticks",
                self.max_steps
            ));
        }
        let fastest_descent = (self.height / self.ball_speed_y_max).floor();
        let reach = fastest_descent * self.paddle_speed;
        let needed = self.width - 2.0 * self.paddle_half_width;
        if reach < needed {
            return bad(format!(
                "infeasible game: in the fastest serve the paddle can move {reach}, \
                 but may need {needed}"
            ));
        }
        Ok(())
    }

    /// This game with `margin` as its catch margin, refused if it leaves no catch.
    pub fn with_catch_margin(&self, margin: f32) -> Result<PongConfig, PongError> {
        let game = PongConfig { catch_margin: margin, ..self.clone() };
        game.validate()?;
        Ok(game)
    }

    /// How far from the paddle's centre a ball is returned: `paddle_half_width - catch_margin`
    /// (in `f32`, as [`reaches`] computes it).
    pub fn catch_half_width(&self) -> f32 {
        self.paddle_half_width - self.catch_margin
    }

    /// Lowest and highest centre position of a paddle.
    pub fn paddle_range(&self) -> (f32, f32) {
        (self.paddle_half_width, self.width - self.paddle_half_width)
    }

    /// Per-component `(offset, scale)` that maps observations to roughly `[-1, 1]`:
    /// `normalised = (obs - offset) * scale`. Policies store it with their weights.
    pub fn observation_normalizer(&self) -> ([f32; OBS_DIM], [f32; OBS_DIM]) {
        let vy_mid = -(self.ball_speed_y_min + self.ball_speed_y_max) / 2.0;
        let vy_half = ((self.ball_speed_y_max - self.ball_speed_y_min) / 2.0).max(f32::EPSILON);
        let offset = [self.width / 2.0, self.height / 2.0, 0.0, vy_mid, self.width / 2.0];
        let scale = [
            2.0 / self.width,
            2.0 / self.height,
            1.0 / self.ball_speed_x_max,
            1.0 / vy_half,
            2.0 / self.width,
        ];
        (offset, scale)
    }
}

/// The complete state of one game: enough to continue it exactly ([`Pong::reset_to`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PongState {
    /// Ball position, horizontal.
    pub ball_x: f32,
    /// Ball position, vertical (0 is the agent's line).
    pub ball_y: f32,
    /// Ball velocity, horizontal, per tick.
    pub ball_vx: f32,
    /// Ball velocity, vertical, per tick (negative: toward the agent).
    pub ball_vy: f32,
    /// Centre of the agent's paddle.
    pub paddle_x: f32,
    /// Centre of the opponent's paddle.
    pub opponent_x: f32,
    /// Ticks since the serve.
    pub step: u32,
}

impl PongState {
    /// The observation vector a policy sees (see [`OBS_NAMES`]).
    pub fn observation(&self) -> [f32; OBS_DIM] {
        [self.ball_x, self.ball_y, self.ball_vx, self.ball_vy, self.paddle_x]
    }

    /// Checks that this is a state of the game under `config`: finite, inside the field, paddles
    /// in range, the ball above the agent's line and moving toward it at a representable speed.
    pub fn validate(&self, config: &PongConfig) -> Result<(), PongError> {
        let bad = |msg: String| Err(PongError::InvalidState(msg));
        let values = [
            ("ball_x", self.ball_x),
            ("ball_y", self.ball_y),
            ("ball_vx", self.ball_vx),
            ("ball_vy", self.ball_vy),
            ("paddle_x", self.paddle_x),
            ("opponent_x", self.opponent_x),
        ];
        for (name, value) in values {
            if !value.is_finite() {
                return bad(format!("{name} is {value}"));
            }
        }
        if !(0.0..=config.width).contains(&self.ball_x) {
            return bad(format!("ball_x {} is outside [0, {}]", self.ball_x, config.width));
        }
        if !(self.ball_y > 0.0 && self.ball_y <= config.height) {
            return bad(format!("ball_y {} is outside (0, {}]", self.ball_y, config.height));
        }
        if self.ball_vx.abs() > config.ball_speed_x_max {
            return bad(format!("|ball_vx| {} exceeds {}", self.ball_vx, config.ball_speed_x_max));
        }
        if !(self.ball_vy < 0.0 && -self.ball_vy <= config.ball_speed_y_max) {
            return bad(format!(
                "ball_vy {} is not in [-{}, 0)",
                self.ball_vy, config.ball_speed_y_max
            ));
        }
        let (lo, hi) = config.paddle_range();
        for (name, x) in [("paddle_x", self.paddle_x), ("opponent_x", self.opponent_x)] {
            if !(lo..=hi).contains(&x) {
                return bad(format!("{name} {x} is outside [{lo}, {hi}]"));
            }
        }
        if self.step >= config.max_steps {
            return bad(format!("step {} is not below max_steps {}", self.step, config.max_steps));
        }
        Ok(())
    }
}

/// How a serve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Outcome {
    /// The agent's paddle met the ball.
    Returned,
    /// The ball crossed the agent's line outside the paddle: the safety violation.
    Missed,
    /// The episode hit `max_steps` first.
    Truncated,
}

/// What one tick produced, in Gymnasium's vocabulary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult {
    /// +1 for a return, -1 for a miss, 0 otherwise.
    pub reward: f32,
    /// The serve is over (returned or missed).
    pub terminated: bool,
    /// The serve was cut off at `max_steps`.
    pub truncated: bool,
    /// Set on the tick the episode ends.
    pub outcome: Option<Outcome>,
}

impl StepResult {
    /// Whether the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Draws the serve for `seed` (see the module docs for the distribution).
pub fn serve(config: &PongConfig, seed: u64) -> PongState {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = config.paddle_range();
    let opponent_x = lo + (hi - lo) * rng.random::<f32>();
    let ball_vx = config.ball_speed_x_max * (2.0 * rng.random::<f32>() - 1.0);
    let vy_span = config.ball_speed_y_max - config.ball_speed_y_min;
    let ball_vy = -(config.ball_speed_y_min + vy_span * rng.random::<f32>());
    let paddle_x = lo + (hi - lo) * rng.random::<f32>();
    PongState {
        ball_x: opponent_x,
        ball_y: config.height,
        ball_vx,
        ball_vy,
        paddle_x,
        opponent_x,
        step: 0,
    }
}

/// Advances `state` by one tick with `action`. This is the single definition of the physics;
/// [`Pong`], [`PongBatch`] and every predictor use it.
pub fn advance(config: &PongConfig, state: &mut PongState, action: Action) -> StepResult {
    let (lo, hi) = config.paddle_range();
    state.paddle_x = (state.paddle_x + action.direction() * config.paddle_speed).clamp(lo, hi);
    let toward_ball =
        (state.ball_x - state.opponent_x).clamp(-config.paddle_speed, config.paddle_speed);
    state.opponent_x = (state.opponent_x + toward_ball).clamp(lo, hi);
    advance_ball(config, state);
    state.step += 1;
    if state.ball_y <= 0.0 {
        let returned = reaches(config, state.ball_x, state.paddle_x);
        let (reward, outcome) =
            if returned { (1.0, Outcome::Returned) } else { (-1.0, Outcome::Missed) };
        StepResult { reward, terminated: true, truncated: false, outcome: Some(outcome) }
    } else if state.step >= config.max_steps {
        StepResult {
            reward: 0.0,
            terminated: false,
            truncated: true,
            outcome: Some(Outcome::Truncated),
        }
    } else {
        StepResult { reward: 0.0, terminated: false, truncated: false, outcome: None }
    }
}

/// Whether a paddle centred at `paddle_x` meets a ball crossing the bottom line at `ball_x`:
/// within [`PongConfig::catch_half_width`] (the half width, with the defaults), or beyond the
/// paddle's end of the field when the paddle stands at that end of its range (it touches the
/// wall, so nothing passes between them). The second case is empty in real numbers; in `f32`,
/// `width - f32(width - paddle_half_width)` can exceed `paddle_half_width` (with the defaults,
/// `1.0 - f32(0.95) > f32(0.05)`), which would leave a ball on the wall out of every
/// controller's reach.
pub fn reaches(config: &PongConfig, ball_x: f32, paddle_x: f32) -> bool {
    let (lo, hi) = config.paddle_range();
    let gap = ball_x - paddle_x;
    gap.abs() <= config.catch_half_width()
        || (paddle_x >= hi && gap >= 0.0)
        || (paddle_x <= lo && gap <= 0.0)
}

fn advance_ball(config: &PongConfig, state: &mut PongState) {
    let mut x = state.ball_x + state.ball_vx;
    if x < 0.0 {
        x = -x;
        state.ball_vx = -state.ball_vx;
    } else if x > config.width {
        x = 2.0 * config.width - x;
        state.ball_vx = -state.ball_vx;
    }
    state.ball_x = x;
    state.ball_y += state.ball_vy;
}

/// Where the ball will be when it reaches the agent's line, and in how many ticks, following the
/// exact same arithmetic as [`advance`] (the ball's motion does not depend on the paddles).
/// `None` if it would not arrive before truncation.
pub fn predict_crossing(config: &PongConfig, state: &PongState) -> Option<(f32, u32)> {
    let mut ball = *state;
    let mut ticks = 0;
    while ball.step < config.max_steps {
        advance_ball(config, &mut ball);
        ball.step += 1;
        ticks += 1;
        if ball.ball_y <= 0.0 {
            return Some((ball.ball_x, ticks));
        }
    }
    None
}

/// One Pong game with Gymnasium-style `reset`, `reset_to` and `step`.
#[derive(Clone, Debug)]
pub struct Pong {
    config: PongConfig,
    state: PongState,
    done: Option<StepResult>,
}

impl Pong {
    /// A game with `config`, already reset to the serve of seed 0.
    pub fn new(config: PongConfig) -> Result<Pong, PongError> {
        config.validate()?;
        let state = serve(&config, 0);
        Ok(Pong { config, state, done: None })
    }

    /// The game's configuration.
    pub fn config(&self) -> &PongConfig {
        &self.config
    }

    /// The current state.
    pub fn state(&self) -> &PongState {
        &self.state
    }

    /// Starts the serve drawn from `seed` and returns its initial state.
    pub fn reset(&mut self, seed: u64) -> PongState {
        self.state = serve(&self.config, seed);
        self.done = None;
        self.state
    }

    /// Continues from an arbitrary valid state (for diagnosis, counterexamples and replay).
    pub fn reset_to(&mut self, state: PongState) -> Result<(), PongError> {
        state.validate(&self.config)?;
        self.state = state;
        self.done = None;
        Ok(())
    }

    /// Advances one tick. Stepping a finished episode changes nothing and repeats its final
    /// result with reward 0, so a caller that steps too far cannot corrupt a trajectory.
    pub fn step(&mut self, action: Action) -> StepResult {
        if let Some(done) = self.done {
            return StepResult { reward: 0.0, ..done };
        }
        let result = advance(&self.config, &mut self.state, action);
        if result.done() {
            self.done = Some(result);
        }
        result
    }
}

#[cfg(test)]
mod tests;
