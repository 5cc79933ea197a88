//! Held-out evaluation from Python: [`fmrl_core::eval::evaluate`], the code `fmrl eval` runs,
//! with a fmrl policy or any Python callable as the controller.

use numpy::ndarray::Array2;
use numpy::{PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;

use fmrl_core::controllers::{Controller, PolicyController};
use fmrl_core::eval::{evaluate, EvalReport};
use fmrl_core::pong::{Action, PongConfig, PongState, OBS_DIM};
use fmrl_core::seeds::{Purpose, SeedStream};

use crate::game::action_of;
use crate::policy::Policy;
use crate::{config_from_json, value_error};

/// The checked game of `config` (JSON) and the evaluation stream of user seed `seed`.
fn game_and_stream(config: &str, seed: u64) -> PyResult<(PongConfig, SeedStream)> {
    Ok((config_from_json(config)?, SeedStream::new(seed, Purpose::Evaluation)))
}

fn report_json(report: &EvalReport) -> PyResult<String> {
    serde_json::to_string(report).map_err(value_error)
}

/// Plays `policy` greedily on serves `0..serves` of the evaluation stream of user seed `seed`
/// in the game `config` (JSON); the report as JSON, the same as `fmrl eval --json` prints.
#[pyfunction]
pub fn evaluate_policy(
    py: Python<'_>,
    policy: &Policy,
    serves: u64,
    seed: u64,
    config: &str,
) -> PyResult<String> {
    let (config, stream) = game_and_stream(config, seed)?;
    let policy = policy.inner.clone();
    let report = py
        .detach(|| evaluate(&config, &mut PolicyController::new(&policy), stream, serves))
        .map_err(value_error)?;
    report_json(&report)
}

/// A Python callable as a controller: called with the observations `(n, 5)` float32 of every
/// game of the batch, it returns `n` actions (the Python half converts and checks them to an
/// int64 array). The first error it raises stops its use and is raised by the evaluation.
struct Callable<'py> {
    py: Python<'py>,
    f: Bound<'py, PyAny>,
    name: String,
    error: Option<PyErr>,
}

impl Callable<'_> {
    fn call(&self, states: &[PongState], out: &mut [Action]) -> PyResult<()> {
        let mut obs = Array2::<f32>::zeros((states.len(), OBS_DIM));
        for (mut row, s) in obs.rows_mut().into_iter().zip(states) {
            row.assign(&numpy::ndarray::ArrayView1::from(&s.observation()));
        }
        let result = self.f.call1((PyArray2::from_owned_array(self.py, obs),))?;
        let actions: PyReadonlyArray1<'_, i64> = result
            .extract()
            .map_err(|_| value_error("the policy must return one int64 action per observation"))?;
        let actions = actions.as_slice().map_err(value_error)?;
        if actions.len() != out.len() {
            return Err(value_error(format!(
                "the policy returned {} actions for {} observations",
                actions.len(),
                out.len()
            )));
        }
        for (slot, &a) in out.iter_mut().zip(actions) {
            *slot = action_of(a)?;
        }
        Ok(())
    }
}

impl Controller for Callable<'_> {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn act_batch(&mut self, states: &[PongState], out: &mut [Action]) {
        if self.error.is_none() {
            if let Err(e) = self.call(states, out) {
                self.error = Some(e);
            }
        }
        if self.error.is_some() {
            out.fill(Action::Stay);
        }
    }
}

/// Like [`evaluate_policy`] with the callable `f` (observations `(n, 5)` to `n` int64 actions)
/// choosing the actions, named `name` in the report.
#[pyfunction]
pub fn evaluate_callable(
    py: Python<'_>,
    f: Bound<'_, PyAny>,
    name: String,
    serves: u64,
    seed: u64,
    config: &str,
) -> PyResult<String> {
    let (config, stream) = game_and_stream(config, seed)?;
    let mut controller = Callable { py, f, name, error: None };
    let report = evaluate(&config, &mut controller, stream, serves).map_err(value_error)?;
    if let Some(e) = controller.error {
        return Err(e);
    }
    report_json(&report)
}
