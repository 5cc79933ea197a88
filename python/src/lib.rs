//! fmrl for Python: the native half of the `fmrl` package (`fmrl._fmrl`).
//!
//! Everything here is a thin binding over `fmrl-core`: the game is [`fmrl_core::pong`], serve
//! seeds come from [`fmrl_core::seeds`], evaluation is [`fmrl_core::eval::evaluate`] and
//! certification [`fmrl_core::certify`], so a result from Python is the result of the same code
//! the command line and the nodes run. The Gymnasium classes and argument checking live in the
//! package's Python half (`python/fmrl`); this half checks again whatever could corrupt a game,
//! and raises Python exceptions (never panics) on bad input.

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use fmrl_core::pong::PongConfig;
use fmrl_core::seeds::{Purpose, SeedStream};

mod certify;
mod eval;
mod game;
mod policy;

/// A `ValueError` carrying `e`'s message.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The game configuration from its JSON text (the Python half merges the caller's keys onto
/// [`default_config`]), validated.
fn config_from_json(text: &str) -> PyResult<PongConfig> {
    let config: PongConfig = serde_json::from_str(text)
        .map_err(|e| value_error(format!("bad game configuration: {e}")))?;
    config.validate().map_err(value_error)?;
    Ok(config)
}

/// The default game, as JSON: the game every result in fmrl's docs refers to.
#[pyfunction]
fn default_config() -> PyResult<String> {
    serde_json::to_string(&PongConfig::default())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The checked game configuration for `text`, as JSON (to report a bad one early).
#[pyfunction]
fn check_config(text: &str) -> PyResult<String> {
    let config = config_from_json(text)?;
    serde_json::to_string(&config).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The input normalisation `(offset, scale)` fmrl's policies apply to the observations of the
/// game `config` (JSON): `(obs - offset) * scale`.
#[pyfunction]
fn observation_normalizer(config: &str) -> PyResult<(Vec<f32>, Vec<f32>)> {
    let (offset, scale) = config_from_json(config)?.observation_normalizer();
    Ok((offset.to_vec(), scale.to_vec()))
}

/// Seed of serve `index` of the stream named by the user seed `seed` and `purpose`
/// (`"training"`, `"validation"` or `"evaluation"`).
#[pyfunction]
fn serve_seed(seed: u64, index: u64, purpose: &str) -> PyResult<u64> {
    Ok(SeedStream::new(seed, purpose_named(purpose)?).serve_seed(index))
}

fn purpose_named(name: &str) -> PyResult<Purpose> {
    match name {
        "training" => Ok(Purpose::Training),
        "validation" => Ok(Purpose::Validation),
        "evaluation" => Ok(Purpose::Evaluation),
        other => Err(value_error(format!(
            "unknown seed stream {other:?}: use \"training\", \"validation\" or \"evaluation\""
        ))),
    }
}

/// An `OSError` naming `path`.
fn os_error(path: &std::path::Path, e: impl std::fmt::Display) -> PyErr {
    PyOSError::new_err(format!("{}: {e}", path.display()))
}

#[pymodule]
fn _fmrl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(check_config, m)?)?;
    m.add_function(wrap_pyfunction!(serve_seed, m)?)?;
    m.add_function(wrap_pyfunction!(observation_normalizer, m)?)?;
    m.add("HELD_OUT_SEED", fmrl_core::seeds::HELD_OUT_SEED)?;
    m.add("OBS_NAMES", fmrl_core::pong::OBS_NAMES.to_vec())?;
    m.add("ACTION_NAMES", vec!["left", "stay", "right"])?;
    m.add_class::<game::Game>()?;
    m.add_class::<game::VectorGame>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(eval::evaluate_policy, m)?)?;
    m.add_function(wrap_pyfunction!(eval::evaluate_callable, m)?)?;
    m.add_function(wrap_pyfunction!(certify::certify, m)?)?;
    m.add_function(wrap_pyfunction!(certify::check_certificate, m)?)?;
    Ok(())
}
