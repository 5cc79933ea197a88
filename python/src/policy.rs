//! Policies for Python: fmrl's `.fmrlpol` files, networks built from arrays (a policy trained
//! elsewhere), the greedy forward pass, and ONNX export.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2};
use numpy::{
    PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, ToPyArray,
};
use pyo3::prelude::*;

use fmrl_core::certify::cert::policy_hash;
use fmrl_core::export::onnx::{to_onnx, Batch};
use fmrl_core::policy::{BatchScratch, Dense, Mlp, Policy as CorePolicy};
use fmrl_core::pong::{Action, NUM_ACTIONS, OBS_DIM};

use crate::{config_from_json, os_error, value_error};

/// A policy network: observations `(n, 5)` to logits `(n, 3)`, acting by argmax (ties to the
/// lowest index), exactly as fmrl's nodes and commands run it.
#[pyclass(name = "Policy", module = "fmrl._fmrl")]
#[derive(Clone)]
pub struct Policy {
    pub inner: CorePolicy,
}

/// Observations from any array-like of one row `(5,)` or rows `(n, 5)`, as fixed-size rows,
/// refusing a wrong shape or a non-finite value; and whether one row was given.
fn observation_rows(obs: &Bound<'_, PyAny>) -> PyResult<(Vec<[f32; OBS_DIM]>, bool)> {
    let np = obs.py().import("numpy")?;
    let array = np.call_method1("ascontiguousarray", (obs, "float32"))?;
    let array = array
        .cast::<PyArrayDyn<f32>>()
        .map_err(|_| value_error("observations must be an array of numbers"))?;
    let readonly = array.readonly();
    let view = readonly.as_array();
    let one = match view.shape() {
        [n] if *n == OBS_DIM => true,
        [_, m] if *m == OBS_DIM => false,
        shape => {
            return Err(value_error(format!(
                "observations of shape {shape:?}: give (5,) or (n, 5), columns ball x, y, vx, vy, paddle x"
            )))
        }
    };
    let flat = readonly.as_slice().map_err(value_error)?;
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "observation {} holds {}: every value must be finite",
            i / OBS_DIM,
            flat[i]
        )));
    }
    let out = flat.chunks_exact(OBS_DIM).map(|c| c.try_into().unwrap_or([0.0; OBS_DIM])).collect();
    Ok((out, one))
}

