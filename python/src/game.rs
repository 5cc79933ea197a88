//! The game for Python: one serve at a time ([`Game`]) or `n` games stepped in one call
//! ([`VectorGame`]), both over [`fmrl_core::pong`]'s single definition of the physics.

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use fmrl_core::pong::{Action, Outcome, Pong, PongBatch, PongConfig, PongState, OBS_DIM};
use fmrl_core::seeds::{Purpose, SeedStream};

use crate::{config_from_json, value_error};

/// The action of index `a`, or a `ValueError` that says which are valid.
pub fn action_of(a: i64) -> PyResult<Action> {
    action_at(a)
        .ok_or_else(|| value_error(format!("action {a} is not 0 (left), 1 (stay) or 2 (right)")))
}

/// The action of index `a`, if there is one.
fn action_at(a: i64) -> Option<Action> {
    usize::try_from(a).ok().and_then(Action::from_index)
}

/// How a serve ended, by the name Python sees.
pub fn outcome_name(outcome: Outcome) -> &'static str {
    match outcome {
        Outcome::Returned => "returned",
        Outcome::Missed => "missed",
        Outcome::Truncated => "truncated",
    }
}

fn closed() -> PyErr {
    PyRuntimeError::new_err("the environment is closed: make a new one")
}

/// The state as a dict of its seven fields.
fn state_dict<'py>(py: Python<'py>, s: &PongState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ball_x", s.ball_x)?;
    d.set_item("ball_y", s.ball_y)?;
    d.set_item("ball_vx", s.ball_vx)?;
    d.set_item("ball_vy", s.ball_vy)?;
    d.set_item("paddle_x", s.paddle_x)?;
    d.set_item("opponent_x", s.opponent_x)?;
    d.set_item("step", s.step)?;
    Ok(d)
}

fn state_from(d: &Bound<'_, PyDict>) -> PyResult<PongState> {
    let f = |k: &str| -> PyResult<f32> {
        d.get_item(k)?.ok_or_else(|| value_error(format!("the state has no {k:?}")))?.extract()
    };
    let step = match d.get_item("step")? {
        Some(v) => v.extract()?,
        None => 0,
    };
    Ok(PongState {
        ball_x: f("ball_x")?,
        ball_y: f("ball_y")?,
        ball_vx: f("ball_vx")?,
        ball_vy: f("ball_vy")?,
        paddle_x: f("paddle_x")?,
        opponent_x: f("opponent_x")?,
        step,
    })
}

/// One game, one serve at a time.
#[pyclass(module = "fmrl._fmrl")]
pub struct Game {
    game: Option<Pong>,
    /// The current serve has ended: only a reset may follow.
    over: bool,
}

impl Game {
    fn game(&mut self) -> PyResult<&mut Pong> {
        self.game.as_mut().ok_or_else(closed)
    }
}

#[pymethods]
impl Game {
    /// A game with the configuration `config` (JSON), waiting for its first serve.
    #[new]
    fn new(config: &str) -> PyResult<Game> {
        let game = Pong::new(config_from_json(config)?).map_err(value_error)?;
        Ok(Game { game: Some(game), over: true })
    }

    /// Starts the serve drawn from `serve_seed`; its observation.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        serve_seed: u64,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let state = self.game()?.reset(serve_seed);
        self.over = false;
        Ok(PyArray1::from_slice(py, &state.observation()))
    }

    /// Continues from `state` (a dict as [`Game::state`] gives), checked against the game.
    fn reset_to<'py>(
        &mut self,
        py: Python<'py>,
        state: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let state = state_from(state)?;
        self.game()?.reset_to(state).map_err(value_error)?;
        self.over = false;
        Ok(PyArray1::from_slice(py, &state.observation()))
    }

    /// One tick with action `action` (0 left, 1 stay, 2 right): observation, reward,
    /// terminated, truncated and how the serve ended (`None` while it goes on).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f32, bool, bool, Option<&'static str>)> {
        let action = action_of(action)?;
        if self.game.is_some() && self.over {
            return Err(PyRuntimeError::new_err("the serve is over: call reset() first"));
        }
        let game = self.game()?;
        let r = game.step(action);
        let obs = PyArray1::from_slice(py, &game.state().observation());
        self.over = r.done();
        Ok((obs, r.reward, r.terminated, r.truncated, r.outcome.map(outcome_name)))
    }

    /// The complete state: ball, paddles and tick.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let state = *self.game()?.state();
        state_dict(py, &state)
    }

    /// The game's configuration, as JSON.
    fn config(&mut self) -> PyResult<String> {
        let config = self.game()?.config().clone();
        serde_json::to_string(&config).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Frees the game; every later call raises.
    fn close(&mut self) {
        self.game = None;
    }
}