#[pymethods]
impl Policy {
    /// Reads a `.fmrlpol` file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Policy> {
        let inner = CorePolicy::load(&path).map_err(|e| os_error(&path, e))?;
        Ok(Policy { inner })
    }

    /// Writes the policy as a `.fmrlpol` file.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(|e| os_error(&path, e))
    }

    /// A randomly initialised policy with hidden widths `hidden`, normalising observations for
    /// the game `config` (JSON), from `seed`.
    #[staticmethod]
    fn random(hidden: Vec<usize>, seed: u64, config: &str) -> PyResult<Policy> {
        let config = config_from_json(config)?;
        let inner = CorePolicy::new_random(&config, &hidden, seed).map_err(value_error)?;
        Ok(Policy { inner })
    }

    /// A policy from its parts: per layer the weights `(outputs, inputs)` and the bias, with
    /// ReLU between layers and none after the last; inputs are first normalised as
    /// `(obs - input_offset) * input_scale`. Shapes must chain from 5 inputs to 3 logits.
    #[staticmethod]
    fn from_layers(
        weights: Vec<PyReadonlyArray2<'_, f32>>,
        biases: Vec<PyReadonlyArray1<'_, f32>>,
        input_offset: Vec<f32>,
        input_scale: Vec<f32>,
    ) -> PyResult<Policy> {
        if weights.len() != biases.len() {
            return Err(value_error(format!(
                "{} weight matrices and {} biases: give one bias per layer",
                weights.len(),
                biases.len()
            )));
        }
        let layers = weights
            .iter()
            .zip(&biases)
            .map(|(w, b)| Dense { weights: w.as_array().to_owned(), bias: b.as_array().to_owned() })
            .collect();
        let net = Mlp::from_parts(layers, input_offset, input_scale).map_err(value_error)?;
        let inner = CorePolicy::from_net(net).map_err(value_error)?;
        Ok(Policy { inner })
    }

    /// Per layer `(weights, bias)`: weights `(outputs, inputs)`.
    #[allow(clippy::type_complexity)]
    fn layers<'py>(
        &self,
        py: Python<'py>,
    ) -> Vec<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>)> {
        self.inner
            .net
            .layers()
            .iter()
            .map(|l| (l.weights.to_pyarray(py), l.bias.to_pyarray(py)))
            .collect()
    }

    /// The input normalisation's offsets (subtracted first).
    #[getter]
    fn input_offset(&self) -> Vec<f32> {
        self.inner.net.input_offset().to_vec()
    }

    /// The input normalisation's scales (multiplied after the offset).
    #[getter]
    fn input_scale(&self) -> Vec<f32> {
        self.inner.net.input_scale().to_vec()
    }

    /// `[inputs, hidden.., outputs]`.
    #[getter]
    fn layer_sizes(&self) -> Vec<usize> {
        self.inner.net.layer_sizes()
    }

    /// The policy version recorded with it (the pipeline counts its updates).
    #[getter]
    fn version(&self) -> u64 {
        self.inner.version
    }

    /// SHA-256 of the network's shape and parameters: the hash a certificate names.
    #[getter]
    fn sha256(&self) -> String {
        policy_hash(&self.inner)
    }

    /// Logits of observations: `(3,)` for one `(5,)`, `(n, 3)` for `(n, 5)`; by fmrl's batched
    /// kernel.
    fn logits<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (rows, one) = observation_rows(obs)?;
        let mut out = vec![0.0; rows.len() * NUM_ACTIONS];
        self.inner.net.forward_rows(rows.as_flattened(), &mut BatchScratch::default(), &mut out);
        if one {
            return Ok(PyArray1::from_vec(py, out).into_any());
        }
        let logits = Array2::from_shape_vec((rows.len(), NUM_ACTIONS), out).map_err(value_error)?;
        Ok(PyArray2::from_owned_array(py, logits).into_any())
    }

    /// Greedy actions (0 left, 1 stay, 2 right): an int for one observation `(5,)`, an int64
    /// array `(n,)` for `(n, 5)`.
    fn act<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (rows, one) = observation_rows(obs)?;
        let (mut logits, mut actions) = (Vec::new(), Vec::new());
        self.inner.act_rows(&rows, &mut BatchScratch::default(), &mut logits, &mut actions);
        if one {
            return Ok((actions[0].index() as i64).into_pyobject(py)?.into_any());
        }
        let indices: Array1<i64> = actions.iter().map(|a: &Action| a.index() as i64).collect();
        Ok(PyArray1::from_owned_array(py, indices).into_any())
    }

    /// Writes the policy as an ONNX model (`Sub`, `Mul`, then `Gemm`/`Relu` per layer; input
    /// `obs` `[batch, 5]`, output `logits` `[batch, 3]`). `fixed_batch` writes the batch-1 form
    /// VNN-COMP tools parse.
    #[pyo3(signature = (path, fixed_batch = false))]
    fn to_onnx(&self, path: PathBuf, fixed_batch: bool) -> PyResult<()> {
        let rows = if fixed_batch { Batch::One } else { Batch::Any };
        std::fs::write(&path, to_onnx(&self.inner, rows)).map_err(|e| os_error(&path, e))
    }

    fn __repr__(&self) -> String {
        format!(
            "fmrl.Policy(layer_sizes={:?}, version={})",
            self.inner.net.layer_sizes(),
            self.inner.version
        )
    }

    /// Number of weights and biases.
    #[getter]
    fn parameter_count(&self) -> usize {
        self.inner.net.parameter_count()
    }
}