/// `n` games stepped together in one call, resetting a finished game on its next step
/// (Gymnasium's next-step autoreset) to the next serve of the training stream.
#[pyclass(module = "fmrl._fmrl")]
pub struct VectorGame {
    batch: Option<PongBatch>,
    stream: SeedStream,
    /// Index in `stream` of the next serve to start.
    next: u64,
    /// Games whose serve ended on the last step: their next step starts a new serve.
    pending: Vec<bool>,
    started: bool,
    selected: Vec<usize>,
    actions: Vec<Action>,
}

impl VectorGame {
    fn batch(&mut self) -> PyResult<&mut PongBatch> {
        self.batch.as_mut().ok_or_else(closed)
    }

    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let batch = self.batch.as_ref().ok_or_else(closed)?;
        let mut obs = Array2::<f32>::zeros((batch.len(), OBS_DIM));
        let flat =
            obs.as_slice_mut().ok_or_else(|| PyRuntimeError::new_err("observation layout"))?;
        batch.observations_into(flat);
        Ok(PyArray2::from_owned_array(py, obs))
    }
}

#[pymethods]
impl VectorGame {
    /// `n` games with the configuration `config` (JSON), waiting for [`VectorGame::reset`].
    #[new]
    fn new(n: usize, config: &str) -> PyResult<VectorGame> {
        if n == 0 {
            return Err(value_error("a vector of games needs at least one game"));
        }
        let config: PongConfig = config_from_json(config)?;
        let batch = PongBatch::new(config, &vec![0; n]).map_err(value_error)?;
        Ok(VectorGame {
            batch: Some(batch),
            stream: SeedStream::new(0, Purpose::Training),
            next: 0,
            pending: vec![false; n],
            started: false,
            selected: Vec::with_capacity(n),
            actions: vec![Action::Stay; n],
        })
    }

    /// Number of games.
    #[getter]
    fn num_envs(&self) -> usize {
        self.pending.len()
    }

    /// Starts serves `0..n` of the training stream of user seed `seed` (game `i` plays serve
    /// `i`; later serves go to games in the order they finish, lowest index first); the
    /// observations, `(n, 5)`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let stream = SeedStream::new(seed, Purpose::Training);
        let batch = self.batch()?;
        for i in 0..batch.len() {
            batch.reset_env(i, stream.serve_seed(i as u64));
        }
        self.next = batch.len() as u64;
        self.stream = stream;
        self.pending.fill(false);
        self.started = true;
        self.observations(py)
    }

    /// One tick of every game with `actions` (`(n,)` int64, 0 left, 1 stay, 2 right):
    /// observations `(n, 5)`, rewards, terminated and truncated (a serve ends returned with
    /// reward +1, missed with -1, or truncated). A game whose serve ended on the previous step
    /// starts its next serve instead, ignoring its action (reward 0, neither flag set).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>, Bool1<'py>, Bool1<'py>)>
    {
        let n = self.pending.len();
        if self.batch.is_none() {
            return Err(closed());
        }
        if !self.started {
            return Err(PyRuntimeError::new_err("call reset() before step()"));
        }
        let given = actions.as_slice().map_err(value_error)?;
        if given.len() != n {
            return Err(value_error(format!(
                "actions of shape ({},) for {n} games: give one per game, shape ({n},)",
                given.len()
            )));
        }
        for (i, (slot, &a)) in self.actions.iter_mut().zip(given).enumerate() {
            *slot = action_at(a).ok_or_else(|| {
                value_error(format!(
                    "action {a} of game {i} is not 0 (left), 1 (stay) or 2 (right)"
                ))
            })?;
        }
        self.selected.clear();
        self.selected.extend((0..n).filter(|&i| !self.pending[i]));
        let mut rewards = vec![0.0f32; n];
        let mut terminated = vec![false; n];
        let mut truncated = vec![false; n];
        let Some(batch) = self.batch.as_mut() else { return Err(closed()) };
        let results = batch.step_selected(&self.selected, &self.actions);
        for &i in &self.selected {
            let r = results[i];
            rewards[i] = r.reward;
            terminated[i] = r.terminated;
            truncated[i] = r.truncated;
        }
        for i in 0..n {
            if self.pending[i] {
                batch.reset_env(i, self.stream.serve_seed(self.next));
                self.next += 1;
                self.pending[i] = false;
            } else if terminated[i] || truncated[i] {
                self.pending[i] = true;
            }
        }
        Ok((
            self.observations(py)?,
            PyArray1::from_vec(py, rewards),
            PyArray1::from_vec(py, terminated),
            PyArray1::from_vec(py, truncated),
        ))
    }

    /// The complete state of game `i`.
    fn state<'py>(&mut self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let batch = self.batch()?;
        let state = *batch
            .states()
            .get(i)
            .ok_or_else(|| value_error(format!("game {i} of {}", batch.len())))?;
        state_dict(py, &state)
    }

    /// Frees the games; every later call raises.
    fn close(&mut self) {
        self.batch = None;
    }
}

type Bool1<'py> = Bound<'py, PyArray1<bool>>;
